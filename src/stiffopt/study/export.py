"""``DIR/results.csv`` and the end-of-run summary table.

CSV columns, one row per target (index order): ``target``, ``reached`` (0/1), ``best_metric``,
``worst_metric`` (primary metric; empty when unreachable), the target TCP pose ``x, y, z`` (m) and
``qw, qx, qy, qz`` (base frame), the best configuration of the primary metric, one column per
joint named by the robot's joint names (rad), then ``placement, source, position, orientation,
hole``, ``done`` (1 when the target has been computed: in a partial export, ``reached = 0`` with
``done = 0`` means "not computed yet", not "unreachable"), ``reason`` (why a computed target is
unreachable: ``no IK solution``, ``joint limit margin``, ``singularity margin``, ``collision``,
``stroke``, ...; empty where reached), ``within`` (1/0: the primary metric's best value meets the
process requirement, m <= 1 or P >= the required probability; empty when the primary metric has no
requirement or the target is unreachable) and ``<metric>_best, <metric>_worst`` for every metric,
followed by ``<metric>_within`` for every metric with a requirement; when the joint compliances
were assumed, a column ``compliance`` holds "relative ranking only (...)" on every row; then
``stiffness_model``. When the robot's compliances carry an identification covariance (a compliance
file from ``identify-cartesian``), four last columns hold, at the primary metric's best configuration,
P(within) (eq. C.24) and E[m^2] (eq. C.25), nominal and with the compliance uncertainty:
``best_probability_within``, ``best_probability_within_with_compliance_uncertainty``,
``best_expected_tolerance``, ``best_expected_tolerance_with_compliance_uncertainty``
(:func:`stiffopt.metrics.uncertainty.compliance_uncertainty`; empty where unreached).

``reached`` is one fact per target: every ``<metric>_best`` has a value exactly where it is 1.
Units: positions m, joint angles rad, metric values in each metric's unit (``stiffopt metrics``
lists them; the tolerance metric and the probabilities are dimensionless).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..fileio import replacing
from ..geometry import quat_from_rotation
from ..metrics import metric_unit
from ..verdict import DEFAULT_LEVEL, has_verdict, verdict
from .outputs import CSV_NAME, adopt_legacy
from .results import StudyResults, load_results

__all__ = ["write_csv", "summary_rows", "summary_table", "CSV_NAME"]



def _fmt(v: float) -> str:
    return "" if not np.isfinite(v) else repr(float(v))


def write_csv(results: StudyResults | str | Path, path: str | Path | None = None) -> Path:
    """Write ``results.csv`` (atomically: a temporary file renamed into place) and return its path."""
    res = results if isinstance(results, StudyResults) else load_results(results)
    if path is None:
        adopt_legacy(res.out_dir)  # a folder from before manifests: its results.csv is stiffopt's
    path = Path(path) if path is not None else res.out_dir / CSV_NAME
    quats = quat_from_rotation(res.T_base_target[:, :3, :3])
    prim = res.metrics[res.primary]
    header = (["target", "reached", "best_metric", "worst_metric", "x", "y", "z", "qw", "qx", "qy", "qz"]
              + list(res.joint_names) + ["placement", "source", "position", "orientation", "hole", "done",
                                         "reason", "within"]
              + [f"{m}_{k}" for m in res.metric_names for k in ("best", "worst")]
              + [f"{m}_within" for m in res.metric_names if has_verdict(m)]
              + (["compliance"] if res.compliance_note else []) + ["stiffness_model"]
              + [f"best_{f}" for f in (res.compliance_uncertainty or {})])
    sm = res.stiffness_model
    sm_text = sm["model"] + (f" {sm['parameters_hash']}" if sm["parameters_given"] else "")
    level = required_level(res)

    def within(m: str, t: int) -> str:
        v = verdict(m, res.metrics[m].best[t], level) if res.reached[t] else None
        return "" if v is None else str(int(v.within))
    # a temporary file renamed into place; a link at the name is replaced, never followed
    with replacing(path, "w", newline="", owned=True) as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for t in range(res.n_targets):
            p = res.T_base_target[t, :3, 3]
            row = [t, int(bool(res.reached[t])), _fmt(res.best_metric[t]), _fmt(res.worst_metric[t]),
                   *(repr(float(v)) for v in p), *(repr(float(v)) for v in quats[t]),
                   *(_fmt(v) for v in prim.q_best[t]),
                   int(res.placement[t]), int(res.source[t]), int(res.position[t]),
                   int(res.orientation[t]), int(res.hole[t]), int(bool(res.done[t])),
                   res.reason[t] if t < len(res.reason) else "", within(res.primary, t)]
            for m in res.metric_names:
                ok = bool(res.reached[t])  # one feasibility: a value exactly where reached
                row += [_fmt(res.metrics[m].best[t]) if ok else "", _fmt(res.metrics[m].worst[t]) if ok else ""]
            row += [within(m, t) for m in res.metric_names if has_verdict(m)]
            if res.compliance_note:
                row.append(res.compliance_note)
            row.append(sm_text)
            row += [_fmt(v[t]) for v in (res.compliance_uncertainty or {}).values()]
            w.writerow(row)
    return path


def required_level(res: StudyResults) -> float:
    """The probability P(m^2 <= 1) must reach for a verdict "within" (config ``required_probability``)."""
    return float(res.config.get("required_probability", DEFAULT_LEVEL))


def summary_rows(res: StudyResults) -> list[dict]:
    """Per metric: unit, reach % (of the computed targets), best/median/worst over the reached
    targets of each target's best value, and for metrics with a requirement the number of reached
    targets that meet it (``within``)."""
    rows = []
    level = required_level(res)
    for name in res.metric_names:
        m = res.metrics[name]
        ok = m.reached & res.done
        vals = m.best[ok]
        row = {"metric": name, "better": m.better, "unit": metric_unit(name), "reached": int(ok.sum()),
               "targets": res.n_targets,
               "reach_pct": 100.0 * ok.sum() / max(int(res.done.sum()), 1), "within": None,
               "requirement": None}
        if has_verdict(name):
            vs = [verdict(name, v, level) for v in vals]
            row["within"] = int(sum(1 for v in vs if v is not None and v.within))
            row["requirement"] = "m <= 1" if name == "tolerance" else f"P >= {level:g}"
        if vals.size:
            c = m.cost(vals)
            row.update(best=float(vals[np.argmin(c)]), median=float(np.median(vals)),
                       worst=float(vals[np.argmax(c)]))
        else:
            row.update(best=None, median=None, worst=None)
        rows.append(row)
    return rows


_ABBREV = {"tolerance": "tol", "expected_tolerance": "E_tol", "axial_compliance": "ax_compl",
           "translational_isometry": "tr_iso", "probability_within": "P_within",
           "relative_tolerance": "rel_tol"}


def summary_table(res: StudyResults, title: str | None = None):
    """A rich ``Table`` (fits 80 columns): per metric its unit, reach %, best/median/worst and how
    many reached targets meet the requirement; long metric names abbreviated (legend in the
    caption)."""
    from rich import box
    from rich.table import Table

    done = int(res.done.sum())
    t = Table(box=box.SIMPLE_HEAD, title=title or f"study {res.config.get('name', '')}: {done}/{res.n_targets} targets, "
                             f"{100 * res.reach_fraction:.1f}% reachable", title_justify="left")
    for c in ("metric", "unit", "reach %", "best", "median", "worst", "within"):
        t.add_column(c, justify="left" if c in ("metric", "unit") else "right",
                     overflow="fold", no_wrap=True)
    legend = []
    for r in summary_rows(res):
        f = (lambda v: "-" if v is None else f"{v:.3g}")
        name = r["metric"]
        short = _ABBREV.get(name, name) if len(name) > 10 else name
        if short != name:
            legend.append(f"{short} = {name}")
        unit = {"dimensionless": "1", "m/N (force screw)": "m/N"}.get(r["unit"], r["unit"])
        within = "-" if r["within"] is None else f"{r['within']}/{r['reached']}"
        t.add_row(short + ("*" if name == res.primary else "") + ("^" if r["better"] == "higher" else ""), unit,
                  f"{r['reach_pct']:.1f}", f(r["best"]), f(r["median"]), f(r["worst"]), within)
    req = [f"{r['metric']}: {r['requirement']}" for r in summary_rows(res) if r["requirement"]]
    reasons = res.reason_counts()
    cap = ["* primary metric; ^ higher is better (others: lower); unit 1 = dimensionless; "
           "best/median/worst of the targets' best values; within = reached targets meeting "
           + ("; ".join(req) if req else "the requirement (none for these metrics)")]
    if legend:
        cap.append("; ".join(legend))
    if reasons:
        cap.append("unreachable: " + ", ".join(f"{k} {v}" for k, v in reasons.items()))
    t.caption = "\n".join(cap)
    t.caption_justify = "left"
    return t
