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
from pathlib import Path

import numpy as np

from .export import summary_rows
from .results import StudyResults, load_results

__all__ = ["write_report", "REPORT_DIR", "recommendation", "recommendation_text", "recommended_program"]

REPORT_DIR = "report"
PROGRAM_FIGURES = ("program_joints.png", "program_metric.png")


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def _num(v):
    """JSON-safe float (inf/NaN -> None)."""
    return float(v) if v is not None and np.isfinite(v) else None


def _placement_entry(res: StudyResults, r, level: float) -> dict:
    from ..verdict import verdict

    p = r.summary
    v = verdict(res.primary, p.value, level)
    vr = verdict(res.primary, r.robust_value, level)
    return {"placement": p.placement, "source": p.source, "position": p.position,
            "orientation": p.orientation, "orientation_name": p.orientation_name,
            "xyz": [float(x) for x in p.xyz], "distance": p.distance, "value": p.value,
            "robust_value": r.robust_value, "within": None if v is None else v.within,
            "robust_within": None if vr is None else vr.within,
            "neighbours": [int(x) for x in r.neighbours], "unreachable_neighbours": r.unreachable_neighbours,
            "missing_neighbours": r.missing_neighbours,
            "margins": {k: _num(x) for k, x in r.margins.items()}, "margins_ok": r.margins_ok}


def recommendation(res: StudyResults) -> dict:
    """The recommended placement as JSON data (``placement: None`` when none is fully reachable).

    Keys: ``metric``, ``unit``, ``better``, ``aggregate``; the placement (``placement``, ``source``,
    ``position``, ``orientation``, ``orientation_name``, ``xyz`` (m, base frame), ``distance`` (m));
    ``value`` (nominal: the aggregated hole value at the placement), ``robust_value`` (the worst
    value over the placement and its neighbours within ``placement_tolerance``), ``within`` and
    ``robust_within`` (verdicts, None for metrics without a requirement), ``margins`` (smallest over
    the holes' best configurations: ``joint_limit`` rad, ``singularity``, ``clearance`` m; None =
    unbounded), ``required_margins``, ``margins_ok``, ``neighbours``, ``unreachable_neighbours``,
    ``placement_tolerance`` (m per base axis), ``targets`` (per hole: best value, ``q_best`` rad),
    ``runners_up`` (the next placements in the ranking) and ``why`` (the choice in words).
    """
    from .export import metric_unit, required_level
    from .results import DEFAULT_MARGINS

    level = required_level(res)
    ranked = res.recommend()
    need = {**DEFAULT_MARGINS, **(res.config.get("recommend_margins") or {})}
    out: dict = {"metric": res.primary, "unit": metric_unit(res.primary),
                 "better": res.metrics[res.primary].better,
                 "aggregate": res.config.get("aggregate", "worst"),
                 "placement_tolerance": [float(x) for x in res.placement_tolerance()],
                 "required_margins": need, "required_probability": level}
    if not ranked:
        out.update(placement=None, reason="no placement has all of its targets reachable",
                   runners_up=[], why="no placement has all of its targets reachable")
        return out
    best = ranked[0]
    out.update(_placement_entry(res, best, level))
    idx = np.flatnonzero(res.placement == best.summary.placement)
    holes = [{"target": int(t), "hole": int(res.hole[t]), "best_metric": float(res.best_metric[t]),
              "q_best": [float(v) for v in res.metrics[res.primary].q_best[t]],
              "margins": {k: _num(v) for k, v in (res.margins[t] or {}).items()}} for t in idx]
    out.update(n_targets=best.summary.n_targets, joint_names=list(res.joint_names), targets=holes,
               runners_up=[_placement_entry(res, r, level) for r in ranked[1:6]])
    sign = 1.0 if out["better"] == "lower" else -1.0
    nominal = min(ranked, key=lambda r: (sign * r.summary.value, r.summary.placement))
    out["best_nominal"] = _placement_entry(res, nominal, level)  # the single best cell, for comparison
    tol = ", ".join(f"{x * 1e3:.0f}" for x in res.placement_tolerance())
    why = [f"of {len(ranked)} fully reachable placements, this one has the best worst value over its "
           f"neighbourhood (placements within ({tol}) mm in base x, y, z, i.e. a workpiece up to that "
           f"far off): {best.robust_value:.4g} (nominal {best.summary.value:.4g})"]
    if best.unreachable_neighbours or best.missing_neighbours:
        why.append(f"but {best.unreachable_neighbours} of its neighbours are not fully reachable and "
                   f"{best.missing_neighbours} lie outside the study (no placement has a complete, "
                   "fully reachable neighbourhood)")
    if nominal is not best:
        nb = nominal
        why.append(f"the best single placement, {nb.summary.placement} ({nb.summary.orientation_name} at "
                   f"x={nb.summary.xyz[0]:.3f} y={nb.summary.xyz[1]:.3f} m, nominal {nb.summary.value:.4g}), "
                   f"is not chosen: {nb.unreachable_neighbours} of its neighbours are not fully reachable, "
                   f"{nb.missing_neighbours} lie outside the study, worst reachable neighbour "
                   f"{nb.robust_value:.4g} (a smaller placement_tolerance in the study file weighs this "
                   f"trade-off differently)")
    if not best.margins_ok:
        why.append("its best configurations do not keep all required margins (no placement does): "
                   + ", ".join(f"{k} {_fmt_margin(k, best.margins.get(k))} < {_fmt_margin(k, v)}"
                               for k, v in need.items() if best.margins.get(k, np.inf) < v))
    else:
        why.append("its best configurations keep the required margins ("
                   + ", ".join(f"{k} >= {_fmt_margin(k, v)}" for k, v in need.items()) + ")")
    out["why"] = "; ".join(why)
    return out


def _fmt_margin(k: str, v) -> str:
    if v is None or not np.isfinite(v):
        return "unbounded"
    if k == "joint_limit":
        return f"{np.degrees(v):.1f} deg"
    if k == "clearance":
        return f"{v * 1e3:.1f} mm"
    return f"{v:.3g}"


def recommendation_text(rec: dict) -> str:
    """The recommendation in one line, with units and the verdict."""
    if rec["placement"] is None:
        return f"no recommended placement: {rec['reason']}"
    unit = "" if rec["unit"] == "dimensionless" else f" {rec['unit']}"
    verdict = ""
    if rec.get("within") is not None:
        req = "m <= 1" if rec["metric"] == "tolerance" else f"P >= {rec['required_probability']:g}"
        verdict = (f"; {'within' if rec['within'] else 'NOT within'} the requirement ({req}) nominally, "
                   f"{'within' if rec['robust_within'] else 'NOT within'} it over the neighbourhood")
    return (f"recommended placement {rec['placement']}: {rec['orientation_name']} at "
            f"x={rec['xyz'][0]:.3f} y={rec['xyz'][1]:.3f} z={rec['xyz'][2]:.3f} m "
            f"({rec['distance']:.3f} m from the base), {rec['aggregate']} hole "
            f"{rec['metric']} = {rec['value']:.4g}{unit} (robust: {rec['robust_value']:.4g}{unit} over "
            f"{len(rec['neighbours'])} neighbours) over {rec['n_targets']} targets{verdict}")


def _write(path: Path, text: str) -> None:
    from ..fileio import write_text

    write_text(path, text)  # a temporary file renamed into place; a link is replaced, not followed


def cell_boxes(res: StudyResults, placement: int | None = None) -> list[tuple[str, list, np.ndarray]]:
    """The cell's box obstacles ``(name, size (3,) m, T_base_box (4, 4))``: the study's obstacles
    and, for ``placement``, its source's workpiece obstacles moved with the vice (base frame)."""
    from ..geometry import pose_from_xyz_rpy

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


def figure_jobs(res: StudyResults) -> list[tuple[str, str, object, tuple, dict]]:
    """The report's figures as ``(file name, caption, function, args, kwargs)``: each function is
    pure (data in, a matplotlib Figure out), so they can be rendered in any order or in parallel."""
    from ..figures.study_maps import metric_comparison_figure, placement_heatmap_figure

    rec = res.recommended_placement()
    rp = None if rec is None else rec.placement
    jobs = []
    for m in res.metric_names:
        jobs.append((f"heatmap_{_safe(m)}.png", f"best {m} per placement",
                     placement_heatmap_figure, (res, m), {"recommended": rp}))
        if m == res.primary:  # the other extreme, as in thesis figure E.1
            jobs.append((f"heatmap_{_safe(m)}_worst.png",
                         f"worst {m} per placement (worst configuration found)",
                         placement_heatmap_figure, (res, m), {"which": "worst", "recommended": rp}))
    if len(res.metric_names) >= 2:
        jobs.append(("metric_comparison.png", "metric comparison (Spearman's rho)",
                     metric_comparison_figure, (res,), {}))
    return jobs


def _pose_job(res: StudyResults, rec: dict):
    """The recommended placement's picture job (None without a recommendation or a robot)."""
    if rec.get("placement") is None:
        return None
    from ..errors import StiffoptError
    from ..figures.study_maps import recommended_pose_figure

    try:
        robot = res.build_robot()
    except StiffoptError:  # robot files moved since the study ran: the report goes without it
        return None
    worst = max(rec["targets"], key=lambda h: h["best_metric"] if rec["better"] == "lower" else -h["best_metric"])
    targets = res.T_base_target[[h["target"] for h in rec["targets"]], :3, 3]
    title = (f"recommended placement {rec['placement']} ({rec['orientation_name']}): robot in the best "
             f"configuration of its limiting hole {worst['hole']} ({rec['metric']} = {worst['best_metric']:.4g})")
    return ("recommended_pose.png", title, recommended_pose_figure,
            (robot, worst["q_best"], cell_boxes(res, rec["placement"]), targets), {"title": title})


def recommended_program(res: StudyResults, rec: dict, program_dir: str | Path) -> tuple[dict, dict | None, list]:
    """The recommended placement's program and physical numbers (``docs/study.md``).

    Plans the placement ``rec["placement"]`` of the recommendation record as one drilling program
    (:func:`stiffopt.study.program.program_for_placement`), writes it to ``program_dir``
    (``OUT/recommended/``), checks it (:func:`~stiffopt.study.program.check_program`) and computes
    the physical numbers (:func:`stiffopt.study.physical.physical_summary`). It reads only the
    record's ``placement``, so it follows whatever rule chose it.

    Returns:
        ``(program, physical, figure jobs)``: ``program`` is the program's summary with
        ``files``, ``duration_s`` and ``check``, or ``{"skipped": reason}`` /
        ``{"error": message}`` (then no stale program is left in ``program_dir``); ``physical``
        is None without a program.
    """
    from ..errors import StiffoptError
    from .evaluate import factory_name, optimise_evaluator
    from .program import (
        check_program,
        program_for_placement,
        program_settings,
        remove_program,
        study_context,
        trajectory_rows,
        write_program,
    )

    def without(key: str, why: str):
        remove_program(program_dir)
        return {key: why}, None, []

    if rec.get("placement") is None:
        return without("skipped", "no recommended placement")
    try:
        st = program_settings(res)
    except ValueError as exc:  # pydantic: a stored program section this version does not accept
        return without("error", f"program: {exc}")
    if not st.enabled:
        return without("skipped", "program.enabled is false in the study file")
    ev = res.meta.extra.get("evaluator")
    if ev is not None and ev != factory_name(optimise_evaluator):
        return without("skipped", f"the results come from the evaluator {ev}, not the optimiser")
    if any(str(t.get("type")) == "path" for t in res.config.get("targets", []) or []):
        return without("skipped", "path targets are programs already (see the store's path records)")
    try:
        ctx = study_context(res)
        program = program_for_placement(res, int(rec["placement"]), settings=st, context=ctx)
    except StiffoptError as exc:
        return without("error", f"no program for placement {rec['placement']}: {exc}")
    from ..errors import OutputError

    try:
        files = write_program(program, program_dir)
    except OutputError as exc:  # e.g. a link or a file of the user's at recommended/: refused, said in the report
        return without("error", f"the program was not written: {exc}")
    pts, times = trajectory_rows(program)
    out = program.summary()
    out.update(files=[f.name for f in files], duration_s=float(times[-1]), points=len(pts),
               check=check_program(program, res.T_base_target), settings=st.model_dump())
    from .physical import physical_summary

    phys = physical_summary(res, program, ctx)
    from ..figures.program import hole_metric_figure, program_joints_figure

    robot = program.toolpath.robot
    Q = np.array([p.q for p in pts])
    jobs = [("program_joints.png",
             (f"the program of placement {program.placement}: joint angles against time "
              f"({len(program.targets)} holes, {times[-1]:.1f} s; grey = feed strokes)"),
             program_joints_figure, (times, Q, list(robot.joint_names), [p.hole for p in pts],
                                     [p.phase for p in pts], robot.lower, robot.upper), {}),
            ("program_metric.png",
             "tolerance metric m per hole: the program, each hole's own study optimum and the naive configuration",
             hole_metric_figure, ([h["hole"] for h in phys["holes"]], [h["program"]["m"] for h in phys["holes"]],
                                  [h["study_best_m"] for h in phys["holes"]], [h["naive"]["m"] for h in phys["holes"]]),
             {"metric": "tolerance m", "limit": 1.0})]
    if all(h["program"].get("m") is None for h in phys["holes"]):
        jobs = jobs[:1]  # no tolerance: no m to compare
    return out, phys, jobs


def write_report(results: StudyResults | str | Path, out_dir: str | Path | None = None, *,
                 workers: int | None = None, program_dir: str | Path | None = None) -> Path:
    """Write the report of a results folder; returns the path of ``index.html``.

    ``workers``: processes rendering the figures (default: all cores, at most one per figure;
    1 renders them in this process). The files do not depend on it. ``program_dir``: where the
    recommended placement's program goes (default ``OUT/recommended/``, see
    :func:`recommended_program`).
    """
    res = results if isinstance(results, StudyResults) else load_results(results)
    rep = Path(out_dir) if out_dir is not None else res.out_dir / REPORT_DIR
    from ..fileio import ensure_dir, save_figure

    ensure_dir(rep, "report folder")  # refuses a link or a file at report/
    rec = recommendation(res)
    from .program import PROGRAM_DIR

    prog, phys, prog_jobs = recommended_program(res, rec, program_dir if program_dir is not None
                                                else res.out_dir / PROGRAM_DIR)
    rec["program"] = prog
    rec["physical"] = phys
    jobs = figure_jobs(res)
    pose = _pose_job(res, rec)
    jobs = jobs + ([pose] if pose else []) + prog_jobs
    from ._render import render_figures

    render_figures(jobs, rep, workers=workers)
    images = [(name, caption) for name, caption, *_ in jobs]
    _write(rep / "recommended.json", json.dumps(_jsonable(rec), indent=2))
    rec_txt = recommendation_text(rec)
    _write(rep / "recommended.txt", rec_txt + "\n" + program_text(rec, res.out_dir))
    summ = summary_rows(res)
    seeding = _seeding_summary(res)
    reasons = res.reason_counts()
    _write(rep / "summary.json", json.dumps({"targets": res.n_targets, "done": int(res.done.sum()),
                                             "reach_fraction": res.reach_fraction, "metrics": summ,
                                             "unreachable_reasons": reasons,
                                             "seeding": seeding, "config_sha256": res.meta.config_sha256,
                                             "stiffopt_version": res.meta.stiffopt_version,
                                             "started_at": res.meta.started_at,
                                             "compliance": res.compliance_note or "given",
                                             "stiffness_model": res.stiffness_model,
                                             "unchecked_links": res.unchecked_links}, indent=2))
    _write(rep / "index.html", _html(res, images, rec, rec_txt, summ, seeding, reasons))
    return rep / "index.html"


def _jsonable(o):
    if isinstance(o, dict):
        return {k: _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, (float, np.floating)):
        return float(o) if np.isfinite(o) else None
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o


def _seeding_summary(res: StudyResults) -> dict | None:
    if not res.seeding:
        return None
    from .seeding import summarise_rows

    return summarise_rows(res.seeding)


def _html(res: StudyResults, images, rec: dict, rec_txt: str, summ, seeding, reasons) -> str:
    e = html.escape
    name = e(str(res.config.get("name", "study")))
    fmt = (lambda v: "-" if v is None else f"{v:.4g}")
    rows = "".join(
        f"<tr><td>{e(r['metric'])}{' (primary)' if r['metric'] == res.primary else ''}</td>"
        f"<td>{e(r['unit'])}</td><td>{e(r['better'])}</td><td>{r['reach_pct']:.1f}</td><td>{fmt(r['best'])}</td>"
        f"<td>{fmt(r['median'])}</td><td>{fmt(r['worst'])}</td>"
        f"<td>{_within_cell(r)}</td></tr>"
        for r in summ)
    pose_img = "".join(f'<figure><img src="{e(f)}" alt="{e(c)}"><figcaption>{e(c)}</figcaption></figure>'
                       for f, c in images if f == "recommended_pose.png")
    own = ("recommended_pose.png",) + PROGRAM_FIGURES
    imgs = "".join(f'<figure><img src="{e(f)}" alt="{e(c)}"><figcaption>{e(c)}</figcaption></figure>'
                   for f, c in images if f not in own)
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
    sm = res.stiffness_model
    note += (f"<p>Stiffness model: {e(sm['model'])}"
             + (f" (parameters given, hash {e(sm['parameters_hash'])})" if sm["parameters_given"] else " (no parameters)")
             + ".</p>")
    if res.compliance_note:
        note += f"<p><b>{e(res.compliance_note)}</b>: the metric values rank configurations and placements, they are not deflections of the real robot.</p>"
    reason_html = ""
    if reasons:
        reason_html = ("<h2>Unreachable targets by reason</h2><table><tr><th>reason</th><th>targets</th></tr>"
                       + "".join(f"<tr><td>{e(k)}</td><td>{v}</td></tr>" for k, v in reasons.items())
                       + "</table>")
    rec_html = f"<p><b>{e(rec_txt)}</b></p>"
    if rec.get("placement") is not None:
        unit = "" if rec["unit"] == "dimensionless" else " " + rec["unit"]
        rec_html += f"<p>Why: {e(rec['why'])}.</p>"
        rec_html += physical_html(rec) + program_html(rec, images, str(res.out_dir))
        mg = rec["margins"]
        need = rec["required_margins"]

        def m_cell(k):
            v = mg.get(k)
            return f"{_fmt_margin(k, v)} (required {_fmt_margin(k, need[k])})"

        rec_html += ("<p>Margins of the holes' best configurations (smallest): joint limit "
                     f"{e(m_cell('joint_limit'))}, singularity {e(m_cell('singularity'))}, clearance "
                     f"{e(m_cell('clearance'))}.</p>")
        jn = rec["joint_names"]
        head = "".join(f"<th>{e(j)} [deg]</th>" for j in jn)
        jrows = "".join(
            f"<tr><td>{h['hole']}</td><td>{h['best_metric']:.4g}</td>"
            + "".join(f"<td>{np.degrees(v):.1f}</td>" for v in h["q_best"]) + "</tr>" for h in rec["targets"])
        rec_html += (f"<h3>Best configuration per hole (each hole's own study optimum)</h3><table><tr><th>hole</th>"
                     f"<th>{e(rec['metric'])}{e(unit and ' [' + unit.strip() + ']')}</th>{head}</tr>{jrows}</table>")
        if rec["runners_up"]:
            rr = "".join(
                f"<tr><td>{r['placement']}</td><td>{e(r['orientation_name'])}</td>"
                f"<td>{r['xyz'][0]:.3f}, {r['xyz'][1]:.3f}, {r['xyz'][2]:.3f}</td><td>{r['value']:.4g}</td>"
                f"<td>{r['robust_value']:.4g}</td><td>{r['unreachable_neighbours']} / {r['missing_neighbours']}</td>"
                f"<td>{'yes' if r['margins_ok'] else 'no'}</td></tr>" for r in rec["runners_up"])
            rec_html += ("<h3>Runner-up placements</h3><table><tr><th>placement</th><th>orientation</th>"
                         "<th>x, y, z [m]</th><th>nominal</th><th>robust (worst neighbour)</th>"
                         "<th>unreachable / missing neighbours</th><th>margins kept</th></tr>" + rr + "</table>")
        rec_html += pose_img
        rec_html += tradeoff_html(rec)
    out = e(str(res.out_dir))
    ph = rec.get("physical")
    process_p = f"<p><b>{e(process_text(ph['process']))}</b></p>" if ph else ""
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>stiffopt study: {name}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}}
table{{border-collapse:collapse}}td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}
td:first-child,th:first-child{{text-align:left}}img{{max-width:100%}}figure{{margin:1.5em 0}}</style>
</head><body>
<h1>stiffopt study: {name}</h1>
<p>{res.n_targets} targets, {int(res.done.sum())} finished, {100 * res.reach_fraction:.1f} % reachable.
Config sha256 <code>{e(res.meta.config_sha256[:16])}</code>, stiffopt {e(res.meta.stiffopt_version)},
started {e(res.meta.started_at)}.</p>{process_p}{note}
<p>Per-target results: <a href="../results.csv">results.csv</a> (one row per target; <code>reached</code>,
<code>reason</code>, <code>within</code>, every metric's best and worst value). Interactive: <code>stiffopt view {out}</code>.</p>
<h2>Recommended placement</h2>{rec_html}<p>(<a href="recommended.json">recommended.json</a>)</p>
<h2>Summary</h2>
<table><tr><th>metric</th><th>unit</th><th>better</th><th>reach %</th><th>best</th><th>median</th><th>worst</th><th>meets the requirement</th></tr>
{rows}</table>
<p>The tolerance metric m (thesis eq. 3.11) is scaled to the tolerance: m &le; 1 means the deflection under
the process wrench stays within tolerance; for a Gaussian wrench P(m&sup2; &le; 1) (eq. C.24) must reach the required
probability ({required_level_text(res)}).</p>
{reason_html}
{seed_html}
<h2>Figures</h2>{imgs}
</body></html>
"""


def _within_cell(r: dict) -> str:
    if r["within"] is None:
        return "-"
    return f"{r['within']} of {r['reached']} ({html.escape(r['requirement'])})"


def required_level_text(res: StudyResults) -> str:
    from .export import required_level

    return f"{required_level(res):g}"


# ---------------------------------------------------------------------- record -> HTML sections
# Each reads the recommendation record only (recommended.json), so it keeps working whatever rule
# chose the placement.
def _n(v, fmt: str = ".4g", none: str = "-") -> str:
    return none if v is None else format(v, fmt)


def _vec(v, fmt: str = ".3g") -> str:
    return "(" + ", ".join(format(float(x), fmt) for x in v) + ")"


def process_text(proc: dict) -> str:
    """The process in one sentence with units (from ``physical.process`` of the record)."""
    t, w, tool = proc["tolerance"], proc["wrench"], proc["tool"]
    if t.get("type") == "cylinder":
        tol = (f"cylinder tolerance: radius {t['radius_mm']:.3g} mm, length {t['length_mm']:.3g} mm "
               f"(the tool axis within {t['radius_mm']:.3g} mm of the hole axis at the entry and at "
               f"{t['length_mm']:.3g} mm depth)")
    else:
        extra = ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in t.items()
                          if k not in ("type", "description"))
        tol = f"{t.get('type') or 'matrix'} tolerance" + (f": {extra}" if extra else "")
    std = w["std_force_N"]
    unc = (f", std {_vec(std)} N" if any(x > 0 for x in std) else "") + (
        f", mean moment {_vec(w['mean_moment_Nm'])} N m" if any(abs(x) > 0 for x in w["mean_moment_Nm"]) else "")
    return (f"Process: {tol}; wrench {w.get('type') or ''} mean force {_vec(w['mean_force_N'])} N "
            f"(|F| = {w['force_magnitude_N']:.3g} N){unc}; tool offset (TCP in the flange frame) "
            f"{_vec(tool['xyz_mm'])} mm, rpy {_vec(tool['rpy_deg'])} deg. All at the TCP in TCP axes "
            "(z = drill axis).")


def program_text(rec: dict, results_dir="OUT") -> str:
    """The process, the limiting hole's deflection and the program in a few lines (for
    ``recommended.txt`` and the end of ``stiffopt study``); "" without a recommendation."""
    ph, prog = rec.get("physical"), rec.get("program") or {}
    lines = []
    if ph:
        lines.append(process_text(ph["process"]))
        holes = [h for h in ph["holes"] if h["program"].get("m") is not None]
        if holes:
            w = max(holes, key=lambda h: h["program"]["m"])
            p = w["program"]
            eps = ph["process"]["tolerance"].get("radius_mm")
            depth = (f", {p['radial_depth_um']:.0f} um at {ph['process']['tolerance']['length_mm']:g} mm depth"
                     if p.get("radial_depth_um") is not None else "")
            tol = f" (tolerance radius {eps * 1e3:.0f} um)" if eps is not None else ""
            em = f", E[m^2] = {p['expected_m2']:.3g}" if p.get("expected_m2") is not None else ""
            gain = (f"; naive configuration (IK nearest home) m = {w['naive']['m']:.4g}, gain {w['gain']:.3g}"
                    if w.get("gain") is not None else "")
            lines.append(f"limiting hole {w['hole']}: m = {p['m']:.4g}{em}; predicted deflection under the mean "
                         f"wrench (TCP axes) {p['radial_entry_um']:.0f} um radial at the entry{depth}{tol}, "
                         f"{p['axial_um']:.0f} um axial{gain}")
    if "error" in prog or "skipped" in prog:
        lines.append(f"no program: {prog.get('error') or prog.get('skipped')}")
    elif prog:
        ck = prog["check"]
        lines.append(f"program: {results_dir}/{PROGRAM_DIR_NAME}/ ({len(prog['holes'])} holes, "
                     + ("one continuous motion" if prog["continuous"] else
                        f"{len(prog['reconfigurations'])} RECONFIGURATION(S)")
                     + f", {prog['duration_s']:.1f} s, joint steps <= {np.degrees(ck['max_joint_step_rad']):.1f} deg "
                     f"(limit {np.degrees(prog['step_limit_rad']):.1f} deg), check "
                     f"{'passed' if ck['ok'] else 'FAILED'}); play it: stiffopt view {results_dir}/{PROGRAM_DIR_NAME}")
    return "".join(line + "\n" for line in lines)


def physical_html(rec: dict) -> str:
    """The process and, per hole, the predicted deflection (um) next to the tolerance, E[m^2] and
    the naive configuration's values and gain (record key ``physical``)."""
    e = html.escape
    ph = rec.get("physical")
    prog = rec.get("program") or {}
    if not ph:
        why = prog.get("error") or prog.get("skipped") or "not computed"
        return f"<h3>Process and deflections</h3><p>No deflections: {e(str(why))}.</p>"
    proc = ph["process"]
    out = "<h3>Predicted deflection per hole (the program's configurations)</h3>"
    t = proc["tolerance"]
    eps = t.get("radius_mm")
    cyl = t.get("type") == "cylinder"
    head = ("<tr><th>hole</th><th>m (program)</th><th>E[m&sup2;] (program)</th>"
            "<th>radial at entry [&micro;m]</th>" + ("<th>radial at depth l [&micro;m]</th>" if cyl else "")
            + "<th>axial [&micro;m]</th>" + ("<th>tolerance radius [&micro;m]</th>" if eps is not None else "")
            + "<th>feed point [mm]</th><th>m (hole's own optimum)</th><th>m (naive)</th>"
            "<th>naive radial at entry [&micro;m]</th><th>gain m(naive) / m(program)</th></tr>")
    rows = ""
    for h in ph["holes"]:
        p, nv = h["program"], h["naive"]
        ok = p.get("m") is None or p["m"] <= 1.0
        style = "" if ok else ' style="color:#b00"'
        rows += (f"<tr{style}><td>{h['hole']}</td><td>{_n(p.get('m'))}</td><td>{_n(p.get('expected_m2'))}</td>"
                 f"<td>{_n(p.get('radial_entry_um'), '.1f')}</td>"
                 + (f"<td>{_n(p.get('radial_depth_um'), '.1f')}</td>" if cyl else "")
                 + f"<td>{_n(p.get('axial_um'), '.1f')}</td>"
                 + (f"<td>{eps * 1e3:.0f}</td>" if eps is not None else "")
                 + f"<td>{_n(p.get('offset_mm'), '.1f')}</td><td>{_n(h['study_best_m'])}</td>"
                 f"<td>{_n(nv.get('m'))}{' (' + e(nv['error']) + ')' if nv.get('error') else ''}"
                 f"{' (stroke not feasible from it: ' + e(nv.get('reason') or '') + ')' if nv.get('feasible') is False else ''}</td>"
                 f"<td>{_n(nv.get('radial_entry_um'), '.1f')}</td><td>{_n(h.get('gain'), '.3g')}</td></tr>")
    wst = ph["worst"]
    out += f"<table>{head}{rows}</table>"
    note = ("Red: m &gt; 1, outside the tolerance. Deflection dX = C<sub>x</sub> w of the drill tip under the mean process wrench, C<sub>x</sub> "
            "at the TCP in TCP axes (z = drill axis): <i>radial</i> = across the hole axis, <i>axial</i> = "
            "along it (+ into the material), at the feed point with the largest m (offset from the entry, "
            "+ into the material).")
    if cyl:
        note += (" The cylinder tolerance limits the tool axis' radial displacement at the entry and at depth "
                 f"l = {t['length_mm']:.3g} mm together: m = &radic;(radial<sub>entry</sub>&sup2; + "
                 f"radial<sub>depth</sub>&sup2;) / {t['radius_mm'] * 1e3:.0f} &micro;m, m &le; 1 is within "
                 "tolerance; it does not limit the axial displacement.")
    note += (" E[m&sup2;] is the expected squared tolerance metric over the wrench distribution (thesis eq. C.25, "
             "the <code>expected_tolerance</code> metric). The naive configuration of a hole is the IK solution "
             f"nearest the home configuration ({e(ph['home_q_source'])}: "
             f"{e(_vec(np.degrees(ph['home_q_rad']), '.1f'))} deg); gain = m(naive) / m(program), "
             "&gt; 1 where the program is better (docs/study.md).")
    out += f"<p>{note}</p>"
    out += (f"<p><b>Worst hole: m = {_n(wst['program_m'])} with the program"
            f" (each hole's own optimum: {_n(wst['study_best_m'])}), {_n(wst['naive_m'])} with the naive "
            f"configurations: gain {_n(wst['gain'], '.3g')}.</b></p>")
    return out


def program_html(rec: dict, images, results_dir: str = "OUT") -> str:
    """The program section: what it is, where its files are, its check, its figures."""
    e = html.escape
    prog = rec.get("program") or {}
    if "error" in prog or "skipped" in prog:
        return ('<h3>Program</h3><p><b style="color:#b00">No program written: '
                f"{e(str(prog.get('error') or prog.get('skipped')))}.</b></p>")
    if not prog:
        return ""
    ck = prog["check"]
    st = prog["settings"]
    verdict = "<b>passed</b>" if ck["ok"] else '<b style="color:#b00">FAILED</b>'
    cont = ("one continuous motion" if prog["continuous"] else
            f'<b style="color:#b00">{len(prog["reconfigurations"])} reconfiguration(s): '
            + e("; ".join(f"after hole {r.get('after')}: {r.get('reason')}" for r in prog["reconfigurations"]))
            + "</b>")
    files = ", ".join(f'<a href="../{PROGRAM_DIR_NAME}/{e(f)}">{e(f)}</a>' for f in prog["files"])
    out = (f"<h3>Program: the holes as one drilling sequence</h3><p>Holes {e(str(prog['holes']))} in this order, "
           f"{cont}: per hole the approach down the drill axis from {st['retract'] * 1e3:.0f} mm above, the feed "
           f"stroke and the retract; between holes a straight joint-space transfer. Largest joint step between "
           f"consecutive points {np.degrees(ck['max_joint_step_rad']):.2f} deg (limit "
           f"{np.degrees(prog['step_limit_rad']):.2f} deg = max_joint_step {prog['step_limit_rad']:g} rad); "
           f"{prog['points']} points, {prog['duration_s']:.1f} s (feed {st['feed_rate'] * 1e3:.0f} mm/s, joints "
           f"at most {st['velocity_scale']:g} of their URDF velocity limits). Worst hole {e(prog['metric_name'])} "
           f"= {prog['objective']:.4g}.</p>"
           f"<p>Check against the study's targets: TCP position error at most {ck['position_error_max_m']:.1e} m, "
           f"tool axis error at most {ck['axis_error_max_rad']:.1e} rad over every point; "
           f"{'within' if ck['within_joint_limits'] else '<b>outside</b>'} the joint limits (closest "
           f"{np.degrees(ck['joint_limit_margin_min_rad']):.1f} deg); "
           f"{verdict}.</p>"
           f"<p>Files: {files} (<code>trajectory.csv</code>: every point with its phase, time, TCP and joints; "
           f"<code>joint_trajectory.yaml</code>: ROS trajectory_msgs/JointTrajectory). Play it: "
           f"<code>stiffopt view {e(str(results_dir))}/{PROGRAM_DIR_NAME}</code>.</p>")
    jn = rec.get("joint_names") or [f"q{j + 1}" for j in range(len(prog["q_rad"][0]))]
    head = "".join(f"<th>{e(j)} [deg]</th>" for j in jn)
    jrows = "".join(f"<tr><td>{h}</td><td>{m:.4g}</td>" + "".join(f"<td>{np.degrees(v):.1f}</td>" for v in q) + "</tr>"
                    for h, m, q in zip(prog["holes"], prog["metric_per_hole"], prog["q_rad"]))
    out += (f"<table><tr><th>hole</th><th>{e(prog['metric_name'])}</th>{head}</tr>{jrows}</table>"
            "<p>The program's configuration at each hole's entry point (one IK branch; the per-hole optima "
            "below are each hole's own and need not be).</p>")
    out += "".join(f'<figure><img src="{e(f)}" alt="{e(c)}"><figcaption>{e(c)}</figcaption></figure>'
                   for f, c in images if f in PROGRAM_FIGURES)
    return out


def tradeoff_html(rec: dict) -> str:
    """The margin trade-off (issue 22 item 1): the best value without the margins next to the best
    with them, from the record's ``margin_tradeoff`` when the recommendation provides it."""
    e = html.escape
    t = rec.get("margin_tradeoff")
    if not t:
        return ("<h3>Margin trade-off</h3><p>The best value without the margins next to the best with them: "
                "not provided by this recommendation record (field <code>margin_tradeoff</code>).</p>")
    if isinstance(t, dict) and isinstance(t.get("with_margins"), dict) and isinstance(t.get("without_margins"), dict):
        metric = e(str(rec.get("metric", "value")))
        rows = ""
        for label, key in (("with the margins (the recommendation)", "with_margins"),
                           ("without the margins", "without_margins")):
            d = t[key]
            req = d.get("required") or {}
            got = d.get("margins") or {}
            rows += (f"<tr><td>{label}</td><td>{_n(d.get('value'))}</td><td>"
                     + e(", ".join(f"{k} {_fmt_margin(k, v)}" for k, v in req.items())) + "</td><td>"
                     + e(", ".join(f"{k} {_fmt_margin(k, got.get(k))}" for k in req)) + "</td></tr>")
        return ("<h3>Margin trade-off</h3><p>The recommended placement's holes optimised with and without the "
                "margins (thesis 7.7: optima on a joint limit or near a singularity make motion planning fail):</p>"
                f"<table><tr><th>holes optimised</th><th>worst hole {metric}</th><th>required margins</th>"
                f"<th>smallest margins kept</th></tr>{rows}</table>")
    if isinstance(t, dict):
        rows = "".join(f"<tr><td>{e(str(k))}</td><td>{e(_fmt_any(v))}</td></tr>" for k, v in t.items())
        return f"<h3>Margin trade-off</h3><table>{rows}</table>"
    return f"<h3>Margin trade-off</h3><p>{e(str(t))}</p>"


def _fmt_any(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return ", ".join(f"{k} {_fmt_any(x)}" for k, x in v.items())
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt_any(x) for x in v) + "]"
    return str(v)


PROGRAM_DIR_NAME = "recommended"
