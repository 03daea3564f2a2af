"""``stiffopt plot``: write the publication figures as PNG or SVG."""

from __future__ import annotations

from typing import Annotated, Optional

import numpy as np
import typer

from ..errors import InputError
from ..figures import compliance_ellipsoid_figure, deflection_figure, save_figure, tolerance_2d_figure
from ..figures._common import check_out_path
from ..screw import frame_change
from ..viewer._compute import cylinder_tolerance_matrix
from ._app import app
from ._common import BaseOpt, PackageDirOpt, TipOpt, check_q, load_cli_robot, parse_vector, tool_from_xyz_rpy

plot_app = typer.Typer(help="Write figures (PNG or SVG, chosen by the --out suffix).",
                       no_args_is_help=True)
app.add_typer(plot_app, name="plot")

OutOpt = Annotated[str, typer.Option("--out", "-o", help="Output file, .png or .svg.")]
RobotOpt = Annotated[str, typer.Option("--robot", "-r", help="Installed robot name or URDF path.")]
QOpt = Annotated[Optional[str], typer.Option("--q", help="Joint configuration, n numbers (rad; degrees with --deg).")]
DegOpt = Annotated[bool, typer.Option("--deg", help="--q is in degrees.")]
ToolXyz = Annotated[Optional[str], typer.Option("--tool-xyz", help="TCP offset in the flange frame (m).")]
ToolRpy = Annotated[Optional[str], typer.Option("--tool-rpy", help="TCP rotation in the flange frame (rad).")]


def _robot_q(robot: str, q: str | None, deg: bool, tool_xyz, tool_rpy, tip=None, base=None, package_dir=None):
    r = load_cli_robot(robot, tip=tip, base=base, package_dirs=package_dir,
                       tool=tool_from_xyz_rpy(tool_xyz, tool_rpy))
    qv = parse_vector(q, "--q", r.n, deg=deg)
    if qv is None:
        qv = r.display_q  # not q = 0: the stretched arm is singular
    check_q(r, qv, deg)
    return r, qv


def _positive(value: float, name: str, unit: str) -> float:
    if not np.isfinite(value) or value <= 0:
        raise InputError(f"{name} = {value!r} {unit}; must be > 0")
    if not 1e-12 <= value <= 1e6:  # 1/value^2 would underflow or overflow
        raise InputError(f"{name} = {value!r} {unit}; must be in [1e-12, 1e6]")
    return value


@plot_app.command("tolerance")
def plot_tolerance(
    out: OutOpt,
    eps: Annotated[float, typer.Option("--eps", help="Lateral tolerance epsilon (m).")] = 500e-6,
    length: Annotated[float, typer.Option("--length", help="Drill length l between the checked points (m).")] = 10e-3,
) -> None:
    """Figure 3.2: the 2-D drilling tolerance, limits A and B and their combined ellipse (eq. 3.10)."""
    check_out_path(out)
    _positive(eps, "--eps", "m")
    _positive(length, "--length", "m")
    p = save_figure(tolerance_2d_figure(eps, length), out)
    typer.echo(f"wrote {p}")


@plot_app.command("deflection")
def plot_deflection(
    out: OutOpt,
    robot: RobotOpt = "iiwa14",
    q: QOpt = None,
    deg: DegOpt = False,
    wrench: Annotated[str, typer.Option("--wrench", help="Wrench at the TCP, base axes: Fx Fy Fz Mx My Mz (N, N m).")] = "0 0 -50 0 0 0",
    scale: Annotated[Optional[float], typer.Option("--scale", help="Exaggeration of the deflection (default: automatic).")] = None,
    views: Annotated[str, typer.Option("--views", help="Comma-separated views: side, front, top.")] = "side,top",
    tool_xyz: ToolXyz = None,
    tool_rpy: ToolRpy = None,
    tip: TipOpt = None,
    base: BaseOpt = None,
    package_dir: PackageDirOpt = None,
) -> None:
    """Robot links at q and the exaggerated deflected shape q + scale C_q J^T F (eq. B.6)."""
    check_out_path(out)
    r, qv = _robot_q(robot, q, deg, tool_xyz, tool_rpy, tip, base, package_dir)
    F = parse_vector(wrench, "--wrench", 6)
    if scale is not None:
        _positive(scale, "--scale", "")
    v = [s.strip() for s in views.split(",") if s.strip()]
    p = save_figure(deflection_figure(r, qv, F, scale=scale, views=v), out)
    typer.echo(f"wrote {p}")


@plot_app.command("ellipsoid")
def plot_ellipsoid(
    out: OutOpt,
    robot: RobotOpt = "iiwa14",
    q: QOpt = None,
    deg: DegOpt = False,
    force: Annotated[float, typer.Option("--force", help="Force magnitude for the deflection ellipsoid (N).")] = 50.0,
    axes: Annotated[str, typer.Option("--axes", help="Axes of the projections: tcp or base.")] = "tcp",
    tolerance_radius: Annotated[Optional[float], typer.Option("--tolerance-radius", help="Cylinder tolerance radius (m), eq. C.17.")] = 0.5e-3,
    tolerance_length: Annotated[float, typer.Option("--tolerance-length", help="Cylinder tolerance length (m).")] = 5e-3,
    no_tolerance: Annotated[bool, typer.Option("--no-tolerance", help="Do not draw the tolerance.")] = False,
    tool_xyz: ToolXyz = None,
    tool_rpy: ToolRpy = None,
    tip: TipOpt = None,
    base: BaseOpt = None,
    package_dir: PackageDirOpt = None,
) -> None:
    """Three projections of the translational compliance ellipsoid at the TCP, with the tolerance."""
    check_out_path(out)
    if axes not in ("tcp", "base"):
        raise InputError(f"--axes must be 'tcp' or 'base', got {axes!r}")
    _positive(force, "--force", "N")
    r, qv = _robot_q(robot, q, deg, tool_xyz, tool_rpy, tip, base, package_dir)
    C = r.compliance(qv, axes=axes)
    T = None
    if not no_tolerance and tolerance_radius is not None:
        T = cylinder_tolerance_matrix(tolerance_radius, tolerance_length)  # TCP axes
        if axes == "base":
            R = r.fk(qv)[:3, :3]
            Ad = frame_change(R)  # diag(R, R), eq. A.17
            T = Ad @ T @ Ad.T  # same point, base axes: x_tcp = R^T x_base
    p = save_figure(compliance_ellipsoid_figure(C, T, force=force, axes_name=axes), out)
    typer.echo(f"wrote {p}")
