"""Optimise a whole toolpath as one motion (thesis 7.7).

1. Sample the redundancy at every waypoint (:func:`~stiffopt.path.sampling.sample_waypoints`:
   the global search per waypoint, free rotation x self-motion x branches, chains carried by
   continuous IK).
2. Join samples of consecutive waypoints (:meth:`Toolpath.continuous`), solve the layered
   shortest path (:func:`~stiffopt.path.graph.solve_layers`: fewest reconfigurations, then the
   bottleneck or the sum), with lazy collision checks: the chosen nodes and interpolations are
   checked, colliding ones removed and the path solved again.
3. Refine the whole path continuously: every waypoint's own cost
   (:func:`~stiffopt.path.refine.refine_path`, the sum refinement), then for ``objective: max``
   the bottleneck over the whole path (:func:`~stiffopt.path.minimax.minimax_refine`, epigraph
   form with SLSQP), with pursuit starts when the result is still more than 1 % above the lower
   bound (:func:`~stiffopt.path.sampling.pursuit_chain`).
4. Plan every reconfiguration's motion (:mod:`~stiffopt.path.reconfigure`) and certify the result
   (:func:`~stiffopt.path.certificate.certify`: objective, lower bound, gap, what limits it).

The naive path (start at the first waypoint's optimum and follow by continuous IK) is one of the
sampled chains, so the result is never worse than it; the lower bound is the worst (``max``) or the
mean (``mean``) of the per-waypoint optima, each the best configuration found at that waypoint by
the global search or anywhere else in the run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import UnreachableError
from .certificate import Certificate, certify
from .graph import solve_layers
from .minimax import minimax_refine
from .problem import Toolpath
from .reconfigure import plan_reconfiguration_motions
from .refine import joined, refine_path
from .sampling import branch_codes, naive_path, pursuit_chain, sample_waypoints

__all__ = ["PathResult", "Reconfiguration", "PathGraph", "build_graph", "solve_graph", "plan_path"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Reconfiguration:
    """A non-continuous move between waypoints ``after`` and ``after + 1``.

    Attributes:
        after: index of the waypoint before the move.
        joint_step: largest joint change of the move, rad.
        reason: why the move is not continuous.
        motion: (m, n) rad, the planned collision-free joint-space motion (first row: the
            configuration it starts from, drilling the retract configuration of hole ``after``;
            last row: where it ends), or None when it was not planned (``plan_note`` says why).
        times: (m,) s from the start of the motion, each segment at the joints' velocity limits
            (scaled by the trajectory's ``velocity_scale`` when exported).
        plan_note: how the motion was planned, or why not.
    """

    after: int
    joint_step: float
    reason: str
    motion: Array | None = None
    times: Array | None = None
    plan_note: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"after_waypoint": int(self.after), "before_waypoint": int(self.after) + 1,
                "joint_step": self.joint_step, "reason": self.reason,
                "motion": None if self.motion is None else self.motion.tolist(),
                "duration": None if self.times is None else float(self.times[-1]), "plan_note": self.plan_note}


@dataclass
class PathResult:
    """A path optimised as one motion.

    Attributes:
        q: (W, n) rad, one configuration per waypoint, URDF joint order.
        metric: (W,) metric values at the waypoints (the metric's own sign and unit; drilling
            with a stroke: the stroke metric of each hole).
        cost: (W,) the costs minimised (``metric.cost``).
        objective_kind: ``"max"`` (the worst waypoint) or ``"mean"``.
        objective: the objective in metric units (worst or mean metric along the path).
        lower_bound: the same objective of the per-waypoint optima (no path can do better).
        naive: objective of the naive path (first optimum + continuous IK); NaN if it fails.
        naive_reason: why the naive path fails ("" if it does not).
        naive_q: (W, n) the naive path, rad (NaN rows from its first failure on).
        waypoint_optima: (W,) metric of the best configuration found at each waypoint.
        reconfigurations: the unavoidable non-continuous moves (fewest possible over the samples,
            each placed where the objective suffers least).
        max_joint_step: largest joint change between consecutive waypoints over the continuous
            moves, rad (NaN when every move is a reconfiguration); ``step_limit`` is the allowed one.
        metric_name: the metric's name; stats: counters and timings (s).
        certificate: objective, lower bound, gap (%) and what limits the path
            (:class:`~stiffopt.path.certificate.Certificate`).
    """

    q: Array
    metric: Array
    cost: Array
    objective_kind: str
    objective: float
    lower_bound: float
    naive: float
    naive_reason: str
    waypoint_optima: Array
    reconfigurations: list[Reconfiguration]
    max_joint_step: float
    step_limit: float
    metric_name: str = ""
    joint_names: tuple[str, ...] = ()
    naive_q: Array | None = None
    stats: dict[str, float] = field(default_factory=dict)
    certificate: Certificate | None = None

    @property
    def continuous(self) -> bool:
        """The whole path is one continuous motion (no reconfiguration)."""
        return not self.reconfigurations

    def to_dict(self) -> dict[str, Any]:
        return {"q": self.q.tolist(), "metric": self.metric.tolist(), "objective": self.objective,
                "objective_kind": self.objective_kind, "lower_bound": self.lower_bound, "naive": self.naive,
                "naive_reason": self.naive_reason,
                "max_joint_step": self.max_joint_step if np.isfinite(self.max_joint_step) else None,
                "step_limit": self.step_limit, "continuous": self.continuous,
                "reconfigurations": [r.to_dict() for r in self.reconfigurations],
                "waypoint_optima": self.waypoint_optima.tolist(), "metric_name": self.metric_name,
                "joint_names": list(self.joint_names), "stats": dict(self.stats),
                "certificate": None if self.certificate is None else self.certificate.to_dict()}


def _waypoint_optima(g: "PathGraph", Q: Array, c: Array, best: Array | None = None, best_q: Array | None = None
                     ) -> tuple[Array, Array]:
    """Per waypoint the cheapest configuration found anywhere in the run: ``(cost (W,), q (W, n))``."""
    W = Q.shape[0]
    out, out_q = np.empty(W), np.empty_like(Q)
    for i in range(W):
        cand = [(g.optima[i].best.ranking_cost, g.optima[i].best.q), (c[i], Q[i])]
        if best is not None:
            cand.append((best[i], best_q[i]))
        if np.isfinite(g.cost[i]).any():
            k = int(np.argmin(g.cost[i]))
            cand.append((float(g.cost[i][k]), g.q[i][k]))
        out[i], out_q[i] = min(cand, key=lambda x: x[0])
    return out, out_q


PURSUIT_STARTS = 2
PURSUIT_REACH = 1.3  # chains whose raw worst cost is above this times the path's are not refined


def _above(c: Array, best: Array, rel: float = 1e-9) -> bool:
    """The worst cost is above the worst per-waypoint optimum by more than ``rel`` (relative)."""
    return bool(np.max(c) > np.max(best) + rel * max(abs(np.max(best)), 1e-300))


def _pursuit_starts(tp: Toolpath, g: "PathGraph", Q: Array, c: Array, cont: NDArray[np.bool_], best: Array,
                    stats: dict) -> tuple[Array, Array, NDArray[np.bool_]]:
    """More starts for the minimax when the path is above its lower bound: from the optimum of
    the waypoint with the worst own optimum, on every IK branch found there, a
    :func:`~stiffopt.path.sampling.pursuit_chain` towards each waypoint's cheapest sample of that
    branch; the ``PURSUIT_STARTS`` chains with the lowest worst cost (not above ``PURSUIT_REACH``
    times the path's) are refined by the minimax and the best path kept (only continuous,
    collision-free chains are used)."""
    W = tp.W
    if np.any(~cont):
        return Q, c, cont
    b = int(np.argmax(best))
    codes = [branch_codes(tp, q) for q in g.q]
    chains = []
    for k in np.unique(codes[b]):
        r = np.flatnonzero((codes[b] == k) & np.isfinite(g.cost[b]))
        if r.size == 0:
            continue
        targets = np.empty_like(Q)
        for i in range(W):
            ri = np.flatnonzero((codes[i] == k) & np.isfinite(g.cost[i]))
            targets[i] = g.q[i][ri[np.argmin(g.cost[i][ri])]] if ri.size else Q[i]
        P = pursuit_chain(tp, b, g.q[b][r[np.argmin(g.cost[b][r])]], targets)
        if P is None:
            continue
        cp = tp.costs(np.arange(W), P)
        if np.all(np.isfinite(cp)):
            chains.append((float(np.max(cp)), P, cp))
    chains.sort(key=lambda x: x[0])
    stats["pursuit_chains"] = len(chains)
    ok_cont = np.ones(W - 1, bool)
    for worst, P, cp in chains[:PURSUIT_STARTS]:
        reach = PURSUIT_REACH * np.max(c) if np.max(c) > 0 else np.max(c) / PURSUIT_REACH
        if worst > reach:
            break
        if not (np.all(tp.node_free(P)) and np.all(joined(tp, np.arange(W - 1), P[:-1], P[1:]))):
            continue
        P2, c2, st = minimax_refine(tp, P, cp, ok_cont)
        stats["pursuit_minimax_accepted"] = stats.get("pursuit_minimax_accepted", 0) + st.get("minimax_accepted", 0)
        if np.max(c2) < np.max(c):
            Q, c, cont = P2, c2, ok_cont.copy()
    return Q, c, cont


def _objective(c: Array, kind: str) -> float:
    return float(np.max(c) if kind == "max" else np.mean(c))


@dataclass
class PathGraph:
    """The layered graph of a toolpath.

    Attributes:
        q: per waypoint (K_i, n) sampled configurations, rad.
        cost: per waypoint (K_i,) node costs (``inf``: found to collide).
        E: per segment (K_i, K_{i+1}) continuous joins (cleared where the interpolation collides).
        optima: the per-waypoint global search results.
        naive_q: (W, n) the naive path (NaN rows after a failure); naive_reason: "" or why it fails.
        naive_cost: (W,) its costs, or None when it fails; its nodes are the last of every layer.
    """

    q: list[Array]
    cost: list[Array]
    E: list[NDArray[np.bool_]]
    optima: list
    naive_q: Array
    naive_reason: str
    naive_cost: Array | None
    checked_nodes: list[set] = field(default_factory=list)
    checked_edges: set = field(default_factory=set)


def build_graph(tp: Toolpath, *, samples: int = 24, seed: int | None = None) -> PathGraph:
    """Sample every waypoint, add the naive path, join consecutive samples (no collision checks yet)."""
    W = tp.W
    S = sample_waypoints(tp, samples=samples, seed=tp.options.seed if seed is None else seed)
    Qn, naive_reason = naive_path(tp, S.optima[0].best.q)
    naive_cost = None
    if not naive_reason:
        naive_cost = tp.costs(np.arange(W), Qn)
        for i in range(W):
            S.q[i] = np.vstack([S.q[i], Qn[i]])
            S.cost[i] = np.append(S.cost[i], naive_cost[i])
    E = [tp.continuous(i, S.q[i], S.q[i + 1]) for i in range(W - 1)]
    g = PathGraph(S.q, [c.copy() for c in S.cost], E, S.optima, Qn, naive_reason, naive_cost,
                  [set() for _ in range(W)], set())
    if naive_cost is not None:  # the naive path was collision checked while it was built
        for i in range(W):
            k = len(g.cost[i]) - 1
            g.checked_nodes[i].add(k)
            if i < W - 1:
                g.checked_edges.add((i, k, len(g.cost[i + 1]) - 1))
    return g


def solve_graph(tp: Toolpath, g: PathGraph, max_rounds: int = 50) -> tuple[list[int], int]:
    """The best path through ``g`` with lazy collision checks: ``(index per waypoint, rounds)``.

    The chosen nodes (drilling: with their approach/retract lines) and the interpolations of the
    chosen continuous joins (drilling: the transfer between retract points) are checked; colliding ones are removed from ``g`` and the graph solved again.

    Raises:
        UnreachableError: every configuration sequence has a colliding or infeasible node.
    """
    W = tp.W
    rounds = 0
    while True:
        rounds += 1
        path, _, obj = solve_layers(g.cost, g.E, tp.objective, tp.reconfiguration_cost)
        if not np.isfinite(obj):
            raise UnreachableError("no collision-free configuration sequence along the path")
        nodes = [(i, k) for i, k in enumerate(path) if k not in g.checked_nodes[i]]
        bad = False
        if nodes:
            ok = tp.node_free(np.array([g.q[i][k] for i, k in nodes]))
            for (i, k), o in zip(nodes, ok):
                g.checked_nodes[i].add(k)
                if not o:
                    g.cost[i][k] = np.inf
                    bad = True
        edges = [(i, path[i], path[i + 1]) for i in range(W - 1)
                 if g.E[i][path[i], path[i + 1]] and (i, path[i], path[i + 1]) not in g.checked_edges]
        if edges and (tp.checker is not None or tp.kind == "drilling"):
            ok = tp.segment_collision_free(np.array([g.q[i][a] for i, a, _ in edges]),
                                           np.array([g.q[i + 1][b] for i, _, b in edges]))
            for e, o in zip(edges, ok):
                g.checked_edges.add(e)
                if not o:
                    g.E[e[0]][e[1], e[2]] = False
                    bad = True
        else:
            g.checked_edges.update(edges)
        if not bad or rounds >= max_rounds:
            return path, rounds


def plan_path(tp: Toolpath, *, samples: int = 24, refine_iters: int = 15, seed: int | None = None,
              max_rounds: int = 50, plan_reconfigurations: bool = True) -> PathResult:
    """Optimise ``tp`` as one motion (see the module docstring).

    Args:
        tp: the toolpath problem.
        samples: configurations kept per waypoint (before the chains carried from neighbours).
        refine_iters: iterations of the whole-path refinement (0: the graph solution).
        seed: random seed of the sampling (default ``tp.options.seed``).
        max_rounds: lazy collision-check rounds of the graph search.
        plan_reconfigurations: plan the collision-free motion of every reconfiguration
            (:mod:`stiffopt.path.reconfigure`).

    Raises:
        UnreachableError: a waypoint cannot be reached at all, or every sample of one collides.
    """
    t0 = time.perf_counter()
    W = tp.W
    g = build_graph(tp, samples=samples, seed=seed)
    t1 = time.perf_counter()
    path, rounds = solve_graph(tp, g, max_rounds)
    t2 = time.perf_counter()
    Q = np.array([g.q[i][k] for i, k in enumerate(path)])
    c = np.array([g.cost[i][k] for i, k in enumerate(path)])
    cont = np.array([bool(g.E[i][path[i], path[i + 1]]) for i in range(W - 1)])
    graph_obj = _objective(c, tp.objective)
    Q, c, rstats = refine_path(tp, Q, c, cont, iters=refine_iters)
    best, best_q = _waypoint_optima(g, Q, c)
    # the bottleneck: unless the worst waypoint already sits at its own optimum
    if tp.objective == "max" and refine_iters > 0 and _above(c, best):
        Q, c, mstats = minimax_refine(tp, Q, c, cont)
        rstats.update(mstats)
        best, best_q = _waypoint_optima(g, Q, c, best, best_q)
        if _above(c, best, 1e-2):
            Q, c, cont = _pursuit_starts(tp, g, Q, c, cont, best, rstats)
            best, best_q = _waypoint_optima(g, Q, c, best, best_q)
    t3 = time.perf_counter()
    steps = np.max(np.abs(np.diff(Q, axis=0)), axis=1)
    recs = [Reconfiguration(int(i), float(steps[i]), tp.step_reason(i, Q[i], Q[i + 1]) or "no continuous join found")
            for i in np.flatnonzero(~cont)]
    if recs and plan_reconfigurations:
        recs = plan_reconfiguration_motions(tp, Q, recs, seed=tp.options.seed if seed is None else seed)
    t4 = time.perf_counter()
    to_val = tp.metric.cost_from_value
    objective = float(to_val(_objective(c, tp.objective)))
    lower_bound = float(to_val(_objective(best, tp.objective)))
    free = None
    if recs and tp.reconfiguration_cost is None:
        _, _, fo = solve_layers(g.cost, g.E, tp.objective, reconfiguration_cost=0.0)
        free = float(to_val(fo)) if np.isfinite(fo) else None
    cert = certify(tp, Q, c, cont, best, best_q, objective, lower_bound, free)
    stats = {"seconds": time.perf_counter() - t0, "sampling_seconds": t1 - t0, "graph_seconds": t2 - t1,
             "refine_seconds": t3 - t2, "reconfiguration_planning_seconds": t4 - t3,
             "samples": int(sum(len(x) for x in g.q)), "edges": int(sum(int(e.sum()) for e in g.E)),
             "graph_rounds": rounds, "graph_objective": float(to_val(graph_obj)), "evaluated": int(tp.evaluated),
             **rstats}
    return PathResult(
        q=Q, metric=np.asarray(to_val(c), float), cost=c, objective_kind=tp.objective,
        objective=objective, lower_bound=lower_bound,
        naive=float(to_val(_objective(g.naive_cost, tp.objective))) if g.naive_cost is not None else float("nan"),
        naive_reason=g.naive_reason, waypoint_optima=np.asarray(to_val(best), float), reconfigurations=recs,
        max_joint_step=float(np.max(steps[cont])) if np.any(cont) else float("nan"), step_limit=tp.max_joint_step,
        metric_name=getattr(tp.metric, "name", ""), joint_names=tuple(tp.robot.joint_names), stats=stats,
        naive_q=g.naive_q, certificate=cert)
