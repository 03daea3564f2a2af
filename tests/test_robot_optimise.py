"""Third-party robots in the optimiser and the config files: a UR10 hole with truly distinct
solutions, compliance data made explicit, strict collision checking, the tool as a body (issue 12)."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

import stiffopt
from stiffopt.cli import main
from stiffopt.robots.example_robot_data import ARMS, data_dir

EXAMPLES = Path(__file__).parent.parent / "examples"
ERD = data_dir()
needs_erd = pytest.mark.skipif(ERD is None, reason="example-robot-data not installed")


def _run_json(capsys, args):
    capsys.readouterr()
    rc = main(args)
    out = capsys.readouterr()
    return rc, out.out, out.err


@needs_erd
def test_ur10_hole_distinct_solutions_are_truly_distinct(capsys):
    rc, out, err = _run_json(capsys, ["optimise", str(EXAMPLES / "ur10_hole.yaml"), "--json"])
    assert rc == 0, err
    res = json.loads(out)
    assert res["reachable"] and res["compliance_basis"] == "assumed" and res["relative_ranking_only"]
    assert res["branch_joints"] == ["elbow_joint", "wrist_2_joint"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from stiffopt.config import load_task_file

        setup = load_task_file(EXAMPLES / "ur10_hole.yaml").build()
    r = setup.robot
    Q = np.array([s["q"] for s in res["solutions"]])
    assert Q.shape[0] >= 2
    # within limits, on the hole axis, reported in [-pi, pi) where the +-2 pi limits allow
    assert np.all(r.within_limits(Q))
    assert np.all(np.abs(Q) <= np.pi + 1e-9)
    T = r.fk(Q)
    target = setup.tasks[0].T_base_target
    np.testing.assert_allclose(T[:, :3, 3], np.broadcast_to(target[:3, 3], (Q.shape[0], 3)), atol=1e-6)
    np.testing.assert_allclose(T[:, :3, 2] @ target[:3, 2], 1.0, atol=1e-6)
    # pairwise distinct even when every joint may differ by 2 pi: never the same configuration
    tol = setup.options.distinct_tol
    for i in range(len(Q)):
        for j in range(i + 1, len(Q)):
            d = float(r.joint_distance(Q[i], Q[j]))
            assert d >= 0.5 * tol, (i, j, d)
            # brute force over every 2 pi shift of every joint (3^6 combinations)
            ks = np.array(list(np.ndindex(*(3,) * r.n))) - 1
            assert np.min(np.linalg.norm(Q[i] - Q[j] + 2 * np.pi * ks, axis=1)) >= 0.5 * tol
    # the branch label is the sign of sin(q) of the elbow and wrist joints
    for s in res["solutions"]:
        q = np.array(s["q"])
        assert s["branch"] == "".join("+" if np.sin(q[k]) >= 0 else "-" for k in (2, 4))


def test_distinct_up_to_two_pi_merges_shifted_copies(tmp_path):
    """cluster(): a configuration and its copy shifted by 2 pi on a periodic joint are one; on a
    joint limited to less than 2 pi nothing is wrapped."""
    from stiffopt.optimise.branches import cluster

    urdf = (Path(__file__).parent / "data" / "planar3r.urdf").read_text()
    r = stiffopt.Robot.from_file(Path(__file__).parent / "data" / "planar3r.urdf", tip="tip",
                                 joint_compliance=[1e-4] * 3)
    assert not r.periodic.any()
    q = np.array([[0.1, 0.2, 0.3], [0.1 + 0.4, 0.2, 0.3], [1.0, -1.0, 0.5]])
    assert cluster(r, q, np.arange(3), 0.5, lambda i: True, 10) == [0, 2]
    # the same arm with a continuous first joint: q and q + 2 pi are one configuration
    import re

    cont = tmp_path / "planar_cont.urdf"
    cont.write_text(re.sub(r'type="revolute"', 'type="continuous"', urdf, count=1))
    rc = stiffopt.Robot.from_file(cont, tip="tip", joint_compliance=[1e-4] * 3)
    assert rc.periodic.tolist() == [True, False, False] and rc.continuous.tolist() == [True, False, False]
    qc = np.array([[0.1, 0.2, 0.3], [0.1 + 2 * np.pi, 0.2, 0.3], [0.1 - 4 * np.pi, 0.25, 0.3], [1.0, -1.0, 0.5]])
    assert cluster(rc, qc, np.arange(4), 0.5, lambda i: True, 10) == [0, 3]
    np.testing.assert_allclose(rc.fk(qc[1]), rc.fk(qc[0]), atol=1e-12)
    np.testing.assert_allclose(rc.canonical_q(qc[2]), [0.1, 0.25, 0.3], atol=1e-12)
    if ERD is not None:  # UR10: every joint spans +-2 pi (revolute, not continuous)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ur = stiffopt.load_robot("ur10", geometry=False)
        assert ur.periodic.all() and not ur.continuous.any()
        qa = ur.display_q
        assert float(ur.joint_distance(qa, qa + [-2 * np.pi, 0, 0, 0, 0, 0])) < 1e-12
        assert cluster(ur, np.array([qa, qa + [-2 * np.pi, 0, 0, 0, 0, 0]]), np.arange(2), 0.5,
                       lambda i: True, 10) == [0]


@needs_erd
def test_robot_without_compliances_is_refused_by_optimise(tmp_path, capsys):
    cfg = yaml.safe_load((EXAMPLES / "ur10_hole.yaml").read_text())
    del cfg["robot"]["joint_compliance"]
    p = tmp_path / "t.yaml"
    p.write_text(yaml.safe_dump(cfg))
    rc, out, err = _run_json(capsys, ["optimise", str(p)])
    assert rc == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "ur10 has no known joint compliances" in err and "assume: 1.0e-4" in err and "stiffopt identify" in err
    # with compliances given the result is not flagged
    cfg["robot"]["joint_compliance"] = [1e-4, 1e-4, 2e-4, 3e-4, 3e-4, 3e-4]
    p.write_text(yaml.safe_dump(cfg))
    rc, out, err = _run_json(capsys, ["optimise", str(p), "--json", "--starts", "60"])
    assert rc == 0, err
    assert json.loads(out)["relative_ranking_only"] is False


@needs_erd
def test_missing_meshes_listed_as_unchecked_or_refused_when_strict(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    shutil.copy(ERD / ARMS["ur10"].urdf, tmp_path / "ur10.urdf")
    cfg = yaml.safe_load((EXAMPLES / "ur10_hole.yaml").read_text())
    cfg["robot"].pop("name")
    cfg["robot"]["urdf"] = "ur10.urdf"
    cfg["search"]["starts"] = 40
    p = tmp_path / "t.yaml"
    p.write_text(yaml.safe_dump(cfg))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc, out, err = _run_json(capsys, ["optimise", str(p), "--json"])
    assert rc == 0, err
    res = json.loads(out)
    assert "forearm_link" in res["unchecked_links"] and "upper_arm_link" in res["unchecked_links"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc, out, err = _run_json(capsys, ["optimise", str(p)])
    assert "not checked for collisions (meshes not found): " in out
    cfg["search"]["strict_collision"] = True
    p.write_text(yaml.safe_dump(cfg))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc, out, err = _run_json(capsys, ["optimise", str(p)])
    assert rc == 2 and err.count("\n") == 1
    assert "strict collision checking" in err and "forearm_link" in err


def test_tool_is_a_body_by_default(iiwa):
    """The default search options carry a 0.02 m tool cylinder: a drill dipping into the floor
    collides, the bare flange would not."""
    from stiffopt.optimise import SearchOptions
    from stiffopt.optimise.collision import CollisionChecker, Obstacle
    from stiffopt.optimise.search import _make_checker

    assert SearchOptions().tool_radius == 0.02
    drill = iiwa.with_tool(np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.3], [0, 0, 0, 1.0]]))
    q = np.deg2rad([0, 60, 0, -60, 0, 60, 0])
    z_flange = drill.fk_tip(q)[2, 3]
    floor = Obstacle.plane(point=(0, 0, z_flange - 0.1), name="floor")  # between flange and drill tip
    ch = _make_checker(drill, [floor], SearchOptions(self_collision=False))
    assert ch.tool_id is not None and ch.clearance(q[None])[0] < 0
    bare = CollisionChecker(drill, [floor], self_collision=False, tool_radius=None)
    assert bare.clearance(q[None])[0] > 0


def test_tool_mesh_instead_of_cylinder(iiwa, tmp_path):
    import trimesh

    from stiffopt.optimise.collision import CollisionChecker, Obstacle

    box = trimesh.creation.box(extents=(0.04, 0.04, 0.3))
    box.apply_translation((0, 0, 0.15))  # tip frame: from the flange 0.3 m along z
    f = tmp_path / "drill.stl"
    box.export(f)
    drill = iiwa.with_tool(np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.3], [0, 0, 0, 1.0]]))
    q = np.deg2rad([0, 60, 0, -60, 0, 60, 0])
    z_flange = drill.fk_tip(q)[2, 3]
    floor = Obstacle.plane(point=(0, 0, z_flange - 0.1), name="floor")
    ch = CollisionChecker(drill, [floor], self_collision=False, tool_mesh=f)
    assert ch.clearance(q[None])[0] < 0
    high = Obstacle.plane(point=(0, 0, z_flange - 0.35), name="floor")
    assert CollisionChecker(drill, [high], self_collision=False, tool_mesh=f).clearance(q[None])[0] > 0


@needs_erd
def test_ur10_all_eight_ik_branches_found_without_obstacles():
    """Without floor, tool body or self-collision the UR10 reaches the hole in all 2 x 2 x 2
    shoulder / elbow / wrist branches: eight distinct solutions, each elbow/wrist label twice
    (once per shoulder side)."""
    from stiffopt.config import load_task_file
    from stiffopt.optimise import optimise

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = load_task_file(EXAMPLES / "ur10_hole.yaml").build(starts=400)
    opts = s.options.replace(refine=16, max_solutions=16, self_collision=False, tool_radius=None)
    res = optimise(s.robot, s.tasks[0], s.metric, s.process, [], opts)
    assert len(res.solutions) == 8
    labels = sorted(x.branch for x in res.solutions)
    assert labels == sorted(["++", "--", "+-", "-+"] * 2)
    shoulder = {lab: set() for lab in labels}
    for x in res.solutions:
        shoulder[x.branch].add(round(float(np.degrees(x.q[0]))))
    assert all(len(v) == 2 for v in shoulder.values())  # both shoulder sides per elbow/wrist label


def test_path_command_refuses_a_robot_without_compliances(tmp_path, capsys):
    from stiffopt.robots import IIWA14_URDF

    cfg = yaml.safe_load((EXAMPLES / "drill_pattern.yaml").read_text())
    cfg["robot"] = {"urdf": str(IIWA14_URDF), "tip": "iiwa_link_ee", "tool": {"xyz": [0, 0, 0.2]}}
    p = tmp_path / "p.yaml"
    p.write_text(yaml.safe_dump(cfg))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc, out, err = _run_json(capsys, ["path", str(p)])
    assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert "no known joint compliances" in err and "assume: 1.0e-4" in err


_STUDY = """\
name: assumed
seed: 1
robot: {urdf: ROBOT, tip: iiwa_link_ee, tool: {xyz: [0, 0, 0.2]}JC}
process:
  tolerance: {type: cylinder, radius: 0.5e-3, length: 5.0e-3}
  wrench: {type: fixed, force: [0, 0, -50]}
metrics: [tolerance]
obstacles: [{type: plane, name: floor}]
search: {starts: 12, refine: 2, refine_iters: 5, self_collision: false}
targets:
  - type: list
    poses:
      - {xyz: [0.55, 0.10, 0.25], z_axis: [0, 0, -1]}
"""


def test_study_refuses_unknown_compliances_and_flags_assumed_ones(tmp_path, capsys):
    import csv

    from stiffopt.robots import IIWA14_URDF

    p = tmp_path / "s.yaml"
    p.write_text(_STUDY.replace("ROBOT", str(IIWA14_URDF)).replace("JC", ""))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc, out, err = _run_json(capsys, ["study", str(p), "--out", str(tmp_path / "r0"), "--workers", "1",
                                          "--no-progress"])
    assert rc == 2 and err.count("\n") == 1 and "no known joint compliances" in err
    assert not (tmp_path / "r0" / "results.sqlite").exists()
    p.write_text(_STUDY.replace("ROBOT", str(IIWA14_URDF)).replace("JC", ", joint_compliance: {assume: 1.0e-4}"))
    rc, out, err = _run_json(capsys, ["study", str(p), "--out", str(tmp_path / "r1"), "--workers", "1",
                                      "--no-progress"])
    assert rc == 0, err
    assert "relative ranking only" in out
    rows = list(csv.DictReader((tmp_path / "r1" / "results.csv").open()))
    assert rows[0]["compliance"].startswith("relative ranking only (joint compliances assumed: 0.0001")
    assert "relative ranking only" in (tmp_path / "r1" / "report" / "index.html").read_text()
    summary = json.loads((tmp_path / "r1" / "report" / "summary.json").read_text())
    assert summary["compliance"].startswith("relative ranking only") and summary["unchecked_links"] == []


def test_branch_joints_found_from_the_kinematics(iiwa):
    """iiwa: q2 = 0 aligns axes 1 and 3, q4 = 0 stretches the elbow, q6 = 0 aligns axes 5 and 7;
    the same joints are found on Menagerie's MJCF iiwa (other frames, other names); at each
    found angle the Jacobian is singular for random other joints, and not elsewhere."""
    from stiffopt.optimise.branches import _measure, branch_joints, branch_label

    assert branch_joints(iiwa) == ((1, 0.0), (3, 0.0), (5, 0.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mj = stiffopt.Robot.from_file(Path(__file__).parent / "data" / "menagerie_iiwa14" / "iiwa14.xml",
                                      tip="link7", joint_compliance={"assume": 1e-4}, geometry=False)
    assert [j for j, _ in branch_joints(mj)] == [1, 3, 5]
    q = iiwa.display_q
    assert branch_label(iiwa, q) == "+++"
    q2 = q.copy()
    q2[3] = -q2[3]
    assert branch_label(iiwa, q2) == "+-+"
    if ERD is not None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            talos = stiffopt.load_robot("talos_left_arm", geometry=False)
        bj = dict(branch_joints(talos))
        rng = np.random.default_rng(3)
        Q = talos.lower + (talos.upper - talos.lower) * rng.random((5, talos.n))
        for j, th in bj.items():
            Qs = Q.copy()
            Qs[:, j] = th
            assert np.all(_measure(talos.jacobian(Qs)) < 1e-7)
            Qs[:, j] = th - 0.3  # inside the limits for both joints
            assert np.all(_measure(talos.jacobian(Qs)) > 1e-5)
