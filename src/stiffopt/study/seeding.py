"""Neighbour seeding (the optimisation step of ROS-Industrial ``reach``): after the main pass, every
target is optimised again with its neighbours' best configurations added to the random starts
(:class:`stiffopt.study.build.SeededIK`); a metric's result is replaced only where it improves.

Neighbours of a target are the targets of the same source, orientation and hole whose positions are
within ``neighbour_seeding.radius`` (m), nearest first, at most ``max_neighbours``. Seeds always come
from the *first-pass* results (kept in the store under ``first_pass``), so the outcome does not
depend on the order of evaluation or on interruptions; targets already processed (``seeding``
table) are skipped on resume.
"""

from __future__ import annotations

import numpy as np

from .evaluate import make_jobs
from .record import FirstPass, TargetResult
from .results import _better

__all__ = ["neighbour_seeding", "neighbours", "summarise_rows"]


def neighbours(targets, radius: float, max_neighbours: int) -> list[list[int]]:
    """For each target, its neighbours' indices (nearest first)."""
    P = targets.T_base_target[:, :3, 3]
    key = np.stack([targets.source, targets.orientation, targets.hole], axis=1)
    out: list[list[int]] = []
    groups: dict[tuple, np.ndarray] = {}
    for k in map(tuple, np.unique(key, axis=0)):
        groups[k] = np.flatnonzero(np.all(key == np.asarray(k), axis=1))
    for i in range(len(targets)):
        g = groups[tuple(key[i])]
        d = np.linalg.norm(P[g] - P[i], axis=1)
        order = np.argsort(d, kind="stable")
        out.append([int(g[j]) for j in order if g[j] != i and d[j] <= radius + 1e-12][:max_neighbours])
    return out


def neighbour_seeding(store, study, targets, execute) -> dict:
    """Run the pass; ``execute(jobs, transform, label)`` evaluates jobs and hands every result through
    ``transform`` to ``store.replace_seeded``. Returns the summary (processed, improved, changes)."""
    spec = study.spec.neighbour_seeding
    names = study.metric_names
    optimised = names if (study.spec.compare == "optimise" and spec.metrics == "all") else names[:1]
    better = {m: _better(m) for m in names}
    stored: dict[int, TargetResult] = store.all_results()
    first = {t: r.first_pass or
             {m: FirstPass(reached=v.reached, best=v.best, q_best=v.q_best) for m, v in r.metrics.items()}
             for t, r in stored.items()}
    nb = neighbours(targets, spec.radius, spec.max_neighbours)
    done = store.seeded()
    seeds: dict[int, dict] = {}
    for t in range(len(targets)):
        if t in done or t not in stored:
            continue
        per = {}
        for m in optimised:
            qs = [list(first[j][m].q_best) for j in nb[t] if j in first and first[j][m].q_best is not None]
            if qs:
                per[m] = qs
        if per:
            seeds[t] = per
    jobs = make_jobs(study, targets, sorted(seeds), seeds)

    def transform(new: TargetResult) -> TargetResult:
        t = new.target
        old = stored[t]
        metrics = dict(old.metrics)
        improvements = []
        improved = False
        for m in optimised:
            o, n = old.metrics[m], new.metrics[m]
            before, after = o.best, n.best
            if n.reached and after is not None and (
                    before is None or _cost(after, better[m]) < _cost(before, better[m]) - 1e-12 * abs(before)):
                metrics[m] = n
                improved = True
                if study.spec.compare != "optimise":  # the others were evaluated on the primary's solutions
                    for other in names[1:]:
                        metrics[other] = new.metrics[other]
                improvements.append((m, before, after))
            else:
                improvements.append((m, before, before))
        for other in names:  # one feasibility: metrics reached through the seeded ones' solutions
            n = new.metrics.get(other)
            if other not in optimised and n is not None and n.reached and not metrics[other].reached:
                metrics[other] = n
        return old.with_metrics(metrics, names[0], first_pass=first[t], improved=improved,
                                improvements=tuple(improvements))

    execute(jobs, transform, "neighbour seeding")
    return summarise(store)


def _cost(v: float, better: str) -> float:
    return v if better == "lower" else -v


def summarise(store) -> dict:
    return summarise_rows(store.seeding_rows())


def summarise_rows(rows) -> dict:
    """Summary of ``(target, metric, before, after)`` rows: targets processed, values and targets
    improved, newly reached targets, median and max relative change of the improved values."""
    changed = [(t, m, b, a) for t, m, b, a in rows if a is not None and a != b]
    rel = [abs(a - b) / abs(b) for t, m, b, a in changed if b]
    return {"processed": len({r[0] for r in rows}), "improved_values": len(changed),
            "improved_targets": len({r[0] for r in changed}),
            "newly_reached": sum(1 for r in changed if r[2] is None),
            "improved_over_1pct": sum(1 for v in rel if v > 0.01),
            "median_relative_change": float(np.median(rel)) if rel else 0.0,
            "max_relative_change": float(np.max(rel)) if rel else 0.0}
