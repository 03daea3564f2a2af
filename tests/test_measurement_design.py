"""D-optimal measurement design: feasibility of the picks, better than random, brute force on a small case."""

import itertools
from pathlib import Path

import numpy as np
import pytest

import stiffopt
from stiffopt.identify.cartesian import design_matrix, identify_cartesian, tool_point
from stiffopt.identify.design import _greedy_fedorov, design_measurements, load_directions
from stiffopt.optimise.collision import CollisionChecker, Obstacle
from stiffopt.identify.synthetic_tracker import synthetic_measurements

DATA = Path(__file__).parent / "data"
T_PT = tool_point((0.1, 0.05, 0.15))
BOX = [-1.0, 1.0, -1.0, 1.0, 0.1, 1.3]


@pytest.fixture(scope="module")
def iiwa14():
    return stiffopt.load_robot("iiwa14")


@pytest.fixture(scope="module")
def design(iiwa14):
    return design_measurements(iiwa14, 30, T_tip_point=T_PT, box=BOX, candidates=200, seed=1)


def test_design_is_feasible(iiwa14, design):
    q = design.q
    assert q.shape == (30, 7)
    assert np.all(iiwa14.within_limits(q, margin=0.1 - 1e-12))
    rp = iiwa14.with_tool(T_PT)
    P = rp.fk(q)[:, :3, 3]
    np.testing.assert_allclose(P, design.point, atol=1e-12)
    b = np.array(BOX)
    assert np.all((P >= b[0::2]) & (P <= b[1::2]))
    assert np.all(CollisionChecker(rp, [Obstacle.plane()]).clearance(q) >= 0.01)
    np.testing.assert_allclose(np.linalg.norm(design.wrench[:, :3], axis=1), 100.0)


def test_design_beats_random_and_identifies_better(iiwa14, design):
    assert design.log_det > design.random_log_det
    assert design.report.poor == {}
    # the planned design gives smaller errors than a random design of the same size, on average
    errs = {"design": [], "random": []}
    for seed in range(6):
        for name, kw in (("design", dict(q=design.q, wrench=design.wrench)), ("random", {})):
            s = synthetic_measurements(iiwa14, 30, point=T_PT[:3, 3], force=(100, 100), seed=seed, **kw)
            res = identify_cartesian(iiwa14, s.measurements, T_tip_point=T_PT)
            errs[name].append(np.abs(res.compliance / s.true_compliance - 1))
    assert np.mean(errs["design"]) < np.mean(errs["random"])


def test_exchange_matches_brute_force_on_a_small_case():
    r = stiffopt.Robot.from_urdf(DATA / "planar_2r.urdf", joint_compliance=[1e-4, 2e-4])
    rng = np.random.default_rng(0)
    q = rng.uniform(-2.5, 2.5, size=(6, 2))
    W = load_directions(10.0)[:6]
    qc, Wc = np.repeat(q, 6, axis=0), np.tile(W, (6, 1))
    A = design_matrix(r, qc, Wc) * r.joint_compliance
    sel = _greedy_fedorov(A, 3)
    info = np.einsum("ckp,ckq->cpq", A, A)
    best = max(np.linalg.slogdet(info[list(c)].sum(axis=0))[1] for c in itertools.combinations(range(36), 3))
    got = np.linalg.slogdet(info[sel].sum(axis=0))[1]
    assert got >= best - 0.05 * abs(best) - 1e-9  # exchange reaches (near) the global optimum
    assert len(set(sel.tolist())) == 3


def test_forces_through_the_last_axis_flagged_in_the_design(iiwa14):
    d = design_measurements(iiwa14, 15, candidates=60, seed=0)  # point at the flange, on the joint 7 axis
    assert "iiwa_joint_7" in d.report.poor and "passes through its axis" in d.report.poor["iiwa_joint_7"]
    d = design_measurements(iiwa14, 15, candidates=60, seed=0, moment=20.0)  # moments load it ...
    assert "not observable" in d.report.poor.get("iiwa_joint_7", "")  # ... but do not move the point


def test_design_with_tool_compliance_names_what_cannot_be_separated(iiwa14):
    """Forces only, point 0.1 m off the flange axis along tip x: joint 7 moves the point along tip y
    exactly like the tool's y compliance does (dX = c7 r^2 y y^T F), and rotational tool entries do
    not move the point; the plan says so before any measurement."""
    d = design_measurements(iiwa14, 20, T_tip_point=tool_point((0.1, 0, 0.1)), tool_compliance="diagonal",
                            candidates=80, seed=2)
    assert "not separable from iiwa_joint_7" in d.report.poor["tool_y_y"]
    for nm in ("tool_rx_rx", "tool_ry_ry", "tool_rz_rz"):
        assert "measure drx dry drz" in d.report.poor[nm]
    assert np.isfinite(d.report.rel_se[:7]).all() and "tool_x_x" in d.names


def test_design_with_rotations_observes_the_last_joint_on_its_axis(iiwa14):
    d = design_measurements(iiwa14, 15, candidates=60, seed=0, moment=20.0, rotations=True, sigma_rotation=5e-6)
    assert "iiwa_joint_7" not in d.report.poor and np.isfinite(d.report.rel_se[-1])


def test_design_with_rotations_and_tool_full_rank_not_below_random():
    """The issue's case (moments 20 N m, rotations, diagonal tool compliance) from the default point,
    now off the flange axis: full rank, and log det not below the best random design (the exchange
    also starts from it)."""
    import stiffopt
    from stiffopt.identify.design import _greedy_fedorov, design_measurements, last_axis_check

    r = stiffopt.load_robot("iiwa14")
    chk = last_axis_check(r)
    assert chk.on_axis and not last_axis_check(r, tool_point(chk.suggested)).on_axis
    d = design_measurements(r, 20, T_tip_point=tool_point(chk.suggested), moment=20.0, rotations=True,
                            tool_compliance="diagonal", candidates=40, n_random=8, seed=1)
    assert d.report.rank == d.report.n_params == 13
    assert np.isfinite(d.log_det) and d.log_det >= d.random_log_det
    # a singular start with columns of very different scales: the equilibrated ridge still makes progress
    rng = np.random.default_rng(0)
    A = rng.normal(size=(200, 3, 6)) * np.array([1e6, 1e6, 1e6, 1e-3, 1e-3, 1e-3])
    sel = _greedy_fedorov(A, 4)
    M = np.einsum("ckp,ckq->pq", A[sel], A[sel])
    assert np.linalg.matrix_rank(M / np.sqrt(np.outer(np.diag(M), np.diag(M)))) == 6
