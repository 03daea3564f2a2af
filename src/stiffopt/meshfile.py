"""Reading triangle meshes (STL, OBJ, ... via trimesh) with one-line errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import FileFormatError
from .fileio import check_input_file, note_input

__all__ = ["load_mesh"]


def load_mesh(path: str | Path, what: str = "mesh file"):
    """A ``trimesh.Trimesh`` with at least one triangle from ``path``.

    Raises:
        FileFormatError: the file is missing, cannot be read, or holds no triangles.
    """
    import trimesh  # heavy: only when a mesh is read

    p = check_input_file(path, what)
    note_input(p)  # the study store records every input file (refuses a changed one)
    try:
        mesh = trimesh.load(str(p), force="mesh")
    except Exception as exc:  # trimesh raises many kinds
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise FileFormatError(f"{what} {str(p)!r} could not be read: {msg}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise FileFormatError(f"{what} {str(p)!r} has no triangles")
    if not np.all(np.isfinite(mesh.vertices)):
        raise FileFormatError(f"{what} {str(p)!r} has vertices that are NaN or inf")
    with np.errstate(all="ignore"):
        area = np.asarray(mesh.area_faces, float)
    if not np.any(area > 0):
        raise FileFormatError(f"{what} {str(p)!r} is degenerate: all of its {len(mesh.faces)} "
                              f"triangles have zero area")
    return mesh
