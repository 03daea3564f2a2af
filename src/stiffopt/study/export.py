"""``DIR/results.csv`` and the end-of-run summary table.

CSV columns, one row per target (index order): ``target``, ``reached`` (0/1), ``best_metric``,
``worst_metric`` (primary metric; empty when unreachable), the target TCP pose ``x, y, z`` (m) and
``qw, qx, qy, qz`` (base frame), the best configuration of the primary metric, one column per
joint named by the robot's joint names (rad), then ``placement, source, position, orientation,
hole``, ``done`` (1 when the target has been computed: in a partial export, ``reached = 0`` with
``done = 0`` means "not computed yet", not "unreachable") and ``<metric>_best, <metric>_worst`` for
every metric; when the joint compliances were assumed, a last column ``compliance`` holds
"relative ranking only (...)" on every row.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from ..geometry import quat_from_rotation
from .results import StudyResults, load_results

__all__ = ["write_csv", "summary_rows", "summary_table", "CSV_NAME"]

CSV_NAME = "results.csv"


def _fmt(v: float) -> str:
    return "" if not np.isfinite(v) else repr(float(v))


def write_csv(results: StudyResults | str | Path, path: str | Path | None = None) -> Path:
    """Write ``results.csv`` (atomically: a temporary file renamed into place) and return its path."""
    res = results if isinstance(results, StudyResults) else load_results(results)
    path = Path(path) if path is not None else res.out_dir / CSV_NAME
    quats = quat_from_rotation(res.T_base_target[:, :3, :3])
    prim = res.metrics[res.primary]
    header = (["target", "reached", "best_metric", "worst_metric", "x", "y", "z", "qw", "qx", "qy", "qz"]
              + list(res.joint_names) + ["placement", "source", "position", "orientation", "hole", "done"]
              + [f"{m}_{k}" for m in res.metric_names for k in ("best", "worst")]
              + (["compliance"] if res.compliance_note else []))
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for t in range(res.n_targets):
            p = res.T_base_target[t, :3, 3]
            row = [t, int(bool(res.reached[t])), _fmt(res.best_metric[t]), _fmt(res.worst_metric[t]),
                   *(repr(float(v)) for v in p), *(repr(float(v)) for v in quats[t]),
                   *(_fmt(v) for v in prim.q_best[t]),
                   int(res.placement[t]), int(res.source[t]), int(res.position[t]),
                   int(res.orientation[t]), int(res.hole[t]), int(bool(res.done[t]))]
            for m in res.metric_names:
                row += [_fmt(res.metrics[m].best[t]), _fmt(res.metrics[m].worst[t])]
            if res.compliance_note:
                row.append(res.compliance_note)
            w.writerow(row)
    os.replace(tmp, path)
    return path


def summary_rows(res: StudyResults) -> list[dict]:
    """Per metric: reach % (of the computed targets), best/median/worst over the reached targets of
    each target's best value."""
    rows = []
    for name in res.metric_names:
        m = res.metrics[name]
        ok = m.reached & res.done
        vals = m.best[ok]
        row = {"metric": name, "better": m.better, "reached": int(ok.sum()), "targets": res.n_targets,
               "reach_pct": 100.0 * ok.sum() / max(int(res.done.sum()), 1)}
        if vals.size:
            c = m.cost(vals)
            row.update(best=float(vals[np.argmin(c)]), median=float(np.median(vals)),
                       worst=float(vals[np.argmax(c)]))
        else:
            row.update(best=None, median=None, worst=None)
        rows.append(row)
    return rows


def summary_table(res: StudyResults, title: str | None = None):
    """A rich ``Table``: reach % and best/median/worst of each metric; recommended placement."""
    from rich.table import Table

    t = Table(title=title or f"study {res.config.get('name', '')}: {int(res.done.sum())}/{res.n_targets} "
                             f"targets, {100 * res.reach_fraction:.1f}% reachable")
    for c in ("metric", "better", "reach %", "best", "median", "worst"):
        t.add_column(c, justify="left" if c in ("metric", "better") else "right")
    for r in summary_rows(res):
        f = (lambda v: "-" if v is None else f"{v:.4g}")
        t.add_row(r["metric"] + (" (primary)" if r["metric"] == res.primary else ""), r["better"],
                  f"{r['reach_pct']:.1f}", f(r["best"]), f(r["median"]), f(r["worst"]))
    return t
