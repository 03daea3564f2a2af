"""CLI: `stiffopt identify` and `stiffopt validate` in-process (exit codes, JSON, error text)."""

import json

import numpy as np
import pytest

import stiffopt
from stiffopt.cli import main
from stiffopt.identify.joint_logs import LoadLog, write_log
from stiffopt.identify.synthetic_log import synthetic_log


def run(capsys, *args):
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def synth():
    return synthetic_log(seed=11, n_pulses=8, rate=100)


@pytest.fixture(scope="module")
def log_csv(tmp_path_factory, synth):
    p = tmp_path_factory.mktemp("log") / "log.csv"
    synth.write_csv(p)
    return p


def one_error_line(err):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err
    return lines[0]


def test_identify_json_and_file(capsys, tmp_path, log_csv, synth):
    out_yaml = tmp_path / "compliance.yaml"
    code, out, err = run(capsys, "identify", log_csv, "--out", out_yaml, "--json")
    assert code == 0, err
    data = json.loads(out)
    assert len(data["joints"]) == 7
    for row, c_true in zip(data["joints"], synth.true_compliance):
        assert {"joint", "compliance", "max_torque", "points"} <= set(row)
        assert row["compliance"] == pytest.approx(c_true, rel=0.05)
        assert row["points"] > 100 and row["flags"] == []
    r = stiffopt.load_robot("iiwa14", joint_compliance=out_yaml)
    np.testing.assert_allclose(r.joint_compliance, [j["compliance"] for j in data["joints"]], rtol=1e-12)


def test_identify_table_and_plots(capsys, tmp_path, log_csv):
    code, out, err = run(capsys, "identify", log_csv, "--fraction", "0.8", "--plots", tmp_path / "figs")
    assert code == 0, err
    assert "table 5.1" in out and "80%" in out
    names = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert names == [".stiffopt-files.json", "disturbance.png", "disturbance.svg", "error_vs_torque.png", "error_vs_torque.svg"]


def test_identify_missing_column_exit2(capsys, tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("time,q_cmd_1,q_msr_1\n0,0,0\n")
    code, _, err = run(capsys, "identify", p)
    assert code == 2
    line = one_error_line(err)
    assert "missing column(s)" in line and "tau_ext_1" in line


def test_identify_non_monotonic_time_exit2(capsys, tmp_path, synth):
    p = tmp_path / "nm.csv"
    write_log(p, LoadLog.from_arrays(synth.time, synth.q_cmd, synth.q_msr, synth.tau_ext))
    lines = p.read_text().splitlines()
    row = lines[51].split(",")
    row[0] = lines[11].split(",")[0]
    lines[51] = ",".join(row)
    p.write_text("\n".join(lines) + "\n")
    code, _, err = run(capsys, "identify", p)
    assert code == 2 and "not strictly increasing at sample 50" in one_error_line(err)


def test_identify_nan_exit2_and_drop(capsys, tmp_path, synth):
    tau = synth.tau_ext.copy()
    tau[500:520, 3] = np.nan
    p = tmp_path / "nan.csv"
    write_log(p, LoadLog.from_arrays(synth.time, synth.q_cmd, synth.q_msr, tau))
    code, _, err = run(capsys, "identify", p)
    assert code == 2 and "tau_ext_4 has NaN/inf in 20 sample(s)" in one_error_line(err)
    code, out, err = run(capsys, "identify", p, "--drop-nan", "--json")
    assert code == 0, err
    assert json.loads(out)["joints"][3]["flags"] == ["nan_dropped"]


def test_identify_unloaded_joint_exit2_no_file(capsys, tmp_path, synth):
    tau = synth.tau_ext.copy()
    tau[:, 5] = 1.0
    p = tmp_path / "unloaded.csv"
    write_log(p, LoadLog.from_arrays(synth.time, synth.q_cmd, synth.q_msr, tau))
    out_yaml = tmp_path / "c.yaml"
    code, out, err = run(capsys, "identify", p, "--out", out_yaml, "--json")
    assert code == 2
    assert "iiwa_joint_6 (never loaded" in one_error_line(err)
    assert not out_yaml.exists()
    row = json.loads(out)["joints"][5]
    assert row["compliance"] is None and "not_loaded" in row["flags"]
    code, _, err = run(capsys, "identify", p, "--out", out_yaml, "--fill-from-robot")
    assert code == 0, err
    assert stiffopt.read_compliance_file(out_yaml)["iiwa_joint_6"] == pytest.approx(280e-6)


def test_identify_bad_fraction_and_missing_file(capsys, tmp_path, log_csv):
    code, _, err = run(capsys, "identify", log_csv, "--fraction", "1.5")
    assert code == 2 and "fraction must be in (0, 1)" in one_error_line(err)
    code, _, err = run(capsys, "identify", tmp_path / "none.csv")
    assert code == 2 and "does not exist" in one_error_line(err)


# ------------------------------------------------------------------------------------ validate
def table_e1_path():
    from importlib import resources

    return resources.files("stiffopt") / "data" / "table_e1.csv"


def test_validate_table_e1_json(capsys):
    from scipy import stats

    from stiffopt.identify.validation import table_e1

    code, out, err = run(capsys, "validate", table_e1_path(), "--performance", "tolerance_metric",
                         "--group", "workpiece_position", "--exclude", "sample_number", "--boot", "300",
                         "--json")
    assert code == 0, err
    data = json.loads(out)
    e = table_e1()
    assert data["samples"] == 14
    assert data["metrics"] == ["axial_compliance", "translational_isometry", "distance_to_workpiece"]
    overall = [c for c in data["correlations"] if c["group"] is None]
    for c in overall:
        ref = stats.spearmanr(e[c["metric"]], e["tolerance_metric"])
        assert c["rho"] == pytest.approx(ref.statistic) and c["p_value"] == pytest.approx(ref.pvalue)
        assert c["ci_low"] <= c["rho"] <= c["ci_high"] and c["n_boot"] > 0
    g88 = [c for c in data["correlations"] if c["group"] == "88"]
    assert g88 and all(c["rho"] is None and "fewer than 3" in c["flag"] for c in g88)


def test_validate_table_and_plots(capsys, tmp_path):
    code, out, err = run(capsys, "validate", table_e1_path(), "-p", "tolerance_metric", "-m",
                         "translational_isometry", "--boot", "200", "--plots", tmp_path / "v")
    assert code == 0, err
    assert "table 6.1" in out and "translational_isometry" in out
    names = sorted(p.name for p in (tmp_path / "v").iterdir())
    assert names == [".stiffopt-files.json", "metrics_vs_performance.png", "metrics_vs_performance.svg",
                     "translational_isometry_vs_tolerance_metric.png",
                     "translational_isometry_vs_tolerance_metric.svg"]


def test_validate_bad_input_exit2(capsys, tmp_path):
    code, _, err = run(capsys, "validate", table_e1_path(), "-p", "hole_diameter")
    assert code == 2 and "unknown column 'hole_diameter'" in one_error_line(err)
    p = tmp_path / "two.csv"
    p.write_text("m,perf\n1,2\n3,4\n")
    code, _, err = run(capsys, "validate", p, "-p", "perf")
    assert code == 2 and "a rank correlation needs at least 3" in one_error_line(err)
    p.write_text("m,perf\n1,a\n3,b\n4,c\n")
    code, _, err = run(capsys, "validate", p, "-p", "perf")
    assert code == 2 and "performance column 'perf' is not numeric" in one_error_line(err)
    p.write_text("m,perf\n1,1\n1,2\n1,3\n")
    code, out, err = run(capsys, "validate", p, "-p", "perf", "--json")
    assert code == 0  # a constant metric is a flagged row, not a number
    row = json.loads(out)["correlations"][0]
    assert row["rho"] is None and "m is constant" in row["flag"]
    code, _, err = run(capsys, "validate", p, "-p", "perf", "--process", tmp_path / "none.yaml")
    assert code == 2 and "lacks iiwa_joint_1" in one_error_line(err)


def test_validate_joint_columns_compute_metrics(capsys, tmp_path):
    metrics = pytest.importorskip("stiffopt.metrics")
    process_mod = pytest.importorskip("stiffopt.process")
    if not hasattr(metrics, "metric_names") or not hasattr(process_mod.Process, "from_spec"):
        pytest.skip("metrics/process API not installed yet")
    robot = stiffopt.load_robot("iiwa14")
    rng = np.random.default_rng(1)
    q = np.array([0.1, 0.6, -0.2, -1.2, 0.3, 0.9, 0.2]) + rng.uniform(-0.3, 0.3, size=(8, 7))
    perf = rng.uniform(1e-4, 4e-4, size=8)
    lines = [",".join(list(robot.joint_names) + ["wpp", "tracking"])]
    lines += [",".join([f"{v:.12g}" for v in q[k]] + [str(k % 3), f"{perf[k]:.6g}"]) for k in range(8)]
    s = tmp_path / "samples.csv"
    s.write_text("\n".join(lines) + "\n")
    proc = tmp_path / "process.yaml"
    proc.write_text("process:\n  tolerance: {type: cylinder, radius: 0.5e-3, length: 5e-3}\n"
                    "  wrench: {type: gaussian, mean: [0, 0, -50, 0, 0, 0], std: [0, 0, 5, 0, 0, 0]}\n")
    code, out, err = run(capsys, "validate", s, "-p", "tracking", "-g", "wpp", "--process", proc,
                         "--tool-xyz", "0 0 0.2", "--boot", "100", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert "tolerance" in data["metrics"]
    # (a broken third-party plugin may be listed first, then skipped and dropped by the registry)
    assert set(data["metrics"]) | set(data["skipped"]) >= set(metrics.metric_names())
    assert not set(robot.joint_names) & set(data["metrics"])
    code, _, err = run(capsys, "validate", s, "-p", "tracking", "-g", "wpp")
    assert code == 2 and "joint columns but no metric columns" in one_error_line(err)


def test_tracking_error_cli(capsys, tmp_path):
    q = np.tile([0.1, 0.6, -0.2, -1.2, 0.3, 0.9, 0.2], (20, 1))
    qa = q.copy()
    qa[:, 6] += np.linspace(0, 1e-3, 20)
    lines = ["time,hole," + ",".join(f"q_cmd_{j}" for j in range(1, 8)) + "," + ",".join(f"q_msr_{j}" for j in range(1, 8))]
    lines += [f"{0.01 * k},{1 + k // 10}," + ",".join(f"{v:.17g}" for v in q[k]) + "," + ",".join(f"{v:.17g}" for v in qa[k])
              for k in range(20)]
    p = tmp_path / "drill.csv"
    p.write_text("\n".join(lines) + "\n")
    code, out, err = run(capsys, "tracking-error", p, "--tool-xyz", "0.05 0 0.2", "--json")
    assert code == 0, err
    holes = json.loads(out)["holes"]
    assert [h["hole"] for h in holes] == ["1", "2"]
    lat = 2 * 0.05 * np.sin(np.linspace(0, 1e-3, 20) / 2)
    assert holes[1]["lateral_p90"] == pytest.approx(np.percentile(lat[10:], 90), rel=1e-6)
    code, out, err = run(capsys, "tracking-error", p, "--tool-xyz", "0.05 0 0.2")
    assert code == 0 and "lateral p90" in out


def test_synthetic_log_then_identify(capsys, tmp_path):
    p = tmp_path / "s.csv"
    code, out, err = run(capsys, "synthetic-log", p, "--seed", "4", "--pulses", "6", "--rate", "100", "--json")
    assert code == 0, err
    truth = json.loads(out)["true_compliance"]
    code, out, err = run(capsys, "identify", p, "--json")
    assert code == 0, err
    got = [j["compliance"] for j in json.loads(out)["joints"]]
    np.testing.assert_allclose(got, truth, rtol=0.05)


def test_identify_constant_log_exit2(capsys, tmp_path, synth):
    p = tmp_path / "const.csv"
    n = synth.time.size
    write_log(p, LoadLog.from_arrays(synth.time, np.zeros((n, 7)), np.zeros((n, 7)), np.full((n, 7), 2.0)))
    code, out, err = run(capsys, "identify", p, "--json")
    assert code == 2 and "never loaded" in one_error_line(err)
    assert all("not_loaded" in j["flags"] for j in json.loads(out)["joints"])
