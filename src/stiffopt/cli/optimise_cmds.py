"""``stiffopt optimise TASK.yaml``: the best (and worst) joint configuration for a process task."""

from __future__ import annotations

from typing import Annotated, Optional

import numpy as np
import typer

from .. import kinematics as kin
from ..config import load_task_file
from ..errors import InputError
from ..gravity import compensate, process_wrench
from ..metrics import get_metric
from ..metrics.uncertainty import compliance_uncertainty
from ..optimise import optimise, optimise_many
from ..verdict import DEFAULT_LEVEL, has_verdict, verdict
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
    for the tolerance metric, None for metrics without one). When the robot's compliance file has
    an identification covariance (identify-cartesian), "best" and "worst" have
    "compliance_uncertainty": {"probability_within", "probability_within_with_compliance_uncertainty",
    "expected_tolerance", "expected_tolerance_with_compliance_uncertainty", "samples"} at their
    configuration (nominal and over c ~ N(c, covariance); null otherwise);
    a file with several ``tasks`` prints {"tasks": \\[one such object per task], "evaluated": N}."""
    if starts is not None and starts < 1:
        raise InputError(f"--starts must be >= 1, got {starts}")
    tf = load_task_file(task_file)
    setup = tf.build(seed=seed, starts=starts, geometry="collision")  # no visual meshes: nothing is drawn
    robot = setup.robot
    if len(setup.tasks) <= SMALL_JOB and not kin.kernels_loaded():
        # a few holes: the numpy path finishes before numba would have loaded (or compiled) its kernels
        kin.set_compiled(False)
    if len(setup.tasks) == 1:
        results = [optimise(robot, setup.tasks[0], setup.metric, setup.process, setup.obstacles, setup.options)]
    else:
        results = optimise_many(robot, setup.tasks, setup.metric, setup.process, setup.obstacles,
                                setup.options).results
    names = [t.name or f"task {i}" for i, t in enumerate(setup.tasks)]
    comps = _compensations(robot, results, tf.spec.compensate, setup.process)
    unc = [_with_uncertainty(robot, res, setup.process) for res in results]
    if json_out:
        out = []
        for name, res, comp, u in zip(names, results, comps, unc):
            d = res.to_dict()
            for key, k in (("best", 0), ("worst", 1)):
                if d[key] is not None:
                    d[key]["compliance_uncertainty"] = None if u is None else u.at(k).to_dict()
            if comp is not None:  # commanded joints next to the nominal ones (compensate: in the task file)
                d["best"]["q_command"] = comp.q_command[0].tolist()
                for k, sd in enumerate(d["solutions"]):
                    sd["q_command"] = comp.q_command[k + 1].tolist()
                d["compensation"] = {**comp.describe(),
                                     "best_error_uncompensated": comp.error_uncompensated_exact[0].tolist(),
                                     "best_residual_position": float(comp.residual_position[0]),
                                     "best_residual_rotation": float(comp.residual_rotation[0]),
                                     "best_load_ratio": comp.load_ratio[0].tolist()}
            d["task"] = name
            d["joint_names"] = list(robot.joint_names)
            d["ratio"] = res.ratio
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
        _print_tables(robot, names, results, tf.source, unc, fixed=getattr(setup.process.wrench, "kind", None) == "fixed")
        _print_compensation(robot, names, comps)
    if any(not r.reachable for r in results):
        raise SystemExit(1)  # unreachable: reported above (not an input error, which exits 2)


def _compensations(robot, results, spec, process) -> list:
    """Per result, the :class:`~stiffopt.gravity.Compensation` of its best and ranked solutions
    (``compensate:`` of the task file), or None (inactive, unreachable)."""
    if not spec.active:
        return [None] * len(results)
    F = process_wrench(process) if spec.process else None
    out = []
    for res in results:
        if not res.reachable or res.best is None:
            out.append(None)
            continue
        Q = np.array([res.best.q] + [s.q for s in res.solutions])
        out.append(compensate(robot, Q, F, gravity=spec.gravity, wrench_axes="tcp"))
    return out


def _print_compensation(robot, names, comps) -> None:
    from rich.console import Console

    con = Console(width=min(Console().width, 80))
    for name, c in zip(names, comps):
        if c is None:
            continue
        what = " and ".join(k for k, v in (("gravity", c.gravity), ("process wrench", c.process)) if v)
        e = c.error_uncompensated_exact[0]
        con.print(f"{name}: compensated command of the best configuration ({what}): q_command = "
                  f"{np.array2string(np.degrees(c.q_command[0]), precision=3)} deg; TCP error without it "
                  f"{np.linalg.norm(e[:3]) * 1e6:.1f} um, {np.linalg.norm(e[3:]) * 1e6:.1f} urad; residual "
                  f"{c.residual_position[0] * 1e6:.2g} um" + ("" if c.exact else " (first order)"))
        if np.nanmax(c.load_ratio[0]) > 1:
            j = int(np.nanargmax(c.load_ratio[0]))
            con.print(f"[red]joint {robot.joint_names[j]} carries {c.load_ratio[0][j]:.2f} x its torque limit[/red]")


def _with_uncertainty(robot, res, process):
    """P(within) and E[m^2] of the best and worst configurations (batch of 2, worst = best when
    there is none), nominal and with the robot's compliance covariance; None without one."""

    if not res.reachable or res.best is None:
        return None
    worst = res.worst if res.worst is not None else res.best
    return compliance_uncertainty(robot, np.stack([res.best.q, worst.q]), process)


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


def _print_tables(robot, names, results, source, unc=None, fixed: bool = False) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    con = Console(width=min(Console().width, 80))
    con.print(robot.stiffness_model.summary())
    if results and results[0].unchecked_links:
        con.print(f"not checked for collisions (meshes not found): {', '.join(results[0].unchecked_links)}")
    if results and results[0].relative_only:
        con.print("[bold]relative ranking only[/bold]: joint compliances assumed "
                  "(joint_compliance: {assume: ...}); metric values are not the real robot's")
    unc = unc or [None] * len(results)
    for name, res, u in zip(names, results, unc):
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
        if u is not None:
            _print_uncertainty(con, res, u, fixed)


def _print_uncertainty(con, res, u, fixed: bool) -> None:
    """The best and worst configurations' P(within) and E[m^2], nominal and with the compliance
    uncertainty, as a table with its note."""
    from rich.markup import escape
    from rich.table import Table

    t = Table(title=escape("with the compliance uncertainty (at the configuration; TCP point, TCP axes)"),
              title_justify="left")
    for c in ("rank", "P(within)\nnominal [1]", "P(within)\nwith c unc. [1]", "E[m^2]\nnominal [1]",
              "E[m^2]\nwith c unc. [1]"):
        t.add_column(escape(c), justify="left" if c == "rank" else "right")
    rows = [("1", 0)] + ([("worst", 1)] if res.worst is not None else [])

    def f(v):
        return "-" if v is None else f"{v:.4g}"

    for label, k in rows:
        v = u.at(k)
        t.add_row(label, f(v.probability_within), f(v.probability_within_with_compliance_uncertainty),
                  f(v.expected_tolerance), f(v.expected_tolerance_with_compliance_uncertainty),
                  style="bold green" if k == 0 else "red")
    con.print(t)
    con.print(escape("with c unc. = the expectation also over the identified joint compliances c ~ N(c, covariance of the "
              f"compliance file) ({u.samples} Sobol samples; P(within) of a fixed wrench exactly, over c); "
              "P(within) = P(m^2 <= 1), eq. C.24; E[m^2], eq. C.25"
              + ("; nominal P(within) of a fixed wrench is 1 (m <= 1) or 0" if fixed else "")))
    pb = u.at(0).probability_within_with_compliance_uncertainty
    if pb is not None and pb < DEFAULT_LEVEL:
        con.print(escape(f"note: with the compliance uncertainty the best configuration stays within tolerance "
                         f"with probability {pb:.3g} only (< {DEFAULT_LEVEL:g})"), style="bold")


def _unit(name: str) -> str:
    try:
        return str(getattr(get_metric(name), "unit", "")) or "1"
    except Exception:  # a metric plugin without a unit: printed as unknown
        return "?"
