"""CollisionChecker.clearance prunes pairs by bounding spheres (issue 17 speed): it must equal the
exhaustive minimum over every checked pair, colliding configurations included."""

from __future__ import annotations

import numpy as np
import pytest

import stiffopt
from stiffopt.optimise.collision import CollisionChecker, Obstacle


@pytest.mark.parametrize("name", ["iiwa14", "ur5"])
def test_pruned_clearance_equals_exhaustive_minimum(name):
    if name not in stiffopt.robot_names(available_only=True):
        pytest.skip(f"{name} not installed")
    robot = stiffopt.load_robot(name)
    obstacles = [Obstacle.plane(name="floor"), Obstacle.box([0.2, 0.2, 0.2], np.array([[1, 0, 0, 0.5], [0, 1, 0, 0], [0, 0, 1, 0.1], [0, 0, 0, 1.0]]), name="box"),
                 Obstacle.sphere(0.05, [0.0, 0.4, 0.5], name="ball")]
    ch = CollisionChecker(robot, obstacles, tool_radius=0.02)
    ch._prune = True  # the bundled iiwa14 has primitives only (not pruned by default): test it anyway
    assert ch.n_pairs > 5
    rng = np.random.default_rng(1)
    Q = rng.uniform(robot.lower, robot.upper, (60, robot.n))
    ref = np.array([np.min(ch.distances(q)) for q in Q])
    got = ch.clearance(Q)
    assert np.any(ref < 0) and np.any(ref > 0)  # both colliding and free configurations tested
    # coal's GJK stops at its own tolerance (1e-6 m, warm-started from the previous query), so the
    # two orders of evaluation agree to that; a wrongly pruned pair would differ by centimetres
    np.testing.assert_allclose(got, ref, atol=2e-6, rtol=0)
