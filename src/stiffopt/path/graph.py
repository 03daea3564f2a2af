"""Shortest paths through the layered graph of waypoint samples.

Layer i holds the K_i sampled configurations of waypoint i with their costs ``c[i]`` (K_i,)
(``inf``: infeasible); ``E[i]`` (K_i, K_{i+1}) marks the continuous joins between layers i and
i + 1, every other join is a reconfiguration. A path picks one sample per layer and is ranked
lexicographically by

1. the number of reconfigurations (fewest first),
2. the objective: ``max`` (bottleneck: the worst cost along the path) or ``mean`` (sum) of the
   costs,
3. a tie-break: the sum for ``max``, the worst cost for ``mean``.

Dynamic programming over the layers is exact for (1, 2) (both are monotone under extension); the
tie-break (3) is greedy. Every layer is one vectorised (K_i, K_{i+1}) step.

With a ``reconfiguration_cost`` c_r (cost units) a reconfiguration is a price, not a last resort:
the path minimises ``objective + c_r * reconfigurations``. The programme then keeps, per node, the
best objective for every number of reconfigurations r = 0..R (one vectorised (K_i, K_{i+1}, R + 1)
step per layer), which is exact for the bottleneck as well as for the sum.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["solve_layers", "exhaustive_layers", "path_key"]

Array = NDArray[np.float64]


def _combine(objective: str, p: Array, s: Array, c: Array) -> tuple[Array, Array]:
    if objective == "max":
        return np.maximum(p, c), s + c
    return p + c, np.maximum(s, c)


def solve_layers(costs: Sequence[Array], E: Sequence[NDArray[np.bool_]], objective: str = "max",
                 reconfiguration_cost: float | None = None, max_reconfigurations: int = 32
                 ) -> tuple[list[int], int, float]:
    """The best path: ``(index per layer, reconfigurations, objective)``; the objective is the
    worst cost (``max``) or the mean cost (``mean``); ``inf`` when every path has an infeasible
    node. ``reconfiguration_cost``: see the module docstring (paths with more than
    ``max_reconfigurations`` are then not considered)."""
    if reconfiguration_cost is not None:
        return _solve_priced(costs, E, objective, float(reconfiguration_cost), max_reconfigurations)
    c0 = np.asarray(costs[0], float)
    r = np.zeros(c0.size, int)
    p, s = c0.copy(), c0.copy()
    back: list[NDArray[np.int_]] = []
    for i in range(1, len(costs)):
        c = np.asarray(costs[i], float)
        Ei = np.asarray(E[i - 1], bool)
        rn = r[:, None] + (~Ei).astype(int)                      # (Ka, Kb)
        pn, sn = _combine(objective, p[:, None], s[:, None], c[None, :])
        feas = np.isfinite(pn)
        rn = np.where(feas, rn, np.iinfo(np.int64).max // 4)
        rmin = rn.min(axis=0)
        m1 = rn == rmin[None, :]
        pm = np.where(m1, pn, np.inf)
        pmin = pm.min(axis=0)
        m2 = m1 & (pm <= pmin[None, :])
        sm = np.where(m2, sn, np.inf)
        a = np.argmin(sm, axis=0)
        # all-infinite columns: any predecessor (the node is infeasible anyway)
        a = np.where(np.any(m2, axis=0), a, 0)
        cols = np.arange(c.size)
        r, p, s = rn[a, cols], pn[a, cols], sn[a, cols]
        back.append(a)
    W = len(costs)
    order = np.lexsort((s, p, r))
    k = int(order[0])
    path = [k]
    for a in reversed(back):
        k = int(a[k])
        path.append(k)
    path.reverse()
    obj = float(p[order[0]])
    if objective == "mean":
        obj /= W
    reconf = int(r[order[0]]) if np.isfinite(obj) else -1
    return path, reconf, obj


def _solve_priced(costs, E, objective, price, R_max):
    W = len(costs)
    R = min(R_max, W - 1) + 1
    c0 = np.asarray(costs[0], float)
    P = np.full((c0.size, R), np.inf)
    P[:, 0] = c0
    back: list[NDArray[np.int_]] = []
    for i in range(1, W):
        c = np.asarray(costs[i], float)
        Ei = np.asarray(E[i - 1], bool)
        # continuous joins keep r, reconfigurations move r -> r + 1
        shifted = np.concatenate([np.full((P.shape[0], 1), np.inf), P[:, :-1]], axis=1)
        Pin = np.where(Ei[:, :, None], P[:, None, :], shifted[:, None, :])  # (Ka, Kb, R)
        Pn = np.maximum(Pin, c[None, :, None]) if objective == "max" else Pin + c[None, :, None]
        a = np.argmin(Pn, axis=0)  # (Kb, R)
        P = np.take_along_axis(Pn, a[None], axis=0)[0]
        back.append(a)
    total = (P / (W if objective == "mean" else 1)) + price * np.arange(R)[None, :]
    k, r = np.unravel_index(int(np.argmin(total)), total.shape)
    obj = float(P[k, r]) / (W if objective == "mean" else 1)
    if not np.isfinite(obj):
        return [0] * W, -1, float("inf")
    path = [int(k)]
    rr = int(r)
    for i in range(W - 1, 0, -1):
        a = int(back[i - 1][path[-1], rr])
        if not np.asarray(E[i - 1], bool)[a, path[-1]]:
            rr -= 1
        path.append(a)
    path.reverse()
    return path, int(r), obj


def path_key(costs: Sequence[Array], E: Sequence[NDArray[np.bool_]], path: Sequence[int], objective: str
             ) -> tuple[int, float]:
    """``(reconfigurations, objective)`` of a given path (objective as in :func:`solve_layers`)."""
    c = np.array([costs[i][k] for i, k in enumerate(path)], float)
    r = sum(0 if E[i][path[i], path[i + 1]] else 1 for i in range(len(path) - 1))
    return r, float(c.max() if objective == "max" else c.mean())


def exhaustive_layers(costs: Sequence[Array], E: Sequence[NDArray[np.bool_]], objective: str = "max",
                      reconfiguration_cost: float | None = None) -> tuple[list[int], int, float]:
    """Brute force over every path (for tests on short paths): the lexicographic best
    ``(reconfigurations, objective)``, or with a ``reconfiguration_cost`` the smallest
    ``objective + reconfiguration_cost * reconfigurations``."""
    best, best_key, best_val = None, None, np.inf
    for path in itertools.product(*[range(len(c)) for c in costs]):
        key = path_key(costs, E, path, objective)
        if not np.isfinite(key[1]):
            continue
        if reconfiguration_cost is not None:
            v = key[1] + reconfiguration_cost * key[0]
            if v < best_val:
                best, best_key, best_val = list(path), key, v
        elif best_key is None or key < best_key:
            best, best_key = list(path), key
    if best is None:
        return [0] * len(costs), -1, float("inf")
    return best, best_key[0], best_key[1]
