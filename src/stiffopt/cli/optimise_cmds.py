"""``stiffopt optimise TASK.yaml``: the best (and worst) joint configuration for a process task."""

from __future__ import annotations

from typing import Annotated, Optional

import numpy as np
import typer

from ._app import app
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
    "solutions": [...], "reachable", "reason", "joint_names", "ratio", "within", "requirement"}
    (q in URDF joint order, rad; ``within``: the best configuration meets the requirement, m <= 1
    for the tolerance metric, None for metrics without one);
    a file with several ``tasks`` prints {"tasks": \\[one such object per task], "evaluated": N}."""
    from ..config import load_task_file
    from ..errors import InputError
    from ..optimise import optimise, optimise_many

    if starts is not None and starts < 1:
        raise InputError(f"--starts must be >= 1, got {starts}")
    tf = load_task_file(task_file)
    setup = tf.build(seed=seed, starts=starts, geometry="collision")  # no visual meshes: nothing is drawn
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
            from ..verdict import verdict

            v = verdict(res.metric_name, res.best.metric if res.reachable and res.best is not None else None)
            if res.relative_only:  # assumed joint compliances: no verdict
                v = None
            d["within"] = None if v is None else v.within  # the best meets the requirement
            d["requirement"] = None if v is None else v.requirement
            d["wrench_axes"] = "TCP point, TCP axes"
            d["stiffness_model"] = robot.stiffness_model.describe()
            out.append(d)
        print_json(out[0] if len(out) == 1 else {"tasks": out,
                                                 "evaluated": int(sum(r.evaluated for r in results))})
    else:
        _print_tables(robot, names, results, tf.source)
    if any(not r.reachable for r in results):
        raise SystemExit(1)  # unreachable: reported above (not an input error, which exits 2)


def unreachable_reason(res) -> str:
    """Why a task is unreachable, naming the colliding pair when collisions decided."""
    why = res.reason
    if res.reason == "collision" and res.collision_pair is not None:
        a, b, d = res.collision_pair
        why += (f": {a} with {b.removeprefix('obstacle:')} ({d * 1e3:.1f} mm) at the best IK solution within "
                f"the margins")
    if res.ignored_pairs:
        why += "; left out (in contact in every configuration): " + ", ".join(
            f"{a} with {b} ({d * 1e3:.1f} mm)" for a, b, d in res.ignored_pairs)
    return why


def verdict_line(res, level: float = 0.95) -> str:
    """The verdict of an optimisation in plain words: does the best configuration meet the
    requirement (tolerance metric m <= 1, eq. 3.11; probability P >= level, eq. C.24)? ``""``
    for metrics without a requirement."""
    from ..verdict import verdict

    if not res.reachable or res.best is None:
        return ""
    if res.relative_only:  # assumed joint compliances: the values rank, they do not meet or miss a tolerance
        return ("verdict: none (joint compliances assumed: the metric values rank the configurations "
                "but are not the real robot's)")
    st = res.best.stroke
    value = float(st.value) if st is not None and st.feasible else float(res.best.metric)
    where = " over its feed stroke" if st is not None and st.feasible else ""
    v = verdict(res.metric_name, value, level)
    if v is None:
        return ""
    if v.within:
        return f"verdict: the best configuration meets the requirement ({v.requirement}){where}: {value:.4g}"
    if res.metric_name == "tolerance":
        return (f"verdict: NO configuration meets the requirement (m <= 1): the best has m = "
                f"{value:.4g}{where}, {value:.3g} times the tolerance (the deflection leaves "
                f"the tolerance volume by a factor {value:.3g})")
    return (f"verdict: NO configuration meets the requirement ({v.requirement}): the best has "
            f"P = {value:.4g}{where}, {-v.margin:.3g} short")


def _print_tables(robot, names, results, source) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    from ..verdict import has_verdict, verdict

    con = Console(width=min(Console().width, 80))
    con.print(robot.stiffness_model.summary())
    if results and results[0].unchecked_links:
        con.print(f"not checked for collisions (meshes not found): {', '.join(results[0].unchecked_links)}")
    if results and results[0].relative_only:
        con.print("[bold]relative ranking only[/bold]: joint compliances assumed "
                  "(joint_compliance: {assume: ...}); metric values are not the real robot's")
    for name, res in zip(names, results):
        if not res.reachable:
            con.print(f"[bold]{escape(name)}[/bold]: [red]unreachable[/red] ({escape(unreachable_reason(res))}); "
                      f"{res.evaluated} configurations evaluated")
            continue
        stroke = res.best.stroke is not None
        rows = [(str(i + 1), s) for i, s in enumerate(res.solutions)]
        if res.worst is not None:
            rows.append(("worst", res.worst))
        unit = _unit(res.metric_name)
        vcol = has_verdict(res.metric_name) and not res.relative_only  # no verdict from assumed compliances
        t = Table(title=escape(f"{name}: metric {res.metric_name!r} [{unit}] (lower is better)"),
                  title_justify="left")
        cols = (["rank", f"metric\n[{unit}]"] + (["stroke\n[" + unit + "]"] if stroke else ["x best\n[1]"])
                + (["ok"] if vcol else [])
                + ["branch", "rot\n[deg]", "limit\n[deg]", "sigma\nmin [1]", "clear.\n[mm]"])
        for c in cols:
            t.add_column(escape(c), justify="left" if c in ("rank", "branch", "ok") else "right")
        for label, s in rows:
            cells = [label, f"{s.metric:.4g}"]
            if stroke:
                cells.append(f"{s.stroke.value:.4g}" if s.stroke is not None and s.stroke.feasible else "-")
            else:
                cells.append(f"{s.metric / res.best.metric:.2f}" if res.best.metric else "-")
            if vcol:
                v = verdict(res.metric_name, s.stroke.value if stroke and s.stroke is not None and s.stroke.feasible
                            else s.metric)
                cells.append("-" if v is None else ("yes" if v.within else "no"))
            clr = s.margins["clearance"]
            cells += [s.branch or "-", f"{np.degrees(s.rotation):.1f}",
                      f"{np.degrees(s.margins['joint_limit']):.1f}", f"{s.margins['singularity']:.3f}",
                      "inf" if not np.isfinite(clr) else f"{clr * 1e3:.0f}"]
            t.add_row(*cells, style="bold green" if s is res.best else ("red" if label == "worst" else None))
        con.print(t)
        con.print(("stroke = value over the feed stroke (ranks the solutions)" if stroke else
                   "x best = metric / best metric")
                  + ("; ok = meets the requirement (" + ("m <= 1" if res.metric_name == "tolerance" else
                                                         "P >= 0.95") + ")" if vcol else "")
                  + "; limit = distance to the nearest joint limit; sigma min = "
                  "smallest singular value of the task Jacobian (m/rad mixed); clear. = clearance to "
                  "obstacles" + ("; branch = signs of sin(q) for " + ", ".join(res.branch_joints)
                                 if res.branch_joints else ""))
        tq = Table(title=escape("joint configurations [deg]"), title_justify="left")
        tq.add_column("rank")
        for j in range(robot.n):
            tq.add_column(f"q{j + 1}", justify="right")
        for label, s in rows:
            tq.add_row(label, *(f"{v:.1f}" for v in np.degrees(s.q)))
        con.print(tq)
        con.print(f"joints q1..q{robot.n}: {', '.join(robot.joint_names)}")
        if res.branch_joints:
            con.print(f"branch: signs of sin(q) for {', '.join(res.branch_joints)}")
        msg = f"{res.evaluated} configurations evaluated in {res.stats.get('seconds', 0):.2f} s"
        if res.worst is not None:
            msg += (f"; best {res.best.metric:.4g}, worst {res.worst.metric:.4g}: the worst "
                    f"configuration found is {res.ratio:.1f}x the best")
        con.print(msg)
        line = verdict_line(res)
        if line:
            con.print(escape(line), style="bold" if "NO configuration" in line else None)


def _unit(name: str) -> str:
    try:
        from ..metrics import get_metric

        return str(getattr(get_metric(name), "unit", "")) or "1"
    except Exception:  # a metric plugin without a unit: printed as unknown
        return "?"
