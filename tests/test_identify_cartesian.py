"""Identification from tracker measurements (identify_cartesian) on synthetic data and hand-checked cases."""

from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import stiffopt
from stiffopt.errors import FileFormatError, InputError
from stiffopt.identify.cartesian import (
    TrackerMeasurements,
    design_matrix,
    identify_cartesian,
    read_measurements,
    tool_point,
    wls_fit,
    write_measurements,
)
from stiffopt.identify.synthetic_tracker import synthetic_measurements

DATA = Path(__file__).parent / "data"
POINT = (0.1, 0.05, 0.15)  # tracker reflector off the flange axis, m in the flange frame


@pytest.fixture(scope="module")
def iiwa14():
    return stiffopt.load_robot("iiwa14")


@pytest.fixture(scope="module")
def planar():
    return stiffopt.Robot.from_urdf(DATA / "planar_2r.urdf", joint_compliance=[1e-4, 1e-4])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_40_configurations_5um_within_3_percent(iiwa14, seed):
    s = synthetic_measurements(iiwa14, 40, point=POINT, noise=5e-6, seed=seed)
    res = identify_cartesian(iiwa14, s.measurements, T_tip_point=s.T_tip_point)
    rel = res.compliance / s.true_compliance
    assert np.all(np.abs(rel - 1) < 0.03), rel
    assert res.outliers == []
    assert res.sigma_displacement == pytest.approx(5e-6, rel=0.25)
    for p, c in zip(res.joints, s.true_compliance):
        assert p.identified and p.ci_low < p.value < p.ci_high


def test_intervals_cover_truth_at_nominal_rate(iiwa14):
    """200 noise seeds on one 40-configuration design, all solved at once: each joint's 95 % interval
    covers the truth in a share of seeds inside the 99.9 % binomial band around 0.95."""
    s = synthetic_measurements(iiwa14, 40, point=POINT, noise=0.0, seed=5)
    A = design_matrix(iiwa14, s.measurements.q, s.measurements.wrench, T_tip_point=s.T_tip_point)
    A2 = A.reshape(-1, iiwa14.n)
    y0 = s.displacement_true.reshape(-1)
    seeds = 200
    Y = y0[:, None] + np.random.default_rng(42).normal(0, 5e-6, size=(y0.size, seeds))
    fit = wls_fit(A2, Y, confidence=0.95)
    cover = (fit.ci_low <= s.true_compliance[:, None]) & (s.true_compliance[:, None] <= fit.ci_high)
    lo, hi = stats.binom.ppf([0.0005, 0.9995], seeds, 0.95) / seeds
    rate = cover.mean(axis=1)
    assert np.all((rate >= lo) & (rate <= hi)), (rate, lo, hi)
    pooled = cover.mean()
    lo_p, hi_p = stats.binom.ppf([0.0005, 0.9995], seeds * iiwa14.n, 0.95) / (seeds * iiwa14.n)
    assert lo_p <= pooled <= hi_p
    # the same estimate as identify_cartesian on one seed (batched and single paths agree)
    meas = TrackerMeasurements.from_arrays(s.measurements.q, s.measurements.wrench, Y[:, 0].reshape(-1, 3))
    one = identify_cartesian(iiwa14, meas, T_tip_point=s.T_tip_point)
    np.testing.assert_allclose(one.compliance, fit.theta[:, 0], rtol=1e-10)
    np.testing.assert_allclose([p.ci_high for p in one.joints], fit.ci_high[:, 0], rtol=1e-10)


def test_planar_2r_least_squares_by_hand(planar):
    """Three measurements at q = (0, 0) (arm along x, links 1 m): Fy = 1 N, Mz = 1 N m, and both
    (Fy = 1, Mz = -1). Only dy moves: rows a = J_y * tau = [4, 1], [2, 1], [2, 0] (per rad/(N m)).
    With y = [5, 3, 1.5] e-4 m the normal equations [[24, 6], [6, 2]] c = [29, 8] e-4 give
    c = [10/12, 18/12] e-4; residuals +-1/6 e-4, RSS = 1/12 e-8 over dof = 9 - 2 = 7 (dx, dz rows are
    exact zeros); cov = s^2 [[2, -6], [-6, 24]] / 12."""
    q = np.zeros((3, 2))
    F = np.zeros((3, 6))
    F[0, 1] = 1.0
    F[1, 5] = 1.0
    F[2, 1], F[2, 5] = 1.0, -1.0
    A = design_matrix(planar, q, F)
    np.testing.assert_allclose(A[:, 1, :], [[4, 1], [2, 1], [2, 0]], atol=1e-12)
    np.testing.assert_allclose(A[:, [0, 2], :], 0, atol=1e-12)
    d = np.zeros((3, 3))
    d[:, 1] = [5e-4, 3e-4, 1.5e-4]
    res = identify_cartesian(planar, TrackerMeasurements.from_arrays(q, F, d))
    np.testing.assert_allclose(res.compliance, [10 / 12 * 1e-4, 18 / 12 * 1e-4], rtol=1e-10)
    np.testing.assert_allclose(res.residual[:, 1], np.array([1, -1, -1]) / 6 * 1e-4, atol=1e-15)
    s2 = (1 / 12 * 1e-8) / 7
    se = np.sqrt(s2 * np.array([2, 24]) / 12)
    np.testing.assert_allclose([p.se for p in res.joints], se, rtol=1e-9)
    t = stats.t.ppf(0.975, 7)
    np.testing.assert_allclose([p.ci_high for p in res.joints], res.compliance + t * se, rtol=1e-9)
    assert res.dof == 7


def test_planar_prediction_equals_robot_deflection(planar):
    rng = np.random.default_rng(0)
    q = rng.uniform(-2, 2, size=(5, 2))
    F = rng.normal(size=(5, 6))
    c = np.array([2e-4, 3e-4])
    A = design_matrix(planar, q, F, rotations=True)
    np.testing.assert_allclose(A @ c, planar.with_joint_compliance(c).deflection(q, F), rtol=1e-12, atol=1e-18)


def test_last_joint_flagged_when_forces_pass_through_its_axis(iiwa14):
    # measured point on the flange axis (the axis of joint 7), pure forces: tau_7 = 0 always
    s = synthetic_measurements(iiwa14, 30, point=(0, 0, 0.1), seed=3)
    res = identify_cartesian(iiwa14, s.measurements, T_tip_point=s.T_tip_point)
    j7 = res.joints[-1]
    assert not j7.identified and j7.poorly_observed
    assert "passes through its axis" in j7.reason
    assert "iiwa_joint_7" in res.identifiability.poor
    assert all(p.identified and not p.poorly_observed for p in res.joints[:-1])
    np.testing.assert_allclose(res.compliance[:-1], s.true_compliance[:-1], rtol=0.03)
    with pytest.raises(InputError, match="iiwa_joint_7 has no usable compliance"):
        res.compliance_map()
    filled = res.compliance_map(fill=dict(zip(iiwa14.joint_names, iiwa14.joint_compliance)))
    assert filled["iiwa_joint_7"] == iiwa14.joint_compliance[-1]
    # 1 mm off the axis: estimated, but flagged as weakly loaded with a large relative error
    s = synthetic_measurements(iiwa14, 30, point=(0.001, 0, 0.1), seed=3)
    res = identify_cartesian(iiwa14, s.measurements, T_tip_point=s.T_tip_point)
    j7 = res.joints[-1]
    assert j7.identified and j7.poorly_observed and "weakly loaded" in j7.reason
    # moments load joint 7, but its rotation does not move a point on its axis: say so ...
    s = synthetic_measurements(iiwa14, 30, point=(0, 0, 0.1), moment=(10, 30), seed=3)
    res = identify_cartesian(iiwa14, s.measurements, T_tip_point=s.T_tip_point)
    assert not res.joints[-1].identified and "point lies on its axis" in res.joints[-1].reason
    # ... and measured rotations observe it
    s = synthetic_measurements(iiwa14, 30, point=(0, 0, 0.1), moment=(10, 30), rotation_noise=5e-6, seed=3)
    res = identify_cartesian(iiwa14, s.measurements, T_tip_point=s.T_tip_point, sigma_rotation=5e-6)
    assert res.joints[-1].identified and not res.joints[-1].poorly_observed
    np.testing.assert_allclose(res.compliance, s.true_compliance, rtol=0.03)


def test_outliers_found_by_the_bonferroni_rule(iiwa14):
    s = synthetic_measurements(iiwa14, 40, point=POINT, seed=4, outliers=2, outlier_size=60e-6)
    res = identify_cartesian(iiwa14, s.measurements, T_tip_point=s.T_tip_point)
    assert res.outliers == list(s.outliers)
    assert np.all(res.p_value[res.outlier] < 0.05 / 40)
    dropped = identify_cartesian(iiwa14, s.measurements, T_tip_point=s.T_tip_point, drop_outliers=True)
    assert dropped.used.sum() == 38
    err_kept = np.abs(res.compliance / s.true_compliance - 1).max()
    err_drop = np.abs(dropped.compliance / s.true_compliance - 1).max()
    assert err_drop < err_kept and err_drop < 0.03


def test_tool_compliance_diagonal_and_rotations(iiwa14):
    Ct = np.diag([2e-7, 3e-7, 1e-7, 4e-6, 4e-6, 2e-6])
    s = synthetic_measurements(iiwa14, 80, point=POINT, tool_compliance=Ct, rotation_noise=5e-6,
                               moment=(5, 20), noise=2e-6, seed=6)
    res = identify_cartesian(iiwa14, s.measurements, T_tip_point=s.T_tip_point, tool_compliance="diagonal",
                             sigma_displacement=2e-6, sigma_rotation=5e-6)
    np.testing.assert_allclose(res.compliance, s.true_compliance, rtol=0.03)
    tool = [p for p in res.parameters if p.kind == "tool"]
    assert [p.name for p in tool][:3] == ["tool_x_x", "tool_y_y", "tool_z_z"]
    for p, c in zip(tool, np.diag(Ct)):
        assert p.ci_low - 3 * p.se < c < p.ci_high + 3 * p.se
    np.testing.assert_allclose(np.diag(res.tool_matrix)[:3], np.diag(Ct)[:3], rtol=0.15)
    # without rotations the angular tool entries do not move the point: not observable, named
    s2 = synthetic_measurements(iiwa14, 60, point=POINT, tool_compliance=Ct, seed=6)
    res2 = identify_cartesian(iiwa14, s2.measurements, T_tip_point=s2.T_tip_point, tool_compliance="diagonal")
    rot = {p.name: p for p in res2.parameters if p.name in ("tool_rx_rx", "tool_ry_ry", "tool_rz_rz")}
    assert all(not p.identified and "measure drx dry drz" in p.reason for p in rot.values())


def test_csv_round_trip_and_yaml_loadable(iiwa14, tmp_path):
    s = synthetic_measurements(iiwa14, 20, point=POINT, seed=8)
    path = tmp_path / "meas.csv"
    s.write_csv(path)
    m = read_measurements(path, iiwa14.n)
    np.testing.assert_allclose(m.q, s.measurements.q, rtol=1e-11)
    np.testing.assert_allclose(m.displacement, s.measurements.displacement, rtol=1e-11)
    res = identify_cartesian(iiwa14, path, T_tip_point=tool_point(POINT))
    out = tmp_path / "c.yaml"
    res.write(out)
    r = stiffopt.load_robot("iiwa14", joint_compliance=out)
    np.testing.assert_allclose(r.joint_compliance, res.compliance, rtol=1e-12)
    from stiffopt.config import RobotSpec

    r2 = RobotSpec(joint_compliance=str(out)).build()
    np.testing.assert_allclose(r2.joint_compliance, res.compliance, rtol=1e-12)


def test_reader_column_order_and_errors(iiwa14, tmp_path):
    s = synthetic_measurements(iiwa14, 12, seed=9, rotation_noise=1e-5)
    p = tmp_path / "m.csv"
    write_measurements(p, s.measurements)
    lines = p.read_text().splitlines()
    cols = lines[0].split(",")
    order = list(reversed(range(len(cols))))
    shuffled = [",".join(ln.split(",")[i] for i in order) + ",note" for ln in lines]
    shuffled[0] = ",".join(cols[i] for i in order) + ",note"
    shuffled[1:] = [ln.rsplit(",", 1)[0] + ",x" for ln in shuffled[1:]]
    p2 = tmp_path / "shuffled.csv"
    p2.write_text("# tracker export\n" + "\n".join(shuffled) + "\n")
    m = read_measurements(p2, 7)
    np.testing.assert_allclose(m.rotation, s.measurements.rotation, rtol=1e-11)
    bad = tmp_path / "bad.csv"
    bad.write_text("q_1,q_2,fx,fy,fz,mx,my,mz,dx,dy\n0,0,1,0,0,0,0,0,0,0\n")
    with pytest.raises(FileFormatError, match="missing column.*dz"):
        read_measurements(bad, 2)
    bad.write_text("q_1,q_2,fx,fy,fz,mx,my,mz,dx,dy,dz,drx\n0,0,1,0,0,0,0,0,0,0,0,0\n")
    with pytest.raises(FileFormatError, match="drx dry drz or none"):
        read_measurements(bad, 2)
    bad.write_text("q_1,q_2,fx,fy,fz,mx,my,mz,dx,dy,dz\n0,0,1,0,0,0,0,0,0,,0\n")
    with pytest.raises(InputError, match="'dy' row 1"):
        read_measurements(bad, 2)
    with pytest.raises(InputError, match="6 measured rows for 6 parameters; need more"):
        identify_cartesian(iiwa14, TrackerMeasurements.from_arrays(s.measurements.q[:2], s.measurements.wrench[:2],
                                                                   s.measurements.displacement[:2]))


def test_tool_columns_equal_the_extended_model(iiwa14):
    """The tool part of the design matrix against a1's ExtendedVJM (tool at the TCP = the point)."""
    from stiffopt.stiffness import ExtendedVJM

    rng = np.random.default_rng(3)
    q = rng.uniform(iiwa14.lower * 0.8, iiwa14.upper * 0.8, size=(6, 7))
    F = rng.normal(size=(6, 6)) * [50, 50, 50, 5, 5, 5]
    T = tool_point(POINT)
    A = design_matrix(iiwa14, q, F, T_tip_point=T, tool_compliance="full", rotations=True)
    M = rng.normal(size=(6, 6)) * 1e-7
    Ct = M @ M.T
    iu = np.triu_indices(6)
    theta = np.concatenate([iiwa14.joint_compliance, Ct[iu]])
    model = iiwa14.with_tool(T).with_stiffness_model(ExtendedVJM(tool={"matrix": Ct.tolist()}))
    np.testing.assert_allclose(A @ theta, model.deflection(q, F), rtol=1e-10, atol=1e-16)


def test_link_parameters_and_inseparable_ones(iiwa14, tmp_path):
    """Link 4's compliance at its frame origin (ExtendedVJM as the truth): the bending rx entry is
    identified; ry is a rotation about joint 5's axis (axes 4 and 5 meet there) and rz about joint 4's,
    so they are reported inseparable from those joints, which absorb them."""
    from stiffopt.config import RobotSpec
    from stiffopt.stiffness import ExtendedVJM

    truth = [2e-8, 2e-8, 1e-8, 2e-6, 3e-6, 5e-7]
    rt = iiwa14.with_stiffness_model(ExtendedVJM(links={"iiwa_link_4": {"diagonal": truth}}))
    s = synthetic_measurements(rt, 120, point=POINT, noise=2e-6, rotation_noise=5e-6, moment=(5, 20), seed=1)
    res = identify_cartesian(iiwa14, s.measurements, T_tip_point=s.T_tip_point, links=["iiwa_link_4"],
                             sigma_displacement=2e-6, sigma_rotation=5e-6)
    by = {p.name: p for p in res.parameters}
    rx = by["iiwa_link_4_rx_rx"]
    assert rx.identified and abs(rx.value - 2e-6) < 4 * rx.se
    assert "not separable from iiwa_joint_5" in by["iiwa_link_4_ry_ry"].reason
    assert "not separable from iiwa_joint_4" in by["iiwa_link_4_rz_rz"].reason
    assert by["iiwa_joint_5"].value == pytest.approx(190e-6 + 3e-6, rel=0.003)
    assert by["iiwa_joint_4"].value == pytest.approx(160e-6 + 5e-7, rel=0.003)
    # the written file carries the model parameters: a robot built from them predicts the data
    out = tmp_path / "c.yaml"
    res.write(out)
    import yaml

    spec = yaml.safe_load(out.read_text())["stiffness"]
    r2 = RobotSpec(joint_compliance=str(out), stiffness=spec).build().with_tool(s.T_tip_point)
    pred = r2.deflection(s.measurements.q, s.measurements.wrench)
    resid = pred[:, :3] - s.displacement_true
    assert np.sqrt(np.mean(resid**2)) < 2e-6


def test_design_matrix_against_pinocchio_and_the_robot(iiwa14):
    """Rows J[:, j] (J^T F)_j at the measured point: against Pinocchio's frame Jacobian (a frame added
    at the point, LOCAL_WORLD_ALIGNED) and, summed with c, against Robot.deflection (VJM, eq. 2.5)."""
    import pinocchio as pin

    rng = np.random.default_rng(7)
    q = rng.uniform(iiwa14.lower * 0.9, iiwa14.upper * 0.9, size=(8, 7))
    F = rng.normal(size=(8, 6)) * [80, 80, 80, 8, 8, 8]
    T = tool_point(POINT)
    A = design_matrix(iiwa14, q, F, T_tip_point=T, rotations=True)
    model = iiwa14.model.copy()
    ftip = model.frames[model.getFrameId(iiwa14.tip)]
    fid = model.addFrame(pin.Frame("point", ftip.parentJoint, model.getFrameId(iiwa14.tip),
                                   ftip.placement * pin.SE3(np.eye(3), T[:3, 3].copy()), pin.FrameType.OP_FRAME))
    data = model.createData()
    for i in range(8):
        J = pin.computeFrameJacobian(model, data, iiwa14.q_to_pinocchio(q[i]), fid, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(A[i], J * (J.T @ F[i])[None, :], rtol=1e-10, atol=1e-12)
    c = rng.uniform(5e-5, 3e-4, 7)
    np.testing.assert_allclose(A @ c, iiwa14.with_tool(T).with_joint_compliance(c).deflection(q, F), rtol=1e-10,
                               atol=1e-16)


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31), st.integers(2, 6), st.floats(1e-3, 1e3), st.floats(1e-3, 1e3))
def test_wls_fit_properties(seed, p, a, w0):
    """Equal to numpy's lstsq of the weighted system; linear in y; a global weight changes nothing;
    column units scale the estimate inversely; the interval is theta +- t se."""
    rng = np.random.default_rng(seed)
    N = 5 * p + 3
    A = rng.normal(size=(N, p)) * rng.uniform(1e-6, 1e3, p)
    y = rng.normal(size=N)
    w = rng.uniform(0.5, 2.0, N)
    f = wls_fit(A, y, w)
    ref = np.linalg.lstsq(A * np.sqrt(w)[:, None], y * np.sqrt(w), rcond=None)[0]
    np.testing.assert_allclose(f.theta, ref, rtol=1e-7, atol=1e-12 * np.abs(ref).max())
    np.testing.assert_allclose(wls_fit(A, a * y, w).theta, a * f.theta, rtol=1e-9, atol=1e-300)
    g = wls_fit(A, y, w0 * w)
    np.testing.assert_allclose(g.theta, f.theta, rtol=1e-9)
    np.testing.assert_allclose(g.se, f.se, rtol=1e-9)
    s = rng.uniform(0.1, 10.0, p)
    np.testing.assert_allclose(wls_fit(A * s, y, w).theta, f.theta / s, rtol=1e-8, atol=1e-300)
    t = stats.t.ppf(0.975, N - p)
    np.testing.assert_allclose(f.ci_high - f.theta, t * f.se, rtol=1e-12)
