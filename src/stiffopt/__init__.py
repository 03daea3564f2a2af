"""stiffopt: stiffness-optimal joint configurations, tools and cell layouts for serial robots.

Conventions: SI units; 6-vectors linear first (``[x y z rx ry rz]``, ``[Fx Fy Fz Mx My Mz]``);
poses are 4x4 matrices named ``T_<from>_<to>``; joint configurations are radians in URDF order.
"""

from __future__ import annotations

from pathlib import Path

from . import screw
from .errors import (
    ConfigError,
    FileFormatError,
    IncompatibleError,
    InputError,
    JointLimitError,
    ShapeError,
    SingularityError,
    StiffoptError,
    StoreError,
    UnknownNameError,
)
from .robot import Robot, read_compliance_file, write_compliance_file

__version__ = "0.1.0"

__all__ = [
    "Robot",
    "load_robot",
    "robot_names",
    "screw",
    "read_compliance_file",
    "write_compliance_file",
    "StiffoptError",
    "InputError",
    "ShapeError",
    "ConfigError",
    "FileFormatError",
    "UnknownNameError",
    "JointLimitError",
    "SingularityError",
    "IncompatibleError",
    "StoreError",
    "__version__",
]


def robot_names() -> list[str]:
    """Names of the installed robot models (entry-point group ``stiffopt.robots``)."""
    from .plugins import ROBOTS

    return ROBOTS.names()


def load_robot(name: str | Path, tool=None, joint_compliance=None, **kwargs) -> Robot:
    """Load an installed robot model by name (e.g. ``"iiwa14"``), or a URDF file by path.

    Args:
        name: registered robot name, or a path to a ``.urdf`` file.
        tool: ``T_flange_tcp`` (4, 4), the TCP in the flange (tip) frame; default identity.
        joint_compliance: override of the model's joint compliances, rad/(N m) (list, mapping by
            joint name, or compliance file).
        kwargs: passed to :meth:`Robot.from_urdf` when ``name`` is a path (``tip``, ...).
    """
    from .plugins import ROBOTS

    p = Path(str(name))
    try:
        is_file = p.exists() and p.is_file()
    except OSError:  # e.g. a name longer than the file system allows: not a file
        is_file = False
    if p.suffix.lower() == ".urdf" or is_file:
        return Robot.from_urdf(p, tool=tool, joint_compliance=joint_compliance, **kwargs)
    factory = ROBOTS.get(str(name))
    return factory(tool=tool, joint_compliance=joint_compliance)


def __getattr__(name: str):
    # lazy submodules, so `import stiffopt` stays light
    import importlib

    if name in {"tolerances", "metrics", "process", "gchisq", "optimise", "study", "identify",
                "validate", "plugins", "stiffness", "kinematics", "small_angle", "figures", "viewer"}:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'stiffopt' has no attribute {name!r}")
