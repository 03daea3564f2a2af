"""Chunked evaluation of the hot path over very many configurations in bounded memory.

Studies evaluate metrics for millions of configurations (targets x starts x iterations). The
functions here take ``q`` of shape (..., n), walk it in chunks of ``chunk`` configurations, and
only keep per-configuration outputs, so peak memory is ``O(chunk)`` beyond the input and the
result (for 1,000,000 configurations of a 7-joint arm: 56 MB of input, 8 MB of output, a few MB
of work space; ``benchmarks/bench_kinematics.py`` prints the measured peak).

Everything is at the TCP point; tolerance, wrench and compliance in TCP axes unless stated.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError, ShapeError, as_real_array
from .process.tolerance import check_tolerance_matrix, checked_tolerance_matrix_cached

Array = NDArray[np.float64]

__all__ = ["map_chunks", "tolerance_metric", "expected_tolerance", "compliance", "DEFAULT_CHUNK", "check_matrix66",
           "check_vector6"]

DEFAULT_CHUNK = 65536


def map_chunks(fn: Callable[[Array], Array], q: ArrayLike, n: int, chunk: int = DEFAULT_CHUNK,
               out_shape: tuple[int, ...] = ()) -> Array:
    """Apply ``fn`` to chunks of ``q`` (..., n) -> output (..., *out_shape), preallocated once.

    Args:
        fn: maps a (k, n) block to a (k, *out_shape) block.
        q: configurations (..., n).
        n: number of joints.
        chunk: configurations per block (>= 1).
    """
    q = as_real_array(q, "q")
    if q.shape[-1:] != (n,):
        raise ShapeError(f"q must have shape (..., {n}), got {q.shape}")
    if not _finite(q):
        raise InputError("q contains NaN or inf")
    if chunk < 1:
        raise InputError(f"chunk must be >= 1, got {chunk}")
    batch = q.shape[:-1]
    flat = q.reshape(-1, n)
    out = np.empty((flat.shape[0],) + out_shape)
    for s in range(0, flat.shape[0], chunk):
        out[s:s + chunk] = fn(flat[s:s + chunk])
    return out.reshape(batch + out_shape)


def _finite(a: Array) -> bool:
    """True when every entry of the float array ``a`` is finite (small arrays: a finite sum has no
    NaN/inf term; a sum that overflows falls back to the entry-wise check)."""
    if a.size <= 64 and math.isfinite(sum(a.ravel().tolist())):  # Python floats: no overflow warning
        return True
    return bool(np.isfinite(a).all())


def check_matrix66(M: ArrayLike, name: str, psd: bool = False) -> Array:
    """(6, 6), finite; with ``psd`` also symmetric positive semi-definite (tolerances, covariances).
    A validated psd matrix comes from the check's cache (shared, read-only)."""
    if psd and type(M) is np.ndarray and M.dtype == np.float64 and M.shape == (6, 6):
        return checked_tolerance_matrix_cached(M, name)
    M = as_real_array(M, name)
    if M.shape != (6, 6):
        raise ShapeError(f"{name} must have shape (6, 6), got {M.shape}")
    if not np.all(np.isfinite(M)):
        raise InputError(f"{name} contains NaN or inf")
    if psd:
        M = check_tolerance_matrix(M, name)
    return M


def check_vector6(v: ArrayLike, name: str) -> Array:
    """(6,), real and finite (a wrench or a 6-vector), or a one-line error naming ``name``."""
    v = as_real_array(v, name)
    if v.shape != (6,):
        raise ShapeError(f"{name} must have shape (6,), got {v.shape}")
    if not _finite(v):
        raise InputError(f"{name} contains NaN or inf")
    return v


_check66, _check6 = check_matrix66, check_vector6  # the names used inside this module


def compliance(robot, q: ArrayLike, axes: str = "tcp", chunk: int = DEFAULT_CHUNK) -> Array:
    """``C_x`` (..., 6, 6) at the TCP from the robot's stiffness model, chunked."""
    return map_chunks(lambda b: robot.compliance(b, axes=axes, check=False), q, robot.n, chunk, (6, 6))


def tolerance_metric(robot, q: ArrayLike, T_tol: ArrayLike, wrench: ArrayLike,
                     chunk: int = DEFAULT_CHUNK) -> Array:
    """Tolerance metric ``m = sqrt(dX^T T dX)``, ``dX = C_x F`` (eq. 3.11), for q (..., n) -> (...).

    Args:
        robot: a :class:`stiffopt.Robot`.
        T_tol: tolerance matrix (6, 6) at the TCP point in TCP axes.
        wrench: ``[Fx Fy Fz Mx My Mz]`` (6,) at the TCP in TCP axes, N and N m.

    The robot's stiffness model computes it (:meth:`StiffnessModel.tolerance_metric`: a fused
    compiled ``q -> m`` kernel for VJM and ExtendedVJM, no ``C_x`` formed).
    """
    T_tol = _check66(T_tol, "T_tol", psd=True)
    F = _check6(wrench, "wrench")
    model = robot.stiffness_model
    return map_chunks(lambda b: model.tolerance_metric(robot, b, T_tol, F), q, robot.n, chunk)


def expected_tolerance(robot, q: ArrayLike, T_tol: ArrayLike, mean: ArrayLike, cov: ArrayLike,
                       chunk: int = DEFAULT_CHUNK) -> Array:
    """``E[m^2] = tr(T S_dX) + mu_dX^T T mu_dX`` (eq. C.25) with ``mu_dX = C mu``, ``S_dX = C S C^T``.

    Args:
        T_tol, cov: (6, 6) at the TCP in TCP axes; mean: (6,) N, N m.

    Returns:
        (...,) for q (..., n), from the robot's stiffness model (:meth:`StiffnessModel.expected_tolerance`).
    """
    T_tol = _check66(T_tol, "T_tol", psd=True)
    mu = _check6(mean, "mean")
    S = _check66(cov, "cov", psd=True)

    model = robot.stiffness_model
    return map_chunks(lambda b: model.expected_tolerance(robot, b, T_tol, mu, S), q, robot.n, chunk)
