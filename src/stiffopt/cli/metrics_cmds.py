"""Metric commands: ``stiffopt metrics`` (list installed metrics) and ``stiffopt evaluate``."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Annotated, Any, Optional

import numpy as np
import typer

from .. import plugins
from ..configfile import read_yaml_file, safe_load
from ..errors import ConfigError, FileFormatError, InputError
from ..metrics import Metric, get_metric
from ..metrics.uncertainty import EXPECTATION_METRICS, with_compliance_uncertainty
from ..process import Process, tolerance_from_spec, wrench_from_spec
from ..verdict import verdict
from ._app import app
from ._common import (WRENCH_AXES, WRENCH_HELP, StiffnessOpt, with_stiffness, BaseOpt, PackageDirOpt, TipOpt, parse_vector, print_json,
                      joint_compliance_option, load_cli_robot, singular_warning, six_numbers, tool_from_xyz_rpy)


# --- helpers --------------------------------------------------------------------------------------
def _scalar(text: str) -> Any:
    try:
        return float(text)
    except ValueError:
        return text


def parse_inline_spec(text: str, option: str, *, name_key: str = "type") -> dict:
    """Parse ``"cylinder radius=0.5e-3 length=5e-3"`` or a YAML flow mapping ``"{type: ...}"``.

    Values with commas become lists of numbers (``force=0,0,-50``); the first bare word is the
    ``name_key`` (the type, or the metric name).
    """
    s = text.strip()
    if not s:
        raise InputError(f"{option} is empty; give e.g. 'cylinder radius=0.5e-3 length=5e-3'")
    if s[0] in "{[":
        try:  # one line; duplicate keys, deep nesting, huge ints refused
            data = safe_load(s, option)
        except FileFormatError as exc:
            raise InputError(f"{option} is not a valid YAML mapping: "
                             f"{str(exc).partition(': malformed YAML')[2].lstrip(': ')}") from None
        if not isinstance(data, (dict, list)):
            raise InputError(f"{option} must be a mapping, got {s!r}")
        return data
    out: dict[str, Any] = {}
    for k, tok in enumerate(s.replace(";", " ").split()):
        if "=" not in tok:
            if k == 0:
                out[name_key] = tok
                continue
            raise InputError(f"{option}: expected key=value after {out.get(name_key, '')!r}, got {tok!r}")
        key, _, val = tok.partition("=")
        if not key or not val:
            raise InputError(f"{option}: expected key=value, got {tok!r}")
        out[key] = [_scalar(v) for v in val.split(",") if v] if "," in val else _scalar(val)
    return out


def _read_yaml(path: Path, what: str) -> Any:
    return read_yaml_file(path, f"{what} file", f"{what} file {str(path)!r} is not valid YAML")


def read_q_file(path: Path, robot) -> np.ndarray:
    """Joint configurations from a CSV file: one configuration per row, n columns (rad).

    An optional header row of joint names selects and orders the columns; ``#`` starts a comment.
    """
    if not path.is_file():
        raise FileFormatError(f"--q-file {str(path)!r} does not exist")
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError:
        raise FileFormatError(f"--q-file {str(path)!r} is not a text CSV file") from None
    rows, order, ncol = [], None, robot.n
    for ln, line in enumerate(lines, 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        cells = [c.strip() for c in line.replace(";", ",").split(",")]
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            if not rows and order is None:
                unknown = [c for c in cells if c not in robot.joint_names]
                if unknown:
                    raise FileFormatError(
                        f"--q-file {str(path)!r} line {ln}: header names {unknown[0]!r} is not a joint of "
                        f"{robot.name} (joints: {', '.join(robot.joint_names)})"
                    ) from None
                order = [cells.index(j) if j in cells else -1 for j in robot.joint_names]
                if -1 in order:
                    missing = robot.joint_names[order.index(-1)]
                    raise FileFormatError(f"--q-file {str(path)!r}: header lacks joint {missing!r}") from None
                ncol = len(cells)
                continue
            raise FileFormatError(f"--q-file {str(path)!r} line {ln}: not numbers: {line!r}") from None
        if len(vals) != ncol:
            raise FileFormatError(
                f"--q-file {str(path)!r} line {ln}: {len(vals)} values, expected {ncol} (one per joint)"
            )
        rows.append([vals[i] for i in order] if order else vals)
    if not rows:
        raise FileFormatError(f"--q-file {str(path)!r} has no configurations")
    q = np.array(rows, dtype=float)
    if not np.all(np.isfinite(q)):
        raise FileFormatError(f"--q-file {str(path)!r} contains NaN or inf")
    return q


def build_process(process: str | None, tolerance: str | None, wrench: str | None):
    """A Process from ``--process`` (YAML file or installed process name) and/or inline parts."""
    base = None
    if process is not None:
        p = Path(process)
        if p.suffix.lower() in (".yaml", ".yml", ".json") or p.exists():
            data = _read_yaml(p, "--process")
            if data is None:
                raise ConfigError(f"--process file {str(p)!r} is empty")
            if isinstance(data, dict) and "process" in data:  # e.g. a task file: use its process
                data = data["process"]
            base = Process.from_spec(data)
        else:
            spec = parse_inline_spec(process, "--process")
            base = Process.from_spec(spec, path="--process")
    T = base.tolerance if base else None
    W = base.wrench if base else None
    if tolerance is not None:
        T = tolerance_from_spec(parse_inline_spec(tolerance, "--tolerance"), "--tolerance")
    if wrench is not None:
        F = six_numbers(wrench)  # the same six-number form as everywhere: a fixed wrench
        spec = ({"type": "fixed", "force": F[:3].tolist(), "moment": F[3:].tolist()} if F is not None
                else parse_inline_spec(wrench, "--wrench"))
        W = wrench_from_spec(spec, "--wrench")
    return Process(T, W, name=base.name if base else "")


def _metric_rows() -> tuple[list[dict], list[str]]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        loaded = plugins.METRICS.load_all()  # looked up now: the registry may be replaced
    rows = []
    for name, obj in loaded.items():
        cls = obj if isinstance(obj, type) else type(obj)
        if not issubclass(cls, Metric):
            rows.append({"name": name, "better": None, "description": f"(not a Metric: {cls.__name__})",
                         "requires": None, "scalar": None, "unit": "", "source": cls.__module__})
            continue
        rows.append({"name": name, "better": cls.better, "description": cls.description,
                     "requires": cls.requirements(), "scalar": cls.scalar, "unit": cls.unit,
                     "source": cls.__module__.split(".")[0]})
    return rows, [str(w.message) for w in caught]


def _needs(req: dict | None) -> str:
    if not req:
        return "?"
    parts = []
    if req["tolerance"]:
        parts.append("tolerance")
    if req["wrench"]:
        parts.append("wrench: " + "/".join(req["wrench"]))
    if req["linear"]:
        parts.append("linear model")
    return ", ".join(parts) or "-"


# --- commands -------------------------------------------------------------------------------------
@app.command("metrics")
def metrics_cmd(json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False) -> None:
    """List the installed metrics (entry points 'stiffopt.metrics'), what each needs and whether
    lower or higher is better."""
    rows, warns = _metric_rows()
    for w in warns:
        typer.echo(f"warning: {w}", err=True)
    if json_out:
        print_json(rows)
        return
    from rich.console import Console  # rich only for tables: not for --json
    from rich.markup import escape
    from rich.table import Table

    t = Table(title="installed metrics (unit 1 = dimensionless)", title_justify="left")
    for c in ("name", "better", "unit", "needs", "from"):
        t.add_column(c, overflow="fold", no_wrap=c == "name")
    for r in rows:
        better = r["better"] or "?"
        if r["scalar"] is False:
            better = "report"
        t.add_row(escape(r["name"]), better, escape(r.get("unit") or "1"), escape(_needs(r["requires"])),
                  escape(r["source"]))
    con = Console(width=min(Console().width, 80))
    con.print(t)
    for r in rows:
        con.print(f"[bold]{escape(r['name'])}[/]: {escape(r['description'])}")


@app.command("evaluate")
def evaluate_cmd(
    robot: Annotated[str, typer.Option("--robot", "-r", help="Installed robot name or URDF path.")] = "iiwa14",
    q: Annotated[Optional[list[str]], typer.Option("--q", help="Joint configuration, n numbers (rad); repeatable.")] = None,
    q_file: Annotated[Optional[Path], typer.Option("--q-file", help="CSV of configurations (one per row, rad).")] = None,
    deg: Annotated[bool, typer.Option("--deg", help="--q and --q-file are in degrees.")] = False,
    process: Annotated[Optional[str], typer.Option("--process", "-p", help="Process YAML file, or an installed process name (e.g. drilling).")] = None,
    tolerance: Annotated[Optional[str], typer.Option("--tolerance", help="e.g. 'cylinder radius=0.5e-3 length=5e-3' (overrides the process).")] = None,
    wrench: Annotated[Optional[str], typer.Option("--wrench", help=WRENCH_HELP)] = None,
    metric: Annotated[Optional[list[str]], typer.Option("--metric", "-m", help="Metric name with optional params ('screw_compliance screw=0,0,1,0,0,0'); repeatable. Default: tolerance.")] = None,
    level: Annotated[float, typer.Option("--level", help="Required probability for probability_within's verdict (P >= level).")] = 0.95,
    tool_xyz: Annotated[Optional[str], typer.Option("--tool-xyz", help="TCP offset in the flange frame (m).")] = None,
    tool_rpy: Annotated[Optional[str], typer.Option("--tool-rpy", help="TCP rotation in the flange frame (rad).")] = None,
    joint_compliance: Annotated[Optional[str], typer.Option(
        "--joint-compliance", help="Joint compliances, rad/(N m): n numbers, or a compliance YAML file (one with "
                                   "a covariance, from identify-cartesian, adds P(within) and E[m^2] with the "
                                   "compliance uncertainty).")] = None,
    tip: TipOpt = None,
    base: BaseOpt = None,
    package_dir: PackageDirOpt = None,
    stiffness: StiffnessOpt = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Compute metrics for joint configurations and a process (tolerance + wrench at the TCP, TCP
    axes). The tolerance metric's verdict: m <= 1 is within tolerance (thesis eq. 3.11);
    probability_within: P >= --level (eq. C.24). Configurations near a singularity are flagged."""
    if not 0 < level < 1:
        raise InputError(f"--level must be between 0 and 1, got {level}")
    metric = metric or ["tolerance"]
    r = load_cli_robot(robot, tip=tip, base=base, package_dirs=package_dir, geometry=False,
                       tool=tool_from_xyz_rpy(tool_xyz, tool_rpy), joint_compliance=joint_compliance_option(joint_compliance))
    r = with_stiffness(r, stiffness)
    qs = [parse_vector(t, "--q", r.n, deg=deg) for t in (q or [])]
    Q = np.array(qs, dtype=float).reshape(-1, r.n)
    if q_file is not None:
        Qf = read_q_file(q_file, r)
        Q = np.concatenate([Q, np.deg2rad(Qf) if deg else Qf], axis=0)
    if Q.shape[0] == 0:
        raise InputError("give joint configurations with --q or --q-file")
    r.check_q(Q)
    proc = build_process(process, tolerance, wrench)
    built = []
    for text in metric:
        spec = parse_inline_spec(text, "--metric", name_key="name")
        if not isinstance(spec, dict) or "name" not in spec:
            raise InputError(f"--metric needs a metric name first, got {text!r}")
        name = str(spec.pop("name"))
        m = get_metric(name, **spec)
        m.check_compatible(r, proc)
        built.append(m)
    values = {m.name: np.asarray(m.evaluate(r, Q, proc)) for m in built}
    relative = r.compliance_basis != "given"  # placeholder or assumed: no verdict (as optimise)

    with_unc = {}
    if r.joint_compliance_covariance is not None and not relative:
        for m in built:
            if m.name in EXPECTATION_METRICS:
                with_unc[m.name] = np.asarray(with_compliance_uncertainty(m, r, Q, proc, check=False))
    warns = singular_warning(r, Q)
    for w in warns:
        typer.echo(w, err=True)

    def within(name, v):
        if relative:
            return None
        vd = verdict(name, None if np.ndim(v) else float(v), level)
        return None if vd is None else vd.within

    if json_out:
        print_json({
            "robot": r.name, "joint_names": list(r.joint_names), "point": "tcp", "axes": "tcp",
            "wrench_axes": WRENCH_AXES, "process": proc.to_spec()["process"], "required_probability": level,
            "stiffness_model": r.stiffness_model.describe(),
            "compliance_basis": r.compliance_basis, "relative_ranking_only": relative,
            "metrics": [{"name": m.name, "better": m.better, "unit": m.unit or "dimensionless",
                         "params": m.params(), "scalar": m.scalar} for m in built],
            "configurations": [{"q": Q[k], "metrics": {n: v[k] for n, v in values.items()},
                                "within": {n: within(n, v[k]) for n, v in values.items()
                                           if within(n, v[k]) is not None},
                                "with_compliance_uncertainty": {n: v[k] for n, v in with_unc.items()},
                                "near_singular": any(w.startswith(f"warning: configuration #{k} ") for w in warns)}
                               for k in range(Q.shape[0])],
        })
        return
    from rich.console import Console  # rich only for tables: not for --json
    from rich.markup import escape
    from rich.table import Table

    t = Table(title=escape(f"metrics for {r.name} (TCP point, TCP axes; wrench {WRENCH_AXES})"),
              title_justify="left")
    near = {k for k in range(Q.shape[0]) if any(w.startswith(f"warning: configuration #{k} ") for w in warns)}
    for c, just in (("#", "right"), ("q [deg]", "left"), ("metric", "left"), ("unit", "left"),
                    ("value", "right"), ("verdict", "left")):
        t.add_column(escape(c), justify=just, overflow="fold", no_wrap=c == "metric",
                     max_width=12 if c == "unit" else None)
    for k in range(Q.shape[0]):
        for i, m in enumerate(built):
            v = values[m.name][k]
            w = within(m.name, v)
            t.add_row(f"{k}{'*' if k in near else ''}" if i == 0 else "",
                      " ".join(f"{x:.1f}" for x in np.degrees(Q[k])) if i == 0 else "",
                      escape(m.name), escape(m.unit or "1"),
                      (np.array2string(v, precision=3) if np.ndim(v) else f"{float(v):.4g}")
                      + (f" ({float(with_unc[m.name][k]):.4g} with c uncertainty)" if m.name in with_unc else ""),
                      "-" if w is None else ("within" if w else "NOT within"))
    con = Console(width=80)
    con.print(t)
    req = [f"{m.name}: {'m <= 1 within tolerance' if m.name == 'tolerance' else f'P >= {level:g}'}"
           for m in built if m.name in ("tolerance", "probability_within")]
    notes = ["unit 1 = dimensionless", r.stiffness_model.summary()] + req + (["* near a singularity"] if warns else [])
    con.print("; ".join(notes))
    if relative:
        con.print("[bold]relative ranking only[/bold]: joint compliances "
                  + ("are a placeholder (none given)" if r.compliance_basis == "placeholder" else "assumed")
                  + "; metric values are not the real robot's, no verdict")
    if with_unc:
        con.print("with c uncertainty: the expectation also over the identified joint compliances ~ N(c, covariance of "
                  "the compliance file), 1024 Sobol samples")
