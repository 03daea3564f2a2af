"""MJCF (MuJoCo) files as a robot source (entry point ``mjcf`` of ``stiffopt.robot_formats``).

A file whose root element is ``<mujoco>`` (``.xml``, ``.mjcf``, any name no other format claims):
sizes checked before any tree is built (bodies nest, so the depth limit grows with the joints
limit), ``<asset><mesh file=>`` resolved like URDF meshes, and built by Pinocchio's MJCF reader.
"""

from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from ..description import MissingMesh, PreparedDescription, RobotFormat, resolve_mesh, root_element

__all__ = ["MJCF", "prepare_mjcf"]


class MJCF(RobotFormat):
    """MJCF (``<mujoco>``): Pinocchio's ``buildModelFromMJCF`` / ``buildGeomFromMJCF``."""

    name = "mjcf"
    kind = "MJCF"
    root_tags = ("mujoco",)
    order = 1

    def prepare(self, path: Path, search: list[Path], **kwargs) -> PreparedDescription:
        return prepare_mjcf(path, search)

    def build_model(self, prep: PreparedDescription, pin: Any) -> Any:
        return pin.buildModelFromMJCF(str(prep.path))

    def build_geometry(self, model: Any, prep: PreparedDescription, xml: str | None, gtype: Any,
                       pin: Any) -> Any:
        return pin.buildGeomFromMJCF(model, str(prep.mjcf_path), gtype)


def prepare_mjcf(path: Path, search: list[Path]) -> PreparedDescription:
    """An MJCF file with its ``<asset><mesh file=>`` resolved (``meshdir`` / ``assetdir``
    honoured); when a mesh is missing, a temporary copy without it and its geoms (deleted by
    :meth:`~stiffopt.description.PreparedDescription.cleanup`)."""
    root = root_element(path, "MJCF file")
    comp = root.find("compiler")
    meshdir = comp.get("meshdir", "") if comp is not None else ""
    assetdir = comp.get("assetdir", "") if comp is not None else ""
    base = path.parent / (meshdir or assetdir)
    files: dict[str, tuple[Path | None, str, str]] = {}
    for asset in root.iter("asset"):
        for m in asset.findall("mesh"):
            f = m.get("file")
            if not f:
                continue
            name = m.get("name") or Path(f).stem
            p, why = resolve_mesh(f, search, base)
            files[name] = (p, why, f)
            if p is not None:
                m.set("file", str(p))
    bad = {n for n, (p, _, _) in files.items() if p is None}
    prep = PreparedDescription(path, "mjcf", mjcf_path=path)
    if not bad:
        return prep

    def walk(body: ET.Element, bname: str) -> None:
        for g in list(body.findall("geom")):
            if g.get("mesh") in bad:
                cls = g.get("class", "")
                kind = "visual" if ("visual" in cls or g.get("contype") == "0") else "collision"
                body.remove(g)
                p, why, f = files[g.get("mesh")]
                prep.missing.append(MissingMesh(f, bname, kind, why))
        for b in body.findall("body"):
            walk(b, b.get("name", "?"))

    for wb in root.findall("worldbody"):
        walk(wb, "world")
    for asset in root.iter("asset"):
        for m in list(asset.findall("mesh")):
            if (m.get("name") or Path(m.get("file", "")).stem) in bad:
                asset.remove(m)
    fd, tmp = tempfile.mkstemp(prefix="stiffopt_mjcf_", suffix=".xml")
    with os.fdopen(fd, "w") as fh:
        fh.write(ET.tostring(root, encoding="unicode"))
    prep.mjcf_path = Path(tmp)
    prep._tmp = Path(tmp)
    return prep
