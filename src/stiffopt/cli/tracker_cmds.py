"""Identification from laser-tracker measurements (issue 13): ``identify-cartesian``,
``design-measurements`` (D-optimal plans) and ``synthetic-measurements``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from ..errors import InputError
from ..fileio import write_text
from ..identify.cartesian import identify_cartesian, plot_cartesian_identification, read_measurements, tool_point
from ..identify.design import design_measurements, last_axis_check, read_design, write_design
from ..identify.synthetic_tracker import synthetic_measurements
from ._app import app
from ._common import BaseOpt, PackageDirOpt, load_cli_robot, parse_vector, print_json, to_jsonable


def _robot_for(robot: str, tip: Optional[str], base: Optional[str] = None, package_dir=None):
    """The robot by installed name or description file, with the chain from ``base`` to ``tip``."""
    return load_cli_robot(robot, tip=tip, base=base, package_dirs=package_dir, geometry=False)


def _point(tool: Optional[str]):
    return None if tool is None else tool_point(parse_vector(tool, "--tool", 3))


def _measured_point(r, tool: Optional[str]):
    """``T_tip_point`` for design-measurements and synthetic-measurements: the --tool point, warned
    about when it lies on the last joint's axis; by default a point off that axis (the robot's
    TCP when it is off the axis already)."""
    T = _point(tool)
    chk = last_axis_check(r, T)
    if not chk.on_axis:
        return T, None
    if tool is not None:
        typer.echo("warning: " + chk.warning(T[:3, 3]), err=True)
        return T, None
    note = (f"measured point (default, --tool): {' '.join(f'{v:.4g}' for v in chk.suggested)} m in the tip frame, "
            f"0.05 m off the {chk.joint} axis (the TCP lies on it: that joint would not be observable)")
    return tool_point(chk.suggested), note


def _check_out_dir(out: Optional[Path], opt: str = "--out") -> None:
    if out is not None and not Path(out).parent.is_dir():
        raise InputError(f"{opt} {str(out)!r}: folder {str(Path(out).parent)!r} does not exist")


ToolComplianceOpt = Annotated[str, typer.Option(
    "--tool-compliance", help="Also identify a tool compliance at the measured point (tip axes): none, diagonal "
                              "(6 entries) or full (21 entries of the symmetric 6x6).")]


def _tool_compliance(value: str) -> str:
    if value not in ("none", "diagonal", "full"):
        raise InputError(f"--tool-compliance must be none, diagonal or full, got {value!r}")
    return value


@app.command("identify-cartesian")
def identify_cartesian_cmd(
    meas: Annotated[Path, typer.Argument(help="Tracker measurements CSV: q_1..q_n (rad), fx fy fz mx my mz (N, N m, "
                                              "at the measured point, base axes), dx dy dz (m, base axes), "
                                              "optional drx dry drz (rad).")],
    robot: Annotated[str, typer.Option("--robot", "-r", help="Installed robot name or URDF path.")] = "iiwa14",
    tip: Annotated[Optional[str], typer.Option("--tip", help="Link that ends the chain (default the robot's).")] = None,
    base: BaseOpt = None,
    package_dir: PackageDirOpt = None,
    tool: Annotated[Optional[str], typer.Option("--tool", help="Measured point in the tip (flange) frame, \"x y z\" m "
                                                               "(default: the tip origin).")] = None,
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="Compliance YAML file to write.")] = None,
    tool_compliance: ToolComplianceOpt = "none",
    link: Annotated[Optional[list[str]], typer.Option(
        "--link", help="Also identify this URDF link's diagonal compliance (at its frame origin, link axes; "
                       "the extended_vjm model's format); repeatable.")] = None,
    sigma_d: Annotated[Optional[float], typer.Option(
        "--sigma-d", help="Displacement noise, m. With --sigma-r: fixes the weight ratio (one common scale "
                          "estimated); default: each level estimated from its own residuals.")] = None,
    sigma_r: Annotated[Optional[float], typer.Option(
        "--sigma-r", help="Rotation noise, rad (see --sigma-d).")] = None,
    confidence: Annotated[float, typer.Option(help="Confidence level of the intervals.")] = 0.95,
    drop_outliers: Annotated[bool, typer.Option("--drop-outliers", help="Refit once without the outliers.")] = False,
    fill_from_robot: Annotated[bool, typer.Option(
        "--fill-from-robot", help="Write the robot model's value for joints that could not be identified.")] = False,
    report: Annotated[Optional[Path], typer.Option("--report", help="Write the full report (identifiability, "
                                                                    "residuals, tool entries) as JSON.")] = None,
    plots: Annotated[Optional[Path], typer.Option("--plots", help="Folder for residual and interval figures.")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print a JSON list: joint, compliance, ci_low, ci_high "
                                                          "(+ se, identifiability) per joint.")] = False,
) -> None:
    """Joint compliances (rad/(N m)) from laser-tracker measurements by weighted least squares
    (VJM, thesis eq. 2.4), with standard errors, confidence intervals, outliers (Bonferroni deletion
    test) and an identifiability report. Compliances are >= 0 (a constrained fit; the active bound is
    reported). Joints that cannot be identified are warned about and left out of --out (listed there
    under 'unobservable'), or take the robot model's value with --fill-from-robot; the identified
    parameters and their covariance are written either way."""
    tc = _tool_compliance(tool_compliance)
    _check_out_dir(out)
    _check_out_dir(report, "--report")
    r = _robot_for(robot, tip, base, package_dir)
    T = _point(tool)
    m = read_measurements(meas, r.n)
    res = identify_cartesian(r, m, T_tip_point=T, tool_compliance=tc, links=tuple(link or ()), sigma_displacement=sigma_d,
                             sigma_rotation=sigma_r, confidence=confidence, drop_outliers=drop_outliers)
    files = plot_cartesian_identification(res, plots) if plots is not None else []
    fill = dict(zip(r.joint_names, map(float, r.joint_compliance))) if fill_from_robot else None
    bad = [p for p in res.joints if not (p.identified and p.value > 0)]
    complete = not bad or fill_from_robot
    if out is not None:
        res.write(out, fill=fill)  # the observable ones; the others marked (unobservable) or filled
    if report is not None:
        write_text(report, json.dumps(to_jsonable(res.to_dict()), indent=2))
    if json_out:
        print_json([p.row(res.confidence) for p in res.joints])
    else:
        con = Console()
        t = Table(title=f"joint compliance from tracker measurements, {meas.name} ({m.m} measurements, "
                        f"{res.confidence:.0%} intervals)")
        wname = max(len(p.name) for p in res.parameters)
        for c in ("parameter", "value [joints: urad/(N m)]", f"{res.confidence:.0%} interval", "rel. SE", "VIF",
                  "max load [N m | N]", "note"):
            if c == "parameter":  # names in full: the other cells wrap, never the name
                t.add_column(c, justify="left", no_wrap=True, min_width=wname)
            else:
                t.add_column(c, justify="right", overflow="fold")
        for p in res.parameters:
            scale = 1e6 if p.kind == "joint" else 1.0
            fmt = (lambda v: f"{v * scale:.4g}") if p.identified else (lambda v: "-")
            load_unit = ""
            t.add_row(p.name, (f"{fmt(p.value)}" + ("" if p.kind == "joint" else f" {p.unit}")) if p.identified else "-",
                      f"[{fmt(p.ci_low)}, {fmt(p.ci_high)}]" if p.identified else "-",
                      f"{p.rel_se:.2%}" if p.identified else "-", f"{p.vif:.3g}" if p.identified else "-",
                      f"{p.max_load:.3g}{load_unit}",
                      "; ".join(x for x in ("at bound 0" if p.at_bound else "",
                                            "poorly observed" if p.poorly_observed else "") if x))
        con.print(t)
        idn = res.identifiability
        con.print(f"noise estimate: {res.sigma_displacement * 1e6:.3g} um per axis"
                  + (f", {res.sigma_rotation * 1e6:.3g} urad" if res.sigma_rotation is not None else "")
                  + f"; dof {res.dof}; condition number (equilibrated design) {idn.condition_number:.3g}")
        for nm, why in idn.poor.items():
            con.print(f"poorly observed {nm}: {why}")
        rn = np.linalg.norm(res.residual[:, :3], axis=1) * 1e6
        worst = np.argsort(rn)[::-1][:3]
        con.print(f"displacement residuals at the measured point: RMS {np.sqrt(np.mean(rn ** 2)):.3g} um, largest "
                  + ", ".join(f"#{i + 1} {rn[i]:.3g} um" for i in worst) + " (all per measurement: --report)")
        for note in res.notes:
            con.print(f"warning: {note}")
        con.print(f"outliers (p < {res.outlier_alpha:g}/{m.m}, Bonferroni): "
                  + (", ".join(f"#{i + 1} (studentised {res.statistic[i]:.2f}, p {res.p_value[i]:.2g})"
                               for i in res.outliers) or "none")
                  + (" - dropped and refitted" if drop_outliers and res.outliers else ""))
        if out is not None:
            con.print(f"wrote {out}" + ("" if complete else " (without " + ", ".join(p.name for p in bad)
                                         + ": listed under 'unobservable'; the file loads once they are added)"))
        for f in ([report] if report is not None else []) + files:
            con.print(f"wrote {f}")
    if not complete:
        why = "; ".join(f"{p.name} ({p.reason or 'estimate <= 0'})" for p in bad)
        typer.echo(f"warning: no compliance for joint(s) {why}; change the measurements, or use --fill-from-robot "
                   "to write the robot model's value for them", err=True)


@app.command("design-measurements")
def design_measurements_cmd(
    robot: Annotated[str, typer.Option("--robot", "-r", help="Installed robot name or URDF path.")] = "iiwa14",
    n: Annotated[int, typer.Option("--n", help="Measurements to plan.")] = 30,
    tip: Annotated[Optional[str], typer.Option("--tip", help="Link that ends the chain (default the robot's).")] = None,
    base: BaseOpt = None,
    package_dir: PackageDirOpt = None,
    tool: Annotated[Optional[str], typer.Option("--tool", help="Measured point in the tip frame, \"x y z\" m.")] = None,
    box: Annotated[Optional[str], typer.Option("--box", help="Workspace box of the measured point, base frame: "
                                                             "\"xmin xmax ymin ymax zmin zmax\" m.")] = None,
    force: Annotated[float, typer.Option(help="Load force magnitude, N.")] = 100.0,
    moment: Annotated[float, typer.Option(help="Load moment magnitude, N m (0: forces only).")] = 0.0,
    margin: Annotated[float, typer.Option(help="Distance from the joint limits, rad.")] = 0.1,
    candidates: Annotated[int, typer.Option(help="Random candidate configurations.")] = 400,
    no_floor: Annotated[bool, typer.Option("--no-floor", help="Do not treat z < 0 as an obstacle.")] = False,
    tool_radius: Annotated[Optional[float], typer.Option(
        "--tool-radius", help="Check a tool cylinder of this radius (m) from the flange to the measured point.")] = None,
    tool_compliance: ToolComplianceOpt = "none",
    sigma: Annotated[float, typer.Option(help="Tracker noise per axis, m (predicted errors).")] = 5e-6,
    rotations: Annotated[bool, typer.Option("--rotations", help="Rotations are measured too (6-DOF probe).")] = False,
    sigma_r: Annotated[float, typer.Option("--sigma-r", help="Rotation noise, rad (with --rotations).")] = 2e-5,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="Design CSV: q_j, fx..mz, px py pz.")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Plan tracker measurements (configurations within the limits, collision-free, measured point in
    --box; load directions) that maximise identifiability (D-optimal: greedy + Fedorov exchange), and
    compare log det and condition number with a random design of the same size."""
    _check_out_dir(out)
    r = _robot_for(robot, tip, base, package_dir)
    T_pt, point_note = _measured_point(r, tool)
    d = design_measurements(r, n, T_tip_point=T_pt, box=parse_vector(box, "--box", 6), force=force,
                            moment=moment, margin=margin, candidates=candidates, floor=not no_floor,
                            tool_radius=tool_radius,
                            tool_compliance=_tool_compliance(tool_compliance), sigma=sigma, rotations=rotations,
                            sigma_rotation=sigma_r, seed=seed)
    if out is not None:
        write_design(out, d)
    pt = (r.T_tip_tcp if T_pt is None else T_pt)[:3, 3]
    if json_out:
        js = d.to_dict()
        js["measured_point_in_tip_m"] = pt.tolist()
        js["out"] = str(out) if out is not None else None
        js["design"] = [{"q": q.tolist(), "wrench": w.tolist(), "point": p.tolist()}
                        for q, w, p in zip(d.q, d.wrench, d.point)]
        print_json(js)
        return
    con = Console()
    if point_note:
        con.print(point_note)
    plan = Table(title=f"measurement plan, {r.name}: configuration (deg, joint order), load at the measured point "
                       f"(base axes), point position (base frame)")
    for c in ("#", "q [deg]", "force [N]", "moment [N m]", "point [m]"):
        plan.add_column(c, justify="right" if c == "#" else "left", overflow="fold")
    for i, (qq, ww, pp) in enumerate(zip(d.q, d.wrench, d.point)):
        plan.add_row(str(i + 1), " ".join(f"{v:.1f}" for v in np.degrees(qq)), " ".join(f"{v:.4g}" for v in ww[:3]),
                     " ".join(f"{v:.4g}" for v in ww[3:]), " ".join(f"{v:.4f}" for v in pp))
    con.print(plan)
    t = Table(title=f"measurement design, {r.name}, {n} measurements ({d.configurations} feasible configurations "
                    f"x loads; rejected: {d.rejected['box']} outside the box, {d.rejected['collision']} in collision)")
    for c in ("parameter", "predicted rel. SE (D-optimal)", "predicted rel. SE (random)", "note"):
        t.add_column(c, justify="right")
    t.columns[0].overflow = "fold"
    for k, nm in enumerate(d.names):
        a, b = d.report.rel_se[k], d.random_report.rel_se[k]
        t.add_row(nm, f"{a:.3%}" if np.isfinite(a) else "not observable",
                  f"{b:.3%}" if np.isfinite(b) else "not observable", "poorly observed" if nm in d.report.poor else "")
    con.print(t)
    con.print(f"log det (information, relative parameters, noise {sigma * 1e6:g} um): D-optimal {d.log_det:.4g}, "
              f"random median {d.random_log_det:.4g} (difference {d.log_det - d.random_log_det:+.3g})")
    con.print(f"condition number: D-optimal {d.condition_number:.4g}, random median {d.random_condition_number:.4g}; "
              f"rank: D-optimal {d.report.rank}, random median {d.random_report.rank} of {len(d.names)}")
    for nm, why in d.report.poor.items():
        con.print(f"poorly observed {nm}: {why}")
    if out is not None:
        con.print(f"wrote {out} (the plan: q_j rad, fx..mz N / N m, px py pz m; measure and add dx dy dz"
                  f"{' drx dry drz' if rotations else ''} for identify-cartesian --tool \"{' '.join(f'{v:.4g}' for v in pt)}\")")
    else:
        con.print("the plan is not saved: give --out FILE.csv to write it")


@app.command("synthetic-measurements")
def synthetic_measurements_cmd(
    out: Annotated[Path, typer.Argument(help="CSV file to write (the identify-cartesian input format).")],
    robot: Annotated[str, typer.Option("--robot", "-r", help="Installed robot name or URDF path.")] = "iiwa14",
    tip: Annotated[Optional[str], typer.Option("--tip", help="Link that ends the chain (default the robot's).")] = None,
    base: BaseOpt = None,
    package_dir: PackageDirOpt = None,
    tool: Annotated[Optional[str], typer.Option("--tool", help="Measured point in the tip frame, \"x y z\" m.")] = None,
    n: Annotated[int, typer.Option("--n", help="Measurements (ignored with --design).")] = 40,
    noise: Annotated[float, typer.Option(help="Displacement noise per axis, m.")] = 5e-6,
    rotation_noise: Annotated[Optional[float], typer.Option(
        "--rotation-noise", help="Also write drx dry drz with this noise, rad.")] = None,
    force: Annotated[str, typer.Option(help="Force magnitude range \"min max\", N.")] = "50 200",
    moment: Annotated[Optional[str], typer.Option(help="Moment magnitude range \"min max\", N m.")] = None,
    design: Annotated[Optional[Path], typer.Option("--design", help="Configurations and loads from a "
                                                                   "design-measurements CSV.")] = None,
    outliers: Annotated[int, typer.Option(help="Measurements with a 100 um gross error.")] = 0,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    json_out: Annotated[bool, typer.Option("--json", help="Print the ground truth as JSON.")] = False,
) -> None:
    """Write synthetic tracker measurements (the robot's joint compliances, random configurations and
    loads, Gaussian noise) and print the true compliances, to try `stiffopt identify-cartesian` on."""
    _check_out_dir(out, "OUT")
    r = _robot_for(robot, tip, base, package_dir)
    T, point_note = _measured_point(r, tool)
    q = w = None
    if design is not None:
        q, w = read_design(design, r.n)
    f = parse_vector(force, "--force", 2)
    mo = parse_vector(moment, "--moment", 2) if moment is not None else None
    s = synthetic_measurements(r, n, point=None if T is None else T[:3, 3], noise=noise,
                               rotation_noise=rotation_noise, force=tuple(f),
                               moment=None if mo is None else tuple(mo), q=q, wrench=w, outliers=outliers,
                               seed=seed)
    s.write_csv(out)
    truth = {"file": str(out), "measurements": s.measurements.m, "robot": r.name,
             "true_compliance": dict(zip(r.joint_names, s.true_compliance.tolist())),
             "noise_m": noise, "rotation_noise_rad": rotation_noise, "outliers": [i + 1 for i in s.outliers],
             "measured_point_in_tip_m": s.T_tip_point[:3, 3].tolist()}
    if json_out:
        print_json(truth)
        return
    if point_note:
        typer.echo(point_note)
    typer.echo(f"wrote {out}: {s.measurements.m} measurements; true joint compliance [urad/(N m)]: "
               + " ".join(f"{c * 1e6:.4g}" for c in s.true_compliance)
               + f"; identify with --tool \"{' '.join(f'{v:.4g}' for v in s.T_tip_point[:3, 3])}\"")
