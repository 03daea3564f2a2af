"""When two joint configurations are the same solution, and which IK branch a configuration is on.

**Distinct solutions.** Two configurations are the same when their joint-space distance is below a
tolerance, where a revolute joint whose range spans 2 pi or more (continuous joints, the +-2 pi
joints of UR arms) counts its difference the shorter way round: ``q`` and ``q + 2 pi`` are one
configuration (:meth:`stiffopt.Robot.joint_distance`). :func:`cluster` picks representatives with
this distance.

**Branch labels.** IK branches (shoulder, elbow, wrist) are separated by singular configurations.
:func:`branch_joints` finds, for any robot, the revolute joints ``j`` for which fixing
``q_j = theta0`` (``theta0`` = 0 or pi/2) makes every sampled configuration singular, either by
dropping the rank of the 6 x n Jacobian (a stretched elbow, a UR wrist) or by making two joint
screws parallel (the iiwa's joints 1 and 3 when ``q2 = 0``). The branch of ``q`` is then the sign of
``sin(q_j - theta0)`` for each such joint (:func:`branch_label`), e.g. ``"+-+"`` for the iiwa's
q2, q4, q6 or ``"+-"`` for a UR arm's elbow and wrist (q3, q5): robot-independent, found from the
kinematics, and unchanged by adding 2 pi to a joint.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["cluster", "branch_joints", "branch_label", "distance"]

Array = NDArray[np.float64]

_CACHE: "weakref.WeakKeyDictionary[Robot, tuple[tuple[int, float], ...]]" = weakref.WeakKeyDictionary()


def distance(robot: "Robot", qa: Array, qb: Array, mask: NDArray[np.bool_] | None = None) -> Array:
    """Joint-space distance between ``qa`` (..., n) and ``qb`` (..., n) over the joints in
    ``mask`` (default all), periodic joints the shorter way round; rad (m for prismatic)."""
    d = np.asarray(qa, dtype=float) - np.asarray(qb, dtype=float)
    per = np.asarray(getattr(robot, "periodic", np.zeros(d.shape[-1], bool)))
    if np.any(per):
        d = d.copy()
        d[..., per] = (d[..., per] + np.pi) % (2 * np.pi) - np.pi
    if mask is not None:
        d = d[..., mask]
    return np.linalg.norm(d, axis=-1)


def cluster(robot: "Robot", q: Array, order: Array, tol: float, accept: Callable[[int], bool], limit: int,
            mask: NDArray[np.bool_] | None = None) -> list[int]:
    """Indices (into ``q`` (B, n)) of distinct representatives, taken in ``order``: a
    configuration farther than ``tol`` (:func:`distance` over ``mask``) from every kept one is a
    new solution if ``accept(i)``; at most ``limit`` are kept."""
    kept: list[int] = []
    rejected: list[int] = []
    for i in order:
        if len(kept) >= limit:
            break
        if kept and np.min(distance(robot, q[kept], q[i], mask)) < tol:
            continue
        if rejected and np.min(distance(robot, q[rejected], q[i], mask)) < 1e-3:
            continue
        if accept(int(i)):
            kept.append(int(i))
        else:
            rejected.append(int(i))
            if len(rejected) > 4 * limit:
                break
    return kept


def _singular(J: Array, rtol: float = 1e-7) -> NDArray[np.bool_]:
    """Per sample (K, 6, n): Jacobian rank below min(6, n) or two parallel columns."""
    s = np.linalg.svd(J, compute_uv=False)
    rank_drop = s[:, -1] < rtol * s[:, 0] if J.shape[2] <= 6 else np.zeros(J.shape[0], bool)
    if J.shape[2] > 6:
        rank_drop = np.linalg.svd(J, compute_uv=False)[:, 5] < rtol * s[:, 0]
    n = J.shape[2]
    par = np.zeros(J.shape[0], bool)
    for a in range(n):
        for b in range(a + 1, n):
            sp = np.linalg.svd(J[:, :, [a, b]], compute_uv=False)
            par |= sp[:, 1] < rtol * np.maximum(sp[:, 0], 1e-300)
    return rank_drop | par


def branch_joints(robot: "Robot", samples: int = 6, seed: int = 12345) -> tuple[tuple[int, float], ...]:
    """``(joint index, theta0)`` of the joints whose sign tells IK branches apart (module docstring);
    cached per robot."""
    if robot in _CACHE:
        return _CACHE[robot]
    from .. import kinematics as kin

    rng = np.random.default_rng(seed)
    n = robot.n
    lo = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    Q = lo + (hi - lo) * rng.random((samples, n))
    base_sing = _singular(robot.jacobian(Q, check=False))
    out = []
    kinds = robot.chain.kinds
    for j in range(n):
        if kinds[j] != kin.REVOLUTE:
            continue
        for th in (0.0, np.pi / 2):
            if not (lo[j] < th < hi[j]):
                continue
            Qj = Q.copy()
            Qj[:, j] = th
            if np.all(_singular(robot.jacobian(Qj, check=False))) and not np.any(base_sing):
                out.append((j, th))
                break
    res = tuple(out)
    _CACHE[robot] = res
    return res


def branch_label(robot: "Robot", q: Array) -> str:
    """Signs (``+``/``-``) of ``sin(q_j - theta0)`` over :func:`branch_joints`; "" if none."""
    q = np.asarray(q, dtype=float)
    return "".join("+" if np.sin(q[j] - th) >= 0 else "-" for j, th in branch_joints(robot))


def branch_names(robot: "Robot") -> list[str]:
    """Names of the branch joints, in label order."""
    return [robot.joint_names[j] for j, _ in branch_joints(robot)]
