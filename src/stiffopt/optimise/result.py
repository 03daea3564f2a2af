"""Results of the configuration search."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["Solution", "StrokeResult", "OptimiseResult"]

Array = NDArray[np.float64]


@dataclass
class StrokeResult:
    """A feed stroke followed from one start solution.

    Attributes:
        feasible: every waypoint solved with joint steps below the limit, within the margins.
        offsets: (w,) axial offsets of the waypoints, m.
        q: (w, n) joint configurations, rad (NaN from the first failed waypoint on).
        metric: (w,) metric values (NaN where not solved).
        value: the stroke metric (worst or mean over the waypoints; NaN if infeasible).
        reason: why the stroke failed ("" when feasible).
    """

    feasible: bool
    offsets: Array
    q: Array
    metric: Array
    value: float
    reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"feasible": self.feasible, "value": self.value, "reason": self.reason,
                "offsets": self.offsets.tolist(), "metric": self.metric.tolist(),
                "q": self.q.tolist()}


@dataclass
class Solution:
    """One joint configuration solving the task.

    Attributes:
        q: (n,) rad, URDF joint order.
        metric: metric value (the metric's own sign and units).
        cost: value minimised (``metric.cost``; lower is better).
        margins: ``joint_limit`` (rad, smallest distance to a limit), ``singularity`` (smallest
            singular value of the task Jacobian, mixed m/rad units), ``clearance`` (m, smallest
            distance between checked collision pairs; ``inf`` without a checker).
        rotation: angle of the TCP about the task axis relative to the target x axis, rad.
        axial_offset: TCP offset along the task axis, m.
        branch: signs of the robot's branch joints (for 7-DOF SRS arms: shoulder q2, elbow q4,
            wrist q6), e.g. ``"+-+"``.
        stroke: the stroke evaluated from this start (if the task has one).
    """

    q: Array
    metric: float
    cost: float
    margins: dict[str, float]
    rotation: float = 0.0
    axial_offset: float = 0.0
    branch: str = ""
    stroke: StrokeResult | None = None

    @property
    def ranking_cost(self) -> float:
        """Cost used for ranking: the stroke's (worst/mean) cost when a stroke was evaluated."""
        if self.stroke is not None:
            return self._stroke_cost
        return self.cost

    _stroke_cost: float = field(default=np.nan, repr=False)

    def to_dict(self) -> dict[str, Any]:
        d = {"q": np.asarray(self.q).tolist(), "metric": float(self.metric), "cost": float(self.cost),
             "margins": {k: float(v) for k, v in self.margins.items()},
             "rotation": float(self.rotation), "axial_offset": float(self.axial_offset),
             "branch": self.branch}
        if self.stroke is not None:
            d["stroke"] = self.stroke.to_dict()
        return d


@dataclass
class OptimiseResult:
    """Outcome of :func:`stiffopt.optimise.optimise` for one task.

    Attributes:
        reachable: at least one feasible configuration was found.
        best: lowest-cost feasible solution (after local refinement) or None.
        worst: highest-cost feasible configuration found (sampled, not refined) or None.
        solutions: distinct feasible solutions, ranked best first.
        evaluated: number of configurations whose metric was evaluated.
        reason: for unreachable tasks, why (``"no IK solution"``, ``"joint limit margin"``,
            ``"singularity margin"``, ``"collision"``, ``"stroke"``); "" otherwise.
        metric_name: the metric's name.
        stats: counters (IK seeds, converged, refined, collision checks, seconds).
        compliance_basis: the robot's ``compliance_basis``; anything but ``"given"`` means the
            metric values rank configurations relative to each other only.
        unchecked_links: links left out of the collision checks (their meshes were not found).
        branch_joints: names of the joints whose signs make up ``Solution.branch``.
        collision_pair: for ``reason == "collision"``: the closest checked pair at the first IK
            solution within the margins ``(name_a, name_b, distance m)`` (negative: penetrating),
            or None.
        ignored_pairs: (link, obstacle, distance m) pairs left out because they are in contact in
            every configuration (an obstacle the robot stands in, e.g. a floor through the first
            link).
    """

    reachable: bool
    best: Solution | None = None
    worst: Solution | None = None
    solutions: list[Solution] = field(default_factory=list)
    evaluated: int = 0
    reason: str = ""
    metric_name: str = ""
    stats: dict[str, float] = field(default_factory=dict)
    compliance_basis: str = "given"
    unchecked_links: list[str] = field(default_factory=list)
    branch_joints: list[str] = field(default_factory=list)
    collision_pair: tuple | None = None
    ignored_pairs: list = field(default_factory=list)

    @property
    def relative_only(self) -> bool:
        """True when the compliances were assumed: "relative ranking only"."""
        return self.compliance_basis != "given"

    @property
    def ratio(self) -> float:
        """``worst.metric / best.metric`` (how much the configuration matters); NaN if undefined."""
        if self.best is None or self.worst is None or self.best.metric == 0:
            return float("nan")
        return float(self.worst.metric / self.best.metric)

    def to_dict(self) -> dict[str, Any]:
        return {
            "reachable": self.reachable,
            "reason": self.reason,
            "metric_name": self.metric_name,
            "best": self.best.to_dict() if self.best else None,
            "worst": self.worst.to_dict() if self.worst else None,
            "solutions": [s.to_dict() for s in self.solutions],
            "evaluated": int(self.evaluated),
            "stats": dict(self.stats),
            "compliance_basis": self.compliance_basis,
            "relative_ranking_only": self.relative_only,
            "unchecked_links": list(self.unchecked_links),
            "branch_joints": list(self.branch_joints),
            "collision_pair": None if self.collision_pair is None else list(self.collision_pair),
            "ignored_pairs": [list(p) for p in self.ignored_pairs],
        }
