"""One toolpath problem: the robot, one task per waypoint, the metric along the path, the rules
that join consecutive configurations.

Costs are the metric's lower-is-better cost (``metric.cost``): at the TCP in TCP axes for drilling
(with the hole's stroke when the task has one: the stroke cost from that start), in path-frame
axes for milling (:class:`~stiffopt.path.frame_metric.PathFrameMetric`).

Two configurations ``q_a`` at waypoint i and ``q_b`` at i + 1 are joined *continuously* when
``max_j |q_b - q_a| <= max_joint_step`` and, for milling, the straight joint-space interpolation
keeps the TCP within ``deviation`` (m) of the straight segment and its axis within
``axis_deviation`` (rad) of the interpolated tool axis; otherwise going from one to the other is a
*reconfiguration*. Drilling: between holes the tool is retracted ``retract`` m up its axis and
moved in a straight joint-space line to the next hole's retract point; a join is continuous when
the joint step is within the limit and that transfer (and both approach/retract lines) is
collision free (:mod:`stiffopt.path.drilling`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..optimise import NumericIK, SearchOptions, Task
from ..optimise.ik import joint_bounds, task_residual
from ..optimise.search import evaluate_strokes
from .drilling import retract_line, transfer_samples
from .frame_metric import PathFrameMetric
from .waypoints import segment_deviation

__all__ = ["Toolpath", "distinct_digits"]

Array = NDArray[np.float64]
INTERP = np.array([0.25, 0.5, 0.75])


def distinct_digits(a: float, b: float, least: int = 3) -> tuple[str, str]:
    """``a`` and ``b`` printed with the fewest significant digits (at least ``least``) that tell
    them apart, so that "0.0500001 > 0.05" never prints as "0.05 > 0.05"."""
    for k in range(least, 18):
        sa, sb = f"{a:.{k}g}", f"{b:.{k}g}"
        if float(sa) != float(sb) or a == b:
            return sa, f"{b:g}" if float(f"{b:g}") == b else sb
    return repr(a), repr(b)


@dataclass
class Toolpath:
    """A toolpath to optimise as one motion.

    Attributes:
        robot: the robot with its tool.
        tasks: one :class:`~stiffopt.optimise.Task` per waypoint, in order; for milling the target
            x axis is the feed direction (the path frame).
        metric: the metric (lower cost is better; ``metric.cost``).
        processes: one process per waypoint (drilling: TCP axes; milling: path-frame axes).
        kind: ``"milling"`` or ``"drilling"``.
        objective: ``"max"`` (the worst waypoint) or ``"mean"`` of the cost along the path.
        max_joint_step: rad, every joint, between consecutive waypoints.
        deviation: m; axis_deviation: rad (milling interpolation check).
        options: the global search settings used at every waypoint (limit and singularity
            margins, clearance, collision settings).
        checker: collision checker or None.
        reconfiguration_cost: None: the fewest reconfigurations first; a number (cost units,
            >= 0): the price of one reconfiguration added to the objective
            (:func:`~stiffopt.path.graph.solve_layers`).
        retract: drilling: distance above the entry point (m, along the tool axis) the tool
            retracts to between holes (the stroke's approach start if that is higher; 0: the
            transfer starts at the entry point).
    """

    robot: Any
    tasks: list[Task]
    metric: Any
    processes: list
    kind: Literal["milling", "drilling"] = "milling"
    objective: Literal["max", "mean"] = "max"
    max_joint_step: float = 0.05
    deviation: float = 1e-4
    axis_deviation: float = 0.01
    options: SearchOptions = field(default_factory=SearchOptions)
    checker: Any = None
    reconfiguration_cost: float | None = None
    retract: float = 0.0

    def __post_init__(self) -> None:
        if len(self.tasks) < 2:
            raise InputError(f"a path needs at least 2 waypoints, got {len(self.tasks)}")
        if len(self.processes) != len(self.tasks):
            raise InputError(f"{len(self.processes)} processes for {len(self.tasks)} waypoints")
        if self.kind not in ("milling", "drilling"):
            raise InputError(f"path kind = {self.kind!r}; valid: 'milling', 'drilling'")
        if self.objective not in ("max", "mean"):
            raise InputError(f"objective = {self.objective!r}; valid: 'max', 'mean'")
        if not np.isfinite(self.max_joint_step) or not 0 < self.max_joint_step <= np.pi:
            raise InputError(f"max_joint_step = {self.max_joint_step!r} rad; must be in (0, pi]")
        rc = self.reconfiguration_cost
        if rc is not None and (not np.isfinite(rc) or rc < 0):
            raise InputError(f"reconfiguration_cost = {rc!r}; must be finite and >= 0 (or None)")
        if not np.isfinite(self.retract) or self.retract < 0:
            raise InputError(f"retract = {self.retract!r} m; must be finite and >= 0")
        self._retract_cache: dict[bytes, tuple[Array, bool, str]] = {}
        self.T = np.stack([t.T_base_target for t in self.tasks])  # (W, 4, 4) path frames
        self.free_rotation = self.tasks[0].free_rotation
        self.rows = list(self.tasks[0].constrained_rows)
        self.bounds = joint_bounds(self.robot, self.options.limit_margin)
        self.proj = NumericIK(max_iter=20, tol_pos=1e-9, tol_rot=1e-8, max_step=0.2)
        self.evaluated = 0

    @property
    def W(self) -> int:
        return len(self.tasks)

    # ------------------------------------------------------------------ costs
    def metric_at(self, i: int):
        """The metric object used at waypoint i (path-frame wrapper for milling)."""
        return PathFrameMetric(self.metric, self.T[i, :3, :3]) if self.kind == "milling" else self.metric

    def entry_costs(self, idx: Array, Q: Array) -> Array:
        """Costs (B,) of configurations Q (B, n) at waypoints ``idx`` (B,), at the TCP point
        (without the stroke); grouped into one metric call per distinct process."""
        idx = np.asarray(idx, int)
        out = np.full(Q.shape[0], np.inf)
        if Q.shape[0] == 0:
            return out
        self.evaluated += Q.shape[0]
        groups: dict[int, list[int]] = {}
        for b, i in enumerate(idx):
            groups.setdefault(id(self.processes[i]), []).append(b)
        for rows in groups.values():
            rows = np.asarray(rows)
            p = self.processes[idx[rows[0]]]
            m = PathFrameMetric(self.metric, self.T[idx[rows], :3, :3]) if self.kind == "milling" else self.metric
            c = np.asarray(m.cost(self.robot, Q[rows], p, check=False), float).reshape(-1)
            out[rows] = np.where(np.isfinite(c), c, np.inf)
        return out

    def costs(self, idx: Array, Q: Array) -> Array:
        """Node costs (B,): the entry cost, or for a hole with a stroke the stroke cost from q."""
        idx = np.asarray(idx, int)
        if self.tasks[0].stroke is None:
            return self.entry_costs(idx, Q)
        out = np.full(Q.shape[0], np.inf)
        for i in np.unique(idx):
            rows = np.flatnonzero(idx == i)
            self.evaluated += rows.size
            res = evaluate_strokes(self.robot, self.tasks[i], Q[rows], self.metric, self.processes[i],
                                   self.options, self.checker)
            for r, s in zip(rows, res):
                if s.feasible:
                    out[r] = float(self.metric.cost_from_value(s.value))
        return out

    def values(self, idx: Array, Q: Array) -> Array:
        """Metric values (B,) (the metric's own sign) from :meth:`costs`."""
        return np.asarray(self.metric.cost_from_value(self.costs(idx, Q)), float)

    # ------------------------------------------------------------------ the constraint manifold
    def jacobian_rows(self, idx: Array, Q: Array) -> Array:
        """Task Jacobian rows (B, k, n) constrained at waypoints idx (target axes)."""
        Tq, J = self.robot.fk_and_jacobian(Q, check=False)
        _, Jr = task_residual(Tq, J, self.T[idx], free_rotation=self.free_rotation)
        return Jr[:, self.rows, :]

    def sigma_min(self, idx: Array, Q: Array) -> Array:
        if Q.shape[0] == 0:
            return np.empty(0)
        return np.linalg.svd(self.jacobian_rows(idx, Q), compute_uv=False)[:, -1]

    def null_space(self, idx: Array, Q: Array) -> Array:
        """Orthonormal bases (B, n, d) of the self-motion (+ free rotation) at Q."""
        _, _, Vt = np.linalg.svd(self.jacobian_rows(idx, Q))
        return np.swapaxes(Vt[:, len(self.rows):, :], 1, 2)

    def project(self, idx: Array, Q: Array, max_step: float | None = None, max_iter: int = 20
                ) -> tuple[Array, NDArray[np.bool_]]:
        """Configurations on the waypoints' task manifolds nearest (by IK descent) to Q, within the
        joint limits shrunk by the limit margin; ``(q (B, n), converged (B,))``."""
        solver = self.proj if max_step is None else NumericIK(max_iter=max_iter, tol_pos=1e-9, tol_rot=1e-8,
                                                             max_step=max_step)
        q, ok, _ = solver.solve_task(self.robot, self.T[np.asarray(idx, int)], np.asarray(Q, float),
                                     free_rotation=self.free_rotation, max_iter=max_iter, bounds=self.bounds)
        return q, ok

    def feasible(self, idx: Array, Q: Array, ok: NDArray[np.bool_] | None = None) -> NDArray[np.bool_]:
        """Converged (``ok``), within the joint limits with margin, above the singularity margin
        (no collision check: see :meth:`collision_free`)."""
        f = np.ones(Q.shape[0], bool) if ok is None else np.asarray(ok, bool).copy()
        f &= np.all(np.isfinite(Q), axis=1)
        f &= self.robot.within_limits(np.where(np.isfinite(Q), Q, 0.0), self.options.limit_margin - 1e-9)
        f[f] &= self.sigma_min(np.asarray(idx)[f], Q[f]) >= self.options.singularity_margin
        return f

    def collision_free(self, Q: Array) -> NDArray[np.bool_]:
        """Clearance >= the search clearance for every row of Q (B, n)."""
        if self.checker is None or Q.shape[0] == 0:
            return np.ones(Q.shape[0], bool)
        return self.checker.clearance(Q) >= self.options.clearance

    @property
    def retract_distance(self) -> float:
        """Drilling: how far above the entry point (m) the tool goes between holes."""
        st = self.tasks[0].stroke
        return max(self.retract, st.approach if st is not None else 0.0) if self.kind == "drilling" else 0.0

    def retract_configs(self, Q: Array) -> tuple[Array, NDArray[np.bool_], list[str]]:
        """Drilling: the retract configurations (B, n) rad of hole configurations Q (B, n), whether
        the approach/retract line is feasible and collision free (B,), and why not (cached per q)."""
        Q = np.atleast_2d(np.asarray(Q, float))
        keys = [q.tobytes() for q in Q]
        todo = [b for b, k in enumerate(keys) if k not in self._retract_cache]
        if todo:
            L, ok, why = retract_line(self, Q[todo])
            for j, b in enumerate(todo):
                self._retract_cache[keys[b]] = (L[j, -1], bool(ok[j]), why[j])
        R = np.array([self._retract_cache[k][0] for k in keys]).reshape(Q.shape)
        return R, np.array([self._retract_cache[k][1] for k in keys], bool), [self._retract_cache[k][2] for k in keys]

    def node_free(self, Q: Array) -> NDArray[np.bool_]:
        """(B,): collision free and, for drilling, the approach/retract line feasible and free."""
        ok = self.collision_free(Q)
        if self.kind == "drilling" and np.any(ok):
            r = np.flatnonzero(ok)
            ok[r] = self.retract_configs(Q[r])[1]
        return ok

    def transfer_free(self, Qa: Array, Qb: Array) -> NDArray[np.bool_]:
        """Drilling (P,): the straight joint-space transfer from the retract configuration of
        hole configuration Qa[p] to that of Qb[p] (next hole) is collision free, both
        approach/retract lines included."""
        Ra, oka, _ = self.retract_configs(Qa)
        Rb, okb, _ = self.retract_configs(Qb)
        ok = oka & okb
        r = np.flatnonzero(ok)
        if r.size and self.checker is not None:
            S = transfer_samples(Ra[r], Rb[r])
            free = self.collision_free(np.vstack(S))
            ends = np.cumsum([len(x) for x in S])
            ok[r] = [bool(np.all(f)) for f in np.split(free, ends[:-1])]
        return ok

    # ------------------------------------------------------------------ joining waypoints
    def continuous(self, i: int, Qa: Array, Qb: Array) -> NDArray[np.bool_]:
        """(Ka, Kb): configurations Qa at waypoint i and Qb at i + 1 are joined continuously
        (joint step and, for milling, the interpolation stays on the path; no collision check)."""
        step = np.max(np.abs(Qb[None, :, :] - Qa[:, None, :]), axis=2)
        E = step <= self.max_joint_step + 1e-12
        if self.kind != "milling" or not np.any(E):
            return E
        a, b = np.nonzero(E)
        E[a, b] = self.on_path(i, Qa[a], Qb[b])
        return E

    def interpolate(self, Qa: Array, Qb: Array) -> Array:
        """Straight joint-space interpolation (P, m, n) at the fractions ``INTERP``."""
        return Qa[:, None, :] + INTERP[None, :, None] * (Qb - Qa)[:, None, :]

    def on_path(self, i: int, Qa: Array, Qb: Array) -> NDArray[np.bool_]:
        """(P,): the interpolation between pairs Qa[p] (waypoint i) and Qb[p] (i + 1) stays
        within the deviation limits of the straight path segment."""
        if Qa.shape[0] == 0:
            return np.zeros(0, bool)
        Qi = self.interpolate(Qa, Qb)
        T = self.robot.fk(Qi.reshape(-1, self.robot.n), check=False).reshape(Qi.shape[:2] + (4, 4))
        P0, P1 = self.T[i, :3, 3], self.T[i + 1, :3, 3]
        A0, A1 = self.T[i, :3, 2], self.T[i + 1, :3, 2]
        dist, ang = segment_deviation(T[..., :3, 3], T[..., :3, 2], P0, P1, A0, A1, INTERP)
        return (dist <= self.deviation) & (ang <= self.axis_deviation)

    def segment_collision_free(self, Qa: Array, Qb: Array) -> NDArray[np.bool_]:
        """(P,): the interpolation of each pair is collision free (milling: between the waypoints;
        drilling: the transfer between the holes' retract points, :meth:`transfer_free`)."""
        if Qa.shape[0] == 0:
            return np.ones(0, bool)
        if self.kind == "drilling":
            return self.transfer_free(Qa, Qb)
        if self.checker is None:
            return np.ones(Qa.shape[0], bool)
        Qi = self.interpolate(Qa, Qb)
        return self.collision_free(Qi.reshape(-1, self.robot.n)).reshape(Qi.shape[:2]).all(axis=1)

    def step_reason(self, i: int, qa: Array, qb: Array) -> str:
        """Why the move from waypoint i to i + 1 is not continuous ("" if it is)."""
        step = float(np.max(np.abs(qb - qa)))
        if step > self.max_joint_step + 1e-12:
            j = int(np.argmax(np.abs(qb - qa)))
            a, b = distinct_digits(step, self.max_joint_step)
            return f"joint {self.robot.joint_names[j]} moves {a} rad > max_joint_step {b} rad"
        if self.kind == "milling" and not self.on_path(i, qa[None], qb[None])[0]:
            return f"the joint interpolation leaves the path (> {self.deviation:g} m or {self.axis_deviation:g} rad)"
        if self.kind == "drilling":
            for q, k in ((qa, i), (qb, i + 1)):
                _, ok, why = self.retract_configs(q[None])
                if not ok[0]:
                    return f"hole {k}: {why[0]}"
            if not self.transfer_free(qa[None], qb[None])[0]:
                return (f"the transfer (straight joint-space line) from the retract point of hole {i} to that "
                        f"of hole {i + 1} collides")
            return ""
        if not self.segment_collision_free(qa[None], qb[None])[0]:
            return "the joint interpolation collides"
        return ""
