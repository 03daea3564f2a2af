"""Whole toolpaths (issue 17, thesis 7.7): graph search vs brute force, path invariants, forced
reconfigurations, the path-frame metric, the JointTrajectory export."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stiffopt.path import PathFrameMetric, exhaustive_layers, path_file_from_dict, plan_path, solve_layers, \
    toolpath_from_setup
from stiffopt.path.export import read_joint_trajectory, trajectory_times, write_path_outputs
from stiffopt.path.graph import path_key
from stiffopt.path.plan import build_graph, solve_graph

PROCESS = {"tolerance": {"type": "cylinder", "radius": 0.5e-3, "length": 5e-3},
           "wrench": {"type": "fixed", "force": [0, 0, -50]}}


def milling_dict(n=6, spacing=0.005, **path):
    R = 0.08
    t = np.linspace(0, n * spacing / R, n)
    d = {"robot": {"name": "iiwa14", "tool": {"xyz": [0, 0, 0.2]}},
         "process": {"tolerance": {"type": "ellipsoid", "semi_axes": [1.0, 0.5e-3, 1e-3]},
                     "wrench": {"type": "fixed", "force": [-6, 9, -3]}},
         "metric": "tolerance", "obstacles": [{"type": "plane", "name": "floor"}],
         "search": {"starts": 24, "refine": 4},
         "path": {"kind": "milling", "max_joint_step": 0.05, "samples": 8, "deviation": 2e-4,
                  "waypoints": [{"xyz": [0.55 + R * np.cos(a), R * np.sin(a), 0.2], "axis": [0, 0, -1]} for a in t],
                  **path}}
    return d


def around_base_dict(degrees=range(0, 420, 30)):
    """Holes on a circle around the base: more than the 340 deg range of joint 1, so the shoulder
    has to flip (a reconfiguration) somewhere."""
    a = np.radians(np.asarray(list(degrees), float))
    return {"robot": {"name": "iiwa14", "tool": {"xyz": [0, 0, 0.2]}}, "process": PROCESS, "metric": "tolerance",
            "search": {"starts": 32},
            "path": {"kind": "drilling", "max_joint_step": 0.8, "samples": 8,
                     "waypoints": [{"xyz": [0.6 * np.cos(x), 0.6 * np.sin(x), 0.3], "axis": [0, 0, -1]} for x in a]}}


@pytest.fixture(scope="module")
def milling():
    tp = toolpath_from_setup(path_file_from_dict(milling_dict()).build())
    return tp, plan_path(tp, samples=8, refine_iters=10)


@pytest.fixture(scope="module")
def around():
    tp = toolpath_from_setup(path_file_from_dict(around_base_dict()).build())
    g = build_graph(tp, samples=16)
    return tp, g


# ---------------------------------------------------------------------- the dynamic programme
@settings(max_examples=60)
@given(st.integers(3, 5), st.integers(1, 4), st.sampled_from(["max", "mean"]), st.integers(0, 2**31 - 1),
       st.floats(0.2, 0.9))
def test_dp_equals_brute_force_on_random_layers(W, K, objective, seed, density):
    rng = np.random.default_rng(seed)
    sizes = rng.integers(1, K + 1, W)
    costs = [np.where(rng.random(k) < 0.1, np.inf, rng.integers(0, 6, k).astype(float)) for k in sizes]
    E = [rng.random((sizes[i], sizes[i + 1])) < density for i in range(W - 1)]
    p, r, obj = solve_layers(costs, E, objective)
    pb, rb, objb = exhaustive_layers(costs, E, objective)
    assert r == rb
    assert obj == pytest.approx(objb) or (np.isinf(obj) and np.isinf(objb))
    if np.isfinite(obj):
        assert path_key(costs, E, p, objective) == pytest.approx((rb, objb))


@settings(max_examples=60)
@given(st.integers(2, 5), st.integers(1, 4), st.sampled_from(["max", "mean"]), st.integers(0, 2**31 - 1),
       st.sampled_from([0.0, 0.05, 0.3, 2.0]))
def test_priced_reconfigurations_equal_brute_force(W, K, objective, seed, price):
    rng = np.random.default_rng(seed)
    sizes = rng.integers(1, K + 1, W)
    costs = [np.where(rng.random(k) < 0.1, np.inf, rng.random(k)) for k in sizes]
    E = [rng.random((sizes[i], sizes[i + 1])) < 0.5 for i in range(W - 1)]
    p, r, obj = solve_layers(costs, E, objective, reconfiguration_cost=price)
    pb, rb, objb = exhaustive_layers(costs, E, objective, reconfiguration_cost=price)
    if not np.isfinite(objb):
        assert not np.isfinite(obj)
        return
    assert obj + price * r == pytest.approx(objb + price * rb, abs=1e-12)
    assert path_key(costs, E, p, objective) == pytest.approx((r, obj))
    # a free reconfiguration gives the unconstrained optimum; a huge price the fewest reconfigurations
    if price == 0.0:
        assert obj == pytest.approx(min(path_key(costs, [np.ones_like(e) for e in E], q, objective)[1]
                                        for q in itertools.product(*[range(len(c)) for c in costs])))


@pytest.mark.parametrize("objective", ["max", "mean"])
def test_dp_equals_exhaustive_search_over_the_same_samples(objective):
    d = milling_dict(n=5)
    d["objective"] = objective
    tp = toolpath_from_setup(path_file_from_dict(d).build())
    g = build_graph(tp, samples=6)
    # at most 5 samples per waypoint (always the naive chain, the last one): 5^5 paths
    rng = np.random.default_rng(1)
    keep = [np.r_[np.sort(rng.choice(len(c) - 1, min(4, len(c) - 1), replace=False)), len(c) - 1] for c in g.cost]
    costs = [g.cost[i][k] for i, k in enumerate(keep)]
    E = [g.E[i][np.ix_(keep[i], keep[i + 1])] for i in range(tp.W - 1)]
    assert sum(e.sum() for e in E) > 0  # there are continuous joins to choose from
    p, r, obj = solve_layers(costs, E, objective)
    pb, rb, objb = exhaustive_layers(costs, E, objective)
    assert (r, obj) == (rb, pytest.approx(objb))
    # and the brute force really enumerated every path
    n_paths = np.prod([len(c) for c in costs])
    assert n_paths == len(list(itertools.product(*[range(len(c)) for c in costs])))


# ---------------------------------------------------------------------- path invariants
def test_every_configuration_reaches_its_waypoint_within_limits(milling):
    tp, res = milling
    T = tp.robot.fk(res.q)
    np.testing.assert_allclose(T[:, :3, 3], tp.T[:, :3, 3], atol=1e-6)
    np.testing.assert_allclose(T[:, :3, 2], tp.T[:, :3, 2], atol=1e-6)
    assert np.all(tp.robot.within_limits(res.q, tp.options.limit_margin - 1e-9))
    steps = np.max(np.abs(np.diff(res.q, axis=0)), axis=1)
    assert res.continuous and np.all(steps <= tp.max_joint_step + 1e-12)
    assert res.max_joint_step == pytest.approx(steps.max())
    # the joint interpolation stays on the contour, collision free (floor + self-collision)
    assert np.all(tp.on_path(np.arange(tp.W - 1), res.q[:-1], res.q[1:]))
    assert tp.checker is not None
    assert np.all(tp.checker.clearance(res.q) >= tp.options.clearance)
    assert np.all(tp.segment_collision_free(res.q[:-1], res.q[1:]))
    # above the singularity margin everywhere
    assert np.all(tp.sigma_min(np.arange(tp.W), res.q) >= tp.options.singularity_margin)


def test_objective_between_lower_bound_and_naive(milling):
    tp, res = milling
    assert np.isfinite(res.naive), res.naive_reason
    assert res.lower_bound <= res.objective + 1e-12
    assert res.objective <= res.naive + 1e-12
    assert res.objective == pytest.approx(np.max(res.metric))
    assert np.all(res.waypoint_optima <= res.metric + 1e-12)
    # the metric reported is the metric of the configurations
    m = tp.values(np.arange(tp.W), res.q)
    np.testing.assert_allclose(res.metric, m, rtol=1e-9)


def test_mean_objective_between_bounds():
    d = milling_dict(n=5)
    d["objective"] = "mean"
    tp = toolpath_from_setup(path_file_from_dict(d).build())
    res = plan_path(tp, samples=6, refine_iters=5)
    assert res.lower_bound <= res.objective + 1e-12
    if np.isfinite(res.naive):
        assert res.objective <= res.naive + 1e-12
    assert res.objective == pytest.approx(np.mean(res.metric))


def test_forced_reconfiguration_is_reported_at_the_cheapest_place(around):
    tp, g = around
    path, _ = solve_graph(tp, g)
    costs, E = g.cost, g.E
    r, obj = path_key(costs, E, path, tp.objective)
    assert r == 1  # joint 1 cannot turn 390 degrees; one shoulder flip suffices
    # no path through the samples does with fewer; with exactly r, none is cheaper: brute force over
    # the place of the reconfiguration (a free join there, continuous joins elsewhere)
    assert solve_layers(costs, E, tp.objective)[1] == r
    best_at = {}
    for p in range(tp.W - 1):
        Ep = [np.ones_like(e) if i == p else e for i, e in enumerate(E)]
        _, rp, op = solve_layers(costs, Ep, tp.objective)
        if rp == 0:
            best_at[p] = op
    assert len(best_at) >= 2  # there is a choice of where to reconfigure
    assert obj == pytest.approx(min(best_at.values()))
    res = plan_path(tp, samples=16, refine_iters=3)
    assert not res.continuous and len(res.reconfigurations) == r
    rec = res.reconfigurations[0]
    assert "iiwa_joint_1" in rec.reason or "moves" in rec.reason
    assert rec.joint_step > tp.max_joint_step
    assert res.naive_reason  # following the first optimum continuously fails


def test_priced_reconfiguration_trades_against_the_objective(around):
    tp, g = around
    lex = solve_layers(g.cost, g.E, "max")
    free = solve_layers(g.cost, g.E, "max", reconfiguration_cost=0.0)
    dear = solve_layers(g.cost, g.E, "max", reconfiguration_cost=1e6)
    assert free[2] <= lex[2] + 1e-12 and free[1] >= lex[1]
    assert dear[1] == lex[1] and dear[2] == pytest.approx(lex[2])
    # the free choice is the worst of the per-sample optima (every layer's cheapest sample)
    assert free[2] == pytest.approx(max(np.min(c) for c in g.cost))


def test_no_reconfiguration_when_the_circle_fits_the_joint_range():
    tp = toolpath_from_setup(path_file_from_dict(around_base_dict(range(0, 150, 30))).build())
    res = plan_path(tp, samples=8, refine_iters=3)
    assert res.continuous


# ---------------------------------------------------------------------- milling: path frame
def test_path_frame_metric_equals_process_moved_to_the_tcp(iiwa):
    """The path-frame metric equals the ordinary metric with the wrench and tolerance given at the
    TCP through their ``at`` pose T_tcp_W (wrench transform, eq. A.19-A.20)."""
    from stiffopt.geometry import pose, rotation_about_z
    from stiffopt.metrics import get_metric
    from stiffopt.process import Process
    from stiffopt.process.process import tolerance_from_spec, wrench_from_spec
    from stiffopt.process.wrench import FixedWrench

    robot = iiwa.with_tool(pose(np.eye(3), [0, 0, 0.2]))
    q = np.array([0.3, 0.8, -0.2, -1.2, 0.4, 0.9, 0.7])
    T = robot.fk(q)
    R_base_W = T[:3, :3] @ rotation_about_z(0.6)  # path frame: TCP turned 0.6 rad about the tool axis
    tolW = tolerance_from_spec({"type": "ellipsoid", "semi_axes": [1.0, 0.3e-3, 1e-3]})
    pW = Process(tolW, FixedWrench([-10, 25, -5]))
    m = get_metric("tolerance")
    ours = PathFrameMetric(m, R_base_W).evaluate(robot, q, pW)[0]
    T_tcp_W = pose(rotation_about_z(0.6), np.zeros(3))
    p_tcp = Process(tolW.at(T_tcp_W), FixedWrench([-10, 25, -5], pose=T_tcp_W))
    ref = m.evaluate(robot, q, p_tcp)
    assert ours == pytest.approx(float(ref), rel=1e-10)
    # and the force turns with the path: the same configuration scores differently when the feed turns
    other = PathFrameMetric(m, T[:3, :3] @ rotation_about_z(2.0)).evaluate(robot, q, pW)[0]
    assert abs(other - ours) > 1e-3 * ours
    # Gaussian wrenches: expected value and probability metrics work in the path frame
    pg = Process(tolW, wrench_from_spec({"type": "gaussian", "mean": [-10, 25, -5, 0, 0, 0],
                                        "std": [2, 5, 1, 0, 0, 0]}))
    for name in ("expected_tolerance", "probability_within"):
        v = PathFrameMetric(get_metric(name), R_base_W).evaluate(robot, q, pg)[0]
        assert np.isfinite(v)


def test_per_waypoint_gaussian_wrench_and_expected_metric():
    d = milling_dict(n=4)
    d["metric"] = "expected_tolerance"
    d["process"]["wrench"] = {"type": "gaussian", "mean": [-6, 9, -3, 0, 0, 0], "std": [1, 2, 0.5, 0, 0, 0]}
    d["path"]["waypoints"][2]["wrench"] = {"type": "gaussian", "mean": [-60, 90, -30, 0, 0, 0],
                                           "std": [10, 20, 5, 0, 0, 0]}
    setup = path_file_from_dict(d).build()
    assert setup.processes[2] is not setup.processes[1]
    tp = toolpath_from_setup(setup)
    res = plan_path(tp, samples=6, refine_iters=3)
    assert np.all(np.isfinite(res.metric))
    assert res.metric[2] > 3 * max(res.metric[1], res.metric[3])  # 10x the load at waypoint 2


def test_csv_waypoints_equal_the_list(tmp_path):
    d = milling_dict(n=4)
    rows = ["x,y,z,ax,ay,az"] + [",".join(repr(float(v)) for v in [*w["xyz"], *w["axis"]]) for w in d["path"]["waypoints"]]
    (tmp_path / "wp.csv").write_text("\n".join(rows) + "\n")
    a = path_file_from_dict(d).build()
    d["path"]["waypoints"] = {"csv": "wp.csv"}
    b = path_file_from_dict(d, base_dir=tmp_path).build()
    np.testing.assert_allclose([t.T_base_target for t in a.tasks], [t.T_base_target for t in b.tasks], atol=1e-15)



def test_hand_written_csv_any_column_order_comments_whitespace(tmp_path):
    """A CSV as a person writes it: a comment, columns in another order and case, spaces, blank lines."""
    from stiffopt.path.spec import read_waypoint_csv

    d = milling_dict(n=4)
    wps = d["path"]["waypoints"]
    lines = ["# my contour, m, base frame", "", " AX , ay,az , X, y ,z "]
    lines += [f" {w['axis'][0]}, {w['axis'][1]} ,{w['axis'][2]},  {float(w['xyz'][0])!r}, {float(w['xyz'][1])!r} , {float(w['xyz'][2])!r}  "
              for w in wps]
    lines.insert(5, "   ")
    lines.insert(6, "# a comment between rows")
    (tmp_path / "wp.csv").write_text("\n".join(lines) + "\n")
    P, A = read_waypoint_csv(tmp_path / "wp.csv")
    np.testing.assert_allclose(P, [w["xyz"] for w in wps], atol=0)
    np.testing.assert_allclose(A, [w["axis"] for w in wps], atol=0)

# ---------------------------------------------------------------------- export
def test_joint_trajectory_parses_back_and_respects_velocity_limits(milling, tmp_path):
    tp, res = milling
    files = write_path_outputs(tmp_path / "out", tp, res, feed_rate=0.02, velocity_scale=0.5)
    names = {p.name for p in files}
    assert {"trajectory.csv", "joint_trajectory.yaml", "metric_along_path.png", "joints_along_path.png",
            "path_result.json"} <= names
    jn, q, t = read_joint_trajectory(tmp_path / "out" / "joint_trajectory.yaml")
    assert jn == list(tp.robot.joint_names)
    np.testing.assert_allclose(q, res.q, atol=0)
    assert t[0] == 0 and np.all(np.diff(t) > 0)
    vel = np.abs(np.diff(q, axis=0)) / np.diff(t)[:, None]
    assert np.all(vel <= 0.5 * tp.robot.velocity_limit * (1 + 1e-6))
    # the feed rate holds where the joints are not the limit
    L = np.linalg.norm(np.diff(tp.T[:, :3, 3], axis=0), axis=1)
    assert np.all(L / np.diff(t) <= 0.02 * (1 + 1e-6))
    import csv

    rows = list(csv.DictReader(open(tmp_path / "out" / "trajectory.csv")))
    assert len(rows) == tp.W and rows[0]["within_tolerance"] in ("0", "1")
    np.testing.assert_allclose([float(r["metric"]) for r in rows], res.metric)
    np.testing.assert_allclose([float(r[tp.robot.joint_names[2]]) for r in rows], res.q[:, 2])
    # tolerance metric with a fixed wrench: inside the tolerance exactly where m <= 1 (eq. 3.11)
    assert [r["within_tolerance"] for r in rows] == [str(int(m <= 1.0)) for m in res.metric]


def test_trajectory_times_hand_example():
    q = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 1.0]])
    P = np.array([[0, 0, 0], [0.01, 0, 0], [0.02, 0, 0]], float)
    t = trajectory_times(q, P, [1.0, 2.0], feed_rate=0.1)
    # segment 1: feed 0.1 s vs joint 0.1 s; segment 2: feed 0.1 s vs joint 2 1.0/2 = 0.5 s
    np.testing.assert_allclose(t, [0.0, 0.1, 0.6])


def test_drilling_holes_are_valued_by_their_stroke():
    from stiffopt.optimise import evaluate_stroke

    d = {"robot": {"name": "iiwa14", "tool": {"xyz": [0, 0, 0.2]}}, "process": PROCESS, "metric": "tolerance",
         "search": {"starts": 16, "refine": 3},
         "path": {"kind": "drilling", "max_joint_step": 0.2, "samples": 6, "refine_iters": 3,
                  "stroke": {"depth": 4e-3, "step": 2e-3},
                  "waypoints": [{"xyz": [0.5 + 0.02 * i, 0.1, 0.25], "axis": [0, 0, -1]} for i in range(3)]}}
    setup = path_file_from_dict(d).build()
    tp = toolpath_from_setup(setup)
    res = plan_path(tp, samples=6, refine_iters=3)
    for i in range(tp.W):
        st = evaluate_stroke(tp.robot, tp.tasks[i], res.q[i], tp.metric, tp.processes[i], tp.options, tp.checker)
        assert st.feasible
        assert res.metric[i] == pytest.approx(st.value, rel=1e-9)
        # the stroke's worst waypoint is at least the entry point's metric
        assert st.value >= tp.metric.evaluate(tp.robot, res.q[i], tp.processes[i]) - 1e-12


def test_six_axis_ur5_milling_path():
    """A third-party 6-axis arm (example-robot-data's UR5: only the tool rotation is redundant)."""
    import stiffopt

    if "ur5" not in stiffopt.robot_names(available_only=True):
        pytest.skip("example-robot-data (stiffopt[robots]) is not installed")
    d = milling_dict(n=5)
    d["robot"] = {"name": "ur5", "tool": {"xyz": [0, 0, 0.1]}, "joint_compliance": {"assume": 1e-4}}
    d["search"]["self_collision"] = False
    for w in d["path"]["waypoints"]:
        w["xyz"] = [w["xyz"][0] - 0.1, w["xyz"][1], 0.15]
    tp = toolpath_from_setup(path_file_from_dict(d).build())
    res = plan_path(tp, samples=6, refine_iters=3)
    assert tp.robot.n == 6 and tp.null_space(np.arange(tp.W), res.q).shape[2] == 1  # the free rotation only
    T = tp.robot.fk(res.q)
    np.testing.assert_allclose(T[:, :3, 3], tp.T[:, :3, 3], atol=1e-6)
    assert res.continuous and res.max_joint_step <= tp.max_joint_step + 1e-12
    assert res.lower_bound <= res.objective + 1e-12
    if np.isfinite(res.naive):
        assert res.objective <= res.naive + 1e-12
