"""``stiffopt view``: the browser viewers (viser), bound to 127.0.0.1 by default.

The one command opens one of three viewers that need different layers (the path viewer the
config models, the results viewer the study); each is imported when it is chosen."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import numpy as np
import typer

from ..errors import InputError
from ._app import app
from ._common import MountOpt, PayloadOpt, with_gravity_options, StiffnessOpt, with_stiffness, BaseOpt, PackageDirOpt, TipOpt, load_cli_robot, parse_vector, tool_from_xyz_rpy


@app.command("view")
def view_cmd(
    results_dir: Annotated[Optional[Path], typer.Argument(help="A study results folder (stiffopt study --out DIR) or a path folder (stiffopt path --out DIR); omit for the deflection viewer.")] = None,
    robot: Annotated[str, typer.Option("--robot", "-r", help="Installed robot name or URDF path.")] = "iiwa14",
    q: Annotated[Optional[str], typer.Option("--q", help="Initial joint configuration, n numbers (rad; degrees with --deg).")] = None,
    deg: Annotated[bool, typer.Option("--deg", help="--q is in degrees.")] = False,
    wrench: Annotated[str, typer.Option("--wrench", help="Initial wrench at the TCP in TCP axes (as in every command and config): Fx Fy Fz Mx My Mz (N, N m).")] = "0 0 -50 0 0 0",
    scale: Annotated[Optional[float], typer.Option("--scale", help="Initial exaggeration (default: automatic).")] = None,
    tool_xyz: Annotated[Optional[str], typer.Option("--tool-xyz", help="TCP offset in the flange frame (m).")] = None,
    tool_rpy: Annotated[Optional[str], typer.Option("--tool-rpy", help="TCP rotation in the flange frame (rad).")] = None,
    host: Annotated[str, typer.Option("--host", help="Address to bind (default loopback only).")] = "127.0.0.1",
    port: Annotated[int, typer.Option("--port", help="Port; if in use a free one is picked.")] = 8080,
    no_browser: Annotated[bool, typer.Option("--no-browser", help="Do not open a browser; print the URL.")] = False,
    exit_after_start: Annotated[bool, typer.Option("--exit-after-start", hidden=True)] = False,
    tip: TipOpt = None,
    base: BaseOpt = None,
    package_dir: PackageDirOpt = None,
    stiffness: StiffnessOpt = None,
    gravity: Annotated[bool, typer.Option("--gravity", help="Also draw the gravity sag (orange) and the compensated command (grey); needs link inertials.")] = False,
    payload: PayloadOpt = None,
    mount: MountOpt = None,
) -> None:
    """Open the deflection viewer (figure 4.1), or with RESULTS_DIR a study's results (figure 4.2)."""
    if scale is not None and (not np.isfinite(scale) or scale < 0):
        raise InputError(f"--scale = {scale!r}; must be >= 0")
    if results_dir is not None and (results_dir / "path_result.json").is_file():
        from ..viewer.path_app import run_path_viewer  # the config models

        viewer, _ = run_path_viewer(results_dir, host=host, port=port, open_browser=not no_browser,
                                    echo=typer.echo, block=not exit_after_start)
        if exit_after_start:
            viewer.stop()
            viewer.server.stop()
        return
    if results_dir is not None:
        from ..viewer.results_app import check_results_dir, run_results_viewer  # the study (scipy)

        check_results_dir(results_dir)
        if (results_dir / "recommended" / "path_result.json").is_file():
            typer.echo(f"the recommended placement's drilling program plays with: stiffopt view {results_dir / 'recommended'}")
        viewer, _ = run_results_viewer(results_dir, host=host, port=port,
                                       open_browser=not no_browser, echo=typer.echo,
                                       block=not exit_after_start)
        if exit_after_start:
            viewer.server.stop()
        return
    from ..viewer.robot_app import run_robot_viewer  # the gravity module

    r = load_cli_robot(robot, tip=tip, base=base, package_dirs=package_dir,
                       tool=tool_from_xyz_rpy(tool_xyz, tool_rpy))
    r = with_stiffness(r, stiffness)
    r = with_gravity_options(r, payload, mount, gravity, "--gravity")
    qv = parse_vector(q, "--q", r.n, deg=deg)
    if qv is not None:
        r.check_q(qv, name="--q")
    F = parse_vector(wrench, "--wrench", 6)
    viewer, _ = run_robot_viewer(r, q=qv, wrench=F, scale=scale, host=host, port=port,
                                 open_browser=not no_browser, echo=typer.echo,
                                 block=not exit_after_start, wrench_axes="tcp", gravity=gravity)
    if exit_after_start:
        viewer.server.stop()
