"""The bottleneck of a whole path optimised: a minimax refinement in epigraph form.

For ``objective: max`` the quantity to lower is the worst cost along the path, which a waypoint
often cannot lower on its own: its neighbours have to give way under the step limit. Over the
whole path (or a window of ``window`` consecutive waypoints around the bottleneck, the rest held)
the refinement solves

    minimise t  over (z_0 .. z_{W-1}, t)
    subject to  m_i(q_i(z_i)) <= t                         (every waypoint's cost)
                |q_{i+1}(z_{i+1}) - q_i(z_i)|_j <= s        (every joint, every continuous join)
                lo_j <= q_i(z_i)_j <= hi_j                  (joint limits shrunk by the margin)
                sigma_min(q_i(z_i)) >= singularity margin
                |z_i|_inf <= radius

with scipy's SLSQP (joint-limit and singularity rows only where the trust region can reach them). ``q_i(z) = IK(q_i + N_i z)`` is the configuration on waypoint i's task manifold
(position and tool axis, the tool rotation free when it is) reached from the tangent step
``N_i z``, ``N_i`` an orthonormal basis of the self-motion + free rotation at the start, so the task
constraints hold by construction; gradients are forward finite differences in z, which for every
waypoint at once are d + 1 batched IK + metric calls (the constraints of waypoint i depend on z_i
only). The SLSQP point is then checked exactly (IK converged, limits, singularity margin,
collisions, drilling retract lines and transfers, milling interpolation on the path, the step limit
with no tolerance) and accepted only if the worst cost drops; otherwise the step is halved
(``z -> z / 2``) up to four times. Outer iterations re-linearise at the accepted point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from .problem import Toolpath
from .refine import joined

__all__ = ["minimax_refine"]

Array = NDArray[np.float64]


@dataclass
class _Window:
    """The waypoints a..b (inclusive) move; ``left``/``right``: a fixed neighbour joined continuously."""

    idx: NDArray[np.int_]
    Q0: Array
    N: Array
    cont_in: NDArray[np.bool_]
    left: Array | None
    right: Array | None


def _evaluate(tp: Toolpath, w: _Window, Z: Array) -> tuple[Array, Array, Array, NDArray[np.bool_]]:
    """``(q (B, n), cost (B,), sigma (B,), converged (B,))`` at tangent coordinates Z (B, d)."""
    q, ok = tp.project(w.idx, w.Q0 + np.einsum("bnd,bd->bn", w.N, Z), max_iter=20)
    c = np.full(q.shape[0], np.inf)
    c[ok] = tp.costs(w.idx[ok], q[ok])
    sig = np.zeros(q.shape[0])
    sig[ok] = tp.sigma_min(w.idx[ok], q[ok])
    return q, c, sig, ok


def _solve_window(tp: Toolpath, w: _Window, radius: float, h: float, maxiter: int
                  ) -> tuple[Array, Array, int, bool]:
    """SLSQP over the window: ``(Z (B, d), q (B, n), iterations, whether its worst cost dropped)``."""
    B, n, d = w.N.shape
    s = tp.max_joint_step - 1e-7
    lo, hi = tp.bounds
    lo, hi = lo + 1e-7, hi - 1e-7
    margin = tp.options.singularity_margin
    cache: dict[bytes, tuple] = {}

    def model(x: Array):
        key = x.tobytes()
        if key in cache:
            return cache[key]
        Z = x[:-1].reshape(B, d)
        q, c, sig, ok = _evaluate(tp, w, Z)
        # finite differences, every waypoint at once (waypoint i depends on z_i only)
        dq = np.zeros((B, n, d))
        dc = np.zeros((B, d))
        ds = np.zeros((B, d))
        for k in range(d):  # forward differences: d + 1 batched evaluations per point
            E = np.zeros((B, d))
            E[:, k] = h
            qp, cp, sp, okp = _evaluate(tp, w, Z + E)
            good = okp & ok & np.isfinite(cp) & np.isfinite(c)
            dq[good, :, k] = (qp[good] - q[good]) / h
            dc[good, k] = (cp[good] - c[good]) / h
            ds[good, k] = (sp[good] - sig[good]) / h
        big = 1e6  # an unevaluable waypoint: a large cost pushes SLSQP back
        c = np.where(np.isfinite(c), c, big)
        out = (q, c, sig, dq, dc, ds)
        if len(cache) > 64:
            cache.clear()
        cache[key] = out
        return out

    joins = np.flatnonzero(w.cont_in)  # continuous joins inside the window: (joins[k], joins[k] + 1)
    # joint-limit and singularity rows that the trust region can reach (|N z|_inf <= sqrt(d) radius)
    reach = np.sqrt(d) * radius * np.max(np.abs(w.N), axis=(1, 2))  # (B,)
    near_lo = (w.Q0 - lo) <= reach[:, None] + 1e-6
    near_hi = (hi - w.Q0) <= reach[:, None] + 1e-6
    sig0 = tp.sigma_min(w.idx, w.Q0)
    near_sig = sig0 <= margin + 0.2

    def cons(x: Array) -> Array:
        q, c, sig, *_ = model(x)
        t = x[-1]
        parts = [t - c]
        if joins.size:
            D = q[joins + 1] - q[joins]
            parts += [(s - D).ravel(), (s + D).ravel()]
        if w.left is not None:
            D = q[0] - w.left
            parts += [s - D, s + D]
        if w.right is not None:
            D = w.right - q[-1]
            parts += [s - D, s + D]
        parts += [(q - lo)[near_lo], (hi - q)[near_hi], (sig - margin)[near_sig]]
        return np.concatenate(parts)

    def cons_jac(x: Array) -> Array:
        _, _, _, dq, dc, ds = model(x)
        rows = []
        nz = B * d

        def block(i: int, G: Array) -> Array:  # G (m, d) on waypoint i's z
            R = np.zeros((G.shape[0], nz + 1))
            R[:, i * d:(i + 1) * d] = G
            return R

        R = np.zeros((B, nz + 1))
        for i in range(B):
            R[i, i * d:(i + 1) * d] = -dc[i]
        R[:, -1] = 1.0
        rows.append(R)
        if joins.size:
            A = np.zeros((joins.size, n, nz + 1))
            for k, i in enumerate(joins):
                A[k, :, i * d:(i + 1) * d] = -dq[i]
                A[k, :, (i + 1) * d:(i + 2) * d] = dq[i + 1]
            A = A.reshape(-1, nz + 1)
            rows += [-A, A]
        if w.left is not None:
            G = block(0, dq[0])
            rows += [-G, G]
        if w.right is not None:
            G = block(B - 1, -dq[B - 1])
            rows += [-G, G]
        L = np.zeros((B, n, nz + 1))
        for i in range(B):
            L[i, :, i * d:(i + 1) * d] = dq[i]
        rows += [L[near_lo], -L[near_hi]]
        S = np.zeros((B, nz + 1))
        for i in range(B):
            S[i, i * d:(i + 1) * d] = ds[i]
        rows.append(S[near_sig])
        return np.vstack(rows)

    _, c0, *_ = model(np.zeros(B * d + 1))
    x0 = np.r_[np.zeros(B * d), float(np.max(c0))]
    bounds = [(-radius, radius)] * (B * d) + [(None, None)]
    res = minimize(lambda x: x[-1], x0, jac=lambda x: np.r_[np.zeros(B * d), 1.0], method="SLSQP",
                   bounds=bounds, constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                   options={"maxiter": maxiter, "ftol": 1e-10})
    Z = np.clip(res.x[:-1], -radius, radius).reshape(B, d)
    qz, cz = model(np.r_[Z.ravel(), 0.0])[:2]
    return Z, qz, int(res.nit), bool(np.max(cz) < x0[-1] - 1e-9 * max(abs(x0[-1]), 1.0))


def _accept(tp: Toolpath, Q: Array, cost: Array, cont: NDArray[np.bool_], idx: NDArray[np.int_], qn: Array
            ) -> tuple[bool, Array]:
    """Exact check of new configurations ``qn`` at waypoints ``idx``: ``(ok, their costs)``."""
    ok = tp.feasible(idx, qn, np.all(np.isfinite(qn), axis=1))
    if not np.all(ok):
        return False, cost[idx]
    T = tp.robot.fk(qn, check=False)
    if np.max(np.linalg.norm(T[:, :3, 3] - tp.T[idx, :3, 3], axis=1)) > 1e-7:
        return False, cost[idx]
    cn = tp.costs(idx, qn)
    if not np.all(np.isfinite(cn)):
        return False, cost[idx]
    Qt = Q.copy()
    Qt[idx] = qn
    ct = cost.copy()
    ct[idx] = cn
    # the window's worst cost drops and the path's does not rise
    if not (np.max(cn) < np.max(cost[idx]) - 1e-12 * max(abs(np.max(cost)), 1.0) and np.max(ct) <= np.max(cost)):
        return False, cost[idx]
    if not np.all(tp.node_free(qn)):
        return False, cost[idx]
    a, b = int(idx[0]), int(idx[-1])
    seg = np.array([k for k in range(max(a - 1, 0), min(b, tp.W - 2) + 1) if cont[k]], int)
    if seg.size:
        steps = np.max(np.abs(Qt[seg + 1] - Qt[seg]), axis=1)
        if np.any(steps > tp.max_joint_step):
            return False, cost[idx]
        if not np.all(joined(tp, seg, Qt[seg], Qt[seg + 1])):
            return False, cost[idx]
    return True, cn


def minimax_refine(tp: Toolpath, Q: Array, cost: Array, cont: NDArray[np.bool_], *, outer: int = 8,
                   window: int = 60, radius: float = 0.3, h: float = 1e-5, maxiter: int = 30
                   ) -> tuple[Array, Array, dict]:
    """Lower the worst cost of the path ``Q`` (W, n), node costs ``cost`` (W,), continuous joins
    ``cont`` (W - 1,) (module docstring); returns ``(Q, cost, stats)``; the worst cost never rises
    and every continuous join stays continuous."""
    Q, cost = Q.copy(), cost.copy()
    W = Q.shape[0]
    stats = {"minimax_iterations": 0, "minimax_accepted": 0, "minimax_slsqp_iterations": 0}
    if not np.all(np.isfinite(cost)):
        return Q, cost, stats
    r = radius
    for _ in range(outer):
        stats["minimax_iterations"] += 1
        b = int(np.argmax(cost))
        a0 = max(0, min(b - window // 2, W - window))
        idx = np.arange(a0, min(W, a0 + window))
        a, z = int(idx[0]), int(idx[-1])
        w = _Window(idx, Q[idx].copy(), tp.null_space(idx, Q[idx]), cont[a:z].copy(),
                    Q[a - 1].copy() if a > 0 and cont[a - 1] else None,
                    Q[z + 1].copy() if z < W - 1 and cont[z] else None)
        Z, qn, nit, dropped = _solve_window(tp, w, r, h, maxiter)
        stats["minimax_slsqp_iterations"] += nit
        if not dropped:  # SLSQP found no lower point: a smaller radius will not
            break
        accepted = False
        for alpha in (1.0, 0.5, 0.25, 0.125, 0.0625):
            if alpha != 1.0:
                qn, okp = tp.project(idx, w.Q0 + np.einsum("bnd,bd->bn", w.N, alpha * Z), max_iter=20)
                qn = np.where(okp[:, None], qn, np.nan)
            ok, cn = _accept(tp, Q, cost, cont, idx, qn)
            if ok:
                gain = np.max(cost[idx]) - np.max(cn)
                Q[idx], cost[idx] = qn, cn
                stats["minimax_accepted"] += 1
                accepted = True
                break
        if not accepted:
            r *= 0.25
            if r < 1e-3:
                break
        elif gain < 1e-9 * max(abs(np.max(cost)), 1.0):
            break
    return Q, cost, stats
