"""Reading a finished (or partial) study: :func:`load_results` -> :class:`StudyResults`.

This is what the viewer, the reports, the CSV export and the tests read. It opens the store
read-only and does not take the run lock, so it can be used while a study is running.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..errors import StiffoptError

from .store import STORE_NAME, StoreMeta, read_rows

__all__ = ["StudyResults", "MetricResults", "PlacementSummary", "Recommendation", "load_results"]

#: default margins a recommended placement's best configurations must keep (see
#: :meth:`StudyResults.recommend`): 10 deg from every joint limit, task-Jacobian smallest
#: singular value 0.02, 5 mm clearance
DEFAULT_MARGINS = {"joint_limit": 0.17453292519943295, "singularity": 0.02, "clearance": 0.005}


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
class Recommendation:
    """A placement ranked for robustness (see :meth:`StudyResults.recommend`).

    Attributes:
        summary: the placement's :class:`PlacementSummary` (``value`` = nominal value).
        robust_value: the worst aggregated value over the placement and its reachable neighbours
            (same source and orientation, within ``tolerance`` on every axis), in the metric's unit.
        neighbours: placement indices of the neighbours (this one excluded).
        unreachable_neighbours: neighbours with an unreachable hole (a workpiece placed there
            could not be drilled).
        missing_neighbours: grid positions within the tolerance that the study does not hold
            (outside the grid or its distance limits): unknown, so the placement ranks after
            those with a complete neighbourhood.
        margins: the smallest margins over the placement's holes' best configurations
            (``joint_limit`` rad, ``singularity`` (task-Jacobian smallest singular value),
            ``clearance`` m).
        margins_ok: every margin is at least the required one.
        tolerance: (3,) the neighbourhood half-widths used, m (base frame x, y, z).
    """

    summary: PlacementSummary
    robust_value: float
    neighbours: list[int]
    unreachable_neighbours: int
    margins: dict[str, float]
    margins_ok: bool
    tolerance: np.ndarray
    missing_neighbours: int = 0

    def key(self, better: str) -> tuple:
        sign = 1.0 if better == "lower" else -1.0
        return (self.unreachable_neighbours + self.missing_neighbours > 0, not self.margins_ok,
                sign * self.robust_value, sign * self.summary.value, self.summary.placement)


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
        from ..config import RobotSpec

        return RobotSpec.model_validate(self.config.get("robot", {})).build(self.meta.extra.get("base_dir"))

    @property
    def unchecked_links(self) -> list[str]:
        """Links of the robot that had no collision geometry (meshes not found): not checked."""
        return list(self.meta.extra.get("unchecked_links") or [])

    @property
    def stiffness_model(self) -> dict:
        """The study's stiffness model as outputs record it (``StiffnessModel.describe()``:
        model name, parameters given, parameters hash), from the stored config."""
        from ..config import StiffnessSpec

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

    def recommended_placement(self, metric: str | None = None) -> PlacementSummary | None:
        """The robust recommendation's placement (first of :meth:`recommend`; None if no placement
        is fully reachable)."""
        ranked = self.recommend(metric)
        return ranked[0].summary if ranked else None

    def placement_tolerance(self) -> np.ndarray:
        """(3,) neighbourhood half-widths, m: ``placement_tolerance`` of the config on every axis, or
        by default the grid step of each axis (the smallest spacing of the placements' distinct
        coordinates; 0 for an axis with one value)."""
        tol = self.config.get("placement_tolerance")
        if tol is not None:
            return np.full(3, float(tol))
        xyz = np.array([p["xyz"] for p in self.placements], float).reshape(-1, 3)
        out = np.zeros(3)
        for a in range(3):
            u = np.unique(np.round(xyz[:, a], 9))
            d = np.diff(u)
            out[a] = float(d.min()) if d.size else 0.0
        return out

    def recommend(self, metric: str | None = None, margins: dict | None = None) -> list[Recommendation]:
        """Fully reachable placements ranked for robustness, best first.

        A workpiece is never exactly where it was planned: each placement is judged by its worst
        aggregated value over its neighbourhood (placements of the same source and orientation
        within :meth:`placement_tolerance` on every axis, itself included). Ranking, in order:
        placements whose neighbourhood is complete (no grid position missing from the study) and
        fully reachable first; then those whose holes' best
        configurations keep the required ``margins`` (config ``recommend_margins``, default
        :data:`DEFAULT_MARGINS`); then the robust (worst-neighbour) value; then the nominal value.
        """
        name = metric or self.primary
        m = self.metrics[name]
        need = {**DEFAULT_MARGINS, **(self.config.get("recommend_margins") or {}), **(margins or {})}
        summ = self.placement_summaries(name)
        tol = self.placement_tolerance() + 1e-9
        step = self._grid_step()
        out = []
        for p in summ:
            if not (p.fully_reachable and np.isfinite(p.value)):
                continue
            nb = [q for q in summ if q.placement != p.placement and q.source == p.source
                  and q.orientation == p.orientation and np.all(np.abs(q.xyz - p.xyz) <= tol)]
            vals = [p.value] + [q.value for q in nb if q.fully_reachable and np.isfinite(q.value)]
            robust = float(max(vals) if m.better == "lower" else min(vals))
            bad = sum(1 for q in nb if not (q.fully_reachable and np.isfinite(q.value)))
            idx = np.flatnonzero(self.placement == p.placement)
            mg: dict[str, float] = {}
            for t in idx:
                for k, v in (self._margins_of(name, t) or {}).items():
                    if v is None:  # not bounded (e.g. no clearance without obstacles)
                        continue
                    mg[k] = min(mg.get(k, np.inf), float(v))
            ok = all(mg.get(k, np.inf) >= v for k, v in need.items())
            same = [q for q in summ if q.source == p.source and q.orientation == p.orientation]
            expected = self._expected_neighbours(same, tol, step)
            out.append(Recommendation(p, robust, [q.placement for q in nb], bad, mg, ok, tol - 1e-9,
                                      max(expected - len(nb), 0)))
        out.sort(key=lambda r: r.key(m.better))
        return out

    def _grid_step(self) -> np.ndarray:
        xyz = np.array([p["xyz"] for p in self.placements], float).reshape(-1, 3)
        out = np.zeros(3)
        for a in range(3):
            d = np.diff(np.unique(np.round(xyz[:, a], 9)))
            out[a] = float(d.min()) if d.size else 0.0
        return out

    @staticmethod
    def _expected_neighbours(group, tol: np.ndarray, step: np.ndarray) -> int:
        """Lattice positions within ``tol`` of a placement on the axes its group varies along
        (grid step ``step``), itself excluded: 8 for a plane grid and one grid step."""
        xyz = np.array([q.xyz for q in group], float).reshape(-1, 3)
        k = 1
        for a in range(3):
            if len(xyz) and np.ptp(xyz[:, a]) > 1e-9 and step[a] > 0:
                k *= 2 * int(np.floor(tol[a] / step[a] + 1e-6)) + 1
        return k - 1

    def _margins_of(self, metric: str, t: int) -> dict | None:
        if metric == self.primary:
            return self.margins[t]
        return (self.metric_margins or {}).get(metric, [None] * self.n_targets)[t]


def _better(name: str) -> str:
    try:
        from .. import metrics as _metrics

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
    config = meta.config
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
            m = d.get("metrics", {}).get(name)
            if not m:
                continue
            reached[t] = bool(m.get("reached"))
            for k in ("best", "worst", "evaluated"):
                if m.get(k) is not None:
                    arr[k][t] = float(m[k])
            if m.get("q_best") is not None:
                qb[t] = m["q_best"]
            if m.get("q_worst") is not None:
                qw[t] = m["q_worst"]
        metrics[name] = MetricResults(name, _better(name), reached, arr["best"], arr["worst"], qb, qw,
                                      arr["evaluated"])
    prim = metrics[names[0]]
    metric_margins = {name: [(data[t]["metrics"].get(name) or {}).get("margins") if t in data else None
                             for t in range(T)] for name in names}
    margins = metric_margins[names[0]]
    reason = []
    for t in range(T):
        d = data.get(t)
        if d is None or d.get("reached"):
            reason.append("")
        else:
            reason.append(str(d.get("reason") or (d.get("metrics", {}).get(names[0]) or {}).get("reason")
                              or "unreachable (no reason stored)"))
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
                        compliance_uncertainty=_compliance_uncertainty(data, names[0], T))


def _compliance_uncertainty(data: dict, primary: str, T: int) -> dict[str, np.ndarray] | None:
    """The primary best's optional ``compliance_uncertainty`` values as (T,) arrays (None if no target has one)."""
    from ..metrics.uncertainty import ComplianceUncertainty

    entries = {t: (d.get("metrics", {}).get(primary) or {}).get("compliance_uncertainty") for t, d in data.items()}
    if not any(entries.values()):
        return None
    out = {f: np.full(T, np.nan) for f in ComplianceUncertainty.FIELDS}
    for t, u in entries.items():
        for f in ComplianceUncertainty.FIELDS:
            if u and u.get(f) is not None:
                out[f][t] = float(u[f])
    return out


def _guess_n(data: dict) -> int:
    for d in data.values():
        for m in d.get("metrics", {}).values():
            if m.get("q_best") is not None:
                return len(m["q_best"])
    return 0
