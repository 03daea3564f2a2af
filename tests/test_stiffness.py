"""Stiffness models: the one-owner interface, VJM and ExtendedVJM (link, tool and base compliance,
thesis 7.8, appendix A): beam formulas, hand derivations, appendix A's series rule, fast paths
against the numpy oracle, finite differences of perturbed kinematics, the drawn deflection."""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import stiffopt
from stiffopt import batch, kinematics as kin, screw
from stiffopt.geometry import pose_from_xyz_rpy, rotation_from_rpy
from stiffopt.stiffness import VJM, ElementDeflections, ExtendedVJM, StiffnessModel, deflected_frames
from stiffopt.stiffness.elements import BeamSpec
from stiffopt.stiffness.extended import compliance_numpy, element_deflections_numpy
from stiffopt.testing import check_stiffness_model

from conftest import random_q

E_AL, G_AL = 70e9, 26e9
TUBE = {"type": "circle", "outer_diameter": 0.08, "inner_diameter": 0.06}


def _urdf(tmp_path, name, joints):
    """A URDF of revolute joints about z; ``joints`` = list of (origin xyz) of each joint, the last
    entry the fixed tip."""
    links = ['<link name="base"/>']
    parent = "base"
    body = []
    for k, xyz in enumerate(joints[:-1]):
        body.append(f'<joint name="j{k + 1}" type="revolute"><parent link="{parent}"/><child link="l{k + 1}"/>'
                    f'<origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}"/><axis xyz="0 0 1"/>'
                    '<limit lower="-3" upper="3" effort="100" velocity="1"/></joint>')
        links.append(f'<link name="l{k + 1}"/>')
        parent = f"l{k + 1}"
    t = joints[-1]
    body.append(f'<joint name="j_tip" type="fixed"><parent link="{parent}"/><child link="tip"/>'
                f'<origin xyz="{t[0]} {t[1]} {t[2]}"/></joint>')
    links.append('<link name="tip"/>')
    p = tmp_path / f"{name}.urdf"
    p.write_text(f'<?xml version="1.0"?><robot name="{name}">{"".join(links)}{"".join(body)}</robot>')
    return p


def _beam(section=TUBE, shear=False):
    return {"beam": {"section": section, "E": E_AL, "G": G_AL, "shear": shear}}


@pytest.fixture()
def cantilever(tmp_path):
    """One joint at the origin (rigid), a 0.8 m link along x to the tip."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return stiffopt.Robot.from_urdf(_urdf(tmp_path, "cantilever", [(0, 0, 0), (0.8, 0, 0)]), tip="tip",
                                        joint_compliance=[0.0])


@pytest.fixture()
def planar2r(tmp_path):
    return stiffopt.Robot.from_urdf(_urdf(tmp_path, "planar2r", [(0, 0, 0), (0.6, 0, 0), (0.5, 0, 0)]),
                                    tip="tip", joint_compliance=[2e-5, 5e-5])


@pytest.fixture(scope="module")
def tool_iiwa():
    return stiffopt.load_robot("iiwa14", tool=pose_from_xyz_rpy([0.02, -0.01, 0.2], [0.0, 0.3, 0.1]))


@pytest.fixture(scope="module")
def ext_iiwa(tool_iiwa):
    return tool_iiwa.with_stiffness_model(ExtendedVJM(**ExtendedVJM.example_params()))


# ---------------------------------------------------------------------- beam formulas
def test_cantilever_link_matches_the_beam_formulas(cantilever):
    L, R, r = 0.8, 0.04, 0.03
    A = np.pi * (R**2 - r**2)
    I = np.pi * (0.08**4 - 0.06**4) / 64  # textbook second moment of a tube
    Jt = 2 * I
    for shear in (False, True):
        robot = cantilever.with_stiffness_model(ExtendedVJM(links={"l1": _beam(shear=shear)}))
        C = robot.compliance(np.zeros(1))  # link along base x: beam axes = base axes
        nu = E_AL / (2 * G_AL) - 1
        m = r / R
        k = 6 * (1 + nu) * (1 + m**2) ** 2 / ((7 + 6 * nu) * (1 + m**2) ** 2 + (20 + 12 * nu) * m**2)
        s = L / (k * G_AL * A) if shear else 0.0
        F = 100.0  # N lateral at the tip: delta = F L^3 / (3 E I) (+ F L / (k G A)), slope F L^2 / (2 E I)
        dX = robot.deflection(np.zeros(1), [0, F, 0, 0, 0, 0])
        assert dX[1] == pytest.approx(F * L**3 / (3 * E_AL * I) + F * s, rel=1e-12)
        assert dX[5] == pytest.approx(F * L**2 / (2 * E_AL * I), rel=1e-12)
        dX = robot.deflection(np.zeros(1), [0, 0, F, 0, 0, 0])
        assert dX[2] == pytest.approx(F * L**3 / (3 * E_AL * I) + F * s, rel=1e-12)
        assert dX[4] == pytest.approx(-F * L**2 / (2 * E_AL * I), rel=1e-12)  # tip turns about -y
        assert C[0, 0] == pytest.approx(L / (E_AL * A), rel=1e-12)           # axial
        assert C[3, 3] == pytest.approx(L / (G_AL * Jt), rel=1e-12)          # torsion
        assert C[4, 4] == pytest.approx(L / (E_AL * I), rel=1e-12)           # end moment
        assert C[5, 5] == pytest.approx(L / (E_AL * I), rel=1e-12)
        assert abs(C[0, 1]) < 1e-20 and abs(C[3, 4]) < 1e-20
    # the link turned by the (rigid) joint: the same beam in rotated axes
    q = np.array([0.7])
    Rz = rotation_from_rpy([0, 0, 0.7])
    H = np.kron(np.eye(2), Rz)
    np.testing.assert_allclose(robot.compliance(q), H @ robot.compliance(np.zeros(1)) @ H.T, atol=1e-20)


def test_rectangle_and_tube_sections():
    solid = BeamSpec(section={"type": "rectangle", "width": 0.04, "height": 0.10}, E=E_AL, G=G_AL).properties()
    assert solid.Iy == pytest.approx(0.04 * 0.10**3 / 12) and solid.Iz == pytest.approx(0.10 * 0.04**3 / 12)
    # Roark's table: a/b = 2.5 -> Jt = 0.249 a b^3 (with a the long side)
    assert solid.Jt == pytest.approx(0.249 * 0.10 * 0.04**3, rel=0.01)
    box = BeamSpec(section={"type": "rectangle", "width": 0.1, "height": 0.1, "wall": 0.002}, E=E_AL, G=G_AL).properties()
    # thin square tube, mid-line side a = 0.098: Jt = a^3 t (Bredt), A ~ 4 a t
    assert box.Jt == pytest.approx(0.098**3 * 0.002, rel=1e-12)
    assert box.A == pytest.approx(4 * 0.098 * 0.002, rel=1e-9)
    thin = BeamSpec(section={"type": "circle", "outer_diameter": 0.1, "inner_diameter": 0.098}, E=E_AL, G=G_AL).properties()
    nu = E_AL / (2 * G_AL) - 1
    assert thin.ky == pytest.approx(2 * (1 + nu) / (4 + 3 * nu), rel=2e-3)  # Cowper's thin-walled tube limit
    full = BeamSpec(section={"type": "circle", "outer_diameter": 0.1}, E=E_AL, G=G_AL).properties()
    assert full.ky == pytest.approx(6 * (1 + nu) / (7 + 6 * nu))
    with pytest.raises(ValueError, match="inner_diameter"):
        BeamSpec(section={"type": "circle", "outer_diameter": 0.1, "inner_diameter": 0.1}, E=E_AL, G=G_AL)


# ---------------------------------------------------------------------- planar 2R by hand
def test_planar_2r_with_flexible_links_by_hand(planar2r):
    rect = {"type": "rectangle", "width": 0.05, "height": 0.08, "wall": 0.004}
    robot = planar2r.with_stiffness_model(ExtendedVJM(links={"l1": _beam(TUBE, True), "l2": _beam(rect, True)}))
    props = [BeamSpec(section=TUBE, E=E_AL, G=G_AL).properties(), BeamSpec(section=rect, E=E_AL, G=G_AL).properties()]
    c, l = planar2r.joint_compliance, (0.6, 0.5)
    for q in random_q(robot, 6, seed=5):
        F = np.array([30.0, -70.0])
        a = (q[0], q[0] + q[1])
        e = [np.array([np.cos(x), np.sin(x)]) for x in a]
        nrm = [np.array([-np.sin(x), np.cos(x)]) for x in a]
        p1 = l[0] * e[0]
        tip = p1 + l[1] * e[1]
        cross = lambda u, v: u[0] * v[1] - u[1] * v[0]  # noqa: E731
        d = np.zeros(2)
        th = 0.0
        # joints: dq_k = c_k (r_k x F), the tip turns and moves by dq_k z x r_k (eq. B.6, B.8)
        for k, o in enumerate((np.zeros(2), p1)):
            r = tip - o
            dq = c[k] * cross(r, F)
            d += dq * np.array([-r[1], r[0]])
            th += dq
        # links: a cantilever clamped at its joint, loaded at its distal end by F and the moment of F
        for k, (o, dist) in enumerate(((np.zeros(2), p1), (p1, tip))):
            s = props[k]
            L = l[k]
            N, V = F @ e[k], F @ nrm[k]
            M = cross(tip - dist, F)
            u = N * L / (E_AL * s.A)
            v = V * L**3 / (3 * E_AL * s.Iz) + V * L / (s.ky * G_AL * s.A) + M * L**2 / (2 * E_AL * s.Iz)
            phi = V * L**2 / (2 * E_AL * s.Iz) + M * L / (E_AL * s.Iz)
            rr = tip - dist
            d += u * e[k] + v * nrm[k] + phi * np.array([-rr[1], rr[0]])
            th += phi
        dX = robot.deflection(q, [F[0], F[1], 0, 0, 0, 0])
        np.testing.assert_allclose(dX[[0, 1, 5]], [d[0], d[1], th], rtol=1e-10, atol=1e-16)
        assert np.abs(dX[[2, 3, 4]]).max() < 1e-15  # in-plane load, beams symmetric about the plane


# ---------------------------------------------------------------------- appendix A series rule
def test_link_tool_and_base_in_series_follow_appendix_a(tool_iiwa):
    """C_x = J C_q J^T + sum_e (transform of C_e to the TCP, eq. A.37), each C_e from its stated
    point and frame (the URDF link frame from Pinocchio, the TCP frame, the base frame)."""
    import pinocchio as pin

    rng = np.random.default_rng(1)

    def spd():
        A = rng.normal(size=(6, 6)) * 1e-4
        return (A @ A.T + np.diag([1e-8] * 3 + [1e-7] * 3)).tolist()

    link = {"matrix": spd(), "xyz": [0.01, 0.02, 0.15], "rpy": [0.3, -0.2, 0.5]}
    tool = {"matrix": spd(), "xyz": [0.0, 0.0, -0.05], "rpy": [0.0, 0.1, 0.0]}
    base = {"matrix": spd(), "xyz": [0.1, 0.0, -0.2], "rpy": [0.0, 0.0, 0.4]}
    model = ExtendedVJM(links={"iiwa_link_4": link}, tool=tool, base=base)
    robot = tool_iiwa.with_stiffness_model(model)
    m = tool_iiwa.model
    data = m.createData()
    fid = m.getFrameId("iiwa_link_4")
    for q in random_q(robot, 4, seed=3):
        T_tcp = tool_iiwa.fk(q)
        pin.forwardKinematics(m, data, q)
        pin.updateFramePlacements(m, data)
        T_link = data.oMf[fid].homogeneous
        parts = [tool_iiwa.compliance(q)]  # the joints (VJM)
        for T_frame, spec in ((T_link, link), (T_tcp, tool), (np.eye(4), base)):
            T_e = T_frame @ pose_from_xyz_rpy(spec["xyz"], spec["rpy"])  # the element's point and axes
            T_e_tcp = np.linalg.solve(T_e, T_tcp)
            C_tcp = screw.transform_compliance_by_pose(np.array(spec["matrix"]), T_e_tcp)  # TCP point, TCP axes
            H = np.kron(np.eye(2), T_tcp[:3, :3])
            parts.append(H @ C_tcp @ H.T)  # base axes
        np.testing.assert_allclose(robot.compliance(q), screw.combine_series(*parts), rtol=1e-10, atol=1e-18)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(1e-9, 1e-6), min_size=6, max_size=6), st.lists(st.floats(1e-9, 1e-6), min_size=6, max_size=6),
       st.integers(0, 10_000))
def test_elements_superpose_and_scale(tool_iiwa, dl, dt, seed):
    """Series elements add (C(A + B) = C(A) + C(B) - C(none)); scaling every compliance scales C_x."""
    q = random_q(tool_iiwa, 1, seed=seed)[0]
    a = tool_iiwa.with_stiffness_model(ExtendedVJM(links={"iiwa_link_3": {"diagonal": dl}}))
    b = tool_iiwa.with_stiffness_model(ExtendedVJM(tool={"diagonal": dt}))
    ab = tool_iiwa.with_stiffness_model(ExtendedVJM(links={"iiwa_link_3": {"diagonal": dl}}, tool={"diagonal": dt}))
    np.testing.assert_allclose(ab.compliance(q), a.compliance(q) + b.compliance(q) - tool_iiwa.compliance(q),
                               rtol=1e-10, atol=1e-20)
    big = tool_iiwa.with_joint_compliance(3 * tool_iiwa.joint_compliance).with_stiffness_model(
        ExtendedVJM(links={"iiwa_link_3": {"diagonal": [3 * x for x in dl]}}, tool={"diagonal": [3 * x for x in dt]}))
    np.testing.assert_allclose(big.compliance(q), 3 * ab.compliance(q), rtol=1e-12, atol=1e-20)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(1e-9, 1e-5), min_size=6, max_size=6), st.integers(0, 10_000))
def test_a_rigid_robot_shows_only_its_tool(tool_iiwa, dt, seed):
    rigid = tool_iiwa.with_joint_compliance(np.zeros(7)).with_stiffness_model(ExtendedVJM(tool={"diagonal": dt}))
    q = random_q(rigid, 1, seed=seed)[0]
    np.testing.assert_allclose(rigid.compliance(q, axes="tcp"), np.diag(dt), rtol=1e-12, atol=1e-12 * max(dt))


# ---------------------------------------------------------------------- fast paths = numpy oracle
@pytest.mark.parametrize("extended", [False, True])
def test_fast_paths_equal_the_numpy_oracle(tool_iiwa, ext_iiwa, extended):
    if not kin.use_compiled():
        pytest.skip("numba not available")
    robot = ext_iiwa if extended else tool_iiwa
    model = robot.stiffness_model
    b = model.bind(robot) if extended else ExtendedVJM().bind(robot)  # no elements: the VJM oracle
    qs = random_q(robot, 257, seed=22)  # not a multiple of a block size
    c = robot.joint_compliance
    Cb = compliance_numpy(robot.chain, c, b, qs, False)
    Ct = compliance_numpy(robot.chain, c, b, qs, True)
    if not extended:  # the oracle is independent of ExtendedVJM for VJM: J C_q J^T from numpy J
        _, J = kin.fk_and_jacobian_numpy(robot.chain, qs)
        np.testing.assert_allclose(Cb, (J * c) @ np.swapaxes(J, -1, -2), rtol=0, atol=1e-15 * np.abs(Cb).max())

    def close(a, b):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.abs(b).max())

    close(robot.compliance(qs, check=False), Cb)
    close(robot.compliance(qs, axes="tcp", check=False), Ct)
    F = np.array([1.0, -2.0, 50.0, 0.1, 0.2, -0.3])
    close(robot.deflection(qs, F, check=False), Cb @ F)
    close(robot.deflection(qs, F, axes="tcp", check=False), Ct @ F)
    close(robot.element_deflections(qs, F, check=False).tcp, Cb @ F)
    T = stiffopt.process.cylinder(0.5e-3, 5e-3).matrix
    dX = Ct @ F
    m_ref = np.sqrt(np.einsum("ni,ij,nj->n", dX, T, dX))
    np.testing.assert_allclose(batch.tolerance_metric(robot, qs, T, F), m_ref, rtol=1e-12)
    np.testing.assert_allclose(model.tolerance_metric(robot, qs, T, F), m_ref, rtol=1e-12)
    s1, s2 = np.array([0.0, 0.0, 5.0, 0.0, 0.0, 0.0]), np.array([1.0, -2.0, 0.5, 0.1, 0.0, 0.2])
    for S in (np.diag([4.0, 4.0, 25.0, 0.01, 0.01, 0.01]), np.outer(s1, s1),  # full rank: C_x formed;
              np.outer(s1, s1) + np.outer(s2, s2)):                          # rank 1, 2: factored (C.25)
        e_ref = np.einsum("ij,nji->n", T, Ct @ S @ np.swapaxes(Ct, -1, -2)) + np.einsum("ni,ij,nj->n", dX, T, dX)
        np.testing.assert_allclose(batch.expected_tolerance(robot, qs, T, F, S), e_ref, rtol=1e-12)


def test_numpy_path_without_numba_equals_the_compiled_one(ext_iiwa, monkeypatch):
    qs = random_q(ext_iiwa, 9, seed=4)
    F = np.array([5.0, 0.0, -40.0, 0.0, 0.3, 0.0])
    T = stiffopt.process.cylinder(0.5e-3, 5e-3).matrix
    fast = (ext_iiwa.compliance(qs), batch.tolerance_metric(ext_iiwa, qs, T, F))
    monkeypatch.setenv("STIFFOPT_NO_NUMBA", "1")
    slow = (ext_iiwa.compliance(qs), batch.tolerance_metric(ext_iiwa, qs, T, F))
    np.testing.assert_allclose(slow[0], fast[0], rtol=0, atol=1e-12 * np.abs(fast[0]).max())
    np.testing.assert_allclose(slow[1], fast[1], rtol=1e-12)


def test_every_metric_works_with_the_extended_model(ext_iiwa, tool_iiwa):
    from stiffopt import metrics
    from stiffopt.testing import example_process

    q = random_q(ext_iiwa, 6, seed=12)
    proc = example_process("gaussian")
    for name in metrics.metric_names():
        cls = type(metrics.get_metric(name)) if not _needs_params(metrics, name) else None
        if cls is None:
            continue
        m = cls(**cls.example_params())
        try:
            m.check_compatible(ext_iiwa, proc)
        except stiffopt.IncompatibleError:
            continue
        v = np.asarray(m.evaluate(ext_iiwa, q, proc))
        generic = np.asarray(m.compute(ext_iiwa.compliance(q, axes="tcp"), proc))
        np.testing.assert_allclose(v, generic, rtol=1e-10, err_msg=name)
        assert not np.allclose(v, np.asarray(m.evaluate(tool_iiwa, q, proc)), rtol=1e-6), name


def _needs_params(metrics, name):
    try:
        metrics.get_metric(name)
    except (stiffopt.StiffoptError, TypeError):
        return True
    return False


# ---------------------------------------------------------------------- finite differences
def test_link_deflection_is_the_small_displacement_of_perturbed_kinematics(ext_iiwa):
    """Perturb the chain's fixed placement after each link by eps times that link's deflection
    (the next joint origin moves and turns) and by eps dq at the joints: FK moves by eps dX."""
    F = np.array([20.0, -10.0, -60.0, 1.0, 0.5, -0.5])
    ch = ext_iiwa.chain
    for q in random_q(ext_iiwa, 3, seed=8):
        d = ext_iiwa.element_deflections(q, F)
        Rs, ps = kin.joint_frames(ch, q)
        tip_chain = ch  # the tool is rigid in the chain; its element is added below
        eps = 1e-4
        out = []
        for sgn in (1, -1):
            R_fixed, p_fixed = ch.R_fixed.copy(), ch.p_fixed.copy()
            for k in range(ch.n):
                t = d.links[k]
                if not np.any(t):
                    continue
                Rt = Rs[k].T
                dp, dth = Rt @ t[:3], Rt @ t[3:]   # at the distal point, joint-k axes
                Rd = rotation_from_rpy(np.zeros(3)) + sgn * eps * screw.skew(dth)
                D = p_fixed[k + 1].copy()
                # the distal body moves rigidly: about the distal point by eps dth, then by eps dp
                p_fixed[k + 1] = D + sgn * eps * dp
                R_fixed[k + 1] = Rd @ R_fixed[k + 1]
            pert = kin.Chain(R_fixed, p_fixed, ch.kinds, ch.R_base, ch.R_base @ np.zeros(3) + ch.p_base)
            out.append(kin.fk_numpy(pert, q + sgn * eps * d.dq))
        dp_fd = (out[0][:3, 3] - out[1][:3, 3]) / (2 * eps)
        dR = out[0][:3, :3] @ out[1][:3, :3].T
        dth_fd = 0.5 * np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / (2 * eps)
        T0 = kin.fk_numpy(tip_chain, q)
        # the tool and base elements (rigid motions at the TCP and at the base origin) added by A.23
        extra = d.tool.copy()
        extra[:3] += d.base[:3] - np.cross(T0[:3, 3], d.base[3:])
        extra[3:] += d.base[3:]
        np.testing.assert_allclose(np.r_[dp_fd, dth_fd] + extra, d.tcp, rtol=0, atol=1e-7 * np.abs(d.tcp).max())


def test_the_drawn_deflection_moves_the_tcp_by_the_model_deflection(ext_iiwa):
    F = np.array([20.0, -10.0, -60.0, 1.0, 0.5, -0.5])
    q = random_q(ext_iiwa, 1, seed=9)[0]
    d = ext_iiwa.element_deflections(q, F)
    h = 1e-3
    fp, fm = deflected_frames(ext_iiwa, q, d, h), deflected_frames(ext_iiwa, q, d, -h)
    dp = (fp.p[-1] - fm.p[-1]) / (2 * h)
    np.testing.assert_allclose(dp, d.tcp[:3], rtol=0, atol=1e-6 * np.abs(d.tcp[:3]).max())
    f0 = deflected_frames(ext_iiwa, q, d, 0.0)
    np.testing.assert_allclose(f0.T_base_tcp, ext_iiwa.fk(q), atol=1e-14)


def test_vjm_drawing_is_fk_of_the_deflected_joints(tool_iiwa):
    F = np.array([0, 40, -20, 0, 0, 0.0])
    q = random_q(tool_iiwa, 1, seed=2)[0]
    d = tool_iiwa.element_deflections(q, F)
    f = deflected_frames(tool_iiwa, q, d, 30.0)
    R, p = tool_iiwa.joint_frames(q + 30.0 * tool_iiwa.joint_deflection(q, F), check=False)
    np.testing.assert_allclose(f.p, p, atol=1e-13)
    np.testing.assert_allclose(f.R, R, atol=1e-13)


# ---------------------------------------------------------------------- viewer draws the model's deflection
def test_viewer_draws_the_models_link_deflection(ext_iiwa):
    from stiffopt.viewer._compute import compute_state, geometry_poses

    F = np.array([0.0, 40.0, -20.0, 0.0, 0.0, 0.0])
    q = random_q(ext_iiwa, 1, seed=14)[0]
    st = compute_state(ext_iiwa, q, F, 1e-3)
    np.testing.assert_allclose(st.dX_tcp, ext_iiwa.deflection(q, np.r_[st.F_tcp], axes="tcp"), rtol=1e-12)
    d = ext_iiwa.element_deflections(q, F)
    assert isinstance(st.deflections, ElementDeflections)
    np.testing.assert_allclose(st.deflections.links, d.links, rtol=1e-12, atol=1e-20)
    # the drawn TCP moves by scale x the model's deflection (to first order in the small scale)
    drawn = (st.T_base_tcp_deflected[:3, 3] - st.T_base_tcp[:3, 3]) / st.scale
    np.testing.assert_allclose(drawn, d.tcp[:3], rtol=1e-3)
    # and differs from a joints-only drawing by the link and tool deflections
    vjm_only = (ext_iiwa.fk(q + 1e-3 * d.dq)[:3, 3] - st.T_base_tcp[:3, 3]) / 1e-3
    J = ext_iiwa.jacobian(q)
    not_joints = d.tcp[:3] - (J @ d.dq)[:3]
    assert np.linalg.norm(not_joints) > 1e-3 * np.linalg.norm(d.tcp[:3])
    np.testing.assert_allclose(drawn - vjm_only, not_joints, rtol=1e-2)
    # every geometry of the deflected robot rides on its deflected joint frame
    big = compute_state(ext_iiwa, q, F, 300.0)
    poses = {g.name: g.T_base_geom for g in geometry_poses(ext_iiwa, q, frames=big.frames)}
    nominal = {g.name: g.T_base_geom for g in geometry_poses(ext_iiwa, q)}
    last = "iiwa_link_7_0"
    T_rel_nominal = np.linalg.solve(ext_iiwa.fk_tip(q), nominal[last])
    np.testing.assert_allclose(np.linalg.solve(big.frames.T_tip, poses[last]), T_rel_nominal, atol=1e-12)
    assert np.linalg.norm(poses[last][:3, 3] - nominal[last][:3, 3]) > 1e-3


def test_viewer_scene_shows_the_extended_deflection(ext_iiwa):
    from stiffopt.viewer._compute import geometry_poses
    from stiffopt.viewer._server import start_server
    from stiffopt.viewer.robot_app import RobotViewer

    q = random_q(ext_iiwa, 1, seed=15)[0]
    server, _ = start_server("127.0.0.1", 0, echo=None)
    try:
        v = RobotViewer(server, ext_iiwa, q=q, wrench=[0, 40, -20, 0, 0, 0], scale=50.0)
        st = v.state if v.state is not None else v.update()
        np.testing.assert_allclose(v.nodes["/tcp/deflected"].position, st.frames.p[-1], atol=1e-9)
        for g in geometry_poses(ext_iiwa, q, frames=st.frames):
            np.testing.assert_allclose(v.nodes[f"/robot/deflected/{g.name}"].position, g.T_base_geom[:3, 3], atol=1e-9)
    finally:
        server.stop()


# ---------------------------------------------------------------------- the interface
def test_conformance_of_the_builtin_models(tool_iiwa):
    check_stiffness_model(VJM)
    check_stiffness_model(ExtendedVJM)
    check_stiffness_model(ExtendedVJM(tool={"diagonal": [1e-7] * 6}), robot=tool_iiwa)


def test_conformance_check_catches_a_wrong_fused_path():
    class Sloppy(VJM):
        name = "sloppy"

        def tolerance_metric(self, robot, q, T_tol, wrench):
            return 1.01 * super().tolerance_metric(robot, q, T_tol, wrench)

    with pytest.raises(AssertionError, match="tolerance_metric"):
        check_stiffness_model(Sloppy)

    class Lopsided(StiffnessModel):
        name = "lopsided"

        def compliance(self, robot, q, axes="base"):
            C = VJM().compliance(robot, q, axes)
            C[..., 0, 1] += 1e-6
            return C

    with pytest.raises(AssertionError, match="symmetric"):
        check_stiffness_model(Lopsided)


def test_a_subclass_with_its_own_compliance_is_not_bypassed(tool_iiwa):
    class HalfVJM(VJM):
        name = "half_vjm"

        def compliance(self, robot, q, axes="base"):
            return 0.5 * super().compliance(robot, q, axes)

    check_stiffness_model(HalfVJM)
    half = tool_iiwa.with_stiffness_model(HalfVJM())
    q = random_q(tool_iiwa, 3, seed=2)
    F = np.array([0, 0, -50.0, 0, 0, 0])
    np.testing.assert_allclose(half.deflection(q, F), 0.5 * tool_iiwa.deflection(q, F), rtol=1e-12)
    d = half.element_deflections(q, F)
    assert not d.resolved
    with pytest.raises(stiffopt.IncompatibleError, match="does not resolve"):
        half.joint_deflection(q, F)


def test_duck_typed_models_get_the_whole_interface(tool_iiwa):
    class Duck:
        name = "duck"
        linear = True

        def compliance(self, robot, q, axes="base"):
            return 2 * VJM().compliance(robot, q, axes)

    r = tool_iiwa.with_stiffness_model(Duck())
    assert isinstance(r.stiffness_model, StiffnessModel) and r.stiffness_model.name == "duck"
    q = random_q(tool_iiwa, 2, seed=1)
    T = stiffopt.process.cylinder(0.5e-3, 5e-3).matrix
    F = np.array([0, 0, -50.0, 0, 0, 0])
    np.testing.assert_allclose(batch.tolerance_metric(r, q, T, F), 2 * batch.tolerance_metric(tool_iiwa, q, T, F),
                               rtol=1e-12)
    with pytest.raises(stiffopt.IncompatibleError, match="StiffnessModel"):
        tool_iiwa.with_stiffness_model(object())


def test_yaml_selects_the_model_by_name_and_parameters(tmp_path):
    import yaml

    from stiffopt.config import RobotSpec, load_task_file

    spec = RobotSpec.model_validate({"tool": {"xyz": [0, 0, 0.2]}, "stiffness": {
        "model": "extended_vjm", "tool": {"diagonal": [3e-7, 3e-7, 5e-8, 2e-6, 2e-6, 1e-6]},
        "links": {"iiwa_link_4": _beam()}}})
    robot = spec.build()
    assert isinstance(robot.stiffness_model, ExtendedVJM)
    assert RobotSpec.model_validate({}).model_dump()["stiffness"] == "vjm"
    assert isinstance(RobotSpec.model_validate({"stiffness": "vjm"}).build().stiffness_model, VJM)
    # round trip through the dump
    again = RobotSpec.model_validate(spec.model_dump()).build()
    q = robot.display_q
    np.testing.assert_allclose(again.compliance(q), robot.compliance(q), rtol=1e-15)
    # a task file: errors are one line naming the field
    base = yaml.safe_load(open(__file__.replace("tests/test_stiffness.py", "examples/drill_hole.yaml")))
    for stiffness, pattern in (
            ("vjmm", r"robot\.stiffness: unknown stiffness model 'vjmm'; did you mean 'vjm'"),
            ({"model": "extended_vjm", "tol": {}}, r"tol: unknown key; did you mean 'tool'"),
            ({"model": "extended_vjm", "tool": {"matrix": np.eye(6).tolist(), "diagonal": [1] * 6}}, "exactly one"),
            ({"model": "extended_vjm", "links": {"iiwa_link_2": {"beam": {"section": {"type": "hexagon"}, "E": 1, "G": 1}}}},
             "section"),
            ({"model": "extended_vjm", "links": {"iiwa_link_22": {"diagonal": [1e-7] * 6}}}, "did you mean 'iiwa_link_2'"),
            ({"model": "extended_vjm", "base": {"matrix": (-np.eye(6)).tolist()}}, "positive semi-definite")):
        data = dict(base)
        data["robot"] = dict(base.get("robot", {}), stiffness=stiffness)
        p = tmp_path / "t.yaml"
        p.write_text(yaml.safe_dump(data))
        with pytest.raises(stiffopt.StiffoptError, match=pattern) as info:
            load_task_file(p).build()
        assert "\n" not in str(info.value)


def test_zero_length_beam_link_is_refused(tmp_path):
    robot = stiffopt.Robot.from_urdf(_urdf(tmp_path, "wrist", [(0, 0, 0), (0, 0, 0), (0.3, 0, 0)]), tip="tip",
                                     joint_compliance=[1e-5, 1e-5])
    with pytest.raises(stiffopt.InputError, match="l1: the link has zero length"):
        robot.with_stiffness_model(ExtendedVJM(links={"l1": _beam()}))
    robot.with_stiffness_model(ExtendedVJM(links={"l1": {"diagonal": [1e-8] * 6}}))  # a matrix is fine


def test_models_pickle(ext_iiwa):
    import pickle

    m2 = pickle.loads(pickle.dumps(ext_iiwa.stiffness_model))
    q = ext_iiwa.display_q
    np.testing.assert_allclose(m2.compliance(ext_iiwa, q), ext_iiwa.compliance(q), rtol=1e-15)


def test_the_optimiser_uses_the_extended_model_from_yaml(tmp_path, capsys):
    """`stiffopt optimise` on a task file whose robot has link and tool compliance: the reported
    best metric is the extended model's tolerance metric at the best configuration."""
    import json

    import yaml

    from stiffopt.cli import main
    from stiffopt.config import load_task_file

    example = __file__.replace("tests/test_stiffness.py", "examples/drill_hole.yaml")
    data = yaml.safe_load(open(example))
    data["robot"]["stiffness"] = {"model": "extended_vjm", "tool": {"diagonal": [2e-6, 2e-6, 5e-8, 2e-5, 2e-5, 1e-6]},
                                  "links": {"iiwa_link_4": _beam()}}
    p = tmp_path / "drill_ext.yaml"
    p.write_text(yaml.safe_dump(data))
    assert main(["optimise", str(p), "--json", "--starts", "24"]) == 0
    out = json.loads(capsys.readouterr().out)
    setup = load_task_file(p).build()
    robot = setup.robot
    assert isinstance(robot.stiffness_model, ExtendedVJM)
    q = np.array(out["best"]["q"])
    proc = setup.process
    m_ext = float(stiffopt.metrics.get_metric("tolerance").evaluate(robot, q, proc))
    m_vjm = float(stiffopt.metrics.get_metric("tolerance").evaluate(robot.with_stiffness_model(VJM()), q, proc))
    assert out["best"]["metric"] == pytest.approx(m_ext, rel=1e-9)
    assert m_ext > m_vjm * 1.01  # the tool and link compliance show in the optimised value


_SECTIONS = st.one_of(
    st.builds(lambda D, f: {"type": "circle", "outer_diameter": D, "inner_diameter": f * D},
              st.floats(0.03, 0.2), st.floats(0.0, 0.95)),
    st.builds(lambda b, h, f: {"type": "rectangle", "width": b, "height": h, "wall": f * min(b, h) if f > 0.05 else None},
              st.floats(0.03, 0.2), st.floats(0.03, 0.2), st.floats(0.0, 0.45)))


@settings(max_examples=20, deadline=None)
@given(st.sets(st.integers(1, 7), min_size=1, max_size=7), _SECTIONS, st.booleans(), st.integers(0, 10_000))
def test_random_extended_models_compiled_equal_numpy(tool_iiwa, links, section, shear, seed):
    if not kin.use_compiled():
        pytest.skip("numba not available")
    model = ExtendedVJM(links={f"iiwa_link_{k}": _beam(section, shear) for k in links},
                        tool={"diagonal": [1e-7, 2e-7, 3e-8, 1e-6, 2e-6, 5e-7], "xyz": [0.0, 0.01, -0.02]})
    robot = tool_iiwa.with_stiffness_model(model)
    qs = random_q(robot, 70, seed=seed)
    Ct = compliance_numpy(robot.chain, robot.joint_compliance, model.bind(robot), qs, True)
    np.testing.assert_allclose(robot.compliance(qs, axes="tcp", check=False), Ct, rtol=0, atol=1e-12 * np.abs(Ct).max())
    F = np.array([10.0, -5.0, -50.0, 0.5, 0.0, -0.2])
    T = stiffopt.process.cylinder(0.5e-3, 5e-3).matrix
    dX = Ct @ F
    np.testing.assert_allclose(batch.tolerance_metric(robot, qs, T, F),
                               np.sqrt(np.einsum("ni,ij,nj->n", dX, T, dX)), rtol=1e-12)
    assert np.linalg.eigvalsh(Ct).min() > -1e-12 * np.abs(Ct).max()  # a sum of PSD terms (A.37)


def test_cli_view_takes_a_stiffness_model(tmp_path, capsys):
    import yaml

    from stiffopt.cli import main

    f = tmp_path / "spindle.yaml"
    f.write_text(yaml.safe_dump({"stiffness": {"model": "extended_vjm", "tool": {"diagonal": [1e-7] * 6},
                                               "links": {"iiwa_link_4": _beam()}}}))
    assert main(["view", "--stiffness", str(f), "--port", "0", "--no-browser", "--exit-after-start"]) == 0
    assert "stiffopt viewer for iiwa14" in capsys.readouterr().out
    f.write_text(yaml.safe_dump({"model": "extended_vjm", "tool": {"diagonl": [1e-7] * 6}}))
    assert main(["view", "--stiffness", str(f), "--port", "0", "--no-browser", "--exit-after-start"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: spindle.yaml:") and "did you mean 'diagonal'" in err and len(err.splitlines()) == 1
    assert main(["view", "--stiffness", "vjn", "--port", "0", "--no-browser", "--exit-after-start"]) == 2
    assert "did you mean 'vjm'" in capsys.readouterr().err


@pytest.mark.parametrize("name, links", [("ur5", ["upper_arm_link", "forearm_link"]),
                                         ("panda", ["panda_link2", "panda_link4"])])
def test_third_party_robots_with_link_compliance(name, links):
    """URDFs we did not write (example-robot-data): the conformance check, and the drawn robot's
    geometries ride on the deflected frames (the wrist moves by the link deflection)."""
    from stiffopt.viewer._compute import compute_state, geometry_poses

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            robot = stiffopt.load_robot(name)
        except stiffopt.StiffoptError as exc:  # example-robot-data is a test extra
            pytest.skip(str(exc))
    beam = _beam({"type": "circle", "outer_diameter": 0.09, "inner_diameter": 0.08}, True)
    model = ExtendedVJM(links={k: beam for k in links}, tool={"diagonal": [1e-7] * 6})
    check_stiffness_model(model, robot=robot)
    r = robot.with_stiffness_model(model)
    q = r.display_q
    st = compute_state(r, q, [0, 0, -50, 0, 0, 0], 100.0)
    poses = geometry_poses(r, q, frames=st.frames)
    nominal = geometry_poses(r, q)
    assert len(poses) == len(nominal) > 0
    moved = [np.linalg.norm(a.T_base_geom[:3, 3] - b.T_base_geom[:3, 3]) for a, b in zip(poses, nominal)]
    assert max(moved) > 1e-3
    rigid = compute_state(robot, q, [0, 0, -50, 0, 0, 0], 100.0)  # joints only: less motion at the TCP
    assert np.linalg.norm(st.frames.p[-1] - st.T_base_tcp[:3, 3]) > np.linalg.norm(rigid.frames.p[-1] - rigid.T_base_tcp[:3, 3])
