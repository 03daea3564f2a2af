"""Samples of the redundancy at every waypoint, and the naive path.

At waypoint i the global search :func:`stiffopt.optimise.optimise` gives the waypoint's optimum and
its distinct solutions (IK branches, arm angles). Around them, IK from perturbed seeds at sampled
tool rotations adds free rotation x self-motion samples. Independently of what those seeds reach,
a *branch cover* solves IK from seeds on every IK branch (every sign pattern of the branch joints of
:func:`stiffopt.optimise.branches.branch_joints`: the iiwa's q2, q4, q6, a UR's elbow and wrist; the
shoulder as joint 1 turned by pi) at a stratified grid of tool rotations over the whole circle, with
the other joints spread over their range (the self-motion). Per waypoint, up to ``samples``
distinct feasible configurations (joint-space distance > ``max_joint_step / 4``) are kept,
cheapest first, plus the cheapest of every branch found and of every rotation sector of it.

Samples of the neighbouring waypoints are carried over by continuous IK (forward, then backward),
so that chains of configurations that can follow each other exist in every layer: the carried
subset holds the cheapest sample of every branch first, then a farthest-point fill, so no branch
is dropped because another is cheaper where the chain starts.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from ..errors import UnreachableError
from ..optimise import NumericIK, OptimiseResult, optimise
from ..optimise.branches import branch_joints
from ..optimise.options import SEED_LIMIT
from .problem import Toolpath

__all__ = ["WaypointSamples", "sample_waypoints", "naive_path", "branch_codes", "branch_cover", "pursuit_chain"]

Array = NDArray[np.float64]


@dataclasses.dataclass
class WaypointSamples:
    """Samples of every waypoint: ``q[i]`` (K_i, n) rad, ``cost[i]`` (K_i,), and the per-waypoint
    global search results (``optima[i].best`` is the waypoint's optimum)."""

    q: list[Array]
    cost: list[Array]
    optima: list[OptimiseResult]


def _keep(q: Array, c: Array, tol: float, limit: int, first: Array | None = None) -> tuple[Array, Array]:
    """Greedy distinct subset, cheapest first (rows of ``first`` are always kept)."""
    order = np.argsort(c, kind="stable")
    kept: list[int] = []
    base = np.empty((0, q.shape[1])) if first is None else first
    for i in order:
        if not np.isfinite(c[i]) or len(kept) >= limit:
            break
        ref = np.vstack([base, q[kept]]) if kept else base
        if ref.shape[0] and np.min(np.max(np.abs(ref - q[i]), axis=1)) < tol:
            continue
        kept.append(int(i))
    return q[kept], c[kept]


def branch_codes(tp: Toolpath, Q: Array) -> NDArray[np.int_]:
    """(B,) integer code of the IK branch of every row of Q (B, n): bit k set when
    ``sin(q_j - theta0) < 0`` for the k-th branch joint (:func:`branch_joints`), and the top bit
    when joint 1 is turned by more than pi/2 from the straight-ahead reach (the shoulder: the
    base joint of an arm points the other way)."""
    bj = branch_joints(tp.robot)
    Q = np.atleast_2d(Q)
    code = np.zeros(Q.shape[0], int)
    for k, (j, th) in enumerate(bj):
        code |= (np.sin(Q[:, j] - th) < 0).astype(int) << k
    return code


def _shoulder(tp: Toolpath, i: int, Q: Array) -> NDArray[np.bool_]:
    """(B,): the base joint points away from the waypoint (the arm reaches over its shoulder)."""
    p = tp.T[i, :3, 3]
    az = np.arctan2(p[1], p[0])
    return np.cos(Q[:, 0] - az) < 0


def _diverse(q: Array, c: Array, tol: float, limit: int, codes: NDArray[np.int_] | None = None
             ) -> tuple[Array, Array]:
    """Farthest-point subset (joint-space max-norm), starting from the cheapest finite sample
    (with ``codes``: the cheapest sample of every branch code first)."""
    f = np.flatnonzero(np.isfinite(c))
    if f.size == 0:
        return q[:0], c[:0]
    q, c = q[f], c[f]
    kept = [int(np.argmin(c))]
    if codes is not None:
        cf = codes[f]
        for k in np.unique(cf):
            r = np.flatnonzero(cf == k)
            j = int(r[np.argmin(c[r])])
            if j not in kept and len(kept) < limit:
                kept.append(j)
    dmin = np.min(np.max(np.abs(q[:, None, :] - q[kept][None, :, :]), axis=2), axis=1)
    while len(kept) < limit:
        j = int(np.argmax(dmin))
        if dmin[j] < tol:
            break
        kept.append(j)
        dmin = np.minimum(dmin, np.max(np.abs(q - q[j]), axis=1))
    return q[kept], c[kept]


def _carry(tp: Toolpath, i: int, Q: Array) -> tuple[Array, Array]:
    """Continue configurations Q (of a neighbour of waypoint i) onto waypoint i; feasible ones."""
    if Q.shape[0] == 0:
        return Q, np.empty(0)
    idx = np.full(Q.shape[0], i)
    q, ok = tp.project(idx, Q, max_step=tp.max_joint_step, max_iter=30)
    f = tp.feasible(idx, q, ok) & (np.max(np.abs(q - Q), axis=1) <= tp.max_joint_step)
    q = q[f]
    return q, tp.costs(np.full(q.shape[0], i), q)


def branch_cover(tp: Toolpath, i: int, rng: np.random.Generator, n_rot: int = 8, per_cell: int = 1
                 ) -> tuple[Array, Array]:
    """IK at waypoint i from seeds on every IK branch and rotation sector (module docstring):
    ``(q (K, n), cost (K,))`` of the feasible solutions (cost ``inf`` where it cannot be
    evaluated). Seeds: for every sign pattern of the branch joints and both shoulder
    directions, ``per_cell`` seeds per tool rotation of a stratified grid of ``n_rot`` over
    [-pi, pi) (one rotation when the rotation is fixed), the other joints uniform in their
    limits with margin."""
    robot, task = tp.robot, tp.tasks[i]
    n = robot.n
    lo, hi = tp.bounds
    bj = branch_joints(robot)
    n_rot = n_rot if task.free_rotation else 1
    patterns = 2 ** len(bj)
    m = patterns * 2 * n_rot * per_cell
    seeds = lo + (hi - lo) * rng.random((m, n))
    cell = np.arange(m)
    pat, shoulder = cell % patterns, (cell // patterns) % 2
    for k, (j, th) in enumerate(bj):
        # sin(q_j - th) of the wanted sign: q_j = th + u (u in (0, pi)) or th - u, moved into the
        # limits by multiples of 2 pi when they allow it
        u = 0.15 + (np.pi - 0.3) * rng.random(m)
        v = th + np.where((pat >> k) & 1, -u, u)
        for shift in (0.0, 2 * np.pi, -2 * np.pi):
            w = v + shift
            inside = (w >= lo[j]) & (w <= hi[j])
            seeds[inside, j] = w[inside]
            v = np.where(inside, w, v)
    # the shoulder: joint 1 towards the waypoint or away from it
    p = tp.T[i, :3, 3]
    az = np.arctan2(p[1], p[0]) + np.where(shoulder == 1, np.pi, 0.0) + 0.6 * (rng.random(m) - 0.5)
    az = (az + np.pi) % (2 * np.pi) - np.pi
    for shift in (0.0, 2 * np.pi, -2 * np.pi):
        w = az + shift
        inside = (w >= lo[0]) & (w <= hi[0])
        seeds[inside, 0] = w[inside]
    if task.free_rotation:
        r = (cell // (2 * patterns)) % n_rot
        phi = -np.pi + 2 * np.pi * (r + rng.random(m)) / n_rot
    else:
        phi = np.zeros(m)
    qp, ok, _ = NumericIK(max_iter=60, margin=tp.options.limit_margin, stall=10).solve_task(
        robot, task.targets(phi), seeds)
    f = tp.feasible(np.full(m, i), qp, ok)
    q = qp[f]
    # the entry-point cost ranks them (a hole's stroke is followed only for the kept ones)
    return q, tp.entry_costs(np.full(q.shape[0], i), q)


def _cover_keep(tp: Toolpath, i: int, q: Array, c: Array, tol: float, sectors: int = 6) -> tuple[Array, Array]:
    """The cheapest sample of every (branch, shoulder, rotation sector) cell present in q."""
    if q.shape[0] == 0:
        return q, c
    code = branch_codes(tp, q) * 2 + _shoulder(tp, i, q)
    if tp.free_rotation:
        phi, _ = tp.tasks[i].pose_parameters(tp.robot.fk(q, check=False))
        sec = np.floor((phi + np.pi) / (2 * np.pi) * sectors).astype(int) % sectors
        code = code * sectors + sec
    keep = []
    for k in np.unique(code):
        r = np.flatnonzero((code == k) & np.isfinite(c))
        if r.size:
            keep.append(int(r[np.argmin(c[r])]))
    keep = np.array(sorted(keep, key=lambda j: c[j]), int)
    return _keep(q[keep], c[keep], tol, keep.size)


def sample_waypoints(tp: Toolpath, samples: int = 24, seed: int = 0, perturb: float = 0.3) -> WaypointSamples:
    """Sample every waypoint of ``tp`` (see the module docstring).

    Raises:
        UnreachableError: a waypoint has no feasible configuration (names the waypoint and why).
    """
    rng = np.random.default_rng(seed)
    W, n = tp.W, tp.robot.n
    tol = tp.max_joint_step / 4
    optima: list[OptimiseResult] = []
    own_q: list[Array] = []
    own_c: list[Array] = []
    for i, task in enumerate(tp.tasks):
        opts = tp.options.replace(seed=(tp.options.seed + i) % SEED_LIMIT)
        res = optimise(tp.robot, task, tp.metric_at(i), tp.processes[i], options=opts, checker=tp.checker)
        if not res.reachable:
            raise UnreachableError(f"path waypoint {i} at {np.round(task.T_base_target[:3, 3], 4).tolist()} m "
                                   f"is unreachable ({res.reason})")
        optima.append(res)
        tp.evaluated += res.evaluated
        S = np.array([s.q for s in res.solutions])
        # free rotation x self-motion around every solution
        reps = max(1, int(np.ceil(samples / max(len(S), 1))))
        seeds = np.repeat(S, reps, axis=0) + perturb * rng.standard_normal((len(S) * reps, n))
        if task.free_rotation:
            phi = rng.uniform(-np.pi, np.pi, seeds.shape[0])
        else:
            phi = np.zeros(seeds.shape[0])
        T6 = task.targets(phi)
        qp, ok, _ = NumericIK(max_iter=40, margin=tp.options.limit_margin).solve_task(tp.robot, T6, seeds)
        idx = np.full(qp.shape[0], i)
        f = tp.feasible(idx, qp, ok)
        qa = np.vstack([S, qp[f]])
        ca = np.concatenate([[s.ranking_cost for s in res.solutions], tp.costs(idx[f], qp[f])])
        q, c = _keep(qa, ca, tol, samples)
        # every branch and rotation sector, whatever the seeds above reached
        qb, cb = branch_cover(tp, i, rng)
        qb, cb = _cover_keep(tp, i, qb, cb, tol)
        if qb.shape[0]:
            qb, cb = _keep(qb, cb, tol, qb.shape[0], first=q)
            if tp.tasks[i].stroke is not None:
                cb = tp.costs(np.full(qb.shape[0], i), qb)
            f = np.isfinite(cb)
            q, c = np.vstack([q, qb[f]]), np.r_[c, cb[f]]
        own_q.append(q)
        own_c.append(c)
    # carry chains forward, then backward: a diverse subset of the neighbour's samples (its own
    # and those carried in the same direction), so that distant branches survive
    fwd_q: list[Array] = [np.empty((0, n))] * W
    fwd_c: list[Array] = [np.empty(0)] * W
    bwd_q: list[Array] = [np.empty((0, n))] * W
    bwd_c: list[Array] = [np.empty(0)] * W
    for i in range(1, W):
        qs = np.vstack([own_q[i - 1], fwd_q[i - 1]])
        q, c = _diverse(qs, np.r_[own_c[i - 1], fwd_c[i - 1]], tol, samples, branch_codes(tp, qs))
        fwd_q[i], fwd_c[i] = _carry(tp, i, q)
    for i in range(W - 2, -1, -1):
        qs = np.vstack([own_q[i + 1], bwd_q[i + 1]])
        q, c = _diverse(qs, np.r_[own_c[i + 1], bwd_c[i + 1]], tol, samples, branch_codes(tp, qs))
        bwd_q[i], bwd_c[i] = _carry(tp, i, q)
    Qs, Cs = [], []
    for i in range(W):
        q = np.vstack([own_q[i], fwd_q[i], bwd_q[i]])
        c = np.r_[own_c[i], fwd_c[i], bwd_c[i]]
        f = np.isfinite(c)
        Qs.append(q[f])
        Cs.append(c[f])
    return WaypointSamples(Qs, Cs, optima)


def naive_path(tp: Toolpath, q0: Array) -> tuple[Array, str]:
    """Start at ``q0`` (the first waypoint's optimum) and follow the path by continuous IK.

    Returns:
        ``(q (W, n), reason)``: ``reason`` is "" when every waypoint was reached continuously and
        collision free; else it names the first failing waypoint (rows from there on are NaN).
    """
    W, n = tp.W, tp.robot.n
    Q = np.full((W, n), np.nan)
    Q[0] = q0
    if not tp.node_free(q0[None])[0]:
        return Q, "the first waypoint's optimum collides" + (
            f" ({tp.retract_configs(q0[None])[2][0]})" if tp.kind == "drilling" and tp.collision_free(q0[None])[0] else "")
    for i in range(1, W):
        q, ok = tp.project(np.array([i]), Q[i - 1][None], max_step=tp.max_joint_step / 2, max_iter=40)
        if not tp.feasible(np.array([i]), q, ok)[0]:
            return Q, f"waypoint {i} not reached by continuous IK within the margins"
        why = tp.step_reason(i - 1, Q[i - 1], q[0])
        if not why and not tp.node_free(q)[0]:
            why = "collision" + (f" ({tp.retract_configs(q)[2][0]})" if tp.kind == "drilling" else "")
        if why:
            return Q, f"waypoint {i}: {why}"
        Q[i] = q[0]
    return Q, ""


def pursuit_chain(tp: Toolpath, i0: int, q0: Array, targets: Array, speed: float = 0.9) -> Array | None:
    """A chain through every waypoint that starts at ``q0`` (n,) on waypoint ``i0`` and, outwards
    in both directions, moves each next configuration towards that waypoint's ``targets[i]``
    (W, n) as fast as the step limit allows (every joint at most ``speed * max_joint_step`` before
    the IK projection): ``(W, n)`` rad, or None when a step fails (IK, margins, step limit).
    Started at the bottleneck waypoint's optimum with each waypoint's own optimum on the same
    branch as targets, it is the path whose neighbours give way as fast as they can."""
    W, s = tp.W, tp.max_joint_step
    Q = np.full((W, q0.size), np.nan)
    Q[i0] = q0
    for rng_ in (range(i0 + 1, W), range(i0 - 1, -1, -1)):
        for i in rng_:
            prev = Q[i - 1] if i > i0 else Q[i + 1]
            step = np.clip(targets[i] - prev, -speed * s, speed * s)
            q, ok = tp.project(np.array([i]), (prev + step)[None], max_step=s, max_iter=30)
            if not tp.feasible(np.array([i]), q, ok)[0] or np.max(np.abs(q[0] - prev)) > s:
                # the plain continuation as a fallback
                q, ok = tp.project(np.array([i]), prev[None], max_step=s, max_iter=30)
                if not tp.feasible(np.array([i]), q, ok)[0] or np.max(np.abs(q[0] - prev)) > s:
                    return None
            Q[i] = q[0]
    return Q
