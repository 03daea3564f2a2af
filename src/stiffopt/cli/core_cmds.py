"""Core commands: robots, compliance, small-angle."""

from __future__ import annotations

import warnings
from typing import Annotated, Optional

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from .. import load_robot, robot_names
from ..errors import InputError
from ..gravity import link_inertials
from ..robots import iiwa14_thesis_max_torque
from ..robots.example_robot_data import available
from ..small_angle import joint_load_table, small_angle_table
from ._app import app
from ._common import (WRENCH_AXES, MountOpt, PayloadOpt, with_gravity_options, StiffnessOpt, with_stiffness, BaseOpt, PackageDirOpt, TipOpt, check_q, load_cli_robot, parse_vector,
                      joint_compliance_option, print_json, singular_warning, tool_from_xyz_rpy, unit_table)

RobotOpt = Annotated[str, typer.Option("--robot", "-r", help="Installed robot name or URDF path.")]


@app.command("robots")
def robots_cmd(json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False) -> None:
    """List the installed robot models (the bundled iiwa14 and, with the optional package
    example-robot-data, its arms: pip install 'stiffopt\\[robots]')."""
    rows = []
    for name in robot_names(available_only=True):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # placeholder-compliance warnings: shown as a column
            r = load_robot(name, geometry=False)
        rows.append({"name": name, "joints": list(r.joint_names), "tip": r.tip, "base": r.base,
                     "joint_compliance": r.joint_compliance.tolist(),
                     "compliance_basis": r.compliance_basis,
                     "moving_mass": float(link_inertials(r)[0].sum()),  # kg; 0: no inertials
                     "source": str(r.urdf_path) if r.urdf_path else ""})
    if json_out:
        print_json(rows)
        return
    t = unit_table("installed robots (n = joints)", ("name", "n", "base", "tip", "joint compliance [urad/(N m)]"),
                   justify="left")
    for r in rows:
        comp = (" ".join(f"{c * 1e6:.0f}" for c in r["joint_compliance"]) if r["compliance_basis"] == "given"
                else "none known (give joint_compliance)")
        t.add_row(r["name"], str(len(r["joints"])), r["base"], r["tip"], comp)
    Console().print(t)
    if not available():
        Console().print("more arms (ur5, ur10, panda, ...): pip install 'stiffopt\\[robots]'")


@app.command("compliance")
def compliance_cmd(
    robot: RobotOpt = "iiwa14",
    q: Annotated[Optional[str], typer.Option(help="Joint configuration, n numbers (rad).")] = None,
    deg: Annotated[bool, typer.Option("--deg", help="--q is in degrees.")] = False,
    wrench: Annotated[Optional[str], typer.Option(help="Wrench at the TCP in TCP axes (as in every command and config): 'Fx Fy Fz Mx My Mz' (N, N m).")] = None,
    axes: Annotated[str, typer.Option(help="Axes of the printed matrix and deflection: base or tcp (the wrench is always in TCP axes).")] = "base",
    tool_xyz: Annotated[Optional[str], typer.Option("--tool-xyz", help="TCP offset in the flange frame (m).")] = None,
    tool_rpy: Annotated[Optional[str], typer.Option("--tool-rpy", help="TCP rotation in the flange frame (rad).")] = None,
    joint_compliance: Annotated[Optional[str], typer.Option(
        "--joint-compliance", help="Joint compliances, rad/(N m): n numbers, or a compliance YAML file.")] = None,
    tip: TipOpt = None,
    base: BaseOpt = None,
    package_dir: PackageDirOpt = None,
    stiffness: StiffnessOpt = None,
    gravity: Annotated[bool, typer.Option("--gravity", help="Add the gravity sag of the arm and its payload (needs link inertials).")] = False,
    payload: PayloadOpt = None,
    mount: MountOpt = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Cartesian compliance C_x = J C_q J^T at the TCP (eq. 2.4), its eigen-decomposition, and the
    deflection dX = C_x F under --wrench (given at the TCP in TCP axes, like every process wrench;
    the deflection is printed in --axes). With --gravity also the gravity torque g(q) and the
    gravity sag dX_g = J C_q (-g(q)) of the arm and --payload (TCP point, base axes), and the total
    with the wrench. Without --q the robot's display configuration is used (and said so)."""
    if axes not in ("base", "tcp"):
        raise InputError(f"--axes must be 'base' or 'tcp', got {axes!r}")
    r = load_cli_robot(robot, tip=tip, base=base, package_dirs=package_dir, geometry=False,
                       tool=tool_from_xyz_rpy(tool_xyz, tool_rpy), joint_compliance=joint_compliance_option(joint_compliance))
    r = with_stiffness(r, stiffness)
    r = with_gravity_options(r, payload, mount, gravity, "--gravity")
    qv = parse_vector(q, "--q", r.n, deg=deg)
    F = parse_vector(wrench, "--wrench", 6)
    default_q = qv is None
    if default_q:
        qv = r.display_q  # not q = 0: the stretched arm is singular
        typer.echo(f"no --q given: using {r.name}'s display configuration q = "
                   f"{np.array2string(np.degrees(qv), precision=1)} deg", err=True)
    check_q(r, qv, deg)
    for w in singular_warning(r, qv):
        typer.echo(w, err=True)
    C = r.compliance(qv, axes=axes)
    w, V = np.linalg.eigh(C)
    T = r.fk(qv)
    out = {"robot": r.name, "joint_names": list(r.joint_names), "q": qv, "q_default": default_q,
           "axes": axes, "point": "tcp", "T_base_tcp": T, "compliance": C,
           "eigenvalues": w, "eigenvectors": V.T,
           "stiffness_model": r.stiffness_model.describe()}
    if F is not None:
        d_tcp = r.compliance(qv, axes="tcp") @ F
        R = T[:3, :3]
        out["wrench"] = F
        out["wrench_axes"] = "tcp"
        out["deflection_tcp"] = d_tcp
        out["deflection"] = d_tcp if axes == "tcp" else np.concatenate([R @ d_tcp[:3], R @ d_tcp[3:]])
    if gravity:
        tau_g = r.gravity_torque(qv)
        d_g = r.gravity_deflection(qv, axes="base")
        d_w = np.zeros(6) if F is None else np.concatenate([R @ d_tcp[:3], R @ d_tcp[3:]])
        out.update({"gravity": r.gravity, "gravity_axes": "base", "gravity_unit": "m/s^2",
                    "payload": None if r.payload is None else r.payload.describe(),
                    "gravity_torque": tau_g, "gravity_torque_unit": "N m (N for prismatic joints); "
                    "the torque that holds the arm (Pinocchio's g(q))",
                    "deflection_gravity": d_g, "deflection_gravity_axes": "base",
                    "deflection_total": d_g + d_w, "deflection_total_axes": "base",
                    "deflection_model": "first order: J C_q (J^T F - g(q)) at q"})
    if json_out:
        print_json(out)
        return
    con = Console()
    con.print(f"[bold]{r.name}[/] q = {np.array2string(qv, precision=4)} rad; TCP at "
              f"{np.array2string(T[:3, 3], precision=4)} m (base frame)")
    con.print(r.stiffness_model.summary())
    con.print(escape(f"C_x at the TCP, {axes} axes  [rows/cols: x y z rx ry rz; blocks m/N (x-x), 1/N "
                     f"(x-r, r-x), rad/(N m) (r-r)]"))
    t = Table(show_header=True)
    labels = ["x", "y", "z", "rx", "ry", "rz"]
    t.add_column("")
    for lab in labels:
        t.add_column(lab, justify="right")
    for i, lab in enumerate(labels):
        t.add_row(lab, *[f"{v:.3g}" for v in C[i]])
    con.print(t)
    e = unit_table(f"eigen-decomposition ({axes} axes; eigenvector components x y z rx ry rz)",
                   ("eigenvalue [mixed]", "eigenvector [1]"))
    for k in range(6):
        e.add_row(f"{w[k]:.3e}", np.array2string(V[:, k], precision=3, suppress_small=True))
    con.print(e)
    if F is not None:
        d = out["deflection"]
        con.print(f"wrench F = {np.array2string(F, precision=4)} N, N m ({WRENCH_AXES})")
        con.print(f"deflection dX = C_x F ({axes} axes): dx = {np.array2string(d[:3] * 1e3, precision=4)} mm, "
                  f"rotation = {np.array2string(d[3:] * 1e3, precision=4)} mrad")
    if gravity:
        pl = r.payload
        con.print(f"gravity {np.array2string(r.gravity, precision=4)} m/s^2 (base axes); payload "
                  + ("none" if pl is None else f"{pl.mass:g} kg at {list(pl.com)} m (TCP frame)"))
        con.print(f"gravity torque g(q) = {np.array2string(out['gravity_torque'], precision=2)} N m (holds the arm)")
        for key, what in (("deflection_gravity", "gravity sag dX_g = J C_q (-g)"),
                          ("deflection_total", "total (gravity + wrench)")):
            d = out[key]
            con.print(f"{what} (base axes): {np.array2string(d[:3] * 1e6, precision=1)} um, "
                      f"{np.array2string(d[3:] * 1e6, precision=1)} urad")


@app.command("small-angle")
def small_angle_cmd(
    robot: Annotated[str, typer.Argument(help="Installed robot name or URDF path.")] = "iiwa14",
    thesis_torque: Annotated[bool, typer.Option("--thesis-torque", help="Use table 5.1's torques (iiwa14 only).")] = False,
    tip: TipOpt = None,
    base: BaseOpt = None,
    package_dir: PackageDirOpt = None,
    q: Annotated[Optional[str], typer.Option("--q", help="Check the real joint load at this configuration (rad) instead of tau_max.")] = None,
    gravity: Annotated[bool, typer.Option("--gravity", help="With --q: include the gravity load of the arm and --payload.")] = False,
    payload: PayloadOpt = None,
    mount: MountOpt = None,
    wrench: Annotated[Optional[str], typer.Option(help="With --q: process wrench at the TCP in TCP axes 'Fx Fy Fz Mx My Mz' (N, N m).")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Table 5.2: maximum expected joint deflection dq = c_q tau_max and the small-angle error.
    With --q: the joint-torque check with the real load |g(q) - J^T F| (gravity with --gravity,
    the process --wrench) against tau_max, its deflection and small-angle error."""
    r = load_cli_robot(robot, tip=tip, base=base, package_dirs=package_dir, geometry=False)
    r = with_gravity_options(r, payload, mount, gravity, "--gravity")
    if q is not None or gravity or wrench is not None:
        if q is None:
            raise InputError("--gravity and --wrench check the load at a configuration: give --q")
        rows = joint_load_table(r, check_q(r, parse_vector(q, "--q", r.n), False), parse_vector(wrench, "--wrench", 6),
                                gravity=gravity)
        if json_out:
            print_json([row.__dict__ for row in rows])
            return
        t = unit_table(f"joint load check (table 5.2 with the real load), {r.name}",
                       ("joint", "load [N m]", "gravity [N m]", "max torque [N m]", "load / max [1]",
                        "deflection [mrad]", "error [per mille]"))
        for row in rows:
            t.add_row(row.joint, f"{row.load:.3g}", f"{row.gravity:.3g}", f"{row.max_torque:g}", f"{row.ratio:.3f}",
                      f"{row.deflection * 1e3:.3g}", f"{abs(row.relative_error) * 1e3:.2g}")
        Console().print(t)
        over = [row.joint for row in rows if row.ratio > 1]
        if over:
            Console().print(f"[red]over the torque limit: {', '.join(over)}[/red]")
        return
    tau = None
    if thesis_torque:
        if r.name != "iiwa14":
            raise InputError(f"--thesis-torque is only known for iiwa14, not {r.name!r}")
        t = iiwa14_thesis_max_torque()
        tau = np.array([t[n] for n in r.joint_names])
    rows = small_angle_table(r, tau)
    if json_out:
        print_json([row.__dict__ for row in rows])
        return
    t = unit_table(f"small-angle check (thesis table 5.2), {r.name}",
                   ("joint", "max torque [N m]", "compliance [urad/(N m)]", "max deflection [mrad]",
                    "error [per mille]"))
    for row in rows:
        t.add_row(row.joint, f"{row.max_torque:g}", f"{row.compliance * 1e6:.0f}",
                  f"{row.max_deflection * 1e3:.3g}", f"{abs(row.relative_error) * 1e3:.2g}")
    Console().print(t)
