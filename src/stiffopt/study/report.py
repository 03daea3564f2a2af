"""The report folder ``DIR/report/``: heat maps, metric comparison, recommended placement, HTML.

Files: ``heatmap_<metric>.png`` (one per metric; the primary first; plus
``heatmap_<primary>_worst.png`` for the worst configurations), ``metric_comparison.png``
(when there are two or more metrics), ``recommended.json`` and ``recommended.txt`` (the fully
reachable placement with the best aggregated primary metric), ``summary.json`` and ``index.html``.
Everything is written under the results folder only.
"""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from ..config import ProcessSpec, RobotSpec
from ..errors import OutputError, StiffoptError
from ..fileio import ensure_dir, json_dumps, write_text
from ..gravity import compensate, process_wrench
from ._render import render_figures
from .evaluate import factory_name, optimise_evaluator
from .export import metric_unit, required_level, summary_rows
from .outputs import CSV_NAME, FIXED_NAMES, REPORT_DIR, adopt_legacy, check_outputs  # noqa: F401  (re-exported)
from .physical import physical_summary
from .program import (
    PROGRAM_DIR,
    check_program,
    program_for_placement,
    program_settings,
    remove_program,
    study_context,
    trajectory_rows,
    write_program,
)
from .recommend import _sig
from .results import StudyResults, cell_boxes, load_results  # noqa: F401  (cell_boxes re-exported)
from .seeding import summarise_rows

__all__ = ["write_report", "REPORT_DIR", "recommendation", "recommendation_text", "recommended_program"]

PROGRAM_FIGURES = ("program_joints.png", "program_metric.png")


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def _num(v):
    """JSON-safe float (inf/NaN -> None)."""
    return float(v) if v is not None and np.isfinite(v) else None


def _placement_entry(res: StudyResults, r, level: float) -> dict:
    """A ranked placement as JSON data (see :func:`recommendation`)."""
    p = r.summary
    pl = next(q for q in res.placements if q["placement"] == p.placement)
    out = {"placement": p.placement, "source": p.source, "position": p.position,
           "orientation": p.orientation, "orientation_name": p.orientation_name,
           "xyz": [float(x) for x in p.xyz], "distance": p.distance,
           "T_base_vice": np.asarray(pl["T_base_frame"], float).tolist(),
           "value": r.value, "within": r.within, "tested": r.tested,
           "robust_value": _num(r.robust_value) if r.tested else None,
           "robust_within": r.robust_within,
           "p95": _num(r.robust.p95) if r.tested else None,
           "n_samples": len(r.robust.samples) if r.tested else 0,
           "n_within": r.robust.n_within if r.tested else None,
           "margins": {k: _num(x) for k, x in r.margins.items()},
           "margin_score": _num(r.margin_score),
           "grid_screen": {"value": _num(r.screen_value), "unreachable_neighbours": r.screen_unreachable}}
    return out


def _holes(res: StudyResults, r) -> list[dict]:
    """Per hole of a ranked placement: its target pose and the optimal configuration (the study's
    own, or re-optimised under changed margins)."""
    idx = np.flatnonzero(res.placement == r.summary.placement)
    m = res.metrics[res.primary]
    out = []
    for j, t in enumerate(idx):
        h = r.robust.nominal_holes[j] if r.tested else None
        q = h.q if h is not None else [float(v) for v in m.q_best[t]]
        val = h.value if h is not None else float(m.best[t])
        mg = h.margins if h is not None else (res.margins[t] or {})
        out.append({"target": int(t), "hole": int(res.hole[t]), "best_metric": val,
                    "T_base_target": res.T_base_target[t].tolist(), "q_best": [float(v) for v in q],
                    "margins": {k: _num(v) for k, v in (mg or {}).items()},
                    "metrics": {n: _num(res.metrics[n].best[t]) for n in res.metric_names}})
    return out


def recommendation(res: StudyResults, rset=None) -> dict:
    """The recommended placement as JSON data (``placement: None`` when none is fully reachable).

    ``rset``: a :class:`~stiffopt.study.recommend.RecommendationSet` (default: the one the store
    holds, :meth:`StudyResults.recommendation_set`).

    Keys: ``metric``, ``unit``, ``better``, ``aggregate``, ``placement_tolerance`` (``xyz`` m,
    ``rpy_deg`` deg, per base axis), ``robust`` (the test's settings), ``required_margins`` (the
    search's constraints: ``joint_limit`` rad, ``singularity``, ``clearance`` m); the placement
    (``placement``, ``source``, ``position``, ``orientation``, ``orientation_name``, ``xyz`` (m, base
    frame), ``distance`` (m), ``T_base_vice`` (4, 4, base frame)); ``value`` (nominal aggregated
    value), ``within``, ``robust_value`` (worst over the nominal pose and the misplacement samples),
    ``p95``, ``robust_within``, ``n_samples``, ``n_within``, ``misplacements`` (every sample: the
    misplacement ``[dx dy dz m, droll dpitch dyaw rad]`` and its value), ``margins`` (smallest over
    the holes' optima), ``sample_margins`` (smallest over every sample's optima), ``targets`` (per
    hole: ``T_base_target``, ``q_best`` rad, value, margins, every metric's best), ``runners_up``,
    ``best_nominal``, ``margin_tradeoff`` (best value with and without the margins),
    ``refined`` (the continuous placement refinement), ``rule`` (the deciding rule) and ``why``.
    """
    level = required_level(res)
    rset = rset if rset is not None else res.recommendation_set()
    ranked = rset.ranked
    st = rset.settings
    out: dict = {"metric": res.primary, "unit": metric_unit(res.primary),
                 "better": res.metrics[res.primary].better,
                 "aggregate": res.config.get("aggregate", "worst"),
                 "placement_tolerance": {"xyz": st.xyz, "rpy_deg": float(np.degrees(st.rpy))},
                 "robust": st.describe(), "required_probability": level,
                 "required_margins": ranked[0].required_margins if ranked else None,
                 "joint_names": list(res.joint_names)}
    if not ranked:
        out.update(placement=None, reason="no placement has all of its targets reachable",
                   runners_up=[], why="no placement has all of its targets reachable", rule=None)
        return out
    best = ranked[0]
    out.update(_placement_entry(res, best, level))
    if best.tested:
        out["misplacements"] = [{"misplacement": [float(x) for x in smp.misplacement], "value": _num(smp.value),
                                 "reached": smp.reached} for smp in best.robust.samples]
        out["sample_margins"] = {k: _num(v) for k, v in best.robust.sample_margins.items()}
    out.update(n_targets=best.summary.n_targets, targets=_holes(res, best),
               runners_up=[_placement_entry(res, r, level) for r in ranked[1:6]],
               tested=sum(1 for r in ranked if r.tested), fully_reachable=len(ranked),
               test_note=rset.note, margin_tradeoff=rset.tradeoff, refined=rset.refined)
    sign = 1.0 if out["better"] == "lower" else -1.0
    nominal = min(ranked, key=lambda r: (sign * r.summary.value, r.summary.placement))
    out["best_nominal"] = _placement_entry(res, nominal, level)
    out["rule"], out["why"] = _why(res, ranked, nominal, rset)
    return out


def gravity_at_recommendation(res: StudyResults, rec: dict) -> dict | None:
    """The gravity sag of the arm and its payload at the recommended placement (each hole's best
    configuration; VJM first order, TCP point, base axes) and, with the study's ``compensate:``
    section, the commanded joints; None without a recommendation. ``computed: False`` with a
    ``reason`` when the robot has no link inertials or its files are gone."""
    if rec.get("placement") is None:
        return None
    try:
        robot = RobotSpec.model_validate(res.config.get("robot", {})).build(res.meta.extra.get("base_dir"),
                                                                            geometry=False)
    except StiffoptError as exc:
        return {"computed": False, "reason": f"the robot could not be loaded: {exc}"}
    if not robot.has_inertials:
        return {"computed": False, "reason": f"{robot.name} has no link inertials (give <inertial> in its description)"}
    Q = np.array([h["q_best"] for h in rec["targets"]], float)
    dX = robot.gravity_deflection(Q, check=False)
    pos, rot = np.linalg.norm(dX[:, :3], axis=1), np.linalg.norm(dX[:, 3:], axis=1)
    k = int(np.argmax(pos))
    out = {"computed": True, "model": "VJM first order: dX_g = J C_q (-g(q)) at each hole's best configuration",
           "point": "tcp", "axes": "base", "gravity": robot.gravity.tolist(), "gravity_unit": "m/s^2",
           "payload": None if robot.payload is None else robot.payload.describe(),
           "max_sag_um": float(pos[k] * 1e6), "max_sag_urad": float(rot.max() * 1e6),
           "limiting_hole": int(rec["targets"][k]["hole"]),
           "targets": [{"target": h["target"], "hole": h["hole"], "sag": dX[i].tolist(), "sag_um": float(pos[i] * 1e6),
                        "sag_urad": float(rot[i] * 1e6)} for i, h in enumerate(rec["targets"])]}
    comp = res.config.get("compensate") or {}
    if comp.get("gravity") or comp.get("process"):
        F = process_wrench(ProcessSpec.model_validate(res.config["process"]).build()) if comp.get("process") else None
        c = compensate(robot, Q, F, gravity=bool(comp.get("gravity")), wrench_axes="tcp")
        out["compensation"] = c.describe()
        for i, t in enumerate(out["targets"]):
            t["q_command"] = c.q_command[i].tolist()
    return out


def gravity_text(g: dict | None) -> str:
    """The gravity section in one line ("" without a recommendation)."""
    if g is None:
        return ""
    if not g["computed"]:
        return f"gravity sag not computed: {g['reason']}"
    pl = g["payload"]
    line = (f"gravity sag at the recommended placement: up to {g['max_sag_um']:.0f} um and "
            f"{g['max_sag_urad']:.0f} urad (hole {g['limiting_hole']}; TCP, base axes; payload "
            + ("none" if pl is None else f"{pl['mass']:g} kg") + ")")
    c = g.get("compensation")
    if c is not None:
        line += (f"; compensated ({'+'.join(k for k in ('gravity', 'process') if c[k])}): residual "
                 f"{c['max_residual_position'] * 1e6:.2g} um, commands in recommended.json")
    else:
        line += "; not compensated (compensate: {gravity: true} in the study file gives the commanded joints)"
    return line


def _place(r) -> str:
    s = r.summary
    return f"{s.placement} ({s.orientation_name} at x={s.xyz[0]:.3f} y={s.xyz[1]:.3f} m)"


def _robust_words(r) -> str:
    if not r.tested:
        return f"not tested (nominal {r.value:.4g})"
    rb = r.robust
    return (f"worst {rb.robust_value:.4g} over the nominal pose and {len(rb.samples)} misplacements, "
            f"{rb.n_within} of {len(rb.samples)} within, p95 {rb.p95:.4g}, nominal {rb.nominal:.4g}")


def _why(res: StudyResults, ranked, nominal, rset) -> tuple[str, str]:
    """(the deciding rule, the choice in words with the numbers)."""
    best = ranked[0]
    st = rset.settings
    tol = f"+-{st.xyz * 1e3:g} mm and +-{np.degrees(st.rpy):g} deg per axis"
    n_tested = sum(1 for r in ranked if r.tested)
    why = []
    if not best.tested:
        rule = "nominal value (no placement tested)"
        why.append(f"no placement's misplacement test is stored; {_place(best)} has the best nominal value "
                   f"{best.value:.4g} (run 'stiffopt recommend OUT' to test)")
        return rule, "; ".join(why)
    head = (f"{_place(best)}: {_robust_words(best)} (misplacements up to {tol}, every hole re-optimised "
            f"at each; {n_tested} of {len(ranked)} fully reachable placements tested)")
    nxt = ranked[1] if len(ranked) > 1 else None
    if nxt is None or not nxt.tested:
        rule = "only tested placement" if nxt is None or n_tested == 1 else "robust value"
        why.append(head)
    else:
        a, b = best.key(), nxt.key()
        if a[1] != b[1]:
            rule = "robustly within tolerance first"
            why.append(f"rule 1 (robustly within tolerance first): {head}; the runner-up {_place(nxt)} is not "
                       f"robustly within: {_robust_words(nxt)}")
        elif a[2] != b[2]:
            rule = "robust value"
            why.append(f"rule 2 (robust value, both {'robustly within' if best.robust_within else 'out of tolerance'}): "
                       f"{head}; the runner-up {_place(nxt)}: {_robust_words(nxt)}")
        elif a[3] != b[3]:
            rule = "margins"
            why.append(f"rule 3 (margins; robust values equal to 3 digits, {_sig(best.robust_value):.3g}): {head}; its "
                       f"smallest margin is {best.margin_score:.3g} x the required one, the runner-up {_place(nxt)}'s "
                       f"{nxt.margin_score:.3g} x")
        else:
            rule = "nominal value"
            why.append(f"rule 4 (nominal value; robust values and margins equal): {head}; the runner-up "
                       f"{_place(nxt)}: nominal {nxt.value:.4g}")
    if best.robust_within is False:
        why.append("no tested placement is robustly within tolerance" + (f" ({rset.note})" if rset.note else ""))
    if nominal is not best:
        why.append(f"the best nominal placement, {_place(nominal)}, is not chosen: {_robust_words(nominal)}")
    need = best.required_margins
    why.append("its holes' optima keep the search's margins (constraints of every optimum: "
               + ", ".join(f"{k} >= {_fmt_margin(k, v)}" for k, v in need.items())
               + "; smallest here: " + ", ".join(f"{k} {_fmt_margin(k, best.margins.get(k))}" for k in need) + ")")
    return rule, "; ".join(why)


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
    tol = rec["placement_tolerance"]
    if rec.get("within") is not None:
        req = "m <= 1" if rec["metric"] == "tolerance" else f"P >= {rec['required_probability']:g}"
        verdict = f"; {'within' if rec['within'] else 'NOT within'} the requirement ({req}) nominally"
        if rec.get("robust_within") is not None:
            verdict += (f", {'robustly within' if rec['robust_within'] else 'NOT robustly within'} it "
                        f"({rec['n_within']} of {rec['n_samples']} misplacements within)")
    robust = (f" (robust: {rec['robust_value']:.4g}{unit}, p95 {rec['p95']:.4g}{unit}, over {rec['n_samples']} "
              f"misplacements up to +-{tol['xyz'] * 1e3:g} mm / +-{tol['rpy_deg']:g} deg)"
              if rec.get("robust_value") is not None else " (misplacement test not stored)")
    return (f"recommended placement {rec['placement']}: {rec['orientation_name']} at "
            f"x={rec['xyz'][0]:.3f} y={rec['xyz'][1]:.3f} z={rec['xyz'][2]:.3f} m "
            f"({rec['distance']:.3f} m from the base), {rec['aggregate']} hole "
            f"{rec['metric']} = {rec['value']:.4g}{unit}{robust} over {rec['n_targets']} targets{verdict}")


def _write(path: Path, text: str) -> None:
    # a temporary file renamed into place; a link is replaced, not followed; a file stiffopt did
    # not write is refused
    write_text(path, text, owned=True)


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
    try:
        files = write_program(program, program_dir)
    except OutputError as exc:  # e.g. a link or a file of the user's at recommended/: refused, said in the report
        return without("error", f"the program was not written: {exc}")
    pts, times = trajectory_rows(program)
    out = program.summary()
    out.update(files=[f.name for f in files], duration_s=float(times[-1]), points=len(pts),
               check=check_program(program, res.T_base_target), settings=st.model_dump())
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
    if out_dir is None:
        adopt_legacy(res.out_dir)  # a folder from before manifests: its report is stiffopt's
    ensure_dir(rep, "report folder")  # refuses a link or a file at report/
    rec = recommendation(res)
    prog, phys, prog_jobs = recommended_program(res, rec, program_dir if program_dir is not None
                                                else res.out_dir / PROGRAM_DIR)
    rec["program"] = prog
    rec["physical"] = phys
    grav = gravity_at_recommendation(res, rec)
    if grav is not None:
        rec["gravity"] = grav
    jobs = figure_jobs(res)
    pose = _pose_job(res, rec)
    jobs = jobs + ([pose] if pose else []) + prog_jobs
    render_figures(jobs, rep, workers=workers)
    images = [(name, caption) for name, caption, *_ in jobs]
    _write(rep / "recommended.json", json_dumps(rec, indent=2))
    rec_txt = recommendation_text(rec)
    gtxt = gravity_text(grav)
    _write(rep / "recommended.txt", rec_txt + "\n" + program_text(rec, res.out_dir) + (gtxt + "\n" if gtxt else ""))
    summ = summary_rows(res)
    seeding = _seeding_summary(res)
    reasons = res.reason_counts()
    _write(rep / "summary.json", json_dumps({"targets": res.n_targets, "done": int(res.done.sum()),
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


def _seeding_summary(res: StudyResults) -> dict | None:
    if not res.seeding:
        return None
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

        rec_html += ("<p>Margins of the holes' best configurations (smallest; the required ones are the search's constraints): joint limit "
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
            fm = (lambda v: "-" if v is None else f"{v:.4g}")
            rr = "".join(
                f"<tr><td>{r['placement']}</td><td>{e(r['orientation_name'])}</td>"
                f"<td>{r['xyz'][0]:.3f}, {r['xyz'][1]:.3f}, {r['xyz'][2]:.3f}</td><td>{r['value']:.4g}</td>"
                f"<td>{fm(r['robust_value'])}</td><td>{fm(r['p95'])}</td>"
                f"<td>{'-' if r['robust_within'] is None else ('yes' if r['robust_within'] else 'no')}"
                f"{'' if not r['tested'] else ' (' + str(r['n_within']) + '/' + str(r['n_samples']) + ')'}</td></tr>"
                for r in rec["runners_up"])
            rec_html += ("<h3>Runner-up placements</h3><table><tr><th>placement</th><th>orientation</th>"
                         "<th>x, y, z [m]</th><th>nominal</th><th>robust (worst misplacement)</th><th>p95</th>"
                         "<th>robustly within (samples within)</th></tr>" + rr + "</table>")
        tr = rec.get("margin_tradeoff")
        if tr and tr["without_margins"]["value"] is not None:
            rec_html += (f"<p>Margin trade-off at this placement: best {e(rec['metric'])} "
                         f"{tr['with_margins']['value']:.4g} with the margins, "
                         f"{tr['without_margins']['value']:.4g} without them (joint limit "
                         f"{_fmt_margin('joint_limit', tr['without_margins']['required']['joint_limit'])}, no clearance).</p>")
        rf = rec.get("refined")
        if rf and rf.get("best") and rf["best"].get("robust_value") is not None:
            b = rf["best"]
            rec_html += (f"<p>Continuous refinement ({e(rf['method'])}, {b['evaluations']} evaluations): "
                         f"placement {b['placement']} moved by ({b['dxyz'][0] * 1e3:.1f}, {b['dxyz'][1] * 1e3:.1f}, "
                         f"{b['dxyz'][2] * 1e3:.1f}) mm and {b['dyaw_deg']:.2f} deg yaw: robust value "
                         f"{b['robust_value']:.4g} (grid cell {b['grid_robust_value']:.4g}).</p>")
        rec_html += pose_img
        rec_html += tradeoff_html(rec)
    out = e(str(res.out_dir))
    ph = rec.get("physical")
    process_p = f"<p><b>{e(process_text(ph['process']))}</b></p>" if ph else ""
    gtxt = gravity_text(rec.get("gravity"))
    grav_html = f"<p>{e(gtxt)}</p>" if gtxt else ""
    unc_html = _uncertainty_html(res)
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
<code>reason</code>, <code>within</code>, every metric's best and worst value). Interactive: <code>stiffopt view {out}</code>.</p>{unc_html}
<h2>Recommended placement</h2>{rec_html}<p>(<a href="recommended.json">recommended.json</a>)</p>{grav_html}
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


def _uncertainty_html(res) -> str:
    """One paragraph on the compliance uncertainty (robot compliances with a covariance): the least
    P(within) and the largest E[m^2] over the targets' best configurations, nominal and with it."""
    u = res.compliance_uncertainty
    if u is None:
        return ""

    def ext(key, fn):
        v = u[key][np.isfinite(u[key])]
        return f"{fn(v):.4g}" if v.size else "-"

    return ("<p>Joint-compliance uncertainty (the identification covariance of the compliance file) at each "
            "target's best configuration: lowest P(m&sup2; &le; 1) "
            f"{ext('probability_within', np.min)} nominal, "
            f"{ext('probability_within_with_compliance_uncertainty', np.min)} with the uncertainty; highest "
            f"E[m&sup2;] {ext('expected_tolerance', np.max)} nominal, "
            f"{ext('expected_tolerance_with_compliance_uncertainty', np.max)} with it (per target: the "
            "<code>best_probability_within*</code> and <code>best_expected_tolerance*</code> columns of "
            "results.csv).</p>")


def _within_cell(r: dict) -> str:
    if r["within"] is None:
        return "-"
    return f"{r['within']} of {r['reached']} ({html.escape(r['requirement'])})"


def required_level_text(res: StudyResults) -> str:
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
