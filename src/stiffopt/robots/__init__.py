"""Robot sources: where a :class:`~stiffopt.robot.Robot` comes from.

* **Description files** (entry-point group ``stiffopt.robot_formats``, one module per format,
  each a :class:`stiffopt.description.RobotFormat`): :mod:`.urdf`, :mod:`.xacro` (expanded as
  data in a bounded child process), :mod:`.mjcf`; :mod:`.load` turns the Pinocchio model any of
  them builds into a Robot (:meth:`Robot.from_file` calls it).
* **Named robots** (entry-point group ``stiffopt.robots``, a factory
  ``f(tool=None, joint_compliance=None, **from_file_kwargs) -> Robot``): :mod:`.iiwa14` (bundled,
  with the compliances of thesis table 5.1) and :mod:`.example_robot_data` (the arms of the
  optional ``example-robot-data`` package).

A format and a named robot are two groups because they are chosen differently: a format by the
file (its name ending or root element), a named robot by its name (``stiffopt.load_robot("ur5")``,
``robot: {name: ur5}``), and a named robot may itself read a file of any format.
"""

from __future__ import annotations

from .iiwa14 import IIWA14_COMPLIANCE, IIWA14_URDF, ROBOTS_DIR, iiwa14_thesis_max_torque, load_iiwa14

__all__ = ["ROBOTS_DIR", "IIWA14_URDF", "IIWA14_COMPLIANCE", "load_iiwa14", "iiwa14_thesis_max_torque"]
