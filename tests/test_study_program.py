"""The recommended placement's program (OUT/recommended/) and its physical meaning in the report
(issue 22 items 5 and 6): the drilling sequence checked against Pinocchio and the study's targets,
the deflections against C_x w by hand (C_x = J C_q J^T), the naive configuration against a brute
force over IK solutions, and the report's text."""

from __future__ import annotations

import csv
import json
import os

import numpy as np
import pinocchio as pin
import pytest

from stiffopt.errors import InputError
from stiffopt.study import load_results, study_from_dict, write_report
from stiffopt.study.runner import run_study

STEP = 0.2
CONFIG = {
    "name": "program test", "seed": 0,
    "robot": {"name": "iiwa14", "tool": {"xyz": [0, 0, 0.2]}},
    "process": {"tolerance": {"type": "cylinder", "radius": 0.5e-3, "length": 5e-3},
                "wrench": {"type": "gaussian", "mean": [0, 0, -50, 0, 0, 0], "std": [0, 0, 5, 0, 0, 0]}},
    "metrics": ["tolerance"],
    "task": {"free_rotation": True, "stroke": {"depth": 0.005, "step": 0.0025}},
    "obstacles": [{"type": "box", "name": "table", "size": [1.6, 1.6, 0.05], "xyz": [0.4, 0.3, -0.026]}],
    "search": {"starts": 16, "refine": 2, "tool_radius": 0.03},
    "program": {"max_joint_step": STEP, "samples": 8, "refine_iters": 3},
    "targets": [{"type": "workpiece", "name": "blank", "holes": {"count": 3, "spacing": 0.008, "axis": "x"},
                 "positions": {"x": [0.55, 0.675], "y": [0.0], "z": 0.0},
                 "orientations": [{"name": "horizontal", "xyz": [0, 0, 0.105]}],
                 "obstacles": [{"type": "box", "name": "vice", "size": [0.16, 0.1, 0.09], "xyz": [0, 0, -0.052]}]}],
}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("program")
    run_study(study_from_dict(CONFIG), out, workers=1, progress=False)
    index = write_report(out, workers=1)
    res = load_results(out)
    rec = json.loads((out / "report" / "recommended.json").read_text())
    return out, res, rec, index.read_text()


def _pin_tcp(robot):
    model = robot.model.copy() if hasattr(robot.model, "copy") else pin.Model(robot.model)
    fid = model.getFrameId(robot.tip)
    f = model.frames[fid]
    model.addFrame(pin.Frame("tcp_check", f.parentJoint, fid, f.placement * pin.SE3(robot.T_tip_tcp),
                             pin.FrameType.OP_FRAME))
    return model, model.getFrameId("tcp_check")


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_program_files_checked_with_pinocchio_against_the_targets(study):
    out, res, rec, _ = study
    prog = rec["program"]
    assert "error" not in prog and "skipped" not in prog, prog
    d = out / "recommended"
    for name in ("trajectory.csv", "joint_trajectory.yaml", "path_result.json"):
        assert (d / name).is_file()
    robot = res.build_robot()
    from stiffopt.path.export import read_joint_trajectory

    names, Qy, t = read_joint_trajectory(d / "joint_trajectory.yaml")
    rows = _rows(d / "trajectory.csv")
    assert names == list(robot.joint_names) and Qy.shape == (len(rows), 7)
    Q = np.array([[float(r[j]) for j in names] for r in rows])
    np.testing.assert_array_equal(Q, Qy)  # the two files hold the same motion
    assert np.all(np.diff(t) > 0)
    # every point on its hole's target line, by Pinocchio (not the planner's own FK)
    targets = np.flatnonzero(res.placement == rec["placement"])
    targets = targets[np.argsort(res.hole[targets])]
    assert prog["targets"] == targets.tolist()
    model, fid = _pin_tcp(robot)
    data = model.createData()
    seen = set()
    for r, q in zip(rows, Q):
        T = res.T_base_target[targets[int(r["waypoint"])]]
        s = float(r["offset"])
        pin.framesForwardKinematics(model, data, robot.q_to_pinocchio(q))
        M = data.oMf[fid].homogeneous
        assert np.linalg.norm(M[:3, 3] - (T[:3, 3] + s * T[:3, 2])) <= 1e-6
        assert np.degrees(np.arccos(np.clip(M[:3, 2] @ T[:3, 2], -1, 1))) <= 1e-4
        if r["phase"] == "feed":
            seen.add(int(r["waypoint"]))
    assert seen == {0, 1, 2}  # every hole drilled
    assert np.all(Q >= robot.lower - 1e-12) and np.all(Q <= robot.upper + 1e-12)
    assert np.max(np.abs(np.diff(Q, axis=0))) <= STEP + 1e-12  # transfers included
    # one branch: the holes' configurations within the step of each other
    Qh = np.array(prog["q_rad"])
    assert np.max(np.abs(np.diff(Qh, axis=0))) <= STEP + 1e-12 and prog["continuous"]
    assert prog["check"]["ok"] and prog["check"]["position_error_max_m"] <= 1e-6
    # the viewer plays the folder
    from stiffopt.viewer.path_app import check_path_dir

    check_path_dir(d)


def test_deflections_are_C_x_w_by_hand(study):
    _, res, rec, _ = study
    robot = res.build_robot()
    ph = rec["physical"]
    w = np.array([0, 0, -50.0, 0, 0, 0])
    eps, l = 0.5e-3, 5e-3
    for h in ph["holes"]:
        p = h["program"]
        q = np.array(p["q_deciding_rad"])
        J = robot.jacobian(q, axes="tcp")
        C = J @ np.diag(robot.joint_compliance) @ J.T  # VJM, eq. 2.x: C_x = J C_q J^T
        dX = C @ w
        np.testing.assert_allclose(p["dX_tcp"], dX, rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(robot.deflection(q, w, axes="tcp"), dX, rtol=1e-9, atol=1e-15)
        re = np.hypot(dX[0], dX[1]) * 1e6
        rd = np.hypot(dX[0] + l * dX[4], dX[1] - l * dX[3]) * 1e6
        assert p["radial_entry_um"] == pytest.approx(re, rel=1e-9)
        assert p["radial_depth_um"] == pytest.approx(rd, rel=1e-9)
        assert p["axial_um"] == pytest.approx(dX[2] * 1e6, rel=1e-9)
        # the tolerance metric is the two radial displacements over the radius (eq. C.17)
        assert p["m"] == pytest.approx(np.hypot(re, rd) * 1e-6 / eps, rel=1e-6)
        # E[m^2] = m^2 at the mean + tr(T C Sigma C^T) (eq. C.25): with a rank-1 axial std it is
        # m^2 + (std/mean)^2 m^2 for this purely axial wrench
        assert p["expected_m2"] == pytest.approx(p["m"] ** 2 * (1 + (5 / 50) ** 2), rel=1e-6)
        # the program's m at the hole is what the path reports
    assert [h["program"]["m"] for h in ph["holes"]] == pytest.approx(rec["program"]["metric_per_hole"], rel=1e-9)


def test_naive_gain_definition(study):
    rec = study[2]
    ph = rec["physical"]
    assert ph["home_q_rad"] == [0.0] * 7 and "zero configuration" in ph["home_q_source"]
    for h in ph["holes"]:
        assert h["gain"] == pytest.approx(h["naive"]["m"] / h["program"]["m"], rel=1e-12)
    assert ph["worst"]["gain"] == pytest.approx(ph["worst"]["naive_m"] / ph["worst"]["program_m"], rel=1e-12)
    assert ph["worst"]["program_m"] == pytest.approx(max(h["program"]["m"] for h in ph["holes"]))


def test_naive_configuration_is_the_nearest_ik_solution_brute_force(iiwa):
    from stiffopt.geometry import pose_from_xyz_rpy
    from stiffopt.optimise import NumericIK, Task
    from stiffopt.optimise.nearest import nearest_configuration

    robot = iiwa.with_tool(pose_from_xyz_rpy([0, 0, 0.2]))
    task = Task.drill([0.6, 0.1, 0.15], [0, 0, -1])
    home = np.array([0.0, 0.3, 0.0, -1.2, 0.0, 0.9, 0.0])
    nr = nearest_configuration(robot, task, home)
    T = robot.fk(nr.q)
    np.testing.assert_allclose(T[:3, 3], [0.6, 0.1, 0.15], atol=1e-8)
    assert T[:3, 2] @ np.array([0, 0, -1.0]) == pytest.approx(1.0, abs=1e-9)
    assert nr.distance == pytest.approx(np.linalg.norm(nr.q - home))
    assert nr.stationarity < 1e-4  # first-order optimal on the manifold
    # brute force: IK from 400 random seeds; none is nearer home
    rng = np.random.default_rng(1)
    S = robot.lower + (robot.upper - robot.lower) * rng.random((400, 7))
    q, ok, _ = NumericIK(max_iter=200).solve_task(robot, task.T_base_target, S, free_rotation=True)
    d = np.linalg.norm(q[ok] - home, axis=1)
    assert ok.sum() > 100 and nr.distance <= d.min() + 1e-6
    # the default home is the zero configuration clipped into the limits
    assert nearest_configuration(robot, task).q_home.tolist() == [0.0] * 7


def test_home_q_is_checked():
    from stiffopt.study.build import StudyContext

    cfg = {**CONFIG, "task": {**CONFIG["task"], "home_q": [0.0] * 6}}
    with pytest.raises(InputError, match=r"task.home_q: 6 values; the robot .* has 7 joints"):
        StudyContext.from_config(study_from_dict(cfg).normalised(), ".")
    cfg = {**CONFIG, "task": {**CONFIG["task"], "home_q": [0.0, 0, 0, 3.0, 0, 0, 0]}}
    with pytest.raises(InputError, match=r"task.home_q: iiwa_joint_4 = 3.0 rad is outside its limits"):
        StudyContext.from_config(study_from_dict(cfg).normalised(), ".")


def test_report_states_the_process_deflections_and_program(study):
    out, _, rec, html = study
    assert "radius 0.5 mm, length 5 mm" in html
    assert "mean force (0, 0, -50) N (|F| = 50 N), std (0, 0, 5) N" in html
    assert "tool offset (TCP in the flange frame) (0, 0, 200) mm" in html
    assert "radial at entry [&micro;m]" in html and "axial [&micro;m]" in html
    assert "tolerance radius [&micro;m]</th>" in html and "<td>500</td>" in html
    assert "E[m&sup2;]" in html and "expected_tolerance" in html
    assert "gain m(naive) / m(program)" in html and "IK solution nearest the home configuration" in html
    assert "<h3>Margin trade-off</h3>" in html
    tr = rec.get("margin_tradeoff")
    if tr and isinstance(tr.get("with_margins"), dict):  # the recommendation provides it: shown
        assert "<td>with the margins (the recommendation)</td>" in html
    else:  # the named slot until the record has it
        assert "not provided by this recommendation record (field <code>margin_tradeoff</code>)" in html
    assert "one continuous motion" in html and "<b>passed</b>" in html
    assert f"stiffopt view {out}/recommended" in html
    assert 'src="program_joints.png"' in html and 'src="program_metric.png"' in html
    for h in rec["physical"]["holes"]:  # the numbers in the table are the record's
        assert f"<td>{h['program']['radial_entry_um']:.1f}</td>" in html
    txt = (out / "report" / "recommended.txt").read_text().splitlines()
    assert txt[1].startswith("Process: cylinder tolerance: radius 0.5 mm, length 5 mm")
    assert "um radial at the entry" in txt[2] and "(tolerance radius 500 um)" in txt[2]
    assert txt[3].startswith(f"program: {out}/recommended/ (3 holes, one continuous motion") and "check passed" in txt[3]
    for f in ("program_joints.png", "program_metric.png"):
        assert (out / "report" / f).read_bytes()[:4] == b"\x89PNG"


def test_margin_tradeoff_slot_reads_the_record():
    from stiffopt.study.report import tradeoff_html

    t = tradeoff_html({"metric": "tolerance", "margin_tradeoff": {
        "with_margins": {"value": 0.526, "margins": {"joint_limit": 0.1746}, "required": {"joint_limit": 0.1745}},
        "without_margins": {"value": 0.076, "margins": {"joint_limit": 0.03}, "required": {"joint_limit": 0.02}}}})
    assert "<td>with the margins (the recommendation)</td><td>0.526</td><td>joint_limit 10.0 deg</td>" in t
    assert "<td>without the margins</td><td>0.076</td><td>joint_limit 1.1 deg</td><td>joint_limit 1.7 deg</td>" in t
    assert "not provided" not in t
    assert "not provided" in tradeoff_html({})
    assert "0.3" in tradeoff_html({"margin_tradeoff": {"other_layout": 0.3}})  # any other layout: shown as is


def test_no_stale_program_and_no_writing_through_a_link(study, tmp_path):
    _, res, rec, _ = study
    from stiffopt.study.report import recommended_program

    # a skipped program removes the earlier one (it belonged to another recommendation)
    d = tmp_path / "prog"
    d.mkdir()
    (d / "trajectory.csv").write_text("old")
    (d / "mine.txt").write_text("user file")
    prog, phys, jobs = recommended_program(res, {**rec, "placement": None}, d)
    assert prog == {"skipped": "no recommended placement"} and phys is None and jobs == []
    assert not (d / "trajectory.csv").exists() and (d / "mine.txt").read_text() == "user file"
    # a link at the program folder is refused, nothing is written where it points
    target = tmp_path / "elsewhere"
    target.mkdir()
    link = tmp_path / "link"
    os.symlink(target, link)
    prog, phys, _ = recommended_program(res, rec, link)
    assert "symbolic link" in prog["error"] and phys is None  # said in the report, which is still written
    assert list(target.iterdir()) == []
    # a file of the user's named like the folder is left alone
    (tmp_path / "afile").write_text("mine")
    prog, _, _ = recommended_program(res, rec, tmp_path / "afile")
    assert "is a file" in prog["error"] and (tmp_path / "afile").read_text() == "mine"


def test_program_for_any_placement_and_bad_placement(study):
    _, res, rec, _ = study
    from stiffopt.study.program import program_for_placement

    other = next(p["placement"] for p in res.placements if p["placement"] != rec["placement"])
    prog = program_for_placement(res, other)
    assert prog.placement == other and prog.result.q.shape == (3, 7)
    with pytest.raises(InputError, match="placement = 99"):
        program_for_placement(res, 99)


def test_process_statement_other_tolerances_and_wrenches(iiwa):
    from stiffopt.geometry import pose_from_xyz_rpy
    from stiffopt.process import Process
    from stiffopt.study.physical import deflection_components, process_statement
    from stiffopt.study.report import process_text

    robot = iiwa.with_tool(pose_from_xyz_rpy([0.01, 0, 0.15], [0, 0, np.pi / 2]))
    cfg = {"process": {"tolerance": {"type": "sphere", "radius": 2e-4},
                       "wrench": {"type": "fixed", "force": [10, 0, -30], "moment": [0, 0, 1.5]}}}
    st = process_statement(robot, Process.from_spec(cfg["process"]), cfg)
    assert st["tolerance"] == {"type": "sphere", "description": st["tolerance"]["description"], "radius_mm": 0.2}
    assert st["wrench"]["mean_force_N"] == [10, 0, -30] and st["wrench"]["mean_moment_Nm"] == [0, 0, 1.5]
    assert st["wrench"]["std_force_N"] == [0, 0, 0] and st["wrench"]["force_magnitude_N"] == pytest.approx(np.hypot(10, 30))
    np.testing.assert_allclose(st["tool"]["xyz_mm"], [10, 0, 150], atol=1e-9)
    np.testing.assert_allclose(st["tool"]["rpy_deg"], [0, 0, 90], atol=1e-9)
    txt = process_text(st)
    assert "sphere tolerance: radius_mm 0.2" in txt and "mean force (10, 0, -30) N" in txt and "std" not in txt
    assert "mean moment (0, 0, 1.5) N m" in txt
    # components of a displacement by hand: radial across z, at depth l with the rotation's lever
    c = deflection_components([3e-6, -4e-6, 7e-6, 1e-4, 2e-4, 0.0], 0.005)
    assert c["radial_entry_um"] == pytest.approx(5.0) and c["axial_um"] == pytest.approx(7.0)
    assert c["radial_depth_um"] == pytest.approx(np.hypot(3 + 0.005 * 200, -4 - 0.005 * 100))
    assert deflection_components(np.zeros(6), None)["radial_depth_um"] is None


def test_hole_physics_without_a_tolerance_and_with_the_naive_configuration(iiwa):
    from stiffopt.config import MetricSpec
    from stiffopt.geometry import pose_from_xyz_rpy
    from stiffopt.optimise import SearchOptions, Stroke, Task
    from stiffopt.optimise.nearest import nearest_configuration
    from stiffopt.process import Process
    from stiffopt.study.physical import hole_physics

    robot = iiwa.with_tool(pose_from_xyz_rpy([0, 0, 0.2]))
    task = Task.drill([0.6, 0.1, 0.15], [0, 0, -1], stroke=Stroke(depth=0.004, step=0.002))
    q = nearest_configuration(robot, task).q
    w = [0, 0, -50.0, 0, 0, 0]
    bare = Process.from_spec({"wrench": {"type": "fixed", "force": w[:3]}})
    opts = SearchOptions(seed=0)
    p = hole_physics(robot, task, q, bare, {}, None, opts)
    assert p["m"] is None and p["radial_depth_um"] is None and p["stroke_points"] == 3
    # the largest deflection along the feed decides; every number is C_x w at that configuration
    dX = robot.deflection(np.array(p["q_deciding_rad"]), w, axes="tcp")
    assert p["radial_entry_um"] == pytest.approx(np.hypot(dX[0], dX[1]) * 1e6, rel=1e-9)
    tol = Process.from_spec({"tolerance": {"type": "cylinder", "radius": 5e-4, "length": 5e-3},
                             "wrench": {"type": "fixed", "force": w[:3]}})
    cfg = {"process": {"tolerance": {"type": "cylinder", "radius": 5e-4, "length": 5e-3}}}
    pt = hole_physics(robot, task, q, tol, cfg, MetricSpec(name="tolerance").build(), opts)
    assert pt["m"] == pytest.approx(np.hypot(pt["radial_entry_um"], pt["radial_depth_um"]) * 1e-6 / 5e-4, rel=1e-6)


def test_view_plays_the_program(study, capsys):
    from stiffopt.cli import main

    out = study[0]
    assert main(["view", str(out / "recommended"), "--port", "0", "--no-browser", "--exit-after-start"]) == 0
    assert "stiffopt path viewer for" in capsys.readouterr().out
    assert main(["view", str(out), "--port", "0", "--no-browser", "--exit-after-start"]) == 0
    assert f"plays with: stiffopt view {out / 'recommended'}" in capsys.readouterr().out
    d = json.loads((out / "recommended" / "path_result.json").read_text())
    assert [b["name"] for b in d["cell_boxes"]] == ["table", "vice"]  # the cell drawn with the motion


def test_cli_prints_the_deflection_and_program_lines(study, capsys):
    from stiffopt.cli import main

    out = study[0]
    assert main(["study-export", str(out)]) == 0
    text = " ".join(capsys.readouterr().out.split())  # rich wraps long lines
    assert "E[m^2] = " in text and "um radial at the entry" in text  # no rich markup eaten
    assert f"program: {out}/recommended/ (3 holes, one continuous motion" in text
