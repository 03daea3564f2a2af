"""``stiffopt path PATH.yaml``: a whole toolpath (drilling sequence or milling contour) as one motion."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import numpy as np
import typer

from ..errors import InputError, UnreachableError
from ..path import load_path_file, plan_path_file
from ..path.export import check_outputs, compensate_points, trajectory_points, write_path_outputs
from ._app import app
from ._common import print_json


@app.command("path")
def path_cmd(
    path_file: Annotated[str, typer.Argument(help="Path YAML file (see examples/drill_pattern.yaml, examples/milling_contour.yaml).")],
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
    out: Annotated[Optional[Path], typer.Option("--out", help="Write trajectory.csv, joint_trajectory.yaml, figures and path_result.json here.")] = None,
    seed: Annotated[Optional[int], typer.Option("--seed", help="Random seed (overrides search.seed).")] = None,
    starts: Annotated[Optional[int], typer.Option("--starts", help="IK starts per waypoint (overrides search.starts).")] = None,
) -> None:
    """Optimise every waypoint's configuration so that the path is one continuous motion with the
    best worst (objective: max) or mean metric; report the lower bound (per-waypoint optima) and
    the naive path (first optimum followed by continuous IK), and any unavoidable reconfiguration.

    --json prints {"q": (per waypoint: n joint values, rad), "metric": (per waypoint), "objective", "objective_kind",
    "lower_bound", "naive", "naive_reason", "max_joint_step" (rad), "step_limit" (rad),
    "continuous", "reconfigurations": [{"after_waypoint", "before_waypoint", "joint_step", "reason", "motion"
    (rad, or null), "duration" (s), "plan_note"}], "waypoint_optima", "joint_names", "stats", "certificate":
    {"objective_kind", "objective", "lower_bound", "gap_percent", "optimal", "statement", "limits": [{"kind",
    "waypoint", "text"}]}}; "max_joint_step" is null when every move is a reconfiguration."""
    if starts is not None and starts < 1:
        raise InputError(f"--starts must be >= 1, got {starts}")
    pf = load_path_file(path_file)
    setup = pf.build(seed=seed, starts=starts)
    if out is not None:  # refuse a file or a link at --out, or a file not ours, before the planning
        check_outputs(out)
    try:
        tp, res = plan_path_file(setup)
    except UnreachableError as exc:
        raise UnreachableError(f"{pf.name}: {exc}") from None
    written = []
    if out is not None:
        written = write_path_outputs(out, tp, res, feed_rate=setup.path.feed_rate,
                                     velocity_scale=setup.path.velocity_scale,
                                     robot_spec=pf.spec.robot.model_dump(mode="json"), base_dir=pf.base_dir,
                                     compensation=pf.spec.compensate)
    if json_out:
        d = res.to_dict()
        d["stiffness_model"] = setup.robot.stiffness_model.describe()
        if pf.spec.compensate.active:  # the waypoints' commanded joints (entry points; every point: --out)
            pts = [p for p in trajectory_points(tp, res) if p.phase in ("feed", "path") and p.offset == 0.0]
            c = compensate_points(tp, pts, pf.spec.compensate)
            d["q_command"] = c.q_command.tolist()
            d["compensation"] = c.describe()
        if out is not None:
            d["files"] = [str(p) for p in written]
        print_json(d)
        return
    _print(tp, res, written)
    typer.echo(setup.robot.stiffness_model.summary())
    if pf.spec.compensate.active:
        d = compensate_points(tp, trajectory_points(tp, res), pf.spec.compensate).describe()
        typer.echo(f"compensated ({'+'.join(k for k in ('gravity', 'process') if d[k])}): largest TCP error "
                   f"without it {d['max_error_uncompensated_position'] * 1e6:.1f} um, "
                   f"{d['max_error_uncompensated_rotation'] * 1e6:.1f} urad; largest joint correction "
                   f"{d['max_correction'] * 1e3:.3g} mrad; residual {d['max_residual_position'] * 1e6:.2g} um"
                   + (" (joint_trajectory.yaml holds the commanded joints)" if written else ""))


def _print(tp, res, written) -> None:
    from rich.console import Console
    from rich.table import Table

    con = Console()
    t = Table(title=f"{tp.kind} path, {tp.W} waypoints: metric {res.metric_name!r} (objective {res.objective_kind})")
    for c in ["waypoint", "metric", "optimum", "step [rad]", "note"]:
        t.add_column(c, justify="right")
    rec = {r.after + 1: r for r in res.reconfigurations}
    rows = range(tp.W) if tp.W <= 30 else [*range(10), *range(tp.W - 10, tp.W)]
    for i in rows:
        note = "reconfigure before" if i in rec else ""
        step = f"{np.max(np.abs(res.q[i] - res.q[i - 1])):.3g}" if i else "-"
        t.add_row(str(i), f"{res.metric[i]:.4g}", f"{res.waypoint_optima[i]:.4g}", step, note)
    con.print(t)
    con.print("metric at the TCP with the process " + (
        "wrench and tolerance in the path frame of each waypoint (x feed direction, y contour normal, "
        "z tool axis)" if tp.kind == "milling" else "in TCP axes (z the drill axis); a hole's metric is its "
        f"stroke's" if tp.tasks[0].stroke is not None else "in TCP axes (z the drill axis)")
        + "; step: largest joint change from the previous waypoint, rad")
    if tp.W > 30:
        con.print(f"(first and last 10 of {tp.W} waypoints; every configuration is in --json and --out)")
    naive = f"{res.naive:.4g}" if np.isfinite(res.naive) else f"fails ({res.naive_reason})"
    con.print(f"objective ({res.objective_kind} of the metric along the path): {res.objective:.4g}; lower bound "
              f"(per-waypoint optima) {res.lower_bound:.4g}; naive path {naive}")
    step = (f"{res.max_joint_step:.4g} rad" if np.isfinite(res.max_joint_step)
            else "none (every move is a reconfiguration)")
    con.print(f"largest joint step between waypoints over the continuous moves {step} (limit {res.step_limit:g} rad); "
              f"{res.stats.get('seconds', 0):.2f} s")
    if res.certificate is not None:
        con.print(f"certificate: objective {res.certificate.objective:.6g}, lower bound "
                  f"{res.certificate.lower_bound:.6g}: {res.certificate.statement}", markup=False)
    if res.reconfigurations:
        con.print(f"[red]no continuous solution: {len(res.reconfigurations)} reconfiguration(s) needed[/red] "
                  "(the fewest possible, each where the objective suffers least):")
        for r in res.reconfigurations:
            t = f"; {r.times[-1]:.3g} s at the velocity limits" if r.times is not None else ""
            con.print(f"  between waypoints {r.after} and {r.after + 1}: {r.reason}; motion: {r.plan_note}{t}",
                      markup=False)
    else:
        con.print("[green]one continuous motion[/green]")
    for p in written:
        con.print(f"wrote {p}")
