"""When two joint configurations are the same solution, and which IK branch a configuration is on.

**Distinct solutions.** Two configurations are the same when their joint-space distance is below a
tolerance, where a revolute joint whose range spans 2 pi or more (continuous joints, the +-2 pi
joints of UR arms) counts its difference the shorter way round: ``q`` and ``q + 2 pi`` are one
configuration (:meth:`stiffopt.Robot.joint_distance`). :func:`cluster` picks representatives with
this distance.

**Branch labels.** IK branches (shoulder, elbow, wrist) are separated by singular configurations.
:func:`branch_joints` finds, for any robot, the revolute joints ``j`` for which fixing
``q_j = theta0`` (found by a scan of ``q_j``, e.g. 0, pi/2 or an offset elbow's angle) makes every
sampled configuration singular, either by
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

from .. import kinematics as kin

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["cluster", "branch_joints", "branch_label", "distance"]

Array = NDArray[np.float64]

_CACHE: "weakref.WeakKeyDictionary[Robot, tuple[tuple[int, float], ...]]" = weakref.WeakKeyDictionary()


_PERIODIC: "weakref.WeakKeyDictionary[Robot, NDArray[np.bool_] | None]" = weakref.WeakKeyDictionary()


def _periodic(robot, n: int) -> NDArray[np.bool_] | None:
    """``robot.periodic`` (None when no joint is periodic), looked up once per robot."""
    try:
        return _PERIODIC[robot]
    except (KeyError, TypeError):
        pass
    per = np.asarray(getattr(robot, "periodic", np.zeros(n, bool)))
    out = per.copy() if np.any(per) else None
    try:
        _PERIODIC[robot] = out
    except TypeError:  # not weak-referenceable: looked up every time
        pass
    return out


def distance(robot: "Robot", qa: Array, qb: Array, mask: NDArray[np.bool_] | None = None) -> Array:
    """Joint-space distance between ``qa`` (..., n) and ``qb`` (..., n) over the joints in
    ``mask`` (default all), periodic joints the shorter way round; rad (m for prismatic)."""
    d = np.asarray(qa, dtype=float) - np.asarray(qb, dtype=float)
    per = _periodic(robot, d.shape[-1])
    if per is not None:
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


def _measure(J: Array) -> Array:
    """Singularity measure per sample (K, 6, n) -> (K,): the smaller of sigma_6 / sigma_1 (rank of
    the Jacobian) and the smallest sine of the angle between two joint screws (parallel columns)."""
    s = np.linalg.svd(J, compute_uv=False)
    rank = s[:, min(5, J.shape[2] - 1)] / np.maximum(s[:, 0], 1e-300) if J.shape[2] >= 6 else np.ones(J.shape[0])
    G = np.einsum("kia,kib->kab", J, J)
    d = np.einsum("kaa->ka", G)
    num = d[:, :, None] * d[:, None, :] - G**2
    den = np.maximum(d[:, :, None] * d[:, None, :], 1e-300)
    sin = np.sqrt(np.clip(num, 0, None) / den)
    n = J.shape[2]
    iu = _triu(n)
    pair = sin[:, iu[0], iu[1]].min(axis=1) if n > 1 else np.ones(J.shape[0])
    return np.minimum(rank, pair)


_TRIU: dict[int, tuple[Array, Array]] = {}


def _triu(n: int) -> tuple[Array, Array]:
    if n not in _TRIU:
        _TRIU[n] = np.triu_indices(n, 1)
    return _TRIU[n]


def branch_joints(robot: "Robot", samples: int = 6, seed: int = 12345, grid: int = 73
                  ) -> tuple[tuple[int, float], ...]:
    """``(joint index, theta0)`` of the joints whose sign tells IK branches apart (module
    docstring); cached per robot.

    For each revolute joint ``j``, ``q_j`` is scanned over [-pi, pi) at random values of the other
    joints; ``j`` is a branch joint when every sample is singular at the same ``q_j = theta0``
    (modulo pi) and none is singular at a generic ``q_j``. ``theta0`` is refined by golden-section
    search and snapped to 0 or +-pi/2 within 1e-6 rad."""
    if robot in _CACHE:
        return _CACHE[robot]
    rng = np.random.default_rng(seed)
    n = robot.n
    lo = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    Q = lo + (hi - lo) * rng.random((samples, n))

    def meas(j: int, th: Array) -> Array:  # (samples, len(th))
        Qj = np.repeat(Q[:, None, :], th.size, axis=1)
        Qj[:, :, j] = th[None, :]
        return _measure(robot.jacobian(Qj.reshape(-1, n), check=False)).reshape(samples, th.size)

    if np.any(_measure(robot.jacobian(Q, check=False)) < 1e-6):
        _CACHE[robot] = ()
        return ()
    out = []
    kinds = robot.chain.kinds
    ths = -np.pi + 2 * np.pi * np.arange(grid) / grid
    for j in range(n):
        if kinds[j] != kin.REVOLUTE:
            continue
        def inside(th: float) -> bool:  # a branch boundary the joint can cross (th or th +- pi)
            return any(lo[j] < t < hi[j] for t in (th, th + np.pi, th - np.pi))

        cand = [th for th in (0.0, np.pi / 2) if inside(th)]
        sing = np.all(meas(j, np.array(cand)) < 1e-7, axis=0) if cand else []  # one batch for both
        fixed = [th for th, ok in zip(cand, sing) if ok]
        if fixed:  # singular at 0 or pi/2 whatever the other joints: no scan needed
            out.append((j, fixed[0]))
            continue
        m = meas(j, ths)
        if np.all(m == m[:, :1]):
            # q_j changes nothing the measure sees (a last joint turning the TCP about its own
            # axis): the samples are not singular (checked above) at any q_j, so never a branch
            continue
        arg = ths[np.argmin(m, axis=1)]
        # the same angle modulo pi in every sample
        ref = arg[0]
        dev = (arg - ref + np.pi / 2) % np.pi - np.pi / 2
        if np.max(np.abs(dev)) > 2.5 * (2 * np.pi / grid):
            continue
        # golden-section refinement of the mean measure around the common minimum
        a, b = ref - 2 * np.pi / grid, ref + 2 * np.pi / grid
        g = (np.sqrt(5) - 1) / 2
        for _ in range(60):
            c, d = b - g * (b - a), a + g * (b - a)
            mc, md = meas(j, np.array([c, d])).max(axis=0)  # both points in one batch
            if mc < md:
                b = d
            else:
                a = c
        th0 = 0.5 * (a + b)
        th0 = (th0 + np.pi / 2) % np.pi - np.pi / 2  # in [-pi/2, pi/2)
        for snap in (0.0, np.pi / 2, -np.pi / 2):
            if abs(th0 - snap) < 1e-6:
                th0 = snap
        if inside(th0) and np.all(meas(j, np.array([th0])) < 1e-7):
            out.append((j, float(abs(th0) if abs(abs(th0) - np.pi / 2) < 1e-12 else th0)))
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
