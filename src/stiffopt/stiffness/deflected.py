"""The deflected robot for drawing: forward kinematics of the chain with every element's deflection
inserted as a virtual joint (thesis 7.8), exaggerated by a scale factor.

Joint ``k`` turns by ``q_k + s dq_k``; the base, each link and the tool insert the rigid motion
``exp(s d_e)`` of their deflection twist ``d_e`` (an :class:`~stiffopt.stiffness.ElementDeflections`
entry) at their point. For a VJM model this is exactly ``FK(q + s dq)``; to first order in ``s`` the
TCP moves by ``s * tcp`` (the model's deflection), which the tests check by finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import kinematics as kin
from ..errors import ShapeError
from ..geometry import invert_pose
from .base import Array, ElementDeflections

__all__ = ["DeflectedFrames", "deflected_frames", "rotation_from_vector", "distal_points"]


def distal_points(robot: "Robot") -> np.ndarray:
    """(n, 3): each link's distal point (next joint origin, the tip for the last) in its joint frame, m."""
    ch = robot.chain
    d = np.array(ch.p_fixed[1:], dtype=float)
    Tt = np.asarray(robot.T_tip_tcp, dtype=float)
    d[-1] = ch.p_fixed[-1] - ch.R_fixed[-1] @ Tt[:3, :3].T @ Tt[:3, 3]
    return d


def rotation_from_vector(w: Array) -> Array:
    """Rotation (3, 3) by the rotation vector ``w`` (3,) rad (Rodrigues)."""
    th = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th < 1e-12:
        return np.eye(3) + K
    K /= th
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * (K @ K)


def _motion_at(twist_local: Array, point: Array, s: float) -> Array:
    """Pose (4, 4) of the rigid motion ``exp(s d)`` of a twist ``d`` at ``point``, local axes."""
    R = rotation_from_vector(s * twist_local[3:])
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = point + s * twist_local[:3] - R @ point
    return M


def _pose(R, p) -> Array:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


@dataclass(frozen=True)
class DeflectedFrames:
    """Poses of the exaggerated deflected robot, in the (ground) base frame.

    Attributes:
        T_base: (4, 4) the robot base frame after the base deflection.
        T_tip: (4, 4) the tip (flange) after the joint and link deflections, before the tool's.
        R, p: (n + 1, 3, 3), (n + 1, 3): joint frames 0..n-1 (z = joint axis) and the TCP (entry n),
            as :meth:`stiffopt.Robot.joint_frames`.
        scale: the exaggeration ``s``.
    """

    T_base: Array
    T_tip: Array
    R: Array
    p: Array
    scale: float

    @property
    def T_base_tcp(self) -> Array:
        """(4, 4) deflected TCP pose."""
        return _pose(self.R[-1], self.p[-1])


def deflected_frames(robot, q, d: ElementDeflections, scale: float = 1.0) -> DeflectedFrames:
    """Frames of the robot deflected by ``d`` (from ``model.element_deflections``) times ``scale``.

    Args:
        robot: a :class:`stiffopt.Robot`.
        q: (n,) rad.
        d: element deflections of that one configuration (base axes).
        scale: exaggeration ``s`` (0: the nominal robot).
    """
    q = np.asarray(q, dtype=float)
    if q.shape != (robot.n,):
        raise ShapeError(f"q must have shape ({robot.n},), got {q.shape}")
    ch = robot.chain
    n = ch.n
    s = float(scale)
    Rn, pn = kin.joint_frames(ch, q)  # nominal: axes for the base-axes twists
    distal = distal_points(robot)
    T_base = _motion_at(np.asarray(d.base, float), np.zeros(3), s)
    T = T_base @ _pose(ch.R_base, ch.p_base)
    Rs = np.empty((n + 1, 3, 3))
    ps = np.empty((n + 1, 3))
    qd = q + s * np.asarray(d.dq, float)
    links = np.asarray(d.links, float)
    for k in range(n):
        T = T @ _pose(ch.R_fixed[k], ch.p_fixed[k])
        if ch.kinds[k] == kin.REVOLUTE:
            c, sn = np.cos(qd[k]), np.sin(qd[k])
            T = T @ _pose(np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]]), np.zeros(3))
        else:
            T = T @ _pose(np.eye(3), np.array([0.0, 0.0, qd[k]]))
        Rs[k], ps[k] = T[:3, :3], T[:3, 3]
        if np.any(links[k]):
            Rt = Rn[k].T
            loc = np.concatenate([Rt @ links[k, :3], Rt @ links[k, 3:]])
            T = T @ _motion_at(loc, distal[k], s)
    T = T @ _pose(ch.R_fixed[n], ch.p_fixed[n])
    T_tip = T @ invert_pose(np.asarray(robot.T_tip_tcp, float))
    tool = np.asarray(d.tool, float)
    if np.any(tool):
        Rt = Rn[n].T
        T = T @ _motion_at(np.concatenate([Rt @ tool[:3], Rt @ tool[3:]]), np.zeros(3), s)
    Rs[n], ps[n] = T[:3, :3], T[:3, 3]
    return DeflectedFrames(T_base=T_base, T_tip=T_tip, R=Rs, p=ps, scale=s)
