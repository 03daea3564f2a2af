"""Conformance checks for plugins, in the spirit of scikit-learn's ``check_estimator``:
:func:`check_metric` for metrics, :func:`check_stiffness_model` for stiffness models,
:func:`check_ik_solver` for IK solvers, :func:`check_target_source` for study target sources,
:func:`check_robot_format` for description formats and :func:`check_robot_source` for named
robots (both hold the loaded robot to Pinocchio: :func:`check_robot`).

A third-party metric package tests itself with::

    from stiffopt.testing import check_metric

    def test_my_metric_conforms():
        check_metric(MyMetric)            # or an instance: check_metric(MyMetric(param=...))

:func:`check_metric` raises ``AssertionError`` naming the first broken rule. The rules are the
metric contract of :mod:`stiffopt.metrics.base`: declared attributes, batched evaluation that
matches one-by-one evaluation, a cost that is the value (or minus it for higher-better metrics),
no mutation of inputs, and refusals (:class:`stiffopt.errors.IncompatibleError`, one-line
messages) of the processes and stiffness models the metric declares it cannot use.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from . import load_robot
from .description import RobotFormat, format_for
from .errors import IncompatibleError, StiffoptError
from .geometry import translation
from .metrics.base import Metric
from .optimise.ik import IKSolver
from .plugins import (
    IK_SOLVERS,
    METRICS,
    ROBOT_FORMATS,
    ROBOTS,
    STIFFNESS,
    TARGET_SOURCES,
)
from .process import DirectionWrench, FixedWrench, GaussianWrench, Process, cylinder
from .robot import Robot
from .screw import frame_change
from .stiffness.base import ElementDeflections, StiffnessModel
from .stiffness.deflected import deflected_frames
from .stiffness.vjm import VJM

__all__ = ["check_metric", "check_stiffness_model", "check_ik_solver", "check_target_source",
           "check_robot_format", "check_robot_source", "check_robot", "NonLinearStiffness",
           "example_process"]

_KINDS = ("fixed", "direction", "gaussian")


def _fail(name: str, msg: str) -> None:
    raise AssertionError(f"check_metric({name!r}): {msg}")


def example_process(wrench_kind: str | None = "gaussian", tolerance: bool = True):
    """A drilling-like :class:`stiffopt.process.Process` (C.17 cylinder, 50 N axial) with the
    given wrench kind (``"fixed"``, ``"direction"``, ``"gaussian"`` or None)."""
    T = cylinder(0.5e-3, 5e-3) if tolerance else None
    w = {
        None: None,
        "fixed": lambda: FixedWrench([2.0, -1.0, -50.0], [0.0, 0.0, 0.3]),
        "direction": lambda: DirectionWrench([0.0, 0.0, -1.0]),
        "gaussian": lambda: GaussianWrench([2.0, -1.0, -50.0, 0.0, 0.0, 0.3], std=[0.0, 0.0, 5.0, 0.0, 0.0, 0.0]),
    }[wrench_kind]
    return Process(T, None if w is None else w())


class NonLinearStiffness(StiffnessModel):
    """A stand-in stiffness model that declares itself non-linear (same compliance as VJM)."""

    name = "nonlinear_check"
    linear = False

    def compliance(self, robot, q, axes="base"):
        return VJM().compliance(robot, q, axes=axes)


def _configs(robot, k: int, seed: int = 7) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    q = mid + 0.6 * half * (2 * rng.random((k, robot.n)) - 1)
    return q


def _expect_refusal(name: str, what: str, fn) -> None:
    try:
        fn()
    except IncompatibleError as exc:
        if "\n" in str(exc) or not str(exc):
            _fail(name, f"the IncompatibleError for {what} must be one non-empty line, got {str(exc)!r}")
        return
    except Exception as exc:  # noqa: BLE001 - reporting the wrong type is the point
        _fail(name, f"{what} must raise IncompatibleError, raised {type(exc).__name__}: {exc}")
    _fail(name, f"{what} must raise IncompatibleError, but it was accepted")


def check_metric(metric: Any, robot: Any = None) -> None:
    """Check that a metric class or instance follows the stiffopt metric contract.

    Args:
        metric: a :class:`stiffopt.metrics.Metric` subclass (built with its
            ``example_params()``) or instance.
        robot: robot to evaluate on; default the bundled iiwa14 with a 0.1 m tool along z.

    Raises:
        AssertionError: the first rule the metric breaks, with its name.
    """
    if isinstance(metric, type):
        if not issubclass(metric, Metric):
            _fail(getattr(metric, "__name__", "?"), "must subclass stiffopt.metrics.Metric")
        try:
            m = metric(**metric.example_params())
        except Exception as exc:  # noqa: BLE001
            _fail(metric.__name__, f"cannot be built from example_params(): {type(exc).__name__}: {exc}")
    elif isinstance(metric, Metric):
        m = metric
    else:
        _fail(repr(metric), "must be a stiffopt.metrics.Metric subclass or instance")
    name = m.name if isinstance(m.name, str) else repr(m.name)

    # declarations ------------------------------------------------------------------------------
    if not isinstance(m.name, str) or not m.name or not m.name.replace("_", "a").isalnum():
        _fail(name, "name must be a non-empty identifier-like string (letters, digits, '_')")
    if m.better not in ("lower", "higher"):
        _fail(name, f"better must be 'lower' or 'higher', got {m.better!r}")
    for attr in ("requires_tolerance", "requires_linear", "scalar"):
        if not isinstance(getattr(m, attr), bool):
            _fail(name, f"{attr} must be a bool, got {getattr(m, attr)!r}")
    rw = m.requires_wrench
    if rw is not None:
        if isinstance(rw, str) or not rw or any(k not in _KINDS for k in rw):
            _fail(name, f"requires_wrench must be None or a non-empty tuple of {_KINDS}, got {rw!r}")
    if not isinstance(m.description, str) or not m.description.strip() or "\n" in m.description:
        _fail(name, "description must be one non-empty line")
    if not isinstance(m.params(), dict):
        _fail(name, "params() must return a dict")
    req = m.requirements()
    if set(req) != {"tolerance", "wrench", "linear"}:
        _fail(name, f"requirements() must have keys tolerance, wrench, linear, got {sorted(req)}")

    if robot is None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            robot = load_robot("iiwa14", tool=translation([0.0, 0.0, 0.1]))

    # a compatible process ----------------------------------------------------------------------
    kind = None if rw is None else tuple(rw)[0]
    process = example_process(kind if kind else "gaussian", tolerance=True)
    try:
        res = m.check_compatible(robot, process)
    except Exception as exc:  # noqa: BLE001
        _fail(name, f"check_compatible refused a process it declares it accepts "
                    f"(wrench {kind}, tolerance given): {type(exc).__name__}: {exc}")
    if res is not None:
        _fail(name, "check_compatible must return None when compatible")

    # evaluation: single, batched, consistent ---------------------------------------------------
    Q = _configs(robot, 4)
    Q_copy = Q.copy()
    W_mean = None if process.wrench is None else process.wrench.mean.copy()
    v1 = np.asarray(m.evaluate(robot, Q[0], process))
    if v1.dtype.kind not in "fi":
        _fail(name, f"evaluate must return real numbers, got dtype {v1.dtype}")
    if m.scalar and v1.shape != ():
        _fail(name, f"evaluate(q) for one configuration (n,) must return shape (), got {v1.shape}")
    vb = np.asarray(m.evaluate(robot, Q, process))
    if not np.array_equal(Q, Q_copy):
        _fail(name, "evaluate modified the configurations it was given")
    if vb.shape[:1] != (4,) or vb.shape[1:] != v1.shape:
        _fail(name, f"evaluate(q) for q of shape (4, n) must return shape (4,) + {v1.shape}, got {vb.shape}")
    if np.any(np.isnan(vb)):
        _fail(name, "evaluate returned NaN for ordinary configurations")
    singles = np.stack([np.asarray(m.evaluate(robot, q, process)) for q in Q])
    if not np.allclose(vb, singles, rtol=1e-9, atol=0.0, equal_nan=True):
        _fail(name, "batched evaluation differs from evaluating each configuration alone")
    v2 = np.asarray(m.evaluate(robot, Q.reshape(2, 2, -1), process))
    if v2.shape[:2] != (2, 2) or not np.allclose(v2.reshape(vb.shape), vb, rtol=1e-9, atol=0.0):
        _fail(name, "evaluation over a (2, 2, n) batch must return (2, 2) + value shape, equal to the flat batch")
    if not np.array_equal(np.asarray(m.evaluate(robot, Q, process)), vb):
        _fail(name, "evaluate is not deterministic")
    if not np.array_equal(Q, Q_copy):
        _fail(name, "evaluate modified the configurations it was given")
    if W_mean is not None and not np.array_equal(process.wrench.mean, W_mean):
        _fail(name, "evaluate modified the process wrench")

    # a metric that needs nothing must not depend on the process
    if rw is None and not m.requires_tolerance:
        try:
            v0 = np.asarray(m.evaluate(robot, Q, None))
        except Exception as exc:  # noqa: BLE001
            _fail(name, f"declares no tolerance or wrench requirement but fails without a process: "
                        f"{type(exc).__name__}: {exc}")
        if not np.allclose(v0, vb, rtol=1e-12, atol=0.0, equal_nan=True):
            _fail(name, "declares no tolerance or wrench requirement but its value depends on the process")

    # cost ----------------------------------------------------------------------------------------
    if m.scalar:
        c = np.asarray(m.cost(robot, Q, process))
        expected = vb if m.better == "lower" else -vb
        if c.shape != vb.shape or not np.allclose(c, expected, rtol=1e-12, atol=0.0):
            _fail(name, f"cost must equal {'' if m.better == 'lower' else 'minus '}the value (better={m.better!r})")
    else:
        _expect_refusal(name, "cost() of a report metric (scalar=False)", lambda: m.cost(robot, Q, process))

    # refusals --------------------------------------------------------------------------------------
    if rw is not None:
        for other in _KINDS:
            if other not in rw:
                bad = example_process(other)
                _expect_refusal(name, f"check_compatible with a {other} wrench", lambda b=bad: m.check_compatible(robot, b))
                _expect_refusal(name, f"evaluate with a {other} wrench", lambda b=bad: m.evaluate(robot, Q[0], b))
        _expect_refusal(name, "a process without a wrench", lambda: m.check_compatible(robot, example_process(None)))
    if m.requires_tolerance:
        _expect_refusal(name, "a process without a tolerance",
                        lambda: m.check_compatible(robot, example_process(kind or "gaussian", tolerance=False)))
    nonlinear = robot.with_stiffness_model(NonLinearStiffness())
    if m.requires_linear:
        _expect_refusal(name, "a non-linear stiffness model", lambda: m.check_compatible(nonlinear, process))
        _expect_refusal(name, "evaluate with a non-linear stiffness model", lambda: m.evaluate(nonlinear, Q[0], process))
    else:
        try:
            m.check_compatible(nonlinear, process)
        except Exception as exc:  # noqa: BLE001
            _fail(name, f"declares requires_linear=False but refused a non-linear model: {exc}")

    # registry ------------------------------------------------------------------------------------
    if m.name in METRICS:
        try:
            obj = METRICS.get(m.name)
        except Exception as exc:  # noqa: BLE001
            _fail(name, f"is registered but fails to load: {exc}")
        if isinstance(obj, type) and not isinstance(m, obj):
            _fail(name, f"the registry maps {m.name!r} to {obj.__module__}.{obj.__qualname__}, "
                        f"not to this metric's class {type(m).__qualname__}")


# ---------------------------------------------------------------------- stiffness models
def _sfail(name: str, msg: str) -> None:
    raise AssertionError(f"check_stiffness_model({name!r}): {msg}")


def _close(a, b, rtol: float) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = max(float(np.max(np.abs(b))) if b.size else 0.0, 1e-300)
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= rtol * scale))


def check_stiffness_model(model: Any, robot: Any = None, rtol: float = 1e-12) -> None:
    """Check that a stiffness model class or instance follows the :class:`StiffnessModel` contract.

    Rules: declared ``name``/``linear``; ``compliance`` batched (one, flat and (2, 2) batches agree
    with one-by-one evaluation), finite, symmetric positive semi-definite for a linear model, TCP
    axes = base axes rotated (eq. A.17); a bad ``axes`` refused with a one-line StiffoptError;
    ``deflection`` = ``C_x F`` in both axes, per-configuration wrenches; ``element_deflections`` a
    record whose ``tcp`` is the deflection and whose virtual-joint drawing moves the TCP by it
    (central finite difference in the exaggeration); the checked entry points of ``Robot``
    (``checked_compliance``, ``checked_deflection``) equal to the unchecked ones and refusing a
    configuration outside the limits; every fused path (``tolerance_metric``,
    ``expected_tolerance``) equal to the formula from ``compliance`` to ``rtol``; inputs not
    modified; deterministic; ``type(model)(**model.params())`` rebuilds it; the registry entry of
    its name (if any) is its class.

    Args:
        model: a :class:`StiffnessModel` subclass (built with its ``example_params()``) or instance.
        robot: default the bundled iiwa14 with a 0.1 m tool along z.

    Raises:
        AssertionError: the first rule broken, with the model's name.
    """
    if isinstance(model, type):
        if not issubclass(model, StiffnessModel):
            _sfail(getattr(model, "__name__", "?"), "must subclass stiffopt.stiffness.StiffnessModel")
        try:
            m = model(**model.example_params())
        except Exception as exc:  # noqa: BLE001
            _sfail(model.__name__, f"cannot be built from example_params(): {type(exc).__name__}: {exc}")
    elif isinstance(model, StiffnessModel):
        m = model
    else:
        _sfail(repr(model), "must be a stiffopt.stiffness.StiffnessModel subclass or instance")
    name = m.name if isinstance(m.name, str) else repr(m.name)
    if not isinstance(m.name, str) or not m.name or not m.name.replace("_", "a").isalnum():
        _sfail(name, "name must be a non-empty identifier-like string (letters, digits, '_')")
    if not isinstance(m.linear, bool):
        _sfail(name, f"linear must be a bool, got {m.linear!r}")
    if not isinstance(m.params(), dict):
        _sfail(name, "params() must return a dict")

    if robot is None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            robot = load_robot("iiwa14", tool=translation([0.0, 0.0, 0.1]))
    try:
        r = robot.with_stiffness_model(m)
    except Exception as exc:  # noqa: BLE001
        _sfail(name, f"refused the robot {robot.name!r}: {type(exc).__name__}: {exc}")
    Q = _configs(robot, 5)
    Q_copy = Q.copy()

    # compliance ----------------------------------------------------------------------------------
    C1 = np.asarray(m.compliance(r, Q[0]))
    Cb = np.asarray(m.compliance(r, Q))
    if C1.shape != (6, 6) or Cb.shape != (5, 6, 6):
        _sfail(name, f"compliance must return (6, 6) for q (n,) and (5, 6, 6) for (5, n), got {C1.shape}, {Cb.shape}")
    if not np.all(np.isfinite(Cb)):
        _sfail(name, "compliance returned NaN or inf")
    singles = np.stack([m.compliance(r, q) for q in Q])
    if not _close(Cb, singles, 1e-9):
        _sfail(name, "batched compliance differs from one configuration at a time")
    C22 = np.asarray(m.compliance(r, Q[:4].reshape(2, 2, -1)))
    if C22.shape != (2, 2, 6, 6) or not _close(C22.reshape(4, 6, 6), Cb[:4], 1e-9):
        _sfail(name, "compliance over a (2, 2, n) batch must return (2, 2, 6, 6), equal to the flat batch")
    if not np.array_equal(np.asarray(m.compliance(r, Q)), Cb):
        _sfail(name, "compliance is not deterministic")
    if m.linear:
        if not _close(Cb, np.swapaxes(Cb, -1, -2), 1e-9):
            _sfail(name, "compliance of a linear model must be symmetric")
        w = np.linalg.eigvalsh(0.5 * (Cb + np.swapaxes(Cb, -1, -2)))
        if np.any(w[..., 0] < -1e-9 * np.abs(w).max()):
            _sfail(name, "compliance of a linear model must be positive semi-definite")
    T = r.fk(Q, check=False)
    H = frame_change(T[:, :3, :3])
    Ct = np.asarray(m.compliance(r, Q, axes="tcp"))
    if not _close(Ct, np.swapaxes(H, -1, -2) @ Cb @ H, 1e-9):
        _sfail(name, "compliance in TCP axes must be the base-axes compliance rotated: H^T C H (eq. A.17)")
    try:
        m.compliance(r, Q, axes="world")
    except StiffoptError as exc:
        if "\n" in str(exc) or not str(exc):
            _sfail(name, "the error for axes='world' must be one non-empty line")
    except Exception as exc:  # noqa: BLE001
        _sfail(name, f"axes='world' must raise a StiffoptError, raised {type(exc).__name__}")
    else:
        _sfail(name, "axes='world' must be refused (valid: 'base', 'tcp')")

    # deflection ----------------------------------------------------------------------------------
    F = np.array([3.0, -2.0, -40.0, 0.4, -0.2, 0.1])
    Fs = F * np.linspace(0.5, 1.5, 5)[:, None]
    if m.linear:
        for axes, C in (("base", Cb), ("tcp", Ct)):
            dX = np.asarray(m.deflection(r, Q, F, axes=axes))
            if not _close(dX, C @ F, rtol):
                _sfail(name, f"deflection in {axes} axes must equal C_x F")
        dXs = np.asarray(m.deflection(r, Q, Fs))
        if not _close(dXs, (Cb @ Fs[..., None])[..., 0], rtol):
            _sfail(name, "deflection with one wrench per configuration (5, 6) must equal C_x F per configuration")
    dXb = np.asarray(m.deflection(r, Q, F))
    d = m.element_deflections(r, Q, F)
    if not isinstance(d, ElementDeflections):
        _sfail(name, f"element_deflections must return an ElementDeflections record, got {type(d).__name__}")
    shapes = {"dq": (5, robot.n), "links": (5, robot.n, 6), "tool": (5, 6), "base": (5, 6), "tcp": (5, 6)}
    for key, shp in shapes.items():
        if np.shape(getattr(d, key)) != shp:
            _sfail(name, f"element_deflections().{key} must have shape {shp}, got {np.shape(getattr(d, key))}")
    if not _close(d.tcp, dXb, 1e-9):
        _sfail(name, "element_deflections().tcp must equal deflection() (base axes)")
    # the drawn robot moves its TCP by the model's deflection (central difference in the scale)
    d0 = m.element_deflections(r, Q[0], F)
    h = 1e-3 * 1e-3 / max(float(np.linalg.norm(d0.tcp[:3])), 1e-12)  # about 1 um at the TCP
    fp, fm = deflected_frames(r, Q[0], d0, h), deflected_frames(r, Q[0], d0, -h)
    dp = (fp.p[-1] - fm.p[-1]) / (2 * h)
    dR = fp.R[-1] @ fm.R[-1].T
    dth = 0.5 * np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / (2 * h)
    if not _close(np.concatenate([dp, dth]), d0.tcp, 1e-5):
        _sfail(name, "the drawn deflected robot (deflected_frames of element_deflections) does not move the "
                     "TCP by the model's deflection to first order")

    # checked entry points (Robot.compliance / Robot.deflection): the same numbers, the checks kept
    for axes, C in (("base", Cb), ("tcp", Ct)):
        if not _close(np.stack([m.checked_compliance(r, q, axes=axes) for q in Q]), C, rtol):
            _sfail(name, f"checked_compliance (Robot.compliance) differs from compliance in {axes} axes")
        if not _close(np.asarray(m.checked_compliance(r, Q, axes=axes)), C, rtol):
            _sfail(name, f"checked_compliance of a batch differs from compliance in {axes} axes")
        dXc = np.stack([m.checked_deflection(r, q, F, axes=axes) for q in Q])
        if not _close(dXc, np.asarray(m.deflection(r, Q, F, axes=axes)), rtol):
            _sfail(name, f"checked_deflection (Robot.deflection) differs from deflection in {axes} axes")
    q_bad = Q[0].copy()
    q_bad[0] = r.upper[0] + 0.5
    for what, call in (("checked_compliance", lambda: m.checked_compliance(r, q_bad)),
                       ("checked_deflection", lambda: m.checked_deflection(r, q_bad, F))):
        try:
            call()
        except StiffoptError:
            pass
        except Exception as exc:  # noqa: BLE001
            _sfail(name, f"{what} outside the joint limits must raise a StiffoptError, raised {type(exc).__name__}")
        else:
            _sfail(name, f"{what} must refuse a configuration outside the joint limits")

    # fused paths ---------------------------------------------------------------------------------
    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 6))
    Ttol = A @ A.T * 1e6
    Ft = F
    dXt = (Ct @ Ft[..., None])[..., 0]
    m_ref = np.sqrt(np.einsum("ni,ij,nj->n", dXt, Ttol, dXt))
    if not _close(m.tolerance_metric(r, Q, Ttol, Ft), m_ref, rtol):
        _sfail(name, f"tolerance_metric (fused q -> m) differs from sqrt(dX^T T dX), dX = C_x F, by more than {rtol:g}")
    S = np.diag([1.0, 4.0, 25.0, 0.01, 0.01, 0.04])
    mu_dX = dXt
    e_ref = np.einsum("ij,nji->n", Ttol, Ct @ S @ np.swapaxes(Ct, -1, -2)) + np.einsum("ni,ij,nj->n", mu_dX, Ttol, mu_dX)
    if m.linear and not _close(m.expected_tolerance(r, Q, Ttol, Ft, S), e_ref, rtol):
        _sfail(name, f"expected_tolerance (fused) differs from tr(T C S C^T) + mu^T T mu (eq. C.25) by more than {rtol:g}")
    if not np.array_equal(Q, Q_copy):
        _sfail(name, "the model modified the configurations it was given")

    # parameters and registry ---------------------------------------------------------------------
    try:
        m2 = type(m)(**m.params())
    except Exception as exc:  # noqa: BLE001
        _sfail(name, f"type(model)(**model.params()) fails: {type(exc).__name__}: {exc}")
    if not _close(m2.compliance(robot.with_stiffness_model(m2), Q), Cb, 1e-12):
        _sfail(name, "type(model)(**model.params()) builds a different model")
    if m.name in STIFFNESS:
        obj = STIFFNESS.get(m.name)
        if isinstance(obj, type) and not isinstance(m, obj):
            _sfail(name, f"the registry maps {m.name!r} to {obj.__module__}.{obj.__qualname__}, not to "
                         f"this model's class {type(m).__qualname__}")


def _default_robot():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_robot("iiwa14", tool=translation([0.0, 0.0, 0.1]))


def _registered(registry, name: str, obj: Any, fail) -> None:
    """``name`` in ``registry`` maps to the class of ``obj`` (when it is registered at all)."""
    if name not in registry:
        return
    try:
        reg = registry.get(name)
    except Exception as exc:  # noqa: BLE001 - a broken registration is the finding
        fail(f"is registered but fails to load: {exc}")
    cls = obj if isinstance(obj, type) else type(obj)
    if isinstance(reg, type) and reg is not cls:
        fail(f"the registry {registry.group!r} maps {name!r} to {reg.__module__}.{reg.__qualname__}, "
             f"not to {cls.__module__}.{cls.__qualname__}")


def _rigid(T: np.ndarray) -> bool:
    T = np.asarray(T, float)
    R = T[..., :3, :3]
    return (bool(np.all(np.isfinite(T))) and np.allclose(T[..., 3, :], [0, 0, 0, 1])
            and np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=1e-9)
            and np.allclose(np.linalg.det(R), 1.0, atol=1e-9))


# ---------------------------------------------------------------------- IK solvers
def check_ik_solver(solver: Any, robot: Any = None, *, name: str | None = None, min_success: float = 0.8) -> None:
    """Check that an IK solver follows the :class:`stiffopt.optimise.IKSolver` contract.

    From seeds 0.1 rad away from known configurations of ``robot`` (default the iiwa14 with a
    0.1 m tool), ``solve(robot, T_targets (B, 4, 4), seeds (B, n))`` must return ``q (B, n)`` and
    ``success (B,)`` bool; every success reaches its pose (TCP position within 1e-6 m, rotation
    within 1e-5 rad, base frame) within the joint limits; at least ``min_success`` of them
    succeed; one target works as well as many; the inputs are not modified; a class is built by
    ``for_search(max_iter=..., margin=...)``; a registered ``name`` maps to this class.

    Raises:
        AssertionError: the first rule broken, naming the solver.
    """
    label = name or getattr(solver, "__name__", type(solver).__name__)

    def fail(msg: str) -> None:
        raise AssertionError(f"check_ik_solver({label!r}): {msg}")

    if isinstance(solver, type):
        if not issubclass(solver, IKSolver):
            fail("must subclass stiffopt.optimise.IKSolver")
        try:
            ik = solver.for_search(max_iter=80, margin=0.0)
        except Exception as exc:  # noqa: BLE001
            fail(f"for_search(max_iter=80, margin=0.0) fails: {type(exc).__name__}: {exc}")
        if not isinstance(ik, IKSolver):
            fail(f"for_search returned {type(ik).__name__}, not an IKSolver")
    elif isinstance(solver, IKSolver):
        ik = solver
    else:
        fail("must be a stiffopt.optimise.IKSolver subclass or instance")
    robot = _default_robot() if robot is None else robot
    rng = np.random.default_rng(3)
    Q = _configs(robot, 12, seed=5)
    T = robot.fk(Q)
    lo = np.where(np.isfinite(robot.lower), robot.lower, -np.inf)
    hi = np.where(np.isfinite(robot.upper), robot.upper, np.inf)
    seeds = np.clip(Q + rng.uniform(-0.1, 0.1, Q.shape), lo, hi)
    T_copy, S_copy = T.copy(), seeds.copy()
    try:
        out = ik.solve(robot, T, seeds)
        q, ok = out
    except Exception as exc:  # noqa: BLE001
        fail(f"solve(robot, T (12, 4, 4), seeds (12, {robot.n})) fails or does not return (q, success): "
             f"{type(exc).__name__}: {exc}")
    q, ok = np.asarray(q), np.asarray(ok)
    if q.shape != Q.shape or ok.shape != (len(Q),) or ok.dtype != bool:
        fail(f"solve must return q {Q.shape} and success ({len(Q)},) bool, got {q.shape} and {ok.shape} {ok.dtype}")
    if not (np.array_equal(T, T_copy) and np.array_equal(seeds, S_copy)):
        fail("solve modified the targets or seeds it was given")
    if ok.mean() < min_success:
        fail(f"only {int(ok.sum())} of {len(ok)} poses solved from seeds 0.1 rad away (at least "
             f"{min_success:.0%} expected)")
    qs = q[ok]
    if not np.all(np.isfinite(qs)) or not np.all(robot.within_limits(qs, -1e-9)):
        fail("a successful solution is not finite or outside the joint limits")
    Ts = robot.fk(qs, check=False)
    dp = np.linalg.norm(Ts[:, :3, 3] - T[ok][:, :3, 3], axis=-1)
    Rerr = np.swapaxes(T[ok][:, :3, :3], -1, -2) @ Ts[:, :3, :3]
    ang = np.arccos(np.clip((np.trace(Rerr, axis1=-2, axis2=-1) - 1) / 2, -1, 1))
    if np.max(dp) > 1e-6 or np.max(ang) > 1e-5:
        fail(f"a successful solution misses its pose by {np.max(dp):.3g} m / {np.max(ang):.3g} rad "
             "(tolerances 1e-6 m, 1e-5 rad)")
    q1, ok1 = ik.solve(robot, T[:1], seeds[:1])
    if np.shape(q1) != (1, robot.n) or np.shape(ok1) != (1,):
        fail(f"one target must give q (1, {robot.n}) and success (1,), got {np.shape(q1)} and {np.shape(ok1)}")
    if name is not None:
        _registered(IK_SOLVERS, name, solver, fail)


# ---------------------------------------------------------------------- target sources
def check_target_source(source: Any, base_dir: str | Path = ".") -> None:
    """Check that a study target source follows the contract of
    :mod:`stiffopt.study.target_source`: ``source`` is a validated source (an instance of the
    pydantic model its ``type`` names) or the mapping of a study ``targets:`` entry.

    Rules: ``type`` is ``Literal[name]``; the model dumps and validates back to itself and
    refuses an unknown key; ``expand`` (or, for a built-in, the study's expansion) gives at least
    one placement, each with a rigid placement frame, a finite ``xyz`` and at least one rigid
    target pose, the same every time; a registered type maps to this class and a study entry of
    it validates to it.

    Raises:
        AssertionError: the first rule broken, naming the source type.
    """
    from pydantic import BaseModel, ValidationError

    from .study.target_source import (  # the study: scipy and more
        _tag_of,
        validate_target_source,
    )
    from .study.targets import generate_targets

    tag = source.get("type") if isinstance(source, dict) else getattr(source, "type", None)

    def fail(msg: str) -> None:
        raise AssertionError(f"check_target_source({tag!r}): {msg}")

    if isinstance(source, dict):
        try:
            source = validate_target_source(source)
        except (ValidationError, StiffoptError) as exc:
            fail(f"the study entry does not validate: {exc}")
    if not isinstance(source, BaseModel):
        fail("must be a pydantic model instance (subclass stiffopt.study.target_source.TargetSourceSpec)")
    cls = type(source)
    if _tag_of(cls) != tag:
        fail(f"{cls.__name__}.type must be Literal[{tag!r}]")
    data = source.model_dump(mode="json")
    try:
        again = cls.model_validate(data)
    except ValidationError as exc:
        fail(f"model_dump(mode='json') does not validate back: {exc}")
    if again != source:
        fail("model_dump(mode='json') validates to a different source")
    try:
        cls.model_validate({**data, "no_such_key_xyz": 1})
    except ValidationError:
        pass
    else:
        fail("an unknown key is accepted (give the model extra='forbid', e.g. subclass TargetSourceSpec)")
    try:
        ts1 = generate_targets([source], base_dir)
        ts2 = generate_targets([source], base_dir)
    except Exception as exc:  # noqa: BLE001
        fail(f"expanding it fails: {type(exc).__name__}: {exc}")
    if not len(ts1) or not ts1.placements:
        fail("yields no target")
    if not np.array_equal(ts1.T_base_target, ts2.T_base_target):
        fail("expands differently on a second call (seed any randomness)")
    if not _rigid(ts1.T_base_target):
        fail("a target pose is not a finite rigid transform (orthonormal R, det +1, last row 0 0 0 1)")
    for pl in ts1.placements:
        if not _rigid(pl.T_base_frame) or np.shape(pl.xyz) != (3,) or not np.all(np.isfinite(pl.xyz)):
            fail(f"placement {pl.index}: T_base_frame must be rigid (4, 4) and xyz 3 finite numbers (m)")
    if tag in TARGET_SOURCES:
        _registered(TARGET_SOURCES, tag, cls, fail)
        if not isinstance(validate_target_source(data), cls):
            fail("a study entry of this type does not validate to this class")


# ---------------------------------------------------------------------- robots
def check_robot(robot: Any, *, rtol: float = 1e-9, k: int = 6) -> None:
    """Hold a loaded :class:`stiffopt.Robot` to Pinocchio (the oracle): at ``k`` configurations the
    tip pose and the Jacobian at the tip (base axes) equal Pinocchio's ``framePlacement`` and
    ``computeFrameJacobian(LOCAL_WORLD_ALIGNED)`` of its model (re-expressed in the base frame);
    limits ordered; compliances finite and >= 0.

    Raises:
        AssertionError: the first difference, naming the robot.
    """
    import pinocchio as pin  # heavy: only for the check

    def fail(msg: str) -> None:
        raise AssertionError(f"check_robot({getattr(robot, 'name', '?')!r}): {msg}")

    if not np.all(robot.lower <= robot.upper):
        fail("a lower joint limit is above its upper limit")
    if not np.all(np.isfinite(robot.joint_compliance)) or np.any(robot.joint_compliance < 0):
        fail("joint compliances must be finite and >= 0 rad/(N m)")
    bare = robot.with_tool(None)
    model = robot.model
    data = model.createData()
    fid = model.getFrameId(robot.tip, pin.FrameType.BODY)
    R_base_world = np.asarray(robot.T_world_base)[:3, :3].T
    T_base_world = np.linalg.inv(np.asarray(robot.T_world_base))
    for q in _configs(robot, k, seed=11):
        qp = robot.q_to_pinocchio(q)
        pin.framesForwardKinematics(model, data, qp)
        T_ref = T_base_world @ data.oMf[fid].homogeneous
        J_world = pin.computeFrameJacobian(model, data, qp, fid, pin.LOCAL_WORLD_ALIGNED)
        J_ref = np.vstack([R_base_world @ J_world[:3], R_base_world @ J_world[3:]])
        T, J = bare.fk_and_jacobian(q)
        if not np.allclose(T, T_ref, rtol=rtol, atol=1e-9):
            fail(f"tip pose at q = {np.round(q, 3).tolist()} rad differs from Pinocchio's by "
                 f"{float(np.max(np.abs(T - T_ref))):.3g}")
        if not np.allclose(J, J_ref, rtol=rtol, atol=1e-9):
            fail(f"Jacobian at q = {np.round(q, 3).tolist()} rad differs from Pinocchio's by "
                 f"{float(np.max(np.abs(J - J_ref))):.3g}")


def check_robot_format(fmt: Any, sample: str | Path, **from_file_kwargs) -> None:
    """Check a description format (:class:`stiffopt.description.RobotFormat` subclass) on a sample
    file of that format: declarations (name, kind, what it claims), the registry mapping its
    name to it, :func:`stiffopt.description.format_for` choosing it for the sample, and the robot
    the sample loads to held to Pinocchio (:func:`check_robot`). ``from_file_kwargs`` go to
    :meth:`Robot.from_file` (default ``joint_compliance={"assume": 1e-4}``, ``geometry=False``).

    Raises:
        AssertionError: the first rule broken, naming the format.
    """
    label = getattr(fmt, "name", None) or getattr(fmt, "__name__", repr(fmt))

    def fail(msg: str) -> None:
        raise AssertionError(f"check_robot_format({label!r}): {msg}")

    if not (isinstance(fmt, type) and issubclass(fmt, RobotFormat)):
        fail("must be a stiffopt.description.RobotFormat subclass")
    if not fmt.name or not fmt.name.replace("_", "a").isalnum() or not fmt.kind:
        fail("name must be identifier-like and kind non-empty")
    if not fmt.name_endings and not fmt.root_tags:
        fail("claims no file: give name_endings or root_tags")
    if any(e != e.lower() or not e.startswith(".") for e in fmt.name_endings):
        fail(f"name_endings must be lower case and start with '.', got {fmt.name_endings}")
    for meth in ("prepare", "build_model", "build_geometry"):
        if getattr(fmt, meth) is getattr(RobotFormat, meth):
            fail(f"does not implement {meth}()")
    if fmt.name in ROBOT_FORMATS:
        _registered(ROBOT_FORMATS, fmt.name, fmt, fail)
        got = format_for(sample)
        if type(got) is not fmt:
            fail(f"format_for({str(sample)!r}) chose {got.name!r}")
    kw = {"joint_compliance": {"assume": 1e-4}, "geometry": False, **from_file_kwargs}
    try:
        robot = Robot.from_file(sample, **kw)
    except StiffoptError as exc:
        fail(f"the sample does not load: {exc}")
    check_robot(robot)


def check_robot_source(factory: Any, name: str | None = None) -> None:
    """Check a named-robot factory (entry-point group ``stiffopt.robots``):
    ``factory(tool=None, joint_compliance=None, **from_file_kwargs) -> Robot`` loads, takes a tool
    (``T_flange_tcp``) and ``joint_compliance={"assume": c}``, and its robot agrees with Pinocchio
    (:func:`check_robot`); a registered ``name`` maps to it.

    Raises:
        AssertionError: the first rule broken, naming the source.
    """
    label = name or getattr(factory, "__name__", repr(factory))

    def fail(msg: str) -> None:
        raise AssertionError(f"check_robot_source({label!r}): {msg}")

    T = translation([0.0, 0.0, 0.1])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            robot = factory(tool=T, joint_compliance={"assume": 2e-4})
    except Exception as exc:  # noqa: BLE001
        fail(f"factory(tool=..., joint_compliance={{'assume': 2e-4}}) fails: {type(exc).__name__}: {exc}")
    if not isinstance(robot, Robot):
        fail(f"returned {type(robot).__name__}, not a stiffopt.Robot")
    if not np.allclose(robot.T_tip_tcp, T):
        fail("the tool argument (T_flange_tcp) was not applied")
    if not np.allclose(robot.joint_compliance, 2e-4) or robot.compliance_basis != "assumed":
        fail("joint_compliance={'assume': c} was not applied")
    check_robot(robot)
    if name is not None and name in ROBOTS and ROBOTS.get(name) is not factory:
        fail(f"the registry 'stiffopt.robots' maps {name!r} to another object")

