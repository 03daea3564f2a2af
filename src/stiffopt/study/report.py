"""The report folder ``DIR/report/``: heat maps, metric comparison, recommended placement, HTML.

Files: ``heatmap_<metric>.png`` (one per metric; the primary first; plus
``heatmap_<primary>_worst.png`` for the worst configurations), ``metric_comparison.png``
(when there are two or more metrics), ``recommended.json`` and ``recommended.txt`` (the fully
reachable placement with the best aggregated primary metric), ``summary.json`` and ``index.html``.
Everything is written under the results folder only.
"""

from __future__ import annotations

import html
import json
import os
from pathlib import Path

import numpy as np

from .export import summary_rows
from .results import StudyResults, load_results

__all__ = ["write_report", "REPORT_DIR", "recommendation"]

REPORT_DIR = "report"


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def recommendation(res: StudyResults) -> dict:
    """The recommended placement as JSON data (``placement: None`` when none is fully reachable)."""
    best = res.recommended_placement()
    out: dict = {"metric": res.primary, "better": res.metrics[res.primary].better,
                 "aggregate": res.config.get("aggregate", "worst")}
    if best is None:
        out.update(placement=None, reason="no placement has all of its targets reachable")
        return out
    idx = np.flatnonzero(res.placement == best.placement)
    holes = [{"target": int(t), "hole": int(res.hole[t]), "best_metric": float(res.best_metric[t]),
              "q_best": [float(v) for v in res.metrics[res.primary].q_best[t]]} for t in idx]
    out.update(placement=best.placement, source=best.source, position=best.position,
               orientation=best.orientation, orientation_name=best.orientation_name,
               xyz=[float(v) for v in best.xyz], distance=best.distance, value=best.value,
               n_targets=best.n_targets, joint_names=list(res.joint_names), targets=holes)
    return out


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_report(results: StudyResults | str | Path, out_dir: str | Path | None = None) -> Path:
    """Write the report of a results folder; returns the path of ``index.html``."""
    from ..figures.study_maps import metric_comparison_figure, placement_heatmap_figure

    res = results if isinstance(results, StudyResults) else load_results(results)
    rep = Path(out_dir) if out_dir is not None else res.out_dir / REPORT_DIR
    rep.mkdir(parents=True, exist_ok=True)
    images = []
    for m in res.metric_names:
        fig = placement_heatmap_figure(res, m)
        name = f"heatmap_{_safe(m)}.png"
        fig.savefig(rep / name, dpi=110)
        images.append((name, f"best {m} per placement (top view)"))
        if m == res.primary:  # the other extreme, as in thesis figure E.1
            fig = placement_heatmap_figure(res, m, which="worst")
            wname = f"heatmap_{_safe(m)}_worst.png"
            fig.savefig(rep / wname, dpi=110)
            images.append((wname, f"worst {m} per placement (worst configuration found; top view)"))
    if len(res.metric_names) >= 2:
        fig = metric_comparison_figure(res)
        fig.savefig(rep / "metric_comparison.png", dpi=110)
        images.append(("metric_comparison.png", "metric comparison (Spearman's rho)"))
    rec = recommendation(res)
    _write(rep / "recommended.json", json.dumps(rec, indent=2))
    if rec["placement"] is None:
        rec_txt = f"no recommended placement: {rec['reason']}"
    else:
        rec_txt = (f"recommended placement {rec['placement']}: {rec['orientation_name']} at "
                   f"x={rec['xyz'][0]:.3f} y={rec['xyz'][1]:.3f} z={rec['xyz'][2]:.3f} m "
                   f"({rec['distance']:.3f} m from the base), {rec['aggregate']} hole "
                   f"{rec['metric']} = {rec['value']:.4g} over {rec['n_targets']} targets")
    _write(rep / "recommended.txt", rec_txt + "\n")
    summ = summary_rows(res)
    seeding = _seeding_summary(res)
    _write(rep / "summary.json", json.dumps({"targets": res.n_targets, "done": int(res.done.sum()),
                                             "reach_fraction": res.reach_fraction, "metrics": summ,
                                             "seeding": seeding, "config_sha256": res.meta.config_sha256,
                                             "stiffopt_version": res.meta.stiffopt_version,
                                             "started_at": res.meta.started_at,
                                             "compliance": res.compliance_note or "given",
                                             "unchecked_links": res.unchecked_links}, indent=2))
    _write(rep / "index.html", _html(res, images, rec_txt, summ, seeding))
    return rep / "index.html"


def _seeding_summary(res: StudyResults) -> dict | None:
    if not res.seeding:
        return None
    from .seeding import summarise_rows

    return summarise_rows(res.seeding)


def _html(res: StudyResults, images, rec_txt: str, summ, seeding) -> str:
    e = html.escape
    name = e(str(res.config.get("name", "study")))
    fmt = (lambda v: "-" if v is None else f"{v:.4g}")
    rows = "".join(
        f"<tr><td>{e(r['metric'])}{' (primary)' if r['metric'] == res.primary else ''}</td>"
        f"<td>{e(r['better'])}</td><td>{r['reach_pct']:.1f}</td><td>{fmt(r['best'])}</td>"
        f"<td>{fmt(r['median'])}</td><td>{fmt(r['worst'])}</td></tr>" for r in summ)
    imgs = "".join(f'<figure><img src="{e(f)}" alt="{e(c)}"><figcaption>{e(c)}</figcaption></figure>'
                   for f, c in images)
    seed_html = ""
    if seeding:
        seed_html = (f"<h2>Neighbour seeding</h2><p>{seeding['processed']} targets re-optimised from "
                     f"their neighbours' best configurations; {seeding['improved_targets']} targets improved "
                     f"({seeding['improved_values']} metric values, {seeding['improved_over_1pct']} of them by "
                     f"more than 1 %, {seeding['newly_reached']} newly reached; median relative change {100 * seeding['median_relative_change']:.2f} %, "
                     f"max {100 * seeding['max_relative_change']:.2f} %).</p>")
    note = "" if res.complete else (f"<p><b>Partial results:</b> {int(res.done.sum())} of "
                                    f"{res.n_targets} targets finished.</p>")
    if res.done.any() and not res.reached[res.done].any():
        note += "<p><b>No target is reachable.</b> Check the robot, tool and target placements.</p>"
    if res.unchecked_links:
        note += (f"<p><b>Not checked for collisions</b> (no collision geometry: meshes not found): "
                 f"{e(', '.join(res.unchecked_links))}.</p>")
    if res.compliance_note:
        note += f"<p><b>{e(res.compliance_note)}</b>: the metric values rank configurations and placements, they are not deflections of the real robot.</p>"
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>stiffopt study: {name}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}}
table{{border-collapse:collapse}}td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}
td:first-child,th:first-child{{text-align:left}}img{{max-width:100%}}figure{{margin:1.5em 0}}</style>
</head><body>
<h1>stiffopt study: {name}</h1>
<p>{res.n_targets} targets, {int(res.done.sum())} finished, {100 * res.reach_fraction:.1f} % reachable.
Config sha256 <code>{e(res.meta.config_sha256[:16])}</code>, stiffopt {e(res.meta.stiffopt_version)},
started {e(res.meta.started_at)}.</p>{note}
<h2>Recommended placement</h2><p>{e(rec_txt)} (<a href="recommended.json">recommended.json</a>)</p>
<h2>Summary</h2>
<table><tr><th>metric</th><th>better</th><th>reach %</th><th>best</th><th>median</th><th>worst</th></tr>
{rows}</table>
<p>Per-target results: <a href="../results.csv">results.csv</a>.</p>
{seed_html}
<h2>Figures</h2>{imgs}
</body></html>
"""
