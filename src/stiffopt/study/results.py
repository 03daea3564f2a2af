"""Reading a finished (or partial) study: :func:`load_results` -> :class:`StudyResults`.

This is what the viewer, the reports, the CSV export and the tests read. It opens the store
read-only and does not take the run lock, so it can be used while a study is running.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .. import metrics as _metrics
from ..config import RobotSpec, StiffnessSpec
from ..errors import StiffoptError
from ..geometry import pose_from_xyz_rpy
from ..metrics.uncertainty import ComplianceUncertainty
from .recommend import recommend
from .record import MetricOutcome, TargetResult
from .robust import RobustSettings
from .store import STORE_NAME, StoreMeta, read_rows

__all__ = ["StudyResults", "MetricResults", "PlacementSummary", "load_results", "cell_boxes"]

@dataclass(frozen=True)
class MetricResults:
    """One metric over all targets (T targets, n joints); NaN where not reached or not computed.

    Attributes:
        name: metric name.
        better: ``"lower"`` or ``"higher"`` (from the metric plugin; ``"lower"`` if unknown).
        reached: (T,) bool.
        best, worst: (T,) best and worst metric value found per target.
        q_best, q_worst: (T, n) the corresponding configurations, rad.
        evaluated: (T,) configurations evaluated.
    """

    name: str
    better: str
    reached: np.ndarray
    best: np.ndarray
    worst: np.ndarray
    q_best: np.ndarray
    q_worst: np.ndarray
    evaluated: np.ndarray

    def cost(self, values: np.ndarray) -> np.ndarray:
        """Values turned into lower-is-better."""
        return values if self.better == "lower" else -values


@dataclass(frozen=True)
class PlacementSummary:
    """A placement (vice position x orientation) with its holes' results aggregated.

    Attributes:
        placement, source, position, orientation: indices; orientation_name: its name.
        xyz: (3,) position drawn in the top views, m (base frame).
        n_targets, n_reached: holes (targets) and how many are reachable.
        value: aggregate of the holes' best metric (worst hole by default); NaN unless all reached.
        distance: horizontal distance of the position from the base origin, m.
    """

    placement: int
    source: int
    position: int
    orientation: int
    orientation_name: str
    xyz: np.ndarray
    n_targets: int
    n_reached: int
    value: float

    @property
    def fully_reachable(self) -> bool:
        return self.n_reached == self.n_targets and self.n_targets > 0

    @property
    def distance(self) -> float:
        return float(np.hypot(self.xyz[0], self.xyz[1]))


@dataclass(frozen=True)
class StudyResults:
    """A study's targets and results (T targets).

    Attributes:
        out_dir: the results folder.
        meta: the store metadata (config, hash, versions, start time).
        config: the normalised study config (dict).
        metric_names: metrics, primary first.
        joint_names: the robot's joint names (URDF order).
        T_base_target: (T, 4, 4) target TCP poses, base frame.
        source, position, orientation, hole, placement: (T,) int indices.
        done: (T,) bool, a result is stored.
        reached: (T,) bool, the primary metric's target is reachable.
        best_metric, worst_metric: (T,) primary metric, NaN where not reached.
        metrics: per metric name, a :class:`MetricResults`.
        margins: (T,) list of the primary best solution's margins dict (or None).
        placements: list of dicts (placement, source, position, orientation, orientation_name,
            xyz (3,), T_base_frame (4, 4)).
        seeding: rows ``(target, metric, before, after)`` of the neighbour-seeding pass.
        reason: (T,) why each target is unreachable (``""`` where reached or not computed).
    """

    out_dir: Path
    meta: StoreMeta
    config: dict[str, Any]
    metric_names: list[str]
    joint_names: list[str]
    T_base_target: np.ndarray
    source: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    hole: np.ndarray
    placement: np.ndarray
    done: np.ndarray
    reached: np.ndarray
    best_metric: np.ndarray
    worst_metric: np.ndarray
    metrics: dict[str, MetricResults]
    margins: list
    placements: list[dict[str, Any]]
    seeding: list[tuple[int, str, float | None, float | None]] = field(default_factory=list)
    reason: list[str] = field(default_factory=list)
    metric_margins: dict[str, list] = field(default_factory=dict)
    #: at the primary metric's best configuration, when the robot's compliances have a covariance:
    #: name (``ComplianceUncertainty.FIELDS``) -> (T,) values, NaN where none; None for no covariance
    compliance_uncertainty: dict[str, np.ndarray] | None = None
    robust_rows: dict[str, dict] = field(default_factory=dict)  # the store's robust table (cache)

    def reason_counts(self) -> dict[str, int]:
        """Unreachable computed targets per reason, most frequent first."""
        counts: dict[str, int] = {}
        for t in np.flatnonzero(self.done & ~self.reached):
            r = (self.reason[t] if t < len(self.reason) else "") or "unreachable (no reason stored)"
            counts[r] = counts.get(r, 0) + 1
        return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))

    def build_robot(self):
        """The study's robot with its tool (from the stored config; relative URDF paths resolved
        against the study file's folder recorded in the store)."""
        return RobotSpec.model_validate(self.config.get("robot", {})).build(self.meta.extra.get("base_dir"))

    @property
    def unchecked_links(self) -> list[str]:
        """Links of the robot that had no collision geometry (meshes not found): not checked."""
        return list(self.meta.extra.get("unchecked_links") or [])

    @property
    def stiffness_model(self) -> dict:
        """The study's stiffness model as outputs record it (``StiffnessModel.describe()``:
        model name, parameters given, parameters hash), from the stored config."""
        return StiffnessSpec.model_validate((self.config.get("robot") or {}).get("stiffness", "vjm")).build().describe()

    @property
    def compliance_note(self) -> str:
        """``"relative ranking only (joint compliances assumed: c rad/(N m))"`` when the config
        assumes the compliances (``joint_compliance: {assume: c}``), else ""."""
        jc = (self.config.get("robot") or {}).get("joint_compliance")
        if isinstance(jc, dict) and "assume" in jc:
            return f"relative ranking only (joint compliances assumed: {jc['assume']:g} rad/(N m))"
        return ""

    @property
    def n_targets(self) -> int:
        return int(self.T_base_target.shape[0])

    @property
    def primary(self) -> str:
        return self.metric_names[0]

    @property
    def complete(self) -> bool:
        return bool(self.done.all())

    @property
    def reach_fraction(self) -> float:
        return float(self.reached[self.done].mean()) if self.done.any() else 0.0

    def placement_summaries(self, metric: str | None = None, aggregate: str | None = None,
                            which: Literal["best", "worst"] = "best") -> list[PlacementSummary]:
        """Per placement: holes reached and the aggregated metric (``worst`` hole or ``mean``) of
        each hole's ``best`` (default) or ``worst`` configuration."""
        m = self.metrics[metric or self.primary]
        source_values = m.best if which == "best" else m.worst
        agg = aggregate or self.config.get("aggregate", "worst")
        out = []
        for p in self.placements:
            idx = np.flatnonzero(self.placement == p["placement"])
            reached = m.reached[idx] & self.done[idx]
            value = np.nan
            if len(idx) and reached.all():
                vals = source_values[idx]
                if agg == "mean":
                    value = float(np.mean(vals))
                else:  # the worst hole decides
                    value = float(np.max(vals) if m.better == "lower" else np.min(vals))
            out.append(PlacementSummary(p["placement"], p["source"], p["position"], p["orientation"],
                                        p["orientation_name"], np.asarray(p["xyz"]), len(idx),
                                        int(reached.sum()), value))
        return out

    def recommended_placement(self) -> PlacementSummary | None:
        """The recommendation's placement (first of :meth:`recommend`; None if no placement is
        fully reachable)."""
        ranked = self.recommend()
        return ranked[0].summary if ranked else None

    def recommendation_set(self, margins: dict | None = None):
        """The recommendation as the store holds it (:func:`stiffopt.study.recommend.recommend`,
        read-only: placements whose misplacement samples are not stored count as untested)."""
        key = (tuple(sorted((margins or {}).items())),)
        cache = self.__dict__.setdefault("_recommendation", {})
        if key not in cache:
            cache[key] = recommend(self, settings=RobustSettings.from_config(self.config, margins))
        return cache[key]

    def recommend(self, margins: dict | None = None) -> list:
        """Fully reachable placements ranked (:mod:`stiffopt.study.recommend`: robustly within
        tolerance first, then the robust value, then the margins), best first: a list of
        :class:`~stiffopt.study.recommend.Recommendation`."""
        return self.recommendation_set(margins).ranked

    def _margins_of(self, metric: str, t: int) -> dict | None:
        if metric == self.primary:
            return self.margins[t]
        return (self.metric_margins or {}).get(metric, [None] * self.n_targets)[t]


def cell_boxes(res: StudyResults, placement: int | None = None) -> list[tuple[str, list, np.ndarray]]:
    """The cell's box obstacles ``(name, size (3,) m, T_base_box (4, 4))``: the study's obstacles
    and, for ``placement``, its source's workpiece obstacles moved with the vice (base frame)."""
    out = []
    for o in res.config.get("obstacles", []) or []:
        if o.get("type") == "box":
            out.append((o.get("name") or "box", o["size"], pose_from_xyz_rpy(o.get("xyz", (0, 0, 0)),
                                                                             o.get("rpy", (0, 0, 0)))))
    if placement is not None:
        pl = next((p for p in res.placements if p["placement"] == placement), None)
        srcs = res.config.get("targets", [])
        if pl is not None and pl["source"] < len(srcs):
            for o in srcs[pl["source"]].get("obstacles", []) or []:
                if o.get("type") == "box":
                    T = pl["T_base_frame"] @ pose_from_xyz_rpy(o.get("xyz", (0, 0, 0)), o.get("rpy", (0, 0, 0)))
                    out.append((o.get("name") or "box", o["size"], T))
    return out


def _better(name: str) -> str:
    try:
        return str(getattr(_metrics.get_metric(name), "better", "lower"))
    except StiffoptError:  # metric plugin missing: reports still work, lower-is-better assumed
        return "lower"


def load_results(out_dir: str | Path) -> StudyResults:
    """Load the results folder ``out_dir`` (or a ``results.sqlite`` path) read-only.

    Raises:
        StoreError: no store, or a corrupt/foreign/other-version one.
    """
    out = Path(out_dir)
    path = out if out.is_file() else out / STORE_NAME
    rows = read_rows(path)  # every row checked (digests, JSON, ranges): a damaged store is one line
    meta = rows.meta
    trows = rows.targets
    prows = rows.placements
    srows = rows.seeding
    config = {**meta.config, **(meta.extra.get("recommend") or {})}
    names = list(meta.extra.get("metrics") or [m["name"] for m in config.get("metrics", [])])
    joint_names = list(meta.extra.get("joint_names") or [])
    T = len(trows)
    cols = np.asarray([r[:6] for r in trows], dtype=np.int64).reshape(T, 6)
    poses = np.asarray([r[6] for r in trows], dtype=float).reshape(T, 4, 4)
    data = rows.results
    n = len(joint_names) or _guess_n(data)
    if not joint_names:
        joint_names = [f"q{i + 1}" for i in range(n)]
    done = np.zeros(T, bool)
    done[list(data)] = True
    metrics = {}
    for name in names:
        arr = {k: np.full(T, np.nan) for k in ("best", "worst", "evaluated")}
        reached = np.zeros(T, bool)
        qb, qw = np.full((T, n), np.nan), np.full((T, n), np.nan)
        for t, d in data.items():
            m = d.metric(name)
            if m is None:
                continue
            reached[t] = m.reached
            for k, v in (("best", m.best), ("worst", m.worst), ("evaluated", m.evaluated)):
                if v is not None:
                    arr[k][t] = float(v)
            if m.q_best is not None:
                qb[t] = m.q_best
            if m.q_worst is not None:
                qw[t] = m.q_worst
        metrics[name] = MetricResults(name, _better(name), reached, arr["best"], arr["worst"], qb, qw,
                                      arr["evaluated"])
    prim = metrics[names[0]]
    metric_margins = {name: [_margins(data[t].metric(name)) if t in data else None for t in range(T)]
                      for name in names}
    margins = metric_margins[names[0]]
    reason = []
    for t in range(T):
        d = data.get(t)
        if d is None or d.reached:
            reason.append("")
        else:
            p = d.metric(names[0])
            reason.append(d.reason or (p.reason if p is not None else "") or "unreachable (no reason stored)")
    placements = [{"placement": int(r[0]), "source": int(r[1]), "position": int(r[2]),
                   "orientation": int(r[3]), "orientation_name": r[4],
                   "xyz": np.array([r[5], r[6], r[7]]),
                   "T_base_frame": np.asarray(r[8]).reshape(4, 4)} for r in prows]
    return StudyResults(out_dir=out if out.is_dir() else out.parent, meta=meta, config=config,
                        metric_names=names, joint_names=joint_names, T_base_target=poses,
                        source=cols[:, 1], position=cols[:, 2], orientation=cols[:, 3], hole=cols[:, 4],
                        placement=cols[:, 5], done=done, reached=prim.reached & done,
                        best_metric=prim.best, worst_metric=prim.worst, metrics=metrics,
                        margins=margins, placements=placements,
                        seeding=[(int(a), str(b), c, d) for a, b, c, d in srows], reason=reason,
                        metric_margins=metric_margins,
                        compliance_uncertainty=_compliance_uncertainty(data, names[0], T),
                        robust_rows=rows.robust)


def _margins(m: MetricOutcome | None) -> dict | None:
    return None if m is None or m.margins is None else dict(m.margins)


def _compliance_uncertainty(data: dict[int, TargetResult], primary: str, T: int) -> dict[str, np.ndarray] | None:
    """The primary best's optional ``compliance_uncertainty`` values as (T,) arrays (None if no target has one)."""
    entries = {t: getattr(d.metric(primary), "compliance_uncertainty", None) for t, d in data.items()}
    if not any(entries.values()):
        return None
    out = {f: np.full(T, np.nan) for f in ComplianceUncertainty.FIELDS}
    for t, u in entries.items():
        for f in ComplianceUncertainty.FIELDS:
            if u and u.get(f) is not None:
                out[f][t] = float(u[f])
    return out


def _guess_n(data: dict[int, TargetResult]) -> int:
    for d in data.values():
        for m in d.metrics.values():
            if m.q_best is not None:
                return len(m.q_best)
    return 0
