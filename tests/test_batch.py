"""Chunked batched evaluation equals the per-configuration Pinocchio path (issue 8)."""

import numpy as np
import pinocchio as pin
import pytest

import stiffopt
from stiffopt import batch

from conftest import random_q


def _c17(eps=0.5e-3, l=5e-3):
    T = np.zeros((6, 6))
    T[0, 0] = T[1, 1] = 2 / eps**2
    T[0, 4] = T[4, 0] = l / eps**2
    T[1, 3] = T[3, 1] = -l / eps**2
    T[3, 3] = T[4, 4] = l**2 / eps**2
    return T


@pytest.fixture(scope="module")
def drill():
    T = np.eye(4)
    T[2, 3] = 0.2
    return stiffopt.load_robot("iiwa14", tool=T)


def _pin_reference(robot, q, T_tol, F, S):
    model = pin.Model(robot.model)
    fid_tip = model.getFrameId(robot.tip)
    fr = model.frames[fid_tip]
    model.addFrame(pin.Frame("tcp", fr.parentJoint, fid_tip, fr.placement * pin.SE3(robot.T_tip_tcp),
                             pin.FrameType.OP_FRAME))
    fid = model.getFrameId("tcp")
    data = model.createData()
    m, e, Cs = [], [], []
    for x in q:
        J = pin.computeFrameJacobian(model, data, x, fid, pin.ReferenceFrame.LOCAL)
        C = J @ np.diag(robot.joint_compliance) @ J.T
        dX = C @ F
        m.append(np.sqrt(dX @ T_tol @ dX))
        e.append(np.trace(T_tol @ C @ S @ C.T) + dX @ T_tol @ dX)
        Cs.append(C)
    return np.array(m), np.array(e), np.array(Cs)


def test_batched_equals_pinocchio_per_configuration(drill):
    q = random_q(drill, 300, seed=31)
    T_tol, F, S = _c17(), np.array([0, 0, -50.0, 0, 0, 0]), np.diag([0, 0, 25.0, 0, 0, 0])
    m_ref, e_ref, C_ref = _pin_reference(drill, q, T_tol, F, S)
    np.testing.assert_allclose(batch.compliance(drill, q, chunk=64), C_ref, rtol=0, atol=1e-12 * np.abs(C_ref).max())
    np.testing.assert_allclose(batch.tolerance_metric(drill, q, T_tol, F, chunk=77), m_ref, rtol=1e-12)
    np.testing.assert_allclose(batch.expected_tolerance(drill, q, T_tol, F, S, chunk=50), e_ref, rtol=1e-11)


def test_chunking_does_not_change_results_and_keeps_shape(drill):
    q = random_q(drill, 120, seed=32).reshape(4, 30, 7)
    T_tol, F = _c17(), np.array([1.0, 2, -50, 0, 0, 0.1])
    a = batch.tolerance_metric(drill, q, T_tol, F, chunk=1)
    b = batch.tolerance_metric(drill, q, T_tol, F, chunk=10_000)
    assert a.shape == (4, 30)
    np.testing.assert_array_equal(a, b)


def test_numpy_fallback_equals_compiled(drill, monkeypatch):
    q = random_q(drill, 70, seed=33)
    T_tol, F = _c17(), np.array([0, 0, -50.0, 0, 0, 0])
    fast = batch.tolerance_metric(drill, q, T_tol, F)
    monkeypatch.setenv("STIFFOPT_NO_NUMBA", "1")
    slow = batch.tolerance_metric(drill, q, T_tol, F)
    np.testing.assert_allclose(fast, slow, rtol=1e-12)


def test_bad_input(drill):
    with pytest.raises(stiffopt.ShapeError, match="T_tol must have shape"):
        batch.tolerance_metric(drill, np.zeros(7), np.eye(3), np.zeros(6))
    with pytest.raises(stiffopt.InputError, match="wrench contains NaN"):
        batch.tolerance_metric(drill, np.zeros(7), np.eye(6), [np.nan] * 6)
    with pytest.raises(stiffopt.InputError, match="chunk must be >= 1"):
        batch.tolerance_metric(drill, np.zeros(7), np.eye(6), np.zeros(6), chunk=0)


def test_tolerance_metric_plugin_fast_path_equals_generic_path(drill):
    from stiffopt import metrics
    from stiffopt.process import tolerance as tolerances
    from stiffopt.metrics.base import Metric
    from stiffopt.process import FixedWrench, Process

    proc = Process(tolerance=tolerances.cylinder(radius=0.5e-3, length=5e-3),
                   wrench=FixedWrench(force=[0, 0, -50], moment=[0, 0, 0]))
    q = random_q(drill, 40, seed=34)
    m = metrics.get_metric("tolerance")
    fast = m.evaluate(drill, q, proc)
    generic = Metric.evaluate(m, drill, q, proc)  # C_x then the pure function
    np.testing.assert_allclose(fast, generic, rtol=1e-12)


def test_batch_refuses_indefinite_or_asymmetric_tolerance(drill):
    q = random_q(drill, 3, seed=35)
    with pytest.raises(stiffopt.InputError, match="semi-definite|indefinite"):
        batch.tolerance_metric(drill, q, np.diag([-1e6, 0, 0, 0, 0, 0.0]), np.ones(6))
    with pytest.raises(stiffopt.InputError, match="symmetric"):
        batch.expected_tolerance(drill, q, np.triu(np.ones((6, 6))), np.ones(6), np.eye(6))


def test_vjm_subclass_is_not_bypassed_by_the_fused_kernel(drill):
    from stiffopt.stiffness import VJM

    class HalfVJM(VJM):
        name = "half_vjm"

        def compliance(self, robot, q, axes="base"):
            return 0.5 * super().compliance(robot, q, axes)

    q = random_q(drill, 5, seed=36)
    T_tol, F = _c17(), np.array([0, 0, -50.0, 0, 0, 0])
    full = batch.tolerance_metric(drill, q, T_tol, F)
    half = batch.tolerance_metric(drill.with_stiffness_model(HalfVJM()), q, T_tol, F)
    np.testing.assert_allclose(half, 0.5 * full, rtol=1e-12)  # m is linear in C for a fixed F
