"""Continuous refinement of a whole path under the step constraints.

Red-black block coordinate descent on the waypoints' constraint manifolds: the even waypoints move
while the odd ones are held (then the other way round), so every move only has to respect the
joins to fixed neighbours. A waypoint moves along the steepest descent of its cost in the
self-motion + free-rotation coordinates (central finite differences of probes re-projected onto
the manifold by IK, as in the global search's refinement), re-projected by IK; the move is kept
only if its cost drops, it stays within the joint-limit and singularity margins, it is collision
free, and every continuous join to a neighbour stays continuous (joint step; milling: on the path,
interpolation collision free). The path objective (max or mean) therefore never gets worse.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .problem import Toolpath

__all__ = ["refine_path", "joined"]

Array = NDArray[np.float64]


def joined(tp: Toolpath, seg: Array, Qa: Array, Qb: Array) -> NDArray[np.bool_]:
    """(P,): the pairs Qa[p] at waypoint seg[p] and Qb[p] at seg[p] + 1 are joined continuously
    (collision of the interpolation included)."""
    seg = np.asarray(seg, int)
    ok = np.max(np.abs(Qb - Qa), axis=1) <= tp.max_joint_step + 1e-12
    if tp.kind == "milling" and np.any(ok):
        r = np.flatnonzero(ok)
        ok[r] = tp.on_path(seg[r], Qa[r], Qb[r])
    if np.any(ok):
        r = np.flatnonzero(ok)
        ok[r] = tp.segment_collision_free(Qa[r], Qb[r])
    return ok


def refine_path(tp: Toolpath, Q: Array, cost: Array, cont: NDArray[np.bool_], iters: int = 15,
                h: float = 2e-3) -> tuple[Array, Array, dict]:
    """Refine the path ``Q`` (W, n) with node costs ``cost`` (W,) and continuous joins ``cont``
    (W - 1,); returns ``(Q, cost, stats)``. See the module docstring."""
    Q, cost = Q.copy(), cost.copy()
    W, n = Q.shape
    alpha = np.full(W, 0.1)
    active = np.isfinite(cost)
    stats = {"refine_iterations": 0, "refine_moves": 0}
    for _ in range(iters):
        if not np.any(active):
            break
        stats["refine_iterations"] += 1
        for color in (0, 1):
            idx = np.flatnonzero(active & (np.arange(W) % 2 == color))
            if idx.size == 0:
                continue
            B = idx.size
            N = tp.null_space(idx, Q[idx])  # (B, n, d)
            d = N.shape[2]
            E = np.concatenate([np.eye(d), -np.eye(d)])  # (2d, d)
            probes = Q[idx][:, None, :] + h * np.einsum("bnd,pd->bpn", N, E)
            pidx = np.repeat(idx, 2 * d)
            qp, okp = tp.project(pidx, probes.reshape(-1, n), max_iter=8)
            cp = np.where(okp, tp.entry_costs(pidx, qp), np.inf).reshape(B, 2 * d)
            g = (cp[:, :d] - cp[:, d:]) / (2 * h)
            good = np.all(np.isfinite(g), axis=1) & (np.linalg.norm(g, axis=1) > 0)
            gh = np.where(good[:, None], g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300), 0.0)
            step_dir = -np.einsum("bnd,bd->bn", N, gh)
            moved = np.zeros(B, bool)
            for scale in (1.0, 0.25):
                todo = np.flatnonzero(good & ~moved)
                if todo.size == 0:
                    break
                ii = idx[todo]
                qt, okt = tp.project(ii, Q[ii] + (scale * alpha[ii])[:, None] * step_dir[todo], max_iter=12)
                f = tp.feasible(ii, qt, okt)
                ct = np.full(todo.size, np.inf)
                ct[f] = tp.costs(ii[f], qt[f])
                f &= ct < cost[ii] - 1e-12 * np.abs(cost[ii])
                # joins to the (fixed) neighbours that were continuous stay continuous
                prev = f & (ii > 0)
                prev &= cont[np.maximum(ii - 1, 0)]
                r = np.flatnonzero(prev)
                if r.size:
                    f[r] &= joined(tp, ii[r] - 1, Q[ii[r] - 1], qt[r])
                nxt = f & (ii < W - 1)
                nxt &= cont[np.minimum(ii, W - 2)]
                r = np.flatnonzero(nxt)
                if r.size:
                    f[r] &= joined(tp, ii[r], qt[r], Q[ii[r] + 1])
                r = np.flatnonzero(f)
                if r.size:
                    f[r] &= tp.node_free(qt[r])
                acc = np.flatnonzero(f)
                Q[ii[acc]], cost[ii[acc]] = qt[acc], ct[acc]
                moved[todo[acc]] = True
                stats["refine_moves"] += int(acc.size)
            alpha[idx[moved]] = np.minimum(alpha[idx[moved]] * 1.5, 0.5)
            alpha[idx[~moved]] *= 0.25
            active[idx[~good]] = False
            active[idx[alpha[idx] < 1e-4]] = False
    return Q, cost, stats
