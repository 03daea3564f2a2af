"""Third-party robot descriptions (example-robot-data, MuJoCo Menagerie, ros-industrial xacro),
with and without their meshes, against Pinocchio's own kinematics (issue 12)."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import stiffopt
from stiffopt.cli import main
from stiffopt.description import MissingMeshWarning
from stiffopt.robots.example_robot_data import ARMS, data_dir

DATA = Path(__file__).parent / "data"
ERD = data_dir()
MJCF_IIWA = DATA / "menagerie_iiwa14" / "iiwa14.xml"
XACRO_UR5 = DATA / "ur_description" / "urdf" / "ur5.xacro"

needs_erd = pytest.mark.skipif(ERD is None, reason="example-robot-data not installed (pip install 'stiffopt[robots]')")

# (registry name or file, from_file keyword arguments): five example-robot-data arms, one with its
# fingers locked, one on a mobile base with the prismatic torso in the chain, one on a humanoid's
# shoulder, one with continuous joints, one whose link shares a joint's name
ERD_CASES = {
    "ur5": dict(tip="tool0"),
    "ur10": dict(tip="tool0"),
    "panda": dict(tip="panda_hand", locked={"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.03}),
    "tiago_arm": dict(base="base_link", locked={"head_1_joint": 0.3}),  # torso lift (prismatic) in the chain
    "talos_left_arm": dict(),
    "kinova": dict(),  # continuous joints 1, 4, 6
    "z1": dict(),  # link and joint 'gripperStator'
}


def _pin_full(path: Path):
    if path.suffix == ".xml":
        return pin.buildModelFromMJCF(str(path))
    return pin.buildModelFromUrdf(str(path))


def _pin_reference(robot, full, q):
    """Pinocchio's own T_base_tip and tip Jacobian (base axes) on the full model, with the
    robot's locked joints at their values."""
    data = full.createData()
    qf = pin.neutral(full)
    values = dict(robot.locked)
    values.update(zip(robot.joint_names, q))
    for name, v in values.items():
        jm = full.joints[full.getJointId(name)]
        if jm.nq == 2:
            qf[jm.idx_q:jm.idx_q + 2] = np.cos(v), np.sin(v)
        else:
            qf[jm.idx_q] = v
    pin.framesForwardKinematics(full, data, qf)
    ft = full.getFrameId(robot.tip, pin.FrameType.BODY)
    fb = full.getFrameId(robot.base, pin.FrameType.BODY)
    J = pin.computeFrameJacobian(full, data, qf, ft, pin.LOCAL_WORLD_ALIGNED)
    cols = [full.joints[full.getJointId(n)].idx_v for n in robot.joint_names]
    R_wb = data.oMf[fb].rotation
    Ad = np.zeros((6, 6))
    Ad[:3, :3] = Ad[3:, 3:] = R_wb.T
    T_base_tip = (data.oMf[fb].inverse() * data.oMf[ft]).homogeneous
    return T_base_tip, Ad @ J[:, cols]


def _check_against_pinocchio(robot, path: Path, seed: int = 0, n: int = 6):
    full = _pin_full(path)
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    Q = lo + (hi - lo) * rng.random((n, robot.n))
    T, J = robot.fk_and_jacobian(Q)
    C = robot.compliance(Q)
    Cq = np.diag(robot.joint_compliance)
    for k in range(n):
        T_ref, J_ref = _pin_reference(robot, full, Q[k])
        np.testing.assert_allclose(T[k], T_ref, atol=1e-10)
        np.testing.assert_allclose(J[k], J_ref, atol=1e-10)
        np.testing.assert_allclose(C[k], J_ref @ Cq @ J_ref.T, atol=1e-10 * np.abs(C[k]).max())


def _compliances(robot_probe):
    return {nm: 1e-4 * (1 + 0.1 * i) for i, nm in enumerate(robot_probe.joint_names)}


@needs_erd
@pytest.mark.parametrize("name", list(ERD_CASES))
def test_example_robot_data_with_meshes_matches_pinocchio(name):
    kw = ERD_CASES[name]
    with warnings.catch_warnings():
        warnings.simplefilter("error", MissingMeshWarning)  # every mesh is found automatically
        probe = stiffopt.load_robot(name, joint_compliance={"assume": 1e-4}, **kw)
    assert probe.unchecked_links == ()
    assert probe.collision_model.ngeoms > 0
    robot = probe.with_joint_compliance(_compliances(probe))
    _check_against_pinocchio(robot, probe.urdf_path)


@needs_erd
@pytest.mark.parametrize("name", list(ERD_CASES))
def test_example_robot_data_without_meshes_same_kinematics(name, tmp_path, monkeypatch):
    """The URDF copied alone: every package:// mesh is missing; warnings, identical kinematics."""
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    kw = dict(ERD_CASES[name])
    arm = ARMS[name]
    kw.setdefault("tip", arm.tip)
    kw.setdefault("base", arm.base)
    alone = tmp_path / "robot.urdf"
    shutil.copy(ERD / arm.urdf, alone)
    with pytest.warns(MissingMeshWarning, match=r"robot\.urdf: mesh 'package://example-robot-data/.*' of link"):
        robot = stiffopt.Robot.from_file(alone, joint_compliance={"assume": 2e-4}, **kw)
    assert robot.unchecked_links  # the links whose collision meshes were not found
    assert robot.compliance_basis == "assumed"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = stiffopt.load_robot(name, joint_compliance={"assume": 2e-4}, geometry=False, **kw)
    q = ref.display_q
    np.testing.assert_allclose(robot.jacobian(q), ref.jacobian(q), atol=1e-12)
    _check_against_pinocchio(robot.with_joint_compliance(_compliances(robot)), alone, seed=1, n=3)
    # the CLI on the file: warnings as one line each, no traceback, the same matrix
    assert main(["compliance", "--robot", str(alone), "--tip", robot.tip, "--base", robot.base,
                 "--joint-compliance", " ".join(["2e-4"] * robot.n), "--json"]) == 0


def _cli_json(capsys, args):
    capsys.readouterr()
    rc = main(args)
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert "Traceback" not in out.err
    return json.loads(out.out), out.err


@needs_erd
@pytest.mark.parametrize("name", ["ur5", "ur10", "panda", "tiago_arm", "z1"])
def test_cli_compliance_on_example_robot_data_files(name, capsys):
    arm = ARMS[name]
    path = ERD / arm.urdf
    args = ["compliance", "--robot", str(path), "--tip", arm.tip, "--json"]
    if arm.base:
        args += ["--base", arm.base]
    out, err = _cli_json(capsys, args)
    assert "no known joint compliances" not in err and "placeholder" in err  # the compliance warning
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = stiffopt.load_robot(path, tip=arm.tip, base=arm.base)
    np.testing.assert_allclose(np.array(out["compliance"]), r.compliance(np.array(out["q"])), rtol=1e-12)
    assert out["joint_names"] == list(r.joint_names)


def test_mjcf_menagerie_iiwa_matches_pinocchio_and_cli(capsys):
    with pytest.warns(MissingMeshWarning, match="visual mesh"):
        probe = stiffopt.Robot.from_file(MJCF_IIWA, tip="link7", joint_compliance={"assume": 1e-4})
    assert probe.n == 7 and probe.base == "base"
    assert probe.unchecked_links == ()  # its collision geometry is spheres: all checked
    assert probe.collision_model.ngeoms == 46
    robot = probe.with_joint_compliance(_compliances(probe))
    _check_against_pinocchio(robot, MJCF_IIWA)
    out, err = _cli_json(capsys, ["compliance", "--robot", str(MJCF_IIWA), "--tip", "link5", "--json"])
    assert len(out["joint_names"]) == 5
    assert "visual mesh" not in err  # the compliance command loads no geometry


def test_mjcf_with_its_mesh_folder(tmp_path):
    """The same model with an assets folder of (small, made-up) OBJ meshes: no warning, visuals loaded."""
    shutil.copy(MJCF_IIWA, tmp_path / "iiwa14.xml")
    (tmp_path / "assets").mkdir()
    cube = "v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 0.05\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"
    import re

    for f in re.findall(r'mesh file="([^"]+)"', MJCF_IIWA.read_text()):
        (tmp_path / "assets" / f).write_text(cube)
    with warnings.catch_warnings():
        warnings.simplefilter("error", MissingMeshWarning)
        r = stiffopt.Robot.from_file(tmp_path / "iiwa14.xml", tip="link7", joint_compliance={"assume": 1e-4})
    assert r.visual_model.ngeoms >= 13  # one per mesh file at least


def test_xacro_ur5_from_ros_industrial(capsys, tmp_path):
    """ros-industrial's ur5.xacro: $(find ur_description) resolved from the folders above, YAML
    parameter files loaded by xacro; meshes absent (warnings), kinematics equal to Pinocchio's on
    the expanded URDF."""
    with pytest.warns(MissingMeshWarning, match="package://ur_description/meshes/ur5/collision"):
        r = stiffopt.Robot.from_file(XACRO_UR5, tip="tool0", joint_compliance=[1e-4, 2e-4, 3e-4, 4e-4, 5e-4, 6e-4])
    assert r.joint_names == ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
                             "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
    from stiffopt.description import expand_xacro, package_search_dirs

    urdf = tmp_path / "ur5.urdf"
    urdf.write_text(expand_xacro(XACRO_UR5, None, package_search_dirs()))
    _check_against_pinocchio(r, urdf)
    # xacro_args reach $(arg ...): an unknown package in a find is a one-line error
    out, err = _cli_json(capsys, ["compliance", "--robot", str(XACRO_UR5), "--tip", "tool0", "--json"])
    assert len(out["joint_names"]) == 6
    bad = tmp_path / "bad.xacro"
    bad.write_text('<robot xmlns:xacro="http://wiki.ros.org/xacro" name="x">'
                   '<xacro:include filename="$(find no_such_pkg)/x.xacro"/></robot>')
    capsys.readouterr()
    assert main(["compliance", "--robot", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "no_such_pkg" in err and err.count("\n") == 1 and "Traceback" not in err


# ---------------------------------------------------------------------- damaged meshes
_URDF = """<robot name="two">
  <link name="base"/>
  <link name="l1"><collision><geometry><mesh filename="{m1}"/></geometry></collision>
                  <visual><geometry><mesh filename="{m1}"/></geometry></visual></link>
  <link name="l2"><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
  <link name="tip"><collision><geometry><mesh filename="{m2}"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <joint name="j3" type="continuous"><parent link="l2"/><child link="tip"/><origin xyz="0.3 0 0"/>
    <axis xyz="0 1 0"/></joint>
</robot>"""


@pytest.mark.parametrize("uri,why", [
    ("meshes/missing.stl", "not found"),
    ("http://example.com/arm.stl", "never downloaded"),
    ("package://no_such_package/meshes/a.stl", "package 'no_such_package' not found"),
    ("/dev/zero", "not a regular file"),
    ("garbage.stl", "unreadable mesh"),
    ("empty.stl", "empty file"),
])
def test_damaged_mesh_is_one_warning_naming_file_and_link(uri, why, tmp_path, capsys):
    (tmp_path / "garbage.stl").write_bytes(b"solid x\n this is not an stl \x01\x02" * 10)
    (tmp_path / "empty.stl").write_bytes(b"")
    (tmp_path / "ok.stl").write_text("solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0.1 0 0\n"
                                     "vertex 0 0.1 0\nendloop\nendfacet\nendsolid t\n")
    p = tmp_path / "two.urdf"
    p.write_text(_URDF.format(m1=uri, m2="ok.stl"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = stiffopt.Robot.from_file(p, tip="tip", joint_compliance=[1e-4] * 3)
    msgs = [str(w.message) for w in caught if issubclass(w.category, MissingMeshWarning)]
    coll = [m for m in msgs if "collision" in m]
    assert len(coll) == 1, msgs
    assert uri in coll[0] and "link l1" in coll[0] and why in coll[0]
    assert r.unchecked_links == ("l1",)
    # l2's box and tip's good mesh are still there
    links = {r.model.frames[g.parentFrame].name for g in r.collision_model.geometryObjects}
    assert links == {"l2", "tip"}
    # continuous joint: no limits, wrapped
    assert r.continuous.tolist() == [False, False, True]
    assert r.wrap_q([0, 0, 7.0])[2] == pytest.approx(7.0 - 2 * np.pi)
    # the CLI: one warning line, exit 0, no traceback
    capsys.readouterr()
    assert main(["plot", "deflection", "--robot", str(p), "--tip", "tip", "--out", str(tmp_path / "d.png")]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err and any(line.startswith("warning: ") and uri in line for line in err.splitlines())


def test_unreadable_descriptions_are_one_line_errors(tmp_path, capsys):
    cases = {
        "broken.urdf": "<robot name='x'><link name='a'>",
        "wrong_root.urdf": "<sdf/>",
        "bad.xml": "<mujoco><worldbody><body name='b'><joint type='nonsense'/></body></worldbody></mujoco>",
    }
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
        capsys.readouterr()
        assert main(["compliance", "--robot", str(tmp_path / name)]) == 2, name
        err = capsys.readouterr().err
        assert err.startswith("error: ") and err.count("\n") == 1 and name in err, err
    # an unknown package folder, tip and base
    two = tmp_path / "two.urdf"
    two.write_text(_URDF.format(m1="a.stl", m2="b.stl"))
    for args, text in [(["--package-dir", str(tmp_path / "nope")], "package folder"),
                       (["--tip", "tpi"], "did you mean 'tip'"),
                       (["--base", "l2", "--tip", "l1"], "not on the path")]:
        capsys.readouterr()
        assert main(["compliance", "--robot", str(two), *args]) == 2
        err = capsys.readouterr().err
        assert text in err and err.count("\n") == 1, err


def test_package_dirs_order_and_folders_above(tmp_path, monkeypatch):
    """package:// resolves from package_dirs, ROS_PACKAGE_PATH, AMENT_PREFIX_PATH and the folders above."""
    from stiffopt.description import package_search_dirs, resolve_mesh

    for root in ("a", "b", "c/share"):
        d = tmp_path / root / "pkg" / "meshes"
        d.mkdir(parents=True)
        (d / "m.stl").write_text(root)
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "b"))
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "c"))
    nowhere = tmp_path / "x"
    nowhere.mkdir()
    got = lambda dirs: resolve_mesh("package://pkg/meshes/m.stl", package_search_dirs(dirs), nowhere)[0]
    assert got([tmp_path / "a"]).read_text() == "a"
    assert got([tmp_path / "a" / "pkg"]).read_text() == "a"  # the package folder itself
    assert got([]).read_text() == "b"
    monkeypatch.delenv("ROS_PACKAGE_PATH")
    assert got([]).read_text() == "c/share"
    monkeypatch.delenv("AMENT_PREFIX_PATH")
    assert got([]) is None
    # a checkout laid out as pkg/urdf/robot.urdf
    urdf_dir = tmp_path / "a" / "pkg" / "urdf"
    urdf_dir.mkdir()
    assert resolve_mesh("package://pkg/meshes/m.stl", [], urdf_dir)[0].read_text() == "a"


def test_yaml_package_dirs_relative_to_config(tmp_path):
    from stiffopt.config import RobotSpec

    (tmp_path / "cfg" / "meshes_here" / "mypkg").mkdir(parents=True)
    mesh = tmp_path / "cfg" / "meshes_here" / "mypkg" / "a.stl"
    mesh.write_text("solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0.1 0 0\n"
                    "vertex 0 0.1 0\nendloop\nendfacet\nendsolid t\n")
    (tmp_path / "robot").mkdir()
    (tmp_path / "robot" / "two.urdf").write_text(_URDF.format(m1="package://mypkg/a.stl", m2="package://mypkg/a.stl"))
    spec = RobotSpec.model_validate({"urdf": "../robot/two.urdf", "tip": "tip", "package_dirs": ["meshes_here"],
                                     "joint_compliance": [1e-4, 1e-4, 1e-4]})
    with warnings.catch_warnings():
        warnings.simplefilter("error", MissingMeshWarning)
        r = spec.build(tmp_path / "cfg")
    assert r.unchecked_links == () and r.collision_model.ngeoms == 3


# ---------------------------------------------------------------------- registry, chains, SRDF
@needs_erd
def test_registry_lists_example_robot_data_arms(capsys):
    out, _ = _cli_json(capsys, ["robots", "--json"])
    names = {r["name"]: r for r in out}
    for n in ("iiwa14", "ur5", "ur10", "panda", "tiago_arm", "z1"):
        assert n in names
    assert names["iiwa14"]["compliance_basis"] == "given"
    assert names["ur10"]["compliance_basis"] == "placeholder"
    assert names["panda"]["tip"] == "panda_link8" and len(names["panda"]["joints"]) == 7


@needs_erd
def test_name_clash_tip_means_the_link():
    """Unitree Z1: a joint and a link are both called gripperStator."""
    full = pin.buildModelFromUrdf(str(ERD / ARMS["z1"].urdf))
    assert sum(f.name == "gripperStator" for f in full.frames) == 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = stiffopt.load_robot("z1", tip="gripperStator", geometry=False)
    assert r.tip == "gripperStator" and r.n == 6


@needs_erd
def test_srdf_pairs_and_adjacent_links():
    from stiffopt.optimise.collision import CollisionChecker

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with_srdf = stiffopt.load_robot("ur5")
        no_srdf = stiffopt.Robot.from_file(with_srdf.urdf_path, tip="tool0", base="base_link")
    assert frozenset(("forearm_link", "wrist_3_link")) in with_srdf.disabled_collision_pairs
    pairs_s = {frozenset(p) for p in CollisionChecker(with_srdf, tool_radius=None).pairs}
    pairs_n = {frozenset(p) for p in CollisionChecker(no_srdf, tool_radius=None).pairs}
    assert not pairs_s & with_srdf.disabled_collision_pairs
    chain_links = ["base_link", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link",
                   "wrist_2_link", "wrist_3_link"]
    for a, b in zip(chain_links, chain_links[1:]):  # adjacent links: never
        assert frozenset((a, b)) not in pairs_s | pairs_n
    assert frozenset(("shoulder_link", "forearm_link")) in pairs_s  # two apart, not disabled by the SRDF
    assert frozenset(("shoulder_link", "forearm_link")) not in pairs_n  # without SRDF: >= 3 apart only
    assert frozenset(("base_link", "forearm_link")) in pairs_n


@needs_erd
def test_arm_on_mobile_base_obstacles_in_base_frame():
    """tiago: base = torso_lift_link (not the root); an obstacle given in the base frame at the TCP
    is in contact, one 1 m away is not."""
    from stiffopt.optimise.collision import CollisionChecker, Obstacle

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = stiffopt.load_robot("tiago_arm", tool=np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.15], [0, 0, 0, 1.0]]))
    assert not np.allclose(r.T_world_base, np.eye(4))
    q = r.display_q
    p_tcp = r.fk(q)[:3, 3]
    near = CollisionChecker(r, [Obstacle.sphere(0.03, p_tcp - 0.05 * r.fk(q)[:3, 2])], self_collision=False,
                            tool_radius=0.02, tip_allowance=0.0)
    far = CollisionChecker(r, [Obstacle.sphere(0.03, p_tcp + [0, 0, 1.0])], self_collision=False, tool_radius=0.02)
    assert near.clearance(q[None])[0] < 0
    assert far.clearance(q[None])[0] > 0.5


def test_locked_and_base_errors(iiwa):
    from stiffopt.errors import JointLimitError, UnknownNameError

    with pytest.raises(UnknownNameError, match="did you mean 'iiwa_joint_7'"):
        stiffopt.load_robot("iiwa14", locked={"iiwa_joint7": 0.1})
    with pytest.raises(JointLimitError, match="locked.iiwa_joint_7"):
        stiffopt.load_robot("iiwa14", tip="iiwa_link_5", locked={"iiwa_joint_7": 9.0})
    # a chain joint locked leaves the chain; compliances of the file follow the joints
    r = stiffopt.load_robot("iiwa14", locked={"iiwa_joint_3": 0.0})
    assert "iiwa_joint_3" not in r.joint_names and r.n == 6
    np.testing.assert_allclose(r.joint_compliance, np.delete(iiwa.joint_compliance, 2))
    q7 = iiwa.display_q.copy()
    q7[2] = 0.0
    np.testing.assert_allclose(r.fk(np.delete(q7, 2)), iiwa.fk(q7), atol=1e-12)
    # sub-chain from link 2: the pose in link 2's frame
    r2 = stiffopt.load_robot("iiwa14", base="iiwa_link_2")
    T_02 = iiwa.model.frames[iiwa.model.getFrameId("iiwa_link_2", pin.FrameType.BODY)]
    assert r2.joint_names == iiwa.joint_names[2:]
    data = iiwa.model.createData()
    pin.framesForwardKinematics(iiwa.model, data, iiwa.q_to_pinocchio(np.r_[0.0, 0.0, q7[2:]]))
    T_w2 = data.oMf[iiwa.model.getFrameId("iiwa_link_2", pin.FrameType.BODY)].homogeneous
    np.testing.assert_allclose(T_w2 @ r2.fk(q7[2:]), iiwa.fk(np.r_[0.0, 0.0, q7[2:]]), atol=1e-12)
    assert T_02 is not None


def test_assumed_compliance_flag():
    r = stiffopt.load_robot("iiwa14", joint_compliance={"assume": 1e-4})
    assert r.compliance_basis == "assumed" and r.compliance_assumed
    np.testing.assert_array_equal(r.joint_compliance, np.full(7, 1e-4))
    with pytest.warns(UserWarning, match="placeholder"):
        p = stiffopt.Robot.from_file(DATA / "planar3r.urdf", tip="tip")
    from stiffopt.errors import ConfigError

    with pytest.raises(ConfigError, match=r"no known joint compliances; give robot\.joint_compliance .*assume: 1\.0e-4"):
        p.require_known_compliance()
