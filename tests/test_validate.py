"""Validation (thesis section 6): tracking error from drilling logs and metric-vs-performance
statistics, checked against hand derivations and scipy.stats."""

import math

import numpy as np
import pytest
from scipy import stats

import stiffopt
from stiffopt.errors import FileFormatError, InputError
from stiffopt.geometry import pose, pose_from_xyz_rpy, rotation_from_rpy
from stiffopt.identify.validation import (
    _spans_decades,
    correlate,
    lateral_and_perpendicularity,
    plot_validation,
    read_drilling_log,
    read_samples,
    spearman,
    table_e1,
    tracking_error,
    validate,
)

Q_DES = np.array([0.1, 0.6, -0.2, -1.2, 0.3, 0.9, 0.2])


@pytest.fixture(scope="module")
def drill():
    # drill tip 0.2 m along the flange z and 0.05 m off the joint-7 axis, tool z parallel to flange z
    return stiffopt.load_robot("iiwa14", tool=pose_from_xyz_rpy([0.05, 0.0, 0.2]))


def test_lateral_and_perpendicularity_hand_made():
    Td = pose(rotation_from_rpy([0.3, -0.2, 0.5]), [0.4, 0.1, 0.3])
    x, y, z = Td[:3, 0], Td[:3, 1], Td[:3, 2]
    # 1 mm along the axis (ignored), 0.3 mm along x and 0.4 mm along y -> 0.5 mm lateral
    Ta = Td.copy()
    Ta[:3, 3] += 1e-3 * z + 0.3e-3 * x + 0.4e-3 * y
    lat, perp = lateral_and_perpendicularity(Td, Ta)
    assert lat == pytest.approx(0.5e-3, rel=1e-9) and perp == pytest.approx(0.0, abs=1e-12)
    # rotation about the drill axis does not count; a tilt of 2 mrad about x does
    spin = Td.copy()
    spin[:3, :3] = Td[:3, :3] @ rotation_from_rpy([0, 0, 0.7])
    assert lateral_and_perpendicularity(Td, spin)[1] == pytest.approx(0.0, abs=1e-12)
    tilt = Td.copy()
    tilt[:3, :3] = Td[:3, :3] @ rotation_from_rpy([2e-3, 0, 0])
    assert lateral_and_perpendicularity(Td, tilt)[1] == pytest.approx(2e-3, rel=1e-9)
    # batched
    lat2, perp2 = lateral_and_perpendicularity(np.stack([Td, Td]), np.stack([Ta, tilt]))
    assert lat2.shape == (2,) and perp2[1] == pytest.approx(2e-3, rel=1e-9)


def _hand_made_log(robot):
    """Three holes: joint 7 rotated (lateral 2 r sin(d/2), no tilt), joint 6 rotated (tilt d,
    lateral L sin d), no error."""
    d = np.linspace(0.0, 2e-3, 40)  # rad
    qd = np.tile(Q_DES, (120, 1))
    qa = qd.copy()
    qa[:40, 6] += d
    qa[40:80, 5] += d
    hole = np.array(["h1"] * 40 + ["h2"] * 40 + ["h3"] * 40, dtype=object)
    return d, qd, qa, hole


def test_tracking_error_known_offset_and_tilt(drill):
    d, qd, qa, hole = _hand_made_log(drill)
    te = tracking_error(drill, qd, qa, hole=hole)
    r = 0.05  # tool offset from the joint-7 axis
    np.testing.assert_allclose(te.lateral[:40], 2 * r * np.sin(d / 2), rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(te.perpendicularity[:40], 0.0, atol=1e-9)
    # joint 6: rotating it by d turns the distal chain rigidly about the joint-6 axis line (unit
    # a, perpendicular to the tool z). With w the foot of the perpendicular from the TCP onto that
    # line, v = tcp - w = L z + s u (u = a x z): the TCP moves by v (cos d - 1) + (a x v) sin d,
    # whose part across the drill axis is u (L sin d - s (1 - cos d)); z turns by exactly d.
    R, p = drill.joint_frames(Q_DES)
    a6, p6 = R[5][:, 2], p[5]
    T = drill.fk(Q_DES)
    z, tcp = T[:3, 2], T[:3, 3]
    assert abs(a6 @ z) < 1e-9
    w = p6 + a6 * (a6 @ (tcp - p6))
    v = tcp - w
    L, s = v @ z, v @ np.cross(a6, z)
    assert abs(s) > 1e-3  # the tool offset makes the second-order term visible
    expected = np.abs(L * np.sin(d) - s * (1 - np.cos(d)))
    np.testing.assert_allclose(te.perpendicularity[40:80], d, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(te.lateral[40:80], expected, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(te.lateral[80:], 0.0, atol=1e-12)
    # per hole: 90th percentile
    rows = {h["hole"]: h for h in te.holes}
    assert list(rows) == ["h1", "h2", "h3"]
    assert rows["h1"]["lateral_p90"] == pytest.approx(np.percentile(2 * r * np.sin(d / 2), 90), rel=1e-7)
    assert rows["h2"]["perpendicularity_p90"] == pytest.approx(np.percentile(d, 90), rel=1e-7)
    assert rows["h2"]["lateral_max"] == pytest.approx(expected.max(), rel=1e-6)
    assert rows["h3"]["samples"] == 40 and rows["h3"]["lateral_p90"] == pytest.approx(0.0, abs=1e-12)


def test_drilling_log_csv(tmp_path, drill):
    d, qd, qa, hole = _hand_made_log(drill)
    cols = ["time", "hole"] + [f"q_cmd_{j}" for j in range(1, 8)] + [f"q_msr_{j}" for j in range(1, 8)]
    lines = [",".join(cols)]
    for k in range(qd.shape[0]):
        lines.append(",".join([f"{0.01 * k:.3f}", hole[k]] + [f"{v:.17g}" for v in qd[k]] + [f"{v:.17g}" for v in qa[k]]))
    p = tmp_path / "drill.csv"
    p.write_text("\n".join(lines) + "\n")
    t, h, qd2, qa2 = read_drilling_log(p, 7)
    np.testing.assert_array_equal(qa2, qa)
    assert list(h[:2]) == ["h1", "h1"] and t[1] == pytest.approx(0.01)
    p.write_text("time,q_cmd_1\n0,0\n")
    with pytest.raises(FileFormatError, match=r"missing column\(s\) q_cmd_2"):
        read_drilling_log(p, 7)


# ------------------------------------------------------------------------------------ statistics
@pytest.fixture(scope="module")
def own_data():
    rng = np.random.default_rng(42)
    metric = rng.lognormal(0.0, 1.0, size=40)
    perf = 1e-4 * metric ** 0.6 * rng.lognormal(0.0, 0.4, size=40)
    return metric, perf


def test_spearman_matches_scipy(own_data):
    x, y = own_data
    c = spearman(x, y, n_boot=2000, seed=3)
    ref = stats.spearmanr(x, y)
    assert c.rho == pytest.approx(ref.statistic, abs=1e-12)
    assert c.p_value == ref.pvalue
    assert c.ci_low < c.rho < c.ci_high
    assert c.n == 40 and c.n_boot == 2000 and c.flag is None
    # the bootstrap is the paired percentile bootstrap: scipy's with the same seed gives the same CI
    b = stats.bootstrap((x, y), lambda a, b: stats.spearmanr(a, b).statistic, paired=True,
                        vectorized=False, method="percentile", n_resamples=2000, confidence_level=0.95,
                        rng=np.random.default_rng(3))
    assert c.ci_low == pytest.approx(b.confidence_interval.low, abs=1e-9)
    assert c.ci_high == pytest.approx(b.confidence_interval.high, abs=1e-9)


def test_spearman_deterministic_and_ties(own_data):
    x, y = own_data
    assert spearman(x, y, seed=5) == spearman(x, y, seed=5)
    assert spearman(x, y, seed=5).ci_low != spearman(x, y, seed=6).ci_low
    xt = np.round(x, 0)  # many ties
    c = spearman(xt, y)
    assert c.rho == pytest.approx(stats.spearmanr(xt, y).statistic, abs=1e-12)
    assert c.p_value == pytest.approx(stats.spearmanr(xt, y).pvalue, rel=1e-12)
    neg = spearman(x, -y)
    assert neg.rho == pytest.approx(stats.spearmanr(x, -y).statistic, abs=1e-12)
    assert neg.ci_high < 0


def test_spearman_bad_input():
    with pytest.raises(InputError, match=r"fewer than 3 samples \(2\)"):
        spearman([1, 2], [3, 4])
    with pytest.raises(InputError, match="y is constant"):
        spearman([1, 2, 3, 4], [5, 5, 5, 5])
    c = spearman([1, 2, 3, 4], [5, 5, 5, 5], strict=False)
    assert math.isnan(c.rho) and "constant" in c.flag and c.row()["rho"] is None
    # NaN pairs are dropped, then too few remain
    c = spearman([1, 2, np.nan, 4], [1, np.nan, 3, 4], strict=False)
    assert c.n == 2 and "fewer than 3" in c.flag
    with pytest.raises(InputError, match="different lengths"):
        spearman([1, 2, 3], [1, 2])


def test_correlate_groups_and_flags(own_data):
    x, y = own_data
    g = np.array(["A"] * 20 + ["B"] * 18 + ["C"] * 2, dtype=object)
    const = np.ones_like(x)
    rows = correlate({"m": x, "k": const, "perf": y, "wpp": g}, ["m", "k"], ["perf"], group="wpp",
                     n_boot=200)
    overall = [r for r in rows if r.group is None]
    assert [r.metric for r in overall] == ["m", "k"]
    assert overall[0].rho == pytest.approx(stats.spearmanr(x, y).statistic)
    assert "k is constant" in overall[1].flag
    a = next(r for r in rows if r.group == "A" and r.metric == "m")
    assert a.rho == pytest.approx(stats.spearmanr(x[:20], y[:20]).statistic)
    cgrp = next(r for r in rows if r.group == "C" and r.metric == "m")
    assert "fewer than 3 samples (2)" in cgrp.flag and "group C" in cgrp.flag
    with pytest.raises(InputError, match="at least 3"):
        correlate({"m": x[:2], "perf": y[:2]}, ["m"], ["perf"])


# ------------------------------------------------------------------------------------ table E.1
def test_table_e1_loads():
    e = table_e1()
    assert set(e) == {"workpiece_position", "sample_number", "tolerance_metric", "axial_compliance",
                      "translational_isometry", "distance_to_workpiece"}
    assert all(v.shape == (14,) for v in e.values())
    # the thesis sorted it from stiffest to most compliant
    assert np.all(np.diff(e["tolerance_metric"]) > 0)
    assert e["tolerance_metric"][0] == 0.072 and e["translational_isometry"][-1] == 160
    assert len(set(e["workpiece_position"])) == 8  # "eight workpiece positions" (section 6.5)


def test_table_e1_correlations_as_thesis():
    """Table E.1 has no performance columns; the tolerance metric (which table 6.1 found to track
    performance with rho 0.93) orders the other predictors as table 6.1 does:
    isometry > distance > axial. ``sample_number`` is the blank's ID (blanks drawn at random from
    22, appendix E), not table 6.1's sequence number (the drilling order); ranked here only
    because it is asked for explicitly, it is not significant."""
    e = table_e1()
    res = validate(e, "tolerance_metric", metrics=["translational_isometry", "distance_to_workpiece",
                                                  "axial_compliance", "sample_number"], n_boot=1000)
    rho = {c.metric: c for c in res.overall()}
    for name, c in rho.items():
        ref = stats.spearmanr(e[name], e["tolerance_metric"])
        assert c.rho == pytest.approx(ref.statistic, abs=1e-12)
        assert c.p_value == pytest.approx(ref.pvalue, rel=1e-12)
        assert c.ci_low <= c.rho <= c.ci_high
    order = sorted(rho, key=lambda k: -rho[k].rho)
    assert order == ["translational_isometry", "distance_to_workpiece", "axial_compliance", "sample_number"]
    assert rho["translational_isometry"].rho > 0.8 and rho["distance_to_workpiece"].p_value < 0.01
    assert rho["sample_number"].p_value > 0.05  # a random blank ID: unrelated


def test_validate_reads_columns_by_role():
    """A label is never ranked as a metric: table E.1's workpiece position and sample (blank)
    number are identifiers, inferred from their integer values and names, or declared."""
    e = table_e1()
    res = validate(e, "tolerance_metric", n_boot=100)  # no --group
    assert res.labels == ["workpiece_position", "sample_number"]
    assert res.metrics == ["axial_compliance", "translational_isometry", "distance_to_workpiece"]
    assert all(c.metric not in ("workpiece_position", "sample_number") for c in res.correlations)
    # axial_compliance has integer values too, but its name is not an identifier's: a metric
    assert np.all(np.asarray(e["axial_compliance"]) == np.round(e["axial_compliance"]))
    # declared labels, and a float column named like an id is still a metric (values decide too)
    res = validate(e, "tolerance_metric", labels=["distance_to_workpiece"], n_boot=100)
    assert "distance_to_workpiece" in res.labels and "distance_to_workpiece" not in res.metrics
    from stiffopt.identify.validation import label_columns

    assert label_columns({"hole_id": np.array([1.0, 2.0]), "hole_depth": np.array([1.5, 2.0]),
                          "wpp": np.array(["a", "b"], dtype=object)}) == ["hole_id", "wpp"]
    with pytest.raises(InputError, match="unknown label column 'nope'"):
        validate(e, "tolerance_metric", labels=["nope"], n_boot=100)


def test_validate_default_metric_columns_and_plots(tmp_path):
    e = table_e1()
    res = validate(e, ["tolerance_metric"], group="workpiece_position", exclude=["sample_number"],
                   n_boot=200)
    assert res.metrics == ["axial_compliance", "translational_isometry", "distance_to_workpiece"]
    assert {c.group for c in res.correlations} >= {None, "555", "88"}
    assert "fewer than 3" in res.get("axial_compliance", "tolerance_metric", "88").flag
    files = plot_validation(res, tmp_path, formats=("png",))
    assert {f.name for f in files} == {
        "axial_compliance_vs_tolerance_metric.png", "translational_isometry_vs_tolerance_metric.png",
        "distance_to_workpiece_vs_tolerance_metric.png", "metrics_vs_performance.png"}
    assert _spans_decades(e["tolerance_metric"]) and not _spans_decades(e["distance_to_workpiece"])


def test_validate_bad_columns(tmp_path):
    e = table_e1()
    with pytest.raises(InputError, match="unknown column 'tracking'.*valid: workpiece_position"):
        validate(e, "tracking")
    with pytest.raises(InputError, match="at least 3"):
        validate({k: v[:2] for k, v in e.items()}, "tolerance_metric")
    p = tmp_path / "s.csv"
    p.write_text("a,perf\n1,2\n")
    with pytest.raises(InputError, match="at least 3"):
        validate(p, "perf")
    p.write_text("a\n")
    with pytest.raises(FileFormatError, match="no data rows"):
        read_samples(p)


def test_validate_computes_installed_metrics_from_joint_columns(own_data):
    metrics = pytest.importorskip("stiffopt.metrics")
    process_mod = pytest.importorskip("stiffopt.process")
    if not hasattr(metrics, "metric_names") or not hasattr(process_mod.Process, "from_spec"):
        pytest.skip("metrics/process API not installed yet")
    robot = stiffopt.load_robot("iiwa14", tool=pose_from_xyz_rpy([0, 0, 0.2]))
    process = process_mod.Process.from_spec({"process": {
        "tolerance": {"type": "cylinder", "radius": 0.5e-3, "length": 5e-3},
        "wrench": {"type": "gaussian", "mean": [0, 0, -50, 0, 0, 0], "std": [0, 0, 5, 0, 0, 0]}}})
    rng = np.random.default_rng(0)
    q = Q_DES + rng.uniform(-0.3, 0.3, size=(12, 7))
    tol = metrics.get_metric("tolerance").evaluate(robot, q, process)
    samples = {name: q[:, k] for k, name in enumerate(robot.joint_names)}
    samples["tracking"] = tol * (1 + 0.1 * rng.standard_normal(12)) * 1e-4
    res = validate(samples, "tracking", robot=robot, process=process, n_boot=200)
    assert "tolerance" in res.metrics
    assert not set(robot.joint_names) & set(res.metrics)
    for name in res.metrics:
        np.testing.assert_allclose(res.values[name],
                                   metrics.get_metric(name).evaluate(robot, q, process), rtol=1e-12)
    computed = set(res.metrics) | set(res.skipped)
    assert computed >= set(metrics.metric_names())
    c = res.get("tolerance", "tracking")
    assert c.rho == pytest.approx(stats.spearmanr(tol, samples["tracking"]).statistic)


# ------------------------------------------------------------------------------------ end to end
@pytest.fixture(scope="module")
def simulated_drilling():
    """30 random configurations drilling with 50 N axial force; actual joints = desired + the VJM
    joint deflection C_q J^T F (eq. B.6)."""
    robot = stiffopt.load_robot("iiwa14", tool=pose_from_xyz_rpy([0, 0, 0.2]))
    rng = np.random.default_rng(0)
    lo, hi = robot.lower + 0.3, robot.upper - 0.3
    q = lo + (hi - lo) * rng.random((30, 7))
    T = robot.fk(q)
    F = np.concatenate([T[:, :3, :3] @ np.array([0.0, 0.0, -50.0]), np.zeros((30, 3))], axis=1)
    te = tracking_error(robot, q, q + robot.joint_deflection(q, F))
    return robot, q, T, F, te


def test_tracking_error_matches_linear_deflection(simulated_drilling):
    # FK of the deflected joints vs the lateral part of dX = C_x F (eq. 2.5): equal to first order
    robot, q, T, F, te = simulated_drilling
    dX = robot.deflection(q, F)
    z = T[:, :3, 2]
    lat_lin = np.linalg.norm(dX[:, :3] - np.sum(dX[:, :3] * z, axis=1)[:, None] * z, axis=1)
    tilt_lin = np.linalg.norm(dX[:, 3:] - np.sum(dX[:, 3:] * z, axis=1)[:, None] * z, axis=1)
    np.testing.assert_allclose(te.lateral, lat_lin, rtol=0.02)
    np.testing.assert_allclose(te.perpendicularity, tilt_lin, rtol=0.02)


def test_tolerance_metric_predicts_simulated_tracking_error(simulated_drilling):
    """Section 6.7's claim on simulated data: the drilling tolerance metric (6.4) ranks the lateral
    tracking error almost perfectly (the thesis measured rho = 0.93 on the real robot)."""
    metrics = pytest.importorskip("stiffopt.metrics")
    process_mod = pytest.importorskip("stiffopt.process")
    robot, q, T, F, te = simulated_drilling
    process = process_mod.Process.from_spec({"process": {
        "tolerance": {"type": "cylinder", "radius": 0.5e-3, "length": 5e-3},
        "wrench": {"type": "gaussian", "mean": [0, 0, -50, 0, 0, 0], "std": [0, 0, 5, 0, 0, 0]}}})
    samples = {name: q[:, k] for k, name in enumerate(robot.joint_names)}
    samples["lateral_error"] = te.lateral
    res = validate(samples, "lateral_error", robot=robot, process=process, n_boot=500)
    c = res.get("tolerance", "lateral_error")
    assert c.rho > 0.95 and c.p_value < 1e-6 and c.ci_low > 0.8


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(0.01, 100.0), st.floats(-5.0, 5.0)), min_size=3, max_size=40))
def test_spearman_property_vs_scipy_and_monotone_invariance(pairs):
    x = np.array([p[0] for p in pairs])
    y = np.array([p[1] for p in pairs])
    c = spearman(x, y, n_boot=50, strict=False)
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        assert c.flag and math.isnan(c.rho)
        return
    ref = stats.spearmanr(x, y)
    assert c.rho == pytest.approx(ref.statistic, abs=1e-9)
    # ranks only: a monotone transform of the metric changes nothing (where it keeps the values
    # distinct in floating point: log merges values one ulp apart)
    lx = np.log(x)
    if np.unique(lx).size == np.unique(x).size:
        assert spearman(lx, y, n_boot=0).rho == pytest.approx(c.rho, abs=1e-9)
    if np.isfinite(ref.pvalue):
        assert c.p_value == pytest.approx(ref.pvalue, rel=1e-9, abs=1e-300)
