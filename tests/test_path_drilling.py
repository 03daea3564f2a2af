"""Drilling paths (issue 17): the exported motion per hole (approach, feed, retract) with its
timing, and the collision check of the retract lines and of the transfer between holes."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from stiffopt.path import path_file_from_dict, plan_path, toolpath_from_setup
from stiffopt.path.drilling import TRANSFER_RESOLUTION, retract_offsets, transfer_samples
from stiffopt.path.export import read_joint_trajectory, write_path_outputs

PROCESS = {"tolerance": {"type": "cylinder", "radius": 0.5e-3, "length": 5e-3},
           "wrench": {"type": "fixed", "force": [0, 0, -50]}}


def drill_dict(**path):
    return {"robot": {"name": "iiwa14", "tool": {"xyz": [0, 0, 0.2]}}, "process": PROCESS, "metric": "tolerance",
            "search": {"starts": 16, "seed": 0},
            "path": {"kind": "drilling", "max_joint_step": 0.3, "samples": 6, "refine_iters": 3,
                     "stroke": {"depth": 4e-3, "approach": 2e-3, "step": 2e-3}, "retract": 0.012,
                     "waypoints": [{"xyz": [0.50 + 0.03 * k, 0.10, 0.25], "axis": [0, 0, -1]} for k in range(4)],
                     **path}}


class BandChecker:
    """A stand-in collision checker: an 'obstacle' wherever joint j lies in [lo, hi] rad."""

    def __init__(self, j, lo, hi):
        self.j, self.lo, self.hi, self.calls = j, lo, hi, 0

    def clearance(self, q):
        q = np.atleast_2d(q)
        self.calls += q.shape[0]
        return np.where((q[:, self.j] >= self.lo) & (q[:, self.j] <= self.hi), -1.0, 1.0)


@pytest.fixture(scope="module")
def drilled():
    setup = path_file_from_dict(drill_dict()).build()
    tp = toolpath_from_setup(setup)
    return setup, tp, plan_path(tp, samples=6, refine_iters=3)


def test_export_has_approach_feed_retract_per_hole_with_feasible_timing(drilled, tmp_path):
    setup, tp, res = drilled
    write_path_outputs(tmp_path, tp, res, feed_rate=0.02, figures=False)
    rows = list(csv.DictReader(open(tmp_path / "trajectory.csv")))
    names, Q, t = read_joint_trajectory(tmp_path / "joint_trajectory.yaml")
    assert len(rows) == Q.shape[0] == t.size
    st = tp.tasks[0].stroke
    r = tp.retract_distance
    assert r == pytest.approx(0.012)
    for i in range(tp.W):
        mine = [x for x in rows if int(x["waypoint"]) == i]
        phases = [x["phase"] for x in mine]
        # approach down to the stroke start, feed through the stroke, retract back up
        assert phases[0] == "approach" and phases[-1] == "retract" and "feed" in phases
        first_feed = phases.index("feed")
        feed = [float(x["offset"]) for x in mine if x["phase"] == "feed"]
        assert feed == pytest.approx(list(st.offsets()))
        assert float(mine[0]["offset"]) == pytest.approx(-r) and float(mine[-1]["offset"]) == pytest.approx(-r)
        assert all(p == "approach" for p in phases[:first_feed])
        assert all(p == "retract" for p in phases[first_feed + len(feed):])
        # the hole's own configuration is the feed point at offset 0
        k0 = [k for k, x in enumerate(mine) if x["phase"] == "feed" and float(x["offset"]) == 0.0][0]
        q0 = np.array([float(mine[k0][n]) for n in names])
        assert np.allclose(q0, res.q[i], atol=1e-12)
    # every configuration puts the TCP at its row's point, on the hole's axis, at the row's offset
    T = tp.robot.fk(Q)
    P = np.array([[float(x[c]) for c in "xyz"] for x in rows])
    assert np.allclose(T[:, :3, 3], P, atol=2e-6)
    for x, Tk in zip(rows, T):
        i = int(x["waypoint"])
        want = tp.T[i, :3, 3] + float(x["offset"]) * tp.T[i, :3, 2]
        assert np.allclose(Tk[:3, 3], want, atol=2e-6)
        assert np.dot(Tk[:3, 2], tp.T[i, :3, 2]) > 1 - 1e-6
    # time from the feed rate and the URDF velocity limits: increasing, no joint too fast,
    # the TCP never faster than the feed rate
    dt = np.diff(t)
    assert np.all(dt > 0)
    v = np.abs(np.diff(Q, axis=0)) / dt[:, None]
    assert np.all(v <= tp.robot.velocity_limit[None, :] * (1 + 1e-6) + 1e-9)
    assert np.all(np.linalg.norm(np.diff(P, axis=0), axis=1) / dt <= 0.02 * (1 + 1e-6))
    assert np.allclose([float(x["time_from_start"]) for x in rows], t, atol=1e-8)


def test_retract_line_reaches_the_retract_point(drilled):
    _, tp, res = drilled
    R, ok, why = tp.retract_configs(res.q)
    assert ok.all(), why
    T = tp.robot.fk(R)
    want = tp.T[:, :3, 3] - tp.retract_distance * tp.T[:, :3, 2]
    assert np.allclose(T[:, :3, 3], want, atol=1e-6)
    assert retract_offsets(0.012) == pytest.approx([-0.004, -0.008, -0.012])


def test_transfer_samples_are_dense_and_hit_a_thin_obstacle():
    a, b = np.zeros(7), np.r_[0.5, 0.1, np.zeros(5)]
    S = transfer_samples(a[None], b[None])[0]
    assert np.allclose(S[0], a) and np.allclose(S[-1], b)
    assert np.max(np.abs(np.diff(S, axis=0))) <= TRANSFER_RESOLUTION + 1e-12
    # every sample lies on the straight joint-space line
    tt = S[:, 0] / 0.5
    assert np.allclose(S, a + tt[:, None] * (b - a))


def test_transfer_between_holes_is_collision_checked():
    """A thin 'obstacle' band in one joint between the holes' configurations: the straight
    transfer from one retract point to the next crosses it, so that join is not continuous (or
    the planner finds configurations whose transfers avoid it); never a transfer through it."""
    setup = path_file_from_dict(drill_dict()).build()
    free = plan_path(toolpath_from_setup(setup), samples=6, refine_iters=0)
    d = np.abs(np.diff(free.q, axis=0))
    k, j = np.unravel_index(int(np.argmax(d)), d.shape)
    q0 = free.q[:, j]
    lo, hi = sorted(q0[k:k + 2])
    assert hi - lo > 2 * TRANSFER_RESOLUTION  # precondition: the free path crosses a band there
    mid = 0.5 * (lo + hi)
    band = (mid - TRANSFER_RESOLUTION / 2, mid + TRANSFER_RESOLUTION / 2)
    checker = BandChecker(j, *band)
    tp = toolpath_from_setup(setup, checker=checker)
    # the free path's transfer at k is refused by the new check (the old code did not look)
    assert not tp.transfer_free(free.q[k][None], free.q[k + 1][None])[0]
    assert "transfer" in tp.step_reason(k, free.q[k], free.q[k + 1])
    res = plan_path(tp, samples=6, refine_iters=3)
    recon = {r.after for r in res.reconfigurations}
    for i in range(tp.W - 1):
        if i in recon:
            continue
        R, ok, _ = tp.retract_configs(res.q[i:i + 2])
        assert ok.all()
        S = transfer_samples(R[:1], R[1:])[0]
        assert not np.any((S[:, j] >= band[0]) & (S[:, j] <= band[1])), f"transfer {i} -> {i + 1} crosses the band"
    for r in res.reconfigurations:
        assert r.reason


def test_retract_line_collision_makes_the_hole_configuration_infeasible():
    setup = path_file_from_dict(drill_dict()).build()
    tp0 = toolpath_from_setup(setup)
    q = plan_path(tp0, samples=4, refine_iters=0).q
    R, ok, _ = tp0.retract_configs(q[:1])
    assert ok[0]
    # an obstacle touching only the retract point of hole 0 (not the hole itself)
    j = int(np.argmax(np.abs(R[0] - q[0])))
    eps = 0.5 * abs(R[0, j] - q[0, j])
    assert eps > 1e-5  # the retract line moves that joint
    tp = toolpath_from_setup(setup, checker=BandChecker(j, R[0, j] - eps, R[0, j] + eps))
    _, ok, why = tp.retract_configs(q[:1])
    assert not ok[0] and "collision" in why[0]
    assert not tp.node_free(q[:1])[0]
