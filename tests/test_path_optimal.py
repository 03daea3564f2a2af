"""Toolpaths optimal over every branch and for the bottleneck (issue 23): the minimax refinement
against an exhaustive search, the mirrored branch found whatever the seed, a bottleneck whose
neighbours give way, the certificate, reconfiguration motions planned and exported."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import yaml

from stiffopt.optimise.branches import branch_label
from stiffopt.path import path_file_from_dict, plan_path, toolpath_from_setup
from stiffopt.path.export import (
    read_joint_trajectory,
    read_reconfigurations,
    to_jsonable,
    write_path_outputs,
)
from stiffopt.path.problem import distinct_digits
from stiffopt.path.reconfigure import motion_collision_free, plan_motion

ROBOT = {"name": "iiwa14", "tool": {"xyz": [0, 0, 0.2]}}
CYL = {"type": "cylinder", "radius": 0.5e-3, "length": 5e-3}


def alternating(n, step, force=60.0, free_rotation=True):
    """Holes 1 cm apart whose lateral force (TCP axes) alternates between x and y: each hole's
    optimum wants the tool turned 90 degrees from its neighbours', which the step limit forbids."""
    return {"robot": ROBOT, "process": {"tolerance": CYL, "wrench": {"type": "fixed", "force": [0, 0, -50]}},
            "metric": "tolerance", "obstacles": [{"type": "plane", "name": "floor"}],
            "search": {"starts": 24, "refine": 4},
            "path": {"kind": "drilling", "max_joint_step": step, "free_rotation": free_rotation, "samples": 8,
                     "waypoints": [{"xyz": [0.5 + 0.01 * i, 0.1, 0.3], "axis": [0, 0, -1],
                                    "wrench": {"type": "fixed",
                                               "force": [force, 0, -50] if i % 2 else [0, force, -50]}}
                                   for i in range(n)]}}


def check_path(tp, res):
    """Every configuration on its waypoint (position and tool axis), in the limits with margin,
    above the singularity margin, within the step limit over the continuous moves."""
    T = tp.robot.fk(res.q)
    np.testing.assert_allclose(T[:, :3, 3], tp.T[:, :3, 3], atol=1e-6)
    np.testing.assert_allclose(T[:, :3, 2], tp.T[:, :3, 2], atol=1e-6)
    assert np.all(tp.robot.within_limits(res.q, tp.options.limit_margin - 1e-9))
    assert np.all(tp.sigma_min(np.arange(tp.W), res.q) >= tp.options.singularity_margin)
    steps = np.max(np.abs(np.diff(res.q, axis=0)), axis=1)
    cont = np.ones(tp.W - 1, bool)
    for r in res.reconfigurations:
        cont[r.after] = False
    assert np.all(steps[cont] <= tp.max_joint_step + 1e-12)
    np.testing.assert_allclose(res.metric, tp.values(np.arange(tp.W), res.q), rtol=1e-9)


def without_minimax(monkeypatch):
    from stiffopt.path import plan

    monkeypatch.setattr(plan, "minimax_refine", lambda tp, Q, c, cont, **k: (Q, c, {}))
    monkeypatch.setattr(plan, "_pursuit_starts", lambda tp, g, Q, c, cont, best, stats: (Q, c, cont))


# ---------------------------------------------------------------------- messages
def test_step_reason_prints_digits_that_tell_the_step_from_the_limit():
    assert distinct_digits(0.05 + 3e-12, 0.05) == ("0.050000000003", "0.05")
    assert distinct_digits(4.551, 0.8) == ("4.55", "0.8")
    tp = toolpath_from_setup(path_file_from_dict(alternating(2, 0.05)).build())
    q = np.zeros(7)
    q2 = q.copy()
    q2[3] = 0.05 + 1e-9
    why = tp.step_reason(0, q, q2)
    assert why == "joint iiwa_joint_4 moves 0.050000001 rad > max_joint_step 0.05 rad"


def test_max_joint_step_is_null_when_every_move_is_a_reconfiguration():
    d = alternating(2, 0.2)
    d["path"]["waypoints"][1]["xyz"] = [0.5, 0.45, 0.3]  # joint 1 turns 0.53 rad at least
    tp = toolpath_from_setup(path_file_from_dict(d).build())
    res = plan_path(tp, samples=4, refine_iters=2)
    assert len(res.reconfigurations) == 1 and np.isnan(res.max_joint_step)
    assert json.loads(json.dumps(to_jsonable(res.to_dict())))["max_joint_step"] is None


# ---------------------------------------------------------------------- the bottleneck
def _trace(tp, i, q0, h=0.01, limit=700):
    """The self-motion through q0 at waypoint i (fixed tool rotation: one dimension), both ways,
    in steps of h rad (max-norm), until a margin is hit or the loop closes: (K, n)."""
    out = [q0]
    for sign in (1.0, -1.0):
        q = q0.copy()
        prev = None
        for _ in range(limit):
            N = tp.null_space(np.array([i]), q[None])[0][:, 0]
            if prev is not None and N @ prev < 0:
                N = -N
            prev = N
            qn, ok = tp.project(np.array([i]), (q + sign * h * N / np.max(np.abs(N)))[None])
            if not tp.feasible(np.array([i]), qn, ok)[0] or not tp.node_free(qn)[0]:
                break
            q = qn[0]
            if len(out) > 10 and np.max(np.abs(q - q0)) < h / 2:
                break
            out.append(q)
    return np.array(out)


def test_minimax_equals_exhaustive_search_on_a_discretised_self_motion():
    """Three holes, fixed tool rotation (a one-dimensional self-motion per hole), a step limit
    that couples them: the path's worst cost equals the exact bottleneck over every combination
    of the holes' self-motions discretised at 0.01 rad (the whole connected self-motion of the
    solution's branch at each hole), within the discretisation."""
    d = alternating(3, 0.05, free_rotation=False)
    tp = toolpath_from_setup(path_file_from_dict(d).build())
    res = plan_path(tp, samples=8, refine_iters=10)
    check_path(tp, res)
    assert res.continuous
    layers = [_trace(tp, i, res.q[i]) for i in range(3)]
    assert min(len(x) for x in layers) > 100
    costs = [tp.costs(np.full(len(L), i), L) for i, L in enumerate(layers)]

    def joins(a, b):
        return np.max(np.abs(layers[b][None, :, :] - layers[a][:, None, :]), axis=2) <= tp.max_joint_step

    A01, A12 = joins(0, 1), joins(1, 2)
    # exact over all triples: for each middle sample, the best feasible left and right ends
    left = np.min(np.where(A01, costs[0][:, None], np.inf), axis=0)
    right = np.min(np.where(A12, costs[2][None, :], np.inf), axis=1)
    exhaustive = float(np.min(np.maximum(np.maximum(left, right), costs[1])))
    ours = float(np.max(res.cost))
    assert ours <= exhaustive * (1 + 1e-3)
    assert ours >= exhaustive * (1 - 1e-2)


def test_bottleneck_needs_its_neighbours_to_give_way(monkeypatch):
    d = alternating(5, 0.05)
    tp = toolpath_from_setup(path_file_from_dict(d).build())
    res = plan_path(tp, samples=8, refine_iters=10)
    check_path(tp, res)
    without_minimax(monkeypatch)
    tp2 = toolpath_from_setup(path_file_from_dict(d).build())
    own = plan_path(tp2, samples=8, refine_iters=10)
    # lowering each waypoint's own cost leaves the bottleneck; the minimax moves its neighbours
    assert res.objective < 0.9 * own.objective
    assert res.stats["minimax_accepted"] >= 1
    # the worst waypoint is held by the step limit to a neighbour (which gave way as far as it can)
    b = int(np.argmax(res.cost))
    cert = res.certificate
    assert not cert.optimal and cert.gap_percent > 1
    assert any(x.kind == "step_limit" and x.waypoint in (b - 1, b) for x in cert.limits), cert.statement
    assert "the step limit between waypoints" in cert.statement
    assert cert.gap_percent == pytest.approx(100 * (res.objective - res.lower_bound) / res.lower_bound)


# ---------------------------------------------------------------------- every branch
def arc_behind_the_base(n=21):
    """Holes on an arc behind the base across 180 degrees (150 to 210 deg), past joint 1's
    +-170 deg: the best path reaches back over the shoulder on the mirrored branch (q2 and q4
    negated) at every hole; the code before issue 23 found it for seeds 1 and 2 but not 0."""
    a = np.radians(np.linspace(150, 210, n))
    return {"robot": ROBOT, "process": {"tolerance": CYL, "wrench": {"type": "fixed", "force": [0, 0, -50]}},
            "metric": "tolerance", "obstacles": [{"type": "plane", "name": "floor"}], "search": {"starts": 48},
            "path": {"kind": "drilling", "max_joint_step": 0.2,
                     "waypoints": [{"xyz": [0.55 * np.cos(x), 0.55 * np.sin(x), 0.3], "axis": [0, 0, -1]} for x in a]},
            "objective": "max"}


def test_mirrored_branch_found_for_every_seed():
    objs = []
    for seed in (0, 1, 2):
        d = arc_behind_the_base()
        d["search"]["seed"] = seed
        tp = toolpath_from_setup(path_file_from_dict(d).build())
        res = plan_path(tp, samples=24, refine_iters=15)
        check_path(tp, res)
        assert res.continuous
        # the mirrored branch: q2 < 0 and q4 < 0 at every hole
        assert all(branch_label(tp.robot, q)[:2] == "--" for q in res.q)
        assert res.certificate.optimal, res.certificate.statement
        assert res.certificate.statement.startswith("optimal: equals the per-waypoint lower bound")
        objs.append(res.objective)
    assert max(objs) <= min(objs) * 1.01


# ---------------------------------------------------------------------- reconfigurations
def pillar_path():
    return {"robot": ROBOT, "process": {"tolerance": CYL, "wrench": {"type": "fixed", "force": [0, 0, -50]}},
            "metric": "tolerance",
            "obstacles": [{"type": "plane", "name": "floor"},
                          {"type": "box", "name": "pillar", "size": [0.12, 0.12, 0.5], "xyz": [0.55, 0.0, 0.25]}],
            "search": {"starts": 8},
            "path": {"kind": "drilling", "max_joint_step": 0.2,
                     "waypoints": [{"xyz": [0.5, -0.3, 0.2], "axis": [0, 0, -1]},
                                   {"xyz": [0.5, 0.3, 0.2], "axis": [0, 0, -1]}]}}


def test_reconfiguration_motion_goes_around_an_obstacle():
    tp = toolpath_from_setup(path_file_from_dict(pillar_path()).build())
    qa = np.array([-0.6, 0.9, 0, -1.0, 0, 1.2, 0])
    qb = qa.copy()
    qb[0] = 0.6
    assert np.all(tp.collision_free(np.stack([qa, qb])))
    assert not motion_collision_free(tp, np.stack([qa, qb]), 0.002)  # the straight line hits the pillar
    motion, note = plan_motion(tp, qa, qb, seed=0)
    assert motion is not None, note
    assert "RRT-Connect" in note
    np.testing.assert_array_equal(motion[0], qa)
    np.testing.assert_array_equal(motion[-1], qb)
    assert motion_collision_free(tp, motion, 0.002)  # checked at 0.002 rad, finer than the planner


def test_reconfigurations_planned_and_flagged_in_both_exports(tmp_path):
    a = np.radians(np.arange(0, 391, 65))
    d = {"robot": ROBOT, "process": {"tolerance": CYL, "wrench": {"type": "fixed", "force": [0, 0, -50]}},
         "metric": "tolerance", "obstacles": [{"type": "plane", "name": "floor"}], "search": {"starts": 24},
         "path": {"kind": "drilling", "max_joint_step": 1.3, "samples": 8,
                  "waypoints": [{"xyz": [0.6 * np.cos(x), 0.6 * np.sin(x), 0.3], "axis": [0, 0, -1]} for x in a]}}
    tp = toolpath_from_setup(path_file_from_dict(d).build())
    res = plan_path(tp, samples=8, refine_iters=3)
    check_path(tp, res)
    assert len(res.reconfigurations) == 1  # joint 1 cannot turn 390 degrees
    r = res.reconfigurations[0]
    assert r.motion is not None, r.plan_note
    R, _, _ = tp.retract_configs(res.q[[r.after, r.after + 1]])
    np.testing.assert_allclose(r.motion[0], R[0])
    np.testing.assert_allclose(r.motion[-1], R[1])
    assert motion_collision_free(tp, r.motion, 0.002)
    assert r.times[-1] > 0
    write_path_outputs(tmp_path, tp, res, feed_rate=0.05, velocity_scale=0.5, figures=False)
    _, q, t = read_joint_trajectory(tmp_path / "joint_trajectory.yaml")
    recs = read_reconfigurations(tmp_path / "joint_trajectory.yaml")
    assert len(recs) == 1 and recs[0]["after_waypoint"] == r.after
    s, e = recs[0]["start_point"], recs[0]["end_point"]
    np.testing.assert_allclose(q[s], r.motion[0])
    np.testing.assert_allclose(q[e], r.motion[-1])
    np.testing.assert_allclose(q[s:e + 1][[0, -1]], r.motion[[0, -1]])
    # timed at the (scaled) velocity limits: one joint at its limit on every segment of the motion
    v = 0.5 * tp.robot.velocity_limit
    seg = np.abs(np.diff(q[s:e + 1], axis=0)) / np.diff(t[s:e + 1])[:, None] / v
    np.testing.assert_allclose(seg.max(axis=1), 1.0, rtol=1e-6)
    # velocities in every point, within the limits, zero where the robot stops
    doc = yaml.safe_load((tmp_path / "joint_trajectory.yaml").read_text())
    vel = np.array([p["velocities"] for p in doc["points"]])
    assert vel.shape == q.shape
    assert np.all(np.abs(vel) <= v * (1 + 1e-9))
    assert not vel[s].any() and not vel[e].any() and not vel[0].any() and not vel[-1].any()
    with open(tmp_path / "trajectory.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == q.shape[0]
    flagged = [k for k, row in enumerate(rows) if row["reconfiguration"] == "1"]
    assert flagged == list(range(s, e + 1))
    assert sum(row["reconfiguration_before"] == "1" for row in rows) == 1
    assert rows[s + 1]["waypoint"] == str(r.after + 1) if e > s + 1 else True


def test_minimax_in_windows_holds_the_rest_and_never_raises_the_worst_cost():
    from stiffopt.path import minimax_refine
    from stiffopt.path.plan import build_graph, solve_graph

    tp = toolpath_from_setup(path_file_from_dict(alternating(5, 0.05)).build())
    g = build_graph(tp, samples=8)
    path, _ = solve_graph(tp, g)
    Q = np.array([g.q[i][k] for i, k in enumerate(path)])
    c = np.array([g.cost[i][k] for i, k in enumerate(path)])
    cont = np.array([bool(g.E[i][path[i], path[i + 1]]) for i in range(tp.W - 1)])
    Q2, c2, st = minimax_refine(tp, Q, c, cont, window=3, outer=4)
    assert np.max(c2) <= np.max(c)
    np.testing.assert_allclose(c2, tp.costs(np.arange(tp.W), Q2), rtol=1e-12)
    steps = np.max(np.abs(np.diff(Q2, axis=0)), axis=1)
    assert np.all(steps[cont] <= tp.max_joint_step)
    assert np.all(tp.feasible(np.arange(tp.W), Q2))
    moved = np.flatnonzero(np.any(Q2 != Q, axis=1))
    assert moved.size == 0 or moved.max() - moved.min() < 3 * st["minimax_accepted"]
