"""Robustness to misplacement: the leading placements re-optimised under realistic fixture errors.

A vice bolted to a table is never exactly where it was planned. ``placement_tolerance`` says how
far off it may be: ``xyz`` (m) along each base axis and ``rpy_deg`` (deg) about each base axis
through the placement frame's origin (the vice frame), as +- half-widths. For a placement with
frame ``T_base_frame`` a misplacement ``d = [dx dy dz (m), droll dpitch dyaw (rad)]`` gives

    T_base_frame' = [[R_rpy(d[3:]) R_base_frame, p_base_frame + d[:3]], [0, 1]]

and every hole target moves with it (``T_base_frame' inv(T_base_frame) T_base_target``).

The misplacement test (:func:`robust_records`): ``robust.samples`` misplacements drawn once per
study (a Latin hypercube in the tolerance box, seeded from the study seed: the same samples for
every placement, common random numbers, so that placements and refined poses are compared on the
same errors); at each one every hole of the placement is re-optimised with the study's search
(its margins as constraints), warm-started from the nominal optima of the placement's holes with
``robust.starts`` random starts more and ``robust.refine`` candidates refined. The aggregated
value (worst hole) of each sample, the nominal value, their worst (the *robust value*) and the
95th percentile are kept; ``within`` is True when the nominal value and every sample are within
the requirement (``m <= 1``).

Every re-optimisation is stored in the store's ``robust`` table under the SHA-256 of its inputs
(hole pose, frame, search settings, warm starts), so a rerun, a resumed run or ``stiffopt
recommend`` computes only what it lacks; with no way to compute (reading a store), placements
whose samples are missing are reported as untested.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..config import SearchSpec
from ..errors import InputError, suggest
from ..geometry import pose_from_xyz_rpy
from ..verdict import verdict
from .evaluate import Job
from .record import MetricOutcome, TargetResult

__all__ = ["RobustSettings", "HoleOutcome", "SampleOutcome", "RobustRecord", "misplacement_samples",
           "misplaced", "PoseEvaluator", "robust_records", "MARGIN_FIELDS", "parse_margin"]

#: ``--margin`` names -> the search options they set (joint_limit rad, singularity the task
#: Jacobian's smallest singular value, clearance m)
MARGIN_FIELDS = {"joint_limit": "limit_margin", "singularity": "singularity_margin", "clearance": "clearance"}


def parse_margin(text: str) -> tuple[str, float]:
    """``NAME=VALUE`` of ``--margin``: ``joint_limit=10deg`` (or rad), ``singularity=0.02``,
    ``clearance=5mm`` (or m).

    Raises:
        InputError: an unknown name or a value that is not a non-negative number.
    """
    name, sep, value = str(text).partition("=")
    name = name.strip()
    if not sep or name not in MARGIN_FIELDS:
        raise InputError(f"--margin {str(text)[:60]!r}: give NAME=VALUE with NAME one of "
                         f"{', '.join(MARGIN_FIELDS)}" + (f" ({suggest('margin', name, list(MARGIN_FIELDS))})"
                                                           if sep and name else ""))
    v = value.strip().lower()
    scale = 1.0
    for unit, s in (("deg", np.pi / 180), ("mm", 1e-3), ("rad", 1.0), ("m", 1.0)):
        if v.endswith(unit):
            v, scale = v[: -len(unit)].strip(), s
            break
    try:
        x = float(v) * scale
    except ValueError:
        x = float("nan")
    if not np.isfinite(x) or x < 0:
        raise InputError(f"--margin {str(text)[:60]!r}: the value must be a number >= 0 "
                         f"(joint_limit in rad or deg, clearance in m or mm)")
    return name, x


@dataclass(frozen=True)
class RobustSettings:
    """What the misplacement test uses (from the study's ``placement_tolerance`` and ``robust``).

    Attributes:
        xyz: translation half-width per base axis, m.
        rpy: rotation half-width about each base axis, rad.
        samples, candidates, max_candidates, starts, refine: see ``RobustSpec``.
        margins: search margins overriding the study's (``limit_margin``, ``singularity_margin``,
            ``clearance``), ``{}`` for the study's own.
        seed: the study seed (the misplacement samples derive from it).
    """

    xyz: float = 0.005
    rpy: float = float(np.radians(1.0))
    samples: int = 16
    candidates: int = 8
    max_candidates: int = 64
    starts: int = 16
    refine: int = 2
    margins: dict = field(default_factory=dict)
    seed: int = 0

    @classmethod
    def from_config(cls, config: dict, margins: dict | None = None) -> "RobustSettings":
        tol = config.get("placement_tolerance") or {}
        if isinstance(tol, (int, float)):
            tol = {"xyz": float(tol)}
        rb = config.get("robust") or {}
        return cls(xyz=float(tol.get("xyz", 0.005)), rpy=float(np.radians(tol.get("rpy_deg", 1.0))),
                   samples=int(rb.get("samples", 16)), candidates=int(rb.get("candidates", 8)),
                   max_candidates=int(rb.get("max_candidates", 64)), starts=int(rb.get("starts", 16)),
                   refine=int(rb.get("refine", 2)),
                   margins=dict(margins if margins is not None else (config.get("margin_overrides") or {})),
                   seed=int(config.get("seed", 0)))

    def describe(self) -> dict:
        return {"xyz": self.xyz, "rpy_deg": float(np.degrees(self.rpy)), "samples": self.samples,
                "candidates": self.candidates, "max_candidates": self.max_candidates,
                "starts": self.starts, "refine": self.refine,
                "margins": {k: float(v) for k, v in self.margins.items()}}


def required_margins(config: dict, overrides: dict | None = None) -> dict:
    """The margins the search keeps: ``search.limit_margin`` (rad), ``singularity_margin``,
    ``clearance`` (m) of the config, under the names joint_limit, singularity, clearance, with
    ``overrides`` (``--margin``) applied."""
    search = {**SearchSpec().model_dump(), **(config.get("search") or {})}
    out = {k: float(search[f]) for k, f in MARGIN_FIELDS.items()}
    out.update({k: float(v) for k, v in (overrides or {}).items()})
    return out


def misplacement_samples(seed: int, n: int, xyz: float, rpy: float) -> np.ndarray:
    """``n`` misplacements (n, 6) ``[dx dy dz (m), droll dpitch dyaw (rad)]``, each component
    within +-``xyz`` / +-``rpy``: a Latin hypercube (scipy.stats.qmc, seeded from ``seed``), so
    every axis is covered evenly, the edges of the box included."""
    from scipy.stats import qmc

    rng = np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, 0x6D6973]))
    u = qmc.LatinHypercube(d=6, seed=rng).random(int(n)) * 2.0 - 1.0
    return u * np.array([xyz] * 3 + [rpy] * 3)


def misplaced(T_base_frame: np.ndarray, d: Sequence[float]) -> np.ndarray:
    """The frame moved by the misplacement ``d`` (translation along, rotation about the base axes
    through the frame's origin; see the module docstring)."""
    T = np.asarray(T_base_frame, float)
    R = pose_from_xyz_rpy(np.zeros(3), np.asarray(d[3:], float))[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R @ T[:3, :3]
    out[:3, 3] = T[:3, 3] + np.asarray(d[:3], float)
    return out


@dataclass(frozen=True)
class HoleOutcome:
    """One hole re-optimised: ``value`` of the primary metric (None if unreachable), the optimal
    configuration ``q`` (rad, URDF joint order), its ``margins`` (joint_limit rad, singularity,
    clearance m) and the ``reason`` when unreachable."""

    reached: bool
    value: float | None
    q: list | None
    margins: dict | None
    reason: str = ""

    @classmethod
    def from_result(cls, r: TargetResult | dict, metric: str) -> "HoleOutcome":
        """The outcome of ``metric`` in an evaluator's result (a record or its JSON data)."""
        r = TargetResult.coerce(r)
        m = r.metric(metric) or MetricOutcome()
        ok = m.reached and m.best is not None
        return cls(ok, float(m.best) if ok else None, list(m.q_best) if ok and m.q_best is not None else None,
                   dict(m.margins) if ok and m.margins is not None else None,
                   "" if ok else (m.reason or r.reason))

    def data(self) -> dict:
        return {"reached": self.reached, "value": self.value, "q": self.q, "margins": self.margins,
                "reason": self.reason}


@dataclass(frozen=True)
class SampleOutcome:
    """A placement frame at one misplacement: ``misplacement`` (6,) ``[m m m rad rad rad]``, the
    frame ``T_base_frame`` (4, 4) it gives, every hole's outcome and their aggregate ``value``
    (inf, or -inf for higher-is-better metrics, when a hole is unreachable)."""

    misplacement: np.ndarray
    T_base_frame: np.ndarray
    holes: list[HoleOutcome]
    value: float

    @property
    def reached(self) -> bool:
        return all(h.reached for h in self.holes)


@dataclass(frozen=True)
class RobustRecord:
    """A placement's misplacement test.

    Attributes:
        placement: placement id (or -1 for a refined pose).
        T_base_frame: (4, 4) the nominal frame (vice frame), base frame.
        nominal: the aggregated value at the nominal frame; nominal_holes its holes.
        samples: the misplacements' outcomes.
        robust_value: the worst of the nominal value and every sample (metric's unit).
        p95: the 95th percentile (in the worse direction) of the samples' values.
        within: nominal and every sample within the requirement (None: no requirement).
        n_within: samples within the requirement.
        margins: the smallest margins over the nominal holes' optima (joint_limit rad,
            singularity, clearance m).
        sample_margins: the smallest margins over every sample's holes' optima.
    """

    placement: int
    T_base_frame: np.ndarray
    nominal: float
    nominal_holes: list[HoleOutcome]
    samples: list[SampleOutcome]
    robust_value: float
    p95: float
    within: bool | None
    n_within: int
    margins: dict
    sample_margins: dict

    def data(self) -> dict:
        """JSON data (what recommended.json holds per tested placement)."""
        return {"placement": self.placement, "T_base_frame": self.T_base_frame.tolist(),
                "nominal": _num(self.nominal), "robust_value": _num(self.robust_value),
                "p95": _num(self.p95), "robust_within": self.within, "n_samples": len(self.samples),
                "n_within": self.n_within, "margins": self.margins, "sample_margins": self.sample_margins,
                "samples": [{"misplacement": [float(x) for x in s.misplacement], "value": _num(s.value),
                             "reached": s.reached} for s in self.samples]}


def _num(v):
    return float(v) if v is not None and np.isfinite(v) else None


def _key(payload: dict) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _r(a, nd: int = 12) -> list:
    return [round(float(x), nd) + 0.0 for x in np.asarray(a, float).reshape(-1)]


def _min_margins(holes: Sequence[HoleOutcome]) -> dict:
    out: dict[str, float] = {}
    for h in holes:
        for k, v in (h.margins or {}).items():
            if v is not None:
                out[k] = min(out.get(k, np.inf), float(v))
    return {k: (float(v) if np.isfinite(v) else None) for k, v in out.items()}


class PoseEvaluator:
    """Re-optimises the holes of placements at given frames, through a cache and a runner.

    Args:
        res: the study's :class:`~stiffopt.study.results.StudyResults` (targets, nominal optima).
        settings: :class:`RobustSettings`.
        cache: ``get(keys) -> {key: data}`` and ``put({key: data})`` (the store's ``robust`` table).
        run: ``run(jobs) -> results`` (in job order) on the study's backend, or None to only read
            what is cached (missing hole results are then None).
    """

    def __init__(self, res, settings: RobustSettings, cache, run: Callable[[list[Job]], list[dict]] | None):
        self.res = res
        self.settings = settings
        self.cache = cache
        self.run = run
        self.metric = res.primary
        self.better = res.metrics[self.metric].better
        self.aggregate = res.config.get("aggregate", "worst")
        self.frames = {p["placement"]: np.asarray(p["T_base_frame"], float) for p in res.placements}
        self.sources = {p["placement"]: int(p["source"]) for p in res.placements}
        self.holes = {p["placement"]: [int(t) for t in np.flatnonzero(res.placement == p["placement"])]
                      for p in res.placements}

        study = required_margins(res.config)  # the search's own margins (SearchSpec defaults filled in)
        full = {**SearchSpec().model_dump(), **(res.config.get("search") or {})}
        self.full_search = {"starts": int(full["starts"]), "refine": int(full["refine"])}
        # fewer starts and candidates than the study's (warm-started), never more
        self.search = {"starts": min(settings.starts, int(full["starts"])),
                       "refine": min(settings.refine, int(full["refine"])),
                       **{MARGIN_FIELDS[k]: float(v) for k, v in settings.margins.items()}}
        self.margins_changed = any(float(study[k]) != float(v) for k, v in settings.margins.items())
        self.samples = misplacement_samples(settings.seed, settings.samples, settings.xyz, settings.rpy)
        self.computed = 0  # re-optimisations run (not read from the cache)

    # ------------------------------------------------------------------ building blocks
    def seeds(self, placement: int) -> list[list[float]]:
        """Warm starts: the nominal optima of the placement's holes (rad)."""
        qb = self.res.metrics[self.metric].q_best
        out = []
        for t in self.holes[placement]:
            q = qb[t]
            if np.all(np.isfinite(q)):
                out.append([float(x) for x in q])
        return out

    def jobs_at(self, placement: int, T_frame: np.ndarray, search: dict | None = None,
                seeds: list | None = None) -> list[tuple[str, Job]]:
        """(key, job) for every hole of ``placement`` with its frame moved to ``T_frame``."""
        T0 = self.frames[placement]
        move = np.asarray(T_frame, float) @ np.linalg.inv(T0)
        search = self.search if search is None else search
        seeds = self.seeds(placement) if seeds is None else seeds
        out = []
        for t in self.holes[placement]:
            T = move @ self.res.T_base_target[t]
            payload = {"T": _r(T), "F": _r(T_frame), "source": self.sources[placement],
                       "search": search, "seeds": [_r(q, 9) for q in seeds], "metric": self.metric,
                       "study": self.res.meta.config_sha256}
            key = _key(payload)
            seed = int(np.random.SeedSequence([int(key[:8], 16), int(key[8:16], 16)]).generate_state(1)[0])
            job = Job(target=0, T_base_target=T.tolist(), source=self.sources[placement],
                      T_base_frame=np.asarray(T_frame, float).tolist(), seed=seed,
                      q_seeds={self.metric: seeds} if seeds else {}, search=dict(search), only_seeded=True)
            out.append((key, job))
        return out

    def resolve(self, keyed: list[tuple[str, Job]]) -> dict[str, HoleOutcome | None]:
        """Outcomes of the keyed jobs: from the cache, the missing ones computed (if a runner is
        given) and stored; None where missing and not computable."""
        keys = list(dict.fromkeys(k for k, _ in keyed))
        have = self.cache.get(keys)
        out: dict[str, HoleOutcome | None] = {}
        missing = []
        seen = set()
        for k, job in keyed:
            if k in have:
                d = have[k]
                out[k] = HoleOutcome(bool(d["reached"]), d.get("value"), d.get("q"), d.get("margins"),
                                     str(d.get("reason") or ""))
            elif k not in seen:
                seen.add(k)
                missing.append((k, job))
        if missing and self.run is not None:
            jobs = [Job(**{**job.__dict__, "target": i}) for i, (_, job) in enumerate(missing)]
            results = self.run(jobs)
            new = {}
            for (k, _), r in zip(missing, results):
                h = HoleOutcome.from_result(r, self.metric)
                out[k] = h
                new[k] = h.data()
            self.cache.put(new)
            self.computed += len(new)
        for k in keys:
            out.setdefault(k, None)
        return out

    def aggregate_of(self, holes: Sequence[HoleOutcome]) -> float:
        if not holes or not all(h.reached for h in holes):
            return np.inf if self.better == "lower" else -np.inf
        v = np.array([h.value for h in holes], float)
        if self.aggregate == "mean":
            return float(v.mean())
        return float(v.max() if self.better == "lower" else v.min())

    def nominal_holes(self, placement: int) -> list[HoleOutcome] | None:
        """The nominal holes: the stored study results, or re-optimised when ``--margin`` changes
        the search's margins (the optima must keep the margins the ranking asks for)."""
        if self.margins_changed:
            search = {"starts": self.full_search["starts"], "refine": self.full_search["refine"],
                      **{MARGIN_FIELDS[k]: float(v) for k, v in self.settings.margins.items()}}
            keyed = self.jobs_at(placement, self.frames[placement], search=search)
            got = self.resolve(keyed)
            hs = [got[k] for k, _ in keyed]
            return None if any(h is None for h in hs) else hs
        m = self.res.metrics[self.metric]
        out = []
        for t in self.holes[placement]:
            ok = bool(m.reached[t] and self.res.done[t])
            out.append(HoleOutcome(ok, float(m.best[t]) if ok else None,
                                   [float(x) for x in m.q_best[t]] if ok else None,
                                   self.res._margins_of(self.metric, t) if ok else None,
                                   "" if ok else (self.res.reason[t] if t < len(self.res.reason) else "")))
        return out

    # ------------------------------------------------------------------ a whole record
    def record(self, placement: int, T_frame: np.ndarray | None = None, *,
               nominal_holes: list[HoleOutcome] | None = None) -> RobustRecord | None:
        """The misplacement test of ``placement`` with its frame at ``T_frame`` (default its
        grid frame); None when samples are missing and cannot be computed."""
        T_nom = self.frames[placement] if T_frame is None else np.asarray(T_frame, float)
        keyed_nom: list = []
        if nominal_holes is None and T_frame is not None:
            keyed_nom = self.jobs_at(placement, T_nom)
        keyed_s = [self.jobs_at(placement, misplaced(T_nom, d)) for d in self.samples]
        got = self.resolve(keyed_nom + [kj for ks in keyed_s for kj in ks])
        if nominal_holes is None:
            if T_frame is None:
                nominal_holes = self.nominal_holes(placement)
            else:
                nominal_holes = [got[k] for k, _ in keyed_nom]
        if nominal_holes is None or any(h is None for h in nominal_holes):
            return None
        samples = []
        for d, ks in zip(self.samples, keyed_s):
            hs = [got[k] for k, _ in ks]
            if any(h is None for h in hs):
                return None
            samples.append(SampleOutcome(np.asarray(d, float), misplaced(T_nom, d), hs, self.aggregate_of(hs)))
        return self._summarise(placement, T_nom, nominal_holes, samples)

    def _summarise(self, placement, T_nom, nominal_holes, samples) -> RobustRecord:
        level = float(self.res.config.get("required_probability", 0.95))
        nominal = self.aggregate_of(nominal_holes)
        vals = np.array([s.value for s in samples], float)
        sign = 1.0 if self.better == "lower" else -1.0
        worst = float(sign * np.max(sign * np.append(vals, nominal)))
        p95 = float(sign * np.percentile(sign * vals, 95)) if len(vals) else nominal
        within = None
        n_within = 0
        if verdict(self.metric, 1.0, level) is not None:  # the metric has a requirement
            ok = [bool(np.isfinite(v)) and verdict(self.metric, v, level).within for v in vals]
            n_within = int(sum(ok))
            nv = verdict(self.metric, nominal, level) if np.isfinite(nominal) else None
            within = bool(nv is not None and nv.within and all(ok))
        return RobustRecord(placement, T_nom, nominal, list(nominal_holes), samples, worst, p95, within,
                            n_within, _min_margins(nominal_holes),
                            _min_margins([h for s in samples for h in s.holes if h.reached]))


def robust_records(ev: PoseEvaluator, order: Sequence[int]) -> tuple[dict[int, RobustRecord], str]:
    """The misplacement test of the leading placements.

    ``order``: the fully reachable placements, best nominal value first. The first
    ``candidates`` are tested; while none of the tested ones is robustly within (and a placement
    whose nominal value is within is left), the next ``candidates`` are tested, up to
    ``max_candidates``. Returns ``(records, note)``: the records by placement (untested ones and,
    without a runner, those with missing samples, absent) and a note on where the test stopped.
    """
    s = ev.settings
    level = float(ev.res.config.get("required_probability", 0.95))
    m = ev.res.metrics[ev.metric]
    stored = {p: ev.aggregate_of([HoleOutcome(bool(m.reached[t]), float(m.best[t]), None, None)
                                  for t in ev.holes[p]]) for p in order}  # the screen: stored values
    records: dict[int, RobustRecord] = {}
    k = 0
    note = ""
    while k < len(order) and k < s.max_candidates:
        batch = list(order[k:min(k + s.candidates, s.max_candidates)])
        if k > 0:  # further batches: only placements that can still be within
            batch = [p for p in batch if (v := verdict(ev.metric, stored[p], level)) is None or v.within]
            if not batch:
                break
        for p in batch:
            r = ev.record(p)
            if r is not None:
                records[p] = r
        k += s.candidates
        if any(r.within is not False for r in records.values()):
            break
    else:
        if k >= s.max_candidates and k < len(order) and not any(r.within for r in records.values()):
            note = (f"stopped after {s.max_candidates} placements (robust.max_candidates) without a "
                    f"robustly within one")
    return records, note
