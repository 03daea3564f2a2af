"""Honest standard errors of identify-cartesian, by simulation: hidden tracker data on the
ROS-Industrial KUKA KR 16-2 from an independent generator (tests/tracker_oracle.py: Pinocchio on the
upstream URDF, exact non-linear equilibrium, tool spring composed on SE(3)), many seeds, each
variant: the standardised errors (estimate - truth) / se have SD near 1 and the 95 % intervals
cover the truth at the nominal rate, for every joint.

To keep the suite fast the configurations and loads of a variant are fixed and only the noise
(and the outliers) change per seed: the coverage of an interval is a statement given the design.
The exact (noise-free) deflections are computed once per design.
"""

import warnings

import numpy as np
import pytest

import stiffopt
from stiffopt.identify.cartesian import identify_cartesian
from stiffopt.identify.tracker_data import TrackerMeasurements, tool_point
from tracker_oracle import KR16_COMPLIANCE, KR16_TOOL, KR16_XACRO, Oracle

POINT = (0.05, 0.02, 0.20)  # the measured point, m, flange frame
SEEDS = 120


@pytest.fixture(scope="module")
def kr16():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the visual meshes are not in tests/data
        return stiffopt.Robot.from_file(KR16_XACRO, tip="flange", joint_compliance=list(KR16_COMPLIANCE))


@pytest.fixture(scope="module")
def oracle():
    return Oracle()


def _simulate(kr16, oracle, *, tool, rotations, drop, outliers, sigmas, m=36, design_seed=7):
    clean = oracle.generate(m, design_seed, point=POINT, tool=KR16_TOOL if tool != "none" else None,
                            noise=0.0, rotation_noise=0.0)
    truth = np.concatenate([KR16_COMPLIANCE, KR16_TOOL if tool != "none" else []])
    z, cover, found = [], [], 0
    for s in range(SEEDS):
        rng = np.random.default_rng(10_000 + s)
        d = clean.displacement + rng.normal(0, 7e-6, (m, 3))
        r = clean.rotation + rng.normal(0, 20e-6, (m, 3))
        bad = rng.choice(m, outliers, replace=False) if outliers else []
        if outliers:
            v = rng.normal(size=(outliers, 3))
            d[bad] += 150e-6 * v / np.linalg.norm(v, axis=1, keepdims=True)
        meas = TrackerMeasurements.from_arrays(clean.q, clean.wrench, d, r if rotations else None)
        res = identify_cartesian(kr16, meas, T_tip_point=tool_point(POINT), tool_compliance=tool,
                                 drop_outliers=drop, **sigmas)
        found += set(res.outliers) == set(int(i) for i in bad)
        est = np.array([p.value for p in res.parameters])
        se = np.array([p.se for p in res.parameters])
        lo = np.array([p.ci_low for p in res.parameters])
        hi = np.array([p.ci_high for p in res.parameters])
        z.append((est - truth) / se)
        cover.append((lo <= truth) & (truth <= hi))
    return np.array(z), np.array(cover), found


VARIANTS = {
    "joints, displacements": dict(tool="none", rotations=False, drop=False, outliers=0, sigmas={}),
    "joints + tool, rotations, 2 outliers dropped, noise estimated":
        dict(tool="diagonal", rotations=True, drop=True, outliers=2, sigmas={}),
    "joints + tool, rotations, sigmas given":
        dict(tool="diagonal", rotations=True, drop=False, outliers=0,
             sigmas=dict(sigma_displacement=7e-6, sigma_rotation=20e-6)),
}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_coverage_of_the_intervals_on_hidden_kr16_data(kr16, oracle, variant):
    kw = VARIANTS[variant]
    z, cover, found = _simulate(kr16, oracle, **kw)
    n = KR16_COMPLIANCE.size
    sd = z[:, :n].std(axis=0, ddof=1)
    cov = cover[:, :n].mean(axis=0)
    # 120 seeds: the SD of an SD is ~0.065, of a coverage ~0.02 (limits ~ 3.5 sigma)
    assert np.all((sd > 0.78) & (sd < 1.22)), (variant, sd)
    assert np.all((cov > 0.88) & (cov <= 1.0)), (variant, cov)
    assert abs(float(cover[:, :n].mean()) - 0.95) < 0.025, (variant, cover[:, :n].mean())
    assert np.all(np.abs(z[:, :n].mean(axis=0)) < 0.35), (variant, z.mean(axis=0))
    if kw["outliers"]:
        assert found == SEEDS  # every gross outlier found, nothing else
    if kw["tool"] != "none":  # tool entries: bounded at 0, intervals cut at 0, still cover
        assert np.all(cover[:, n:].mean(axis=0) > 0.88), cover[:, n:].mean(axis=0)


def test_pooled_scale_with_a_wrong_ratio_is_what_made_intervals_dishonest(kr16, oracle):
    """The old behaviour (one pooled noise scale, the ratio fixed at the 5 um / 20 urad defaults
    while the tracker has 7 um / 20 urad): the rotation-informed tool entries are over-covered and
    the noise levels misestimated; the default now estimates each block's level (this test keeps the
    mechanism visible: it fails if a fixed ratio is ever honest by accident)."""
    z, cover, _ = _simulate(kr16, oracle, tool="diagonal", rotations=True, drop=False, outliers=0,
                            sigmas=dict(sigma_displacement=2e-6, sigma_rotation=20e-6))
    sd = z.std(axis=0, ddof=1)
    assert np.max(np.abs(sd - 1.0)) > 0.3, sd


def test_bounded_fit_at_zero(kr16, oracle):
    """A tool entry whose truth is 0: the constrained estimate is >= 0, at the bound in about half the
    seeds (reported), its interval starts at 0 and covers the truth at the nominal rate."""
    tool = KR16_TOOL.copy()
    tool[2] = 0.0
    m = 36
    clean = oracle.generate(m, 5, point=POINT, tool=tool, noise=0.0, rotation_noise=0.0)
    at, cov, vals = 0, 0, []
    for s in range(60):
        rng = np.random.default_rng(s)
        meas = TrackerMeasurements.from_arrays(clean.q, clean.wrench, clean.displacement + rng.normal(0, 7e-6, (m, 3)),
                                               clean.rotation + rng.normal(0, 20e-6, (m, 3)))
        res = identify_cartesian(kr16, meas, T_tip_point=tool_point(POINT), tool_compliance="diagonal")
        p = {q.name: q for q in res.parameters}["tool_z_z"]
        vals.append(p.value)
        at += p.at_bound
        cov += p.ci_low <= 0.0 <= p.ci_high
        assert p.value >= 0 and p.ci_low >= 0 and p.ci_low <= p.value <= p.ci_high
        if p.at_bound:
            assert p.value == 0.0 and p.ci_low == 0.0 and p.row()["at_bound"] and "tool_z_z" in " ".join(res.notes)
    assert 15 <= at <= 45
    assert cov >= 54
