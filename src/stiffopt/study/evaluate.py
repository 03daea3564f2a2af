"""Per-target evaluation: what a worker does with one target of a study.

The runner sends *jobs* (:class:`Job`: target index, pose, placement frame, seed, optional seed
configurations) to workers. Each worker builds its evaluation function once per study from the
config with an *evaluator factory* ``factory(config: dict, base_dir: str) -> evaluate(job) ->
TargetResult`` and caches it for later chunks. :func:`optimise_evaluator` is the real one (robot, process,
metrics, obstacles from the config; :func:`stiffopt.optimise.optimise` per metric);
:func:`synthetic_evaluator` is a cheap deterministic stand-in used to test the store and the
backends without the optimiser.

An evaluation returns a :class:`~stiffopt.study.record.TargetResult` (one
:class:`~stiffopt.study.record.MetricOutcome` per metric; an evaluator may also return the record's
JSON data, a dict, which the runner validates). ``reached`` is one fact per target (the real
evaluator shares one feasible set between the metrics, see
:meth:`stiffopt.study.build.StudyContext.evaluate`): every metric has a value exactly when it is
true; ``reason`` says why not (``"no IK solution"``, ``"joint limit margin"``, ``"singularity
margin"``, ``"collision"``, ``"stroke"``, ...), ``""`` when reached.
"""

from __future__ import annotations

import importlib
import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from . import build
from .record import MetricOutcome, TargetResult

if TYPE_CHECKING:
    from .config import Study

__all__ = ["Job", "target_seed", "make_jobs", "optimise_evaluator", "synthetic_evaluator", "run_chunk",
           "factory_name", "resolve_factory"]

Evaluate = Callable[["Job"], "TargetResult | dict"]
Factory = Callable[[dict, str], Evaluate]


@dataclass(frozen=True)
class Job:
    """One target to evaluate.

    Attributes:
        target: target index.
        T_base_target: (4, 4) nested list, the TCP target pose (base frame).
        source: target source index (which ``targets:`` entry; picks workpiece obstacles).
        T_base_frame: (4, 4) nested list, the placement frame that the source's obstacles are in.
        seed: the target's random seed (from the study seed and the target index).
        q_seeds: extra start configurations (neighbour seeding, warm starts), per metric name.
        search: search options overriding the study's for this job (the misplacement test's
            fewer starts, a stricter margin), ``{}`` for none.
        only_seeded: optimise only the metrics of ``q_seeds`` and leave the others out (the
            misplacement test needs the primary metric only).
    """

    target: int
    T_base_target: list
    source: int
    T_base_frame: list
    seed: int
    q_seeds: dict = field(default_factory=dict)
    search: dict = field(default_factory=dict)
    only_seeded: bool = False


def target_seed(study_seed: int, target: int) -> int:
    """The seed of one target: independent of the backend, worker count and order of execution."""
    return int(np.random.SeedSequence([int(study_seed) & 0xFFFFFFFF, int(target)]).generate_state(1)[0])


def make_jobs(study: Study, targets, indices: Iterable[int], q_seeds: dict[int, dict] | None = None
              ) -> list[Job]:
    """Jobs for the given target indices (pose, placement frame, per-target seed)."""
    q_seeds = q_seeds or {}
    seed = study.spec.seed
    jobs = []
    for i in indices:
        pl = targets.placements[int(targets.placement[i])]
        jobs.append(Job(target=int(i), T_base_target=targets.T_base_target[i].tolist(),
                        source=int(targets.source[i]), T_base_frame=pl.T_base_frame.tolist(),
                        seed=target_seed(seed, int(i)), q_seeds=q_seeds.get(int(i), {})))
    return jobs


# ---------------------------------------------------------------------- worker side
_CACHE: dict[tuple[str, str], Evaluate] = {}


def factory_name(factory: Factory) -> str:
    return f"{factory.__module__}:{factory.__qualname__}"


def resolve_factory(name: str) -> Factory:
    mod, _, qual = name.partition(":")
    obj: Any = importlib.import_module(mod)
    for part in qual.split("."):
        obj = getattr(obj, part)
    return obj


def run_chunk(factory: str | Factory, config_json: str, base_dir: str, jobs: list[Job]) -> list[TargetResult]:
    """Evaluate a chunk of jobs in this process, building (once) and caching the evaluator."""
    fname = factory if isinstance(factory, str) else factory_name(factory)
    key = (fname, config_json)
    ev = _CACHE.get(key)
    if ev is None:
        f = resolve_factory(factory) if isinstance(factory, str) else factory
        _CACHE.clear()
        ev = _CACHE[key] = f(json.loads(config_json), base_dir)
    return [TargetResult.coerce(ev(j)) for j in jobs]


# ---------------------------------------------------------------------- synthetic evaluator
def synthetic_evaluator(config: dict, base_dir: str) -> Evaluate:
    """A deterministic stand-in for the optimiser: metric values from the target pose and seed.

    Targets farther than ``0.9 m`` from the base are unreachable (reason ``"no IK solution"``
    beyond 1 m, ``"joint limit margin"`` between); the metric grows with distance
    and depends on the per-target seed (so a wrong seed shows); a seed configuration lowers the
    best value to 0.95 of its base (so seeding shows).
    """
    names = [m if isinstance(m, str) else m["name"] for m in config["metrics"]]
    n = len(build.joint_names(config, base_dir))  # configurations as long as the study robot's (q1..q7 if unbuildable)

    def evaluate(job: Job) -> TargetResult:
        T = np.asarray(job.T_base_target)
        d = float(np.linalg.norm(T[:3, 3]))
        rng = np.random.default_rng(job.seed)
        reached = d <= 0.9
        why = "" if reached else ("no IK solution" if d > 1.0 else "joint limit margin")
        metrics = {}
        only = set(job.q_seeds) or set(names)
        for k, name in enumerate(names):
            base = (k + 1) * d * d
            best, worst = base * (1 + 0.1 * rng.random()), base * (3 + rng.random())
            q_best, q_worst = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
            for qs in job.q_seeds.get(name, []):  # a seed can only help
                best = min(best, base * 0.95)
                q_best = np.asarray(qs, float)
            if name not in only:
                continue
            metrics[name] = (MetricOutcome(reached=True, best=best, worst=worst, q_best=q_best.tolist(),
                                           q_worst=q_worst.tolist(),
                                           margins={"joint_limit": 0.1, "singularity": 0.05, "clearance": 0.2},
                                           evaluated=10)
                             if reached else MetricOutcome.unreached(why))
        return TargetResult.of(job.target, names[0], metrics)

    return evaluate


# ---------------------------------------------------------------------- the real evaluator
def optimise_evaluator(config: dict, base_dir: str) -> Evaluate:
    """Build robot, process, metrics and obstacles from a normalised study config once, and return
    ``evaluate(job)``, which runs :func:`stiffopt.optimise.optimise` on the target.

    With ``compare: optimise`` every metric is optimised separately (its own best and worst
    configuration); with ``compare: evaluate`` only the primary metric is optimised and the others
    are evaluated on the primary's ranked distinct solutions (best/worst among those).
    """
    ctx = build.StudyContext.from_config(config, base_dir)
    return ctx.evaluate
