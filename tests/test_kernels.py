"""The compiled kernel family (stiffopt._kernels) against the numpy oracle and Pinocchio, and the
one-time compile notice."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from stiffopt import kinematics as kin

pytestmark = pytest.mark.skipif(not kin.use_compiled(), reason="numba not available")


def random_q(robot, n, seed):
    rng = np.random.default_rng(seed)
    return robot.lower + (robot.upper - robot.lower) * rng.random((n, robot.n))


@pytest.fixture(scope="module")
def drill():
    import stiffopt

    return stiffopt.load_robot("iiwa14", tool=np.array([[1, 0, 0, 0.01], [0, 1, 0, -0.02], [0, 0, 1, 0.2],
                                                       [0, 0, 0, 1.0]]))


def _oracle(robot, q):
    T, J = kin.fk_and_jacobian_numpy(robot.chain, q)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    Jt = np.concatenate([Rt @ J[..., :3, :], Rt @ J[..., 3:, :]], axis=-2)
    return T, J, Jt


@pytest.mark.parametrize("N", [1, 2, 4, 5, 63, 64, 65, 300])
def test_every_kernel_equals_the_numpy_oracle_for_single_and_batched_calls(drill, N):
    from stiffopt import _kernels as K

    q = random_q(drill, N, seed=N)
    T, J, Jt = _oracle(drill, q)
    c = drill.joint_compliance
    Tk, Jk = K.fk_jacobian(drill.chain, q)
    np.testing.assert_allclose(Tk, T, rtol=0, atol=1e-12)
    np.testing.assert_allclose(Jk, J, rtol=0, atol=1e-12)
    np.testing.assert_allclose(K.fk_jacobian(drill.chain, q, True)[1], Jt, rtol=0, atol=1e-12)
    np.testing.assert_allclose(K.fk_only(drill.chain, q), T, rtol=0, atol=1e-12)
    C = (Jt * c) @ np.swapaxes(Jt, -1, -2)
    Cb = (J * c) @ np.swapaxes(J, -1, -2)
    scale = np.abs(C).max()
    np.testing.assert_allclose(K.compliance_tcp(drill.chain, c, q), C, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(K.compliance_tcp(drill.chain, c, q, False), Cb, rtol=0, atol=1e-12 * scale)
    F = np.array([3.0, -2.0, -50.0, 0.4, -0.2, 0.3])
    dX = C @ F
    np.testing.assert_allclose(K.deflection_tcp(drill.chain, c, q, F), dX, rtol=0,
                               atol=1e-12 * np.abs(dX).max())
    np.testing.assert_allclose(K.deflection_tcp(drill.chain, c, q, F, False), Cb @ F, rtol=0,
                               atol=1e-12 * np.abs(dX).max())
    Fs = np.random.default_rng(1).normal(size=(N, 6))
    np.testing.assert_allclose(K.deflection_tcp(drill.chain, c, q, Fs), (C @ Fs[..., None])[..., 0],
                               rtol=0, atol=1e-12 * scale * 10)
    A = np.random.default_rng(2).normal(size=(6, 6))
    Ttol = A @ A.T
    m = np.sqrt(np.einsum("ni,ij,nj->n", dX, Ttol, dX))
    np.testing.assert_allclose(K.tolerance_metric(drill.chain, c, q, Ttol, F), m, rtol=1e-12)
    np.testing.assert_allclose(K.tolerance_from_compliance(C, Ttol, F), m, rtol=1e-12)


def test_fast_sine_cosine_beyond_a_turn_and_for_huge_angles(drill):
    from stiffopt import _kernels as K

    q = random_q(drill, 70, seed=5)
    for shift in (2 * np.pi * 3, -2 * np.pi * 50, 1e4 + 0.3, 2 * np.pi * 1e6):
        qs = q + shift
        np.testing.assert_allclose(K.fk_only(drill.chain, qs), kin.fk_numpy(drill.chain, qs), rtol=0,
                                   atol=1e-12)


def test_single_configuration_public_calls_equal_the_oracle(drill):
    from stiffopt import metrics
    from stiffopt.process import cylinder

    q = random_q(drill, 1, seed=9)[0]
    _, J, Jt = _oracle(drill, q)
    c = drill.joint_compliance
    C = (Jt * c) @ Jt.T
    Cb = (J * c) @ J.T
    np.testing.assert_allclose(drill.compliance(q, axes="tcp"), C, rtol=0, atol=1e-12 * np.abs(C).max())
    np.testing.assert_allclose(drill.compliance(q), Cb, rtol=0, atol=1e-12 * np.abs(C).max())
    F = np.array([0.0, 0, -50, 0, 0, 0])
    np.testing.assert_allclose(drill.deflection(q, F), Cb @ F, rtol=0, atol=1e-12 * np.abs(Cb @ F).max())
    T = cylinder(radius=0.5e-3, length=5e-3).matrix
    dX = C @ F
    m = metrics.tolerance(drill.compliance(q, axes="tcp"), T, F)
    assert np.ndim(m) == 0
    assert m == pytest.approx(np.sqrt(dX @ T @ dX), rel=1e-12)
    # the checked path reports bad entries after the compiled pass declined them
    Cn = C.copy()
    Cn[2, 3] = np.nan
    with pytest.raises(Exception, match="NaN"):
        metrics.tolerance(Cn, T, F)


def test_check_q_compiled_equals_numpy_messages(drill, monkeypatch):
    import stiffopt

    q = random_q(drill, 6, seed=3)
    q[4, 2] = drill.upper[2] + 0.1
    q[5, 1] = drill.lower[1] - 0.2
    msgs = []
    for flag in (True, False):
        kin.set_compiled(flag)
        try:
            with pytest.raises(stiffopt.JointLimitError) as e:
                drill.check_q(q)
            msgs.append(str(e.value))
            with pytest.raises(stiffopt.InputError, match="NaN or inf"):
                drill.check_q(np.where(np.arange(7) == 3, np.inf, q[0]))
            assert drill.check_q(q, limits="ignore") is not None
            with pytest.warns(UserWarning, match="outside the joint limits"):
                drill.check_q(q, limits="warn")
        finally:
            kin.set_compiled(None)
    assert msgs[0] == msgs[1] and "q[2]" in msgs[0]


def test_ik_kernel_equals_numpy_reference_with_and_without_stall_stop(drill):
    from stiffopt.optimise import NumericIK
    from stiffopt.optimise.ik import joint_bounds

    lo, hi = joint_bounds(drill, 0.05)
    rng = np.random.default_rng(7)
    T = drill.fk(lo + (hi - lo) * rng.random((40, 7)))
    seeds = lo + (hi - lo) * rng.random((40, 7))
    for stall in (0, 6):
        out = []
        for compiled in (True, False):
            ik = NumericIK(max_iter=40, compiled=compiled, stall=stall)
            q, ok, it = ik.solve_task(drill, T, seeds, bounds=(lo, hi))
            out.append((q, ok, it))
        np.testing.assert_array_equal(out[0][1], out[1][1])
        np.testing.assert_allclose(out[0][0], out[1][0], rtol=0, atol=1e-8)  # LAPACK vs compiled rounding: machine-dependent at 1e-9
        assert out[0][2] == out[1][2]


def _run_fresh(tmp_path, code):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("STIFFOPT_NO_NUMBA", None)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=1200)


@pytest.mark.slow
def test_compile_notice_once_and_only_when_compiling(tmp_path):
    code = ("import numpy as np, stiffopt\n"
            "r = stiffopt.load_robot('iiwa14')\n"
            "q = np.zeros((2, 7))\n"
            "r.fk(q); r.fk(q[0]); r.fk(q + 0.1)\n"
            "print('ok')\n")
    first = _run_fresh(tmp_path, code)
    assert first.returncode == 0, first.stderr
    assert first.stderr.count("compiling kernels, first run only") == 1
    assert "compiling fk_batch1" in first.stderr
    second = _run_fresh(tmp_path, code)
    assert second.returncode == 0, second.stderr
    assert "compiling" not in second.stderr
    assert second.stdout.strip() == "ok"


def test_task_rows_kernel_equals_task_residual(drill):
    from stiffopt import _kernels as K
    from stiffopt.optimise.ik import task_residual

    q = random_q(drill, 30, seed=11)
    Tt = drill.fk(random_q(drill, 30, seed=12))
    for free, axial in ((False, (0.0, 0.0)), (True, (0.0, 0.0)), (True, (-0.01, 0.02)), (False, (0.005, 0.005))):
        Tq, J = kin.fk_and_jacobian_numpy(drill.chain, q)
        for T in (Tt, Tt[3]):
            r, Jr = task_residual(Tq, J, T, free_rotation=free, axial=axial)
            rk, Jrk = K.task_rows(drill.chain, q, T, free_rotation=free, axial=axial)
            np.testing.assert_allclose(rk, r, rtol=0, atol=1e-12)
            np.testing.assert_allclose(Jrk, Jr, rtol=0, atol=1e-12)


_KEY_CODE = ("from stiffopt._kernels import extended, gravity, vjm\n"
             "for d in (vjm.fk_batch, vjm.fk_batch1, vjm.tolerance_batch, extended._tolerance_lanes,"
             " gravity.gravity_sag_batch):\n"
             "    print(d.__name__, type(d._cache).__name__, d._cache._index_key((), d.targetctx.codegen())[2])\n")


def test_factory_made_kernels_keep_one_disk_cache_key_across_processes(tmp_path):
    """The batch kernels made by lanes.lane_kernel are closures over their per-lane body; numba keys a
    closure's disk cache on the pickled cell contents, and a pickled kernel carries a new random id
    in every process, so without lanes._FactoryCache they would be compiled again in every process.
    The key (no compilation needed) is the same in a fresh process, and differs between kernels."""
    env = dict(os.environ)
    env.pop("STIFFOPT_NO_NUMBA", None)
    runs = [subprocess.run([sys.executable, "-c", _KEY_CODE], capture_output=True, text=True, env=env,
                           timeout=300) for _ in range(2)]
    for r in runs:
        assert r.returncode == 0, r.stderr
    lines = runs[0].stdout.splitlines()
    assert lines == runs[1].stdout.splitlines()
    assert len(lines) == 5 and all(" _FactoryCache " in ln for ln in lines)
    assert len({ln.split(" ", 2)[2] for ln in lines}) == 5  # one key per kernel (body and LC captured)
    assert [ln.split()[0] for ln in lines] == ["fk_batch", "fk_batch1", "tolerance_batch", "_tolerance_lanes",
                                               "gravity_sag_batch"]
