"""The compiled refinement steps (stiffopt._kernels.refine) against the numpy reference
of optimise/search.py: the same trial steps from the same iterates, the same optimum, for the
stiffopt tolerance metric and for a duck-typed metric plugin without any compiled path."""

from pathlib import Path

import numpy as np
import pytest

import stiffopt
from stiffopt import metrics
from stiffopt.geometry import pose_from_xyz_rpy
from stiffopt.optimise import SearchOptions, Stroke, Task, optimise, search_pool
from stiffopt.optimise import search as S
from stiffopt.optimise.collision import Obstacle
from stiffopt.config import load_task_file

from local_metric import LocalProcess, LocalToleranceMetric

pytest.importorskip("numba")

from stiffopt.kinematics import use_compiled  # noqa: E402

# the compiled steps against the reference: only where the compiled kernels are in use (not with
# STIFFOPT_NO_NUMBA, where the reference's IK is the numpy one)
compiled_only = pytest.mark.skipif(not use_compiled(), reason="compiled kernels switched off")

HOLES = [([0.55, 0.10, 0.25], [0, 0, -1]), ([0.70, 0.20, 0.10], [0, 0.5, -1]),
         ([0.50, -0.40, 0.40], [0, -1, 0]), ([0.80, -0.10, 0.45], [1, 0, -0.3])]
FLOOR = Obstacle.plane(name="floor")
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.fixture(scope="module")
def drill():
    return stiffopt.load_robot("iiwa14", tool=pose_from_xyz_rpy([0, 0, 0.2]))


@pytest.fixture(scope="module")
def tol_process():
    """examples/drill_hole.yaml's process: cylindrical tolerance, 50 N along the tool."""
    return load_task_file(EXAMPLES / "drill_hole.yaml").build().process


def _both(monkeypatch, fn):
    """fn() with the numpy reference steps, then with the compiled ones."""
    out = []
    for compiled in (False, True):
        monkeypatch.setattr(S, "_compiled_refine", lambda prob, c=compiled: c)
        out.append(fn())
    return out


def _same(r0, r1):
    assert r0.reachable and r1.reachable
    assert r0.evaluated == r1.evaluated
    assert r0.stats["refine_iterations"] == r1.stats["refine_iterations"]
    assert r0.stats.get("collision_checks") == r1.stats.get("collision_checks")
    assert len(r0.solutions) == len(r1.solutions)
    for a, b in zip(r0.solutions, r1.solutions):
        np.testing.assert_allclose(b.q, a.q, rtol=0, atol=1e-12)
        assert abs(b.cost - a.cost) <= 1e-12 * abs(a.cost)


@compiled_only
def test_compiled_steps_apply_to_a_drilling_task(drill):
    prob = S._Problem(drill, Task.drill(*HOLES[0]), 0.02)
    assert prob.d == 2 and S._compiled_refine(prob)
    prob3 = S._Problem(drill, Task.drill(*HOLES[0], axial_offset=(0.0, 0.01)), 0.02)
    assert prob3.d == 3 and not S._compiled_refine(prob3)  # the reference steps there


@compiled_only
@pytest.mark.parametrize("metric_kind", ["stiffopt", "plugin"])
def test_trial_steps_equal_the_reference(drill, tol_process, metric_kind):
    """The same trials, costs and step data from the same iterates (every candidate of a pool)."""
    metric, process = ((metrics.get_metric("tolerance"), tol_process) if metric_kind == "stiffopt"
                       else (LocalToleranceMetric(), LocalProcess()))
    opts = SearchOptions(seed=3)
    pool = search_pool(drill, Task.drill(*HOLES[1]), opts)
    ev = S._Evaluator(drill, metric, process)
    qa, Ta = pool.q[:12], pool.T_c[:12]
    ca = ev.cost(qa)
    aA = np.linspace(0.05, 0.6, qa.shape[0])
    P = S._probe_set(pool.prob.d)
    ref = S._trials_numpy(pool.prob, ev, opts, qa, Ta, ca, aA, P)
    n_ref = ev.count
    got = S._trials_compiled(pool.prob, ev, opts, qa, Ta, ca, aA, P)
    assert ev.count - n_ref == n_ref - qa.shape[0]  # the same number of metric evaluations
    for a, b in zip(ref, got):
        assert a.shape == b.shape
        np.testing.assert_allclose(np.where(np.isfinite(b), b, 0.0), np.where(np.isfinite(a), a, 0.0),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(np.isfinite(b), np.isfinite(a))


@compiled_only
@pytest.mark.parametrize("hole", HOLES)
def test_same_optimum_with_collisions(drill, tol_process, monkeypatch, hole):
    metric = metrics.get_metric("tolerance")
    task = Task.drill(*hole)
    r0, r1 = _both(monkeypatch, lambda: optimise(drill, task, metric, tol_process, [FLOOR],
                                                 SearchOptions(seed=1, tool_radius=0.02)))
    _same(r0, r1)


@compiled_only
def test_plugin_metric_without_a_compiled_path(drill, monkeypatch):
    """A duck-typed metric (no stiffopt Metric, no fused kernel): the generic path, same optimum."""
    task = Task.drill(*HOLES[2], stroke=Stroke(depth=0.004))
    r0, r1 = _both(monkeypatch, lambda: optimise(drill, task, LocalToleranceMetric(), LocalProcess(),
                                                 [FLOOR], SearchOptions(seed=2)))
    _same(r0, r1)


@compiled_only
def test_fixed_rotation_task(drill, tol_process, monkeypatch):
    """Allowed rotations (per-candidate constraint frames, d = 1 with the rotation fixed)."""
    task = Task.drill(*HOLES[0], free_rotation=False, allowed_rotations=(0.0, 1.5, -2.0))
    metric = metrics.get_metric("tolerance")
    r0, r1 = _both(monkeypatch, lambda: optimise(drill, task, metric, tol_process, (),
                                                 SearchOptions(seed=0, self_collision=False, tool_radius=None)))
    _same(r0, r1)


@pytest.fixture(scope="module")
def gaussian_process():
    """examples/drilling.yaml's process: cylindrical tolerance, Gaussian 50 +- 5 N axial wrench."""
    import yaml

    from stiffopt.study import study_from_dict

    data = yaml.safe_load((EXAMPLES / "drilling.yaml").read_text())
    return study_from_dict(data, base_dir=EXAMPLES).spec.process.build()


@pytest.mark.parametrize("name", ["tolerance", "relative_tolerance", "expected_tolerance", "axial_compliance",
                                  "translational_isometry", "isometry", "determinant", "screw_compliance"])
def test_direct_metric_calls_equal_the_metric(drill, gaussian_process, name):
    """The search's direct metric calls (process inputs validated once) give the metric's own
    values and costs bit for bit."""
    metric = metrics.get_metric(name)
    ev = S._Evaluator(drill, metric, gaussian_process)
    assert ev.direct is not None or not use_compiled()
    rng = np.random.default_rng(5)
    lo, hi = drill.lower + 0.05, drill.upper - 0.05
    for B in (1, 3, 40):
        q = lo + (hi - lo) * rng.random((B, drill.n))
        ref_v = np.asarray(metric.evaluate(drill, q, gaussian_process, check=False), float)
        ref_c = np.asarray(metric.cost(drill, q, gaussian_process, check=False), float)
        np.testing.assert_array_equal(ev.value(q), ref_v)
        np.testing.assert_array_equal(ev.cost(q), np.where(np.isfinite(ref_c), ref_c, np.inf))


def test_plugin_and_duck_typed_metrics_are_called_as_they_are(drill, gaussian_process):
    class Scaled(metrics.get_metric("tolerance").__class__):  # a plugin overriding evaluate
        def evaluate(self, robot, q, process=None, *, check=True):
            return 2.0 * super().evaluate(robot, q, process, check=check)

    ev = S._Evaluator(drill, Scaled(), gaussian_process)
    assert ev.direct is None
    q = drill.display_q[None]
    np.testing.assert_array_equal(ev.value(q), 2.0 * metrics.get_metric("tolerance").evaluate(drill, q, gaussian_process))
    assert S._Evaluator(drill, LocalToleranceMetric(), LocalProcess()).direct is None


def test_margin_test_equals_the_svd_one(drill):
    """The compiled singularity-margin test decides as numpy's SVD does, also at the margin itself
    (configurations whose smallest singular value is the margin: LAPACK decides those)."""
    prob = S._Problem(drill, Task.drill(*HOLES[0]), 0.02)
    rng = np.random.default_rng(11)
    q = drill.lower + (drill.upper - drill.lower) * rng.random((300, drill.n))
    q[:20, 3] = 1e-7  # near the stretched elbow: tiny singular values
    T = np.broadcast_to(prob.task.T_base_target, (300, 4, 4)).copy()
    sig = prob.sigma_min(q, T)
    for margin in (0.0, 0.01, 0.05, float(sig[7]), float(np.nextafter(sig[9], 1.0))):
        np.testing.assert_array_equal(prob.margin_ok(q, T, margin), sig >= margin)


@compiled_only
def test_compiled_translational_isometry_equals_numpy():
    from stiffopt.metrics.spectral import RCOND, translational_isometry
    from stiffopt._kernels.refine import translational_isometry as compiled

    rng = np.random.default_rng(8)
    J = rng.standard_normal((3000, 6, 7)) * rng.uniform(0.05, 1.5, (3000, 6, 1))
    C = (J * rng.uniform(1e-7, 1e-5, (3000, 1, 7))) @ np.swapaxes(J, 1, 2)
    C[:5] = 0.0  # singular: inf
    C[5:10, :, 5] = C[5:10, 5, :] = 0.0
    np.testing.assert_array_equal(compiled(C, RCOND), translational_isometry(C))


def test_collision_test_agrees_with_the_clearance(drill):
    """CollisionChecker.collides(q, c) == (clearance(q) < c) (coal's collision test with the margin
    as security margin), on random configurations against a floor and a box, self-collision on."""
    from stiffopt.optimise.collision import CollisionChecker

    box = Obstacle.box([0.4, 0.4, 0.3], np.array([[1, 0, 0, 0.5], [0, 1, 0, 0.0], [0, 0, 1, 0.3], [0, 0, 0, 1.0]]))
    ch = CollisionChecker(drill, [FLOOR, box], self_collision=True, tool_radius=0.03)
    rng = np.random.default_rng(4)
    Q = drill.lower + (drill.upper - drill.lower) * rng.random((400, drill.n))
    d = ch.clearance(Q)
    for c in (0.0, 0.02):
        got = np.array([ch.collides(q, c) for q in Q])
        np.testing.assert_array_equal(got, d < c)
    assert (d < 0).any() and (d > 0.02).any()


@pytest.mark.parametrize("model", ["vjm", "extended_vjm"])
@pytest.mark.parametrize("compiled", [True, False])
def test_prepared_paths_equal_evaluate_for_every_metric_and_model(drill, gaussian_process, model, compiled):
    """``Metric.prepare`` (the stiffness model's prepared path, inputs validated once) gives
    ``evaluate(check=False)`` bit for bit, for every registered scalar metric, on VJM and on the
    extended model, compiled and numpy; report metrics have none."""
    from stiffopt import kinematics as kin
    from stiffopt.stiffness import ExtendedVJM

    robot = drill if model == "vjm" else drill.with_stiffness_model(ExtendedVJM(**ExtendedVJM.example_params()))
    rng = np.random.default_rng(11)
    lo, hi = robot.lower + 0.05, robot.upper - 0.05
    q = lo + (hi - lo) * rng.random((7, robot.n))
    from stiffopt import StiffoptError

    kin.set_compiled(compiled)
    checked = 0
    try:
        for name in metrics.metric_names():
            try:
                metric = metrics.get_metric(name)
            except StiffoptError:  # metrics that need parameters (desired_stiffness): not here
                continue
            fast = metric.prepare(robot, gaussian_process)
            if not metric.scalar:
                assert fast is None, name
                continue
            if fast is None:
                continue
            ref = np.asarray(metric.evaluate(robot, q, gaussian_process, check=False), float)
            np.testing.assert_array_equal(np.asarray(fast(q), float), ref, err_msg=name)
            checked += 1
    finally:
        kin.set_compiled(None)
    assert checked >= 6  # tolerance, relative and expected tolerance, axial compliance, isometries, ...
