"""Stiffness metrics (thesis 3, C.24-C.25): pure functions, plugin classes, refusals."""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.stats import norm

from stiffopt import metrics, screw
from stiffopt.process import tolerance as tolerances
from stiffopt.errors import IncompatibleError, InputError, ShapeError, UnknownNameError
from stiffopt.geometry import invert_pose, pose_from_xyz_rpy, translation
from stiffopt.process import DirectionWrench, FixedWrench, Process, drilling
from stiffopt.testing import NonLinearStiffness, check_metric

EPS, L = 0.5e-3, 5e-3
T_CYL = tolerances.cylinder(EPS, L)

rpy3 = arrays(np.float64, 3, elements=st.floats(-np.pi, np.pi, allow_nan=False))
xyz3 = arrays(np.float64, 3, elements=st.floats(-0.5, 0.5, allow_nan=False))
wrench6 = arrays(np.float64, 6, elements=st.floats(-100, 100, allow_nan=False))


def spd(seed, scale=1e-5, n=6):
    A = np.random.default_rng(seed).normal(size=(n, n))
    return scale * (A @ A.T + 0.2 * np.eye(n))


def have_gchisq():
    try:
        import stiffopt.gchisq  # noqa: F401
    except ModuleNotFoundError:
        return False
    return True


needs_gchisq = pytest.mark.skipif(not have_gchisq(), reason="stiffopt.gchisq not built yet")


@pytest.fixture(scope="module")
def drill_robot():
    import stiffopt

    # the thesis' drill: TCP at the drill tip, here 0.2 m beyond the flange along z
    return stiffopt.load_robot("iiwa14", tool=translation([0.0, 0.0, 0.2]))


Q_DRILL = np.array([0.2, 0.6, -0.1, -1.3, 0.2, 0.9, 0.3])


# --- tolerance metric (3.11) ----------------------------------------------------------------
def test_tolerance_by_hand():
    C = spd(0)
    F = np.array([1.0, -2.0, -50.0, 0.1, 0.0, 0.2])
    dX = C @ F
    assert np.isclose(metrics.tolerance(C, T_CYL, F), np.sqrt(dX @ T_CYL.matrix @ dX), rtol=1e-12)
    # the plain matrix works too, and so does a Tolerance-like object with .matrix
    assert np.isclose(metrics.tolerance(C, T_CYL.matrix, F), metrics.tolerance(C, T_CYL, F))
    # 1-D example (3.4): only dx penalised, m = |dx| / eps
    T1 = np.zeros((6, 6))
    T1[0, 0] = 1 / EPS**2
    assert np.isclose(metrics.tolerance(np.eye(6) * 1e-5, T1, [10.0, 0, 0, 0, 0, 0]), 1e-4 / EPS)


def test_tolerance_is_batched_and_broadcasts():
    C = np.stack([spd(s) for s in range(12)]).reshape(3, 4, 6, 6)
    F = np.array([0, 0, -50.0, 0, 0, 0])
    m = metrics.tolerance(C, T_CYL, F)
    assert m.shape == (3, 4)
    assert np.isclose(m[1, 2], metrics.tolerance(C[1, 2], T_CYL, F))
    Fb = np.random.default_rng(1).normal(size=(3, 4, 6))
    mb = metrics.tolerance(C, T_CYL, Fb)
    assert np.isclose(mb[2, 3], metrics.tolerance(C[2, 3], T_CYL, Fb[2, 3]))


@settings(max_examples=80, deadline=None)
@given(rpy3, xyz3, wrench6)
def test_m_is_invariant_when_C_T_F_move_together(a, p, F_A):
    # C, T and F all at point/frame A; move all three to frame B (pose T_A_B in A)
    C_A = spd(5)
    T_A = (T_CYL + tolerances.angular(0.02)).matrix
    T_A_B = pose_from_xyz_rpy(p, a)
    C_B = screw.transform_compliance_by_pose(C_A, T_A_B)  # A.37
    T_B = screw.transform_tolerance_by_pose(T_A, invert_pose(T_A_B))  # C.22 (tolerance of A seen from B)
    F_B = screw.wrench_transform_from_pose(T_A_B) @ F_A  # A.19
    m_A = metrics.tolerance(C_A, T_A, F_A)
    m_B = metrics.tolerance(C_B, T_B, F_B)
    np.testing.assert_allclose(m_B, m_A, rtol=1e-7, atol=1e-9)
    # and the same for E[m^2] with the covariance moved as H S H^T
    H = screw.wrench_transform_from_pose(T_A_B)
    S_A = np.diag([1.0, 2.0, 25.0, 0.0, 0.0, 0.01])
    e_A = metrics.expected_tolerance(C_A, T_A, F_A, S_A)
    e_B = metrics.expected_tolerance(C_B, T_B, F_B, H @ S_A @ H.T)
    np.testing.assert_allclose(e_B, e_A, rtol=1e-6, atol=1e-9)


# --- relative metric (3.12-3.17) ------------------------------------------------------------
@settings(max_examples=50, deadline=None)
@given(wrench6.filter(lambda F: np.linalg.norm(F) > 1e-3))
def test_eq_3_16_absolute_is_norm_times_relative(F):
    C = spd(2)
    m_abs = metrics.tolerance(C, T_CYL, F)
    m_rel = metrics.relative_tolerance(C, T_CYL, F / np.linalg.norm(F))
    np.testing.assert_allclose(m_abs, np.linalg.norm(F) * m_rel, rtol=1e-9)
    # the direction is normalised internally
    np.testing.assert_allclose(metrics.relative_tolerance(C, T_CYL, 7 * F), m_rel, rtol=1e-12)


def test_eq_3_16_through_the_plugins(drill_robot):
    F = np.array([3.0, -4.0, -50.0])
    p_abs = Process(T_CYL, FixedWrench(F))
    p_rel = Process(T_CYL, DirectionWrench(F))
    m_abs = metrics.get_metric("tolerance").evaluate(drill_robot, Q_DRILL, p_abs)
    m_rel = metrics.get_metric("relative_tolerance").evaluate(drill_robot, Q_DRILL, p_rel)
    np.testing.assert_allclose(m_abs, np.linalg.norm(F) * m_rel, rtol=1e-10)
    # with a wrench given away from the TCP the relation holds for |F| in the frame it is given in
    W = pose_from_xyz_rpy([0.01, 0, 0.05], [0.2, 0, 0])
    m_abs = metrics.get_metric("tolerance").evaluate(drill_robot, Q_DRILL, Process(T_CYL, FixedWrench(F, pose=W)))
    m_rel = metrics.get_metric("relative_tolerance").evaluate(drill_robot, Q_DRILL, Process(T_CYL, DirectionWrench(F, pose=W)))
    np.testing.assert_allclose(m_abs, np.linalg.norm(F) * m_rel, rtol=1e-10)


# --- uncertain wrench (C.24-C.25) ------------------------------------------------------------
def test_expected_tolerance_by_formula_and_fixed_limit():
    C, S = spd(3), spd(4, scale=3.0)
    mu = np.array([1.0, 2.0, -50.0, 0.1, 0.2, 0.0])
    T = T_CYL.matrix
    expected = np.trace(T @ C @ S @ C.T) + (C @ mu) @ T @ (C @ mu)
    np.testing.assert_allclose(metrics.expected_tolerance(C, T_CYL, mu, S), expected, rtol=1e-12)
    # zero covariance: E[m^2] = m^2
    np.testing.assert_allclose(metrics.expected_tolerance(C, T_CYL, mu, np.zeros((6, 6))),
                               metrics.tolerance(C, T_CYL, mu) ** 2, rtol=1e-12)


def test_expected_tolerance_against_monte_carlo():
    rng = np.random.default_rng(11)
    C, S = spd(6), spd(7, scale=4.0)
    mu = np.array([2.0, -1.0, -50.0, 0.0, 0.3, 0.0])
    F = rng.multivariate_normal(mu, S, size=200_000)
    dX = F @ C.T
    m2 = np.einsum("ki,ij,kj->k", dX, T_CYL.matrix, dX)
    est, se = m2.mean(), m2.std() / np.sqrt(m2.size)
    assert abs(metrics.expected_tolerance(C, T_CYL, mu, S) - est) < 5 * se


def _rank1_reference(C, T, mu, sd, axis=2):
    """Exact values for F = mu + sd z e_axis, z ~ N(0, 1): m^2 = a z^2 + 2 b z + c."""
    u = C @ mu
    v = sd * C[:, axis]
    a, b, c = v @ T @ v, u @ T @ v, u @ T @ u
    E = a + c
    disc = b * b - a * (c - 1.0)
    if disc <= 0:
        P = 0.0
    else:
        z1, z2 = (-b - np.sqrt(disc)) / a, (-b + np.sqrt(disc)) / a
        P = norm.cdf(z2) - norm.cdf(z1)
    return E, P


def test_rank_one_expected_value_exact(drill_robot):
    # the thesis' 50 +- 5 N axial load: covariance of rank 1
    p = drilling()
    assert np.linalg.matrix_rank(p.wrench.cov) == 1
    C = drill_robot.compliance(Q_DRILL, axes="tcp")
    E_ref, _ = _rank1_reference(C, T_CYL.matrix, p.wrench.mean, 5.0)
    np.testing.assert_allclose(metrics.expected_tolerance(C, T_CYL, p.wrench.mean, p.wrench.cov), E_ref, rtol=1e-12)
    e = metrics.get_metric("expected_tolerance").evaluate(drill_robot, Q_DRILL, p)
    np.testing.assert_allclose(e, E_ref, rtol=1e-12)


@needs_gchisq
def test_rank_one_probability_exact():
    # a compliance scaled so that P is strictly between 0 and 1
    C = spd(8, scale=3e-6)
    T = T_CYL.matrix
    refs = []
    # the last case has a mean outside the range of the (rank-1) covariance
    for mean_x, mean_z, sd in ((0, -50.0, 5.0), (0, -20.0, 15.0), (0, -5.0, 30.0), (3.0, -20.0, 10.0)):
        mu = np.array([mean_x, 0.0, mean_z, 0.0, 0.0, 0.0])
        cov = np.diag([0.0, 0.0, sd**2, 0.0, 0.0, 0.0])
        _, P_ref = _rank1_reference(C, T, mu, sd)
        P = metrics.probability_within(C, T_CYL, mu, cov)
        assert abs(P - P_ref) < 1e-6, (mean_z, sd, P, P_ref)
        refs.append(P_ref)
    assert min(refs) < 0.05 and 0.5 < max(refs) < 0.95  # not trivially 0 or 1


@needs_gchisq
def test_probability_within_against_monte_carlo():
    rng = np.random.default_rng(12)
    C, S = spd(9, scale=2e-6), spd(10, scale=30.0)
    mu = np.array([5.0, -3.0, -40.0, 0.0, 0.5, 0.0])
    F = rng.multivariate_normal(mu, S, size=200_000)
    dX = F @ C.T
    m2 = np.einsum("ki,ij,kj->k", dX, T_CYL.matrix, dX)
    est = np.mean(m2 <= 1.0)
    se = np.sqrt(max(est * (1 - est), 1e-12) / m2.size)
    P = metrics.probability_within(C, T_CYL, mu, S)
    assert 0.0 < est < 1.0
    assert abs(P - est) < 5 * se + 1e-6
    # batched: the same value in every slot
    Pb = metrics.probability_within(np.stack([C, C]), T_CYL, mu, S)
    assert Pb.shape == (2,) and np.allclose(Pb, P, atol=1e-9)


@needs_gchisq
def test_probability_within_plugin_is_higher_better(drill_robot):
    m = metrics.get_metric("probability_within")
    assert m.better == "higher"
    p = drilling(radius=5e-3)
    v = m.evaluate(drill_robot, Q_DRILL, p)
    assert 0.0 <= v <= 1.0
    np.testing.assert_allclose(m.cost(drill_robot, Q_DRILL, p), -v)


# --- the thesis' drilling metric on the iiwa14 ------------------------------------------------
def test_thesis_drilling_metric_smoke(drill_robot):
    p = drilling()  # C.17 with eps = 0.5 mm, l = 5 mm; 50 +- 5 N axial (section 6.4)
    m = metrics.get_metric("tolerance").evaluate(drill_robot, Q_DRILL, p)
    assert np.isfinite(m) and m > 0
    # the same from the pure function on C_x at the TCP in TCP axes
    C = drill_robot.compliance(Q_DRILL, axes="tcp")
    np.testing.assert_allclose(m, metrics.tolerance(C, p.tolerance, [0, 0, -50.0, 0, 0, 0]), rtol=1e-12)
    # batched over configurations
    Q = Q_DRILL + np.linspace(-0.2, 0.2, 5)[:, None]
    mb = metrics.get_metric("tolerance").evaluate(drill_robot, Q, p)
    assert mb.shape == (5,) and np.all(np.isfinite(mb)) and np.all(mb > 0)
    # every scalar metric gives a finite value there
    for name in ("relative_tolerance", "expected_tolerance", "isometry", "translational_isometry",
                 "determinant", "axial_compliance", "screw_compliance"):
        v = metrics.get_metric(name).evaluate(drill_robot, Q_DRILL, p)
        assert np.isfinite(v) and v > 0, name


# --- the classical metrics (3.1) --------------------------------------------------------------
def test_spectral_metrics_by_hand():
    C = spd(13)
    K = np.linalg.inv(C)
    wK = np.linalg.eigvalsh(K)
    np.testing.assert_allclose(metrics.isometry(C), wK[-1] / wK[0], rtol=1e-9)
    wt = np.linalg.eigvalsh(K[:3, :3])
    np.testing.assert_allclose(metrics.translational_isometry(C), wt[-1] / wt[0], rtol=1e-9)
    np.testing.assert_allclose(metrics.isometry(C, part="translational"), wt[-1] / wt[0], rtol=1e-9)
    np.testing.assert_allclose(metrics.determinant(C), np.linalg.det(K), rtol=1e-9)
    Kd = np.diag([1e5, 2e5, 3e5, 1e3, 1e3, 1e3])
    np.testing.assert_allclose(metrics.desired_stiffness_distance(C, Kd), np.linalg.norm(K - Kd, "fro"), rtol=1e-9)
    e = metrics.eigen(C)
    np.testing.assert_allclose(e.vectors @ np.diag(e.compliance) @ e.vectors.T, C, atol=1e-15)
    np.testing.assert_allclose(e.stiffness, 1 / e.compliance)
    assert np.all(np.diff(e.compliance) >= 0)
    s = np.array([0.0, 0, 2.0, 0, 0, 0])
    assert np.isclose(metrics.screw_compliance(C, s), C[2, 2])
    assert np.isclose(metrics.screw_stiffness(C, s), 1 / C[2, 2])
    u = np.array([1.0, 0, 0, 0, 1.0, 0]) / np.sqrt(2)
    assert np.isclose(metrics.screw_compliance(C, u), u @ C @ u)
    # isotropic: isometry exactly 1
    assert np.isclose(metrics.isometry(np.eye(6) * 1e-5), 1.0)


def test_singular_compliance_gives_inf_stiffness_metrics():
    J = np.random.default_rng(0).normal(size=(6, 5))  # 5 joints: C = J J^T has rank 5
    C = 1e-5 * J @ J.T
    assert metrics.isometry(C) == np.inf
    assert metrics.translational_isometry(C) == np.inf
    assert metrics.determinant(C) == np.inf
    assert metrics.desired_stiffness_distance(C, np.eye(6)) == np.inf
    both = metrics.isometry(np.stack([C, spd(1)]))
    assert both[0] == np.inf and np.isfinite(both[1])


def test_axial_compliance_plugin_is_C22_in_tool_axes(drill_robot):
    v = metrics.get_metric("axial_compliance").evaluate(drill_robot, Q_DRILL)
    assert np.isclose(v, drill_robot.compliance(Q_DRILL, axes="tcp")[2, 2])
    s = metrics.get_metric("screw_compliance", screw=[0, 0, 1, 0, 0, 0]).evaluate(drill_robot, Q_DRILL)
    assert np.isclose(s, v)
    # default screw: the process wrench direction
    sd = metrics.get_metric("screw_compliance").evaluate(drill_robot, Q_DRILL, drilling())
    assert np.isclose(sd, v)


def test_determinant_is_higher_better_cost(drill_robot):
    m = metrics.get_metric("determinant")
    assert m.better == "higher"
    np.testing.assert_allclose(m.cost(drill_robot, Q_DRILL), -m.evaluate(drill_robot, Q_DRILL))


def test_eigen_is_a_report(drill_robot):
    m = metrics.get_metric("eigen")
    v = m.evaluate(drill_robot, Q_DRILL)
    assert v.shape == (6,)
    rep = m.report(drill_robot, Q_DRILL)
    np.testing.assert_allclose(rep.compliance, v)
    with pytest.raises(IncompatibleError, match="report"):
        m.cost(drill_robot, Q_DRILL)


# --- refusals -----------------------------------------------------------------------------------
def test_probability_within_refuses_a_fixed_wrench(drill_robot):
    m = metrics.get_metric("probability_within")
    with pytest.raises(IncompatibleError, match="needs a gaussian wrench, but the process wrench is fixed") as ei:
        m.check_compatible(drill_robot, drilling(force_std=0))
    assert "\n" not in str(ei.value)
    with pytest.raises(IncompatibleError):
        m.evaluate(drill_robot, Q_DRILL, Process(T_CYL, DirectionWrench([0, 0, 1])))


def test_relative_tolerance_refuses_a_nonlinear_model(drill_robot):
    nl = drill_robot.with_stiffness_model(NonLinearStiffness())
    p = Process(T_CYL, DirectionWrench([0, 0, -1]))
    with pytest.raises(IncompatibleError, match="needs a linear stiffness model .* 'nonlinear_check', which is not linear"):
        metrics.get_metric("relative_tolerance").evaluate(nl, Q_DRILL, p)
    # the plain tolerance metric works with it (it acts on the predicted deflection)
    v = metrics.get_metric("tolerance").evaluate(nl, Q_DRILL, Process(T_CYL, FixedWrench([0, 0, -50])))
    assert np.isfinite(v)


@pytest.mark.parametrize("name, process, match", [
    ("tolerance", Process(T_CYL, DirectionWrench([0, 0, 1])), "use 'relative_tolerance'"),
    ("tolerance", Process(None, FixedWrench([0, 0, 1])), "needs a process tolerance"),
    ("tolerance", Process(T_CYL, None), "needs a fixed or gaussian process wrench"),
    ("tolerance", None, "needs a process tolerance"),
    ("expected_tolerance", Process(T_CYL, DirectionWrench([0, 0, 1])), "direction"),
    ("screw_compliance", None, "needs the parameter screw or a process wrench"),
])
def test_incompatible_combinations(drill_robot, name, process, match):
    with pytest.raises(IncompatibleError, match=match):
        metrics.get_metric(name).evaluate(drill_robot, Q_DRILL, process)


def test_metrics_accept_process_dicts(drill_robot):
    spec = {"process": {"tolerance": {"type": "cylinder", "radius": EPS, "length": L},
                        "wrench": {"type": "fixed", "force": [0, 0, -50]}}}
    v = metrics.get_metric("tolerance").evaluate(drill_robot, Q_DRILL, spec)
    assert np.isclose(v, metrics.get_metric("tolerance").evaluate(drill_robot, Q_DRILL, drilling()))


# --- bad input to the pure functions --------------------------------------------------------------
@pytest.mark.parametrize("call, exc, match", [
    (lambda: metrics.tolerance(np.eye(5), T_CYL, np.ones(6)), ShapeError, r"C must have shape \(\.\.\., 6, 6\)"),
    (lambda: metrics.tolerance(np.eye(6), T_CYL, np.ones(5)), ShapeError, "F must have shape"),
    (lambda: metrics.tolerance(np.full((6, 6), np.nan), T_CYL, np.ones(6)), InputError, "NaN"),
    (lambda: metrics.tolerance(np.eye(6), np.triu(np.ones((6, 6))), np.ones(6)), InputError, "symmetric"),
    (lambda: metrics.tolerance(np.eye(6), -np.eye(6), np.ones(6)), InputError, "positive semi-definite"),
    (lambda: metrics.tolerance(np.eye(6), T_CYL, [0, 0, np.nan, 0, 0, 0]), InputError, "NaN"),
    (lambda: metrics.tolerance(np.zeros((3, 6, 6)), T_CYL, np.ones((2, 6))), ShapeError, "batch shapes"),
    (lambda: metrics.expected_tolerance(np.zeros((3, 6, 6)), T_CYL, np.ones((2, 6)), np.eye(6)), ShapeError, "batch shapes"),
    (lambda: metrics.relative_tolerance(np.eye(6), T_CYL, np.zeros(6)), InputError, "non-zero"),
    (lambda: metrics.expected_tolerance(np.eye(6), T_CYL, np.zeros(6), -np.eye(6)), InputError, "positive semi-definite"),
    (lambda: metrics.expected_tolerance(np.eye(6), T_CYL, np.zeros(6), np.eye(3)), ShapeError, "cov must have shape"),
    (lambda: metrics.isometry(np.eye(6), part="rot"), InputError, "part must be"),
    (lambda: metrics.screw_compliance(np.eye(6), np.zeros(6)), InputError, "non-zero"),
    (lambda: metrics.desired_stiffness_distance(np.eye(6), np.eye(3)), ShapeError, "K_desired"),
])
def test_pure_functions_reject_bad_input(call, exc, match):
    with pytest.raises(exc, match=match):
        call()


def test_get_metric_parameters():
    with pytest.raises(InputError, match="needs the parameter desired"):
        metrics.get_metric("desired_stiffness")
    m = metrics.get_metric("desired_stiffness", desired=np.eye(6) * 1e5)
    assert m.params()["desired"][0][0] == 1e5
    with pytest.raises(InputError, match="unknown parameter of metric 'screw_compliance' 'scerw'; did you mean 'screw'"):
        metrics.get_metric("screw_compliance", scerw=[0, 0, 1, 0, 0, 0])
    with pytest.raises(InputError, match="takes no parameters"):
        metrics.get_metric("tolerance", radius=1)
    with pytest.raises(UnknownNameError, match="did you mean 'tolerance'"):
        metrics.get_metric("tolerence")
    assert metrics.get_metric(m) is m


# --- conformance of every built-in ------------------------------------------------------------------
BUILTINS = ["tolerance", "relative_tolerance", "expected_tolerance", "probability_within", "isometry",
            "translational_isometry", "determinant", "desired_stiffness", "axial_compliance",
            "screw_compliance", "eigen"]


def test_builtin_names_are_registered():
    assert set(BUILTINS) <= set(metrics.metric_names())


@pytest.mark.parametrize("name", BUILTINS)
def test_check_metric_on_builtin(name):
    if name == "probability_within" and not have_gchisq():
        pytest.skip("stiffopt.gchisq not built yet")
    cls = metrics.metric_class(name)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_metric(cls)
    assert cls.name == name
