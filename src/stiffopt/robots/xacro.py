"""xacro files as a robot source (entry point ``xacro`` of ``stiffopt.robot_formats``).

A file whose name ends in ``.xacro`` (``robot.urdf.xacro``) is expanded to URDF **as data** by
:func:`stiffopt.description.expand_xacro` (a whitelist evaluator in a child process bounded in
time and memory; ``$(find)``, includes and ``load_yaml`` only inside the file's folder and its
packages; ``$(env)`` only when allowed; docs/robots.md, "Trust"), its size checked again, and
then read as URDF (:class:`stiffopt.robots.urdf.URDF`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from ..description import PreparedDescription, check_sizes, expand_xacro, prepare_urdf
from .urdf import URDF

__all__ = ["Xacro"]


class Xacro(URDF):
    """xacro (``*.xacro``), expanded with ``xacro_args`` and the allowed ``xacro_env``."""

    name = "xacro"
    kind = "xacro"
    name_endings = (".xacro",)
    root_tags = ()
    takes_xacro = True
    order = 2

    def prepare(self, path: Path, search: list[Path], *, package_dirs: Sequence[str | Path] = (),
                xacro_args: Mapping[str, str] | None = None, xacro_env: Sequence[str] = ()
                ) -> PreparedDescription:
        text = expand_xacro(path, xacro_args, search, xacro_env=xacro_env, package_dirs=package_dirs)
        check_sizes(text, path, "URDF expanded from xacro file", "urdf")
        return prepare_urdf(path, text, search, self.name)
