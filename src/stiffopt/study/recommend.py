"""The recommended placement: the ranking rule an engineer can act on, and why it chose.

Rules, in order (:func:`rank`):

1. **Robustly within first.** Placements whose misplacement test (:mod:`stiffopt.study.robust`:
   the nominal pose and every sampled misplacement within ``placement_tolerance``, each with every
   hole re-optimised) stays within the requirement (``m <= 1``) rank before all others; a placement
   out of tolerance is never recommended while a robustly-within one exists among those tested
   (the test goes on to further placements while none is found, up to ``robust.max_candidates``).
2. **Robust value.** Then the worst aggregated value over the nominal pose and the samples
   (compared to 3 significant digits).
3. **Margins.** Then the larger smallest margin of the holes' optima, as a multiple of the margin
   the search keeps (``search.limit_margin``, ``singularity_margin``, ``clearance``: the margins are
   the search's constraints, so every optimum keeps them; this rule only breaks ties).
4. **Nominal value**, then the placement id.

Placements not tested (beyond the leading ones) rank after the tested ones, by nominal value.
The grid neighbourhood (the worst value over the adjacent grid placements, 1 grid step away: a
vice bolted into the next hole) is kept as a cheap screen (``screen_value``), not as a rule.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..verdict import verdict
from .placement_refine import refine_placements
from .robust import (  # noqa: F401  (required_margins re-exported)
    MARGIN_FIELDS,
    PoseEvaluator,
    RobustRecord,
    RobustSettings,
    _min_margins,
    required_margins,
    robust_records,
)

__all__ = ["Recommendation", "RecommendationSet", "rank", "recommend", "required_margins",
           "grid_screen", "RELAXED_MARGINS"]

#: the margins the "without margins" side of the trade-off uses: SearchOptions' own defaults
#: (a hair from the joint limits, a numerical singularity guard, contact allowed)
RELAXED_MARGINS = {"joint_limit": 0.02, "singularity": 0.01, "clearance": 0.0}


@dataclass(frozen=True)
class Recommendation:
    """A placement as ranked (see the module docstring).

    Attributes:
        summary: its :class:`~stiffopt.study.results.PlacementSummary` (``value`` = nominal value
            from the study).
        robust: its misplacement test, or None when not tested.
        within: the nominal value meets the requirement (None: no requirement).
        margins: the smallest margins over the holes' nominal optima (``joint_limit`` rad,
            ``singularity``, ``clearance`` m; None = unbounded).
        required_margins: the margins the search keeps (same names and units).
        screen_value: the grid screen: worst value over the reachable grid neighbours (same source
            and orientation, one grid step on every axis) and itself.
        screen_unreachable: grid neighbours with an unreachable hole.
        better: ``"lower"`` or ``"higher"``.
    """

    summary: object
    robust: RobustRecord | None
    within: bool | None
    margins: dict
    required_margins: dict
    screen_value: float = float("nan")
    screen_unreachable: int = 0
    better: str = "lower"

    @property
    def tested(self) -> bool:
        return self.robust is not None

    @property
    def robust_value(self) -> float:
        """The worst value over the misplacement test (NaN when not tested)."""
        return self.robust.robust_value if self.robust is not None else float("nan")

    @property
    def robust_within(self) -> bool | None:
        return self.robust.within if self.robust is not None else None

    @property
    def value(self) -> float:
        """The nominal value (re-optimised under ``--margin`` when the margins were changed)."""
        return self.robust.nominal if self.robust is not None else float(self.summary.value)

    @property
    def margin_score(self) -> float:
        """The smallest margin as a multiple of the required one (inf when none is required)."""
        out = np.inf
        for k, need in self.required_margins.items():
            have = self.margins.get(k)
            if need and need > 0 and have is not None:
                out = min(out, float(have) / float(need))
        return float(out)

    def key(self) -> tuple:
        sign = 1.0 if self.better == "lower" else -1.0
        if self.robust is None:
            return (1, 0 if self.within is not False else 1, sign * self.value, self.summary.placement)
        return (0, 0 if self.robust.within is not False else 1, sign * _sig(self.robust.robust_value),
                -self.margin_score, sign * self.value, self.summary.placement)


@dataclass
class RecommendationSet:
    """Everything the recommendation rests on.

    Attributes:
        ranked: every fully reachable placement, best first.
        settings: the :class:`~stiffopt.study.robust.RobustSettings` used.
        note: where the misplacement test stopped ("" when it found a robustly-within placement or
            tested all).
        tradeoff: the recommended placement's best value with and without the margins (None
            until computed).
        refined: the continuous placement refinement (None when off or not computed).
        computed: re-optimisations run now (0 when everything came from the store).
        missing: placements whose test could not be completed from the store (read-only).
    """

    ranked: list[Recommendation]
    settings: RobustSettings
    note: str = ""
    tradeoff: dict | None = None
    refined: dict | None = None
    computed: int = 0
    missing: list[int] = field(default_factory=list)

    @property
    def best(self) -> Recommendation | None:
        return self.ranked[0] if self.ranked else None


def _sig(v: float, digits: int = 3) -> float:
    return float(f"{v:.{digits}g}") if np.isfinite(v) else float(v)


def grid_screen(res, summaries) -> dict[int, tuple[float, int]]:
    """Per placement: (worst value over itself and its reachable grid neighbours one grid step
    away in the same source and orientation, count of unreachable neighbours)."""
    better = res.metrics[res.primary].better
    xyz = np.array([s.xyz for s in summaries], float).reshape(-1, 3)
    step = np.zeros(3)
    for a in range(3):
        d = np.diff(np.unique(np.round(xyz[:, a], 9))) if len(xyz) else np.array([])
        step[a] = float(d.min()) if d.size else 0.0
    out = {}
    for p in summaries:
        nb = [q for q in summaries if q.placement != p.placement and q.source == p.source
              and q.orientation == p.orientation and np.all(np.abs(q.xyz - p.xyz) <= step + 1e-9)]
        vals = [p.value] + [q.value for q in nb if q.fully_reachable and np.isfinite(q.value)]
        vals = [v for v in vals if np.isfinite(v)]
        worst = (max(vals) if better == "lower" else min(vals)) if vals else float("nan")
        out[p.placement] = (float(worst), sum(1 for q in nb if not (q.fully_reachable and np.isfinite(q.value))))
    return out


def rank(res, records: dict[int, RobustRecord], settings: RobustSettings) -> list[Recommendation]:
    """Every fully reachable placement ranked by the rules of the module docstring."""
    level = float(res.config.get("required_probability", 0.95))
    need = required_margins(res.config, settings.margins)
    summ = res.placement_summaries()
    screen = grid_screen(res, summ)
    m = res.metrics[res.primary]
    out = []
    for p in summ:
        if not (p.fully_reachable and np.isfinite(p.value)):
            continue
        r = records.get(p.placement)
        if r is not None:
            margins = r.margins
            v = verdict(res.primary, r.nominal, level) if np.isfinite(r.nominal) else None
        else:
            margins = {}
            for t in np.flatnonzero(res.placement == p.placement):
                for k, x in (res._margins_of(res.primary, t) or {}).items():
                    if x is not None:
                        margins[k] = min(margins.get(k, np.inf), float(x))
            v = verdict(res.primary, p.value, level)
        sv, su = screen.get(p.placement, (float("nan"), 0))
        out.append(Recommendation(p, r, None if v is None else v.within, margins, need, sv, su, m.better))
    out.sort(key=lambda x: x.key())
    return out


def leading_order(res) -> list[int]:
    """Fully reachable placements, best stored nominal value first (the order the test goes)."""
    m = res.metrics[res.primary]
    sign = 1.0 if m.better == "lower" else -1.0
    summ = [s for s in res.placement_summaries() if s.fully_reachable and np.isfinite(s.value)]
    summ.sort(key=lambda s: (sign * s.value, s.placement))
    return [s.placement for s in summ]


class StoreCache:
    """The ``robust`` rows as a cache: of an open store (read and write) or of rows read
    (read-only: ``put`` keeps them in memory)."""

    def __init__(self, store=None, rows: dict | None = None) -> None:
        self.store = store
        self.rows = dict(rows or {})

    def get(self, keys):
        if self.store is not None:
            return self.store.robust_rows(keys)
        return {k: self.rows[k] for k in keys if k in self.rows}

    def put(self, rows: dict) -> None:
        if self.store is not None:
            self.store.write_robust(rows)
        else:
            self.rows.update(rows)


def recommend(res, *, settings: RobustSettings | None = None, cache=None, run=None,
              tradeoff: bool = False, refine: dict | None = None) -> RecommendationSet:
    """Rank the placements (module docstring), testing the leading ones for misplacement.

    Args:
        res: the study's results.
        settings: the test's settings (default from the stored config).
        cache: the ``robust`` rows (default: those read with ``res``, read-only).
        run: ``run(jobs) -> results`` to compute missing re-optimisations (None: read only;
            placements with missing samples are then untested).
        tradeoff: also re-optimise the recommended placement's holes without the margins.
        refine: the ``refine_placement`` settings (dict) to run the continuous refinement
            (None: read a stored refinement of these settings if there is one, else none).
    """
    settings = settings or RobustSettings.from_config(res.config)
    cache = cache if cache is not None else StoreCache(rows=getattr(res, "robust_rows", {}))
    ev = PoseEvaluator(res, settings, cache, run)
    order = leading_order(res)
    records, note = robust_records(ev, order)
    ranked = rank(res, records, settings)
    out = RecommendationSet(ranked, settings, note)
    best = out.best
    if best is not None and best.robust is not None:
        out.tradeoff = margin_tradeoff(ev, best, compute=tradeoff)
        out.refined = refine_placements(ev, ranked, refine if refine is not None else
                                        (res.config.get("refine_placement") or {}), compute=run is not None)
    out.computed = ev.computed
    return out


def margin_tradeoff(ev: PoseEvaluator, best: Recommendation, compute: bool) -> dict | None:
    """The recommended placement's value with the margins (the study's optima) and without them
    (:data:`RELAXED_MARGINS`, the holes re-optimised from the same warm starts with the study's
    full search); None when not computed and not stored."""
    p = best.summary.placement
    search = dict(ev.full_search)
    search.update({MARGIN_FIELDS[k]: float(v) for k, v in RELAXED_MARGINS.items()})
    keyed = ev.jobs_at(p, ev.frames[p], search=search)
    run = ev.run
    if not compute:
        ev.run = None
    try:
        got = ev.resolve(keyed)
    finally:
        ev.run = run
    holes = [got[k] for k, _ in keyed]
    if any(h is None for h in holes):
        return None
    without = ev.aggregate_of(holes)
    return {"with_margins": {"value": best.value, "margins": best.margins,
                             "required": best.required_margins},
            "without_margins": {"value": without if np.isfinite(without) else None,
                                "margins": _min_margins(holes), "required": dict(RELAXED_MARGINS),
                                "per_hole": [h.value for h in holes]}}
