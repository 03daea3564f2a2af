"""Helpers shared by the CLI command modules: parsing vectors, poses and printing data."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated, Any, Optional

import numpy as np
import typer

from .. import load_robot
from ..errors import InputError, JointLimitError, ShapeError
from ..fileio import json_dumps, to_jsonable  # noqa: F401  (to_jsonable: the one JSON converter, re-exported)
from ..geometry import pose_from_xyz_rpy
from ..verdict import DEFAULT_LEVEL, verdict


#: the largest magnitude each vector option may hold (SI units): beyond it no robot cell is that
#: big or loaded that hard, and the arithmetic downstream would overflow to inf/NaN
BOUNDS = {"--wrench": (1e7, "N and N m"), "--tool-xyz": (100.0, "m"), "--tool": (100.0, "m")}


def parse_vector(text: str | None, name: str, n: int | None = None, *, deg: bool = False) -> np.ndarray | None:
    """Parse ``"0 0.5 0"`` or ``"0,0.5,0"`` (or JSON ``[...]``) into floats; degrees -> rad if ``deg``.
    Options in :data:`BOUNDS` are refused beyond their magnitude."""
    if text is None:
        return None
    parts = [p for p in re.split(r"[\s,;\[\]]+", text.strip()) if p]
    try:
        v = np.array([float(p) for p in parts])
    except ValueError:
        raise InputError(f"{name} must be numbers separated by spaces or commas, got {text!r}") from None
    if n is not None and v.shape != (n,):
        raise ShapeError(f"{name} needs {n} values, got {v.size} ({text!r})")
    if not np.all(np.isfinite(v)):
        raise InputError(f"{name} contains NaN or inf: {text!r}")
    if name in BOUNDS and v.size and float(np.max(np.abs(v))) > BOUNDS[name][0]:
        lim, unit = BOUNDS[name]
        raise InputError(f"{name} = {text!r}: each value must be within +-{lim:g} {unit}")
    return np.deg2rad(v) if deg else v


def tool_from_xyz_rpy(xyz: str | None, rpy: str | None = None) -> np.ndarray | None:
    """``T_flange_tcp`` from ``"x y z"`` (m) and optional ``"roll pitch yaw"`` (rad, URDF order)."""
    if xyz is None and rpy is None:
        return None
    p = parse_vector(xyz, "--tool-xyz", 3) if xyz is not None else np.zeros(3)
    r = parse_vector(rpy, "--tool-rpy", 3) if rpy is not None else np.zeros(3)
    return pose_from_xyz_rpy(p, r)


def print_json(obj: Any) -> None:
    typer.echo(json_dumps(obj, indent=2))


def check_q(robot, q: np.ndarray, deg: bool, name: str = "--q") -> np.ndarray:
    """``robot.check_q`` for a CLI option; with ``--deg`` the limit error is given in degrees."""
    if not deg:
        return robot.check_q(q, name=name)
    bad = (q < robot.lower - 1e-9) | (q > robot.upper + 1e-9)
    if np.any(bad):
        j = int(np.flatnonzero(bad)[0])
        raise JointLimitError(
            f"{name}[{j}] ({robot.joint_names[j]}) = {np.rad2deg(q[j]):.6g} deg is outside the joint "
            f"limits [{np.rad2deg(robot.lower[j]):.6g}, {np.rad2deg(robot.upper[j]):.6g}] deg")
    return robot.check_q(q, name=name)


# ---------------------------------------------------------------------- robot options
# every command that takes --robot also takes --tip, --base and --package-dir (docs/robots.md)
TipOpt = Annotated[Optional[str], typer.Option(
    "--tip", help="Link that ends the chain (default: the robot's flange / deepest link).")]
BaseOpt = Annotated[Optional[str], typer.Option(
    "--base", help="Link the chain starts from; results are in its frame (default: the root link).")]
PackageDirOpt = Annotated[Optional[list[str]], typer.Option(
    "--package-dir", help="Folder searched first for package:// meshes and $(find PKG) (repeatable).")]


def load_cli_robot(robot: str, *, tip: str | None = None, base: str | None = None,
                   package_dirs: list[str] | None = None, tool=None, joint_compliance=None,
                   geometry: bool = True):
    """``stiffopt.load_robot`` for the CLI options ``--robot/--tip/--base/--package-dir``; mesh
    and compliance warnings print as one ``warning: ...`` line each on stderr (the CLI's warning
    handler, :func:`stiffopt.cli.main`), also when loading then fails."""
    return load_robot(robot, tool=tool, joint_compliance=joint_compliance, tip=tip, base=base,
                      package_dirs=list(package_dirs or ()), geometry=geometry)


def joint_compliance_option(text: str | None):
    """``--joint-compliance``: a compliance YAML file, or numbers (rad/(N m)) in joint order."""
    if text is None:
        return None
    if Path(text).suffix.lower() in (".yaml", ".yml") or Path(text).is_file():
        return Path(text)
    return list(parse_vector(text, "--joint-compliance"))


#: the wrench convention of every command and config: at the TCP, in TCP axes
WRENCH_AXES = "TCP point, TCP axes"
WRENCH_HELP = ("Process wrench at the TCP in TCP axes: six numbers 'Fx Fy Fz Mx My Mz' (N, N m), or "
               "a model, e.g. 'gaussian mean=0,0,-50,0,0,0 std=0,0,5,0,0,0' or 'fixed force=0,0,-50'.")


def six_numbers(text: str | None) -> np.ndarray | None:
    """``text`` as a 6-vector if it is six numbers (spaces/commas, optional brackets), else None."""
    if text is None:
        return None
    parts = [p for p in re.split(r"[\s,;\[\]]+", text.strip()) if p]
    if len(parts) != 6:
        return None
    try:
        v = np.array([float(p) for p in parts])
    except ValueError:
        return None
    if not np.all(np.isfinite(v)):
        raise InputError(f"--wrench contains NaN or inf: {text!r}")
    return v


def singular_warning(robot, Q, margin: float = 0.01) -> list[str]:
    """Warnings for configurations near a singularity: the smallest singular value of the
    geometric Jacobian (TCP point, base axes; m/rad mixed) below ``margin`` (the search's default
    singularity margin). One line per configuration, ``[]`` when none is close."""
    Q = np.asarray(Q, float).reshape(-1, robot.n)
    smin = np.linalg.svd(robot.jacobian(Q, check=False), compute_uv=False)[..., -1]
    return [f"warning: configuration #{k} is near a singularity (smallest singular value of the "
            f"Jacobian {float(smin[k]):.3g} < {margin:g}); metric values there are not meaningful"
            for k in range(Q.shape[0]) if smin[k] < margin]


def verdict_text(name: str, value, level: float | None = None) -> str:
    """``"within"`` / ``"NOT within"`` for metrics with a requirement, else ``""``."""
    v = verdict(name, None if value is None or np.ndim(value) else float(value),
                DEFAULT_LEVEL if level is None else level)
    return "" if v is None else ("within" if v.within else "NOT within")


def unit_table(title: str, columns, justify: str = "right", left=("joint", "name", "metric", "hole")):
    """A rich Table whose titles and headers are literal text (``[unit]`` is not taken for markup)
    and whose header units go on a second line, so that tables fit 80 columns."""
    from rich.markup import escape
    from rich.table import Table

    t = Table(title=escape(title), title_justify="left")
    for c in columns:
        head = c.replace(" [", "\n[", 1) if len(c) > 12 else c
        t.add_column(escape(head), justify="left" if c.split(" ")[0] in left else justify, overflow="fold")
    return t


# ---------------------------------------------------------------------- stiffness model option
StiffnessOpt = Annotated[Optional[str], typer.Option(
    "--stiffness", help="Stiffness model: a name (vjm, extended_vjm) or a YAML file with {model: NAME, ...} (docs/stiffness.md).")]


def with_stiffness(robot, text):
    """``robot`` with the stiffness model of a ``--stiffness`` value (unchanged when None)."""
    if text is None:
        return robot
    from ..config import stiffness_from_option  # the config models (~0.15 s): only with --stiffness

    return robot.with_stiffness_model(stiffness_from_option(text))


# ---------------------------------------------------------------------- gravity options
PayloadOpt = Annotated[Optional[str], typer.Option(
    "--payload", help="Payload at the TCP: 'MASS X Y Z' (kg; centre of mass in the TCP frame, m).")]
MountOpt = Annotated[Optional[str], typer.Option(
    "--mount", help="How the base is mounted (sets gravity): floor (default), ceiling, wall, or 'R P Y' (rad).")]


def with_gravity_options(robot, payload: str | None, mount: str | None, gravity: bool, flag: str):
    """``robot`` with ``--payload`` and ``--mount``; with ``gravity`` the robot must have inertials
    (a one-line ConfigError otherwise). ``--payload``/``--mount`` without the gravity flag is an
    InputError (they would change nothing)."""
    from ..gravity import parse_payload, require_inertials

    if (payload is not None or mount is not None) and not gravity:
        raise InputError(f"--payload and --mount act through gravity: add {flag}")
    if payload is not None:
        robot = robot.with_payload(parse_payload(payload))
    if mount is not None:
        m = mount.strip()
        if m in ("floor", "ceiling", "wall"):
            robot = robot.with_mount(m)
        else:
            try:
                rpy = parse_vector(m, "--mount", 3)
            except InputError:
                raise InputError(f"--mount = {mount!r}; give floor, ceiling, wall or three angles 'R P Y' "
                                 "(rad, URDF rpy of the base in a z-up world)") from None
            robot = robot.with_mount({"rpy": tuple(rpy)})
    if gravity:
        require_inertials(robot, flag)
    return robot
