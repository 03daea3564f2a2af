"""Decision-grade study outputs (issue 14): one feasibility per target, reasons, verdicts, the
robust recommendation, units on figures."""

import csv
import re
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from stiffopt.study import load_results, run_study, study_from_dict, write_csv, write_report
from stiffopt.study.evaluate import synthetic_evaluator

ROOT = Path(__file__).resolve().parents[1]


def reduced_drilling() -> dict:
    """examples/drilling.yaml with fewer placements, holes and starts (same structure: stroke,
    neighbour seeding, four metrics, table and vice obstacles)."""
    cfg = yaml.safe_load((ROOT / "examples" / "drilling.yaml").read_text())
    cfg["search"].update(starts=24, refine=2)
    src = cfg["targets"][0]
    src["holes"]["count"] = 2
    src["positions"].update(x=[0.0, 0.5, 1.05], y=[0.25, 0.5])
    cfg["robust"] = {"samples": 4, "candidates": 2}  # the test of tests/test_recommend.py, smaller
    cfg["refine_placement"] = {"enabled": False}
    return cfg


@pytest.fixture(scope="module")
def drilling(tmp_path_factory):
    out = tmp_path_factory.mktemp("drill")
    study = study_from_dict(reduced_drilling(), base_dir=ROOT / "examples")
    run_study(study, out, workers=1, progress=False)
    return load_results(out)


def test_main_job_one_reached_per_target_and_values_exactly_where_reached(drilling):
    res = drilling
    assert res.complete and res.reached.any() and not res.reached.all()
    rows = list(csv.DictReader(write_csv(res).open()))
    assert len(rows) == res.n_targets
    metric_cols = [f"{m}_{k}" for m in res.metric_names for k in ("best", "worst")]
    for t, r in enumerate(rows):
        reached = r["reached"] == "1"
        for c in metric_cols:  # one reached per target: every metric has a value exactly there
            assert (r[c] != "") == reached, (t, c, r[c], reached)
        for m in res.metric_names:
            assert bool(res.metrics[m].reached[t]) == reached
        if reached:
            assert r["reason"] == ""
        else:  # every unreachable row says why
            assert r["reason"] in {"no IK solution", "joint limit margin", "singularity margin", "collision",
                                   "stroke", "metric undefined"} or r["reason"].startswith("metric "), r["reason"]
    # tolerance has a requirement: a verdict exactly where reached, matching m <= 1
    for r in rows:
        if r["reached"] == "1":
            assert r["tolerance_within"] == str(int(float(r["tolerance_best"]) <= 1.0)) == r["within"]
        else:
            assert r["tolerance_within"] == "" == r["within"]
    counts = res.reason_counts()
    assert sum(counts.values()) == int((~res.reached).sum())
    summary = json.loads((write_report(res).parent / "summary.json").read_text())
    assert summary["unreachable_reasons"] == counts


def test_shared_pool_reachability_does_not_depend_on_the_metric():
    """optimise() on one pool: the same targets are reachable for every metric."""
    from stiffopt import metrics
    from stiffopt.config import ProcessSpec
    from stiffopt.optimise import SearchOptions, Task, optimise, search_pool
    from stiffopt.optimise.collision import Obstacle
    from stiffopt.robot import Robot

    robot = Robot.from_name("iiwa14", tool_xyz=(0, 0, 0.2)) if hasattr(Robot, "from_name") else None
    if robot is None:
        from stiffopt.config import RobotSpec

        robot = RobotSpec.model_validate({"name": "iiwa14", "tool": {"xyz": [0, 0, 0.2]}}).build(".")
    process = ProcessSpec.model_validate(
        {"tolerance": {"type": "cylinder", "radius": 5e-4, "length": 5e-3},
         "wrench": {"type": "fixed", "force": [0, 0, -50]}}).build()
    names = ["tolerance", "axial_compliance", "translational_isometry"]
    rng = np.random.default_rng(3)
    for k in range(6):
        T = np.eye(4)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = [rng.uniform(0.3, 1.0), rng.uniform(-0.5, 0.5), rng.uniform(-0.1, 0.4)]
        task = Task(T, free_rotation=True)
        opts = SearchOptions(seed=k, starts=16, refine=2, on_singular="unreachable")
        pool = search_pool(robot, task, opts)
        reach = {n: optimise(robot, task, metrics.get_metric(n), process, options=opts, pool=pool).reachable
                 for n in names}
        assert len(set(reach.values())) == 1, reach
        assert reach["tolerance"] == pool.feasible


# ---------------------------------------------------------------------- robust recommendation
GRID = {
    "name": "robust",
    "seed": 1,
    "process": {"tolerance": {"type": "cylinder", "radius": 5e-4, "length": 5e-3},
                "wrench": {"type": "fixed", "force": [0, 0, -50]}},
    "metrics": ["tolerance"],
    "targets": [{"type": "workpiece", "holes": {"count": 1, "spacing": 0.0},
                 "positions": {"x": {"start": 0.1, "stop": 0.9, "step": 0.1},
                               "y": {"start": 0.0, "stop": 0.8, "step": 0.1}},
                 "orientations": [{"name": "flat", "xyz": [0, 0, 0.0]}]}],
}


def test_grid_screen_is_the_worst_of_the_grid_neighbours(tmp_path):
    run_study(study_from_dict(GRID), tmp_path, workers=1, evaluator=synthetic_evaluator, progress=False)
    res = load_results(tmp_path)
    rec = json.loads((write_report(res).parent / "recommended.json").read_text())
    val = {s.placement: s for s in res.placement_summaries()}
    for entry in [rec] + rec["runners_up"]:
        p = val[entry["placement"]]
        # brute force: every placement within one grid step on x and y (itself included)
        hood = [s for s in val.values() if abs(s.xyz[0] - p.xyz[0]) < 0.1 + 1e-6
                and abs(s.xyz[1] - p.xyz[1]) < 0.1 + 1e-6]
        vals = [s.value for s in hood if s.fully_reachable]
        assert entry["grid_screen"]["value"] == pytest.approx(max(vals))
        assert entry["value"] == pytest.approx(p.value)
        assert entry["grid_screen"]["unreachable_neighbours"] == sum(1 for s in hood if not s.fully_reachable)
    assert set(rec["margins"]) == {"joint_limit", "singularity", "clearance"}
    assert rec["within"] is True and rec["robust_within"] is True and "misplacements" in rec["why"]


def test_placement_tolerance_from_config(tmp_path):
    cfg = dict(GRID, placement_tolerance=0.002)  # a number: the translation half-width, m
    run_study(study_from_dict(cfg), tmp_path, workers=1, evaluator=synthetic_evaluator, progress=False)
    res = load_results(tmp_path)
    assert res.config["placement_tolerance"] == {"xyz": 0.002, "rpy_deg": 1.0}
    r = res.recommend()[0]
    d = np.array([s.misplacement for s in r.robust.samples])
    assert np.abs(d[:, :3]).max() <= 0.002 and np.abs(d[:, :3]).max() > 0.0015


# ---------------------------------------------------------------------- figures: units, views
UNIT = re.compile(r"\[[^\]]+\]")


def _panels(fig):
    return [ax for ax in fig.axes if ax.get_visible() and ax.get_label() != "<colorbar>"]


def _colorbar_label(fig):
    return next(ax for ax in fig.axes if ax.get_label() == "<colorbar>").get_ylabel()


def test_heatmap_labels_carry_units_contour_and_recommendation(drilling):
    from stiffopt.figures.study_maps import placement_heatmap_figure

    rec = drilling.recommended_placement()
    assert rec is not None
    for m in drilling.metric_names:
        fig = placement_heatmap_figure(drilling, m)
        fig.canvas.draw()
        for ax in _panels(fig):
            assert UNIT.search(ax.get_xlabel()) and UNIT.search(ax.get_ylabel())
            assert "[m]" in ax.get_xlabel()
        cb = _colorbar_label(fig)
        assert cb.startswith(m) and UNIT.search(cb), cb
        # the recommendation is marked on every map
        stars = [c for ax in _panels(fig) for c in ax.collections if c.get_gid() == "recommended"]
        assert len(stars) == 1
        # titles fit their panel (drawn text narrower than the axes)
        r = fig.canvas.get_renderer()
        for ax in _panels(fig):
            assert ax.title.get_window_extent(r).width <= ax.get_window_extent(r).width * 1.05
    assert "[m/N" in _colorbar_label(placement_heatmap_figure(drilling, "axial_compliance"))
    assert "[dimensionless]" in _colorbar_label(placement_heatmap_figure(drilling, "tolerance"))


def test_heatmap_draws_the_requirement_contour(tmp_path):
    from matplotlib.contour import ContourSet

    from stiffopt.figures.study_maps import placement_heatmap_figure

    # synthetic metric k * d^2 (k = 2 for the second metric): m = 1 crosses the grid near d = 0.7 m
    cfg = dict(GRID, metrics=["axial_compliance", "tolerance"], targets=[dict(GRID["targets"][0], positions={"x": {"start": -0.8, "stop": 0.8, "step": 0.1},
                                                                    "y": {"start": -0.8, "stop": 0.8, "step": 0.1}})])
    run_study(study_from_dict(cfg), tmp_path, workers=1, evaluator=synthetic_evaluator, progress=False)
    res = load_results(tmp_path)
    vals = [s.value for s in res.placement_summaries("tolerance") if np.isfinite(s.value)]
    assert min(vals) < 1 < max(vals)
    fig = placement_heatmap_figure(res, "tolerance")
    (ax,) = _panels(fig)
    contours = [c for c in ax.collections if isinstance(c, ContourSet)] + \
               [c for c in getattr(ax, "_children", []) if isinstance(c, ContourSet)]
    assert contours and list(contours[0].levels) == [1.0]
    assert any("m = 1" in t.get_text() for leg in fig.legends for t in leg.get_texts())


def test_heatmap_view_follows_the_data(tmp_path):
    """A vertical grid of targets (x-z plane) is shown in the front view, not collapsed into a line
    of a top view."""
    from stiffopt.figures.study_maps import placement_heatmap_figure, view_axes

    cfg = dict(GRID, targets=[{"type": "grid", "x": [0.3, 0.45, 0.6], "y": 0.4, "z": [0.1, 0.3, 0.5],
                               "orientations": [{"name": "down", "rpy": [3.141592653589793, 0, 0]}]}])
    run_study(study_from_dict(cfg), tmp_path, workers=1, evaluator=synthetic_evaluator, progress=False)
    res = load_results(tmp_path)
    assert view_axes([p["xyz"] for p in res.placements]) == (0, 2)
    (ax,) = _panels(placement_heatmap_figure(res))
    assert ax.get_xlabel().startswith("x [m]") and ax.get_ylabel().startswith("z [m]")
    assert "front view" in ax.get_title()
    assert view_axes([[0, 0, 0], [1, 0, 0], [0, 1, 0]]) == (0, 1)
    assert view_axes([[0.5, 0, 0], [0.5, 1, 0], [0.5, 0, 1]]) == (1, 2)


def test_metric_comparison_drops_panels_without_information(tmp_path):
    from stiffopt.figures.study_maps import metric_comparison_figure, spearman_rho

    cfg = dict(GRID, metrics=["tolerance", "axial_compliance", "expected_tolerance"])
    run_study(study_from_dict(cfg), tmp_path, workers=1, evaluator=synthetic_evaluator, progress=False)
    res = load_results(tmp_path)
    # make two metrics rank the targets identically (as tolerance and expected tolerance do with
    # a rank-1 wrench covariance): rho = 1.00 carries no information
    res.metrics["expected_tolerance"].best[:] = res.metrics["tolerance"].best ** 2
    ax_c = res.metrics["axial_compliance"].best  # and one metric that ranks them differently
    ax_c[:] = np.where(np.isfinite(ax_c), np.random.default_rng(0).random(ax_c.size), np.nan)
    assert spearman_rho(res.metrics["tolerance"].best, res.metrics["expected_tolerance"].best) == pytest.approx(1.0)
    fig = metric_comparison_figure(res)
    panels = _panels(fig)
    pairs = {(ax.get_xlabel().split(" [")[0], ax.get_ylabel().split(" [")[0]) for ax in panels}
    assert ("tolerance", "expected_tolerance") not in pairs and len(pairs) == 2
    assert "not drawn" in fig._suptitle.get_text()
    for ax in panels:
        assert UNIT.search(ax.get_xlabel()) and UNIT.search(ax.get_ylabel())


def test_report_front_page(drilling):
    index = write_report(drilling)
    html = index.read_text()
    rec = json.loads((index.parent / "recommended.json").read_text())
    assert (index.parent / "recommended_pose.png").read_bytes()[:4] == b"\x89PNG"
    assert 'src="recommended_pose.png"' in html and 'href="../results.csv"' in html
    assert f"stiffopt view {drilling.out_dir}" in html
    assert "Runner-up placements" in html and "Best configuration per hole" in html
    for j in drilling.joint_names:
        assert f"{j} [deg]" in html
    assert "Unreachable targets by reason" in html
    assert {"value", "robust_value", "margins", "required_margins", "runners_up", "why"} <= set(rec)
    txt = (index.parent / "recommended.txt").read_text()
    assert "robust" in txt and ("within the requirement" in txt)
