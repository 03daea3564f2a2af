"""Reports: heat maps, metric comparison, recommended placement, HTML index; results.csv."""

import csv
import json

import numpy as np
import pytest

from stiffopt.study import load_results, run_study, study_from_dict, write_csv, write_report
from stiffopt.study.evaluate import synthetic_evaluator

CFG = {
    "name": "report test",
    "seed": 5,
    "process": {"tolerance": {"type": "cylinder", "radius": 5e-4, "length": 5e-3},
                "wrench": {"type": "fixed", "force": [0, 0, -50]}},
    "metrics": ["tolerance", "axial_compliance", "translational_isometry"],
    "table": {"xy_min": [-0.3, -0.5], "xy_max": [1.1, 1.0]},
    "targets": [{"type": "workpiece", "holes": {"count": 3, "spacing": 0.01},
                 "positions": {"x": {"start": 0.2, "stop": 1.0, "step": 0.2}, "y": [0.0, 0.4]},
                 "orientations": [{"name": "horizontal", "xyz": [0, 0, 0.1]},
                                  {"name": "vertical", "rpy": [1.5707963267948966, 0, 0], "xyz": [0, 0, 0.15]}]}],
}


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("rep")
    run_study(study_from_dict(CFG), out, workers=1, evaluator=synthetic_evaluator, progress=False)
    return load_results(out)


def _png(path):
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_files(results):
    index = write_report(results)
    rep = index.parent
    assert rep == results.out_dir / "report"
    for name in ("heatmap_tolerance.png", "heatmap_tolerance_worst.png", "heatmap_axial_compliance.png",
                 "metric_comparison.png"):
        assert _png(rep / name)
    html = index.read_text()
    assert 'src="heatmap_tolerance.png"' in html and 'src="metric_comparison.png"' in html
    assert "Recommended placement" in html and "report test" in html


def test_recommended_placement_is_robust_best_fully_reachable_worst_hole(results):
    from stiffopt.study.robust import misplaced, misplacement_samples

    rec = json.loads((write_report(results).parent / "recommended.json").read_text())
    # by hand: group targets by placement, keep fully reachable ones, worst hole
    value = {}
    for p in np.unique(results.placement):
        idx = results.placement == p
        value[int(p)] = results.best_metric[idx].max() if results.reached[idx].all() else np.inf
    pl = {p["placement"]: p for p in results.placements}
    # the misplacement test of the 8 best nominal placements (the synthetic evaluator gives a
    # warm-started hole 0.95 |p|^2, p its position in m)
    D = misplacement_samples(CFG["seed"], 16, 0.005, np.radians(1.0))
    lead = sorted((p for p in value if np.isfinite(value[p])), key=lambda p: (value[p], p))[:8]
    robust = {}
    for p in lead:
        T0 = np.asarray(pl[p]["T_base_frame"])
        holes = np.flatnonzero(results.placement == p)
        worst = value[p]
        for d in D:
            T1 = misplaced(T0, d) @ np.linalg.inv(T0)
            worst = max(worst, max(0.95 * float(np.sum((T1 @ results.T_base_target[t])[:3, 3] ** 2))
                                   for t in holes))
        robust[p] = worst
    best = min(robust, key=lambda p: (robust[p] > 1, float(f"{robust[p]:.3g}"), value[p], p))
    assert rec["placement"] == best and rec["value"] == pytest.approx(value[best])
    assert rec["robust_value"] == pytest.approx(robust[best], rel=1e-12)
    assert len(rec["targets"]) == 3 and rec["aggregate"] == "worst"
    txt = (results.out_dir / "report" / "recommended.txt").read_text()
    assert txt.startswith(f"recommended placement {best}: ")


def test_placement_summaries_mark_partially_reachable_as_nan(results):
    summ = results.placement_summaries()
    assert len(summ) == len(results.placements) == 20
    for s in summ:
        idx = results.placement == s.placement
        assert s.n_targets == idx.sum() == 3
        assert s.fully_reachable == bool(results.reached[idx].all())
        assert np.isfinite(s.value) == s.fully_reachable
    mean = results.placement_summaries(aggregate="mean")
    for a, b in zip(summ, mean):
        if a.fully_reachable:
            assert b.value <= a.value + 1e-15


def test_heatmap_panels_and_colours(results):
    from stiffopt.figures.study_maps import placement_heatmap_figure

    fig = placement_heatmap_figure(results)
    panels = [ax for ax in fig.axes if ax.get_visible() and ax.get_label() != "<colorbar>"]
    assert [ax.get_title().split(":")[0] for ax in panels] == ["horizontal", "vertical"]
    ax = panels[0]
    # grey markers (one collection per reason) are the unreachable placements of that orientation
    n_unreach = sum(1 for s in results.placement_summaries() if s.orientation == 0 and not s.fully_reachable)
    greys = [c for c in ax.collections if str(c.get_gid()).startswith("unreachable:")]
    assert sum(c.get_offsets().shape[0] for c in greys) == n_unreach > 0
    # the robot base (grey circle) and the table outline are drawn
    kinds = {type(p).__name__ for p in ax.patches}
    assert {"Circle", "Rectangle"} <= kinds


def test_spearman_rho_matches_scipy_and_hand_values():
    from scipy.stats import spearmanr

    from stiffopt.figures.study_maps import spearman_rho

    a = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    assert spearman_rho(a, a ** 3) == pytest.approx(1.0)
    assert spearman_rho(a, -a) == pytest.approx(-1.0)
    # d = rank differences (0, 0, 1, -1, 0): rho = 1 - 6 * 2 / (5 * 24) = 0.9
    assert spearman_rho(a, np.array([1.0, 2.0, 4.0, 3.0, 5.0])) == pytest.approx(0.9)
    rng = np.random.default_rng(0)
    x, y = rng.random(30), rng.random(30)
    assert spearman_rho(x, y) == pytest.approx(spearmanr(x, y).statistic)
    assert np.isnan(spearman_rho(np.array([1.0, np.nan]), np.array([1.0, 2.0])))


def test_metric_comparison_titles_carry_rho(results):
    from stiffopt.figures.study_maps import metric_comparison_figure, spearman_rho

    fig = metric_comparison_figure(results)
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert len(titles) == 3  # three metrics -> three pairs
    rho = spearman_rho(results.metrics["tolerance"].best, results.metrics["axial_compliance"].best)
    assert titles[0].startswith(f"Spearman rho = {rho:.2f}")


def test_csv_columns_and_values(results):
    path = write_csv(results)
    rows = list(csv.DictReader(path.open()))
    assert len(rows) == results.n_targets
    head = list(rows[0])
    assert head[:11] == ["target", "reached", "best_metric", "worst_metric", "x", "y", "z", "qw", "qx",
                         "qy", "qz"]
    assert head[11:18] == list(results.joint_names) and head[11] == "iiwa_joint_1"
    from stiffopt.geometry import rotation_from_quat

    for t, r in enumerate(rows):
        assert int(r["target"]) == t and int(r["reached"]) == int(results.reached[t])
        T = results.T_base_target[t]
        assert np.allclose([float(r[k]) for k in "xyz"], T[:3, 3])
        q = np.array([float(r[k]) for k in ("qw", "qx", "qy", "qz")])
        assert np.allclose(rotation_from_quat(q), T[:3, :3], atol=1e-12)
        if results.reached[t]:
            assert float(r["best_metric"]) == results.best_metric[t]
            assert np.allclose([float(r[j]) for j in results.joint_names], results.metrics["tolerance"].q_best[t])
        else:
            assert r["best_metric"] == "" and r["iiwa_joint_1"] == ""


def test_unreachable_only_study_gives_valid_report(tmp_path):
    cfg = dict(CFG, targets=[{"type": "grid", "x": [2.0, 2.5], "y": [0.0], "z": 0.2}])
    run_study(study_from_dict(cfg), tmp_path, workers=1, evaluator=synthetic_evaluator, progress=False)
    res = load_results(tmp_path)
    assert res.complete and not res.reached.any()
    index = write_report(res)
    rec = json.loads((index.parent / "recommended.json").read_text())
    assert rec["placement"] is None and "no placement" in rec["reason"]
    assert "No target is reachable" in index.read_text()
    assert _png(index.parent / "heatmap_tolerance.png")
    rows = list(csv.DictReader(write_csv(res).open()))
    assert [r["reached"] for r in rows] == ["0", "0"]


def test_partial_results_can_be_reported(tmp_path):
    class Stop(Exception):
        pass

    def stop(results):
        raise Stop

    with pytest.raises(Stop):
        run_study(study_from_dict(CFG), tmp_path, workers=1, evaluator=synthetic_evaluator,
                  progress=False, chunk_size=4, on_results=stop)
    res = load_results(tmp_path)
    assert res.done.sum() == 4 and not res.complete
    assert "Partial results" in write_report(res).read_text()


def test_worst_configuration_summaries_bound_the_best(results):
    best = results.placement_summaries()
    worst = results.placement_summaries(which="worst")
    for b, w in zip(best, worst):
        assert np.isfinite(b.value) == np.isfinite(w.value)
        if np.isfinite(b.value):
            assert w.value >= b.value  # lower is better: the worst configuration is never better
