"""CLI: identify-cartesian, design-measurements, synthetic-measurements (exit codes, JSON, error lines)."""

import json

import numpy as np
import pytest

import stiffopt
from stiffopt.cli import main

TOOL = "0.1 0.05 0.15"


def run(capsys, *args):
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def one_error_line(err):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def meas_csv(tmp_path_factory):
    p = tmp_path_factory.mktemp("meas") / "meas.csv"
    assert main(["synthetic-measurements", str(p), "--tool", TOOL, "--seed", "2", "--n", "40"]) == 0
    return p


def test_synthetic_then_identify_json_and_yaml(capsys, tmp_path, meas_csv):
    code, out, err = run(capsys, "synthetic-measurements", tmp_path / "m.csv", "--tool", TOOL, "--seed", "2",
                         "--json")
    assert code == 0, err
    truth = json.loads(out)["true_compliance"]
    yml = tmp_path / "c.yaml"
    code, out, err = run(capsys, "identify-cartesian", meas_csv, "--tool", TOOL, "--out", yml, "--json",
                         "--report", tmp_path / "rep.json")
    assert code == 0, err
    rows = json.loads(out)
    assert isinstance(rows, list) and len(rows) == 7
    for row in rows:
        assert {"joint", "compliance", "ci_low", "ci_high"} <= set(row)
        assert row["ci_low"] < truth[row["joint"]] * 1.03 and row["ci_high"] > truth[row["joint"]] * 0.97
        assert row["compliance"] == pytest.approx(truth[row["joint"]], rel=0.03)
    r = stiffopt.load_robot("iiwa14", joint_compliance=yml)
    np.testing.assert_allclose(r.joint_compliance, [x["compliance"] for x in rows], rtol=1e-12)
    rep = json.loads((tmp_path / "rep.json").read_text())
    assert len(rep["measurements"]) == 40 and "Bonferroni" in rep["outlier_rule"]
    assert rep["identifiability"]["condition_number"] > 1


def test_identify_table_plots_and_tool_compliance(capsys, tmp_path, meas_csv):
    code, out, err = run(capsys, "identify-cartesian", meas_csv, "--tool", TOOL, "--plots", tmp_path / "f",
                         "--tool-compliance", "diagonal")
    assert code == 0, err
    assert "tool_x_x" in out and "condition number" in out and "outliers" in out
    assert "tool_rx_rx: not observable" in out
    assert sorted(p.name for p in (tmp_path / "f").iterdir()) == [
        ".stiffopt-files.json", "compliance_ci.png", "compliance_ci.svg", "residuals.png", "residuals.svg"]


def test_identify_unobservable_joint_writes_the_rest_then_fill(capsys, tmp_path, meas_csv):
    """Joint 7 unobservable (point on its axis): the other joints are written with their covariance,
    joint 7 is listed under 'unobservable' (the file refuses to load until it is added); with
    --fill-from-robot the file is complete."""
    import yaml

    import stiffopt

    yml = tmp_path / "c.yaml"
    code, out, err = run(capsys, "identify-cartesian", meas_csv, "--out", yml)  # point on the joint 7 axis
    assert code == 0, err
    assert "iiwa_joint_7" in err and "warning: no compliance" in err
    assert "residuals are" in out  # wrong measured point: misfit warned
    data = yaml.safe_load(yml.read_text())
    assert "iiwa_joint_7" in data["unobservable"] and "iiwa_joint_7" not in data["joint_compliance"]
    assert len(data["joint_compliance"]) >= 5 and len(data["joint_compliance"]) + len(data["unobservable"]) == 7
    assert set(data["covariance"]["parameters"]) == set(data["joint_compliance"])
    with pytest.raises(stiffopt.errors.StiffoptError, match="missing joint"):
        stiffopt.load_robot("iiwa14", joint_compliance=yml)
    code, out, err = run(capsys, "identify-cartesian", meas_csv, "--out", yml, "--fill-from-robot")
    assert code == 0 and yml.exists()
    r = stiffopt.load_robot("iiwa14", joint_compliance=yml)
    assert r.joint_compliance_covariance is not None and r.joint_compliance_covariance[6, 6] == 0


@pytest.mark.parametrize("args, text", [
    (["--tool", "0 0"], "--tool needs 3 values"),
    (["--tool-compliance", "half"], "--tool-compliance must be none, diagonal or full"),
    (["--robot", "iiwa15"], "unknown robot 'iiwa15'"),
    (["--tip", "iiwa_lnk_5"], "iiwa_link_5"),
    (["--out", "/nonexistent/dir/c.yaml"], "folder '/nonexistent/dir' does not exist"),
])
def test_identify_bad_options_one_line(capsys, meas_csv, args, text):
    code, _, err = run(capsys, "identify-cartesian", meas_csv, *args)
    assert code == 2
    assert text in one_error_line(err)


def test_identify_bad_files_one_line(capsys, tmp_path):
    code, _, err = run(capsys, "identify-cartesian", tmp_path / "none.csv")
    assert code == 2 and "does not exist" in one_error_line(err)
    p = tmp_path / "bad.csv"
    p.write_text("q_1,q_2,q_3,q_4,q_5,q_6,q_7,fx,fy,fz,mx,my,mz,dx,dy\n" + ",".join(["0"] * 15) + "\n")
    code, _, err = run(capsys, "identify-cartesian", p)
    assert code == 2 and "missing column(s) dz" in one_error_line(err)
    p.write_text("q_1,q_2,q_3,q_4,q_5,q_6,q_7,fx,fy,fz,mx,my,mz,dx,dy,dz\n" + ",".join(["0"] * 15) + ",abc\n")
    code, _, err = run(capsys, "identify-cartesian", p)
    assert code == 2 and "'dz' row 1 is not a number" in one_error_line(err)


def test_design_measurements_json_and_csv(capsys, tmp_path):
    out_csv = tmp_path / "d.csv"
    code, out, err = run(capsys, "design-measurements", "--n", "12", "--tool", TOOL, "--box", "-1 1 -1 1 0.1 1.3",
                         "--candidates", "120", "--out", out_csv, "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["measurements"] == 12 and len(d["design"]) == 12
    assert d["log_det"] > d["random_log_det"]
    for m in d["design"]:
        assert -1 <= m["point"][0] <= 1 and 0.1 <= m["point"][2] <= 1.3
    # the design feeds the generator, whose output feeds the identification
    m_csv = tmp_path / "m.csv"
    code, _, err = run(capsys, "synthetic-measurements", m_csv, "--design", out_csv, "--tool", TOOL)
    assert code == 0, err
    assert len(m_csv.read_text().splitlines()) == 13
    code, out, err = run(capsys, "design-measurements", "--n", "10", "--candidates", "60")
    assert code == 0, err
    # default point: off the joint 7 axis (the iiwa's TCP is on it), said so; the plan is printed
    assert "0.05 m off the" in out and "iiwa_joint_7: not observable" not in out
    assert "measurement plan" in out and "give --out" in out
    assert "D-optimal" in out and "random median" in out
    code, out, err = run(capsys, "design-measurements", "--n", "10", "--candidates", "60", "--tool", TOOL,
                         "--tool-radius", "0.03")
    assert code == 0, err
    code, out, err = run(capsys, "design-measurements", "--n", "10", "--candidates", "60", "--tool", "0 0 0.1")
    assert code == 0, err
    assert "warning: the measured point (0 0 0.1) m in the tip frame is on the axis of iiwa_joint_7" in err
    assert "--tool" in err.split("on the axis of")[1] and "iiwa_joint_7: not observable" in out


def test_synthetic_measurements_default_point_off_axis(capsys, tmp_path):
    """synthetic-measurements: the default point is off the last axis and named for identify-cartesian;
    a point on the axis is warned about with a suggested offset."""
    import json

    m_csv = tmp_path / "m.csv"
    code, out, err = run(capsys, "synthetic-measurements", m_csv, "--n", "20")
    assert code == 0, err
    assert "0.05 m off the" in out and 'identify with --tool "0 0.05 0"' in out
    code, out, err = run(capsys, "synthetic-measurements", m_csv, "--n", "20", "--tool", "0 0 0.2", "--json")
    assert code == 0 and "on the axis of iiwa_joint_7" in err and 'e.g. --tool "' in err
    assert json.loads(out)["measured_point_in_tip_m"] == [0, 0, 0.2]


@pytest.mark.parametrize("args, text", [
    (["--box", "0 1 0 1 0"], "--box needs 6 values"),
    (["--box", "1 0 -1 1 0 1"], "min < max"),
    (["--box", "5 6 5 6 5 6"], "feasible"),
    (["--force", "-3"], "force must be > 0 N"),
    (["--n", "0"], "n must be >= 1"),
    (["--tool", TOOL, "--tool-radius", "-1"], "tool_radius"),
])
def test_design_bad_input_one_line(capsys, args, text):
    code, _, err = run(capsys, "design-measurements", "--candidates", "40", *args)
    assert code == 2
    assert text in one_error_line(err)


# ------------------------------------------------------------------ stiffopt identify on logs that start loaded
def test_identify_log_starting_under_load_exit0(capsys, tmp_path):
    """The issue's failure ('no compliance for joint(s) iiwa_joint_1 (never loaded, max |tau| 195 N m)')."""
    from stiffopt.identify.joint_logs import LoadLog, write_log
    from stiffopt.identify.synthetic_log import synthetic_log

    s = synthetic_log(seed=11, n_pulses=8, rate=100)
    p0 = s.pulses[0]
    m = s.time >= p0.start + 0.7 * p0.rise
    p = tmp_path / "loaded.csv"
    write_log(p, LoadLog.from_arrays(s.time[m] - s.time[m][0], s.q_cmd[m], s.q_msr[m], s.tau_ext[m]))
    yml = tmp_path / "c.yaml"
    code, out, err = run(capsys, "identify", p, "--out", yml, "--json")
    assert code == 0, err
    rows = json.loads(out)["joints"]
    for row, c in zip(rows, s.true_compliance):
        assert row["compliance"] == pytest.approx(c, rel=0.05) and row["starts_loaded"]
        assert row["compliance_noise_corrected"] == pytest.approx(c, rel=0.05)
    code, out, err = run(capsys, "identify", p, "--out", yml, "--estimator", "noise-corrected")
    assert code == 0, err
    assert "noise-corrected" in out and "under load at the start" in out
    written = stiffopt.read_compliance_file(yml)
    assert list(written.values()) == pytest.approx([r["compliance_noise_corrected"] for r in rows], rel=1e-12)
    code, _, err = run(capsys, "identify", p, "--estimator", "best")
    assert code == 2 and "--estimator must be thesis or noise-corrected" in one_error_line(err)


def test_identify_link_option(capsys, meas_csv):
    code, out, err = run(capsys, "identify-cartesian", meas_csv, "--tool", TOOL, "--link", "iiwa_link_4")
    assert code == 0, err
    assert "iiwa_link_4_rx_rx" in out and "not separable from iiwa_joint_4" in out
    code, _, err = run(capsys, "identify-cartesian", meas_csv, "--tool", TOOL, "--link", "iiwa_lnk_4")
    assert code == 2 and "did you mean 'iiwa_link_4'" in one_error_line(err)


def test_synthetic_log_starts_loaded_then_identify(capsys, tmp_path):
    p = tmp_path / "l.csv"
    code, out, err = run(capsys, "synthetic-log", p, "--pulses", "6", "--rate", "100", "--starts-loaded", "--json")
    assert code == 0, err
    truth = json.loads(out)["true_compliance"]
    code, out, err = run(capsys, "identify", p, "--json")
    assert code == 0, err
    rows = json.loads(out)["joints"]
    assert all(r["starts_loaded"] for r in rows)
    assert [r["compliance"] for r in rows] == pytest.approx(truth, rel=0.05)
