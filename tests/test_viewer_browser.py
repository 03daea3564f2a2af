"""The viewers in a real browser: headless Chromium (Debian's) driven by Playwright.

Each test starts a viewer on a free localhost port in this process (viser serves from its own
thread), loads it in headless Chromium with software WebGL, waits for the GUI and the scene, takes
a screenshot and checks that it is not blank and that the expected scene nodes exist (server side:
viser node names; client side: the GUI text and a connected client).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.browser

CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--enable-unsafe-swiftshader", "--disable-gpu",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--no-first-run",
]
SHOTS = Path(os.environ.get("STIFFOPT_SCREENSHOT_DIR", Path(tempfile.gettempdir()) / "stiffopt_screenshots"))


def _chromium() -> str | None:
    for c in (os.environ.get("STIFFOPT_CHROMIUM"), "/usr/bin/chromium", shutil.which("chromium"),
              shutil.which("chromium-browser"), shutil.which("google-chrome")):
        if c and Path(c).is_file() and os.access(c, os.X_OK):
            return c
    return None


@pytest.fixture(scope="module")
def browser():
    exe = _chromium()
    if exe is None:
        pytest.skip("no Chromium found (/usr/bin/chromium); run scripts/install_browser.sh")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("the playwright Python package is not installed (pip install playwright)")
    profile = tempfile.mkdtemp(prefix="stiffopt-chromium-")
    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            profile, executable_path=exe, headless=True, args=CHROMIUM_FLAGS,
            viewport={"width": 1280, "height": 800}, ignore_default_args=["--headless=new"],
        )
        try:
            yield ctx
        finally:
            ctx.close()
            shutil.rmtree(profile, ignore_errors=True)


def _pixel_std(png: Path) -> float:
    from PIL import Image

    a = np.asarray(Image.open(png).convert("RGB"), dtype=float)
    return float(a.std())


def _screenshot(page, path: Path) -> Path:
    """PNG of the page through the DevTools protocol (Playwright's own screenshot waits ~10 s for
    web fonts that cannot load on a machine without network)."""
    import base64

    cdp = page.context.new_cdp_session(page)
    try:
        data = cdp.send("Page.captureScreenshot", {"format": "png"})["data"]
    finally:
        cdp.detach()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(base64.b64decode(data))
    return path


def _load(ctx, url: str, text: str, shot: Path, server, then=None) -> Path:
    page = ctx.new_page()
    try:
        page.goto(url, wait_until="load", timeout=120_000)
        page.wait_for_selector("canvas", timeout=120_000)
        page.get_by_text(text, exact=False).first.wait_for(timeout=120_000)
        deadline = time.monotonic() + 60
        while not server.get_clients() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert server.get_clients(), "the page did not connect to the viser websocket"
        # hide viser's "software WebGL" notice so it does not cover the scene
        page.add_style_tag(content=".mantine-Notifications-root{display:none !important}")
        page.wait_for_timeout(2500)  # let WebGL draw a few frames
        _screenshot(page, shot)
        if then is not None:
            then(page)
    finally:
        page.close()
    return shot


def test_robot_viewer_renders(browser, iiwa):
    from stiffopt.viewer._server import start_server
    from stiffopt.viewer.robot_app import RobotViewer

    from stiffopt.geometry import translation

    drill = iiwa.with_tool(translation([0, 0, 0.15]))  # a drill: the TCP outside the flange
    server, url = start_server("127.0.0.1", 0, echo=None)
    try:
        v = RobotViewer(server, drill, q=np.deg2rad([0, 40, 0, -80, 0, 60, 0]))
        server.scene.configure_default_lights(True, cast_shadow=False)  # cheaper software frames
        names = v.node_names()
        for required in ("/robot/nominal/iiwa_link_4_0", "/robot/deflected/iiwa_link_4_0",
                         "/tcp/compliance_ellipsoid", "/tcp/tolerance_ellipsoid", "/tcp/force",
                         "/robot/nominal/tool", "/robot/deflected/tool"):
            assert required in names
            assert required in server.scene._handle_from_node_name  # viser's own node table
        m0 = v.state.metric
        edited = {}

        def edit_force(page):
            # type Fz = -100 N into the wrench editor: the server recomputes live
            fz = page.locator("xpath=(//label[normalize-space()='force [N]']"
                              "/ancestor::*[count(.//input)=3][1]//input)[3]")
            fz.fill("-100")
            fz.press("Enter")
            deadline = time.monotonic() + 30
            while v.state.F_base[2] != -100 and time.monotonic() < deadline:
                time.sleep(0.2)
            edited["Fz"] = float(v.state.F_base[2])
            page.get_by_text(f"m = {v.state.metric:.4g}").first.wait_for(timeout=30_000)
            page.wait_for_timeout(1500)
            _screenshot(page, SHOTS / "robot_viewer_edited.png")

        shot = _load(browser, url, "tolerance metric", SHOTS / "robot_viewer.png", server,
                     then=edit_force)
        assert shot.stat().st_size > 10_000
        assert _pixel_std(shot) > 10.0, "screenshot is (nearly) blank"
        assert edited["Fz"] == -100.0, "editing the force in the browser did not reach the server"
        # linear model: doubling the axial force doubles the metric (eq. 3.16)
        assert v.state.metric == pytest.approx(2 * m0, rel=1e-9)
    finally:
        server.stop()


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory):
    from viewer_study import make_small_study

    return make_small_study(tmp_path_factory.mktemp("study"))


def _project(client, point, width: int, height: int) -> tuple[float, float]:
    """Pixel of a world point in the client's camera (viser: OpenCV convention, +z forward)."""
    from stiffopt.geometry import rotation_from_quat

    cam = client.camera
    R = rotation_from_quat(np.asarray(cam.wxyz))
    p = R.T @ (np.asarray(point) - np.asarray(cam.position))
    assert p[2] > 0, "point is behind the camera"
    f = 0.5 * height / np.tan(0.5 * cam.fov)
    return 0.5 * width + f * p[0] / p[2], 0.5 * height + f * p[1] / p[2]


def test_results_viewer_renders_and_click_selects(browser, study_dir):
    from stiffopt.study import load_results
    from stiffopt.viewer._server import start_server
    from stiffopt.viewer.results_app import TARGETS, ResultsViewer

    server, url = start_server("127.0.0.1", 0, echo=None)
    try:
        v = ResultsViewer(server, load_results(study_dir))
        server.scene.configure_default_lights(True, cast_shadow=False)  # cheaper software frames
        assert TARGETS in server.scene._handle_from_node_name
        m = v.results.metrics[v.metric]
        start = v.selected
        other = int(next(i for i in np.flatnonzero(m.reached) if i != start))
        clicked = {}

        def click_target(page):
            client = next(iter(server.get_clients().values()))
            T = v.results.T_base_target[other]
            mid = T[:3, 3] - 0.05 * T[:3, 2]  # middle of the arrow's shaft
            x, y = _project(client, mid, 1280, 800)
            page.mouse.click(x, y)
            deadline = time.monotonic() + 20
            while v.selected != other and time.monotonic() < deadline:
                time.sleep(0.2)
            clicked["selected"] = v.selected
            page.wait_for_timeout(1500)
            _screenshot(page, SHOTS / "results_viewer_clicked.png")

        shot = _load(browser, url, "study viewer-test", SHOTS / "results_viewer.png", server,
                     then=click_target)
        assert _pixel_std(shot) > 10.0, "screenshot is (nearly) blank"
        assert clicked["selected"] == other, "clicking a target arrow in the browser did not select it"
        assert f"target {other}" in v.info.content
    finally:
        server.stop()


def _box(page, text: str):
    """Bounding box (x, y, width, height; CSS px) of the first element showing ``text``."""
    loc = page.get_by_text(text, exact=False).first
    loc.wait_for(timeout=60_000)
    return loc.bounding_box()


def test_results_viewer_readout_above_the_fold_and_colour_scale(browser, study_dir):
    """At 1280 x 800 the target readout (metric value and verdict) is visible without scrolling,
    and the colour bar drawn in the browser runs the same way as the heat maps: viridis from
    dark purple (lowest value; best for a lower-is-better metric) to yellow (worst)."""
    from matplotlib import colormaps
    from PIL import Image

    from stiffopt.study import load_results
    from stiffopt.viewer._server import start_server
    from stiffopt.viewer.results_app import ResultsViewer

    server, url = start_server("127.0.0.1", 0, echo=None)
    try:
        v = ResultsViewer(server, load_results(study_dir))
        server.scene.configure_default_lights(True, cast_shadow=False)
        seen = {}

        def check(page):
            box = _box(page, f"target {v.selected} at")
            seen["readout"] = box
            value = _box(page, "best ")
            seen["value"] = value
            page.locator("img").first.wait_for(timeout=60_000)
            boxes = [b for b in (page.locator("img").nth(k).bounding_box()
                                 for k in range(page.locator("img").count())) if b]
            seen["bar"] = max(boxes, key=lambda b: b["width"])  # the colour bar, not the logo
            _screenshot(page, SHOTS / "results_viewer_readout.png")

        shot = _load(browser, url, "study viewer-test", SHOTS / "results_viewer.png", server, then=check)
        for k in ("readout", "value"):
            b = seen[k]
            assert b is not None and b["y"] >= 0 and b["y"] + b["height"] <= 800, (k, b)
        b = seen["bar"]
        assert b is not None and b["y"] + b["height"] <= 800
        a = np.asarray(Image.open(SHOTS / "results_viewer_readout.png").convert("RGB"), dtype=float)
        scale = a.shape[1] / 1280  # device pixels per CSS pixel
        y = int((b["y"] + 0.3 * b["height"]) * scale)  # the bar sits in the upper part of the image
        row = a[y, int(b["x"] * scale):int((b["x"] + b["width"]) * scale)]
        purple = np.array(colormaps["viridis"](0.0)[:3]) * 255
        yellow = np.array(colormaps["viridis"](1.0)[:3]) * 255
        d_p = np.linalg.norm(row - purple, axis=1)
        d_y = np.linalg.norm(row - yellow, axis=1)
        assert d_p.min() < 40 and d_y.min() < 40, "the colour bar is not viridis"
        assert np.argmin(d_p) < np.argmin(d_y), "colour bar reversed relative to the heat maps"
        assert _pixel_std(shot) > 10.0
    finally:
        server.stop()


def test_robot_viewer_readout_above_the_fold(browser, iiwa):
    from stiffopt.viewer._server import start_server
    from stiffopt.viewer.robot_app import RobotViewer

    server, url = start_server("127.0.0.1", 0, echo=None)
    try:
        v = RobotViewer(server, iiwa, q=np.deg2rad([0, 40, 0, -80, 0, 60, 0]))
        server.scene.configure_default_lights(True, cast_shadow=False)
        seen = {}

        def check(page):
            seen["m"] = _box(page, f"m = {v.state.metric:.4g}")

        _load(browser, url, "tolerance metric", SHOTS / "robot_viewer_readout.png", server, then=check)
        b = seen["m"]
        assert b is not None and 0 <= b["y"] and b["y"] + b["height"] <= 800, b
    finally:
        server.stop()
