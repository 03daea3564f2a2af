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

With a *fixed* wrench ``F`` (the metric of eq. 3.11) the deflection is linear in the compliances,
``dX = C_0 F + sum_j c_j (C_j - C_0) F = a + B c``, so over ``c ~ N(c_hat, Sigma_c)`` it is Gaussian,
``N(a + B c_hat, B Sigma_c B^T)``, and P(within) = P(m^2 <= 1) is the generalised chi-squared CDF of
eq. C.24 with that deflection distribution, computed exactly (the clipping at ``c >= 0`` left out:
it matters only when a standard error is comparable to its compliance). Nominally that
probability is 1 or 0 (m <= 1 or not); with the uncertainty it is the chance that the identified
robot really stays within tolerance.

:func:`compliance_uncertainty` gathers both values, nominal and with the uncertainty, for the
configurations an optimisation or a study reports (:class:`ComplianceUncertainty`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import IncompatibleError, InputError
from . import get_metric
from .base import as_process, tolerance_matrix

__all__ = ["with_compliance_uncertainty", "EXPECTATION_METRICS", "compliance_samples",
           "ComplianceUncertainty", "compliance_uncertainty", "SAMPLES"]

SAMPLES = 1024  # compliance samples of the reports (optimise, studies, evaluate)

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
    from scipy import special  # heavy (0.3 s): only when there is a covariance to sample
    from scipy.stats import qmc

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
    m = get_metric(metric) if isinstance(metric, str) else metric
    if m.name not in EXPECTATION_METRICS:
        raise IncompatibleError(f"metric {m.name!r} is not an expectation over the wrench; the compliance "
                                f"uncertainty is included for {', '.join(EXPECTATION_METRICS)} only")
    S = robot.joint_compliance_covariance if cov is None else np.asarray(cov, float)
    if S is None:
        raise IncompatibleError(f"{robot.name} has no joint-compliance covariance (identify-cartesian writes one "
                                "into its compliance file)")
    p = as_process(process)
    fixed_p = (m.name == "probability_within" and p is not None and p.wrench is not None
               and p.wrench.kind == "fixed")
    if fixed_p:  # P over the compliances alone (module docstring); needs the tolerance only
        if p.tolerance is None:
            raise IncompatibleError("metric 'probability_within' needs a process tolerance (process.tolerance), "
                                    "but the process has none")
    else:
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
    if fixed_p:
        from .. import gchisq

        F = np.asarray(p.wrench.mean, float)
        B = np.einsum("...jab,b->...aj", Cj, F)  # (..., 6, n): dX = C_0 F + B c
        mu = np.einsum("...ab,b->...a", C0, F) + np.einsum("...aj,j->...a", B, c)
        cov_dx = np.einsum("...aj,jk,...bk->...ab", B, 0.5 * (S + S.T), B)
        Tm = np.broadcast_to(tolerance_matrix(p.tolerance), mu.shape[:-1] + (6, 6))
        pr = np.asarray(gchisq.quadratic_form_cdf(m.threshold, Tm, mu, cov_dx), float)
        return np.clip(pr, 0.0, 1.0)
    cs = compliance_samples(c, S, samples, seed)
    Cs = C0[None] + np.einsum("sj,...jab->s...ab", cs, Cj)  # (samples, ..., 6, 6)
    return np.mean(np.asarray(m.compute(Cs, p), float), axis=0)


@dataclass(frozen=True)
class ComplianceUncertainty:
    """P(within) (eq. C.24) and E[m^2] (eq. C.25) of configurations, nominal and with the joint-compliance
    uncertainty included (:func:`with_compliance_uncertainty`); dimensionless, TCP point, TCP axes.
    Each is a float for one configuration or an array (...) for a batch, None where the process does
    not define it (no Gaussian or fixed wrench). With a fixed wrench the nominal P(within) is 1 or 0
    (m <= 1 or not) and the one with the uncertainty is over the compliances alone."""

    probability_within: float | Array | None
    probability_within_with_compliance_uncertainty: float | Array | None
    expected_tolerance: float | Array | None
    expected_tolerance_with_compliance_uncertainty: float | Array | None
    samples: int = SAMPLES

    FIELDS = ("probability_within", "probability_within_with_compliance_uncertainty",
              "expected_tolerance", "expected_tolerance_with_compliance_uncertainty")

    def at(self, k: int) -> ComplianceUncertainty:
        """The values of configuration ``k`` of a batch."""
        return ComplianceUncertainty(*(None if getattr(self, f) is None else float(np.asarray(getattr(self, f))[k])
                                       for f in self.FIELDS), samples=self.samples)

    def to_dict(self) -> dict:
        """JSON form: the four values (floats or lists, None where undefined) and ``samples``."""
        def j(v):
            return None if v is None else (float(v) if np.ndim(v) == 0 else np.asarray(v, float).tolist())

        return {**{f: j(getattr(self, f)) for f in self.FIELDS}, "samples": self.samples}


def compliance_uncertainty(robot, q: ArrayLike, process, *, samples: int = SAMPLES, seed: int = 0,
                           check: bool = True) -> ComplianceUncertainty | None:
    """P(within) and E[m^2] for configurations ``q`` (..., n) rad, nominal and with the robot's
    joint-compliance covariance included (:class:`ComplianceUncertainty`, values of shape (...)).

    None when there is nothing to carry: the robot has no covariance, its compliances are not given
    (assumed or placeholder: no absolute values to be uncertain about), the stiffness model is not
    linear in the wrench (P(within) and E[m^2] need ``dX = C_x F``), or the process has no tolerance
    or no Gaussian/fixed wrench. P(within) is for the threshold 1 (m^2 <= 1).

    Raises:
        IncompatibleError: a stiffness model that is not linear in the joint compliances.
    """
    p = as_process(process)
    if (robot.joint_compliance_covariance is None or robot.compliance_basis != "given"
            or not getattr(robot.stiffness_model, "linear", True) or p is None
            or p.tolerance is None or p.wrench is None or p.wrench.kind not in ("gaussian", "fixed")):
        return None
    qa = robot.check_q(q) if check else np.asarray(q, float)
    e_nom = np.asarray(get_metric("expected_tolerance").evaluate(robot, qa, p, check=False), float)
    e_unc = with_compliance_uncertainty("expected_tolerance", robot, qa, p, samples=samples, seed=seed, check=False)
    if p.wrench.kind == "gaussian":
        p_nom = np.asarray(get_metric("probability_within").evaluate(robot, qa, p, check=False), float)
    else:  # a fixed wrench: m^2 = E[m^2] exactly, within or not
        C = robot.compliance(qa, axes="tcp", check=False)
        dX = np.einsum("...ab,b->...a", C, np.asarray(p.wrench.mean, float))
        m2 = np.einsum("...a,ab,...b->...", dX, tolerance_matrix(p.tolerance), dX)
        p_nom = (m2 <= 1.0).astype(float)
    p_unc = with_compliance_uncertainty("probability_within", robot, qa, p, samples=samples, seed=seed, check=False)

    def out(v):
        v = np.asarray(v, float)
        return float(v) if v.ndim == 0 else v

    return ComplianceUncertainty(out(p_nom), out(p_unc), out(e_nom), out(e_unc), samples=samples)
