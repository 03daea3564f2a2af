"""``stiffopt optimise TASK.yaml``: the best (and worst) joint configuration for a process task."""

from __future__ import annotations

from typing import Annotated, Optional

import numpy as np
import typer

from . import app
from ._common import print_json

SMALL_JOB = 4  # tasks up to which `optimise` runs the numpy path in a fresh process


@app.command("optimise")
def optimise_cmd(
    task_file: Annotated[str, typer.Argument(help="Task YAML file (see examples/drill_hole.yaml).")],
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
    seed: Annotated[Optional[int], typer.Option("--seed", help="Random seed (overrides search.seed).")] = None,
    starts: Annotated[Optional[int], typer.Option("--starts", help="IK starts (overrides search.starts).")] = None,
) -> None:
    """Minimise the task's metric over the redundancy (free tool rotation + self-motion); print the
    ranked distinct solutions with their margins and the worst feasible configuration found.

    --json prints {"best": {"q", "metric", "margins", ...}, "worst": {...}, "evaluated": N,
    "solutions": [...], "reachable", "reason", "joint_names", "ratio"} (q in URDF joint order, rad);
    a file with several ``tasks`` prints {"tasks": [one such object per task], "evaluated": N}."""
    from ..config import load_task_file
    from ..errors import InputError
    from ..optimise import optimise, optimise_many

    if starts is not None and starts < 1:
        raise InputError(f"--starts must be >= 1, got {starts}")
    tf = load_task_file(task_file)
    setup = tf.build(seed=seed, starts=starts)
    robot = setup.robot
    from .. import kinematics as kin

    if len(setup.tasks) <= SMALL_JOB and not kin.kernels_loaded():
        # a few holes: the numpy path finishes before numba would have loaded (or compiled) its kernels
        kin.set_compiled(False)
    if len(setup.tasks) == 1:
        results = [optimise(robot, setup.tasks[0], setup.metric, setup.process, setup.obstacles, setup.options)]
    else:
        results = optimise_many(robot, setup.tasks, setup.metric, setup.process, setup.obstacles,
                                setup.options).results
    names = [t.name or f"task {i}" for i, t in enumerate(setup.tasks)]
    if json_out:
        out = []
        for name, res in zip(names, results):
            d = res.to_dict()
            d["task"] = name
            d["joint_names"] = list(robot.joint_names)
            d["ratio"] = res.ratio
            out.append(d)
        print_json(out[0] if len(out) == 1 else {"tasks": out,
                                                 "evaluated": int(sum(r.evaluated for r in results))})
        return
    _print_tables(robot, names, results, tf.source)


def _print_tables(robot, names, results, source) -> None:
    from rich.console import Console
    from rich.table import Table

    con = Console()
    for name, res in zip(names, results):
        if not res.reachable:
            con.print(f"[bold]{name}[/bold]: [red]unreachable[/red] ({res.reason}); "
                      f"{res.evaluated} configurations evaluated")
            continue
        stroke = res.best.stroke is not None
        rows = [(str(i + 1), s) for i, s in enumerate(res.solutions)]
        if res.worst is not None:
            rows.append(("worst", res.worst))
        t = Table(title=f"{name}: metric {res.metric_name!r} (lower is better)")
        for c in ["rank", "metric", "x best"] + (["stroke"] if stroke else []) + \
                ["branch", "rot [deg]", "limit [deg]", "sigma_min", "clear. [mm]"]:
            t.add_column(c, justify="left" if c in ("rank", "branch") else "right")
        for label, s in rows:
            cells = [label, f"{s.metric:.4g}", f"{s.metric / res.best.metric:.2f}" if res.best.metric else "-"]
            if stroke:
                cells.append(f"{s.stroke.value:.4g}" if s.stroke is not None and s.stroke.feasible else "-")
            clr = s.margins["clearance"]
            cells += [s.branch or "-", f"{np.degrees(s.rotation):.1f}",
                      f"{np.degrees(s.margins['joint_limit']):.1f}", f"{s.margins['singularity']:.3f}",
                      "inf" if not np.isfinite(clr) else f"{clr * 1e3:.0f}"]
            t.add_row(*cells, style="bold green" if s is res.best else ("red" if label == "worst" else None))
        con.print(t)
        tq = Table(title="joint configurations [deg]")
        tq.add_column("rank")
        for j in range(robot.n):
            tq.add_column(f"q{j + 1}", justify="right")
        for label, s in rows:
            tq.add_row(label, *(f"{v:.1f}" for v in np.degrees(s.q)))
        con.print(tq)
        con.print(f"joints q1..q{robot.n}: {', '.join(robot.joint_names)}")
        msg = f"{res.evaluated} configurations evaluated in {res.stats.get('seconds', 0):.2f} s"
        if res.worst is not None:
            msg += (f"; best {res.best.metric:.4g}, worst {res.worst.metric:.4g}: the worst "
                    f"configuration found is {res.ratio:.1f}x the best")
        con.print(msg)
