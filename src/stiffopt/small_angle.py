"""Validity of the small-angle assumption of the VJM (thesis section 5.5, table 5.2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError, ShapeError
from .gravity import _joint_load, require_inertials
from .stiffness.base import check_wrench

__all__ = ["SmallAngleRow", "small_angle_error", "small_angle_table", "JointLoadRow", "joint_load_table"]


def small_angle_error(dq: ArrayLike) -> NDArray[np.float64]:
    """Relative error of ``sin(dq) ~ dq`` (eq. 5.2): ``(sin(dq) - dq) / sin(dq)``; batched.

    The value is negative (``sin x < x``); its magnitude is about ``dq^2 / 6``.
    For ``dq = 0`` the error is 0.
    """
    dq = np.asarray(dq, dtype=float)
    s = np.sin(dq)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(dq == 0, 0.0, (s - dq) / np.where(s == 0, 1.0, s))
    return out


@dataclass(frozen=True)
class SmallAngleRow:
    """One row of table 5.2."""

    joint: str
    compliance: float  # rad/(N m)
    max_torque: float  # N m
    max_deflection: float  # rad, eq. 5.1
    relative_error: float  # eq. 5.2 (negative)


def small_angle_table(robot, max_torque: ArrayLike | None = None) -> list[SmallAngleRow]:
    """Table 5.2 for a robot: ``dq_max = c_q tau_max`` (eq. 5.1) and its small-angle error.

    Args:
        robot: a :class:`stiffopt.Robot`.
        max_torque: (n,) N m; default the URDF effort limits (for the bundled iiwa14, KUKA's
            datasheet).
    """
    tau = robot.effort_limit if max_torque is None else np.asarray(max_torque, dtype=float)
    if tau.shape != (robot.n,):
        raise ShapeError(f"max_torque must have shape ({robot.n},), got {tau.shape}")
    if not np.all(np.isfinite(tau)) or np.any(tau < 0):
        raise InputError(f"max_torque must be finite and >= 0 N m, got {tau.tolist()}")
    dq = robot.joint_compliance * tau
    err = small_angle_error(dq)
    return [
        SmallAngleRow(robot.joint_names[i], float(robot.joint_compliance[i]), float(tau[i]),
                      float(dq[i]), float(err[i]))
        for i in range(robot.n)
    ]


@dataclass(frozen=True)
class JointLoadRow:
    """One joint of :func:`joint_load_table`: the real load against table 5.2's ``tau_max``."""

    joint: str
    compliance: float  # rad/(N m)
    load: float  # N m, |g(q) - J^T F|: gravity (links + payload) and the process wrench
    gravity: float  # N m, g(q) alone (the torque that holds the arm)
    max_torque: float  # N m, tau_max (URDF effort limit)
    ratio: float  # load / max_torque (> 1: the joint cannot hold it); NaN without a limit
    deflection: float  # rad, c_q * load (eq. 5.1 with the real load)
    relative_error: float  # eq. 5.2 of that deflection (negative)


def joint_load_table(robot, q: ArrayLike, wrench: ArrayLike | None = None, *, gravity: bool = True,
                     max_torque: ArrayLike | None = None) -> list[JointLoadRow]:
    """The joint-torque check of table 5.2 with the real load at a configuration: gravity of the
    links and the payload (:meth:`stiffopt.Robot.gravity_torque`) plus the process wrench
    ``wrench`` (6,) N, N m at the TCP in TCP axes, against ``tau_max`` (default the effort limits).

    Raises:
        ConfigError: ``gravity`` and the robot has no link inertials.
    """
    qv = robot.check_q(q)
    if qv.shape != (robot.n,):
        raise ShapeError(f"q must have shape ({robot.n},), got {qv.shape}")
    tau_max = robot.effort_limit if max_torque is None else np.asarray(max_torque, dtype=float)
    if tau_max.shape != (robot.n,):
        raise ShapeError(f"max_torque must have shape ({robot.n},), got {tau_max.shape}")
    if gravity:
        require_inertials(robot, "joint load")
    F = None
    if wrench is not None:
        w = check_wrench(wrench)
        R = robot.fk(qv)[:3, :3]
        F = np.concatenate([R @ w[:3], R @ w[3:]])
    load = np.abs(_joint_load(robot, qv, F, gravity))
    g = robot.gravity_torque(qv) if gravity else np.zeros(robot.n)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(tau_max > 0, load / np.where(tau_max > 0, tau_max, 1.0), np.nan)
    dq = robot.joint_compliance * load
    err = small_angle_error(dq)
    return [JointLoadRow(robot.joint_names[i], float(robot.joint_compliance[i]), float(load[i]), float(g[i]),
                         float(tau_max[i]), float(ratio[i]), float(dq[i]), float(err[i])) for i in range(robot.n)]
