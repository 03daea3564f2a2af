"""``stiffopt optimise``: table and JSON output, overrides, bad input (exit 2, one line, no traceback)."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

import stiffopt
from stiffopt.cli import main

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "drill_hole.yaml"


def _run(capsys, args):
    code = main(args)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def example_json():
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["optimise", str(EXAMPLE), "--json", "--starts", "96"])
    assert code == 0
    return json.loads(buf.getvalue())


def test_json_has_best_worst_evaluated(example_json):
    d = example_json
    assert d["reachable"] is True
    assert len(d["best"]["q"]) == 7 and len(d["worst"]["q"]) == 7
    assert d["best"]["metric"] <= d["worst"]["metric"]
    assert d["evaluated"] > 96
    assert d["joint_names"][0] == "iiwa_joint_1"
    assert {"joint_limit", "singularity", "clearance"} <= set(d["best"]["margins"])
    assert len(d["solutions"]) >= 1 and d["solutions"][0]["q"] == d["best"]["q"]


def test_json_best_reaches_the_hole_and_metric_matches(example_json):
    r = stiffopt.load_robot("iiwa14", tool=np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.2], [0, 0, 0, 1.0]]))
    q = np.array(example_json["best"]["q"])
    T = r.fk(q)
    np.testing.assert_allclose(T[:3, 3], [0.55, 0.10, 0.25], atol=1e-6)
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-6)
    from stiffopt import metrics
    from stiffopt.process import Process

    p = Process.from_spec(yaml.safe_load(EXAMPLE.read_text())["process"])
    m = float(metrics.get_metric("tolerance").evaluate(r, q, p))
    assert m == pytest.approx(example_json["best"]["metric"], rel=1e-9)


def test_table_output(capsys):
    code, out, err = _run(capsys, ["optimise", str(EXAMPLE), "--starts", "48", "--seed", "2"])
    assert code == 0, err
    assert "tolerance" in out and "worst" in out and "configurations evaluated" in out
    assert "q7" in out
    # units on every column, within 80 columns, and the verdict said plainly
    assert "[deg]" in out and "[mm]" in out and "joint configurations [deg]" in out
    assert max(len(line) for line in out.splitlines()) <= 80
    assert "verdict: the best configuration meets the requirement (m <= 1)" in out


def test_verdict_when_nothing_meets_the_requirement(capsys, tmp_path, example_json):
    assert example_json["within"] is (example_json["best"]["metric"] <= 1.0)
    assert example_json["requirement"] == "m <= 1"
    data = yaml.safe_load(EXAMPLE.read_text())
    data["process"]["tolerance"] = {"type": "cylinder", "radius": 0.5e-5, "length": 5e-5}  # 100x tighter
    f = tmp_path / "tight.yaml"
    f.write_text(yaml.safe_dump(data))
    code, out, err = _run(capsys, ["optimise", str(f), "--starts", "48", "--json"])
    d = json.loads(out)
    assert code == 0 and d["within"] is False and d["best"]["metric"] > 1
    code, out, err = _run(capsys, ["optimise", str(f), "--starts", "48"])
    m = d["best"]["metric"]
    assert "NO configuration meets the requirement (m <= 1)" in " ".join(out.split())
    assert f"{m:.3g} times the tolerance" in " ".join(out.split())


def test_seed_is_deterministic(capsys):
    a = _run(capsys, ["optimise", str(EXAMPLE), "--json", "--starts", "32", "--seed", "5"])[1]
    b = _run(capsys, ["optimise", str(EXAMPLE), "--json", "--starts", "32", "--seed", "5"])[1]
    da, db = json.loads(a), json.loads(b)
    assert da["best"]["q"] == db["best"]["q"] and da["evaluated"] == db["evaluated"]


def _write(tmp_path, d, name="t.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(d))
    return str(p)


def _base():
    return yaml.safe_load(EXAMPLE.read_text())


def _assert_error(code, out, err, *needles):
    assert code == 2
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in err, err


def test_unknown_key_exit_2(capsys, tmp_path):
    d = _base()
    d["search"]["strats"] = 10
    _assert_error(*_run(capsys, ["optimise", _write(tmp_path, d)]), "search.strats", "did you mean 'starts'")


def test_unknown_metric_exit_2(capsys, tmp_path):
    d = _base()
    d["metric"] = "tolerence"
    _assert_error(*_run(capsys, ["optimise", _write(tmp_path, d)]), "metric", "did you mean 'tolerance'")


def test_missing_file_exit_2(capsys, tmp_path):
    _assert_error(*_run(capsys, ["optimise", str(tmp_path / "nope.yaml")]), "does not exist")


def test_malformed_yaml_exit_2(capsys, tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("task: {xyz: [1, 2\n")
    _assert_error(*_run(capsys, ["optimise", str(p)]), "malformed YAML")


def test_singular_target_exit_2(capsys, tmp_path):
    d = _base()
    d["task"] = {"xyz": [0.0, 0.0, 1.506], "axis": [0, 0, 1]}  # arm fully stretched upwards
    d["search"]["starts"] = 48
    _assert_error(*_run(capsys, ["optimise", _write(tmp_path, d)]), "singular")


def test_nothing_to_optimise_exit_2(capsys, tmp_path):
    d = _base()
    d["robot"]["tip"] = "iiwa_link_6"
    d["task"]["free_rotation"] = False
    _assert_error(*_run(capsys, ["optimise", _write(tmp_path, d)]), "nothing to optimise")


def test_unreachable_is_reported_and_exits_1(capsys, tmp_path):
    d = _base()
    d["task"]["xyz"] = [2.0, 0.0, 0.3]
    d["search"]["starts"] = 32
    code, out, err = _run(capsys, ["optimise", _write(tmp_path, d), "--json"])
    assert code == 1  # unreachable: not an input error (2), not a success (0)
    j = json.loads(out)
    assert j["reachable"] is False and j["best"] is None and j["reason"] == "no IK solution"
    code, out, err = _run(capsys, ["optimise", _write(tmp_path, d)])
    assert code == 1 and "unreachable" in out and "error" not in err


def test_several_tasks_and_stroke(capsys, tmp_path):
    d = _base()
    t = d.pop("task")
    d["tasks"] = [dict(t, name="a"), dict(t, name="b", xyz=[0.57, 0.10, 0.25],
                                          stroke={"depth": 0.005, "step": 0.0025})]
    d["search"]["starts"] = 48
    code, out, err = _run(capsys, ["optimise", _write(tmp_path, d), "--json"])
    assert code == 0, err
    j = json.loads(out)
    assert [x["task"] for x in j["tasks"]] == ["a", "b"]
    assert j["tasks"][1]["best"]["stroke"]["feasible"] is True
    assert j["evaluated"] == sum(x["evaluated"] for x in j["tasks"])
    code, out, err = _run(capsys, ["optimise", _write(tmp_path, d)])
    assert code == 0 and "stroke" in out


def test_bad_starts_option(capsys):
    _assert_error(*_run(capsys, ["optimise", str(EXAMPLE), "--starts", "0"]), "--starts")
