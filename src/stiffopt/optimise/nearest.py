"""The IK solution of a task nearest to a home configuration: the *naive* configuration.

A programmer who jogs the robot from its home configuration ``q_home`` to a hole and records the
pose gets (about) the configuration on the hole's constraint manifold closest to home. Here that
is made precise: the naive configuration of a task is a minimiser of the joint-space distance

    d(q) = ||q - q_home||_2   (rad, every joint weighted alike)

over the task's manifold (TCP on the target point, tool z on the target axis; the rotation about
the axis free when the task says so) within the joint limits shrunk by the search's limit margin.
It is found by damped-least-squares IK started at ``q_home`` and at ``starts - 1`` configurations
perturbed around it, each followed by projected gradient descent of d^2 / 2 along the manifold
(null-space step ``-N (q - q_home)``, ``N = I - J^+ J`` of the task Jacobian rows, re-projected
by IK); the nearest converged, collision-free one is returned (a local minimiser, the nearest one
among the starts). No stiffness enters: it is the reference the optimised configurations are
compared with (the report's *gain over a naive configuration*, ``docs/study.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, UnreachableError
from .ik import NumericIK, joint_bounds, task_residual
from .task import Task

__all__ = ["home_configuration", "nearest_configuration", "NearestResult"]

Array = NDArray[np.float64]


def home_configuration(robot, home_q: ArrayLike | None = None) -> Array:
    """The home configuration (n,) rad: ``home_q`` checked (length, finite, within the joint
    limits), or by default the zero configuration clipped into the joint limits.

    Raises:
        InputError: wrong length, a non-finite value or a value outside the joint limits (named).
    """
    if home_q is None:
        return np.clip(np.zeros(robot.n), robot.lower, robot.upper)
    q = np.asarray(home_q, float).reshape(-1)
    if q.size != robot.n:
        raise InputError(f"{q.size} values; the robot {robot.name} has {robot.n} joints "
                         f"({', '.join(robot.joint_names)}), rad in URDF order")
    bad = np.flatnonzero(~np.isfinite(q) | (q < robot.lower - 1e-12) | (q > robot.upper + 1e-12))
    if bad.size:
        j = int(bad[0])
        raise InputError(f"{robot.joint_names[j]} = {float(q[j])!r} rad is outside its limits "
                         f"[{robot.lower[j]:.4g}, {robot.upper[j]:.4g}] rad")
    return q


@dataclass(frozen=True)
class NearestResult:
    """The naive configuration of a task.

    Attributes:
        q: (n,) rad, URDF joint order.
        distance: ``||q - q_home||_2``, rad.
        q_home: (n,) the home configuration used, rad.
        stationarity: ``||N (q - q_home)||_2`` (rad) at the result: ~0 at a minimiser on the
            manifold (not at a joint bound).
    """

    q: Array
    distance: float
    q_home: Array
    stationarity: float


def _rows(robot, task: Task, q: Array) -> tuple[Array, Array]:
    Tq, J = robot.fk_and_jacobian(q, check=False)
    r, Jr = task_residual(Tq, J, task.T_base_target, free_rotation=task.free_rotation, axial=task.axial_offset)
    rows = list(task.constrained_rows)
    return r[..., rows], Jr[..., rows, :]


def _null_step(robot, task: Task, q: Array, q_home: Array) -> Array:
    """``N (q - q_home)`` (B, n) with ``N = I - J^+ J`` of the task rows at q (B, n)."""
    _, Jk = _rows(robot, task, q)
    d = q - q_home
    # J^+ J d = J^T (J J^T)^-1 J d  (J has full row rank away from singularities; lstsq otherwise)
    Jd = np.einsum("bij,bj->bi", Jk, d)
    y = np.stack([np.linalg.lstsq(Jk[b] @ Jk[b].T, Jd[b], rcond=1e-12)[0] for b in range(q.shape[0])])
    return d - np.einsum("bij,bi->bj", Jk, y)


def nearest_configuration(robot, task: Task, q_home: ArrayLike | None = None, *, limit_margin: float = 0.0,
                          checker=None, clearance: float = 0.0, starts: int = 8, spread: float = 0.3, iters: int = 200,
                          seed: int = 0) -> NearestResult:
    """The naive configuration of ``task`` (see the module docstring).

    Args:
        robot: the robot with its tool (TCP).
        task: the target (its stroke is not used here).
        q_home: (n,) rad; default :func:`home_configuration` (zero, clipped into the limits).
        limit_margin: rad kept from every joint limit (the search's ``limit_margin``).
        checker: a :class:`~stiffopt.optimise.collision.CollisionChecker` or None; ``clearance``
            (m) the clearance a configuration must keep.
        starts: IK starts: ``q_home`` and ``starts - 1`` uniform perturbations of +-``spread`` rad.
        iters: projected-descent iterations.

    Raises:
        UnreachableError: no start converges onto the task within the limits (collision free).
    """
    if starts < 1 or iters < 0:
        raise InputError(f"starts = {starts}, iters = {iters}; need starts >= 1 and iters >= 0")
    home = home_configuration(robot, q_home)
    lo, hi = joint_bounds(robot, limit_margin)
    rng = np.random.default_rng(seed)
    S = np.vstack([home[None], home + rng.uniform(-spread, spread, (max(starts, 1) - 1, robot.n))])
    S = np.clip(S, lo, hi)
    ik = NumericIK(max_iter=200, tol_pos=1e-10, tol_rot=1e-9, max_step=0.2)
    q, ok, _ = ik.solve_task(robot, task.T_base_target, S, free_rotation=task.free_rotation,
                             axial=task.axial_offset, bounds=(lo, hi))
    proj = NumericIK(max_iter=30, tol_pos=1e-10, tol_rot=1e-9, max_step=0.1)
    alpha = np.full(q.shape[0], 0.5)
    for _ in range(iters):
        a = np.flatnonzero(ok)
        if a.size == 0:
            break
        g = _null_step(robot, task, q[a], home)
        if np.max(np.linalg.norm(g, axis=1)) < 1e-10:
            break
        qn = np.clip(q[a] - alpha[a, None] * g, lo, hi)
        qn, conv, _ = proj.solve_task(robot, task.T_base_target, qn, free_rotation=task.free_rotation,
                                      axial=task.axial_offset, bounds=(lo, hi))
        better = conv & (np.linalg.norm(qn - home, axis=1) < np.linalg.norm(q[a] - home, axis=1) - 1e-14)
        q[a[better]] = qn[better]
        alpha[a[better]] = np.minimum(alpha[a[better]] * 1.5, 1.0)
        alpha[a[~better]] *= 0.5
        if np.all(alpha[a] < 1e-8):
            break
    if checker is not None and np.any(ok):
        a = np.flatnonzero(ok)
        ok[a] &= ~np.asarray(checker.in_collision(q[a], clearance), bool)
    if not np.any(ok):
        raise UnreachableError("no IK solution near the home configuration (within the joint limits"
                               + (", collision free" if checker is not None else "") + ")")
    dist = np.where(ok, np.linalg.norm(q - home, axis=1), np.inf)
    b = int(np.argmin(dist))
    stat = float(np.linalg.norm(_null_step(robot, task, q[b][None], home)[0]))
    return NearestResult(q[b].copy(), float(dist[b]), home, stat)

