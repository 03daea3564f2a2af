"""Global search for the joint configuration that minimises a metric over a task's redundancy.

Algorithm (deterministic for a given ``SearchOptions.seed``):

1. **Global multi-start.** ``starts`` random joint seeds (uniform within the joint limits shrunk by
   ``limit_margin``), each paired with a stratified sample of the free rotation about the tool
   axis (and of the axial offset, if free), are solved to full 6-D poses by the IK solver all at
   once (:class:`~stiffopt.optimise.ik.NumericIK` by default; any
   :class:`~stiffopt.optimise.ik.IKSolver` can replace it).
2. **Screening.** Converged configurations are scored in one batched metric call; those below the
   singularity margin (smallest singular value of the task Jacobian) are dropped.
3. **Clustering.** In increasing cost order, a configuration farther than ``distinct_tol`` (rad,
   joint-space Euclidean distance, leaving out joints that only spin the tool about the free
   axis, like the iiwa's joint 7 with a drill on its axis) from every kept one starts a new cluster (different
   shoulder/elbow/wrist branches or arm angles); the collision checker is called only for these
   cluster representatives, and the best ``refine`` collision-free ones are kept.
4. **Local refinement on the constraint manifold.** For all kept candidates at once: an
   orthonormal basis ``N`` of the null space of the task Jacobian spans the self-motion (plus the
   free rotation / axial offset); the cost's gradient and Hessian in these coordinates come from
   central finite differences of probes ``q + h N e`` re-projected onto the manifold by IK; a
   trust-region Newton step (or steepest descent where the Hessian is not positive definite) is
   tried, re-projected by IK (joint limits with margin enforced by the projection), checked for
   the singularity margin and collisions, and accepted only if it lowers the cost.
5. **Results.** Refined solutions are de-duplicated and ranked; the worst feasible configuration
   among the screened samples is reported too. With a :class:`~stiffopt.optimise.task.Stroke`,
   every solution is followed along the feed by continuous IK and ranked by its stroke metric.

The manifold has dimension ``n - len(task.constrained_rows)`` (2 for the iiwa drilling a hole:
7 joints, 5 constraints). Collision checks are done for candidate solutions only, never inside IK
iterations.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .. import kinematics as kin
from ..errors import IncompatibleError, InputError, SingularityError
from ..metrics.base import Metric
from .branches import branch_label, branch_names, cluster, distance
from .collision import CollisionChecker
from .ik import IKSolver, NumericIK, ik_solver, joint_bounds, task_residual
from .result import OptimiseResult, Solution, StrokeResult
from .options import SEED_LIMIT, SearchOptions
from .task import Task

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["SearchOptions", "Pool", "search_pool", "optimise", "optimise_many", "evaluate_stroke",
           "evaluate_strokes", "stroke_for_metric", "MultiResult"]

Array = NDArray[np.float64]


class _Evaluator:
    """Counts metric evaluations; all calls are batched (B, n).

    Metrics with a prepared path (:meth:`~stiffopt.metrics.base.Metric.prepare`: the stiffness
    model's compiled ``q -> m`` or ``q -> C_x`` with the process validated once) are called through
    it (same values); any other metric (duck-typed objects, metrics that override ``cost``) through
    its ``cost`` / ``evaluate``."""

    def __init__(self, robot, metric, process):
        self.robot, self.metric, self.process = robot, metric, process
        self.count = 0
        key = (id(robot), id(metric), id(process))
        hit = _EVAL_SETUP.get(key)
        if hit is None or hit[0] is not robot or hit[1] is not metric or hit[2] is not process:
            hit = (robot, metric, process) + _evaluator_setup(robot, metric, process)
            if len(_EVAL_SETUP) >= 64:
                _EVAL_SETUP.clear()
            _EVAL_SETUP[key] = hit
        self.kw, self.direct, self.sign = hit[3:]

    def cost(self, q: Array) -> Array:
        q = np.asarray(q, dtype=float)
        if q.shape[0] == 0:
            return np.empty(0)
        self.count += q.shape[0]
        if self.direct is not None:
            v = np.asarray(self.direct(q), dtype=float).reshape(q.shape[0])
            c = v if self.sign > 0 else -v
        else:
            c = np.asarray(self.metric.cost(self.robot, q, self.process, **self.kw), dtype=float).reshape(q.shape[0])
        return np.where(np.isfinite(c), c, np.inf)

    def cost_and_value(self, q: Array) -> tuple[Array, Array]:
        """``(cost(q), value(q))``; one metric evaluation where the value gives the cost."""
        q = np.asarray(q, dtype=float)
        if self.direct is None or q.shape[0] == 0:
            return self.cost(q), self.value(q) if q.shape[0] else np.empty(0)
        self.count += q.shape[0]
        v = np.asarray(self.direct(q), dtype=float).reshape(q.shape[0])
        c = v if self.sign > 0 else -v
        return np.where(np.isfinite(c), c, np.inf), v

    def value(self, q: Array) -> Array:
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if self.direct is not None:
            return np.asarray(self.direct(q), dtype=float).reshape(q.shape[0])
        return np.asarray(self.metric.evaluate(self.robot, q, self.process, **self.kw), dtype=float).reshape(q.shape[0])


_EVAL_SETUP: dict = {}  # (id robot, id metric, id process) -> (robot, metric, process, kw, direct, sign)


def _evaluator_setup(robot, metric, process) -> tuple:
    """``(kw, direct, sign)`` of an :class:`_Evaluator` (built once per robot, metric and process:
    the many searches and strokes of a study share it)."""
    import inspect

    # stiffopt metrics take check=False (no joint-limit validation: FD probes may step a hair
    # past a limit); duck-typed metrics without the keyword are called plainly
    try:
        params = inspect.signature(metric.cost).parameters
        kw = {"check": False} if "check" in params or any(
            p.kind is p.VAR_KEYWORD for p in params.values()) else {}
    except (TypeError, ValueError):
        kw = {}
    direct = _direct_value(robot, metric, process) if kw else None
    return kw, direct, (-1.0 if getattr(metric, "better", "lower") == "higher" else 1.0)


def _direct_value(robot, metric, process):
    """``q (B, n) -> value (B,)`` equal to ``metric.evaluate(robot, q, process, check=False)``, the
    process validated once: the metric's :meth:`~stiffopt.metrics.base.Metric.prepare` (through the
    stiffness model's prepared path); None for duck-typed metrics and where there is none."""
    if not isinstance(metric, Metric):
        return None
    return metric.prepare(robot, process)


class _Problem:
    """The task constraint of one search: residuals, task Jacobian rows, projection."""

    def __init__(self, robot: "Robot", task: Task, margin: float):
        self.robot, self.task = robot, task
        self.free_rotation = task.free_rotation
        self.axial = task.axial_offset
        # rows constraining the manifold (axial offset free -> z not a constraint)
        self.rows = list(task.constrained_rows)
        self.rows_i64 = np.asarray(self.rows, dtype=np.int64)
        self.k = len(self.rows)
        self.d = robot.n - self.k
        self.bounds = joint_bounds(robot, margin)
        self.proj = NumericIK(max_iter=12, tol_pos=1e-9, tol_rot=1e-8, max_step=0.2)

    def jacobian_rows(self, q: Array, T_c: Array) -> Array:
        if kin.use_compiled():  # FK, Jacobian and residual in one compiled pass
            _, Jr = kin.kernels().task_rows(self.robot.chain, q, T_c, free_rotation=self.free_rotation,
                                            axial=self.axial)
            return Jr[:, self.rows, :]
        Tq, J = self.robot.fk_and_jacobian(q, check=False)
        _, Jr = task_residual(Tq, J, T_c, free_rotation=self.free_rotation, axial=self.axial)
        return Jr[:, self.rows, :]

    def sigma_min(self, q: Array, T_c: Array) -> Array:
        if q.shape[0] == 0:
            return np.empty(0)
        Jk = self.jacobian_rows(q, T_c)
        return np.linalg.svd(Jk, compute_uv=False)[:, -1]

    def margin_ok(self, q: Array, T_c: Array, margin: float) -> NDArray[np.bool_]:
        """``sigma_min(q, T_c) >= margin`` (the singularity-margin test), compiled where it can
        be (an approximate smallest singular value; numpy's SVD decides where it is within its
        error of the margin, so the answer is the reference's)."""
        if q.shape[0] == 0:
            return np.empty(0, dtype=bool)
        if self._fast_sigma():
            from .._kernels import refine as rk

            J, dec = rk.sigma_rows(self.robot.chain, q, T_c, self.free_rotation, self.axial, self.rows_i64, margin)
            return rk.margin_met(dec, J, margin)
        return self.sigma_min(q, T_c) >= margin

    def _fast_sigma(self) -> bool:
        if not (kin.use_compiled() and hasattr(self.robot, "chain")):
            return False
        from .._kernels.refine import HAVE_NUMBA

        return HAVE_NUMBA

    def spin_joints(self, q: Array, T_c: Array) -> NDArray[np.bool_]:
        """Joints that only spin the TCP about the free task axis at every q (e.g. the iiwa's joint 7
        with a drill on its axis): they change the free rotation, not the arm, so they are left
        out of the distance that tells solutions apart."""
        if not self.free_rotation or q.shape[0] == 0:
            return np.zeros(self.robot.n, dtype=bool)
        _, J = self.robot.fk_and_jacobian(q, axes="tcp", check=False)
        off = np.abs(J[:, :5, :]).max(axis=(0, 1))
        return off < 1e-9

    def project(self, q: Array, T_c: Array, bounded: bool = True, max_iter: int = 12):
        bounds = self.bounds if bounded else (np.full(self.robot.n, -np.inf), np.full(self.robot.n, np.inf))
        qp, ok, _ = self.proj.solve_task(self.robot, T_c, q, free_rotation=self.free_rotation,
                                         axial=self.axial, max_iter=max_iter, bounds=bounds)
        return qp, ok


def _probe_set(d: int) -> Array:
    """Null-space probe directions: +-e_i and e_i + e_j (i < j); shape (p, d)."""
    E = np.eye(d)
    P = [E[i] * s for i in range(d) for s in (1.0, -1.0)]
    P += [E[i] + E[j] for i in range(d) for j in range(i + 1, d)]
    return np.array(P)


def _fd_grad_hess(c0: Array, cp: Array, d: int, h: float) -> tuple[Array, Array]:
    """Gradient (K, d) and Hessian (K, d, d) from probe costs (K, p) laid out as in _probe_set."""
    K = c0.shape[0]
    g = np.empty((K, d))
    H = np.empty((K, d, d))
    for i in range(d):
        cpl, cmi = cp[:, 2 * i], cp[:, 2 * i + 1]
        g[:, i] = (cpl - cmi) / (2 * h)
        H[:, i, i] = (cpl - 2 * c0 + cmi) / h**2
    k = 2 * d
    for i in range(d):
        for j in range(i + 1, d):
            H[:, i, j] = H[:, j, i] = (cp[:, k] - cp[:, 2 * i] - cp[:, 2 * j] + c0) / h**2
            k += 1
    return g, H


def _refine(prob: _Problem, ev: _Evaluator, checker, opts: SearchOptions, q: Array, T_c: Array,
            c: Array, stats: dict, compiled: bool | None = None, clear: Array | None = None
            ) -> tuple[Array, Array]:
    """Trust-region Newton descent on the constraint manifold, batched over candidates.

    Each iteration computes the trial steps of every active candidate (:func:`_trials_numpy`, the
    reference, or :func:`_trials_compiled`, the same arithmetic in two compiled calls with the
    metric called in between) and then accepts, per candidate, the best collision-free trial
    that lowers the cost (:func:`_accept`). ``compiled``: None picks the compiled steps where
    they apply (numba, null-space dimension 1 or 2). ``clear`` (K,): the candidates' clearances,
    updated to those of the accepted steps (the checker's values when it accepted them)."""
    K, n = q.shape
    d = prob.d
    if d <= 0 or opts.refine_iters == 0:
        return q, c
    if compiled is None:
        compiled = _compiled_refine(prob)
    trials = _trials_compiled if compiled else _trials_numpy
    q, c = q.copy(), c.copy()
    alpha = np.full(K, 0.3)
    active = np.ones(K, dtype=bool)
    P = _probe_set(d)
    for _ in range(opts.refine_iters):
        A = np.flatnonzero(active)
        if A.size == 0:
            break
        stats["refine_iterations"] = stats.get("refine_iterations", 0) + 1
        Qtp, ct, pd, lN = trials(prob, ev, opts, q[A], T_c[A], c[A], alpha[A], P)
        _accept(checker, opts, stats, A, q, c, alpha, active, Qtp, ct, pd, lN, clear)
    return q, c


def _compiled_refine(prob: _Problem) -> bool:
    """The compiled refinement steps apply: numba in use, a kinematic chain, d in (1, 2)."""
    if not (kin.use_compiled() and hasattr(prob.robot, "chain")):
        return False
    from .._kernels.refine import HAVE_NUMBA, SUPPORTED_D

    return HAVE_NUMBA and prob.d in SUPPORTED_D


def _trials_numpy(prob: _Problem, ev: _Evaluator, opts: SearchOptions, qa: Array, Ta: Array, ca: Array,
                  aA: Array, P: Array) -> tuple[Array, Array, Array, Array]:
    """The reference step: ``(Qtp (Ka, 3, n), ct (Ka, 3), pd (Ka,), lN (Ka,))``: the projected trials
    (Newton or steepest-descent step capped at the trust radius, steepest descent at it and at a
    quarter of it), their costs (inf where infeasible), Newton step taken, Newton step length."""
    n, d, h = qa.shape[1], prob.d, opts.fd_step
    p = P.shape[0]
    Jk = prob.jacobian_rows(qa, Ta)
    _, _, Vt = np.linalg.svd(Jk)  # (Ka, n, n)
    N = np.swapaxes(Vt[:, prob.k:, :], 1, 2)  # (Ka, n, d)
    # probes re-projected onto the manifold (no bound clipping: tiny steps past a limit are fine)
    Q = qa[:, None, :] + h * np.einsum("knd,pd->kpn", N, P)
    Tq = Ta[0] if prob.free_rotation else np.repeat(Ta, p, axis=0)
    Qp, okp = prob.project(Q.reshape(-1, n), Tq, bounded=False, max_iter=6)
    cp = ev.cost(Qp).reshape(-1, p)
    cp = np.where(okp.reshape(-1, p), cp, np.inf)
    g, H = _fd_grad_hess(ca, cp, d, h)
    badfd = ~np.all(np.isfinite(cp), axis=1)
    gn = np.linalg.norm(g, axis=1)
    # Newton step where H is positive definite
    w, V = np.linalg.eigh(np.where(np.isfinite(H), H, 0.0))
    pd = (w[:, 0] > 1e-12 * np.maximum(np.abs(w[:, -1]), 1e-300)) & ~badfd
    winv = np.where(pd[:, None], 1.0 / np.where(pd[:, None], w, 1.0), 0.0)
    dN = -np.einsum("kij,kj,klj,kl->ki", V, winv, V, g)
    lN = np.linalg.norm(dN, axis=1)
    ghat = -g / np.maximum(gn, 1e-300)[:, None]
    ghat = np.where(np.isfinite(ghat), ghat, 0.0)
    tN = np.where(pd[:, None], dN * np.minimum(1.0, aA / np.maximum(lN, 1e-300))[:, None], aA[:, None] * ghat)
    trials = np.stack([tN, aA[:, None] * ghat, 0.25 * aA[:, None] * ghat], axis=1)  # (Ka, 3, d)
    nt = trials.shape[1]
    Qt = qa[:, None, :] + np.einsum("knd,ktd->ktn", N, trials)
    Tt = Ta[0] if prob.free_rotation else np.repeat(Ta, nt, axis=0)
    Qtp, okt = prob.project(Qt.reshape(-1, n), Tt, bounded=True, max_iter=10)
    ct = ev.cost(Qtp)
    sig = prob.sigma_min(Qtp, Tt)
    feas = okt & (sig >= opts.singularity_margin) & np.isfinite(ct)
    ct = np.where(feas, ct, np.inf).reshape(-1, nt)
    return Qtp.reshape(-1, nt, n), ct, pd, lN


def _trials_compiled(prob: _Problem, ev: _Evaluator, opts: SearchOptions, qa: Array, Ta: Array, ca: Array,
                     aA: Array, P: Array) -> tuple[Array, Array, Array, Array]:
    """:func:`_trials_numpy` with everything but the metric in two compiled calls
    (:mod:`stiffopt._kernels.refine`); the same values bit for bit."""
    from .._kernels import refine as rk

    n, p, h = qa.shape[1], P.shape[0], opts.fd_step
    chain, task = prob.robot.chain, prob.task
    rows = prob.rows_i64
    N, Qp, okp = rk.probes(chain, Ta, prob.free_rotation, prob.axial, rows, qa, P, h, prob.proj)
    cp = ev.cost(Qp).reshape(-1, p)
    cp = np.where(okp.reshape(-1, p), cp, np.inf)
    Qtp, okt, Jt, pd, lN, dec = rk.trials(chain, Ta, task.free_rotation, prob.axial, rows, qa, ca, cp, aA, N,
                                          h, prob.bounds, prob.proj, opts.singularity_margin)
    ct = ev.cost(Qtp)
    # the margin test on the kernel's smallest singular values, LAPACK's where too close to decide
    feas = okt & rk.margin_met(dec, Jt, opts.singularity_margin) & np.isfinite(ct)
    ct = np.where(feas, ct, np.inf).reshape(-1, 3)
    return Qtp.reshape(-1, 3, n), ct, pd, lN


def _collides(checker, q: Array, clearance: float) -> bool:
    """``checker.clearance(q[None])[0] < clearance``, by the checker's cheaper collision test where
    it has one (:meth:`~stiffopt.optimise.collision.CollisionChecker.collides`)."""
    test = getattr(checker, "collides", None)
    if test is not None:
        return bool(test(q, clearance))
    return bool(checker.clearance(q[None])[0] < clearance)


def _accept(checker, opts: SearchOptions, stats: dict, A: Array, q: Array, c: Array, alpha: Array,
            active: Array, Qtp: Array, ct: Array, pd: Array, lN: Array, clear: Array | None = None) -> None:
    """Per active candidate ``A[i]``: take the cheapest trial that lowers its cost and is
    collision-free (trials in cost order, the checker called only until one passes), and adapt
    its trust radius; candidates that stop improving become inactive. Updates q, c, alpha, active."""
    aA = alpha[A]
    order = np.argsort(ct, axis=1)
    for a_i, k in enumerate(A.tolist()):
        c_old = c[k]
        improved = False
        for t in order[a_i].tolist():
            ctk = ct[a_i, t]
            if not ctk < c_old - 1e-13 * abs(c_old):
                break
            if checker is not None:
                stats["collision_checks"] = stats.get("collision_checks", 0) + 1
                if _collides(checker, Qtp[a_i, t], opts.clearance):
                    continue
                if clear is not None:
                    clear[k] = np.nan  # not measured (a collision test): the results measure it
            step_len = np.linalg.norm(Qtp[a_i, t] - q[k])
            rel = (c_old - ctk) / max(abs(c_old), 1e-300)
            q[k], c[k] = Qtp[a_i, t], ctk
            improved = True
            if t == 0 and pd[a_i] and lN[a_i] <= aA[a_i]:
                alpha[k] = min(max(aA[a_i], 2 * lN[a_i]), 1.0)
            elif t in (0, 1):
                alpha[k] = min(2 * aA[a_i], 1.0)
            else:
                alpha[k] = 0.5 * aA[a_i]
            if rel < 1e-10 or step_len < 1e-6:
                active[k] = False
            break
        if not improved:
            alpha[k] = 0.25 * aA[a_i]
            if alpha[k] < 1e-5:
                active[k] = False


def _make_checker(robot, obstacles, opts: SearchOptions):
    if not obstacles and not opts.self_collision and opts.tool_radius is None and opts.tool_mesh is None:
        return None
    return CollisionChecker(robot, obstacles, self_collision=opts.self_collision,
                            tool_radius=opts.tool_radius, tip_allowance=opts.tip_allowance,
                            tool_mesh=opts.tool_mesh, strict=opts.strict_collision)


def _check_task(robot, task) -> None:
    if not isinstance(task, Task):
        raise InputError(f"task must be a stiffopt.optimise.Task, got {type(task).__name__}")
    n = robot.n
    d = task.redundancy(n)
    n_rot = len(task.rotations())
    if d < 0:
        hint = ("free the rotation about the tool axis (free_rotation: true) or give an axial offset range"
                if not task.free_rotation else
                "give an axial offset range, or use a robot with at least "
                f"{len(task.constrained_rows)} joints (a drilling task needs 5)")
        raise InputError(
            f"task constrains {len(task.constrained_rows)} directions but {robot.name} has only {n} "
            f"joints: {hint}")
    if d == 0 and n_rot <= 1:
        raise InputError(
            f"nothing to optimise: the task fixes all {len(task.constrained_rows)} directions and "
            f"{robot.name} has {n} joints, so only the discrete IK branches remain; free the rotation "
            "about the tool axis (free_rotation: true), give an axial_offset range or allowed_rotations")


class Pool:
    """The metric-independent stage of a search (steps 1 and the singularity part of 2): the IK
    solutions of one task within the joint-limit and singularity margins, with their collision
    checks cached, so that several metrics share one feasible set.

    Attributes:
        q: (P, n) configurations, rad; T_c: (P, 4, 4) their constraint frames (base frame).
        reason: why the task is unreachable (``"no IK solution"``, ``"joint limit margin"``,
            ``"singularity margin"``), ``""`` when the pool is not empty.
        arm: (n,) joints that tell solutions apart (spin-only joints left out).
        stats: counters (starts, converged).
    """

    def __init__(self, prob, checker, opts, q, T_c, reason, stats, arm):
        self.prob, self.checker, self.opts = prob, checker, opts
        self.q, self.T_c, self.reason, self.stats, self.arm = q, T_c, reason, stats, arm
        self._clear: dict[int, float] = {}
        self._free: int | None | bool = False  # not decided yet

    def clearance(self, i: int, stats: dict | None = None) -> float:
        """Clearance of pool configuration ``i``, m (inf without a checker); checked once."""
        if self.checker is None:
            return np.inf
        if i not in self._clear:
            if stats is not None:
                stats["collision_checks"] = stats.get("collision_checks", 0) + 1
            self._clear[i] = float(self.checker.clearance(self.q[i][None])[0])
        return self._clear[i]

    def first_free(self, stats: dict | None = None) -> int | None:
        """The first collision-free distinct representative in pool order (independent of any
        metric), or None: whether the task is reachable at all."""
        if self._free is False:
            ok = cluster(self.prob.robot, self.q, np.arange(len(self.q)), self.opts.distinct_tol,
                         lambda i: self.clearance(i, stats) >= self.opts.clearance, 1, mask=self.arm)
            self._free = ok[0] if ok else None
        return self._free  # type: ignore[return-value]

    @property
    def feasible(self) -> bool:
        """The task has a feasible configuration (within all margins, collision-free)."""
        return not self.reason and self.first_free() is not None


def search_pool(robot: "Robot", task: Task, options: SearchOptions | None = None, *, checker=None
                ) -> Pool:
    """The metric-independent stage of :func:`optimise`: IK from ``options.starts`` random seeds,
    joint-limit and singularity margins. Pass it to :func:`optimise` (``pool=``) for every metric
    of the task; ``checker`` is the collision checker those calls use.

    Raises:
        InputError: the task leaves nothing to optimise.
        SingularityError: every solution violates the singularity margin (``on_singular="error"``).
    """
    opts = options or SearchOptions()
    _check_task(robot, task)
    n = robot.n
    rng = np.random.default_rng(opts.seed)
    prob = _Problem(robot, task, opts.limit_margin)
    stats: dict[str, float] = {"starts": opts.starts}
    no_arm = np.ones(n, dtype=bool)

    # ---- 1. global multi-start
    S = opts.starts
    lo, hi = prob.bounds
    seeds = lo + (hi - lo) * rng.random((S, n))
    if task.free_rotation:
        phi = -np.pi + 2 * np.pi * (np.arange(S) + rng.random(S)) / S
    else:
        rots = np.asarray(task.rotations())
        phi = rots[np.arange(S) % rots.size]
    alo, ahi = task.axial_offset
    s_ax = alo + (ahi - alo) * rng.random(S) if task.free_axial else np.full(S, alo)
    T6 = task.targets(phi, s_ax)
    ik = ik_solver(opts.ik, max_iter=opts.ik_iters, margin=opts.limit_margin, stall=10)  # stalled starts stop early
    q_ik, ok = ik.solve(robot, T6, seeds)
    q_ik = np.asarray(q_ik, dtype=float)
    ok = np.asarray(ok, dtype=bool) & np.all(np.isfinite(q_ik), axis=1)
    stats["converged"] = int(ok.sum())
    within = ok & robot.within_limits(q_ik, opts.limit_margin - 1e-9)
    empty = (np.empty((0, n)), np.empty((0, 4, 4)))
    if not np.any(within):
        return Pool(prob, checker, opts, *empty, "no IK solution" if not np.any(ok) else "joint limit margin",
                    stats, no_arm)
    qc = q_ik[within]
    # the constraint frames: the task frame when the rotation is free, else the sampled rotation
    T_c = np.broadcast_to(task.T_base_target, (qc.shape[0], 4, 4)).copy() if task.free_rotation \
        else task.targets(phi[within], 0.0)

    # ---- 2. screening: singularity margin
    feas = prob.margin_ok(qc, T_c, opts.singularity_margin)
    if not np.any(feas):
        if opts.on_singular == "error":
            sig = prob.sigma_min(qc, T_c)
            raise SingularityError(
                f"target is only reached at singular configurations: smallest singular value of the "
                f"task Jacobian {float(np.max(sig)):.3g} < singularity_margin {opts.singularity_margin:g} "
                f"for all {qc.shape[0]} IK solutions")
        return Pool(prob, checker, opts, *empty, "singularity margin", stats, no_arm)
    qc, T_c = qc[feas], T_c[feas]
    arm = ~prob.spin_joints(qc[:4], T_c[:4])
    return Pool(prob, checker, opts, qc, T_c, "", stats, arm)


def optimise(robot: "Robot", task: Task, metric, process, obstacles: Sequence[Any] = (),
             options: SearchOptions | None = None, *, checker=None, pool: "Pool | None" = None
             ) -> OptimiseResult:
    """Find the configurations of ``robot`` solving ``task`` that minimise ``metric.cost``.

    Args:
        robot: the robot with its tool (TCP at the task point, e.g. the drill tip).
        task: target frame and free directions (:class:`~stiffopt.optimise.task.Task`).
        metric: a metric object with ``name``, ``check_compatible(robot, process)``,
            ``evaluate(robot, q, process)`` and ``cost(robot, q, process)`` (batched, lower cost is
            better), e.g. ``stiffopt.metrics.get_metric("tolerance")``.
        process: the process requirement (tolerance, wrench) passed to the metric.
        obstacles: :class:`~stiffopt.optimise.collision.Obstacle` objects (base frame).
        options: search settings (default :class:`SearchOptions`).
        checker: a prebuilt :class:`~stiffopt.optimise.collision.CollisionChecker` (reuse it across
            many tasks with the same robot and obstacles; ``obstacles`` is then ignored).
        pool: the metric-independent stage (:func:`search_pool`) of this task, shared between
            metrics: every metric optimised on one pool sees the same feasible set (same IK
            solutions, singularity margin, collision checks), so a target is reachable for all
            of them or for none (unless a stroke or an undefined metric value decides).

    Returns:
        :class:`~stiffopt.optimise.result.OptimiseResult`; ``reachable=False`` (with ``reason``)
        when no feasible configuration exists.

    Raises:
        InputError: the task leaves nothing to optimise (no free direction and no redundancy).
        SingularityError: every solution violates the singularity margin (``on_singular="error"``).
        IncompatibleError: from ``metric.check_compatible``.
    """
    t0 = time.perf_counter()
    opts = options or SearchOptions()
    _check_task(robot, task)
    metric.check_compatible(robot, process)
    if getattr(metric, "scalar", True) is False:
        raise IncompatibleError(f"metric {getattr(metric, 'name', metric)!r} is a report, not a scalar; "
                                "it has no cost to optimise")
    if checker is None:
        checker = pool.checker if pool is not None else _make_checker(robot, obstacles, opts)
    if pool is None:
        pool = search_pool(robot, task, opts, checker=checker)
    prob = pool.prob
    ev = _Evaluator(robot, metric, process)
    stats: dict[str, float] = dict(pool.stats)
    name = getattr(metric, "name", type(metric).__name__)
    if pool.reason:
        return _unreachable(ev, name, stats, t0, pool.reason)
    qc, T_c = pool.q, pool.T_c

    # ---- 2. screening (the singularity margin was applied to the pool)
    cost = ev.cost(qc)
    feas = np.isfinite(cost)
    stats["screened"] = int(feas.sum())
    if not np.any(feas):
        return _unreachable(ev, name, stats, t0, "metric undefined")
    order = np.argsort(np.where(feas, cost, np.inf), kind="stable")
    order = order[feas[order]]

    def clearance_of(i: int) -> float:
        return pool.clearance(int(i), stats)

    # ---- 3. clustering (collision checks on representatives only)
    arm = pool.arm
    keep = cluster(robot, qc, order, opts.distinct_tol, lambda i: clearance_of(i) >= opts.clearance,
                   opts.refine, mask=arm)
    if not keep:  # the metric's order found none: the pool's own collision-free representative
        free = pool.first_free(stats)
        if free is not None and feas[free]:
            keep = [free]
    if not keep:
        out = _unreachable(ev, name, stats, t0, "collision")
        if checker is not None and len(qc):
            (a, b), d = checker.closest_pair(qc[int(order[0])])
            out.collision_pair = (a, b, float(d))
        out.ignored_pairs = list(getattr(checker, "ignored_pairs", []))
        return out
    # worst feasible sample
    worst_i = None
    for i in order[::-1][: 4 * opts.refine + 10]:
        if clearance_of(int(i)) >= opts.clearance:
            worst_i = int(i)
            break

    # ---- 4. local refinement on the manifold
    keep = np.asarray(keep)
    cl_ref = np.array([clearance_of(int(i)) for i in keep])  # checked by the clustering
    q_ref, c_ref = _refine(prob, ev, checker, opts, qc[keep], T_c[keep], cost[keep], stats, clear=cl_ref)

    # ---- 5. results
    canon = robot.canonical_q(q_ref) if hasattr(robot, "canonical_q") else q_ref
    picked: list[int] = []
    for j in np.argsort(c_ref, kind="stable"):
        if picked and float(np.min(distance(robot, canon[picked], q_ref[j], arm))) < 0.5 * opts.distinct_tol:
            continue
        picked.append(int(j))
    Q = np.concatenate([canon[picked], robot.canonical_q(qc[[worst_i]]) if hasattr(robot, "canonical_q")
                        else qc[[worst_i]]]) if worst_i is not None else canon[picked]
    Ts = np.concatenate([T_c[keep[picked]], T_c[[worst_i]]]) if worst_i is not None else T_c[keep[picked]]
    costs = [float(c_ref[j]) for j in picked] + ([float(cost[worst_i])] if worst_i is not None else [])
    clears = [float(cl_ref[j]) for j in picked] + ([clearance_of(worst_i)] if worst_i is not None else [])
    every = _solutions(prob, ev, checker, Q, costs, Ts, clears)
    sols = every[:len(picked)]
    worst = every[-1] if worst_i is not None else None
    if task.stroke is not None:
        for s, (st_res, st_cost) in zip(every, _strokes(prob, ev, opts, checker, np.array([s.q for s in every]))):
            s.stroke, s._stroke_cost = st_res, st_cost
        sols = [s for s in sols if s.stroke.feasible]
        sols.sort(key=lambda s: s._stroke_cost)
        if not sols:
            return _unreachable(ev, name, stats, t0, "stroke")
    sols = sols[: opts.max_solutions]
    stats["seconds"] = time.perf_counter() - t0
    stats["refined"] = int(len(keep))
    return OptimiseResult(reachable=True, best=sols[0], worst=worst, solutions=sols,
                          evaluated=ev.count, metric_name=name, stats=stats, **_robot_notes(robot, checker))


def _unreachable(ev, name, stats, t0, reason) -> OptimiseResult:
    stats["seconds"] = time.perf_counter() - t0
    return OptimiseResult(reachable=False, evaluated=ev.count, reason=reason, metric_name=name, stats=stats,
                          **_robot_notes(ev.robot, None))


def _robot_notes(robot, checker) -> dict:
    """What a result must say about the robot: compliance basis, unchecked links, branch joints."""
    notes = {"compliance_basis": getattr(robot, "compliance_basis", "given"),
             "branch_joints": branch_names(robot) if hasattr(robot, "chain") else []}
    if checker is not None:
        notes["unchecked_links"] = list(getattr(checker, "unchecked_links", ()))
        notes["ignored_pairs"] = list(getattr(checker, "ignored_pairs", ()))
    return notes


def _solution(prob: _Problem, ev: _Evaluator, checker, q: Array, cost: float, T_c: Array) -> Solution:
    robot, task = prob.robot, prob.task
    if hasattr(robot, "canonical_q"):  # periodic joints in [-pi, pi) where the limits allow
        q = robot.canonical_q(q)
    qq = q[None]
    phi, s = task.pose_parameters(robot.fk(qq, check=False))
    margins = {
        "joint_limit": float(robot.limit_margin(qq)[0]),
        "singularity": float(prob.sigma_min(qq, T_c)[0]),
        "clearance": float(checker.clearance(qq)[0]) if checker is not None else float("inf"),
    }
    return Solution(q=q.copy(), metric=float(ev.value(qq)[0]), cost=cost, margins=margins,
                    rotation=float(phi[0]), axial_offset=float(s[0]), branch=branch_label(robot, q))


def _solutions(prob: _Problem, ev: _Evaluator, checker, Q: Array, costs: list, T_c: Array, clears: list
               ) -> list[Solution]:
    """:func:`_solution` of every row of ``Q`` (S, n) (already canonical), batched: FK, the task
    Jacobian's margin and the metric in one call each (row for row the values of one-row calls);
    clearances measured where ``clears`` has none (NaN), else the ones already measured."""
    robot, task = prob.robot, prob.task
    if Q.shape[0] == 0:
        return []
    clears = list(clears)
    for i, v in enumerate(clears):
        if v != v:  # NaN: accepted by a collision test only
            clears[i] = float(checker.clearance(Q[i:i + 1])[0])
    T = robot.fk(Q, check=False)
    sig = prob.sigma_min(Q, T_c)
    val = ev.value(Q)
    out = []
    for i in range(Q.shape[0]):
        qq = Q[i:i + 1]
        phi, s = task.pose_parameters(T[i:i + 1])
        margins = {"joint_limit": float(robot.limit_margin(qq)[0]), "singularity": float(sig[i]),
                   "clearance": float(clears[i])}
        out.append(Solution(q=Q[i].copy(), metric=float(val[i]), cost=float(costs[i]), margins=margins,
                            rotation=float(phi[0]), axial_offset=float(s[0]), branch=branch_label(robot, Q[i])))
    return out


def evaluate_stroke(robot: "Robot", task: Task, q_start, metric, process,
                    options: SearchOptions | None = None, checker=None) -> StrokeResult:
    """Follow ``task.stroke`` from the start configuration ``q_start`` (n,) (at axial offset 0).

    See :func:`optimise` for the rules (continuous IK, joint-step limit, margins, collisions).
    """
    if task.stroke is None:
        raise InputError("task has no stroke to evaluate")
    opts = options or SearchOptions()
    q = robot.check_q(np.asarray(q_start, dtype=float).reshape(1, robot.n), limits="ignore")
    res, _ = _strokes(_Problem(robot, task, opts.limit_margin), _Evaluator(robot, metric, process), opts,
                      checker, q)[0]
    return res


def stroke_for_metric(robot: "Robot", task: Task, stroke: StrokeResult, metric, process) -> StrokeResult:
    """The :class:`StrokeResult` of ``metric`` along a stroke already followed (for another
    metric) from the same start: the waypoints and their feasibility do not depend on the metric,
    so only the metric is evaluated on them; equal to :func:`evaluate_stroke` from that start."""
    if task.stroke is None:
        raise InputError("task has no stroke to evaluate")
    w = stroke.offsets.size
    if not stroke.feasible:
        return StrokeResult(False, stroke.offsets, stroke.q, np.full(w, np.nan), float("nan"), stroke.reason)
    ev = _Evaluator(robot, metric, process)
    Q = np.asarray(stroke.q, dtype=float)
    c, m = ev.cost_and_value(Q)
    if task.stroke.aggregate == "worst":
        kk = int(np.argmax(c))
        value = float(m[kk])
    else:
        value = float(np.mean(m))
    return StrokeResult(True, stroke.offsets, Q, m, value)


def _strokes(prob: _Problem, ev: _Evaluator, opts: SearchOptions, checker, Q0: Array
             ) -> list[tuple[StrokeResult, float]]:
    """Follow the stroke from every start in ``Q0`` (K, n) at once, waypoint by waypoint.

    The TCP orientation is kept at each start's during the feed; each waypoint is solved by IK
    from the previous one and rejected if a joint moves more than ``stroke.max_joint_step`` (a
    branch flip), misses the singularity margin or collides.

    Returns:
        per start ``(StrokeResult, stroke cost)``; the cost is ``inf`` when infeasible.
    """
    robot, task = prob.robot, prob.task
    st = task.stroke
    offs = st.offsets()
    w = offs.size
    i0 = int(np.argmin(np.abs(offs)))
    K, n = Q0.shape
    Q = np.full((K, w, n), np.nan)
    Q[:, i0] = Q0
    T0 = robot.fk(Q0, check=False)
    z = task.T_base_target[:3, 2]
    bounds = joint_bounds(robot, opts.limit_margin)  # the solver's own (its margin), once
    solver = NumericIK(max_iter=30, tol_pos=1e-9, tol_rot=1e-8, max_step=st.max_joint_step,
                       margin=opts.limit_margin)
    reason = [""] * K
    alive = np.ones(K, dtype=bool)
    for path in (range(i0 + 1, w), range(i0 - 1, -1, -1)):
        prev = i0
        for i in path:
            a = np.flatnonzero(alive)
            if a.size == 0:
                break
            T = T0[a].copy()
            T[:, :3, 3] += (offs[i] - offs[i0]) * z
            qi, ok, _ = solver.solve_task(robot, T, Q[a, prev], bounds=bounds)
            step = np.max(np.abs(qi - Q[a, prev]), axis=1)
            sig_ok = prob.margin_ok(qi, task.T_base_target, opts.singularity_margin)
            for k_i, k in enumerate(a):
                why = ""
                if not ok[k_i]:
                    why = f"waypoint {offs[i] * 1e3:.3g} mm not reached"
                elif step[k_i] > st.max_joint_step:
                    why = f"branch flip at waypoint {offs[i] * 1e3:.3g} mm (joint step {step[k_i]:.3g} rad)"
                elif not sig_ok[k_i]:
                    why = f"singularity margin at waypoint {offs[i] * 1e3:.3g} mm"
                elif checker is not None and _collides(checker, qi[k_i], opts.clearance):
                    why = f"collision at waypoint {offs[i] * 1e3:.3g} mm"
                if why:
                    reason[k], alive[k] = why, False
                else:
                    Q[k, i] = qi[k_i]
            prev = i
    out: list[tuple[StrokeResult, float]] = [None] * K  # type: ignore[list-item]
    a = np.flatnonzero(alive)
    if a.size:
        c, m = ev.cost_and_value(Q[a].reshape(-1, n))
        c, m = c.reshape(a.size, w), m.reshape(a.size, w)
    for k in range(K):
        if not alive[k]:
            out[k] = (StrokeResult(False, offs, Q[k], np.full(w, np.nan), float("nan"), reason[k]), float("inf"))
            continue
        j = int(np.flatnonzero(a == k)[0])
        if st.aggregate == "worst":
            kk = int(np.argmax(c[j]))
            value, cost = float(m[j, kk]), float(c[j, kk])
        else:
            value, cost = float(np.mean(m[j])), float(np.mean(c[j]))
        out[k] = (StrokeResult(True, offs, Q[k], m[j], value), cost)
    return out


@dataclass
class MultiResult:
    """Several targets on one workpiece, optimised independently.

    Attributes:
        results: one :class:`OptimiseResult` per task, in task order.
        reachable: every task is reachable.
        worst_best: the largest best metric over the tasks (the workpiece's limiting hole).
        mean_best: mean best metric over reachable tasks.
    """

    results: list[OptimiseResult] = field(default_factory=list)

    @property
    def reachable(self) -> bool:
        return all(r.reachable for r in self.results)

    @property
    def worst_best(self) -> float:
        v = [r.best.metric for r in self.results if r.reachable]
        return float(max(v)) if v and self.reachable else float("nan")

    @property
    def mean_best(self) -> float:
        v = [r.best.metric for r in self.results if r.reachable]
        return float(np.mean(v)) if v else float("nan")

    @property
    def evaluated(self) -> int:
        return int(sum(r.evaluated for r in self.results))


def optimise_many(robot: "Robot", tasks: Sequence[Task], metric, process, obstacles: Sequence[Any] = (),
                  options: SearchOptions | None = None, *, checker=None) -> MultiResult:
    """Optimise several targets on one workpiece (e.g. its holes) with one collision checker.

    Each task is optimised independently (its own free rotation; no shared rotation or joint
    continuity between holes is imposed), with seed ``options.seed + i`` (mod 2^32) for task ``i``.
    """
    opts = options or SearchOptions()
    if checker is None:
        checker = _make_checker(robot, obstacles, opts)
    out = MultiResult()
    for i, t in enumerate(tasks):
        o = opts.replace(seed=(opts.seed + i) % SEED_LIMIT)
        out.results.append(optimise(robot, t, metric, process, options=o, checker=checker))
    return out


def evaluate_strokes(robot: "Robot", task: Task, Q_start, metric, process,
                     options: SearchOptions | None = None, checker=None) -> list[StrokeResult]:
    """:func:`evaluate_stroke` from every start configuration of ``Q_start`` (K, n) at once."""
    if task.stroke is None:
        raise InputError("task has no stroke to evaluate")
    opts = options or SearchOptions()
    Q = robot.check_q(np.atleast_2d(np.asarray(Q_start, dtype=float)), limits="ignore")
    return [r for r, _ in _strokes(_Problem(robot, task, opts.limit_margin), _Evaluator(robot, metric, process),
                                   opts, checker, Q)]
