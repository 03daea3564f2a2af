"""Arms of the ``example-robot-data`` package (optional extra ``stiffopt[robots]``), by name.

``example-robot-data`` (Gepetto/LAAS, BSD-3-Clause) installs URDFs, SRDFs and meshes under
``<site-packages>/cmeel.prefix/share/example-robot-data/robots``. Each entry here names the URDF,
the SRDF (disabled collision pairs), the tip link (the flange, so grippers and fingers are locked
off the chain) and the base link. Meshes are found automatically (``package://example-robot-data``
is the installed folder).

None of these descriptions carries joint compliances: the robots load with placeholder values
(``compliance_basis == "placeholder"``) and ``optimise``/``study`` refuse them until compliances are
given (``joint_compliance:``) or assumed (``joint_compliance: {assume: 1.0e-4}``).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from ..errors import FileFormatError
from ..robot import Robot

__all__ = ["ARMS", "Arm", "data_dir", "available", "load_arm"]


@dataclass(frozen=True)
class Arm:
    """One arm of example-robot-data: files relative to the ``robots`` folder, chain ends."""

    name: str
    urdf: str
    tip: str
    base: str | None = None
    srdf: str | None = None
    note: str = ""


ARMS: dict[str, Arm] = {a.name: a for a in [
    Arm("ur3", "ur_description/urdf/ur3_robot.urdf", "tool0", "base_link"),
    Arm("ur5", "ur_description/urdf/ur5_robot.urdf", "tool0", "base_link", "ur_description/srdf/ur5.srdf"),
    Arm("ur10", "ur_description/urdf/ur10_robot.urdf", "tool0", "base_link"),
    Arm("panda", "panda_description/urdf/panda.urdf", "panda_link8", "panda_link0",
        "panda_description/srdf/panda.srdf", "fingers locked (tip at the flange panda_link8)"),
    Arm("kinova", "kinova_description/robots/kinova.urdf", "j2s6s200_end_effector", "j2s6s200_link_base",
        "kinova_description/srdf/kinova.srdf"),
    Arm("xarm7", "xarm_description/urdf/xarm7.urdf", "link_eef", "link_base", "xarm_description/srdf/xarm7.srdf"),
    Arm("z1", "z1_description/urdf/z1.urdf", "gripperStator", "link00", "z1_description/srdf/z1.srdf",
        "the link gripperStator shares its name with a joint"),
    Arm("tiago_arm", "tiago_description/robots/tiago.urdf", "arm_tool_link", "torso_lift_link", None,
        "arm on a mobile base; torso, head, hand and wheels locked"),
    Arm("talos_left_arm", "talos_data/robots/talos_left_arm.urdf", "arm_left_7_link", "arm_left_1_link",
        None, "arm of the Talos humanoid, from its shoulder"),
]}


def data_dir() -> Path | None:
    """The installed ``example-robot-data/robots`` folder, or None when the package is missing."""
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        return None
    p = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    return p if p.is_dir() else None


def available() -> bool:
    """True when example-robot-data is installed."""
    return data_dir() is not None


def load_arm(name: str, tool=None, joint_compliance=None, **kwargs) -> Robot:
    """Load an example-robot-data arm by registry name (see :data:`ARMS`).

    Args:
        tool, joint_compliance: as in :meth:`stiffopt.Robot.from_file`.
        kwargs: other :meth:`~stiffopt.Robot.from_file` arguments (``tip``, ``base``, ``locked``,
            ``package_dirs``, ``srdf``, ``geometry``) override the entry's.

    Raises:
        FileFormatError: example-robot-data is not installed (message says how to install it).
    """
    arm = ARMS[name]
    root = data_dir()
    if root is None:
        raise FileFormatError(
            f"robot {name!r} comes from the optional package example-robot-data, which is not "
            "installed: pip install 'stiffopt[robots]'")
    kw = {"tip": arm.tip, "base": arm.base, "srdf": root / arm.srdf if arm.srdf else None, "name": name}
    kw.update({k: v for k, v in kwargs.items() if v is not None})
    return Robot.from_file(root / arm.urdf, tool=tool, joint_compliance=joint_compliance, **kw)


def _factory(name: str):
    def load(tool=None, joint_compliance=None, **kwargs) -> Robot:
        return load_arm(name, tool=tool, joint_compliance=joint_compliance, **kwargs)

    load.__name__ = f"load_{name}"
    load.__doc__ = f"example-robot-data arm {name!r} ({ARMS[name].urdf}; {ARMS[name].note or 'tip ' + ARMS[name].tip})."
    load.example_robot_data = True  # the registry lists it only when the package is installed
    return load


ur3 = _factory("ur3")
ur5 = _factory("ur5")
ur10 = _factory("ur10")
panda = _factory("panda")
kinova = _factory("kinova")
xarm7 = _factory("xarm7")
z1 = _factory("z1")
tiago_arm = _factory("tiago_arm")
talos_left_arm = _factory("talos_left_arm")
