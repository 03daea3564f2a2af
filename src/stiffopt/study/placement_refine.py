"""Continuous placement refinement: the vice pose optimised between the grid's bolt holes.

Around each of the best ``refine_placement.cells`` tested grid placements, the vice pose
``(x, y, z, yaw)`` is optimised on the robust objective (the worst value over the nominal pose and
the misplacement samples of :mod:`stiffopt.study.robust`, every hole re-optimised at every sample,
warm-started from the grid cell's optima) by a derivative-free optimiser from scipy
(``Nelder-Mead``, ``Powell`` or ``COBYLA``). The pose is

    T_base_frame(u) = Trans(p + [dx, dy, dz]) Rz(dyaw) Trans(-p) T_base_frame_grid

with ``p`` the cell's table position: the vice slid by ``dx, dy`` on the table (within
``+- xy_range``, default half the grid step, and the table outline), raised by ``dz`` (``0 ..
z_range``, a riser; 0 by default) and turned by ``dyaw`` about the vertical through ``p`` (within
``+- yaw_range_deg``). An unreachable hole makes a pose's objective a large penalty.

Every re-optimisation goes through the store's ``robust`` cache and the study's backend (the
process pool or Dask cluster running each evaluation's holes x samples in parallel); the optimiser
is deterministic, so a rerun replays from the cache and resumes where it stopped. The outcome is
stored (``robust`` table, under a key of its settings) so that reading a store shows it.
"""

from __future__ import annotations

import numpy as np

from .robust import PoseEvaluator, _key, _num

__all__ = ["refine_placements", "pose_of"]

_PENALTY = 1e6  # the objective of a pose with an unreachable hole (lower is better)


def pose_of(T_grid: np.ndarray, p: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The frame for ``u = [dx, dy, dz (m), dyaw (rad)]`` (see the module docstring)."""
    c, s = np.cos(u[3]), np.sin(u[3])
    Rz = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    A = np.eye(4)
    A[:3, 3] = np.asarray(p, float) + np.asarray(u[:3], float)
    B = np.eye(4)
    B[:3, 3] = -np.asarray(p, float)
    return A @ Rz @ B @ np.asarray(T_grid, float)


def _grid_step(res) -> np.ndarray:
    xyz = np.array([p["xyz"] for p in res.placements], float).reshape(-1, 3)
    out = np.zeros(3)
    for a in range(3):
        d = np.diff(np.unique(np.round(xyz[:, a], 9)))
        out[a] = float(d.min()) if d.size else 0.0
    return out


def _bounds(res, spec: dict, xyz: np.ndarray) -> np.ndarray:
    """(4, 2) bounds of ``[dx, dy, dz, dyaw]``."""
    step = _grid_step(res)
    r = spec.get("xy_range")
    rx = float(r) if r is not None else 0.5 * step[0]
    ry = float(r) if r is not None else 0.5 * step[1]
    b = np.array([[-rx, rx], [-ry, ry], [0.0, float(spec.get("z_range", 0.0))],
                  [-np.radians(float(spec.get("yaw_range_deg", 10.0))),
                   np.radians(float(spec.get("yaw_range_deg", 10.0)))]])
    table = res.config.get("table")
    if table:  # the table position stays on the table
        lo, hi = np.asarray(table["xy_min"], float), np.asarray(table["xy_max"], float)
        for a in range(2):
            b[a, 0] = max(b[a, 0], lo[a] - xyz[a])
            b[a, 1] = min(b[a, 1], hi[a] - xyz[a])
            if b[a, 0] > b[a, 1]:
                b[a] = 0.0
    return b


def refine_placements(ev: PoseEvaluator, ranked: list, spec: dict, *, compute: bool) -> dict | None:
    """Refine the best ``spec["cells"]`` tested placements (module docstring); None when
    ``spec["enabled"]`` is false, or when not computing and no stored refinement of these settings
    exists. Returns ``{"cells": [per cell], "best": the best cell's entry}``; each entry: the grid
    ``placement``, ``grid_robust_value``, ``robust_value`` (refined), ``gain`` (grid minus refined,
    in the worse-is-larger sense), ``dxyz`` (m), ``dyaw_deg``, ``T_base_frame``, ``evaluations``,
    ``method``, ``holes`` (nominal optima at the refined pose) and ``robust`` (its test)."""
    spec = {"enabled": False, "cells": 1, "max_evaluations": 16, "method": "Nelder-Mead",
            "xy_range": None, "z_range": 0.0, "yaw_range_deg": 10.0, **(spec or {})}
    if not spec["enabled"]:
        return None
    tested = [r for r in ranked if r.robust is not None][: int(spec["cells"])]
    if not tested:
        return None
    skey = _key({"refine_placement": spec, "robust": ev.settings.describe(),
                 "cells": [r.summary.placement for r in tested], "study": ev.res.meta.config_sha256})
    stored = ev.cache.get([skey]).get(skey)
    if stored is not None:
        return stored
    if not compute:
        return None
    cells = [_refine_cell(ev, r, spec) for r in tested]
    sign = 1.0 if ev.better == "lower" else -1.0
    best = min(cells, key=lambda c: sign * (c["robust_value"] if c["robust_value"] is not None else sign * np.inf))
    grid = tested[0].robust.robust_value  # the recommended grid cell's robust value
    out = {"method": spec["method"], "settings": spec, "cells": cells, "best": best,
           "best_grid_placement": tested[0].summary.placement, "best_grid_robust_value": _num(grid),
           "gain_over_best_grid": _num(sign * (grid - best["robust_value"]))
           if best["robust_value"] is not None else None,
           "gain_ratio_over_best_grid": _num(grid / best["robust_value"]) if best["robust_value"] else None}
    ev.cache.put({skey: out})
    return out


def _refine_cell(ev: PoseEvaluator, rec, spec: dict) -> dict:
    from scipy.optimize import minimize

    res = ev.res
    p = rec.summary.placement
    T_grid = ev.frames[p]
    xyz = np.asarray(rec.summary.xyz, float)
    bounds = _bounds(res, spec, xyz)
    free = np.flatnonzero(bounds[:, 1] - bounds[:, 0] > 1e-12)
    centre = np.clip(np.zeros(4), bounds[:, 0], bounds[:, 1])
    half = np.maximum(np.maximum(bounds[:, 1] - centre, centre - bounds[:, 0]), 1e-12)
    sign = 1.0 if ev.better == "lower" else -1.0
    seen: dict[tuple, tuple[float, object]] = {}

    def full(x: np.ndarray) -> np.ndarray:
        u = centre.copy()
        u[free] = centre[free] + np.asarray(x, float) * half[free]
        return np.clip(u, bounds[:, 0], bounds[:, 1])

    def objective(x) -> float:
        u = full(x)
        k = tuple(np.round(u, 12))
        if k not in seen:
            if np.allclose(u, 0.0):
                r = rec.robust  # the grid cell itself: its own test
            else:
                r = ev.record(p, pose_of(T_grid, xyz, u))
            v = sign * r.robust_value if r is not None and np.isfinite(r.robust_value) else _PENALTY
            seen[k] = (float(min(v, _PENALTY)), r)
        return seen[k][0]

    n = len(free)
    grid_value = rec.robust.robust_value
    if n:
        x0 = (np.zeros(4) - centre)[free] / half[free]
        lim = [(-1.0, 1.0)] * n
        maxfev = int(spec["max_evaluations"])
        method = spec["method"]
        if method == "Nelder-Mead":
            simplex = np.vstack([x0] + [x0 + 0.5 * np.eye(n)[i] * (1 if x0[i] <= 0.5 else -1) for i in range(n)])
            minimize(objective, x0, method="Nelder-Mead", bounds=lim,
                     options={"maxfev": maxfev, "initial_simplex": simplex, "xatol": 1e-3, "fatol": 1e-4})
        elif method == "Powell":
            minimize(objective, x0, method="Powell", bounds=lim, options={"maxfev": maxfev, "xtol": 1e-3})
        else:
            minimize(objective, x0, method="COBYLA", bounds=lim,
                     options={"maxiter": maxfev, "rhobeg": 0.5, "tol": 1e-3})
    objective(np.zeros(n) if not n else (np.zeros(4) - centre)[free] / half[free])
    k_best = min(seen, key=lambda k: (seen[k][0], np.abs(np.asarray(k)).sum()))
    v_best, r_best = seen[k_best]
    u = np.asarray(k_best, float)
    refined = r_best.robust_value if r_best is not None else float("nan")
    return {"placement": p, "orientation_name": rec.summary.orientation_name,
            "grid_xyz": [float(x) for x in xyz], "grid_robust_value": _num(grid_value),
            "robust_value": _num(refined), "gain": _num(sign * (grid_value - refined)),
            "gain_ratio": _num(grid_value / refined) if refined else None,
            "dxyz": [float(x) for x in u[:3]], "dyaw_deg": float(np.degrees(u[3])),
            "bounds": bounds.tolist(), "T_base_frame": pose_of(T_grid, xyz, u).tolist(),
            "evaluations": len(seen), "method": spec["method"],
            "robust_within": None if r_best is None else r_best.within,
            "holes": [] if r_best is None else [h.data() for h in r_best.nominal_holes],
            "robust": None if r_best is None else r_best.data()}
