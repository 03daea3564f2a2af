"""The tolerance metric family (thesis 3.2-3.3, appendix C).

``C``, ``T`` and the wrench must be expressed at the same point in the same axes (the metric
classes use the TCP point in TCP axes). All functions are batched: ``C`` (..., 6, 6), ``T`` (6, 6)
or (..., 6, 6) (a :class:`stiffopt.process.Tolerance` is accepted), wrenches (6,) or (..., 6),
covariances (6, 6) or (..., 6, 6); leading dimensions broadcast.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike

from .. import batch
from .. import kinematics as _kin
from ..errors import IncompatibleError, InputError
from ..process.tolerance import checked_tolerance_matrix_cached
from .base import (Array, Metric, as_process, batch_shape, check_compliance, covariance_matrix,
                   tolerance_matrix, wrench_vector)

__all__ = [
    "tolerance",
    "relative_tolerance",
    "expected_tolerance",
    "probability_within",
    "deflection_distribution",
    "ToleranceMetric",
    "RelativeToleranceMetric",
    "ExpectedToleranceMetric",
    "ProbabilityWithinMetric",
]


def _quad(x: Array, T: Array) -> Array:
    return np.einsum("...i,...ij,...j->...", x, T, x)


def tolerance(C: ArrayLike, T: ArrayLike, F: ArrayLike) -> Array:
    """Tolerance metric ``m = sqrt(dX^T T dX)`` with ``dX = C F`` (eq. 3.11, C.1).

    Args:
        C: compliance (..., 6, 6) (m/N, 1/N, rad/(N m)).
        T: tolerance (6, 6) or (..., 6, 6), at the point and in the axes of ``C``.
        F: wrench (6,) or (..., 6), N and N m, at the same point and axes.

    Returns:
        m (...), dimensionless; ``m <= 1`` is within tolerance.
    """
    m = _tolerance_compiled(C, T, F)
    if m is not None:
        return m
    C = check_compliance(C)
    Tm = tolerance_matrix(T)
    F = wrench_vector(F)
    batch_shape(C=(C, 2), T=(Tm, 2), F=(F, 1))
    dX = (C @ F[..., None])[..., 0]
    return np.sqrt(np.maximum(_quad(dX, Tm), 0.0))


def _tolerance_compiled(C, T, F):
    """:func:`tolerance` in one compiled pass for float64 C (..., 6, 6), one T (6, 6) and F (6,) or
    (..., 6) of C's batch shape; None when not applicable or an entry is NaN/inf (the checked
    path then reports it)."""
    if not (type(C) is np.ndarray and C.dtype == np.float64 and C.ndim >= 2 and C.shape[-2:] == (6, 6)
            and _kin.use_compiled()):
        return None
    if not (type(F) is np.ndarray and F.dtype == np.float64):
        F = np.asarray(F, dtype=float)
    if not (F.shape == (6,) or F.shape == C.shape[:-1]):
        return None
    # validated once per matrix (cached by content; the cached array is only read here)
    Tm = checked_tolerance_matrix_cached(T, "T", kernel=True)
    if Tm.shape != (6, 6) or not Tm.flags.writeable:
        return None
    K = _kin.kernels()
    fc, ff = C.flags, F.flags
    if C.ndim == 2 and F.ndim == 1 and fc.c_contiguous and ff.c_contiguous and fc.writeable and ff.writeable:  # one matrix
        out = np.empty(1)
        if K.tolerance_from_c(C.reshape(1, 6, 6), F.reshape(1, 6), Tm, out) >= 0:
            return None
        return out[0]
    m = K.tolerance_from_compliance(C, Tm, F)
    return None if m is None else m[()]


def _unit(u: ArrayLike, name: str) -> Array:
    u = wrench_vector(u, name)
    n = np.linalg.norm(u, axis=-1, keepdims=True)
    if np.any(n < 1e-300):
        raise InputError(f"{name} must be a non-zero wrench direction")
    return u / n


def relative_tolerance(C: ArrayLike, T: ArrayLike, direction: ArrayLike) -> Array:
    """Relative tolerance metric ``m_rel = sqrt(u^T C^T T C u)`` for a unit direction ``u`` (3.15).

    ``direction`` is normalised here (``|u| = 1``); then ``m_absolute = |F| m_relative`` for
    ``F = |F| u`` (3.16). Only valid with a linear stiffness model.

    Args:
        C: (..., 6, 6); T: (6, 6) or (..., 6, 6); direction: (6,) or (..., 6), non-zero.

    Returns:
        m_rel (...), in 1/N for a pure force direction.
    """
    return tolerance(C, T, _unit(direction, "direction"))


def deflection_distribution(C: ArrayLike, mean: ArrayLike, cov: ArrayLike) -> tuple[Array, Array]:
    """Mean and covariance of ``dX = C F`` for ``F ~ N(mean, cov)``: ``(C mu, C S C^T)``.

    Returns:
        ``(mu_dX (..., 6), S_dX (..., 6, 6))``.
    """
    C = check_compliance(C)
    mu = wrench_vector(mean, "mean")
    S = covariance_matrix(cov)
    batch_shape(C=(C, 2), mean=(mu, 1), cov=(S, 2))
    mu_dX = (C @ mu[..., None])[..., 0]
    S_dX = C @ S @ np.swapaxes(C, -1, -2)
    return mu_dX, 0.5 * (S_dX + np.swapaxes(S_dX, -1, -2))


def expected_tolerance(C: ArrayLike, T: ArrayLike, mean: ArrayLike, cov: ArrayLike) -> Array:
    """Expected squared metric ``E[m^2] = tr(T S_dX) + mu_dX^T T mu_dX`` (eq. C.25).

    With ``F ~ N(mean, cov)`` and ``dX = C F``: ``mu_dX = C mean``, ``S_dX = C cov C^T``.

    Args:
        C: (..., 6, 6); T: (6, 6) or (..., 6, 6); mean: (6,) or (..., 6) N, N m;
        cov: (6, 6) or (..., 6, 6), symmetric PSD (singular allowed).

    Returns:
        E[m^2] (...), dimensionless. Note: ``E[m^2] <= 1`` does not imply ``P(m^2 <= 1) = 1``.
    """
    Tm = tolerance_matrix(T)
    mu, S = deflection_distribution(C, mean, cov)
    batch_shape(T=(Tm, 2), deflection=(S, 2))
    return np.einsum("...ij,...ji->...", Tm, S) + _quad(mu, Tm)


def probability_within(C: ArrayLike, T: ArrayLike, mean: ArrayLike, cov: ArrayLike,
                       threshold: float = 1.0) -> Array:
    """Probability of staying within tolerance, ``P(m^2 <= threshold)`` (eq. C.24).

    ``m^2 = dX^T T dX`` with ``dX ~ N(C mean, C cov C^T)`` follows a generalised chi-squared
    distribution, evaluated by :func:`stiffopt.gchisq.quadratic_form_cdf`.

    Args:
        C: (..., 6, 6); T: (6, 6) or (..., 6, 6); mean: (6,) or (..., 6); cov: (6, 6) or (..., 6, 6).
        threshold: bound on ``m^2`` (default 1, the tolerance boundary).

    Returns:
        probability in [0, 1], shape (...).
    """
    try:
        from .. import gchisq  # imported lazily (heavy, and optional for the other metrics)
    except ModuleNotFoundError as exc:
        if exc.name != "stiffopt.gchisq":
            raise

        raise IncompatibleError("probability_within needs stiffopt.gchisq, which is not installed") from exc

    Tm = tolerance_matrix(T)
    mu, S = deflection_distribution(C, mean, cov)
    try:
        x = float(threshold)
    except (TypeError, ValueError):
        raise InputError(f"threshold must be a number, got {threshold!r}") from None
    if not np.isfinite(x) or x < 0:
        raise InputError(f"threshold must be finite and >= 0, got {threshold!r}")
    shape = batch_shape(T=(Tm, 2), cov=(S, 2), mean=(mu, 1))
    Tb = np.broadcast_to(Tm, shape + (6, 6))
    Sb = np.broadcast_to(S, shape + (6, 6))
    mub = np.broadcast_to(mu, shape + (6,))
    p = np.asarray(gchisq.quadratic_form_cdf(x, Tb, mub, Sb), dtype=float)
    return np.clip(p, 0.0, 1.0)


# plugin classes ------------------------------------------------------------------------------
def _fused(robot, q, check: bool, fn) -> Array:
    """Evaluate a fused ``q -> m`` path of the robot's stiffness model on validated ``q``."""
    qa = robot.check_q(q) if check else np.asarray(q, dtype=float)
    return fn(qa)


def _prepare_fused(robot, process, F):
    """The stiffness model's prepared ``q -> m`` for one tolerance (6, 6) and one wrench (6,), validated
    once; None for batches of tolerances or wrenches (the metric's own evaluation handles those)."""
    if not _single(process, F):
        return None
    T_tol = batch.check_matrix66(process.tolerance.matrix, "T_tol", psd=True)
    return robot.stiffness_model.prepare_tolerance(robot, T_tol, batch.check_vector6(F, "wrench"))


def _single(process, *vectors) -> bool:
    """True when the tolerance is one (6, 6) and the wrench vectors one (6,) each (not batches)."""
    return np.shape(process.tolerance.matrix) == (6, 6) and all(np.shape(v) == (6,) for v in vectors)


class ToleranceMetric(Metric):
    """``m = sqrt(dX^T T dX)``, ``dX = C_x F`` (eq. 3.11). For a Gaussian wrench ``F`` is its mean."""

    name: ClassVar[str] = "tolerance"
    better = "lower"
    description = "tolerance metric m = sqrt(dX^T T dX), dX = C F (eq. 3.11); Gaussian wrench: its mean"
    unit = ""
    requires_tolerance = True
    requires_wrench = ("fixed", "gaussian")

    def wrench_hint(self, kind: str) -> str:
        return "for a direction-only wrench use 'relative_tolerance'" if kind == "direction" else ""

    def compute(self, C, process):
        return tolerance(C, process.tolerance, process.wrench.mean)

    def evaluate(self, robot, q, process=None, *, check: bool = True):
        """As :meth:`Metric.evaluate`, through the stiffness model's fused ``q -> m`` path
        (:func:`stiffopt.batch.tolerance_metric`: no ``C_x`` formed for VJM and ExtendedVJM)."""
        p = as_process(process)
        self.check_compatible(robot, p)
        if not _single(p, p.wrench.mean):
            return super().evaluate(robot, q, p, check=check)
        return _fused(robot, q, check, lambda qa: batch.tolerance_metric(robot, qa, p.tolerance.matrix,
                                                                       p.wrench.mean))

    def prepare(self, robot, process=None):
        """The model's fused ``q -> m`` (``StiffnessModel.prepare_tolerance``), inputs validated once."""
        p = self._prepared_process(robot, process, ToleranceMetric)
        return None if p is None else _prepare_fused(robot, p, p.wrench.mean)


class RelativeToleranceMetric(Metric):
    """``m_rel = sqrt(u^T C^T T C u)`` for the unit wrench direction ``u`` (eq. 3.15).

    ``u`` is the direction wrench, or the fixed/Gaussian (mean) wrench divided by its magnitude,
    unit in the frame the wrench was given in and then moved to the TCP.
    """

    name: ClassVar[str] = "relative_tolerance"
    better = "lower"
    description = "relative tolerance metric for the wrench direction u (eq. 3.15); m_abs = |F| m_rel"
    unit = "1/N"
    requires_tolerance = True
    requires_wrench = ("direction", "fixed", "gaussian")
    requires_linear = True

    def wrench_direction(self, process) -> Array:
        """``u_f`` at the TCP: the wrench (mean) divided by its norm in the frame it was given in."""
        w = process.wrench
        mag = float(getattr(w, "magnitude", np.linalg.norm(w.mean)))
        if mag <= 0.0:
            raise InputError("relative_tolerance: the process wrench is zero, so it has no direction")
        return w.mean / mag

    def compute(self, C, process):
        # not relative_tolerance(): the direction is unit in the wrench's own frame (3.16)
        return tolerance(C, process.tolerance, self.wrench_direction(process))

    def evaluate(self, robot, q, process=None, *, check: bool = True):
        """As :meth:`Metric.evaluate`, through the stiffness model's fused ``q -> m`` path."""
        p = as_process(process)
        self.check_compatible(robot, p)
        u = self.wrench_direction(p)
        if not _single(p, u):
            return super().evaluate(robot, q, p, check=check)
        return _fused(robot, q, check, lambda qa: batch.tolerance_metric(robot, qa, p.tolerance.matrix, u))

    def prepare(self, robot, process=None):
        """The model's fused ``q -> m`` for the unit direction (``StiffnessModel.prepare_tolerance``)."""
        p = self._prepared_process(robot, process, RelativeToleranceMetric)
        return None if p is None else _prepare_fused(robot, p, self.wrench_direction(p))


class ExpectedToleranceMetric(Metric):
    """``E[m^2] = tr(T S_dX) + mu_dX^T T mu_dX`` (eq. C.25) for a Gaussian (or fixed) wrench."""

    name: ClassVar[str] = "expected_tolerance"
    better = "lower"
    description = "expected squared tolerance metric E[m^2] under a Gaussian wrench (eq. C.25)"
    unit = ""
    requires_tolerance = True
    requires_wrench = ("gaussian", "fixed")
    requires_linear = True

    def wrench_hint(self, kind: str) -> str:
        return "for a direction-only wrench use 'relative_tolerance'" if kind == "direction" else ""

    def compute(self, C, process):
        w = process.wrench
        return expected_tolerance(C, process.tolerance, w.mean, w.cov)

    def evaluate(self, robot, q, process=None, *, check: bool = True):
        """As :meth:`Metric.evaluate`, through the stiffness model's fused path (eq. C.25)."""
        p = as_process(process)
        self.check_compatible(robot, p)
        w = p.wrench
        if not (_single(p, w.mean) and np.shape(w.cov) == (6, 6)):
            return super().evaluate(robot, q, p, check=check)
        return _fused(robot, q, check, lambda qa: batch.expected_tolerance(robot, qa, p.tolerance.matrix,
                                                                         w.mean, w.cov))

    def prepare(self, robot, process=None):
        """The model's prepared ``q -> E[m^2]`` (``StiffnessModel.prepare_expected_tolerance``)."""
        p = self._prepared_process(robot, process, ExpectedToleranceMetric)
        if p is None or not (_single(p, p.wrench.mean) and np.shape(p.wrench.cov) == (6, 6)):
            return None
        T_tol = batch.check_matrix66(p.tolerance.matrix, "T_tol", psd=True)
        mu = batch.check_vector6(p.wrench.mean, "mean")
        cov = batch.check_matrix66(p.wrench.cov, "cov", psd=True)
        return robot.stiffness_model.prepare_expected_tolerance(robot, T_tol, mu, cov)


class ProbabilityWithinMetric(Metric):
    """``P(m^2 <= threshold)`` for a Gaussian wrench (eq. C.24); higher is better."""

    name: ClassVar[str] = "probability_within"
    better = "higher"
    description = "probability P(m^2 <= 1) of staying within tolerance under a Gaussian wrench (eq. C.24)"
    unit = ""
    requires_tolerance = True
    requires_wrench = ("gaussian",)
    requires_linear = True

    def __init__(self, threshold: float = 1.0) -> None:
        t = float(threshold)
        if not np.isfinite(t) or t < 0:
            raise InputError(f"threshold must be finite and >= 0, got {threshold!r}")
        self.threshold = t

    def params(self):
        return {"threshold": self.threshold}

    def wrench_hint(self, kind: str) -> str:
        if kind == "fixed":
            return "a fixed wrench has no distribution (the probability is 0 or 1); use 'tolerance' or give a gaussian wrench"
        return "a direction-only wrench has no magnitude; use 'relative_tolerance'"

    def compute(self, C, process):
        w = process.wrench
        return probability_within(C, process.tolerance, w.mean, w.cov, self.threshold)
