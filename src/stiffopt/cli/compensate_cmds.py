"""``stiffopt compensate``: the joint command that puts the TCP on its nominal pose under gravity and
a process wrench (VJM with elastic joints, :func:`stiffopt.gravity.compensate`)."""

from __future__ import annotations

from typing import Annotated, Optional

import numpy as np
import typer

from ..errors import InputError
from ..gravity import compensate
from ._app import app
from ._common import (BaseOpt, MountOpt, PackageDirOpt, PayloadOpt, StiffnessOpt, TipOpt, check_q, joint_compliance_option,
                      load_cli_robot, parse_vector, print_json, tool_from_xyz_rpy, with_gravity_options, with_stiffness)


@app.command("compensate")
def compensate_cmd(
    robot: Annotated[str, typer.Option("--robot", "-r", help="Installed robot name or URDF path.")] = "iiwa14",
    q: Annotated[Optional[str], typer.Option(help="Nominal joint configuration, n numbers (rad).")] = None,
    deg: Annotated[bool, typer.Option("--deg", help="--q is in degrees (q_command is printed in rad and deg).")] = False,
    wrench: Annotated[Optional[str], typer.Option(help="Process wrench on the tool at the TCP in TCP axes: 'Fx Fy Fz Mx My Mz' (N, N m).")] = None,
    gravity: Annotated[bool, typer.Option("--gravity", help="Compensate the gravity sag of the arm and --payload (needs link inertials).")] = False,
    payload: PayloadOpt = None,
    mount: MountOpt = None,
    tool_xyz: Annotated[Optional[str], typer.Option("--tool-xyz", help="TCP offset in the flange frame (m).")] = None,
    tool_rpy: Annotated[Optional[str], typer.Option("--tool-rpy", help="TCP rotation in the flange frame (rad).")] = None,
    joint_compliance: Annotated[Optional[str], typer.Option(
        "--joint-compliance", help="Joint compliances, rad/(N m): n numbers, or a compliance YAML file.")] = None,
    tip: TipOpt = None,
    base: BaseOpt = None,
    package_dir: PackageDirOpt = None,
    stiffness: StiffnessOpt = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Deflection compensation: q_command = q + C_q (g(q) - J^T F) makes the links settle at the
    nominal q (exact for the VJM with elastic joints; first order for link/tool/base compliances).
    Prints q_command (rad) and the TCP error (TCP point, base axes) without and with it, the latter
    from the elastic-joint equilibrium solved without linearising."""
    if not gravity and wrench is None:
        raise InputError("nothing to compensate: give --gravity and/or --wrench")
    r = load_cli_robot(robot, tip=tip, base=base, package_dirs=package_dir, geometry=False,
                       tool=tool_from_xyz_rpy(tool_xyz, tool_rpy), joint_compliance=joint_compliance_option(joint_compliance))
    r = with_stiffness(r, stiffness)
    r.require_known_compliance("compensate")
    r = with_gravity_options(r, payload, mount, gravity, "--gravity")
    qv = parse_vector(q, "--q", r.n, deg=deg)
    F = parse_vector(wrench, "--wrench", 6)
    if qv is None:
        qv = r.display_q
        typer.echo(f"no --q given: using {r.name}'s display configuration q = "
                   f"{np.array2string(np.degrees(qv), precision=1)} deg", err=True)
    check_q(r, qv, deg)
    c = compensate(r, qv, F, gravity=gravity, wrench_axes="tcp")
    outside = [r.joint_names[k] for k in range(r.n) if not (r.lower[k] <= c.q_command[k] <= r.upper[k])]
    if outside:
        typer.echo(f"warning: q_command is outside the joint limits at {', '.join(outside)}", err=True)
    over = [f"{r.joint_names[k]} ({c.load_ratio[k]:.2f} x)" for k in range(r.n) if c.load_ratio[k] > 1]
    if over:
        typer.echo(f"warning: the joint load exceeds the torque limit (effort_limit) at {', '.join(over)}", err=True)
    if r.compliance_assumed:
        typer.echo("warning: the joint compliances are assumed, not identified: q_command is not "
                   "an absolute correction", err=True)
    out = {"robot": r.name, "joint_names": list(r.joint_names), "q_nominal": c.q_nominal,
           "q_command": c.q_command, "q_correction": c.q_command - c.q_nominal, "q_unit": "rad",
           "compensated": {"gravity": c.gravity, "process": c.process},
           "wrench": F, "wrench_axes": "tcp", "payload": None if r.payload is None else r.payload.describe(),
           "gravity": r.gravity if gravity else None, "gravity_axes": "base",
           "joint_load": c.torque, "joint_load_unit": "N m: g(q) - J^T F at q_nominal",
           "load_ratio": c.load_ratio, "load_ratio_unit": "|joint_load| / effort_limit (table 5.2's tau_max)",
           "commands_outside_limits": bool(outside),
           "error_point": "tcp", "error_axes": "base", "error_unit": "m, rad",
           "error_uncompensated": c.error_uncompensated,
           "error_uncompensated_equilibrium": c.error_uncompensated_exact,
           "error_compensated": c.error_compensated,
           "residual_position": c.residual_position, "residual_rotation": c.residual_rotation,
           "exact": c.exact, "equilibrium_iterations": c.iterations,
           "compliance_basis": r.compliance_basis, "stiffness_model": r.stiffness_model.describe()}
    if json_out:
        print_json(out)
        return
    from rich.console import Console

    con = Console()
    con.print(f"[bold]{r.name}[/] compensation of {' and '.join(k for k, v in out['compensated'].items() if v)} "
              f"({r.stiffness_model.summary()})")
    con.print(f"q nominal  = {np.array2string(c.q_nominal, precision=6)} rad")
    con.print(f"q command  = {np.array2string(c.q_command, precision=6)} rad")
    con.print(f"correction = {np.array2string((c.q_command - c.q_nominal) * 1e3, precision=4)} mrad")
    for key, what in (("error_uncompensated", "TCP error without compensation (first order)"),
                      ("error_uncompensated_equilibrium", "TCP error without compensation (equilibrium)"),
                      ("error_compensated", "TCP error with compensation (equilibrium)")):
        d = out[key]
        con.print(f"{what}: {np.array2string(d[:3] * 1e6, precision=2)} um, "
                  f"{np.array2string(d[3:] * 1e6, precision=2)} urad (TCP, base axes)")
    con.print(f"residual {c.residual_position * 1e6:.3g} um, {c.residual_rotation * 1e6:.3g} urad"
              + ("" if c.exact else " (first order: the model has link/tool/base compliances)"))
