"""One configuration through the public API (issue 16): the fused check-and-compute kernel
(``_kernels.vjm_one``) behind ``Robot.compliance`` / ``Robot.deflection`` and the one-matrix path of
``metrics.tolerance`` equal the numpy reference to 1e-12, raise the same one-line errors as the
checked batch path, and never bypass a stiffness model that overrides the method."""

from __future__ import annotations

import numpy as np
import pytest

import stiffopt
from stiffopt import batch, kinematics as kin, metrics
from stiffopt.errors import InputError, JointLimitError, ShapeError, StiffoptError
from stiffopt.stiffness import VJM
from stiffopt.stiffness.vjm import vjm_compliance

pytestmark = pytest.mark.skipif(not kin.use_compiled(), reason="numba not available")

T_TOL = np.diag([2 / 0.5e-3**2] * 2 + [1.0, 1e2, 1e2, 0.0])
F = np.array([3.0, -4.0, -50.0, 0.5, -0.2, 0.1])


@pytest.fixture(scope="module")
def robot():
    T = np.array([[0, -1, 0, 0.01], [1, 0, 0, -0.02], [0, 0, 1, 0.2], [0, 0, 0, 1.0]])
    return stiffopt.load_robot("iiwa14", tool=T)


def _qs(robot, k=12, seed=3):
    rng = np.random.default_rng(seed)
    return robot.lower + (robot.upper - robot.lower) * rng.random((k, robot.n))


def _reference(robot, q, axes):
    """numpy oracle: C_x = J C_q J^T (eq. 2.4) at the TCP, base or TCP axes."""
    T, J = kin.fk_and_jacobian_numpy(robot.chain, q)
    if axes == "tcp":
        R = T[:3, :3].T
        J = np.vstack([R @ J[:3], R @ J[3:]])
    return vjm_compliance(J, robot.joint_compliance)


@pytest.mark.parametrize("axes", ["base", "tcp"])
def test_single_compliance_and_deflection_equal_the_numpy_reference(robot, axes):
    for q in _qs(robot):
        C_ref = _reference(robot, q, axes)
        scale = np.abs(C_ref).max()
        C = robot.compliance(q, axes=axes)
        assert C.shape == (6, 6)
        assert np.abs(C - C_ref).max() <= 1e-12 * scale
        dX = robot.deflection(q, F, axes=axes)
        dX_ref = C_ref @ F
        assert dX.shape == (6,)
        assert np.abs(dX - dX_ref).max() <= 1e-12 * np.abs(dX_ref).max()
        # the single call equals the batched (unfused) path too
        assert np.abs(C - robot.compliance(q[None], axes=axes)[0]).max() <= 1e-12 * scale


def test_single_tolerance_metric_equals_the_formula_and_the_fused_batch(robot):
    for q in _qs(robot, 6):
        C = robot.compliance(q, axes="tcp")
        m = metrics.tolerance(C, T_TOL, F)
        dX = _reference(robot, q, "tcp") @ F
        m_ref = np.sqrt(dX @ T_TOL @ dX)
        assert np.ndim(m) == 0
        assert abs(m - m_ref) <= 1e-12 * m_ref
        assert abs(batch.tolerance_metric(robot, q, T_TOL, F) - m_ref) <= 1e-12 * m_ref
        assert abs(batch.tolerance_metric(robot, q[None], T_TOL, F)[0] - m_ref) <= 1e-12 * m_ref


def test_views_read_only_and_strided_inputs_give_the_same_numbers(robot):
    q = _qs(robot, 1)[0]
    C = robot.compliance(q)
    ro = q.copy()
    ro.setflags(write=False)
    strided = np.repeat(q, 2)[::2]
    assert not strided.flags.c_contiguous
    for v in (ro, strided, list(q), tuple(q)):
        np.testing.assert_allclose(robot.compliance(v), C, rtol=0, atol=1e-12 * np.abs(C).max())
    Fro = F.copy()
    Fro.setflags(write=False)
    np.testing.assert_allclose(robot.deflection(q, Fro), C @ F, rtol=1e-12)
    Cro = robot.compliance(q, axes="tcp")
    m = metrics.tolerance(Cro, T_TOL, F)
    Cro.setflags(write=False)
    assert metrics.tolerance(Cro, T_TOL, Fro) == pytest.approx(m, rel=1e-14)
    assert metrics.tolerance(np.asfortranarray(Cro), T_TOL, list(F)) == pytest.approx(m, rel=1e-14)


def test_single_call_errors_are_the_checked_paths_one_line_errors(robot):
    q = robot.display_q.copy()
    bad = q.copy()
    bad[3] = np.nan
    with pytest.raises(InputError, match="q contains NaN or inf"):
        robot.compliance(bad)
    with pytest.raises(InputError, match="q contains NaN or inf"):
        robot.deflection(bad, F)
    out = q.copy()
    out[1] = robot.upper[1] + 0.1
    for call in (lambda: robot.compliance(out, axes="tcp"), lambda: robot.deflection(out, F)):
        with pytest.raises(JointLimitError) as e:
            call()
        msg = str(e.value)
        assert "\n" not in msg and f"q[1] ({robot.joint_names[1]})" in msg and "outside the joint limits" in msg
    # within the tolerance of the limit check (1e-9 rad) is accepted, as by check_q
    edge = q.copy()
    edge[1] = robot.upper[1] + 5e-10
    robot.compliance(edge)
    Fbad = F.copy()
    Fbad[4] = np.inf
    with pytest.raises(InputError, match="wrench contains NaN or inf"):
        robot.deflection(q, Fbad)
    with pytest.raises(ShapeError):
        robot.compliance(q[:6])
    with pytest.raises(ShapeError):
        robot.deflection(q, F[:5])
    with pytest.raises(InputError, match="axes"):
        robot.compliance(q, axes="world")
    with pytest.raises(StiffoptError):
        robot.deflection(q, F, axes="flange")
    # check=False skips the limits (as before)
    assert np.all(np.isfinite(robot.compliance(out, check=False)))


class _DoubledDeflection(VJM):
    """Overrides only deflection: the fused single-call kernel must not bypass it."""

    name = "doubled_deflection"

    def deflection(self, robot, q, wrench, axes="base"):
        return 2.0 * VJM.deflection(self, robot, q, wrench, axes=axes)


class _ScaledCompliance(VJM):
    name = "scaled_compliance"

    def compliance(self, robot, q, axes="base"):
        return 3.0 * VJM.compliance(self, robot, q, axes=axes)


def test_a_model_that_overrides_a_method_is_never_bypassed_by_the_fused_single_call(robot):
    q = robot.display_q.copy()
    C = robot.compliance(q)
    r2 = robot.with_stiffness_model(_DoubledDeflection())
    np.testing.assert_allclose(r2.deflection(q, F), 2 * (C @ F), rtol=1e-12)
    np.testing.assert_allclose(r2.compliance(q), C, rtol=1e-12)  # compliance is VJM's
    r3 = robot.with_stiffness_model(_ScaledCompliance())
    np.testing.assert_allclose(r3.compliance(q), 3 * C, rtol=1e-12)
    np.testing.assert_allclose(r3.deflection(q, F), 3 * (C @ F), rtol=1e-12)
    bad = q.copy()
    bad[0] = np.nan
    for r in (r2, r3):  # the generic checked entry points still check
        with pytest.raises(InputError, match="NaN"):
            r.compliance(bad)
        with pytest.raises(InputError, match="NaN"):
            r.deflection(bad, F)


def test_robot_limits_and_compliances_are_immutable_so_the_packed_kernel_constants_stay_true(robot):
    for name in ("lower", "upper", "joint_compliance"):
        assert not getattr(robot, name).flags.writeable
    q = robot.display_q.copy()
    C = robot.compliance(q)  # fills the robot's packed constants
    r = robot.with_joint_compliance(2 * robot.joint_compliance)
    np.testing.assert_allclose(r.compliance(q), 2 * C, rtol=1e-12)
    np.testing.assert_allclose(robot.compliance(q), C, rtol=0, atol=0)


def test_nothing_compiles_after_warmup_whatever_the_array_flags(tmp_path):
    """Read-only, strided, Fortran-ordered or integer inputs and robots with read-only constants
    must reuse the kernel specialisations `stiffopt warmup` made: a new one at run time costs
    seconds in a user's first call and prints the compile notice again. Counted on numba's
    dispatchers (specialisations compiled or loaded from the disk cache), so it holds whatever
    the cache already holds."""
    import subprocess
    import sys

    script = r'''
import numpy as np, stiffopt
from stiffopt import _kernels, batch, metrics
from stiffopt.process import tolerance as tolerances
from stiffopt.stiffness import ExtendedVJM
from stiffopt._kernels import extended as _extended_kernels

def specialisations():
    out = {}
    for mod in (_kernels, _extended_kernels):
        for k, v in vars(mod).items():
            if hasattr(v, "signatures") and hasattr(v, "py_func"):
                out[mod.__name__ + "." + k] = set(map(str, v.signatures))
    return out

_kernels.warmup()
before = specialisations()
robot = stiffopt.load_robot("iiwa14", tool=np.eye(4))
ext = robot.with_stiffness_model(ExtendedVJM(tool={"diagonal": [1e-7] * 6}))
q = robot.display_q.copy(); q.setflags(write=False)
Q = np.asfortranarray(np.tile(robot.display_q, (70, 1)))
F = np.array([0, 0, -50.0, 0, 0, 0]); F.setflags(write=False)
T = np.eye(6) * 1e6; T.setflags(write=False)
for r in (robot, ext):
    for axes in ("base", "tcp"):
        C = r.compliance(q, axes=axes); r.compliance(Q, axes=axes); r.compliance(Q[::2], axes=axes)
        r.compliance(Q[:3], axes=axes); r.compliance(list(q), axes=axes)
        r.deflection(q, F, axes=axes); r.deflection(Q, F, axes=axes); r.deflection(Q, np.tile(F, (70, 1)), axes=axes)
        C.setflags(write=False); metrics.tolerance(C, T, F); metrics.tolerance(r.compliance(Q, axes=axes), T, F)
        metrics.tolerance(r.compliance(q, axes=axes), tolerances.cylinder(radius=5e-4, length=5e-3), F)
    batch.tolerance_metric(r, Q, T, F); batch.tolerance_metric(r, q, T, F)
    batch.expected_tolerance(r, Q, T, F, np.diag([0, 0, 25.0, 0, 0, 0]))
    r.jacobian(q); r.fk(Q); r.check_q(Q)
after = specialisations()
new = {k: sorted(v - before.get(k, set())) for k, v in after.items() if v - before.get(k, set())}
print("NEW_SPECIALISATIONS", new)
'''
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=900,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("NEW_SPECIALISATIONS")]
    assert line == ["NEW_SPECIALISATIONS {}"], out.stdout + out.stderr[-2000:]


@pytest.mark.parametrize("axes", ["base", "tcp"])
def test_single_fk_and_jacobian_equal_the_numpy_reference_and_check_q(robot, axes):
    for q in _qs(robot, 6, seed=11):
        T_ref, J_ref = kin.fk_and_jacobian_numpy(robot.chain, q)
        if axes == "tcp":
            R = T_ref[:3, :3].T
            J_ref = np.vstack([R @ J_ref[:3], R @ J_ref[3:]])
        T, J = robot.fk_and_jacobian(q, axes=axes)
        assert np.abs(T - T_ref).max() <= 1e-12 and np.abs(J - J_ref).max() <= 1e-12
        assert np.abs(robot.jacobian(q, axes=axes) - J_ref).max() <= 1e-12
        assert np.abs(robot.fk(q) - T_ref).max() <= 1e-12
        assert T[3].tolist() == [0.0, 0.0, 0.0, 1.0]
    out = robot.display_q.copy()
    out[6] = robot.lower[6] - 0.2
    for call in (lambda: robot.fk(out), lambda: robot.jacobian(out, axes=axes)):
        with pytest.raises(JointLimitError, match=r"q\[6\]"):
            call()
    nan = robot.display_q.copy()
    nan[0] = np.nan
    with pytest.raises(InputError, match="NaN"):
        robot.fk(nan)
    assert robot.fk(out, check=False).shape == (4, 4)


def test_hostile_review_findings_stay_fixed(robot):
    """Found by a differential review of the single-call paths against the previous release."""
    import dataclasses

    from stiffopt.process import tolerance as tolerances
    from stiffopt.robot import Robot

    q = robot.display_q.copy()
    C = robot.compliance(q, axes="tcp")
    tol = tolerances.cylinder(radius=0.5e-3, length=5e-3)
    m = metrics.tolerance(C, tol.matrix.copy(), F)

    # 1. a model that writes into the tolerance matrix it is given cannot poison the shared cache
    class Scaling(VJM):
        name = "scaling"

        def tolerance_metric(self, robot, q, T_tol, wrench):
            T_tol = T_tol * 4.0
            return VJM.tolerance_metric(self, robot, q, T_tol, wrench)

    class Writer(VJM):
        name = "writer"

        def tolerance_metric(self, robot, q, T_tol, wrench):
            T_tol *= 4.0
            return VJM.tolerance_metric(self, robot, q, T_tol, wrench)

    Tm = tol.matrix.copy()
    rs = robot.with_stiffness_model(Scaling())
    assert batch.tolerance_metric(rs, q, Tm, F) == pytest.approx(2 * m, rel=1e-12)
    with pytest.raises(ValueError):  # the shared validated matrix is read-only
        batch.tolerance_metric(robot.with_stiffness_model(Writer()), q, Tm, F)
    assert batch.tolerance_metric(robot, q, Tm, F) == pytest.approx(m, rel=1e-12)
    assert metrics.tolerance(C, Tm, F) == pytest.approx(m, rel=1e-12)
    # 2. unhashable or array axes: the one-line error / the right answer, as before
    with pytest.raises(InputError, match="axes must be 'base' or 'tcp'"):
        robot.compliance(q, axes=["base"])
    with pytest.raises(InputError, match="axes must be 'base' or 'tcp'"):
        robot.deflection(q, F, axes=["base"])
    np.testing.assert_allclose(robot.compliance(q, axes=np.array("tcp")), C, rtol=1e-12)
    # 3. map_chunks broadcasts a function's scalar result and never calls it on no configurations
    np.testing.assert_array_equal(batch.map_chunks(lambda b: 0.0, np.full((3, 7), 0.3), 7), np.zeros(3))
    assert batch.map_chunks(lambda b: b[0, 0] * np.ones(len(b)), np.zeros((0, 7)), 7).shape == (0,)
    # 4. a Tolerance object (its matrix is read-only) on the one-matrix path
    assert metrics.tolerance(C, tol, F) == pytest.approx(m, rel=1e-12)

    # 5. a Robot subclass with its own check_q is not bypassed by the fused single calls
    class Strict(Robot):
        def check_q(self, q, limits="error", tol=1e-9, name="q"):
            raise InputError("q refused by Strict")

    strict = Strict(**{f.name: getattr(robot, f.name) for f in dataclasses.fields(robot)})
    for call in (lambda: strict.compliance(q), lambda: strict.deflection(q, F), lambda: strict.fk(q),
                 lambda: strict.jacobian(q)):
        with pytest.raises(InputError, match="Strict"):
            call()
    # 7. a large finite wrench: no overflow warning from the finiteness check
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        batch.tolerance_metric(robot, q, T_TOL, np.full(6, 1e200))
    # 8. bad robot constants are one-line StiffoptErrors at construction
    with pytest.raises(InputError, match="joint_compliance"):
        dataclasses.replace(robot, joint_compliance="abc")
    with pytest.raises(ShapeError, match="one value per joint"):
        dataclasses.replace(robot, joint_compliance=[1e-6, 2e-6])


def test_the_sparse_quadratic_form_equals_the_dense_one_and_still_catches_nan(robot):
    """tolerance_from_c sums T's non-zero upper-triangle entries only: equal to dX^T T dX for a
    sparse, a dense and a non-symmetric T, and a NaN/inf in C where the wrench or T is zero is
    still an error (never a finite m)."""
    from stiffopt import _kernels as K
    from stiffopt.process import tolerance as tolerances

    rng = np.random.default_rng(5)
    C = robot.compliance(_qs(robot, 40, seed=9), axes="tcp")
    A = rng.normal(size=(6, 6))
    for T in (tolerances.cylinder(radius=5e-4, length=5e-3).matrix.copy(), A @ A.T, A):
        m = np.empty(len(C))
        assert K.tolerance_from_c(C, F[None], T, m) == -1
        dX = C @ F
        ref = np.sqrt(np.maximum(np.einsum("ni,ij,nj->n", dX, T, dX), 0))
        np.testing.assert_allclose(m, ref, rtol=1e-12)
    T = np.diag([1e6, 1e6, 0, 0, 0, 0.0])
    Fz = np.array([0, 0, -50.0, 0, 0, 0])
    for bad in (np.nan, np.inf):
        Cb = C[:3].copy()
        Cb[1, 5, 0] = bad  # multiplied by F[0] = 0, in a row T ignores
        m = np.empty(3)
        assert K.tolerance_from_c(Cb, Fz[None], T, m) == 1
        with pytest.raises(InputError, match="NaN or inf"):
            metrics.tolerance(Cb, T, Fz)
        with pytest.raises(InputError, match="NaN or inf"):
            metrics.tolerance(Cb[1], T, Fz)


def test_unchecked_single_calls_take_the_same_one_call_path_and_keep_their_semantics(robot):
    """check=False: no limit check (a configuration outside the limits is computed), NaN
    propagates (no error), numbers equal to the checked call and the numpy reference."""
    q = robot.display_q.copy()
    for axes in ("base", "tcp"):
        np.testing.assert_array_equal(robot.compliance(q, axes=axes, check=False), robot.compliance(q, axes=axes))
        np.testing.assert_array_equal(robot.deflection(q, F, axes=axes, check=False),
                                      robot.deflection(q, F, axes=axes))
        T1, J1 = robot.fk_and_jacobian(q, axes=axes, check=False)
        T2, J2 = robot.fk_and_jacobian(q, axes=axes)
        np.testing.assert_array_equal(T1, T2)
        np.testing.assert_array_equal(J1, J2)
    np.testing.assert_array_equal(robot.fk(q, check=False), robot.fk(q))
    out = q.copy()
    out[3] = robot.upper[3] + 0.3
    T_ref, J_ref = kin.fk_and_jacobian_numpy(robot.chain, out)
    assert np.abs(robot.fk(out, check=False) - T_ref).max() <= 1e-12
    assert np.abs(robot.jacobian(out, check=False) - J_ref).max() <= 1e-12
    C_ref = vjm_compliance(J_ref, robot.joint_compliance)
    assert np.abs(robot.compliance(out, check=False) - C_ref).max() <= 1e-12 * np.abs(C_ref).max()
    nan = q.copy()
    nan[2] = np.nan
    assert np.isnan(robot.compliance(nan, check=False)).any()
    assert np.isnan(robot.deflection(nan, F, check=False)).any()
    assert np.isnan(robot.fk(nan, check=False)).any()
    with pytest.raises(InputError, match="wrench"):
        robot.deflection(q, "x")
