"""Tolerances (thesis 3.2, appendix C), wrench models (3.3) and Process specs."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from stiffopt import screw
from stiffopt.process import tolerance as tolerances
from stiffopt.errors import ConfigError, IncompatibleError, InputError, ShapeError, StiffoptError
from stiffopt.geometry import invert_pose, pose_from_xyz_rpy, rotation_from_rpy, translation
from stiffopt.process import (
    DirectionWrench,
    FixedWrench,
    GaussianWrench,
    Process,
    drilling,
)

EPS, L = 0.5e-3, 5e-3

small = st.floats(-1e-3, 1e-3, allow_nan=False, allow_infinity=False)
dX6 = arrays(np.float64, 6, elements=small)
rpy3 = arrays(np.float64, 3, elements=st.floats(-np.pi, np.pi, allow_nan=False))
xyz3 = arrays(np.float64, 3, elements=st.floats(-0.3, 0.3, allow_nan=False))


# --- C.17 and the builders ------------------------------------------------------------------
def test_cylinder_is_exactly_C17():
    T = tolerances.cylinder(radius=EPS, length=L)
    e2 = EPS**2
    expected = np.array([
        [2 / e2, 0, 0, 0, L / e2, 0],
        [0, 2 / e2, 0, -L / e2, 0, 0],
        [0, 0, 0, 0, 0, 0],
        [0, -L / e2, 0, L**2 / e2, 0, 0],
        [L / e2, 0, 0, 0, L**2 / e2, 0],
        [0, 0, 0, 0, 0, 0],
    ])
    assert T.matrix.shape == (6, 6)
    assert np.array_equal(T.matrix, expected)  # exactly, not approximately
    assert T.frame == "tcp"


def test_cylinder_is_lateral_at_tip_plus_lateral_at_depth_l():
    # C.12 + C.14: the second point sits at +l along tool z (A.23); moving the lateral tolerance
    # from that point to the tip with eq. C.22 reproduces C.17
    tip = tolerances.lateral(EPS)
    far = tolerances.lateral(EPS).transformed(translation([0.0, 0.0, L]))
    np.testing.assert_allclose((tip + far).matrix, tolerances.cylinder(EPS, L).matrix, rtol=1e-12, atol=1e-6)


def test_cylinder_checks_the_two_points_by_hand():
    T = tolerances.cylinder(EPS, L)
    rng = np.random.default_rng(3)
    for _ in range(20):
        d = rng.normal(scale=1e-4, size=6)
        d[3:] *= 0.05
        dx, dy, dz, rx, ry, rz = d
        m2 = (dx**2 + dy**2 + (dx + L * ry) ** 2 + (dy - L * rx) ** 2) / EPS**2  # C.12 + C.14
        np.testing.assert_allclose(T.m_squared(d), m2, rtol=1e-12)


def test_figure_3_2_two_d_case_from_the_builders():
    eps, l = 500e-6, 10e-3
    M = tolerances.drilling_2d(eps, l)
    eq_3_10 = np.array([[2 / eps**2, -l / eps**2], [-l / eps**2, l**2 / eps**2]])
    np.testing.assert_array_equal(M, eq_3_10)
    full = tolerances.cylinder(eps, l).matrix
    # (y, rx) plane: dy - l rx is exactly eq. 3.6
    np.testing.assert_array_equal(full[np.ix_([1, 3], [1, 3])], eq_3_10)
    # (x, ry) plane: dx + l ry, i.e. eq. 3.10 with dtheta = -ry
    S = np.diag([1.0, -1.0])
    np.testing.assert_array_equal(S @ full[np.ix_([0, 4], [0, 4])] @ S, eq_3_10)
    # eq. 3.9 for random deflections
    rng = np.random.default_rng(0)
    for dx, dth in rng.normal(scale=[3e-4, 3e-2], size=(10, 2)):
        v = np.array([dx, dth])
        np.testing.assert_allclose(v @ M @ v, dx**2 / eps**2 + (dx - l * dth) ** 2 / eps**2, rtol=1e-12)
    # figure 3.2's limits: (eps, 0) is on limit A (bottom) and on limit B (top): both component
    # conditions hold with equality, so the combined m^2 = 1 + 1 = 2 (outside the ellipse, C.11)
    v = np.array([eps, 0.0])
    assert np.isclose(v @ M @ v, 2.0)
    # tip on the axis, top displaced by -eps: on limit B only, so m^2 = 0 + 1
    v = np.array([0.0, eps / l])
    assert np.isclose(v @ M @ v, 1.0)


def test_sphere_lateral_angular_ellipsoid():
    d = np.array([1e-3, 2e-3, -2e-3, 0.01, 0.02, 0.03])
    assert np.isclose(tolerances.sphere(3e-3).m_squared(d), (1 + 4 + 4) / 9)
    assert np.isclose(tolerances.lateral(1e-3).m_squared(d), 5.0)
    assert np.isclose(tolerances.angular(0.01).m_squared(d), (1 + 4 + 9))
    assert np.isclose(tolerances.angular(0.01, axes="xy").m_squared(d), 5.0)
    # ellipsoid: semi-axes along rotated axes
    R = rotation_from_rpy([0.0, 0.0, np.pi / 2])  # ellipsoid x axis along tool y
    E = tolerances.ellipsoid([1e-3, 4e-3, np.inf], R)
    assert np.isclose(E.m_squared([0, 1e-3, 0, 0, 0, 0]), 1.0)
    assert np.isclose(E.m_squared([4e-3, 0, 0, 0, 0, 0]), 1.0)
    assert np.isclose(E.m_squared([0, 0, 1.0, 0, 0, 0]), 0.0)
    E6 = tolerances.ellipsoid([1e-3, 1e-3, 1e-3, 0.1, 0.1, np.inf])
    assert np.isclose(E6.m_squared([0, 0, 0, 0.1, 0, 5.0]), 1.0)
    np.testing.assert_allclose(tolerances.ellipsoid([2e-3] * 3).matrix, tolerances.sphere(2e-3).matrix)
    F = tolerances.from_matrix(tolerances.cylinder(EPS, L).matrix)
    np.testing.assert_array_equal(F.matrix, tolerances.cylinder(EPS, L).matrix)
    assert tolerances.cylinder(EPS, L).contains(np.zeros(6))


def test_sum_is_eq_C3_and_sum_builtin():
    a, b = tolerances.lateral(1e-3), tolerances.angular(0.01)
    np.testing.assert_array_equal((a + b).matrix, a.matrix + b.matrix)
    np.testing.assert_array_equal(sum([a, b]).matrix, a.matrix + b.matrix)
    moved = a.transformed(translation([0, 0, 0.1]), frame="flange")
    with pytest.raises(InputError, match="different frames"):
        a + moved


@settings(max_examples=200, deadline=None)
@given(dX6, st.floats(1e-4, 1e-2), st.floats(0, 2e-2), st.floats(1e-3, 0.1))
def test_C10_combined_tolerance_implies_each_component(d, eps, l, ang):
    parts = [tolerances.cylinder(eps, l), tolerances.sphere(2 * eps), tolerances.angular(ang, "xy")]
    combined = sum(parts[1:], parts[0])
    m2 = combined.m_squared(d)
    each = [p.m_squared(d) for p in parts]
    np.testing.assert_allclose(m2, sum(each), rtol=1e-9, atol=1e-12)  # C.5 / C.9
    if m2 <= 1.0:  # C.10
        assert all(e <= 1.0 + 1e-12 for e in each)


def test_C11_converse_does_not_hold():
    a, b = tolerances.lateral(1e-3), tolerances.sphere(1e-3)
    d = np.array([0.9e-3, 0, 0, 0, 0, 0])
    assert a.m_squared(d) <= 1 and b.m_squared(d) <= 1
    assert (a + b).m_squared(d) > 1


@settings(max_examples=80, deadline=None)
@given(rpy3, xyz3, dX6)
def test_transformed_tolerance_gives_same_m_for_rigid_displacements(a, p, d):
    # tolerance at the origin of D; T_C_D pose of D in C. A rigid displacement dX_C at C's origin
    # moves D's origin by xH^{DC}_{BA} dX_C (A.27) with R_DC = R_C_D^T, r = p_C_D in C.
    T_C_D = pose_from_xyz_rpy(p, a)
    tol_D = tolerances.cylinder(EPS, L)
    tol_C = tol_D.transformed(T_C_D, frame="C")
    dX_D = screw.twist_transform_from_pose(T_C_D) @ d
    np.testing.assert_allclose(tol_C.m_squared(d), tol_D.m_squared(dX_D), rtol=1e-8, atol=1e-10)
    # .at() is the same move, to the TCP
    np.testing.assert_allclose(tol_D.at(T_C_D).matrix, tol_C.matrix)
    # moving back recovers the original
    np.testing.assert_allclose(tol_C.transformed(invert_pose(T_C_D)).matrix, tol_D.matrix,
                               rtol=1e-9, atol=1e-9 * np.abs(tol_D.matrix).max())


# --- validation -----------------------------------------------------------------------------
@pytest.mark.parametrize("bad, match", [
    (np.triu(np.ones((6, 6))), "symmetric"),
    (np.diag([1.0, -1.0, 1, 1, 1, 1]), "positive semi-definite"),
    (np.full((6, 6), np.nan), "NaN"),
    (np.eye(5), "shape"),
    ("abc", "numbers|shape"),
])
def test_from_matrix_rejects_bad_input(bad, match):
    with pytest.raises(InputError, match=match) as ei:
        tolerances.from_matrix(bad)
    assert "\n" not in str(ei.value)


@pytest.mark.parametrize("call, match", [
    (lambda: tolerances.cylinder(-1e-3, 5e-3), "radius must be > 0"),
    (lambda: tolerances.cylinder(0.0, 5e-3), "radius must be > 0"),
    (lambda: tolerances.cylinder(1e-3, -5e-3), "length must be >= 0"),
    (lambda: tolerances.cylinder(float("nan"), 5e-3), "radius must be finite"),
    (lambda: tolerances.sphere(-1), "radius"),
    (lambda: tolerances.angular(0.01, axes="xq"), "axes"),
    (lambda: tolerances.ellipsoid([1, 2]), "3 or 6"),
    (lambda: tolerances.ellipsoid([1, -2, 3]), "> 0"),
    (lambda: tolerances.ellipsoid([1, 2, 3], np.ones((3, 3))), "rotation"),
])
def test_builders_reject_bad_values(call, match):
    with pytest.raises(InputError, match=match):
        call()


# --- wrench models --------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(rpy3, xyz3, arrays(np.float64, 6, elements=st.floats(-100, 100, allow_nan=False)), dX6)
def test_wrench_moved_to_tcp_does_the_same_work(a, p, F_W, d):
    # power of the wrench at W equals that of the moved wrench at the TCP for any rigid twist
    T_tcp_W = pose_from_xyz_rpy(p, a)
    F_tcp = FixedWrench(F_W[:3], F_W[3:], pose=T_tcp_W).wrench
    dX_W = screw.twist_transform_from_pose(T_tcp_W) @ d  # twist at the TCP -> at W, in W axes
    np.testing.assert_allclose(F_W @ dX_W, F_tcp @ d, rtol=1e-9, atol=1e-9)


def test_force_offset_along_tool_z_by_hand():
    # 10 N along tool x applied 0.1 m further along tool z: moment at the TCP r x F = (0, 1, 0)
    w = FixedWrench([10.0, 0, 0], pose=translation([0, 0, 0.1]))
    np.testing.assert_allclose(w.wrench, [10, 0, 0, 0, 1.0, 0], atol=1e-15)
    assert w.kind == "fixed" and np.all(w.cov == 0)


def test_gaussian_wrench_rank_one_and_moved_covariance():
    g = GaussianWrench(mean=[0, 0, -50, 0, 0, 0], std=[0, 0, 5, 0, 0, 0])
    assert g.kind == "gaussian"
    assert np.linalg.matrix_rank(g.cov) == 1
    assert g.cov[2, 2] == 25.0
    T_tcp_W = pose_from_xyz_rpy([0.01, 0.02, 0.1], [0.1, -0.2, 0.3])
    g2 = GaussianWrench(mean=[1, 2, 3, 0, 0, 0], cov=np.diag([1.0, 2, 3, 0, 0, 0]), pose=T_tcp_W)
    H = screw.wrench_transform_from_pose(invert_pose(T_tcp_W))
    np.testing.assert_allclose(g2.mean, H @ [1, 2, 3, 0, 0, 0])
    np.testing.assert_allclose(g2.cov, H @ np.diag([1.0, 2, 3, 0, 0, 0]) @ H.T)


def test_direction_wrench_is_unit_in_its_frame():
    u = DirectionWrench([0, 0, -3.0])
    np.testing.assert_allclose(u.direction, [0, 0, -1, 0, 0, 0])
    assert u.kind == "direction"
    with pytest.raises(InputError, match="non-zero"):
        DirectionWrench([0, 0, 0])


@pytest.mark.parametrize("call, match", [
    (lambda: GaussianWrench([0] * 6, cov=np.diag([1.0, -1, 1, 1, 1, 1])), "positive semi-definite"),
    (lambda: GaussianWrench([0] * 6, cov=np.triu(np.ones((6, 6)))), "symmetric"),
    (lambda: GaussianWrench([0] * 6, cov=np.eye(3)), "shape"),
    (lambda: GaussianWrench([0, 0, np.nan, 0, 0, 0]), "NaN"),
    (lambda: GaussianWrench([0] * 5), "6 values"),
    (lambda: GaussianWrench([0] * 6, std=[0, 0, -5, 0, 0, 0]), ">= 0"),
    (lambda: FixedWrench([1, 2]), "3 values"),
    (lambda: FixedWrench([1, 2, 3], pose=np.ones((4, 4))), "rigid"),
])
def test_wrench_models_reject_bad_input(call, match):
    with pytest.raises(InputError, match=match):
        call()


# --- Process and its YAML form --------------------------------------------------------------
def test_process_from_spec_contract_example():
    import yaml

    text = """
process:
  tolerance: {type: cylinder, radius: 0.5e-3, length: 5e-3}
  wrench: {type: gaussian, mean: [0, 0, -50, 0, 0, 0], std: [0, 0, 5, 0, 0, 0]}
"""
    p = Process.from_spec(yaml.safe_load(text))
    np.testing.assert_array_equal(p.tolerance.matrix, tolerances.cylinder(0.5e-3, 5e-3).matrix)
    assert p.wrench.kind == "gaussian" and p.wrench.cov[2, 2] == 25.0
    # YAML 1.1 reads 5e-3 (no dot) as a string: accepted as a number
    p2 = Process.from_spec(yaml.safe_load("tolerance: {type: cylinder, radius: 5e-4, length: 5e-3}"))
    np.testing.assert_array_equal(p2.tolerance.matrix, p.tolerance.matrix)
    assert p2.wrench is None
    # round trip
    p3 = Process.from_spec(p.to_spec())
    np.testing.assert_allclose(p3.tolerance.matrix, p.tolerance.matrix)
    np.testing.assert_allclose(p3.wrench.cov, p.wrench.cov)


def test_process_spec_list_sum_and_poses():
    spec = {"tolerance": [{"type": "lateral", "radius": 1e-3},
                          {"type": "lateral", "radius": 1e-3, "at": {"xyz": [0, 0, 5e-3]}}],
            "wrench": {"type": "fixed", "force": [0, 0, -10], "at": {"xyz": [0, 0, 0.1]}}}
    p = Process.from_spec(spec)
    np.testing.assert_allclose(p.tolerance.matrix, tolerances.cylinder(1e-3, 5e-3).matrix, atol=1e-6)
    assert p.wrench.kind == "fixed"
    p = Process.from_spec({"tolerance": {"type": "angular", "angle": 0.01, "axes": "xy"},
                           "wrench": {"type": "direction", "direction": [0, 0, 1]}})
    assert p.wrench.kind == "direction"
    p = Process.from_spec({"tolerance": {"type": "ellipsoid", "semi_axes": [1e-3, 2e-3, 3e-3], "rpy": [0, 0, 0.3]},
                           "wrench": {"type": "gaussian", "mean": [0] * 6, "cov": np.eye(6).tolist()}})
    assert p.tolerance.matrix.shape == (6, 6)


def test_process_plugin_drilling():
    p = Process.from_spec({"process": {"type": "drilling"}})
    d = drilling()
    np.testing.assert_array_equal(p.tolerance.matrix, tolerances.cylinder(0.5e-3, 5e-3).matrix)
    np.testing.assert_array_equal(p.wrench.mean, d.wrench.mean)
    assert p.wrench.mean[2] == -50.0 and p.wrench.cov[2, 2] == 25.0
    assert drilling(force_std=0).wrench.kind == "fixed"
    with pytest.raises(ConfigError, match="process.type: unknown process 'driling'; did you mean 'drilling'"):
        Process.from_spec({"type": "driling"})


@pytest.mark.parametrize("spec, match", [
    ({"tolerance": {"type": "cylinder", "radius": -1e-3, "length": 5e-3}}, r"^process\.tolerance: radius must be > 0"),
    ({"tolerance": {"type": "cylinder", "radius": 1e-3}}, r"^process\.tolerance\.length: required"),
    ({"tolerance": {"type": "cylindr", "radius": 1e-3}}, r"^process\.tolerance\.type: unknown tolerance type 'cylindr'; did you mean 'cylinder'"),
    ({"tolerance": {"type": "sphere", "radius": 1e-3, "lenght": 1}}, r"^process\.tolerance\.lenght: unknown field"),
    ({"tolerance": {"type": "matrix", "matrix": np.triu(np.ones((6, 6))).tolist()}}, r"^process\.tolerance: .*symmetric"),
    ({"tolerance": {"type": "matrix", "matrix": np.diag([1.0, -1, 1, 1, 1, 1]).tolist()}}, "positive semi-definite"),
    ({"tolerance": [{"type": "sphere", "radius": 1e-3}, {"type": "sphere", "radius": "x"}]}, r"^process\.tolerance\[1\]: radius must be a number"),
    ({"wrench": {"type": "gaussian", "mean": [0] * 6, "cov": np.diag([1.0, -1, 1, 1, 1, 1]).tolist()}}, r"^process\.wrench\.cov: must be positive semi-definite"),
    ({"wrench": {"type": "gaussian", "mean": [0, 0, float("nan"), 0, 0, 0]}}, r"^process\.wrench\.mean: contains NaN"),
    ({"wrench": {"type": "gaussian", "mean": [0] * 5}}, r"^process\.wrench\.mean: must have 6 values"),
    ({"wrench": {"type": "fixed", "force": [1, 2]}}, r"^process\.wrench\.force: must have 3 values"),
    ({"wrench": {"type": "fixed"}}, r"^process\.wrench\.force"),
    ({"wrench": {"type": "gauss", "mean": [0] * 6}}, "did you mean 'gaussian'"),
    ({"tolerance": {"type": "sphere", "radius": 1e-3, "at": {"xyz": [0, 0]}}}, r"^process\.tolerance\.at\.xyz"),
    ({"wrenches": {}}, r"^process\.wrenches: unknown field"),
    (["not", "a", "mapping"], r"^process must be a mapping"),
])
def test_process_spec_errors_name_the_field(spec, match):
    with pytest.raises(ConfigError, match=match) as ei:
        Process.from_spec(spec)
    assert "\n" not in str(ei.value)


def test_process_coerces_arrays():
    p = Process(tolerances.cylinder(EPS, L).matrix, [0, 0, -50, 0, 0, 0])
    assert p.wrench.kind == "fixed" and p.tolerance.frame == "tcp"
    with pytest.raises(InputError, match="wrench must be"):
        Process(None, [1, 2, 3])
    assert issubclass(IncompatibleError, StiffoptError) and issubclass(ShapeError, InputError)


def test_direction_wrench_spec_round_trip_keeps_its_frame():
    W = pose_from_xyz_rpy([0.0, 0.01, 0.1], [0.3, 0.0, 0.0])
    u = DirectionWrench([1.0, 0.0, -2.0], pose=W)
    back = Process.from_spec(Process(None, u).to_spec()).wrench
    np.testing.assert_allclose(back.direction, u.direction, atol=1e-15)
    assert back.magnitude == 1.0


def test_the_tolerances_alias_is_deprecated_and_names_the_importer():
    """``stiffopt.tolerances`` (issue 21): importing it warns once, naming ``stiffopt.process`` and
    pointing at the importing line (not at stiffopt or importlib); the objects are the same."""
    import importlib
    import sys
    import warnings

    import stiffopt
    from stiffopt import process

    for how in ("import", "attribute"):
        sys.modules.pop("stiffopt.tolerances", None)
        stiffopt.__dict__.pop("tolerances", None)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            mod = importlib.import_module("stiffopt.tolerances") if how == "import" else stiffopt.tolerances
        dep = [w for w in caught if issubclass(w.category, DeprecationWarning)]
        assert len(dep) == 1, (how, [str(w.message) for w in caught])
        assert "stiffopt.process" in str(dep[0].message)
        assert dep[0].filename == __file__, (how, dep[0].filename)
        assert mod.cylinder is process.cylinder and mod.Tolerance is process.Tolerance
        assert sorted(mod.__all__) == sorted(n for n in mod.__all__ if getattr(process, n) is getattr(mod, n))
