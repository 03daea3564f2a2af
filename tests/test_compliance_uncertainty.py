"""P(within) (C.24) and E[m^2] (C.25) with the identification uncertainty of the joint compliances
included, against a brute-force Monte Carlo over the compliances *and* the wrench (the deflection
built from per-joint unit compliances, not from the metric code)."""

import numpy as np
import pytest

import stiffopt
from stiffopt.errors import IncompatibleError
from stiffopt.metrics import get_metric
from stiffopt.metrics.uncertainty import with_compliance_uncertainty
from stiffopt.process import GaussianWrench, Process
from stiffopt.process.tolerance import from_matrix

Q = np.array([0.3, 0.6, -0.2, -1.2, 0.4, 0.9, 0.1])
MEAN = np.array([40.0, -25.0, -60.0, 1.0, -0.5, 0.5])  # N, N m at the TCP, TCP axes
STD = np.array([8.0, 8.0, 12.0, 0.3, 0.3, 0.3])


@pytest.fixture(scope="module")
def case():
    r = stiffopt.load_robot("iiwa14")
    c = r.joint_compliance
    rng = np.random.default_rng(3)
    G = rng.normal(size=(7, 7))
    M = G @ G.T + 7 * np.eye(7)
    corr = M / np.sqrt(np.outer(np.diag(M), np.diag(M)))
    sd = 0.10 * c  # 10 % identification uncertainty, correlated
    cov = corr * np.outer(sd, sd)
    Cj = np.stack([r.with_joint_compliance(np.eye(7)[j]).compliance(Q, axes="tcp") for j in range(7)])
    # a tolerance that puts the nominal P(within) near 0.6: T = diag(1/s^2) scaled on the deflections
    n = 400_000
    F = MEAN + rng.normal(size=(n, 6)) * STD
    dX = F @ np.einsum("j,jab->ab", c, Cj).T
    s = np.array([1, 1, 1, 0.1, 0.1, 0.1]) * np.quantile(np.abs(dX[:, :3]), 0.9)  # rotations weighted in m/rad
    T = np.diag(1 / s ** 2) / 3.0
    m2 = np.einsum("na,ab,nb->n", dX, T, dX)
    T = T / np.quantile(m2, 0.6)
    proc = Process(from_matrix(T), GaussianWrench(mean=MEAN, std=STD))
    return r.with_compliance_covariance(cov), proc, Cj, cov, T


def _monte_carlo(r, proc, Cj, cov, T, n=2_000_000, seed=11):
    rng = np.random.default_rng(seed)
    L = np.linalg.cholesky(cov)
    p_in = np.empty(0)
    m2s = np.empty(0)
    for _ in range(n // 250_000):
        k = 250_000
        c = np.maximum(r.joint_compliance + rng.normal(size=(k, 7)) @ L.T, 0)
        F = MEAN + rng.normal(size=(k, 6)) * STD
        dX = np.einsum("kj,jab,kb->ka", c, Cj, F)
        m2 = np.einsum("ka,ab,kb->k", dX, T, dX)
        p_in = np.r_[p_in, m2 <= 1.0]
        m2s = np.r_[m2s, m2]
    return p_in.mean(), p_in.std() / np.sqrt(p_in.size), m2s.mean(), m2s.std() / np.sqrt(m2s.size)


def test_probability_and_expected_m2_with_uncertainty_match_monte_carlo(case):
    r, proc, Cj, cov, T = case
    p_nom = float(get_metric("probability_within").evaluate(r, Q, proc))
    p_unc = float(with_compliance_uncertainty("probability_within", r, Q, proc))
    e_nom = float(get_metric("expected_tolerance").evaluate(r, Q, proc))
    e_unc = float(with_compliance_uncertainty("expected_tolerance", r, Q, proc))
    p_mc, p_se, e_mc, e_se = _monte_carlo(r, proc, Cj, cov, T)
    assert p_se < 4e-4
    assert abs(p_unc - p_mc) < 1e-3, (p_unc, p_mc, p_nom)
    assert abs(p_unc - p_nom) > 3e-3  # the uncertainty moves the answer by more than the tolerance
    assert abs(e_unc - e_mc) < 4 * e_se + 1e-3 * e_mc, (e_unc, e_mc, e_nom)
    assert e_unc > e_nom  # E[m^2] is convex in c: uncertainty adds tr(Q Sigma_c) > 0
    # a zero covariance gives back the nominal values
    z = with_compliance_uncertainty("probability_within", r, Q, proc, cov=np.zeros((7, 7)))
    assert float(z) == pytest.approx(p_nom, abs=1e-12)


def test_uncertainty_refused_for_non_expectation_metrics_and_no_covariance(case):
    r, proc, *_ = case
    with pytest.raises(IncompatibleError, match="not an expectation"):
        with_compliance_uncertainty("tolerance", r, Q, proc)
    with pytest.raises(IncompatibleError, match="no joint-compliance covariance"):
        with_compliance_uncertainty("probability_within", r.with_compliance_covariance(None), Q, proc)
