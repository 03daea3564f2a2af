"""URDF files as a robot source (entry point ``urdf`` of ``stiffopt.robot_formats``).

A file whose root element is ``<robot>`` (any name no other format claims: ``.urdf``, ``.xml``):
read with its size checked before any tree is built, meshes resolved by
:func:`stiffopt.description.resolve_mesh`, and built by Pinocchio's URDF reader. This module is
the model of a description format plugin: one :class:`~stiffopt.description.RobotFormat`
subclass, one entry point.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..description import PreparedDescription, RobotFormat, prepare_urdf, read_description

__all__ = ["URDF"]


class URDF(RobotFormat):
    """URDF (``<robot>``): Pinocchio's ``buildModelFromXML`` / ``buildGeomFromUrdfString``."""

    name = "urdf"
    kind = "URDF"
    root_tags = ("robot",)
    order = 0

    def prepare(self, path: Path, search: list[Path], **kwargs) -> PreparedDescription:
        text = read_description(path, "URDF file").decode("utf-8", errors="replace")
        return prepare_urdf(path, text, search, self.name)

    def build_model(self, prep: PreparedDescription, pin: Any) -> Any:
        return pin.buildModelFromXML(prep.xml)

    def build_geometry(self, model: Any, prep: PreparedDescription, xml: str | None, gtype: Any,
                       pin: Any) -> Any:
        return pin.buildGeomFromUrdfString(model, xml, gtype)
