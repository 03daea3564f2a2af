"""Deprecated alias of the tolerance builders: use :mod:`stiffopt.process` (issue 21).

The builders (``cylinder``, ``sphere``, ``lateral``, ``angular``, ``ellipsoid``, ``from_matrix``,
``drilling_2d``, ``check_tolerance_matrix``) and :class:`Tolerance` live in
:mod:`stiffopt.process.tolerance` and are exported by :mod:`stiffopt.process`::

    from stiffopt import process
    T = process.cylinder(radius=0.5e-3, length=5e-3)   # eq. C.17, at the tool tip, tool axes

Importing this module warns (``DeprecationWarning``) and gives the same objects; it will be
removed in a later release.
"""

import sys
import warnings

from .process.tolerance import (
    Tolerance,
    angular,
    check_tolerance_matrix,
    cylinder,
    drilling_2d,
    ellipsoid,
    from_matrix,
    lateral,
    sphere,
)

__all__ = [
    "Tolerance",
    "cylinder",
    "sphere",
    "lateral",
    "angular",
    "ellipsoid",
    "from_matrix",
    "drilling_2d",
    "check_tolerance_matrix",
]


def _importer_stacklevel() -> int:
    """The ``stacklevel`` of the first frame outside the import machinery and stiffopt (the user's
    ``import``, or its ``stiffopt.tolerances`` attribute access), so the warning names it.
    (``warnings`` itself does not count the frames of ``importlib._bootstrap``.)"""
    f, level = sys._getframe(1), 1
    while f is not None and (f.f_globals.get("__name__", "").split(".")[0] in ("importlib", "_frozen_importlib",
                                                                               "_frozen_importlib_external", "stiffopt")
                             or f.f_code.co_filename.startswith("<frozen importlib")):
        internal = "importlib" in f.f_code.co_filename and "_bootstrap" in f.f_code.co_filename
        f, level = f.f_back, level + (0 if internal else 1)
    return level


warnings.warn("stiffopt.tolerances is deprecated: the tolerance builders are in stiffopt.process "
              "(e.g. stiffopt.process.cylinder; the module stiffopt.process.tolerance)",
              DeprecationWarning, stacklevel=_importer_stacklevel())
