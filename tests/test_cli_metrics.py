"""CLI: `stiffopt metrics` and `stiffopt evaluate` in-process, with exit codes and error text."""

import json
from importlib import metadata

import numpy as np
import pytest
import yaml

from stiffopt import metrics, plugins
from stiffopt.process import tolerance as tolerances
from stiffopt.cli import main
from stiffopt.cli.metrics_cmds import build_process
from stiffopt.geometry import translation
from stiffopt.process import drilling

Q0 = "0 0.6 0 -1.3 0 0.9 0"
Q0_V = np.array([0, 0.6, 0, -1.3, 0, 0.9, 0.0])
Q1 = "0.3 0.4 -0.2 -1.1 0.1 1.0 0.2"
DRILL = ["--tolerance", "cylinder radius=0.5e-3 length=5e-3",
         "--wrench", "gaussian mean=0,0,-50,0,0,0 std=0,0,5,0,0,0"]


def run(capsys, *args):
    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def assert_one_line_error(code, err, *fragments):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ") and "Traceback" not in err
    for f in fragments:
        assert f in lines[0], (f, lines[0])


@pytest.fixture(scope="module")
def robot():
    import stiffopt

    return stiffopt.load_robot("iiwa14", tool=translation([0, 0, 0.2]))


# --- stiffopt metrics ---------------------------------------------------------------------------
def test_metrics_json_lists_builtins_with_needs(capsys):
    code, out, _ = run(capsys, "metrics", "--json")
    assert code == 0
    rows = {r["name"]: r for r in json.loads(out)}
    for name in ("tolerance", "relative_tolerance", "expected_tolerance", "probability_within", "isometry",
                 "translational_isometry", "determinant", "desired_stiffness", "axial_compliance",
                 "screw_compliance", "eigen"):
        assert name in rows, name
    assert rows["probability_within"]["better"] == "higher"
    assert rows["probability_within"]["requires"] == {"tolerance": True, "wrench": ["gaussian"], "linear": True}
    assert rows["tolerance"]["better"] == "lower"
    assert rows["eigen"]["scalar"] is False
    assert rows["relative_tolerance"]["requires"]["linear"] is True


def test_metrics_table(capsys):
    code, out, _ = run(capsys, "metrics")
    assert code == 0
    assert "probability_within" in out and "higher" in out and "E[m^2]" in out


def test_metrics_reports_a_broken_plugin_as_a_warning(capsys, monkeypatch):
    eps = [metadata.EntryPoint("tolerance", "stiffopt.metrics.toleranced:ToleranceMetric", "stiffopt.metrics"),
           metadata.EntryPoint("broken", "stiffopt_no_such_module_xyz:M", "stiffopt.metrics")]
    monkeypatch.setattr(plugins.metadata, "entry_points", lambda group=None, **k: [e for e in eps if e.group == group])
    monkeypatch.setattr(plugins, "METRICS", plugins.Registry("stiffopt.metrics", "metric"))
    code, out, err = run(capsys, "metrics", "--json")
    assert code == 0
    assert [r["name"] for r in json.loads(out)] == ["tolerance"]
    assert "warning: metric plugin 'broken'" in err


# --- stiffopt evaluate --------------------------------------------------------------------------
def test_evaluate_json_matches_the_api(capsys, robot):
    code, out, _ = run(capsys, "evaluate", "--q", Q0, "--q", Q1, *DRILL, "--metric", "tolerance",
                       "--metric", "expected_tolerance", "--metric", "translational_isometry",
                       "--tool-xyz", "0 0 0.2", "--json")
    assert code == 0
    data = json.loads(out)
    p = drilling()
    Q = np.array([Q0_V, [0.3, 0.4, -0.2, -1.1, 0.1, 1.0, 0.2]])
    ref_t = metrics.get_metric("tolerance").evaluate(robot, Q, p)
    ref_e = metrics.get_metric("expected_tolerance").evaluate(robot, Q, p)
    got_t = [c["metrics"]["tolerance"] for c in data["configurations"]]
    got_e = [c["metrics"]["expected_tolerance"] for c in data["configurations"]]
    np.testing.assert_allclose(got_t, ref_t, rtol=1e-12)
    np.testing.assert_allclose(got_e, ref_e, rtol=1e-12)
    assert data["metrics"][0] == {"name": "tolerance", "better": "lower", "unit": "dimensionless", "params": {},
                                  "scalar": True}
    # the verdict of the tolerance metric: m <= 1 (eq. 3.11)
    assert [c["within"]["tolerance"] for c in data["configurations"]] == [bool(v <= 1) for v in ref_t]
    assert data["wrench_axes"] == "TCP point, TCP axes"
    np.testing.assert_array_equal(data["process"]["tolerance"]["matrix"], tolerances.cylinder(0.5e-3, 5e-3).matrix)


def test_evaluate_with_process_file_and_q_file(capsys, tmp_path, robot):
    proc = tmp_path / "process.yaml"
    proc.write_text(yaml.safe_dump({"process": {
        "tolerance": {"type": "cylinder", "radius": 0.5e-3, "length": 5e-3},
        "wrench": {"type": "gaussian", "mean": [0, 0, -50, 0, 0, 0], "std": [0, 0, 5, 0, 0, 0]}}}))
    qf = tmp_path / "q.csv"
    names = ",".join(reversed(robot.joint_names))
    qf.write_text("# two configurations, columns in reverse joint order\n" + names + "\n"
                  + ",".join(str(v) for v in Q0_V[::-1]) + "\n"
                  + ",".join(str(v) for v in np.array([0.3, 0.4, -0.2, -1.1, 0.1, 1.0, 0.2])[::-1]) + "\n")
    code, out, err = run(capsys, "evaluate", "--process", str(proc), "--q-file", str(qf), "-m", "tolerance",
                         "--tool-xyz", "0 0 0.2", "--json")
    assert code == 0, err
    data = json.loads(out)
    code, out2, _ = run(capsys, "evaluate", "--q", Q0, "--q", Q1, *DRILL, "-m", "tolerance", "--tool-xyz", "0 0 0.2", "--json")
    assert [c["metrics"] for c in data["configurations"]] == [c["metrics"] for c in json.loads(out2)["configurations"]]
    np.testing.assert_allclose(data["configurations"][0]["q"], Q0_V)


def test_evaluate_named_process_params_and_table(capsys):
    code, out, err = run(capsys, "evaluate", "--q", Q0, "--process", "drilling radius=1e-3",
                         "-m", "screw_compliance screw=0,0,1,0,0,0", "-m", "eigen", "-m", "relative_tolerance")
    assert code == 0, err
    assert "screw_compliance" in out and "eigen" in out and "relative_tolerance" in out


def test_evaluate_yaml_flow_forms(capsys):
    code, out, err = run(capsys, "evaluate", "--q", Q0,
                         "--tolerance", "[{type: lateral, radius: 1e-3}, {type: angular, angle: 0.01, axes: xy}]",
                         "--wrench", "{type: direction, direction: [0, 0, -1]}", "-m", "relative_tolerance", "--json")
    assert code == 0, err
    v = json.loads(out)["configurations"][0]["metrics"]["relative_tolerance"]
    assert np.isfinite(v) and v > 0


@pytest.mark.skipif(not any(e.name == "lateral_deflection" for e in metadata.entry_points(group="stiffopt.metrics")),
                    reason="examples/plugin_example is not installed")
def test_evaluate_third_party_metric(capsys):
    plugins.METRICS.refresh()
    code, out, err = run(capsys, "evaluate", "--q", Q0, *DRILL, "-m", "lateral_deflection", "--json")
    assert code == 0, err
    assert json.loads(out)["configurations"][0]["metrics"]["lateral_deflection"] > 0


# --- bad input: one line, exit 2 --------------------------------------------------------------------
def _write(tmp_path, spec, name="p.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(spec))
    return str(p)


def test_non_symmetric_tolerance(capsys, tmp_path):
    M = np.triu(np.ones((6, 6))).tolist()
    f = _write(tmp_path, {"process": {"tolerance": {"type": "matrix", "matrix": M},
                                      "wrench": {"type": "fixed", "force": [0, 0, -50]}}})
    code, _, err = run(capsys, "evaluate", "--q", Q0, "--process", f, "-m", "tolerance")
    assert_one_line_error(code, err, "process.tolerance", "symmetric")


def test_indefinite_tolerance(capsys):
    code, _, err = run(capsys, "evaluate", "--q", Q0, "--tolerance",
                       "{type: matrix, matrix: [[1,0,0,0,0,0],[0,-1,0,0,0,0],[0,0,0,0,0,0],[0,0,0,0,0,0],[0,0,0,0,0,0],[0,0,0,0,0,0]]}",
                       "--wrench", "fixed force=0,0,-50", "-m", "tolerance")
    assert_one_line_error(code, err, "--tolerance", "positive semi-definite")


def test_negative_radius(capsys):
    code, _, err = run(capsys, "evaluate", "--q", Q0, "--tolerance", "cylinder radius=-0.5e-3 length=5e-3",
                       "--wrench", "fixed force=0,0,-50", "-m", "tolerance")
    assert_one_line_error(code, err, "--tolerance", "radius must be > 0", "-0.0005")


def test_covariance_not_psd(capsys, tmp_path):
    cov = np.diag([1.0, -1, 1, 1, 1, 1]).tolist()
    f = _write(tmp_path, {"tolerance": {"type": "sphere", "radius": 1e-3},
                          "wrench": {"type": "gaussian", "mean": [0, 0, -50, 0, 0, 0], "cov": cov}})
    code, _, err = run(capsys, "evaluate", "--q", Q0, "--process", f, "-m", "expected_tolerance")
    assert_one_line_error(code, err, "process.wrench.cov", "positive semi-definite")


@pytest.mark.parametrize("args, fragments", [
    (["--q", "0 nan 0 -1.3 0 0.9 0", *DRILL, "-m", "tolerance"], ["--q", "NaN"]),
    (["--q", Q0, "--tolerance", "cylinder radius=0.5e-3 length=5e-3", "--wrench", "fixed force=0,nan,-50", "-m", "tolerance"],
     ["--wrench.force", "NaN"]),
    (["--q", Q0, "--tolerance", "cylinder radius=nan length=5e-3", "--wrench", "fixed force=0,0,-50", "-m", "tolerance"],
     ["radius must be finite"]),
])
def test_nan_inputs(capsys, args, fragments):
    code, _, err = run(capsys, "evaluate", *args)
    assert_one_line_error(code, err, *fragments)


@pytest.mark.parametrize("args, fragments", [
    (["--q", "0 0.6 0 -1.3 0 0.9", *DRILL, "-m", "tolerance"], ["--q needs 7 values, got 6"]),
    (["--q", Q0, "--tolerance", "sphere radius=1e-3", "--wrench", "gaussian mean=0,0,-50,0,0", "-m", "expected_tolerance"],
     ["--wrench.mean", "6 values"]),
    (["--q", Q0, "--tolerance", "ellipsoid semi_axes=1e-3,2e-3", "--wrench", "fixed force=0,0,-50", "-m", "tolerance"],
     ["--tolerance", "semi_axes must have 3 or 6 values"]),
    (["--q", Q0, "--tolerance", "sphere radius=1e-3", "--wrench", "fixed force=0,0", "-m", "tolerance"],
     ["--wrench.force", "3 values"]),
])
def test_mismatched_shapes(capsys, args, fragments):
    code, _, err = run(capsys, "evaluate", *args)
    assert_one_line_error(code, err, *fragments)


def test_unknown_metric(capsys):
    code, _, err = run(capsys, "evaluate", "--q", Q0, *DRILL, "-m", "tolerence")
    assert_one_line_error(code, err, "unknown metric 'tolerence'", "did you mean 'tolerance'", "valid:")


def test_unknown_metric_parameter(capsys):
    code, _, err = run(capsys, "evaluate", "--q", Q0, *DRILL, "-m", "screw_compliance scerw=0,0,1,0,0,0")
    assert_one_line_error(code, err, "did you mean 'screw'")


@pytest.mark.parametrize("args, fragments", [
    (["--process", "drilling force_std=0", "-m", "probability_within"],
     ["'probability_within' needs a gaussian wrench", "fixed"]),
    (["--tolerance", "sphere radius=1e-3", "--wrench", "direction direction=0,0,1", "-m", "tolerance"],
     ["'tolerance' needs a fixed or gaussian wrench", "relative_tolerance"]),
    (["--wrench", "fixed force=0,0,-50", "-m", "tolerance"], ["needs a process tolerance"]),
])
def test_incompatible_combinations(capsys, args, fragments):
    code, _, err = run(capsys, "evaluate", "--q", Q0, *args)
    assert_one_line_error(code, err, *fragments)


@pytest.mark.parametrize("args, fragments", [
    ([*DRILL, "-m", "tolerance"], ["give joint configurations"]),
    (["--q", Q0, "--process", "missing.yaml", "-m", "tolerance"], ["does not exist"]),
    (["--q", Q0, "--process", "drillng", "-m", "tolerance"], ["unknown process 'drillng'", "did you mean 'drilling'"]),
    (["--q", Q0, "--tolerance", "cylinder radius", "-m", "tolerance"], ["--tolerance: expected key=value"]),
    (["--q", Q0, "--tolerance", "{type: cylinder", "-m", "tolerance"], ["not a valid YAML"]),
    (["--q", "0 3 0 -1.3 0 0.9 0", *DRILL, "-m", "tolerance"], ["outside the joint limits"]),
])
def test_other_bad_input(capsys, args, fragments):
    code, _, err = run(capsys, "evaluate", *args)
    assert_one_line_error(code, err, *fragments)


def test_evaluate_defaults_to_tolerance_takes_six_numbers_and_warns_near_singular(capsys, robot):
    tol = ["--tolerance", "cylinder radius=0.5e-3 length=5e-3"]
    code, out, err = run(capsys, "evaluate", "--q", Q0, *tol, "--wrench", "0 0 -50 0 0 0", "--tool-xyz", "0 0 0.2",
                         "--json")
    assert code == 0, err
    data = json.loads(out)
    assert [m["name"] for m in data["metrics"]] == ["tolerance"]
    p = build_process(None, "cylinder radius=0.5e-3 length=5e-3", "fixed force=0,0,-50")
    ref = metrics.get_metric("tolerance").evaluate(robot, np.array([Q0_V]), p)
    assert data["configurations"][0]["metrics"]["tolerance"] == pytest.approx(float(ref[0]), rel=1e-12)
    assert data["configurations"][0]["near_singular"] is False and "singularity" not in err
    # q = 0: the stretched arm is singular; the metric is printed with a warning
    code, out, err = run(capsys, "evaluate", "--q", "0 0 0 0 0 0 0", *tol, "--wrench", "0 0 -50 0 0 0")
    assert code == 0 and "near a singularity" in err and "verdict" in out
    assert max(len(line) for line in out.splitlines()) <= 80


def test_bad_q_file(capsys, tmp_path):
    qf = tmp_path / "q.csv"
    qf.write_text("0,0.6,0,-1.3,0,0.9,0\n0,0.6,0\n")
    code, _, err = run(capsys, "evaluate", "--q-file", str(qf), *DRILL, "-m", "tolerance")
    assert_one_line_error(code, err, "line 2", "3 values, expected 7")
    qf.write_text("a,b,c\n")
    code, _, err = run(capsys, "evaluate", "--q-file", str(qf), *DRILL, "-m", "tolerance")
    assert_one_line_error(code, err, "is not a joint of iiwa14")
    bad = tmp_path / "bad.yaml"
    bad.write_text("process: [unclosed\n")
    code, _, err = run(capsys, "evaluate", "--q", Q0, "--process", str(bad), "-m", "tolerance")
    assert_one_line_error(code, err, "is not valid YAML")


def test_process_section_of_a_larger_file(capsys, tmp_path):
    f = _write(tmp_path, {"robot": {"name": "iiwa14"},
                          "process": {"type": "drilling"}})
    code, out, err = run(capsys, "evaluate", "--q", Q0, "--process", f, "-m", "tolerance", "--json")
    assert code == 0, err
    code2, out2, _ = run(capsys, "evaluate", "--q", Q0, "--process", "drilling", "-m", "tolerance", "--json")
    assert json.loads(out)["configurations"] == json.loads(out2)["configurations"]
