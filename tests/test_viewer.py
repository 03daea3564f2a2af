"""Viewer logic without a browser: deflected configuration (eq. B.6), metric (eq. 3.11), geometry
poses, scene node names, port handling and the CLI's bad-input messages."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from stiffopt.cli import main
from stiffopt.viewer._compute import (
    compute_state,
    cylinder_tolerance_matrix,
    ellipsoid_from_quadratic_form,
    geometry_poses,
    wrench_in_base,
)

Q = np.deg2rad([10, 40, -20, -80, 15, 60, 5])
F = np.array([5.0, -10.0, -50.0, 0.5, -1.0, 0.2])


def c17(eps, l):
    T = np.zeros((6, 6))
    T[0, 0] = T[1, 1] = 2 / eps**2
    T[0, 4] = T[4, 0] = l / eps**2
    T[1, 3] = T[3, 1] = -l / eps**2
    T[3, 3] = T[4, 4] = l**2 / eps**2
    return T


def test_tolerance_matrix_is_c17():
    np.testing.assert_allclose(cylinder_tolerance_matrix(0.5e-3, 5e-3), c17(0.5e-3, 5e-3))


def test_state_deflected_configuration_and_metric(iiwa):
    from stiffopt import metrics

    T = c17(0.5e-3, 5e-3)
    st = compute_state(iiwa, Q, F, 25.0, T, "base")
    J = iiwa.jacobian(Q)
    np.testing.assert_allclose(st.q_deflected, Q + 25.0 * np.diag(iiwa.joint_compliance) @ J.T @ F,
                               rtol=1e-12)
    np.testing.assert_allclose(st.T_base_tcp_deflected, iiwa.fk(st.q_deflected, check=False))
    # metric: hand formula in TCP axes and the metrics module agree
    R = iiwa.fk(Q)[:3, :3]
    F_tcp = np.r_[R.T @ F[:3], R.T @ F[3:]]
    dX = iiwa.compliance(Q, axes="tcp") @ F_tcp
    assert st.metric == pytest.approx(np.sqrt(dX @ T @ dX), rel=1e-10)
    assert st.metric == pytest.approx(float(metrics.tolerance(iiwa.compliance(Q, axes="tcp"), T, F_tcp)))
    np.testing.assert_allclose(st.dX_tcp, dX, rtol=1e-10)


def test_wrench_axes_tcp_equals_base(iiwa):
    R = iiwa.fk(Q)[:3, :3]
    F_tcp = np.r_[R.T @ F[:3], R.T @ F[3:]]
    a = compute_state(iiwa, Q, F, 10.0, c17(1e-3, 5e-3), "base")
    b = compute_state(iiwa, Q, F_tcp, 10.0, c17(1e-3, 5e-3), "tcp")
    np.testing.assert_allclose(a.q_deflected, b.q_deflected, rtol=1e-12)
    assert a.metric == pytest.approx(b.metric)
    np.testing.assert_allclose(wrench_in_base(F_tcp, R, "tcp"), F)


def test_ellipsoids(iiwa):
    st = compute_state(iiwa, Q, F, 10.0, c17(0.5e-3, 5e-3))
    # compliance ellipsoid: |F_force| * eig(C_tt) * scale, axes rotated to base
    w = np.linalg.eigvalsh(iiwa.compliance(Q, axes="tcp")[:3, :3])
    np.testing.assert_allclose(np.sort(st.compliance_radii), np.sort(10 * np.linalg.norm(F[:3]) * w))
    Rb = st.compliance_R
    Cb = iiwa.compliance(Q, axes="base")[:3, :3]
    np.testing.assert_allclose(Rb.T @ Cb @ Rb, np.diag(w), atol=1e-12)
    # tolerance: lateral semi-axes eps / sqrt(2) (C.17, rotations zero), exaggerated
    r = np.sort(st.tolerance_radii)
    np.testing.assert_allclose(r[:2], 10 * 0.5e-3 / np.sqrt(2))
    radii, R = ellipsoid_from_quadratic_form(np.diag([4.0, 1.0, 0.0]), free_extent=7.0)
    np.testing.assert_allclose(np.sort(radii), [0.5, 1.0, 7.0])
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_geometry_poses_hand_values(iiwa):
    # at q = 0 the iiwa14 stands straight up: cylinder centres from the URDF numbers
    poses = {g.name: g for g in geometry_poses(iiwa, np.zeros(7))}
    assert poses["iiwa_link_0_0"].kind == "cylinder"
    assert poses["iiwa_link_0_0"].size == pytest.approx((0.11, 0.1575))
    np.testing.assert_allclose(poses["iiwa_link_0_0"].T_base_geom[:3, 3], [0, 0, 0.07875], atol=1e-12)
    np.testing.assert_allclose(poses["iiwa_link_1_0"].T_base_geom[:3, 3], [0, 0, 0.1575 + 0.10125],
                               atol=1e-12)
    # at any q, the cylinder of link k spans from joint k's origin to joint k+1's (the flange
    # for link 7): its centre is the midpoint of the kinematics' joint origins
    _, p = iiwa.joint_frames(Q)
    poses = {g.name: g for g in geometry_poses(iiwa, Q)}
    for k in range(1, 8):
        g = poses[f"iiwa_link_{k}_0"]
        np.testing.assert_allclose(g.T_base_geom[:3, 3], 0.5 * (p[k - 1] + p[k]), atol=1e-9)
        axis = (p[k] - p[k - 1]) / np.linalg.norm(p[k] - p[k - 1])
        assert abs(g.T_base_geom[:3, 2] @ axis) == pytest.approx(1.0)
        assert np.linalg.norm(p[k] - p[k - 1]) == pytest.approx(g.size[1])


@pytest.fixture()
def viewer(iiwa):
    from stiffopt.viewer._server import start_server
    from stiffopt.viewer.robot_app import RobotViewer

    server, _ = start_server("127.0.0.1", 0, echo=None)
    try:
        yield RobotViewer(server, iiwa, q=Q, wrench=F, scale=20.0)
    finally:
        server.stop()


def test_viewer_scene_nodes(viewer):
    names = viewer.node_names()
    expected = {"/grid", "/tcp/nominal", "/tcp/deflected", "/tcp/force", "/tcp/moment",
                "/tcp/compliance_ellipsoid", "/tcp/tolerance_ellipsoid"}
    expected |= {f"/robot/{w}/iiwa_link_{k}_0" for w in ("nominal", "deflected") for k in range(8)}
    assert expected <= set(names)
    assert set(names) <= set(viewer.server.scene._handle_from_node_name)


def test_viewer_updates_live(viewer, iiwa):
    n0 = viewer.updates
    st = viewer.set_wrench([0, 40, -20, 0, 0, 0])
    assert viewer.updates == n0 + 1
    expected_q = Q + 20.0 * iiwa.joint_deflection(Q, np.array([0, 40, -20, 0, 0, 0.0]))
    np.testing.assert_allclose(st.q_deflected, expected_q, rtol=1e-12)
    for g in geometry_poses(iiwa, expected_q):
        np.testing.assert_allclose(viewer.nodes[f"/robot/deflected/{g.name}"].position, g.T_base_geom[:3, 3])
    np.testing.assert_allclose(viewer.nodes["/tcp/deflected"].position, iiwa.fk(expected_q, check=False)[:3, 3])
    # scale 0: the deflected robot coincides with the nominal one
    viewer.set_scale(0.0)
    for g in geometry_poses(iiwa, Q):
        np.testing.assert_allclose(viewer.nodes[f"/robot/deflected/{g.name}"].position,
                                   viewer.nodes[f"/robot/nominal/{g.name}"].position, atol=1e-12)
    # joints move the nominal robot
    q2 = Q + 0.1
    viewer.set_q(q2)
    np.testing.assert_allclose(viewer.nodes["/tcp/nominal"].position, iiwa.fk(q2)[:3, 3])


def test_viewer_readout_shows_metric(viewer):
    from stiffopt import metrics

    viewer.set_tolerance(1e-3, 5e-3)
    st = viewer.state
    T = c17(1e-3, 5e-3)
    m = float(metrics.tolerance(st.C_tcp, T, st.F_tcp))
    assert st.metric == pytest.approx(m)
    assert f"m = {m:.4g}" in viewer.readout.content
    # GUI sliders drive the same update path
    viewer.sliders[1].value = 30.0
    viewer._on_joints()
    assert viewer.state.q[1] == pytest.approx(np.deg2rad(30.0))


def test_port_in_use_picks_another():
    from stiffopt.viewer._server import start_server

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        busy = s.getsockname()[1]
        said = []
        server, url = start_server("127.0.0.1", busy, echo=said.append)
        try:
            assert server.get_port() != busy
            assert said and f"port {busy} on 127.0.0.1 is in use" in said[0]
            assert url == f"http://127.0.0.1:{server.get_port()}"
        finally:
            server.stop()


def test_cli_view_starts_and_prints_url(capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        busy = s.getsockname()[1]
        code = main(["view", "--robot", "iiwa14", "--q", "10 40 -20 -80 15 60 5", "--deg",
                     "--port", str(busy), "--no-browser", "--exit-after-start"])
    out = capsys.readouterr().out
    assert code == 0
    assert f"port {busy} on 127.0.0.1 is in use; using free port" in out
    assert "stiffopt viewer for iiwa14 at http://127.0.0.1:" in out


def test_headless_prints_url(monkeypatch):
    from stiffopt.viewer import _server

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(_server.sys, "platform", "linux")
    said = []
    assert _server.open_browser("http://localhost:1234", said.append) is False
    assert said == ["no display (headless machine): open http://localhost:1234 in a browser"]


@pytest.mark.parametrize("args,msg", [
    (["view", "--q", "1 2"], "--q needs 7 values"),
    (["view", "--wrench", "1 2 3"], "--wrench needs 6 values"),
    (["view", "--q", "0 0 0 0 0 0 9"], "outside the joint limits"),
    (["view", "--robot", "iiwa15"], "unknown"),
    (["view", "--port", "70000", "--exit-after-start"], "--port"),
])
def test_cli_view_bad_input(args, msg, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and msg in err and len(err.splitlines()) == 1


# ---------------------------------------------------------------- results viewer
@pytest.fixture(scope="module")
def study_dir(tmp_path_factory):
    from viewer_study import make_small_study

    return make_small_study(tmp_path_factory.mktemp("study"))


@pytest.fixture()
def results_viewer(study_dir):
    from stiffopt.study import load_results
    from stiffopt.viewer._server import start_server
    from stiffopt.viewer.results_app import ResultsViewer

    server, _ = start_server("127.0.0.1", 0, echo=None)
    try:
        yield ResultsViewer(server, load_results(study_dir))
    finally:
        server.stop()


def test_results_dir_errors(tmp_path, capsys):
    from stiffopt.errors import FileFormatError
    from stiffopt.viewer.results_app import check_results_dir

    with pytest.raises(FileFormatError, match="does not exist"):
        check_results_dir(tmp_path / "nope")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileFormatError, match=r"holds no results \(no results.sqlite\)"):
        check_results_dir(empty)
    assert main(["view", str(empty), "--no-browser"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: results folder ") and str(empty) in err
    assert len(err.splitlines()) == 1


def test_results_viewer_nodes_and_colours(results_viewer):
    from matplotlib import colormaps

    from stiffopt.viewer.results_app import target_colors

    v = results_viewer
    r = v.results
    names = v.node_names()
    assert "/targets" in names
    colors = target_colors(v)
    assert colors.shape == (r.n_targets, 3)
    np.testing.assert_allclose(np.asarray(v.nodes["/targets"].batched_positions),
                               r.T_base_target[:, :3, 3], atol=1e-6)
    assert {"/robot/best/iiwa_link_3_0", "/robot/worst/iiwa_link_3_0", "/robot/best/tool",
            "/selected", "/grid"} <= set(names)
    assert set(names) <= set(v.server.scene._handle_from_node_name)
    m = r.metrics["tolerance"]
    assert m.better == "lower"
    assert not m.reached.all() and m.reached.any()  # the tiny study has both kinds
    for i in range(r.n_targets):
        if not m.reached[i]:
            assert tuple(colors[i]) == (0, 0, 0)  # unreachable: black
    ok = np.flatnonzero(m.reached)
    best, worst = ok[np.argmin(m.best[ok])], ok[np.argmax(m.best[ok])]
    low = tuple(int(round(255 * x)) for x in colormaps["viridis"](0.0)[:3])
    high = tuple(int(round(255 * x)) for x in colormaps["viridis"](1.0)[:3])
    # as in the report's heat maps: viridis, yellow = worst (the highest value of a lower-better metric)
    assert tuple(colors[best]) == low
    assert tuple(colors[worst]) == high
    assert v.color_range == pytest.approx((m.best[ok].min(), m.best[ok].max()))
    assert v.selected == best  # opens on the best target


def test_results_viewer_select_shows_configurations(results_viewer):
    v = results_viewer
    m = v.results.metrics["tolerance"]
    i = int(np.flatnonzero(m.reached)[-1])
    v.select(i)
    qb = m.q_best[i]
    for g in geometry_poses(v.robot, qb):
        np.testing.assert_allclose(v.nodes[f"/robot/best/{g.name}"].position, g.T_base_geom[:3, 3])
        assert v.nodes[f"/robot/best/{g.name}"].visible
    for g in geometry_poses(v.robot, m.q_worst[i]):
        np.testing.assert_allclose(v.nodes[f"/robot/worst/{g.name}"].position, g.T_base_geom[:3, 3])
    # the drawn optimised configuration reaches the target with the tool tip
    np.testing.assert_allclose(v.robot.fk(qb)[:3, 3], v.results.T_base_target[i][:3, 3], atol=1e-4)
    assert f"best **{m.best[i]:.4g}**" in v.info.content
    j = int(np.flatnonzero(~m.reached)[0])
    v.select(j)
    assert "unreachable" in v.info.content
    assert not v.nodes["/robot/best/iiwa_link_3_0"].visible
    with pytest.raises(Exception, match="out of range"):
        v.select(99)


def test_results_viewer_switch_metric(results_viewer):
    from stiffopt.errors import UnknownNameError

    v = results_viewer
    img0 = np.asarray(v.colorbar.image).copy()
    v.set_metric("axial_compliance")
    m = v.results.metrics["axial_compliance"]
    ok = np.flatnonzero(m.reached)
    assert v.color_range == pytest.approx((m.best[ok].min(), m.best[ok].max()))
    assert not np.array_equal(np.asarray(v.colorbar.image), img0)
    with pytest.raises(UnknownNameError, match="did you mean 'tolerance'"):
        v.set_metric("tolerence")


def test_cli_view_results(study_dir, capsys):
    assert main(["view", str(study_dir), "--port", "0", "--no-browser", "--exit-after-start"]) == 0
    out = capsys.readouterr().out
    assert f"stiffopt results viewer for {study_dir} at http://127.0.0.1:" in out


@pytest.mark.parametrize("host,msg", [("nonexistent.invalid", "not a known host name"),
                                      ("192.0.2.1", "not an address of this machine")])
def test_cli_view_bad_host(host, msg, capsys):
    assert main(["view", "--host", host, "--port", "0", "--no-browser", "--exit-after-start"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --host") and msg in err and len(err.splitlines()) == 1


def test_install_browser_script_never_fails(tmp_path):
    import os
    import subprocess
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / "install_browser.sh"
    bare = tmp_path / "bin"  # a PATH without apt-get
    bare.mkdir()
    for tool in ("id", "head"):
        src = Path("/usr/bin") / tool
        if src.exists():
            (bare / tool).symlink_to(src)
    env = {"PATH": str(bare), "STIFFOPT_CHROMIUM_PATH": str(tmp_path / "no-chromium")}
    r = subprocess.run(["/bin/bash", str(script)], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0
    assert "apt-get not available; browser tests will be skipped" in r.stdout
    # with a browser present it does nothing, quietly
    fake = tmp_path / "chromium"
    fake.write_text("#!/bin/sh\n")
    fake.chmod(0o755)
    r = subprocess.run(["/bin/bash", str(script)], env={**os.environ, "STIFFOPT_CHROMIUM_PATH": str(fake)},
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout == ""


def test_cli_view_corrupt_store(tmp_path, capsys):
    d = tmp_path / "broken"
    d.mkdir()
    (d / "results.sqlite").write_bytes(b"this is not sqlite" * 10)
    assert main(["view", str(d), "--no-browser", "--exit-after-start"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "results.sqlite" in err and len(err.splitlines()) == 1


def test_viewer_without_geometry_draws_skeleton(planar):
    from stiffopt.viewer._server import start_server
    from stiffopt.viewer.robot_app import RobotViewer

    server, _ = start_server("127.0.0.1", 0, echo=None)
    try:
        v = RobotViewer(server, planar, q=[0.3, -0.5, 0.4], wrench=[0, -20, 0, 0, 0, 0], scale=50.0)
        assert {"/robot/nominal/skeleton", "/robot/deflected/skeleton"} <= set(v.node_names())
        seg = np.asarray(v.nodes["/robot/deflected/skeleton"].points)
        _, p = planar.joint_frames(v.state.q_deflected, check=False)
        np.testing.assert_allclose(seg[-1, 1], p[-1], atol=1e-6)  # last segment ends at the TCP
    finally:
        server.stop()


def test_cli_view_serves_until_ctrl_c(tmp_path):
    """The real command in a subprocess: prints the URL, serves the page, stops on SIGINT."""
    import os
    import signal
    import subprocess
    import sys
    import time
    import urllib.request

    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    cmd = [sys.executable, "-c", "from stiffopt.cli import run; run()", "view", "--port", "0", "--no-browser"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        url = None
        deadline = time.monotonic() + 60
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            if "stiffopt viewer for iiwa14 at " in line:
                url = line.rsplit(" at ", 1)[1].strip()
        assert url and url.startswith("http://127.0.0.1:")
        html = urllib.request.urlopen(url, timeout=30).read().decode()
        assert "<html" in html.lower()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
        assert proc.returncode == 0
        assert "stopping the viewer" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_viewer_colours_agree_with_the_heat_maps():
    """Same colour map, direction and scale (log over a wide range) as the report's figures: the
    viewer's colour of a value is the heat map's cmap(norm(value))."""
    from matplotlib import colormaps
    from matplotlib.colors import LogNorm, Normalize

    from stiffopt.figures.study_maps import _norm, color_scale, colormap_name
    from stiffopt.viewer._scene import metric_colors

    for values, better, kind in ((np.array([0.01, 0.1, 1.0, 3.0, np.nan]), "lower", "log"),
                                 (np.array([1.0, 1.5, 2.0, 4.0, np.nan]), "lower", "linear"),
                                 (np.array([0.2, 0.5, 0.9, 0.99, np.nan]), "higher", "linear")):
        assert color_scale(values)[0] == kind
        cols, rng = metric_colors(values, None, better)
        norm = _norm(values)
        assert isinstance(norm, LogNorm if kind == "log" else Normalize)
        ref = colormaps[colormap_name(better)](norm(values[:4]))[:, :3]
        np.testing.assert_array_equal(cols[:4], (ref * 255).round().astype(np.uint8))
        assert tuple(cols[4]) == (170, 170, 170)


def test_results_viewer_draws_the_cell_reasons_and_recommendation(results_viewer):
    v = results_viewer
    r = v.results
    m = r.metrics[v.metric]
    j = int(np.flatnonzero(~m.reached)[0])
    v.select(j)
    assert r.reason[j] and f"unreachable** ({r.reason[j]})" in v.info.content
    i = int(np.flatnonzero(m.reached)[0])
    v.select(i)
    assert "within tolerance" in v.info.content  # the verdict, m <= 1
    v.by_reason.value = True
    v.set_metric(v.metric)
    from stiffopt.viewer.results_app import REASON_COLORS, OTHER_REASON, target_colors

    assert tuple(target_colors(v)[j]) == REASON_COLORS.get(r.reason[j], OTHER_REASON)
    v.by_reason.value = False
    v.set_metric(v.metric)
    assert ("/recommended" in v.nodes) == (r.recommended_placement() is not None)
    assert "Unreachable because" in v.summary.content


def test_robot_viewer_ellipsoids_fit_the_scene(iiwa):
    from stiffopt.viewer._server import start_server
    from stiffopt.viewer.robot_app import ELLIPSOID_MAX, RobotViewer

    server, _ = start_server("127.0.0.1", 0, echo=None)
    try:
        v = RobotViewer(server, iiwa, q=Q, wrench=[0, 0, -50, 0, 0, 0], scale=1000.0)
        sc = np.asarray(v.nodes["/tcp/compliance_ellipsoid"].scale)
        assert sc.max() <= ELLIPSOID_MAX + 1e-12 and v.ellipsoid_factor < 1
        # shrunk together: the drawn ratio of the two ellipsoids is the true one
        st = v.state
        np.testing.assert_allclose(sc, st.compliance_radii * v.ellipsoid_factor, rtol=1e-12)
        assert "shrunk to fit" in v.readout_text()
    finally:
        server.stop()
