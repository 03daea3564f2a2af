"""The bundled Kuka LBR iiwa 14 R820 (entry point ``iiwa14`` of ``stiffopt.robots``).

Its URDF, joint compliances (thesis table 5.1) and a README of their sources are in the folder
``kuka_iiwa_14/`` beside this module. A named robot is a factory
``f(tool=None, joint_compliance=None, **from_file_kwargs) -> Robot``; this module is the model of
one (``example_robot_data.py`` makes several from one table).
"""

from __future__ import annotations

from pathlib import Path

from ..robot import Robot, read_compliance_file

__all__ = ["ROBOTS_DIR", "IIWA14_URDF", "IIWA14_COMPLIANCE", "load_iiwa14", "iiwa14_thesis_max_torque"]

ROBOTS_DIR = Path(__file__).parent
IIWA14_URDF = ROBOTS_DIR / "kuka_iiwa_14" / "iiwa14.urdf"
IIWA14_COMPLIANCE = ROBOTS_DIR / "kuka_iiwa_14" / "compliance.yaml"


def load_iiwa14(tool=None, joint_compliance=None, **kwargs) -> Robot:
    """Kuka LBR iiwa 14 R820, tip at the flange (``iiwa_link_ee``), compliances of thesis table 5.1.

    Args:
        tool: ``T_flange_tcp`` (4, 4); default identity (TCP at the flange).
        joint_compliance: override of table 5.1 (list, mapping by joint name, or file).
        kwargs: other :meth:`Robot.from_file` arguments (``tip``, ``base``, ``locked``, ...);
            with another tip, table 5.1 is kept for the joints left on the chain.
    """
    kw = {"tip": "iiwa_link_ee", "name": "iiwa14"}
    kw.update({k: v for k, v in kwargs.items() if v is not None})
    return Robot.from_file(
        IIWA14_URDF,
        tool=tool,
        joint_compliance=joint_compliance if joint_compliance is not None else read_compliance_file(IIWA14_COMPLIANCE),
        **kw,
    )


def iiwa14_thesis_max_torque() -> dict[str, float]:
    """Maximum joint torques as printed in thesis table 5.1, N m (joint 5: 120, datasheet 110)."""
    import yaml  # not on `import stiffopt`

    data = yaml.safe_load(IIWA14_COMPLIANCE.read_text())
    return {k: float(v) for k, v in data["thesis_max_torque"].items()}
