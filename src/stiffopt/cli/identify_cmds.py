"""Joint-log identification and validation commands: ``identify`` and ``synthetic-log`` (thesis
section 5), ``validate`` and ``tracking-error`` (section 6). The tracker identification commands are
in :mod:`stiffopt.cli.tracker_cmds`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from ..configfile import read_yaml_file
from ..errors import ConfigError, InputError
from ..identify.joint_logs import identify, plot_identification
from ..identify.validation import plot_validation, read_drilling_log, read_samples, tracking_error, validate
from ..process import Process
from ._app import app
from ._common import BaseOpt, PackageDirOpt, TipOpt, load_cli_robot, print_json, tool_from_xyz_rpy, unit_table


@app.command("identify")
def identify_cmd(
    log: Annotated[Path, typer.Argument(help="Loading log (CSV; Parquet with pyarrow): time, q_cmd_j, "
                                             "q_msr_j, tau_ext_j for j = 1..n.")],
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="Compliance YAML file to write.")] = None,
    robot: Annotated[str, typer.Option("--robot", "-r", help="Robot (joint names, torque limits).")] = "iiwa14",
    fraction: Annotated[float, typer.Option(help="Share of loading points below the line (thesis 0.9).")] = 0.9,
    rest_time: Annotated[float, typer.Option("--rest-time", help="Rest needed in total (quiet stretches anywhere "
                                                                 "in the log give the torque offset), s.")] = 1.0,
    estimator: Annotated[str, typer.Option("--estimator", help="Value written to --out: thesis (90 % line, "
                                                               "section 5.4) or noise-corrected (SIMEX).")] = "thesis",
    drop_nan: Annotated[bool, typer.Option("--drop-nan", help="Drop NaN samples (flagged) instead of failing.")] = False,
    fill_from_robot: Annotated[bool, typer.Option(
        "--fill-from-robot", help="Write the robot model's value for joints that could not be identified.")] = False,
    plots: Annotated[Optional[Path], typer.Option("--plots", help="Folder for figures 5.1 and 5.2/D.1 (PNG, SVG).")] = None,
    tip: TipOpt = None,
    base: BaseOpt = None,
    package_dir: PackageDirOpt = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Loading compliance per joint from a hand-loading log (thesis section 5.4, table 5.1).

    The line through the origin with --fraction of the loading-phase points below it. Joints that
    were never loaded, or that cannot be identified, stop the command (exit 2) before --out is
    written, unless --fill-from-robot is given. Flags: not_loaded, low_torque (< 20 % of the
    limit), few_cycles, one_direction, few_points, non_positive, not_at_rest, nan_dropped.
    The gravity offset is the torque of the quiet stretches wherever they are (the log may start or
    end under load). Both the thesis' value and the noise-corrected one (with the estimated noise
    bias of the thesis' value) are printed.
    """
    r = load_cli_robot(robot, tip=tip, base=base, package_dirs=package_dir, geometry=False)
    if out is not None and not Path(out).parent.is_dir():
        raise InputError(f"--out {str(out)!r}: folder {str(Path(out).parent)!r} does not exist")
    if out is not None and Path(out).is_dir():
        raise InputError(f"--out {str(out)!r} is a folder; give the compliance YAML file to write")
    if plots is not None and Path(plots).exists() and not Path(plots).is_dir():
        raise InputError(f"--plots {str(plots)!r} is a file; give a folder for the figures")
    if estimator not in ("thesis", "noise-corrected"):
        raise InputError(f"--estimator must be thesis or noise-corrected, got {estimator!r}")
    est = "thesis" if estimator == "thesis" else "noise_corrected"
    res = identify(log, r, fraction=fraction, rest_time=rest_time, nan="drop" if drop_nan else "error")
    files = plot_identification(res, plots) if plots is not None else []
    fill = dict(zip(r.joint_names, map(float, r.joint_compliance))) if fill_from_robot else None
    complete = not res.missing or fill_from_robot
    if out is not None and complete:
        res.write(out, fill=fill, estimator=est)
    if json_out:
        print_json({"log": str(log), "robot": r.name, "fraction": fraction, "estimator": est,
                    "out": str(out) if out is not None and complete else None,
                    "joints": res.table(), "plots": [str(f) for f in files]})
    else:
        t = unit_table(f"loading compliance (thesis table 5.1), {log.name}, {fraction:.0%} below the line",
                       ("joint", "max torque [N m]", "limit [N m]", "min stiffness [kN m/rad]",
                        "max compliance [urad/(N m)]", "noise-corrected [urad/(N m)]", "noise bias",
                        "cycles (+/-)", "points", "flags"))
        for j in res.joints:
            nc = j.value("noise_corrected")
            t.add_row(j.name, f"{j.max_torque:.3g}", f"{j.torque_limit:g}" if j.torque_limit else "-",
                      f"{j.stiffness / 1e3:.3g}" if j.identified else "-",
                      f"{j.compliance * 1e6:.3g}" if j.identified else "-",
                      f"{nc * 1e6:.3g}" if np.isfinite(nc) else "-",
                      f"{j.noise_bias / nc:+.1%}" if np.isfinite(nc) and nc > 0 else "-",
                      f"{j.cycles} ({j.cycles_positive}/{j.cycles_negative})", str(j.points),
                      ", ".join(j.flags))
        con = Console()
        con.print(t)
        loaded = [j.name for j in res.joints if j.starts_loaded or j.ends_loaded]
        if loaded:
            con.print(f"under load at the start or end of the log (offset from the rest stretches): {', '.join(loaded)}")
        if out is not None and complete:
            con.print(f"wrote {out} ({estimator} values)")
        for f in files:
            con.print(f"wrote {f}")
    if not complete:
        bad = [j for j in res.joints if not j.identified]
        why = ", ".join(f"{j.name} ({'no rest stretch for the torque offset' if j.rest_stretches == 0 else 'never loaded' if 'not_loaded' in j.flags else 'compliance <= 0'}, "
                        f"max |tau| {j.max_torque:.3g} N m)" for j in bad)
        raise InputError(f"no compliance for joint(s) {why}; "
                         + ("nothing written to --out; " if out is not None else "")
                         + "load them in the log or use --fill-from-robot")


def _load_process(path: Path):
    spec = read_yaml_file(path, "process file", f"process file {path.name} is not valid YAML")
    if not isinstance(spec, dict):
        raise ConfigError(f"process file {path.name} must hold a mapping (process: {{tolerance, wrench}})")
    return Process.from_spec(spec)


@app.command("validate")
def validate_cmd(
    samples: Annotated[Path, typer.Argument(help="Samples CSV: metric value columns and/or joint columns "
                                                 "(robot joint names), performance and group columns.")],
    performance: Annotated[list[str], typer.Option("--performance", "-p", help="Performance column (repeatable).")],
    group: Annotated[Optional[str], typer.Option("--group", "-g", help="Group column, e.g. workpiece position.")] = None,
    metric: Annotated[Optional[list[str]], typer.Option("--metric", "-m", help="Metric column (repeatable); default every other numeric column.")] = None,
    exclude: Annotated[Optional[list[str]], typer.Option("--exclude", help="Numeric column that is not a metric (repeatable).")] = None,
    label: Annotated[Optional[list[str]], typer.Option("--label", help="Label column (identifies samples; never ranked; repeatable). Integer columns named like ids (number, position, sample, ...) are labels anyway.")] = None,
    robot: Annotated[str, typer.Option("--robot", "-r", help="Robot for joint columns.")] = "iiwa14",
    process: Annotated[Optional[Path], typer.Option("--process", help="Process YAML (tolerance, wrench): compute every installed metric from joint columns.")] = None,
    tool_xyz: Annotated[Optional[str], typer.Option("--tool-xyz", help="TCP offset in the flange frame (m).")] = None,
    tool_rpy: Annotated[Optional[str], typer.Option("--tool-rpy", help="TCP rotation in the flange frame (rad).")] = None,
    n_boot: Annotated[int, typer.Option("--boot", help="Bootstrap resamples.")] = 2000,
    confidence: Annotated[float, typer.Option(help="Confidence level of the interval.")] = 0.95,
    seed: Annotated[int, typer.Option(help="Bootstrap seed.")] = 0,
    plots: Annotated[Optional[Path], typer.Option("--plots", help="Folder for figures 6.8, 6.9, F.1 (PNG, SVG).")] = None,
    tip: TipOpt = None,
    base: BaseOpt = None,
    package_dir: PackageDirOpt = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Spearman rank correlation of each metric with each performance measure (thesis table 6.1),
    with a bootstrap confidence interval and the p-value, overall and per --group."""
    vals = read_samples(samples)
    r = load_cli_robot(robot, tip=tip, base=base, package_dirs=package_dir, geometry=False,
                       tool=tool_from_xyz_rpy(tool_xyz, tool_rpy))  # joint columns
    proc = None
    if process is not None:
        missing = [c for c in r.joint_names if c not in vals]
        if missing:
                raise InputError(f"--process needs joint columns {', '.join(r.joint_names)}; {samples.name} lacks "
                             f"{', '.join(missing)}")
        proc = _load_process(process)
    res = validate(vals, performance, group=group, metrics=metric, exclude=exclude or (), robot=r,
                   process=proc, n_boot=n_boot, confidence=confidence, seed=seed, labels=label or ())
    files = plot_validation(res, plots) if plots is not None else []
    if json_out:
        d = res.to_dict()
        d["samples_file"] = str(samples)
        d["plots"] = [str(f) for f in files]
        print_json(d)
        return
    con = Console()
    t = Table(title=f"Spearman rank correlation with performance (thesis table 6.1), {samples.name}, "
                    f"n = {len(next(iter(res.values.values())))}")
    t.add_column("metric")
    for perf in res.performances:
        t.add_column(escape(f"{perf}: rho [{res.overall()[0].confidence:.0%} CI] (p)"), justify="right")
    for met in res.metrics:
        cells = []
        for perf in res.performances:
            c = res.get(met, perf)
            cells.append(f"[{c.flag}]" if c.flag else f"{c.rho:.2f} [{c.ci_low:.2f}, {c.ci_high:.2f}] ({c.p_value:.2g})")
        t.add_row(met + (f" ({res.better[met]} is better)" if met in res.better else ""), *cells)
    con.print(t)
    if res.labels:
        con.print(f"label columns (not ranked): {', '.join(res.labels)}")
    if res.group:
        flagged = [c for c in res.correlations if c.group is not None and c.flag]
        con.print(f"per-{res.group} correlations: {sum(c.group is not None for c in res.correlations) - len(flagged)}"
                  f" computed, {len(flagged)} flagged (see --json)")
    for k, why in res.skipped.items():
        con.print(f"skipped metric {k}: {why}")
    for f in files:
        con.print(f"wrote {f}")


@app.command("tracking-error")
def tracking_error_cmd(
    log: Annotated[Path, typer.Argument(help="Drilling log CSV: time, optional hole, q_cmd_j (desired), q_msr_j (actual).")],
    robot: Annotated[str, typer.Option("--robot", "-r", help="Installed robot name or URDF path.")] = "iiwa14",
    tool_xyz: Annotated[Optional[str], typer.Option("--tool-xyz", help="Drill tip in the flange frame (m).")] = None,
    tool_rpy: Annotated[Optional[str], typer.Option("--tool-rpy", help="Tool rotation in the flange frame (rad).")] = None,
    percentile: Annotated[float, typer.Option(help="Per-hole percentile (thesis 90).")] = 90.0,
    tip: TipOpt = None,
    base: BaseOpt = None,
    package_dir: PackageDirOpt = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Lateral offset from the drill axis and perpendicularity error per hole (thesis section 6.6.1)."""
    r = load_cli_robot(robot, tip=tip, base=base, package_dirs=package_dir, geometry=False,
                       tool=tool_from_xyz_rpy(tool_xyz, tool_rpy))
    t, hole, qd, qa = read_drilling_log(log, r.n)
    te = tracking_error(r, qd, qa, hole=hole, time=t, percentile=percentile)
    if json_out:
        print_json({"log": str(log), "robot": r.name, "percentile": percentile, "holes": te.holes})
        return
    p = f"p{percentile:g}"
    tab = unit_table(f"tracking error per hole (thesis 6.6.1), {log.name}",
                     ("hole", "samples", f"lateral {p} [um]", f"perpendicularity {p} [mrad]", "lateral max [um]"))
    for h in te.holes:
        tab.add_row(str(h["hole"]), str(h["samples"]), f"{h[f'lateral_{p}'] * 1e6:.4g}",
                    f"{h[f'perpendicularity_{p}'] * 1e3:.4g}", f"{h['lateral_max'] * 1e6:.4g}")
    Console().print(tab)


@app.command("synthetic-log")
def synthetic_log_cmd(
    out: Annotated[Path, typer.Argument(help="CSV file to write (the `identify` input format).")],
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    pulses: Annotated[int, typer.Option(help="Number of hand loads.")] = 16,
    rate: Annotated[float, typer.Option(help="Sample rate, Hz.")] = 200.0,
    starts_loaded: Annotated[bool, typer.Option("--starts-loaded", help="Begin halfway up the first load.")] = False,
    ends_loaded: Annotated[bool, typer.Option("--ends-loaded", help="End halfway up the last load.")] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print the ground truth as JSON.")] = False,
) -> None:
    """Write a synthetic iiwa14 loading log (PI joint controllers with inertia under hand loads) and
    print its true loading compliances, to try `stiffopt identify` on."""
    from ..identify.synthetic_log import synthetic_log  # scipy (signal, linalg): only for this command

    s = synthetic_log(seed=seed, n_pulses=pulses, rate=rate, starts_loaded=starts_loaded, ends_loaded=ends_loaded)
    s.write_csv(out)
    truth = {"file": str(out), "samples": int(s.time.size), "loads": len(s.pulses),
             "true_compliance": s.true_compliance, "proportional_compliance": s.proportional_compliance,
             "torque_offset": s.torque_offset}
    if json_out:
        print_json(truth)
        return
    typer.echo(f"wrote {out}: {s.time.size} samples, {len(s.pulses)} loads; true loading compliance "
               f"[urad/(N m)]: " + " ".join(f"{c * 1e6:.4g}" for c in s.true_compliance))
