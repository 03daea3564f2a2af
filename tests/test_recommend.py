"""The recommendation (issue 22): margins as search constraints, the misplacement test (robust
value = worst over re-optimised misplacements), the ranking rule and its `why`, resuming with a new
placement_tolerance, `stiffopt recommend`, and collision pairs the robot stands in."""

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from stiffopt.study import load_results, run_study, study_from_dict, write_report
from stiffopt.study.evaluate import Job, synthetic_evaluator
from stiffopt.study.robust import misplaced, misplacement_samples

ROOT = Path(__file__).resolve().parents[1]

PROCESS = {"tolerance": {"type": "cylinder", "radius": 5e-4, "length": 5e-3},
           "wrench": {"type": "fixed", "force": [0, 0, -50]}}
GRID = {
    "name": "robust", "seed": 1, "process": PROCESS, "metrics": ["tolerance"],
    "targets": [{"type": "workpiece", "holes": {"count": 2, "spacing": 0.01},
                 "positions": {"x": {"start": 0.1, "stop": 0.9, "step": 0.1},
                               "y": {"start": 0.0, "stop": 0.8, "step": 0.1}},
                 "orientations": [{"name": "flat", "xyz": [0, 0, 0.0]}]}],
    "robust": {"samples": 12, "candidates": 4},
    "refine_placement": {"enabled": False},
}


def _run(cfg, out, **kw):
    return run_study(study_from_dict(cfg), out, workers=1, evaluator=synthetic_evaluator, progress=False, **kw)


# ---------------------------------------------------------------------- robust value: brute force
def test_robust_value_equals_a_brute_force_worst_over_the_same_samples(tmp_path):
    info = _run(GRID, tmp_path)
    rset = info.recommendation
    res = load_results(tmp_path)
    ev = synthetic_evaluator(res.config, ".")
    tested = [r for r in rset.ranked if r.tested]
    assert len(tested) >= 4
    D = misplacement_samples(1, 12, 0.005, np.radians(1.0))
    # every component within the tolerance box, and the box's extent used (a Latin hypercube)
    assert np.all(np.abs(D[:, :3]) <= 0.005) and np.all(np.abs(D[:, 3:]) <= np.radians(1.0) + 1e-15)
    assert np.abs(D[:, :3]).max() > 0.004 and np.abs(D[:, 3:]).max() > np.radians(0.8)
    for r in tested:
        p = r.summary.placement
        T0 = np.asarray(res.placements[p]["T_base_frame"])
        holes = np.flatnonzero(res.placement == p)
        vals = []
        for d in D:  # brute force: move every hole with the frame, re-evaluate, worst hole
            T1 = misplaced(T0, d)
            v = []
            for t in holes:
                T = T1 @ np.linalg.inv(T0) @ res.T_base_target[t]
                out = ev(Job(0, T.tolist(), 0, T1.tolist(), 0, {"tolerance": [[0.0] * 7]}))
                v.append(out.metrics["tolerance"].best)
            vals.append(max(v))
        nominal = max(res.best_metric[holes])
        assert r.robust.nominal == pytest.approx(nominal, rel=1e-12)
        assert r.robust_value == pytest.approx(max(vals + [nominal]), rel=1e-12)
        assert r.robust.p95 == pytest.approx(np.percentile(vals, 95), rel=1e-12)
        assert [s.value for s in r.robust.samples] == pytest.approx(vals, rel=1e-12)
        assert r.robust.n_within == sum(v <= 1 for v in vals)


def test_misplaced_frame_moves_along_and_about_the_base_axes():
    T = np.eye(4)
    T[:3, 3] = [0.5, 0.2, 0.1]
    d = [0.001, -0.002, 0.003, 0.0, 0.0, np.radians(1.0)]
    M = misplaced(T, d)
    assert M[:3, 3] == pytest.approx([0.501, 0.198, 0.103])  # the origin moves by d[:3]
    c, s = np.cos(np.radians(1)), np.sin(np.radians(1))
    assert M[:3, :3] == pytest.approx(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]))


# ---------------------------------------------------------------------- the two rules disagree
def bumpy_evaluator(config, base_dir):
    """A cell of two candidates on a line of vice positions (x, m):

    - x = 0.5: m = 0.3 everywhere near it, but its grid neighbours 0.4 and 0.6 are unreachable
      (the grid-neighbour rule ranks it last);
    - x = 0.8: m = 0.1 + 300 |dx| (a sharp optimum: 3 mm off, m > 1), neighbours fine at 0.5.
    The warm-started re-optimisations (q_seeds given) return the same values."""
    def evaluate(job):
        x = float(np.asarray(job.T_base_target)[0, 3])
        unreachable = abs(x - 0.4) < 0.03 or abs(x - 0.6) < 0.03
        if abs(x - 0.8) < 0.03:
            v = 0.1 + 300 * abs(x - 0.8)
        elif abs(x - 0.5) < 0.03:
            v = 0.3
        else:
            v = 0.5
        m = ({"reached": False, "best": None, "worst": None, "q_best": None, "q_worst": None,
              "margins": None, "evaluated": 0, "reason": "collision"} if unreachable else
             {"reached": True, "best": v, "worst": 2 * v, "q_best": [0.0] * 7, "q_worst": [0.0] * 7,
              "margins": {"joint_limit": 0.5, "singularity": 0.1, "clearance": 0.05}, "evaluated": 1})
        return {"target": job.target, "reached": m["reached"], "reason": "" if m["reached"] else "collision",
                "best_metric": m["best"], "worst_metric": m["worst"], "evaluated": 1,
                "metrics": {"tolerance": m}}

    return evaluate


def test_grid_neighbour_rule_and_misplacement_rule_disagree(tmp_path):
    cfg = dict(GRID, targets=[{"type": "workpiece", "holes": {"count": 1, "spacing": 0.0},
                               "positions": {"x": {"start": 0.3, "stop": 0.9, "step": 0.1}, "y": 0.0},
                               "orientations": [{"name": "flat"}]}])
    run_study(study_from_dict(cfg), tmp_path, workers=1, evaluator=bumpy_evaluator, progress=False)
    res = load_results(tmp_path)
    ranked = res.recommend()
    by_x = {round(float(r.summary.xyz[0]), 3): r for r in ranked}
    a, b = by_x[0.5], by_x[0.8]
    # the grid screen prefers 0.8 (complete, reachable neighbourhood) ...
    assert a.screen_unreachable == 2 and b.screen_unreachable == 0
    # ... the misplacement test shows 0.8 leaves the tolerance within +-5 mm, 0.5 does not
    assert b.robust_within is False and b.robust_value > 1 and b.value == pytest.approx(0.1)
    assert a.robust_within is True and a.robust_value == pytest.approx(0.3)
    assert ranked[0] is a
    rec = json.loads((write_report(res).parent / "recommended.json").read_text())
    assert rec["placement"] == a.summary.placement and rec["robust_within"] is True
    # the runner-up (another robust cell, m = 0.5) loses on the robust value; the best nominal
    # cell, 0.8, is named with its own numbers
    assert rec["rule"] == "robust value" and rec["why"].startswith("rule 2 (robust value, both robustly within)")
    assert (f"the best nominal placement, {b.summary.placement} (flat at x=0.800 y=0.000 m), is not chosen: "
            f"worst {b.robust_value:.4g}") in rec["why"]
    assert rec["best_nominal"]["placement"] == b.summary.placement
    n = len(a.robust.samples)
    assert f"{n} of {n} within" in rec["why"]


def test_why_names_the_robust_value_rule_with_its_numbers(tmp_path):
    info = _run(GRID, tmp_path)
    res = load_results(tmp_path)
    rec = json.loads((write_report(res).parent / "recommended.json").read_text())
    best, nxt = info.recommendation.ranked[:2]
    assert best.robust_within and nxt.robust_within and best.robust_value < nxt.robust_value
    assert rec["rule"] == "robust value"
    assert rec["why"].startswith("rule 2 (robust value, both robustly within)")
    assert f"worst {best.robust_value:.4g}" in rec["why"] and f"worst {nxt.robust_value:.4g}" in rec["why"]
    assert "joint_limit >= 5.0 deg" in rec["why"]  # the search's margins, the study default
    # the record an engineer (and the drilling-sequence writer) needs
    assert len(rec["T_base_vice"]) == 4 and len(rec["targets"]) == 2
    assert all(len(h["q_best"]) == 7 and len(h["T_base_target"]) == 4 for h in rec["targets"])
    assert rec["n_samples"] == 12 and len(rec["misplacements"]) == 12
    assert rec["placement_tolerance"] == {"xyz": 0.005, "rpy_deg": 1.0}


def test_rank_never_puts_an_out_of_tolerance_placement_first_while_one_is_robustly_within(tmp_path):
    # candidates: 1, so the first batch (the best nominal, x = 0.8) is not robustly within; the
    # test must go on to the next ones and find x = 0.5
    cfg = dict(GRID, robust={"samples": 8, "candidates": 1},
               targets=[{"type": "workpiece", "holes": {"count": 1, "spacing": 0.0},
                         "positions": {"x": {"start": 0.3, "stop": 0.9, "step": 0.1}, "y": 0.0},
                         "orientations": [{"name": "flat"}]}])
    run_study(study_from_dict(cfg), tmp_path, workers=1, evaluator=bumpy_evaluator, progress=False)
    res = load_results(tmp_path)
    ranked = res.recommend()
    assert ranked[0].robust_within is True and round(float(ranked[0].summary.xyz[0]), 3) == 0.5
    assert sum(r.tested for r in ranked) == 2  # 0.8 (not within), then 0.5 (within): stop
    b = ranked[1]
    assert round(float(b.summary.xyz[0]), 3) == 0.8 and b.robust_within is False
    rec = json.loads((write_report(res).parent / "recommended.json").read_text())
    assert rec["rule"] == "robustly within tolerance first"
    assert rec["why"].startswith("rule 1 (robustly within tolerance first)")
    assert (f"the runner-up {b.summary.placement} (flat at x=0.800 y=0.000 m) is not robustly within: "
            f"worst {b.robust_value:.4g} over the nominal pose and 8 misplacements, {b.robust.n_within} of 8 "
            f"within") in rec["why"]


# ---------------------------------------------------------------------- resume, re-rank
def test_editing_placement_tolerance_resumes_and_computes_only_the_missing_samples(tmp_path):
    first = _run(GRID, tmp_path)
    assert first.computed == 162 and first.recommendation.computed > 0
    again = _run(GRID, tmp_path)
    assert again.computed == 0 and again.recommendation.computed == 0  # all from the store
    cfg = dict(GRID, placement_tolerance={"xyz": 0.002, "rpy_deg": 0.5})
    third = _run(cfg, tmp_path)  # not "another config; use --new"
    assert third.computed == 0 and third.recommendation.computed > 0
    assert third.recommendation.settings.xyz == 0.002
    res = load_results(tmp_path)
    assert res.config["placement_tolerance"] == {"xyz": 0.002, "rpy_deg": 0.5}
    assert res.recommend()[0].tested  # read from the store, same settings


def test_recommend_command_reranks_from_the_store(tmp_path, capsys):
    from stiffopt.cli import main

    _run(GRID, tmp_path)
    code = main(["recommend", str(tmp_path), "--placement-tolerance", "0.005", "--json"])
    out = capsys.readouterr().out
    assert code == 0
    rec = json.loads(out)
    assert rec["recommend_computed"] == 0 and rec["robust_within"] is True
    assert json.loads((tmp_path / "report" / "recommended.json").read_text())["placement"] == rec["placement"]
    for bad, what in ((["--placement-tolerance", "five"], "--placement-tolerance"),
                      (["--margin", "elbow=3"], "--margin"), (["--margin", "joint_limit=-1"], "--margin")):
        code = main(["recommend", str(tmp_path)] + bad)
        err = capsys.readouterr().err
        assert code == 2 and what in err and "Traceback" not in err
    code = main(["recommend", str(tmp_path / "nothing")])
    assert code == 2 and "no results store" in capsys.readouterr().err


def test_parse_margin_units():
    from stiffopt.study.robust import parse_margin

    assert parse_margin("joint_limit=10deg") == ("joint_limit", pytest.approx(np.radians(10)))
    assert parse_margin("clearance=5mm") == ("clearance", pytest.approx(0.005))
    assert parse_margin("singularity=0.02") == ("singularity", 0.02)


def test_recommend_margins_key_is_refused_with_the_search_fields_named():
    from stiffopt.errors import ConfigError

    with pytest.raises(ConfigError, match="search.limit_margin"):
        study_from_dict(dict(GRID, recommend_margins={"joint_limit": 0.2}))


# ---------------------------------------------------------------------- margins as constraints
def test_margins_hold_for_every_seed():
    """The study's margins are the search's constraints: every optimum keeps them, whatever the
    seed (iiwa drilling down through a vice on a table, with a feed stroke)."""
    from stiffopt.optimise import Task, optimise
    from stiffopt.study.build import StudyContext
    from stiffopt.study.config import STUDY_MARGINS

    cfg = {"name": "m", "robot": {"name": "iiwa14", "tool": {"xyz": [0, 0, 0.2]}}, "process": PROCESS,
           "metrics": ["tolerance"], "obstacles": [{"type": "box", "name": "table", "size": [1.6, 1.6, 0.05],
                                                     "xyz": [0.4, 0.3, -0.026]}],
           "task": {"stroke": {"depth": 0.005, "step": 0.0025}},
           "search": {"starts": 24, "refine": 2, "tool_radius": 0.03},
           "targets": [{"type": "list", "poses": [{"xyz": [0.55, 0.1, 0.1], "rpy": [3.14159, 0, 0]}]}]}
    study = study_from_dict(cfg)
    ctx = StudyContext.from_config(json.loads(study.config_json()), ".")
    assert ctx.search["limit_margin"] == STUDY_MARGINS["limit_margin"]
    from stiffopt.optimise import SearchOptions

    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.55, 0.1, 0.1]
    task = Task(T, free_rotation=True, stroke=ctx.stroke)
    for seed in range(6):
        opts = SearchOptions(seed=seed, **ctx.search)
        res = optimise(ctx.robot, task, ctx.metrics[0], ctx.process, options=opts,
                       checker=ctx._checker(Job(0, T.tolist(), 0, np.eye(4).tolist(), seed), opts))
        assert res.reachable
        for s in res.solutions + [res.worst]:
            assert s.margins["joint_limit"] >= STUDY_MARGINS["limit_margin"] - 1e-9, (seed, s.margins)
            assert s.margins["singularity"] >= STUDY_MARGINS["singularity_margin"] - 1e-12
            assert s.margins["clearance"] >= STUDY_MARGINS["clearance"] - 1e-9
            if s.stroke is not None and s.stroke.feasible:  # every waypoint of the feed too
                Q = np.asarray(s.stroke.q)
                assert ctx.robot.limit_margin(Q).min() >= STUDY_MARGINS["limit_margin"] - 1e-9


# ---------------------------------------------------------------------- collisions
UR10E = ROOT / "tests" / "data" / "menagerie_ur10e" / "ur10e_collision.xml"


def test_a_table_through_the_first_link_is_left_out_not_a_collision_everywhere():
    import stiffopt
    from stiffopt.optimise.collision import CollisionChecker, Obstacle

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        robot = stiffopt.Robot.from_file(UR10E)
    T = np.eye(4)
    T[:3, 3] = [0.4, 0.3, -0.026]  # examples/drilling.yaml's table: top at z = -1 mm
    table = Obstacle.box([1.6, 1.6, 0.05], T, name="table")
    c = CollisionChecker(robot, [table], self_collision=False)
    # the shoulder capsule reaches 27 mm below the base plane: in contact in every configuration
    assert [(a, b) for a, b, _ in c.ignored_pairs] == [("shoulder_link", "table")]
    assert c.ignored_pairs[0][2] == pytest.approx(-0.026, abs=1e-9)
    assert ("shoulder_link", "table") not in c.pairs and ("upper_arm_link", "table") in c.pairs
    rng = np.random.default_rng(0)
    Q = rng.uniform(-1, 1, (32, robot.n)) * 0.3 + np.array([0, -1.2, 1.2, -1.5, -1.5, 0])
    assert (c.clearance(Q) > 0).any()  # configurations above the table are free again
    # a table clear of the base leaves everything checked
    T2 = T.copy()
    T2[2, 3] = -0.1
    assert CollisionChecker(robot, [Obstacle.box([1.6, 1.6, 0.05], T2, name="t")],
                            self_collision=False).ignored_pairs == []


def test_unreachable_optimise_names_the_colliding_pair_and_exits_1(tmp_path, capsys):
    import yaml

    from stiffopt.cli import main

    task = {"robot": {"name": "iiwa14", "tool": {"xyz": [0, 0, 0.2]}}, "process": PROCESS,
            "metric": "tolerance",
            # a box around the target: every configuration reaching it collides
            "obstacles": [{"type": "box", "name": "crate", "size": [0.3, 0.3, 0.3], "xyz": [0.6, 0.0, 0.15]}],
            "task": {"xyz": [0.6, 0.0, 0.12], "axis": [0, 0, -1], "free_rotation": True},
            "search": {"starts": 16, "refine": 2, "tip_allowance": 0.0}}
    f = tmp_path / "task.yaml"
    f.write_text(yaml.safe_dump(task))
    code = main(["optimise", str(f)])
    cap = capsys.readouterr()
    out = cap.out
    assert code == 1, cap.err
    assert "unreachable (collision: " in out and "with crate" in out and "mm) at the best IK" in out


# ---------------------------------------------------------------------- placement refinement
def test_refinement_improves_on_the_grid_cell_within_bounds_and_resumes(tmp_path):
    """The synthetic metric (0.95 |p|^2 for a warm-started hole at p, m) falls towards the base:
    the refined vice pose must beat the best grid cell, stay within its bounds (half a grid step,
    +-10 deg yaw) and, run again, be read from the store (nothing recomputed)."""
    cfg = dict(GRID, refine_placement={"enabled": True, "cells": 1, "max_evaluations": 12})
    first = _run(cfg, tmp_path)
    rf = first.recommendation.refined
    best = rf["best"]
    assert rf["best_grid_placement"] == first.recommendation.best.summary.placement
    assert best["robust_value"] < best["grid_robust_value"] and rf["gain_over_best_grid"] > 0
    assert best["evaluations"] <= 13 and rf["method"] == "Nelder-Mead"
    b = np.asarray(best["bounds"])
    u = np.array(best["dxyz"] + [np.radians(best["dyaw_deg"])])
    assert np.all(u >= b[:, 0] - 1e-12) and np.all(u <= b[:, 1] + 1e-12)
    assert b[0, 1] == pytest.approx(0.05) and b[3, 1] == pytest.approx(np.radians(10))
    # the refined frame is the grid frame slid and turned as reported
    from stiffopt.study.placement_refine import pose_of

    res = load_results(tmp_path)
    p = best["placement"]
    T = pose_of(np.asarray(res.placements[p]["T_base_frame"]), np.asarray(res.placements[p]["xyz"]), u)
    assert np.asarray(best["T_base_frame"]) == pytest.approx(T)
    again = _run(cfg, tmp_path)
    assert again.recommendation.computed == 0 and again.recommendation.refined == rf
    rec = json.loads((write_report(res).parent / "recommended.json").read_text())
    assert rec["refined"]["gain_over_best_grid"] == pytest.approx(rf["gain_over_best_grid"])


def test_a_margin_override_reoptimises_the_holes_under_it_and_is_read_back(tmp_path):
    from stiffopt.study.runner import robust_stage
    from stiffopt.study.store import ResultsStore

    _run(GRID, tmp_path)
    ev = synthetic_evaluator(load_results(tmp_path).config, ".")
    calls = []

    def run(jobs):
        calls.append(jobs)
        return [ev(j) for j in jobs]

    with ResultsStore.open_existing(tmp_path) as store:
        rset = robust_stage(store, run, margins={"joint_limit": 0.2})
    best = rset.best
    assert best.required_margins["joint_limit"] == 0.2
    # every job of the stage ran under the stricter margin, the nominal holes too
    assert all(j.search["limit_margin"] == 0.2 for js in calls for j in js)
    nominal_jobs = [j for js in calls for j in js if j.search.get("starts") == 160]  # the study's full search
    assert nominal_jobs and rset.computed > 0
    # the synthetic warm-started value (0.95 |p|^2) replaces the stored nominal
    res = load_results(tmp_path)
    holes = np.flatnonzero(res.placement == best.summary.placement)
    assert best.value == pytest.approx(max(0.95 * np.sum(res.T_base_target[t, :3, 3] ** 2) for t in holes))
    again = res.recommendation_set({"joint_limit": 0.2})  # read-only: everything stored
    assert again.computed == 0 and again.best.summary.placement == best.summary.placement
    assert again.best.robust_value == pytest.approx(best.robust_value)
