"""Decision-grade study outputs (issue 14): one feasibility per target, reasons, verdicts, the
robust recommendation, units on figures."""

import csv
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


def test_robust_value_is_the_worst_of_the_neighbours(tmp_path):
    run_study(study_from_dict(GRID), tmp_path, workers=1, evaluator=synthetic_evaluator, progress=False)
    res = load_results(tmp_path)
    rec = json.loads((write_report(res).parent / "recommended.json").read_text())
    assert rec["placement_tolerance"][:2] == pytest.approx([0.1, 0.1])
    val = {s.placement: s for s in res.placement_summaries()}
    for entry in [rec] + rec["runners_up"]:
        p = val[entry["placement"]]
        # brute force: every placement within one grid step on x and y (itself included)
        hood = [s for s in val.values() if abs(s.xyz[0] - p.xyz[0]) < 0.1 + 1e-6
                and abs(s.xyz[1] - p.xyz[1]) < 0.1 + 1e-6]
        vals = [s.value for s in hood if s.fully_reachable]
        assert entry["robust_value"] == pytest.approx(max(vals))
        assert entry["value"] == pytest.approx(p.value)
        assert entry["unreachable_neighbours"] == sum(1 for s in hood if not s.fully_reachable)
        assert sorted(entry["neighbours"]) == sorted(s.placement for s in hood if s.placement != p.placement)
    # the synthetic metric grows with the distance d (d > 0.9 m unreachable): the winner's whole
    # neighbourhood is reachable, and no such placement has a better robust value
    assert rec["unreachable_neighbours"] == 0
    assert all(r["robust_value"] >= rec["robust_value"] for r in rec["runners_up"]
               if r["unreachable_neighbours"] == 0)
    assert set(rec["margins"]) == {"joint_limit", "singularity", "clearance"}
    assert rec["within"] is True and "neighbourhood" in rec["why"]


def test_placement_tolerance_from_config(tmp_path):
    cfg = dict(GRID, placement_tolerance=0.25)
    run_study(study_from_dict(cfg), tmp_path, workers=1, evaluator=synthetic_evaluator, progress=False)
    res = load_results(tmp_path)
    assert list(res.placement_tolerance()) == [0.25, 0.25, 0.25]
    r = res.recommend()[0]
    hood = {val.placement for val in res.placement_summaries() if val.placement != r.summary.placement
            and np.all(np.abs(val.xyz - r.summary.xyz) <= 0.25 + 1e-9)}
    assert set(r.neighbours) == hood and len(hood) >= 8  # two grid steps each way
