"""Gravity sag, payloads and compensation (issue 24) against Pinocchio, finite differences and an
independently solved elastic-joint equilibrium (scipy root on Pinocchio's g(q) and Jacobian)."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import stiffopt
from stiffopt.cli import main
from stiffopt.errors import ConfigError, InputError
from stiffopt.gravity import (Payload, compensate, gravity_torque_numpy, mount_pose, parse_payload,
                              solve_equilibrium)
from stiffopt.robots.example_robot_data import data_dir

ERD = data_dir()
needs_erd = pytest.mark.skipif(ERD is None, reason="example-robot-data not installed (pip install 'stiffopt[robots]')")

C_UR10 = [1.2e-5, 1.0e-5, 2.0e-5, 4.0e-5, 4.0e-5, 5.0e-5]  # rad/(N m), plausible for a UR10
TOOL = np.array([[1.0, 0, 0, 0.01], [0, 0, -1, 0.02], [0, 1, 0, 0.15], [0, 0, 0, 1]])
PAYLOAD = Payload(mass=2.0, com=(0.01, -0.02, 0.05), inertia=(2e-3, 0, 0, 3e-3, 0, 1e-3))


def _load(name, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return stiffopt.load_robot(name, geometry=False, **kw)


@pytest.fixture(scope="module")
def ur10():
    if ERD is None:
        pytest.skip("example-robot-data not installed")
    return _load("ur10", tool=TOOL, joint_compliance=C_UR10).with_payload(PAYLOAD)


def _pin_with_payload(robot):
    """Pinocchio model of the robot's chain with the payload appended to the last joint as a body,
    gravity set from the robot's (base axes -> the model's root frame)."""
    m = robot.model.copy()
    fid = m.getFrameId(robot.tip, pin.FrameType.BODY)
    T_joint_tcp = m.frames[fid].placement.homogeneous @ robot.T_tip_tcp
    pl = robot.payload
    if pl is not None:
        m.appendBodyToJoint(m.njoints - 1, pin.Inertia(pl.mass, np.asarray(pl.com, float), pl.inertia_matrix()),
                            pin.SE3(T_joint_tcp))
    m.gravity.linear = robot.T_world_base[:3, :3] @ robot.gravity
    return m, m.createData(), fid


def _pin_gravity(robot, Q):
    m, d, _ = _pin_with_payload(robot)
    Q = np.asarray(Q, float).reshape(-1, robot.n)
    return np.array([pin.computeGeneralizedGravity(m, d, robot.q_to_pinocchio(q)) for q in Q])


def _rand_q(robot, N, seed=0):
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    return rng.uniform(lo, hi, (N, robot.n))


# ------------------------------------------------------------------ against Pinocchio
@needs_erd
def test_ur10_payload_gravity_torque_and_sag_equal_pinocchio(ur10):
    Q = _rand_q(ur10, 40)
    ref = _pin_gravity(ur10, Q)
    tau = ur10.gravity_torque(Q)
    scale = np.abs(ref).max()
    assert scale > 50  # N m: a real load, not zeros
    assert np.abs(tau - ref).max() <= 1e-12 * scale
    assert np.abs(gravity_torque_numpy(ur10, Q) - ref).max() <= 1e-12 * scale
    # the sag through J and C_q, TCP point, base axes
    J = ur10.jacobian(Q)
    dX_ref = np.einsum("nij,nj->ni", J, -ur10.joint_compliance * ref)
    dX = ur10.gravity_deflection(Q)
    assert np.abs(dX_ref).max() > 1e-4  # a sag of a few 0.1 mm
    assert np.abs(dX - dX_ref).max() <= 1e-12 * np.abs(dX_ref).max()
    # TCP axes: the same vectors rotated
    R = ur10.fk(Q)[:, :3, :3]
    dXt = ur10.gravity_deflection(Q, axes="tcp")
    assert np.allclose(np.einsum("nij,nj->ni", R, dXt[:, :3]), dX[:, :3], atol=1e-15, rtol=0)
    # joint sag
    assert np.abs(ur10.gravity_joint_deflection(Q) + ur10.joint_compliance * ref).max() <= 1e-12 * np.abs(dX_ref).max()


@needs_erd
def test_batch_shapes_and_single_configuration(ur10):
    Q = _rand_q(ur10, 6, seed=3).reshape(2, 3, ur10.n)
    tau = ur10.gravity_torque(Q)
    assert tau.shape == (2, 3, ur10.n)
    assert ur10.gravity_deflection(Q).shape == (2, 3, 6)
    one = ur10.gravity_torque(Q[1, 2])
    assert one.shape == (ur10.n,)
    np.testing.assert_allclose(one, tau[1, 2], rtol=0, atol=1e-12)
    assert np.allclose(ur10.gravity_deflection(Q[1, 2]), ur10.gravity_deflection(Q)[1, 2], rtol=0, atol=1e-18)
    with pytest.raises(stiffopt.StiffoptError):
        ur10.gravity_torque(np.full(ur10.n, 9.0))  # outside the limits


@needs_erd
def test_prismatic_joint_and_base_off_the_root_equal_pinocchio():
    # tiago's arm from its mobile base: the torso lift (prismatic) in the chain, head locked
    r = _load("tiago_arm", base="base_link", locked={"head_1_joint": 0.3},
              joint_compliance={"assume": 1e-4}).with_payload(Payload(mass=1.0, com=(0.0, 0.0, 0.03)))
    assert (r.chain.kinds == 1).any()
    Q = _rand_q(r, 10, seed=1)
    ref = _pin_gravity(r, Q)
    assert np.abs(r.gravity_torque(Q) - ref).max() <= 1e-12 * np.abs(ref).max()


@needs_erd
@pytest.mark.parametrize("mount", ["ceiling", "wall", {"rpy": [0.3, -0.7, 1.1]}])
def test_mounts_equal_pinocchio_with_gravity_rotated(ur10, mount):
    r = ur10.with_mount(mount)
    T = mount_pose(mount)
    np.testing.assert_allclose(r.gravity, T[:3, :3].T @ [0, 0, -9.80665], atol=1e-14)
    Q = _rand_q(r, 10, seed=2)
    # Pinocchio with gravity along world -z and the base rotated: g in the base frame is R^T g_world
    m, d, _ = _pin_with_payload(ur10)
    m.gravity.linear = T[:3, :3].T @ np.array([0, 0, -9.80665])
    ref = np.array([pin.computeGeneralizedGravity(m, d, q) for q in Q])
    assert np.abs(r.gravity_torque(Q) - ref).max() <= 1e-12 * np.abs(ref).max()


@needs_erd
def test_ceiling_mount_flips_the_sag(ur10):
    Q = _rand_q(ur10, 8, seed=4)
    up = ur10.gravity_deflection(Q)
    down = ur10.with_mount("ceiling").gravity_deflection(Q)
    np.testing.assert_allclose(down, -up, rtol=0, atol=1e-12 * np.abs(up).max())


@needs_erd
def test_payload_equals_a_body_appended_in_the_description(ur10, tmp_path):
    """A payload given to stiffopt = the same body as a fixed link of the URDF (Pinocchio merges it
    into the last joint's inertia when it reads the file)."""
    src = (ERD / "ur_description/urdf/ur10_robot.urdf").read_text()
    R, p = TOOL[:3, :3], TOOL[:3, 3]
    from scipy.spatial.transform import Rotation

    rpy = Rotation.from_matrix(R).as_euler("xyz")  # URDF rpy: extrinsic x-y-z
    I = PAYLOAD.inertia_matrix()
    link = (f'<joint name="payload_joint" type="fixed"><parent link="tool0"/><child link="payload"/>'
            f'<origin xyz="{p[0]} {p[1]} {p[2]}" rpy="{float(rpy[0])!r} {float(rpy[1])!r} {float(rpy[2])!r}"/></joint>'
            f'<link name="payload"><inertial><origin xyz="{" ".join(map(str, PAYLOAD.com))}" rpy="0 0 0"/>'
            f'<mass value="{PAYLOAD.mass}"/><inertia ixx="{I[0, 0]}" ixy="{I[0, 1]}" ixz="{I[0, 2]}" '
            f'iyy="{I[1, 1]}" iyz="{I[1, 2]}" izz="{I[2, 2]}"/></inertial></link></robot>')
    f = tmp_path / "ur10_payload.urdf"
    f.write_text(src.replace("</robot>", link))
    appended = _load(str(f), tip="tool0", base="base_link", tool=TOOL, joint_compliance=C_UR10)
    assert appended.payload is None
    Q = _rand_q(ur10, 20, seed=5)
    a, b = appended.gravity_torque(Q), ur10.gravity_torque(Q)
    assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
    # and without the payload they differ by the payload's J^T weight
    bare = ur10.with_payload(None).gravity_torque(Q)
    assert np.abs(bare - b).max() > 1.0


# ------------------------------------------------------------------ finite differences and perturbation
@needs_erd
def test_gravity_torque_is_the_gradient_of_the_potential_energy(ur10):
    """Sign: g(q) = dV/dq (V = -sum m_i g_vec . c_i), the torque the motors must supply to hold."""
    m, d, _ = _pin_with_payload(ur10)
    q = _rand_q(ur10, 1, seed=6)[0]
    h = 1e-6
    fd = np.empty(ur10.n)
    for k in range(ur10.n):
        e = np.zeros(ur10.n)
        e[k] = h
        fd[k] = (pin.computePotentialEnergy(m, d, q + e) - pin.computePotentialEnergy(m, d, q - e)) / (2 * h)
    np.testing.assert_allclose(ur10.gravity_torque(q), fd, rtol=0, atol=1e-6 * np.abs(fd).max())


@needs_erd
def test_sag_is_the_first_order_of_the_equilibrium(ur10):
    """Perturbation: with gravity scaled by eps, the solved equilibrium's TCP displacement divided by
    eps tends to dX_g = J C_q (-g) linearly in eps (the sag is exact to first order only)."""
    q = np.array([0.3, -1.2, 1.4, -0.9, 1.2, 0.4])
    dX = ur10.gravity_deflection(q)
    T0 = ur10.fk(q)
    errs = []
    for eps in (1e-1, 1e-2):
        r = ur10.with_gravity(eps * ur10.gravity)
        eq = solve_equilibrium(r, q)
        T = r.fk(eq.q)
        errs.append(np.abs((T[:3, 3] - T0[:3, 3]) / eps - dX[:3]).max())
    assert errs[1] < 0.2 * errs[0]  # the first-order error scales with eps
    assert errs[1] < 1e-3 * np.abs(dX[:3]).max()


# ------------------------------------------------------------------ compensation
def _independent_equilibrium(robot, theta, F_base, q0):
    """Solve K (theta - q) = g(q) - J(q)^T F with scipy root on Pinocchio's g and frame Jacobian."""
    from scipy.optimize import root

    m, d, fid = _pin_with_payload(robot)
    K = 1.0 / robot.joint_compliance
    T_tip_tcp = robot.T_tip_tcp

    def tcp(q):
        pin.framesForwardKinematics(m, d, q)
        return d.oMf[fid].homogeneous @ T_tip_tcp

    def res(q):
        g = pin.computeGeneralizedGravity(m, d, q)
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        Jt = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)  # at the tip origin
        T = tcp(q)
        r = T[:3, 3] - d.oMf[fid].translation
        Jv = Jt[:3] + np.cross(Jt[3:].T, r).T
        J = np.vstack([Jv, Jt[3:]])
        return K * (theta - q) - g + J.T @ F_base

    sol = root(res, q0, method="hybr", tol=1e-13)
    assert np.abs(res(sol.x)).max() < 1e-7  # N m: the springs balance the load (K ~ 1e5 N m/rad)
    return sol.x, tcp(sol.x)


@needs_erd
def test_compensation_lands_on_the_nominal_pose_through_the_equilibrium(ur10):
    q = np.array([0.3, -1.2, 1.4, -0.9, 1.2, 0.4])
    F_tcp = np.array([10.0, -20.0, -50.0, 1.0, 2.0, -0.5])  # N, N m at the TCP in TCP axes
    c = compensate(ur10, q, F_tcp)
    T0 = ur10.fk(q)
    R0 = T0[:3, :3]
    Fb = np.concatenate([R0 @ F_tcp[:3], R0 @ F_tcp[3:]])
    assert c.exact and c.gravity and c.process
    # uncompensated: the TCP is off by most of a millimetre
    _, T_unc = _independent_equilibrium(ur10, q, Fb, q)
    assert np.linalg.norm(T_unc[:3, 3] - T0[:3, 3]) > 5e-4
    np.testing.assert_allclose(c.error_uncompensated_exact[:3], T_unc[:3, 3] - T0[:3, 3], rtol=0, atol=1e-12)
    # compensated: on the nominal pose (the independent solver starts away from q)
    q_c, T_c = _independent_equilibrium(ur10, c.q_command, Fb, c.q_command)
    assert np.linalg.norm(T_c[:3, 3] - T0[:3, 3]) < 1e-9  # m (1 um asked)
    from scipy.spatial.transform import Rotation

    assert np.linalg.norm(Rotation.from_matrix(T_c[:3, :3] @ R0.T).as_rotvec()) < 1e-9  # rad
    assert np.abs(q_c - q).max() < 1e-12
    assert c.residual_position < 1e-9 and c.residual_rotation < 1e-9
    # the first-order prediction of the uncompensated error is close, not exact
    d = np.abs(c.error_uncompensated[:3] - c.error_uncompensated_exact[:3]).max()
    assert 1e-9 < d < 0.05 * np.abs(c.error_uncompensated_exact[:3]).max()


@needs_erd
def test_cli_compensate_json_through_the_equilibrium(ur10, capsys):
    q = "0.3 -1.2 1.4 -0.9 1.2 0.4"
    args = ["compensate", "--robot", "ur10", "--q", q, "--gravity", "--payload", "2 0.01 -0.02 0.05",
            "--wrench", "0 0 -50 0 0 0", "--joint-compliance", " ".join(map(str, C_UR10)),
            "--tool-xyz", "0.01 0.02 0.15", "--tool-rpy", "1.5707963267948966 0 0", "--json"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    r = _load("ur10", tool=TOOL, joint_compliance=C_UR10).with_payload(Payload(mass=2.0, com=(0.01, -0.02, 0.05)))
    qd = np.array([float(v) for v in q.split()])
    T0 = r.fk(qd)
    Fb = np.concatenate([T0[:3, :3] @ [0, 0, -50.0], np.zeros(3)])
    _, T = _independent_equilibrium(r, np.array(out["q_command"]), Fb, np.array(out["q_command"]))
    assert np.linalg.norm(T[:3, 3] - T0[:3, 3]) < 1e-9  # m (1 um asked)
    from scipy.spatial.transform import Rotation

    assert np.linalg.norm(Rotation.from_matrix(T[:3, :3] @ T0[:3, :3].T).as_rotvec()) < 1e-9  # rad (1 urad asked)
    assert out["error_axes"] == "base" and out["q_unit"] == "rad"
    assert np.linalg.norm(out["error_uncompensated"][:3]) > 1e-4
    assert out["residual_position"] < 1e-9


@needs_erd
def test_cli_compliance_gravity_json(ur10, capsys):
    q = "0.3 -1.2 1.4 -0.9 1.2 0.4"
    assert main(["compliance", "--robot", "ur10", "--q", q, "--gravity", "--payload", "2 0 0 0.05",
                 "--wrench", "0 0 -50 0 0 0", "--joint-compliance", " ".join(map(str, C_UR10)), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    r = _load("ur10", joint_compliance=C_UR10).with_payload(Payload(mass=2.0, com=(0, 0, 0.05)))
    qd = np.array([float(v) for v in q.split()])
    ref = _pin_gravity(r, qd)[0]
    assert np.abs(np.array(out["gravity_torque"]) - ref).max() <= 1e-12 * np.abs(ref).max()
    dX = r.jacobian(qd) @ (-r.joint_compliance * ref)
    assert np.abs(np.array(out["deflection_gravity"]) - dX).max() <= 1e-12 * np.abs(dX).max()
    assert np.allclose(np.array(out["deflection_total"]), dX + np.array(out["deflection"]), atol=1e-15)
    assert out["deflection_gravity_axes"] == "base"


# ------------------------------------------------------------------ refusals and inputs
NO_INERTIA = """<robot name="bare">
  <link name="base"/><link name="l1"/><link name="l2"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
</robot>"""


def test_robot_without_inertials_is_refused_in_one_line(tmp_path, capsys):
    f = tmp_path / "bare.urdf"
    f.write_text(NO_INERTIA)
    r = _load(str(f), joint_compliance=[1e-4, 1e-4])
    assert not r.has_inertials
    for call in (lambda: r.gravity_torque([0.1, 0.2]), lambda: r.gravity_deflection([0.1, 0.2]),
                 lambda: compensate(r, [0.1, 0.2])):
        with pytest.raises(ConfigError) as e:
            call()
        assert "no link inertials" in str(e.value) and "\n" not in str(e.value)
    # a payload alone does not make the links' sag known
    with pytest.raises(ConfigError):
        r.with_payload({"mass": 1.0}).gravity_torque([0.1, 0.2])
    assert main(["compliance", "--robot", str(f), "--q", "0.1 0.2", "--gravity"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: --gravity:") and "no link inertials" in err[-1]
    # without gravity the process compensation still works
    c = compensate(r, [0.1, 0.2], [0, 0, -10, 0, 0, 0], gravity=False)
    assert c.process and not c.gravity


def test_iiwa14_has_cited_inertials(iiwa):
    mass = stiffopt.gravity.link_inertials(iiwa)[0]
    np.testing.assert_allclose(mass, [5.76, 6.35, 3.5, 3.5, 3.5, 1.8, 1.2])
    readme = (Path(stiffopt.__file__).parent / "robots/kuka_iiwa_14/README.md").read_text()
    assert "iiwa14_no_collision.urdf" in readme and "inertials" in readme
    # straight up (q = 0) gravity loads the joints only through the centres of mass' small
    # off-axis offsets (< 0.1 mm lever arm); tilted, joint 2 holds the arm
    assert np.abs(iiwa.gravity_torque(np.zeros(7))).max() < 0.05
    q = np.zeros(7)
    q[1] = 0.5
    assert abs(iiwa.gravity_torque(q)[1]) > 10
    # Pinocchio on the file itself (no stiffopt chain)
    full = pin.buildModelFromUrdf(str(Path(stiffopt.__file__).parent / "robots/kuka_iiwa_14/iiwa14.urdf"))
    full.gravity.linear = np.array([0, 0, -9.80665])  # standard gravity (Pinocchio's default is 9.81)
    Q = _rand_q(iiwa, 10, seed=11)
    ref = np.array([pin.computeGeneralizedGravity(full, full.createData(), qq) for qq in Q])
    assert np.abs(iiwa.gravity_torque(Q) - ref).max() <= 1e-12 * np.abs(ref).max()


def test_payload_and_mount_inputs():
    assert parse_payload("2 0 0 0.1") == Payload(mass=2.0, com=(0.0, 0.0, 0.1))
    assert parse_payload("1.5").com == (0.0, 0.0, 0.0)
    for bad in ("-1 0 0 0", "2 0 0", "a b c d", "nan 0 0 0"):
        with pytest.raises(InputError):
            parse_payload(bad)
    with pytest.raises(ConfigError, match="mount"):
        mount_pose("roof")
    with pytest.raises(ConfigError):
        stiffopt.load_robot("iiwa14", geometry=False).with_payload({"mass": 1, "colour": "red"})
    np.testing.assert_allclose(mount_pose("ceiling")[:3, 2], [0, 0, -1], atol=1e-15)
    np.testing.assert_allclose(mount_pose("wall")[:3, 2], [1, 0, 0], atol=1e-15)


def test_config_payload_and_mount(tmp_path):
    from stiffopt.config import RobotSpec

    spec = RobotSpec.model_validate({"name": "iiwa14", "payload": {"mass": 3.0, "com": [0, 0, 0.1]},
                                     "mount": "ceiling"})
    r = spec.build(geometry=False)
    assert r.payload.mass == 3.0
    np.testing.assert_allclose(r.gravity, [0, 0, 9.80665], atol=1e-12)
    with pytest.raises(Exception, match="payload"):
        RobotSpec.model_validate({"payload": {"mass": -1}})


def test_generic_model_path_equals_the_vjm_kernel(iiwa):
    """A model that only supplies compliance() gets the generic gravity_deflection (the links'
    weight through the joints + the payload's wrench through the model): equal to the VJM kernel."""
    from stiffopt.stiffness import StiffnessModel
    from stiffopt.stiffness.vjm import VJM

    class Plain(StiffnessModel):
        name = "plain"

        def compliance(self, robot, q, axes="base"):
            return VJM().compliance(robot, q, axes=axes)

    r = iiwa.with_payload({"mass": 4.0, "com": [0.02, 0.0, 0.08]})
    Q = _rand_q(r, 7, seed=9)
    a = r.gravity_deflection(Q)
    b = r.with_stiffness_model(Plain()).gravity_deflection(Q)
    assert np.abs(a - b).max() <= 1e-12 * np.abs(a).max()
    np.testing.assert_allclose(r.gravity_deflection(Q, axes="tcp"),
                               r.with_stiffness_model(Plain()).gravity_deflection(Q, axes="tcp"), rtol=0,
                               atol=1e-12 * np.abs(a).max())


# ------------------------------------------------------------------ configs, exports, report, viewer
def test_batched_compensation_equals_single_and_extended_model_first_order(iiwa):
    r = iiwa.with_payload({"mass": 2.0, "com": [0, 0, 0.05]})
    Q = _rand_q(r, 4, seed=12) * 0.8
    F = np.array([0, 0, -40.0, 0, 0, 0])
    cb = compensate(r, Q, F)
    for i in range(4):
        c1 = compensate(r, Q[i], F)
        np.testing.assert_allclose(cb.q_command[i], c1.q_command, rtol=0, atol=1e-15)
        assert c1.residual_position < 1e-12
    # a model with a compliant tool: the joint part exact, the tool's part removed to first order
    from stiffopt.stiffness import get_model

    ext = r.with_stiffness_model(get_model("extended_vjm", tool={"diagonal": [2e-7, 2e-7, 1e-7, 2e-6, 2e-6, 1e-6]}))
    c = compensate(ext, Q[0], F)
    assert not c.exact
    rest = c.error_uncompensated - compensate(r, Q[0], F).error_uncompensated
    assert np.linalg.norm(rest[:3]) > 1e-6  # the tool's own deflection under payload + wrench
    assert c.residual_position < 1e-3 * np.linalg.norm(c.error_uncompensated[:3])


def test_optimise_with_compensate_section(capsys, tmp_path):
    import yaml

    cfg = {"robot": {"name": "iiwa14", "tool": {"xyz": [0, 0, 0.2]}, "payload": {"mass": 2.5, "com": [0, 0, -0.08]}},
           "process": {"tolerance": {"type": "cylinder", "radius": 5e-4, "length": 5e-3},
                       "wrench": {"type": "fixed", "force": [0, 0, -50]}},
           "metric": "tolerance", "task": {"xyz": [0.55, 0.1, 0.25], "axis": [0, 0, -1]},
           "search": {"starts": 8, "seed": 0}, "compensate": {"gravity": True, "process": True}}
    f = tmp_path / "hole.yaml"
    f.write_text(yaml.safe_dump(cfg))
    assert main(["optimise", str(f), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    r = stiffopt.load_robot("iiwa14", geometry=False, tool=np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.2],
                                                                      [0, 0, 0, 1.0]])).with_payload(
        {"mass": 2.5, "com": [0, 0, -0.08]})
    q = np.array(out["best"]["q"])
    T0 = r.fk(q)
    Fb = np.concatenate([T0[:3, :3] @ [0, 0, -50.0], np.zeros(3)])
    eq = solve_equilibrium(r, np.array(out["best"]["q_command"]), Fb)
    assert np.linalg.norm(r.fk(eq.q)[:3, 3] - T0[:3, 3]) < 1e-9
    assert out["compensation"]["max_error_uncompensated_position"] > 1e-4
    assert all("q_command" in s for s in out["solutions"])
    # a process section without a wrench cannot be compensated: one line, exit 2
    cfg["process"] = {"tolerance": {"type": "cylinder", "radius": 5e-4, "length": 5e-3}}
    cfg["metric"] = "translational_isometry"
    f.write_text(yaml.safe_dump(cfg))
    assert main(["optimise", str(f)]) == 2
    assert "compensate.process" in capsys.readouterr().err


def test_path_export_writes_commanded_joints(tmp_path):
    """Every point of joint_trajectory.yaml, put through the elastic-joint equilibrium (gravity
    everywhere, the feed wrench during the feed), lands the TCP on the planned x, y, z."""
    import csv

    from stiffopt.path import path_file_from_dict, plan_path, toolpath_from_setup
    from stiffopt.path.export import read_joint_trajectory, write_path_outputs

    d = {"robot": {"name": "iiwa14", "tool": {"xyz": [0, 0, 0.2]}, "payload": {"mass": 1.5, "com": [0, 0, -0.05]}},
         "process": {"tolerance": {"type": "cylinder", "radius": 5e-4, "length": 5e-3},
                     "wrench": {"type": "fixed", "force": [0, 0, -50]}},
         "metric": "tolerance", "search": {"starts": 8, "seed": 0},
         "path": {"kind": "drilling", "max_joint_step": 0.3, "samples": 4, "refine_iters": 2,
                  "stroke": {"depth": 4e-3, "step": 2e-3}, "retract": 0.01,
                  "waypoints": [{"xyz": [0.50 + 0.03 * k, 0.10, 0.25], "axis": [0, 0, -1]} for k in range(2)]},
         "compensate": {"gravity": True, "process": True}}
    pf = path_file_from_dict(d)
    setup = pf.build()
    tp = toolpath_from_setup(setup)
    res = plan_path(tp, samples=4, refine_iters=2)
    write_path_outputs(tmp_path, tp, res, figures=False, compensation=pf.spec.compensate)
    rows = list(csv.DictReader((tmp_path / "trajectory.csv").read_text().splitlines()))
    names, Qc, _ = read_joint_trajectory(tmp_path / "joint_trajectory.yaml")
    assert "COMPENSATED" in (tmp_path / "joint_trajectory.yaml").read_text().splitlines()[1]
    r = setup.robot
    for row, qc in zip(rows, Qc):
        assert row["compensated"] == "gravity+process"
        np.testing.assert_array_equal(qc, [float(row[f"{j}_command"]) for j in names])
        qn = np.array([float(row[j]) for j in names])
        assert np.abs(qc - qn).max() > 1e-5  # a real correction
        T0 = r.fk(qn, check=False)
        F = np.concatenate([T0[:3, :3] @ [0, 0, -50.0], np.zeros(3)]) if row["phase"] == "feed" else None
        eq = solve_equilibrium(r, qc, F)
        assert np.linalg.norm(r.fk(eq.q, check=False)[:3, 3] - [float(row[k]) for k in "xyz"]) < 1e-9
    rep = json.loads((tmp_path / "path_result.json").read_text())
    assert rep["compensation"]["max_residual_position"] < 1e-9


def test_study_report_states_the_sag_at_the_recommended_placement(tmp_path):
    from stiffopt.study import load_results, run_study, study_from_dict, write_report
    from stiffopt.study.evaluate import synthetic_evaluator
    from stiffopt.study.report import gravity_at_recommendation, recommendation

    cfg = {"name": "sag", "seed": 1, "robot": {"name": "iiwa14", "payload": {"mass": 2.0, "com": [0, 0, 0.1]}},
           "process": {"tolerance": {"type": "cylinder", "radius": 5e-4, "length": 5e-3},
                       "wrench": {"type": "fixed", "force": [0, 0, -50]}},
           "metrics": ["tolerance"], "compensate": {"gravity": True},
           "targets": [{"type": "workpiece", "holes": {"count": 2, "spacing": 0.01},
                        "positions": {"x": [0.4, 0.6], "y": [0.0]},
                        "orientations": [{"name": "horizontal", "xyz": [0, 0, 0.1]}]}]}
    run_study(study_from_dict(cfg), tmp_path, workers=1, evaluator=synthetic_evaluator, progress=False)
    res = load_results(tmp_path)
    index = write_report(res)
    rec = json.loads((index.parent / "recommended.json").read_text())
    g = rec["gravity"]
    r = stiffopt.load_robot("iiwa14", geometry=False).with_payload({"mass": 2.0, "com": [0, 0, 0.1]})
    Q = np.array([t["q_best"] for t in rec["targets"]])
    dX = r.gravity_deflection(Q, check=False)
    np.testing.assert_allclose([t["sag"] for t in g["targets"]], dX, rtol=0, atol=1e-15)
    assert g["max_sag_um"] == pytest.approx(np.linalg.norm(dX[:, :3], axis=1).max() * 1e6)
    assert all("q_command" in t for t in g["targets"])
    txt = (index.parent / "recommended.txt").read_text()
    assert f"up to {g['max_sag_um']:.0f} um" in txt and "gravity sag" in index.read_text()
    assert gravity_at_recommendation(res, recommendation(res))["computed"]


def test_viewer_draws_sag_and_command(iiwa):
    from stiffopt.viewer._compute import compute_state
    from stiffopt.viewer._server import start_server
    from stiffopt.viewer.robot_app import RobotViewer

    r = iiwa.with_payload({"mass": 2.0})
    q = r.display_q
    st = compute_state(r, q, [0, 0, -50, 0, 0, 0], 10.0, gravity=True)
    g = st.gravity
    np.testing.assert_allclose(g.dX, r.gravity_deflection(q), rtol=0, atol=1e-15)
    np.testing.assert_allclose(g.q_sag, q + 10.0 * r.gravity_joint_deflection(q), rtol=0, atol=1e-15)
    np.testing.assert_allclose(g.q_command, compensate(r, q, [0, 0, -50, 0, 0, 0], wrench_axes="base").q_command,
                               rtol=0, atol=1e-15)
    server, _ = start_server("127.0.0.1", 0, echo=None)
    try:
        v = RobotViewer(server, r, q=q, scale=10.0, gravity=True)
        assert "/tcp/sag" in v.nodes and any(n.startswith("/robot/sag/") for n in v.nodes)
        assert any(n.startswith("/robot/command/") for n in v.nodes)
        np.testing.assert_allclose(v.nodes["/tcp/sag"].position, r.fk(v.state.gravity.q_sag)[:3, 3])
        assert "gravity sag" in v.readout.content and "um" in v.readout.content
    finally:
        server.stop()


# ------------------------------------------------------------------ description formats and the load check
DATA = Path(__file__).parent / "data"


@pytest.mark.parametrize("path, kw", [
    (DATA / "menagerie_iiwa14" / "iiwa14.xml", {}),  # MJCF <inertial>
    (DATA / "ur_description" / "urdf" / "ur5.xacro", {"tip": "tool0"}),  # xacro-generated URDF
])
def test_inertials_from_mjcf_and_xacro_equal_pinocchio(path, kw):
    r = _load(str(path), joint_compliance={"assume": 1e-4}, **kw)
    assert r.has_inertials
    m = r.model.copy()
    m.gravity.linear = r.T_world_base[:3, :3] @ r.gravity
    d = m.createData()
    Q = _rand_q(r, 8, seed=13)
    ref = np.array([pin.computeGeneralizedGravity(m, d, r.q_to_pinocchio(q)) for q in Q])
    assert np.abs(ref).max() > 1.0
    assert np.abs(r.gravity_torque(Q) - ref).max() <= 1e-12 * np.abs(ref).max()
    if path.suffix == ".xml":  # the MJCF file read by Pinocchio itself, no stiffopt chain
        full = pin.buildModelFromMJCF(str(path))
        full.gravity.linear = np.array([0, 0, -9.80665])
        assert full.nq == r.n
        ref2 = np.array([pin.computeGeneralizedGravity(full, full.createData(), q) for q in Q])
        assert np.abs(r.gravity_torque(Q) - ref2).max() <= 1e-12 * np.abs(ref2).max()


@needs_erd
def test_joint_load_check_includes_gravity(ur10, capsys):
    from stiffopt.small_angle import joint_load_table

    q = np.array([0.3, -1.2, 1.4, -0.9, 1.2, 0.4])
    F = np.array([0, 0, -50.0, 0, 0, 0])
    rows = joint_load_table(ur10, q, F)
    T = ur10.fk(q)
    Fb = np.concatenate([T[:3, :3] @ F[:3], np.zeros(3)])
    load = np.abs(_pin_gravity(ur10, q)[0] - ur10.jacobian(q).T @ Fb)
    np.testing.assert_allclose([r.load for r in rows], load, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose([r.ratio for r in rows], load / ur10.effort_limit, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose([r.deflection for r in rows], ur10.joint_compliance * load, rtol=1e-12, atol=1e-18)
    assert max(r.ratio for r in rows) > 0.1  # the shoulder carries a real share of its limit
    c = compensate(ur10, q, F)
    np.testing.assert_allclose(c.load_ratio, load / ur10.effort_limit, rtol=1e-12, atol=1e-15)
    assert main(["small-angle", "iiwa14", "--q", "0 0.8 0 -1 0 0.5 0", "--gravity", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out[1]["load"] > 10 and out[1]["max_torque"] == 320


def test_compensate_section_refused_without_inertials(tmp_path):
    from stiffopt.config import task_file_from_dict

    f = tmp_path / "bare.urdf"
    f.write_text(NO_INERTIA)
    cfg = {"robot": {"urdf": str(f), "joint_compliance": [1e-4, 1e-4]},
           "process": {"wrench": {"type": "fixed", "force": [0, 0, -10]}},
           "metric": "translational_isometry", "task": {"xyz": [0.0, 0.0, 0.3], "axis": [0, 0, 1]},
           "compensate": {"gravity": True}}
    with pytest.raises(ConfigError) as e:
        task_file_from_dict(cfg, name="bare.yaml").build(geometry=False)
    msg = str(e.value)
    assert msg.startswith("bare.yaml: compensate: compensate.gravity:") and "no link inertials" in msg
    assert "\n" not in msg
    with pytest.raises(ConfigError, match="unknown key|extra"):
        task_file_from_dict({**cfg, "compensate": {"gravity": True, "tool": True}}).build(geometry=False)


@needs_erd
def test_equilibrium_refuses_an_arm_that_buckles(ur10):
    """Joints far softer than gravity's destabilising stiffness: no equilibrium near q, a one-line error."""
    from stiffopt.errors import IncompatibleError

    soft = ur10.with_joint_compliance([0.5] * ur10.n)
    with pytest.raises(IncompatibleError, match="did not converge"):
        solve_equilibrium(soft, np.array([0.3, -1.2, 1.4, -0.9, 1.2, 0.4]), max_iter=50)
