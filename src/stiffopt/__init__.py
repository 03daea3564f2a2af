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


def robot_names(available_only: bool = False) -> list[str]:
    """Names of the installed robot models (entry-point group ``stiffopt.robots``).

    Args:
        available_only: leave out the example-robot-data arms when that optional package is
            not installed.
    """
    from .plugins import ROBOTS  # importlib.metadata: not on `import stiffopt`

    names = ROBOTS.names()
    if available_only:
        from .robots.example_robot_data import ARMS, available

        if not available():
            names = [n for n in names if n not in ARMS]
    return names


_DESCRIPTION_SUFFIXES = (".urdf", ".xacro", ".xml", ".mjcf")


def load_robot(name: str | Path, tool=None, joint_compliance=None, **kwargs) -> Robot:
    """Load an installed robot model by name (e.g. ``"iiwa14"``, ``"ur10"``), or a description
    file (URDF, xacro, MJCF) by path.

    Args:
        name: registered robot name (``stiffopt robots`` lists them), or a path.
        tool: ``T_flange_tcp`` (4, 4), the TCP in the flange (tip) frame; default identity.
        joint_compliance: override of the model's joint compliances, rad/(N m) (list, mapping by
            joint name, compliance file, or ``{"assume": c}``).
        kwargs: :meth:`Robot.from_file` arguments (``tip``, ``base``, ``locked``,
            ``package_dirs``, ``xacro_args``, ``srdf``, ``geometry``); None values are ignored.
    """
    from .plugins import ROBOTS

    kwargs = {k: v for k, v in kwargs.items() if v is not None}
    p = Path(str(name)).expanduser()
    try:
        is_file = p.is_file()
    except OSError:  # e.g. a name longer than the file system allows: not a file
        is_file = False
    if p.suffix.lower() in _DESCRIPTION_SUFFIXES or str(name).lower().endswith(".xacro") or is_file:
        return Robot.from_file(p, tool=tool, joint_compliance=joint_compliance, **kwargs)
    factory = ROBOTS.get(str(name))
    return factory(tool=tool, joint_compliance=joint_compliance, **kwargs)


def __getattr__(name: str):
    # lazy submodules, so `import stiffopt` stays light
    import importlib

    if name in {"tolerances", "metrics", "process", "gchisq", "optimise", "study", "identify", "robots",
                "plugins", "stiffness", "kinematics", "small_angle", "figures", "viewer", "gravity"}:
        return importlib.import_module(f".{name}", __name__)
    if name == "validate":  # moved into the identification package (issue 21)
        return importlib.import_module(".identify.validation", __name__)
    raise AttributeError(f"module 'stiffopt' has no attribute {name!r}")
