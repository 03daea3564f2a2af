"""Metrics with the uncertainty of the identified joint compliances included.

The joint compliances ``c`` (rad/(N m)) of an identified robot are estimates with a covariance
``Sigma_c`` (:attr:`stiffopt.Robot.joint_compliance_covariance`, from ``identify-cartesian``). The
probability of staying within tolerance (eq. C.24) and the expected squared metric (eq. C.25) are
expectations over the wrench; with the compliance uncertainty they become expectations over the
wrench *and* the compliances:

    P = E_c[ P(m^2 <= 1 | c) ],        E[m^2] = E_c[ E[m^2 | c] ],       c ~ N(c_hat, Sigma_c), c >= 0,

computed by averaging the metric over ``samples`` compliance vectors (scrambled Sobol points mapped
to the normal, antithetic pairs, fixed seed; compliances below 0 set to 0). The stiffness model must
be linear in the joint compliances, ``C_x(c) = C_0 + sum_j c_j (C_j - C_0)`` (VJM, and the extended
VJM with link and tool compliances fixed), which is checked at ``c_hat``; ``C_j`` is the compliance
with only joint j at unit compliance and ``C_0`` the one with rigid joints (TCP point, TCP axes).
Only these two metrics are expectations; for the others (``m`` itself, spectra) an average over the
compliances is not what they mean, and they are refused.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special
from scipy.stats import qmc

from ..errors import IncompatibleError, InputError

__all__ = ["with_compliance_uncertainty", "EXPECTATION_METRICS", "compliance_samples"]

Array = NDArray[np.float64]
EXPECTATION_METRICS = ("probability_within", "expected_tolerance")


def compliance_samples(c: ArrayLike, cov: ArrayLike, samples: int = 1024, seed: int = 0) -> Array:
    """(samples, n) joint compliances ~ N(c, cov) (scrambled Sobol, antithetic), clipped at 0."""
    c = np.asarray(c, float)
    S = np.asarray(cov, float)
    n = c.size
    if S.shape != (n, n):
        raise InputError(f"covariance must be ({n}, {n}), got {S.shape}")
    if samples < 2:
        raise InputError(f"samples must be >= 2, got {samples}")
    w, V = np.linalg.eigh(0.5 * (S + S.T))
    L = V * np.sqrt(np.maximum(w, 0.0))
    half = (samples + 1) // 2
    u = qmc.Sobol(d=n, scramble=True, seed=seed).random(half)
    z = special.ndtri(np.clip(u, 1e-12, 1 - 1e-12))
    z = np.concatenate([z, -z])[:samples]
    return np.maximum(c + z @ L.T, 0.0)


def with_compliance_uncertainty(metric, robot, q: ArrayLike, process, *, cov: ArrayLike | None = None,
                                samples: int = 1024, seed: int = 0, check: bool = True) -> Array:
    """The metric (``probability_within`` or ``expected_tolerance``) for configurations ``q``
    (..., n) rad with the joint-compliance uncertainty included (module docstring); shape (...).

    Args:
        metric: a metric object (:func:`stiffopt.metrics.get_metric`) or its name.
        robot: the robot; its compliances are the mean.
        process: the process (tolerance, Gaussian wrench at the TCP, TCP axes).
        cov: (n, n) compliance covariance, rad^2/(N m)^2; default ``robot.joint_compliance_covariance``.
        samples: compliance samples; seed: their seed.

    Raises:
        IncompatibleError: not an expectation metric, no covariance, or a stiffness model that is
            not linear in the joint compliances.
    """
    from . import get_metric
    from .base import as_process

    m = get_metric(metric) if isinstance(metric, str) else metric
    if m.name not in EXPECTATION_METRICS:
        raise IncompatibleError(f"metric {m.name!r} is not an expectation over the wrench; the compliance "
                                f"uncertainty is included for {', '.join(EXPECTATION_METRICS)} only")
    S = robot.joint_compliance_covariance if cov is None else np.asarray(cov, float)
    if S is None:
        raise IncompatibleError(f"{robot.name} has no joint-compliance covariance (identify-cartesian writes one "
                                "into its compliance file)")
    p = as_process(process)
    m.check_compatible(robot, p)
    qa = robot.check_q(q) if check else np.asarray(q, float)
    n = robot.n
    C0 = robot.with_joint_compliance(np.zeros(n)).compliance(qa, axes="tcp", check=False)
    Cj = np.stack([robot.with_joint_compliance(np.eye(n)[j]).compliance(qa, axes="tcp", check=False) - C0
                   for j in range(n)], axis=-3)  # (..., n, 6, 6)
    c = robot.joint_compliance
    Chat = robot.compliance(qa, axes="tcp", check=False)
    lin = C0 + np.einsum("j,...jab->...ab", c, Cj)
    if not np.allclose(lin, Chat, rtol=1e-9, atol=1e-12 * float(np.max(np.abs(Chat)))):
        raise IncompatibleError(f"the stiffness model ({robot.stiffness_model.describe()}) is not linear in the "
                                "joint compliances; the compliance uncertainty cannot be included")
    cs = compliance_samples(c, S, samples, seed)
    Cs = C0[None] + np.einsum("sj,...jab->s...ab", cs, Cj)  # (samples, ..., 6, 6)
    return np.mean(np.asarray(m.compute(Cs, p), float), axis=0)
