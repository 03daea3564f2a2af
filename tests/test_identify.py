"""Joint-compliance identification (thesis section 5.4) on synthetic logs with a known answer."""

import math

import numpy as np
import pytest

import stiffopt
from stiffopt.errors import FileFormatError, InputError
from stiffopt.identify.joint_logs import (
    LoadLog,
    identify,
    loading_compliance,
    loading_phases,
    plot_identification,
    read_log,
    write_log,
)
from stiffopt.identify.synthetic_log import THESIS_COMPLIANCE, synthetic_log


@pytest.fixture(scope="module")
def iiwa14():
    return stiffopt.load_robot("iiwa14")


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_recovers_generator_loading_compliance(seed, iiwa14):
    s = synthetic_log(seed=seed)
    res = identify(s.to_load_log(), iiwa14)
    rel = res.compliance / s.true_compliance
    assert np.all(np.abs(rel - 1) < 0.05), rel
    for j in res.joints:
        assert j.flags == ()
        assert j.cycles == len(s.pulses)
        assert j.cycles_positive > 0 and j.cycles_negative > 0
    # section 5.3: dynamics only lower the effective compliance below 1/Kp
    assert np.all(s.true_compliance < s.proportional_compliance)
    assert np.all(s.true_compliance > 0.85 * s.proportional_compliance)


def test_recovers_under_heavy_noise_and_offset(iiwa14):
    s = synthetic_log(seed=7, torque_noise=0.01, position_noise=2e-5, torque_offset=0.3)
    res = identify(s.to_load_log(), iiwa14)
    assert np.all(np.abs(res.compliance / s.true_compliance - 1) < 0.05)
    np.testing.assert_allclose([j.torque_offset for j in res.joints], s.torque_offset,
                               atol=0.01 * 320)


def test_generator_shows_overshoot_and_hysteresis():
    s = synthetic_log(seed=0, n_pulses=4)
    p = s.pulses[0]
    k = 0
    during = (s.time >= p.start) & (s.time <= p.end)
    after = (s.time > p.end) & (s.time < p.end + 2.0)
    peak_err = s.error_true[during, k][np.argmax(np.abs(s.error_true[during, k]))]
    overshoot = s.error_true[after, k][np.argmax(np.abs(s.error_true[after, k]))]
    # figure 5.1: after release the error overshoots past zero (integral wind-up) ...
    assert np.sign(overshoot) == -np.sign(peak_err) and abs(overshoot) > 0.05 * abs(peak_err)
    # ... and then returns to rest before the next load
    before_next = (s.time > s.pulses[1].start - 0.2) & (s.time < s.pulses[1].start)
    assert np.max(np.abs(s.error_true[before_next, k])) < 0.02 * abs(peak_err)
    # figure 5.3: at equal torque the error is larger while loading than while unloading
    rise = (s.time >= p.start) & (s.time <= p.start + p.rise)
    fall = (s.time > p.start + p.rise) & (s.time <= p.end)
    half = 0.5 * p.peak[k]
    e_up = np.interp(half, *_sorted(s.tau_true[rise, k], s.error_true[rise, k]))
    e_down = np.interp(half, *_sorted(s.tau_true[fall, k], s.error_true[fall, k]))
    assert abs(e_up) > abs(e_down)


def _sorted(x, y):
    o = np.argsort(x)
    return x[o], y[o]


def test_generator_deterministic():
    a = synthetic_log(seed=3, n_pulses=3)
    b = synthetic_log(seed=3, n_pulses=3)
    np.testing.assert_array_equal(a.tau_ext, b.tau_ext)
    np.testing.assert_array_equal(a.q_msr, b.q_msr)
    c = synthetic_log(seed=4, n_pulses=3)
    assert not np.array_equal(a.tau_ext, c.tau_ext)


def test_loading_compliance_is_the_quantile_line():
    # hand-made: ratios 1..10 (x1e-4); 90 % below the line -> numpy's linear quantile
    tau = np.array([10.0, -20, 30, -40, 50, 60, -70, 80, 90, -100])
    ratio = np.arange(1, 11) * 1e-4
    e = ratio * tau
    c = loading_compliance(e, tau, 0.9)
    assert c == pytest.approx(np.quantile(ratio, 0.9))
    below = np.abs(e) <= c * np.abs(tau) + 1e-15
    assert below.mean() >= 0.9
    assert math.isnan(loading_compliance([], [], 0.9))
    with pytest.raises(InputError, match="fraction"):
        loading_compliance(e, tau, 1.5)


def test_loading_phases_on_hand_made_pulses():
    t = np.arange(0, 10, 0.01)
    tau = np.zeros_like(t)
    tau[(t > 2) & (t < 3)] = 50 * np.sin(np.pi * (t[(t > 2) & (t < 3)] - 2))
    tau[(t > 5) & (t < 6)] = -30 * np.sin(np.pi * (t[(t > 5) & (t < 6)] - 5))
    ph = loading_phases(t, tau, threshold=1.0, smooth_time=0.0)
    assert [p.direction for p in ph] == [1, -1]
    assert t[ph[0].peak] == pytest.approx(2.5, abs=0.02)
    assert t[ph[1].peak] == pytest.approx(5.5, abs=0.02)
    # loading points only on the rise, >= 20 % of the peak
    for p in ph:
        assert np.all(p.points <= p.peak)
        assert np.all(np.abs(tau[p.points]) >= 0.2 * abs(p.peak_torque) - 1e-9)


def test_csv_round_trip(tmp_path):
    s = synthetic_log(seed=0, n_pulses=2, rate=100)
    path = tmp_path / "log.csv"
    s.write_csv(path)
    log = read_log(path)
    assert log.n == 7
    np.testing.assert_allclose(log.tau_ext, s.tau_ext, rtol=1e-9)
    np.testing.assert_allclose(log.error, s.q_msr - s.q_cmd, atol=1e-9)


def test_written_file_loads_into_robot(tmp_path, iiwa14):
    s = synthetic_log(seed=2)
    res = identify(s.to_load_log(), iiwa14)
    path = tmp_path / "compliance.yaml"
    res.write(path)
    r = stiffopt.load_robot("iiwa14", joint_compliance=path)
    np.testing.assert_allclose(r.joint_compliance, res.compliance, rtol=1e-12)
    assert stiffopt.read_compliance_file(path) == res.compliance_map()


def test_table_rows(iiwa14):
    s = synthetic_log(seed=0, n_pulses=6)
    res = identify(s.to_load_log(), iiwa14)
    rows = res.table()
    assert [r["joint"] for r in rows] == list(iiwa14.joint_names)
    for r, j in zip(rows, res.joints):
        assert r["stiffness"] == pytest.approx(1 / r["compliance"])
        assert r["max_torque"] == pytest.approx(np.max(np.abs(s.tau_true[:, j.index])), rel=0.05)
        assert r["torque_limit"] == pytest.approx(iiwa14.effort_limit[j.index])
        assert r["points"] > 0 and r["cycles"] == 6


# ---------------------------------------------------------------------------------- bad input
def _log(n_pulses=6, **kw):
    return synthetic_log(seed=5, n_pulses=n_pulses, **kw)


def test_joint_never_loaded_is_flagged_not_a_number(iiwa14, tmp_path):
    s = _log()
    tau = s.tau_ext.copy()
    rng = np.random.default_rng(0)
    tau[:, 2] = 3.0 + rng.normal(0, 0.5, size=tau.shape[0])  # offset + noise only
    log = LoadLog.from_arrays(s.time, s.q_cmd, s.q_msr, tau)
    res = identify(log, iiwa14)
    j = res.joints[2]
    assert "not_loaded" in j.flags and "low_torque" in j.flags
    assert math.isnan(j.compliance) and j.row()["compliance"] is None
    assert res.missing == ["iiwa_joint_3"]
    with pytest.raises(InputError, match="iiwa_joint_3.*never loaded"):
        res.write(tmp_path / "c.yaml")
    # filled from the model on request
    res.write(tmp_path / "c.yaml", fill=dict(zip(iiwa14.joint_names, iiwa14.joint_compliance)))
    assert stiffopt.read_compliance_file(tmp_path / "c.yaml")["iiwa_joint_3"] == pytest.approx(100e-6)


def test_constant_data_not_loaded(iiwa14):
    s = _log(n_pulses=2)
    tau = np.full_like(s.tau_ext, 5.0)
    log = LoadLog.from_arrays(s.time, s.q_cmd, s.q_cmd, tau)
    res = identify(log, iiwa14)
    assert all("not_loaded" in j.flags for j in res.joints)
    assert np.all(np.isnan(res.compliance))


def test_low_torque_and_few_cycles_flags(iiwa14):
    s = synthetic_log(seed=1, n_pulses=2, amplitude=(0.08, 0.12))
    res = identify(s.to_load_log(), iiwa14)
    for j in res.joints:
        assert "low_torque" in j.flags and "few_cycles" in j.flags
        assert j.identified  # still a number, but flagged


def test_wrong_sign_convention_flagged(iiwa14):
    s = _log()
    log = LoadLog.from_arrays(s.time, s.q_msr, s.q_cmd, s.tau_ext)  # error sign flipped
    res = identify(log, iiwa14)
    assert all("non_positive" in j.flags and not j.identified for j in res.joints)


def test_missing_columns_named(tmp_path):
    p = tmp_path / "log.csv"
    s = synthetic_log(seed=0, n_pulses=1, rate=50)
    write_log(p, s.to_load_log())
    lines = p.read_text().splitlines()
    header = lines[0].split(",")
    drop = [header.index("q_msr_3"), header.index("tau_ext_5")]
    keep = [i for i in range(len(header)) if i not in drop]
    p.write_text("\n".join(",".join(ln.split(",")[i] for i in keep) for ln in lines) + "\n")
    with pytest.raises(FileFormatError, match=r"missing column\(s\) q_msr_3, tau_ext_5"):
        read_log(p)
    p.write_text("time,q_cmd_0,q_msr_0,tau_ext_0\n0,0,0,0\n")
    with pytest.raises(FileFormatError, match="numbered j = 1..n, found q_cmd_0"):
        read_log(p)
    p.write_text("a,b\n1,2\n")
    with pytest.raises(FileFormatError, match="missing column time"):
        read_log(p)
    with pytest.raises(FileFormatError, match="does not exist"):
        read_log(tmp_path / "nope.csv")


def test_non_monotonic_time():
    s = _log(n_pulses=1)
    t = s.time.copy()
    t[100], t[101] = t[101], t[100]
    with pytest.raises(InputError, match="not strictly increasing at sample 101"):
        LoadLog.from_arrays(t, s.q_cmd, s.q_msr, s.tau_ext)


def test_nan_run_error_or_drop(iiwa14):
    s = _log()
    tau = s.tau_ext.copy()
    tau[3000:3050, 1] = np.nan
    log = LoadLog.from_arrays(s.time, s.q_cmd, s.q_msr, tau)
    with pytest.raises(InputError, match=r"tau_ext_2 has NaN/inf in 50 sample\(s\), first run of 50"):
        identify(log, iiwa14)
    res = identify(log, iiwa14, nan="drop")
    assert "nan_dropped" in res.joints[1].flags
    assert res.joints[1].identified and res.joints[0].flags == ()


def test_robot_joint_count_mismatch(iiwa14):
    s = synthetic_log([1e-4, 2e-4], n_pulses=2, torque_limit=100)
    with pytest.raises(InputError, match="has 2 joints but robot iiwa14 has 7"):
        identify(s.to_load_log(), iiwa14)
    res = identify(s.to_load_log(), torque_limit=100)
    assert [j.name for j in res.joints] == ["joint_1", "joint_2"]


def test_too_short_log():
    with pytest.raises(InputError, match="need at least 10"):
        LoadLog.from_arrays(np.arange(5.0), np.zeros((5, 1)), np.zeros((5, 1)), np.zeros((5, 1)))


def test_plots_written(tmp_path, iiwa14):
    s = synthetic_log(seed=0, n_pulses=3, rate=100)
    res = identify(s.to_load_log(), iiwa14)
    files = plot_identification(res, tmp_path / "plots", formats=("png",))
    assert sorted(f.name for f in files) == ["disturbance.png", "error_vs_torque.png"]
    assert all(f.stat().st_size > 10_000 for f in files)


def test_thesis_compliance_defaults():
    np.testing.assert_allclose(THESIS_COMPLIANCE, stiffopt.load_robot("iiwa14").joint_compliance)


@pytest.mark.parametrize("seed", [21, 22])
def test_recovers_when_loads_act_on_some_joints_only(seed, iiwa14):
    s = synthetic_log(seed=seed, n_pulses=20, load_probability=0.6)
    res = identify(s.to_load_log(), iiwa14)
    for j in res.joints:
        loads = sum(p.peak[j.index] != 0 for p in s.pulses)
        assert j.cycles == loads
        assert abs(j.compliance / s.true_compliance[j.index] - 1) < 0.05


def test_parquet_if_pyarrow(tmp_path):
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    s = synthetic_log(seed=0, n_pulses=2, rate=50)
    cols = {"time": s.time}
    for j in range(s.n):
        cols[f"q_cmd_{j + 1}"] = s.q_cmd[:, j]
        cols[f"q_msr_{j + 1}"] = s.q_msr[:, j]
        cols[f"tau_ext_{j + 1}"] = s.tau_ext[:, j]
    pq.write_table(pa.table(cols), tmp_path / "log.parquet")
    log = read_log(tmp_path / "log.parquet")
    np.testing.assert_array_equal(log.tau_ext, s.tau_ext)


def test_parquet_without_pyarrow_is_a_clear_error(tmp_path):
    try:
        import pyarrow  # noqa: F401

        pytest.skip("pyarrow is installed")
    except ImportError:
        pass
    p = tmp_path / "log.parquet"
    p.write_bytes(b"PAR1")
    with pytest.raises(FileFormatError, match="needs pyarrow"):
        read_log(p)


def test_pure_proportional_control_recovers_one_over_kp(iiwa14):
    """Section 5.3: under pure P control the load curve is linear with slope 1/Kp (up to the small
    inertial lag), so the identified loading compliance is 1/Kp; no overshoot after release."""
    s = synthetic_log(seed=8, integral_time=np.inf, rest=(1.0, 2.0))
    res = identify(s.to_load_log(), iiwa14)
    np.testing.assert_allclose(res.compliance, s.proportional_compliance, rtol=0.02)
    p = s.pulses[0]
    after = (s.time > p.end + 0.1) & (s.time < p.end + 1.0)
    assert np.max(np.abs(s.error_true[after])) < 1e-3 * np.max(np.abs(s.error_true))
    # with the integral action (default) the loading compliance is below 1/Kp
    s_pi = synthetic_log(seed=8)
    assert np.all(identify(s_pi.to_load_log(), iiwa14).compliance < s_pi.proportional_compliance)


def test_non_numeric_cell_named(tmp_path):
    p = tmp_path / "log.csv"
    s = synthetic_log([1e-4], n_pulses=1, rate=20, torque_limit=50)
    write_log(p, s.to_load_log())
    lines = p.read_text().splitlines()
    row = lines[5].split(",")
    row[3] = "abc"
    lines[5] = ",".join(row)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(FileFormatError, match="column 'tau_ext_1' row 5 is not a number: 'abc'"):
        read_log(p)


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.1, 10.0), min_size=5, max_size=200),
       st.floats(0.5, 0.99), st.floats(1e-3, 1e3), st.floats(1e-3, 1e3), st.integers(0, 2**31))
def test_loading_compliance_properties(ratios, fraction, a, b, seed):
    rng = np.random.default_rng(seed)
    r = np.array(ratios)
    tau = rng.uniform(1.0, 100.0, r.size) * rng.choice([-1.0, 1.0], r.size)
    e = r * tau
    c = loading_compliance(e, tau, fraction)
    # at least `fraction` of the points lie on or below the line (in the loading direction)
    assert np.mean(np.abs(e) <= c * np.abs(tau) * (1 + 1e-12)) >= fraction - 1.0 / r.size
    # units: torque x a, error x b -> compliance x b / a
    assert loading_compliance(b * e, a * tau, fraction) == pytest.approx(c * b / a, rel=1e-9)
