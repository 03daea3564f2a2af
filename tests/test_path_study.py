"""Path targets in studies (issue 17 item 5): a hole pattern on the workpiece, moved with the
placement, ranked by its path objective."""

from __future__ import annotations

import sqlite3
import json

import numpy as np
import pytest

from stiffopt.errors import ConfigError
from stiffopt.study import load_results, study_from_dict
from stiffopt.study.runner import run_study

CONFIG = {
    "name": "path study", "seed": 0,
    "robot": {"name": "iiwa14", "tool": {"xyz": [0, 0, 0.2]}},
    "process": {"tolerance": {"type": "cylinder", "radius": 0.5e-3, "length": 5e-3},
                "wrench": {"type": "fixed", "force": [0, 0, -50]}},
    "metrics": ["tolerance", "axial_compliance"],
    "compare": "evaluate",
    "search": {"starts": 16, "refine": 3},
    "targets": [{
        "type": "path", "name": "hole row",
        "path": {"kind": "drilling", "max_joint_step": 0.2, "samples": 6, "refine_iters": 2,
                 "waypoints": [{"xyz": [x, 0, 0], "axis": [0, 0, -1]} for x in (-0.01, 0.0, 0.01)]},
        "positions": {"x": [0.45, 0.65], "y": 0.1, "z": 0.0},
        "orientations": [{"name": "horizontal", "xyz": [0, 0, 0.1]}],
        "obstacles": [{"type": "box", "name": "vice", "size": [0.1, 0.1, 0.08], "xyz": [0, 0, -0.05]}],
    }],
}


@pytest.fixture(scope="module")
def study_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("pathstudy")
    run_study(study_from_dict(CONFIG), out, workers=1, progress=False)
    return out


def test_one_target_per_placement_at_the_first_waypoint():
    ts = study_from_dict(CONFIG).targets()
    assert len(ts) == 2 and list(ts.placement) == [0, 1] and ts.source_types == ["path"]
    np.testing.assert_allclose(ts.T_base_target[0][:3, 3], [0.44, 0.1, 0.1], atol=1e-12)
    np.testing.assert_allclose(ts.T_base_target[1][:3, 3], [0.64, 0.1, 0.1], atol=1e-12)
    np.testing.assert_allclose(ts.T_base_target[0][:3, 2], [0, 0, -1], atol=1e-12)


def test_placements_ranked_by_the_path_objective(study_out):
    res = load_results(study_out)
    con = sqlite3.connect(study_out / "results.sqlite")
    data = {t: json.loads(d) for t, d in con.execute("SELECT target, data FROM results")}
    for t, d in data.items():
        m = d["metrics"]["tolerance"]
        assert d["reached"] and m["path"]["continuous"]
        assert d["best_metric"] == pytest.approx(m["path"]["objective"])
        assert m["path"]["lower_bound"] <= m["path"]["objective"] + 1e-12
        q = np.array(m["path"]["q"])
        assert q.shape == (3, 7) and np.all(np.max(np.abs(np.diff(q, axis=0)), axis=1) <= 0.2 + 1e-12)
        # the other metric is evaluated along the same path (compare: evaluate)
        a = d["metrics"]["axial_compliance"]
        assert a["path"]["q"] == m["path"]["q"] and a["best"] == pytest.approx(max(a["path"]["metric"]))
    best_t = min(data, key=lambda t: data[t]["best_metric"])
    rec = res.recommended_placement()
    assert rec is not None and rec.placement == int(res.placement[best_t])


def test_path_target_moves_with_the_placement(study_out):
    con = sqlite3.connect(study_out / "results.sqlite")
    import stiffopt

    robot = stiffopt.load_robot("iiwa14").with_tool(np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.2], [0, 0, 0, 1.0]]))
    for t, d in con.execute("SELECT target, data FROM results"):
        q = np.array(json.loads(d)["metrics"]["tolerance"]["path"]["q"])
        x0 = 0.45 if t == 0 else 0.65
        np.testing.assert_allclose(robot.fk(q)[:, :3, 3], [[x0 - 0.01, 0.1, 0.1], [x0, 0.1, 0.1], [x0 + 0.01, 0.1, 0.1]],
                                   atol=1e-6)


def test_bad_path_target_is_one_line():
    bad = json.loads(json.dumps(CONFIG))
    bad["targets"][0]["path"]["max_joint_stp"] = 0.1
    with pytest.raises(ConfigError, match=r"targets\[0\]\.path\.max_joint_stp: unknown key"):
        study_from_dict(bad)
