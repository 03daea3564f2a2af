"""Numeric IK: convergence to FK-generated targets, limits, residual Jacobians, the plugin interface."""

import numpy as np
import pytest

import stiffopt
from stiffopt.errors import InputError, ShapeError
from stiffopt.geometry import pose_from_xyz_rpy, rotation_about_z
from stiffopt.optimise.ik import IKSolver, NumericIK, joint_bounds, task_residual


@pytest.fixture(scope="module")
def drill():
    return stiffopt.load_robot("iiwa14", tool=pose_from_xyz_rpy([0, 0, 0.2]))


def _targets(robot, n, seed):
    rng = np.random.default_rng(seed)
    lo, hi = joint_bounds(robot, 0.1)
    q = lo + (hi - lo) * rng.random((n, robot.n))
    return q, robot.fk(q)


def test_solves_fk_targets_from_random_seeds(drill):
    q_true, T = _targets(drill, 64, 1)
    rng = np.random.default_rng(2)
    lo, hi = joint_bounds(drill)
    seeds = lo + (hi - lo) * rng.random((64, 7))
    q, ok = NumericIK().solve(drill, T, seeds)
    assert ok.mean() > 0.6
    Tq = drill.fk(q[ok])
    np.testing.assert_allclose(Tq[:, :3, 3], T[ok, :3, 3], atol=1e-7)
    np.testing.assert_allclose(Tq[:, :3, :3], T[ok, :3, :3], atol=1e-6)
    assert np.all(drill.within_limits(q))


def test_near_seed_converges_to_nearby_solution(drill):
    q_true, T = _targets(drill, 16, 3)
    q, ok = NumericIK().solve(drill, T, q_true + 0.05)
    assert ok.all()
    np.testing.assert_allclose(drill.fk(q)[:, :3, 3], T[:, :3, 3], atol=1e-7)


def test_limit_margin_respected(drill):
    q_true, T = _targets(drill, 32, 4)
    ik = NumericIK(margin=0.2)
    q, ok = ik.solve(drill, T, q_true)
    assert np.all(drill.within_limits(q, 0.2 - 1e-12))


def test_batch_independent_of_other_seeds(drill):
    q_true, T = _targets(drill, 8, 5)
    seeds = q_true[::-1].copy()
    qa, oka = NumericIK().solve(drill, T, seeds)
    qb, okb = NumericIK().solve(drill, T[3:4], seeds[3:4])
    assert oka[3] == okb[0]
    np.testing.assert_allclose(qa[3], qb[0], atol=1e-12)


def test_free_rotation_leaves_rotation_about_z(drill):
    q_true, T = _targets(drill, 32, 6)
    # a target rotated about its own z is the same free-rotation task
    Trot = T.copy()
    Trot[:, :3, :3] = T[:, :3, :3] @ rotation_about_z(np.linspace(0, 3, 32))
    q, ok, _ = NumericIK().solve_task(drill, Trot, q_true + 0.3, free_rotation=True)
    assert ok.mean() > 0.7
    Tq = drill.fk(q[ok])
    np.testing.assert_allclose(Tq[:, :3, 3], T[ok, :3, 3], atol=1e-7)
    np.testing.assert_allclose(Tq[:, :3, 2], T[ok, :3, 2], atol=1e-6)


def test_axial_range(drill):
    q_true, T = _targets(drill, 16, 7)
    q, ok, _ = NumericIK().solve_task(drill, T, q_true + 0.2, free_rotation=True, axial=(-0.01, 0.02))
    Tq = drill.fk(q[ok])
    s = np.einsum("bi,bi->b", Tq[:, :3, 3] - T[ok, :3, 3], T[ok, :3, 2])
    assert ok.mean() > 0.7
    assert np.all((s >= -0.01 - 1e-8) & (s <= 0.02 + 1e-8))
    lateral = Tq[:, :3, 3] - T[ok, :3, 3] - s[:, None] * T[ok, :3, 2]
    assert np.max(np.abs(lateral)) < 1e-7


@pytest.mark.parametrize("free", [False, True])
def test_residual_jacobian_matches_finite_differences_at_solution(drill, free):
    rng = np.random.default_rng(8)
    q = rng.uniform(-1, 1, (3, 7))
    T_target = drill.fk(q)  # residual zero at q: the first-order Jacobian is exact there
    h = 1e-6
    Tq, J = drill.fk_and_jacobian(q)
    r0, Jr = task_residual(Tq, J, T_target, free_rotation=free)
    np.testing.assert_allclose(r0, 0, atol=1e-9)
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = h
        rp, _ = task_residual(*drill.fk_and_jacobian(q + dq), T_target, free_rotation=free)
        rm, _ = task_residual(*drill.fk_and_jacobian(q - dq), T_target, free_rotation=free)
        np.testing.assert_allclose((rp - rm) / (2 * h), Jr[:, :, j], atol=1e-6)


def test_residual_free_rows_zero(drill):
    q = np.array([[0.1, 0.5, -0.2, -1.0, 0.3, 0.6, 0.2]])
    T = drill.fk(q)
    Tt = T.copy()
    Tt[0, :3, :3] = T[0, :3, :3] @ rotation_about_z(0.7)
    Tt[0, :3, 3] += 0.005 * Tt[0, :3, 2]
    r, Jr = task_residual(*drill.fk_and_jacobian(q), Tt, free_rotation=True, axial=(-0.01, 0.01))
    np.testing.assert_allclose(r, 0, atol=1e-12)
    np.testing.assert_allclose(Jr[0, [2, 5]], 0, atol=0)
    r, _ = task_residual(*drill.fk_and_jacobian(q), Tt)
    assert abs(r[0, 5] + 0.7) < 1e-9 and abs(r[0, 2] + 0.005) < 1e-12


def test_antipodal_axis_residual_is_pi(drill):
    q = np.zeros((1, 7))
    T = drill.fk(q)
    Tt = T.copy()
    Tt[0, :3, :3] = T[0, :3, :3] @ np.diag([1.0, -1.0, -1.0])
    r, _ = task_residual(*drill.fk_and_jacobian(q), Tt, free_rotation=True)
    assert abs(np.linalg.norm(r[0, 3:]) - np.pi) < 1e-12


def test_shape_errors(drill):
    with pytest.raises(ShapeError):
        NumericIK().solve(drill, np.eye(4), np.zeros(7))
    with pytest.raises(ShapeError):
        NumericIK().solve(drill, np.eye(4)[None], np.zeros((2, 7)))
    with pytest.raises(InputError, match="margin"):
        joint_bounds(drill, 5.0)


def test_ik_solver_is_abstract():
    with pytest.raises(TypeError):
        IKSolver()


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=30, deadline=None)
@given(phi=st.floats(-np.pi, np.pi), s=st.floats(-0.05, 0.05),
       ax=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(lambda a: np.linalg.norm(a) > 0.1))
def test_task_targets_roundtrip(phi, s, ax):
    from stiffopt.optimise import Task

    t = Task.drill([0.5, 0.1, 0.3], ax)
    T = t.targets(phi, s)
    phi2, s2 = t.pose_parameters(T)
    assert abs(np.angle(np.exp(1j * (phi2 - phi)))) < 1e-9 and abs(s2 - s) < 1e-12
    np.testing.assert_allclose(T[:3, 2], t.T_base_target[:3, 2], atol=1e-12)
    # a pose on the task has zero residual with the free rotation and a range containing s
    r, _ = task_residual(T[None], np.zeros((1, 6, 7)), t.T_base_target, free_rotation=True,
                         axial=(min(s, 0.0) - 1e-3, max(s, 0.0) + 1e-3))
    np.testing.assert_allclose(r, 0, atol=1e-9)


@pytest.mark.parametrize("free,axial", [(False, (0.0, 0.0)), (True, (0.0, 0.0)), (True, (-0.01, 0.02)),
                                        (False, (0.003, 0.003))])
def test_compiled_equals_numpy_path(drill, free, axial):
    from stiffopt._kernels import HAVE_NUMBA

    if not HAVE_NUMBA:
        pytest.skip("numba not installed")
    q_true, T = _targets(drill, 48, 9)
    rng = np.random.default_rng(10)
    lo, hi = joint_bounds(drill)
    seeds = lo + (hi - lo) * rng.random((48, 7))
    a = NumericIK(max_iter=40, compiled=False).solve_task(drill, T, seeds, free_rotation=free, axial=axial)
    b = NumericIK(max_iter=40, compiled=True).solve_task(drill, T, seeds, free_rotation=free, axial=axial)
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_allclose(a[0][a[1]], b[0][b[1]], atol=1e-9)
    # one shared target frame for all seeds
    a = NumericIK(compiled=False).solve_task(drill, T[0], q_true[:1].repeat(8, 0) + 0.1, free_rotation=free)
    b = NumericIK(compiled=True).solve_task(drill, T[0], q_true[:1].repeat(8, 0) + 0.1, free_rotation=free)
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_allclose(a[0], b[0], atol=1e-9)
