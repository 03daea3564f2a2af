"""How far an optimised path is from the best it could be, and what holds it there.

The *per-waypoint lower bound* is the objective (worst or mean) of every waypoint's own optimum
(the best configuration found for it alone, anywhere in the run); no path can do better. The
certificate states the objective, that bound and the gap between them in percent of the bound, and

* ``optimal: equals the per-waypoint lower bound`` when the gap is zero (for ``max``: the worst
  waypoint of the path sits at its own optimum), or
* what limits the path at its *critical waypoints* (``max``: those at the worst cost; ``mean``:
  the three farthest above their own optimum): every *active* constraint of the connected stretch
  of waypoints around them, i.e. the step limit between waypoints i and i + 1 where a joint moves
  the full ``max_joint_step``, a joint at its limit margin, the singularity margin, the clearance, a
  reconfiguration next to the stretch (or the rule "fewest reconfigurations first" when allowing
  more would be better), and, when nothing is active, the IK branch (the waypoint's optimum is on
  a branch the path does not reach) or a local optimum.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..optimise.branches import branch_label, branch_names

__all__ = ["Limit", "Certificate", "certify"]

Array = NDArray[np.float64]
OPTIMAL_GAP = 1e-3  # %: below this the objective equals the bound within the solvers' tolerances
LimitKind = Literal["step_limit", "reconfiguration", "joint_limit_margin", "singularity_margin", "clearance",
                    "branch", "local_optimum"]


@dataclass(frozen=True)
class Limit:
    """One constraint that holds the path above its lower bound.

    Attributes:
        kind: what it is (see :data:`LimitKind`).
        waypoint: the waypoint (for ``step_limit`` and ``reconfiguration``: the first of the pair
            ``waypoint``, ``waypoint + 1``).
        text: one line for the user, units included.
    """

    kind: LimitKind
    waypoint: int
    text: str

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "waypoint": int(self.waypoint), "text": self.text}


@dataclass(frozen=True)
class Certificate:
    """Objective, lower bound (both in the metric's unit), gap in percent of the bound, the
    statement printed, and the limits (empty when optimal)."""

    objective_kind: str
    objective: float
    lower_bound: float
    gap_percent: float
    optimal: bool
    statement: str
    limits: tuple[Limit, ...] = field(default_factory=tuple)

    def to_dict(self) -> dict[str, Any]:
        return {"objective_kind": self.objective_kind, "objective": self.objective, "lower_bound": self.lower_bound,
                "gap_percent": self.gap_percent, "optimal": self.optimal, "statement": self.statement,
                "limits": [x.to_dict() for x in self.limits]}


def _gap(objective: float, bound: float) -> float:
    if objective == bound:
        return 0.0
    return float(abs(objective - bound) / max(abs(bound), 1e-300) * 100.0)


def _ranges(ix: list[int]) -> str:
    """"0-3, 7" from [0, 1, 2, 3, 7]."""
    out, start = [], ix[0]
    for a, b in zip(ix, ix[1:] + [None]):
        if b != a + 1:
            out.append(f"{start}" if start == a else f"{start}-{a}")
            start = b
    return ", ".join(out)


def certify(tp, Q: Array, cost: Array, cont: NDArray[np.bool_], best_cost: Array, best_q: Array,
            objective: float, lower_bound: float, free_objective: float | None = None) -> Certificate:
    """The certificate of a path (module docstring).

    Args:
        tp: the :class:`~stiffopt.path.problem.Toolpath`.
        Q: (W, n) rad; cost: (W,) its costs; cont: (W - 1,) continuous joins.
        best_cost: (W,) every waypoint's own optimum cost; best_q: (W, n) its configuration.
        objective, lower_bound: in the metric's unit.
        free_objective: the graph's objective (metric unit) when reconfigurations are free, or
            None when not computed (the path has no reconfiguration).
    """
    kind = tp.objective
    gap = _gap(objective, lower_bound)
    if gap <= OPTIMAL_GAP:
        return Certificate(kind, objective, lower_bound, gap, True, "optimal: equals the per-waypoint lower bound"
                           + (f" (gap {gap:.2g} %, the solvers' tolerance)" if gap > 0 else ""))
    W = Q.shape[0]
    s = tp.max_joint_step
    names = tp.robot.joint_names
    excess = cost - best_cost
    if kind == "max":
        t = float(np.max(cost))
        crit = np.flatnonzero(cost >= t - 1e-7 * max(abs(t), 1.0))
    else:
        crit = np.argsort(-excess, kind="stable")[:3]
    crit = [int(b) for b in crit if excess[b] > 1e-9 * max(abs(best_cost[b]), 1.0)]
    steps = np.abs(np.diff(Q, axis=0))
    active_step = cont & (np.max(steps, axis=1) >= s * (1 - 1e-4))
    lo, hi = tp.bounds
    slack = np.minimum(Q - lo, hi - Q)
    sig = tp.sigma_min(np.arange(W), Q)
    clear = tp.checker.clearance(Q) if tp.checker is not None else np.full(W, np.inf)
    limits: dict[tuple, Limit] = {}

    def add(k: str, i: int, text: str) -> None:
        limits.setdefault((k, i), Limit(k, i, text))

    for b in crit:
        a, z = b, b  # the stretch joined to b by active step limits
        while a > 0 and active_step[a - 1]:
            a -= 1
        while z < W - 1 and active_step[z]:
            z += 1
        found = False
        for i in range(a, z):
            j = int(np.argmax(steps[i]))
            add("step_limit", i, f"the step limit between waypoints {i} and {i + 1} (joint {names[j]} moves "
                                 f"{steps[i, j]:.4g} rad, max_joint_step {s:g} rad)")
            found = True
        for j in range(Q.shape[1]):
            at = [i for i in range(a, z + 1) if slack[i, j] < 1e-4]
            if at:
                where = f"waypoint {at[0]}" if len(at) == 1 else f"waypoints {_ranges(at)}"
                add("joint_limit_margin", at[0], f"joint {names[j]} at its limit margin at {where} "
                                                 f"({Q[at[0], j]:.4g} rad; limit_margin {tp.options.limit_margin:g} rad)")
                found = True
        for i in range(a, z + 1):
            if sig[i] <= tp.options.singularity_margin * (1 + 1e-3) + 1e-9:
                add("singularity_margin", i, f"the singularity margin at waypoint {i} (smallest singular value "
                                             f"{sig[i]:.4g} of the task Jacobian)")
                found = True
            if clear[i] <= tp.options.clearance + 1e-3:
                add("clearance", i, f"the clearance at waypoint {i} ({clear[i] * 1e3:.3g} mm, required "
                                    f"{tp.options.clearance * 1e3:.3g} mm)")
                found = True
        for i in (a - 1, z):
            if 0 <= i < W - 1 and not cont[i]:
                add("reconfiguration", i, f"the reconfiguration between waypoints {i} and {i + 1}")
                found = True
        if not found:
            lb_, lq = branch_label(tp.robot, Q[b]), branch_label(tp.robot, best_q[b])
            if lb_ != lq:
                add("branch", b, f"waypoint {b} is on IK branch {lb_} ({', '.join(branch_names(tp.robot))}); its "
                                 f"optimum is on branch {lq}, which no continuous path through the samples reaches")
            else:
                add("local_optimum", b, f"no constraint is active at waypoint {b}: a local optimum of the "
                                        "refinement (more samples or search.starts may find a better one)")
    if free_objective is not None and _gap(objective, free_objective) > 1.0 and free_objective < objective:
        add("reconfiguration", -1, f"the rule 'fewest reconfigurations first': with more reconfigurations the "
                                   f"graph reaches {free_objective:.4g} (set path.reconfiguration_cost to trade them)")
    lim = tuple(limits.values())
    head = ("within 1 % of the per-waypoint lower bound" if gap <= 1.0 else "above the per-waypoint lower bound")
    why = "; ".join(x.text for x in lim[:6]) + (f"; and {len(lim) - 6} more" if len(lim) > 6 else "")
    return Certificate(kind, objective, lower_bound, gap, False,
                       f"gap {gap:.3g} % {head}" + (f"; limited by {why}" if why else ""), lim)
