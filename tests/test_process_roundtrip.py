"""Process specs survive a round trip; poses must be rigid; degenerate tolerances are handled."""

import numpy as np
import pytest

import stiffopt
from stiffopt import gchisq
from stiffopt.process import tolerance as tolerances
from stiffopt.geometry import pose_from_xyz_rpy
from stiffopt.process import FixedWrench, GaussianWrench, Process


@pytest.mark.parametrize("make", [
    lambda P: FixedWrench(force=[20.0, 0.0, -50.0], moment=[0.1, 0.0, 0.0], pose=P),
    lambda P: GaussianWrench(mean=[0, 0, -50, 0, 0, 0], std=[0, 0, 5, 0, 0, 0], pose=P),
])
def test_wrench_given_away_from_the_tcp_round_trips(make):
    P = pose_from_xyz_rpy([0.0, 0.02, 0.1], [0.1, -0.2, 0.3])
    w = make(P)
    back = Process.from_spec({"tolerance": {"type": "sphere", "radius": 1e-3}, "wrench": w.to_spec()}).wrench
    assert back.magnitude == pytest.approx(w.magnitude, rel=1e-14)  # eq. 3.16 uses |F| as given
    np.testing.assert_allclose(back.mean, w.mean, atol=1e-12)
    np.testing.assert_allclose(back.cov, w.cov, atol=1e-12)


def test_scaled_pose_is_refused_for_tolerances():
    scaled = np.diag([2.0, 1.0, 1.0, 1.0])
    with pytest.raises(stiffopt.InputError, match="rotation"):
        tolerances.sphere(1e-3).at(scaled)
    with pytest.raises(stiffopt.ConfigError, match="at"):
        Process.from_spec({"tolerance": {"type": "sphere", "radius": 1e-3, "at": scaled.tolist()},
                           "wrench": {"type": "fixed", "force": [0, 0, -50]}})


def test_zero_tolerance_probability_is_one():
    # T = 0: m = 0 for every deflection, so the probability of m^2 <= 1 is exactly 1
    p = gchisq.quadratic_form_cdf(1.0, np.zeros((6, 6)), np.zeros((3, 6)), np.eye(6))
    np.testing.assert_array_equal(p, 1.0)
