"""Toolpath playback viewer: ``stiffopt view OUT`` for a folder written by ``stiffopt path --out OUT``.

The path is drawn as line segments through the waypoints coloured by the metric of the optimised
configuration at each waypoint (the colour bar is in the GUI; red segments are reconfigurations),
the tool axes as small arrows. The robot is shown at one waypoint at a time; a slider picks the
waypoint, *play* runs through the path at the trajectory's own timing (``time_from_start`` of
``joint_trajectory.yaml``, scaled by the speed factor).

Scene node names (stable, tested): ``/grid``, ``/path/segments``, ``/path/reconfigurations``
(only with reconfigurations), ``/path/axes`` (one batched mesh, instance i is waypoint i),
``/robot/path/<geometry>``, ``/selected``.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np

from ..config import RobotSpec
from ..errors import FileFormatError, InputError
from ..geometry import frame_from_z_axis
from . import _server
from ._compute import geometry_poses
from ._scene import add_robot, add_tool, arrow_mesh, colorbar_image, metric_colors, move_robot, move_tool, wxyz

__all__ = ["is_path_dir", "check_path_dir", "PathViewer", "run_path_viewer", "RESULT_NAME"]

RESULT_NAME = "path_result.json"


def is_path_dir(path) -> bool:
    """True if ``path`` is a folder holding a path result (``path_result.json``)."""
    p = Path(path)
    return p.is_dir() and (p / RESULT_NAME).is_file()


def check_path_dir(path) -> dict:
    """The replay data of a path folder; one-line :class:`FileFormatError` if missing or damaged."""
    p = Path(path)
    if not is_path_dir(p):
        raise FileFormatError(f"path folder {str(p)!r} holds no {RESULT_NAME}; run 'stiffopt path FILE --out {p}' first")
    try:
        d = json.loads((p / RESULT_NAME).read_text(encoding="utf-8"))
        q = np.asarray(d["result"]["q"], float)
        pts = np.asarray(d["points"], float)
        if q.ndim != 2 or pts.shape != (q.shape[0], 3) or len(d["time_from_start"]) != q.shape[0]:
            raise ValueError("inconsistent lengths")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise FileFormatError(f"{p / RESULT_NAME}: damaged path result ({exc})") from None
    return d


def _robot(d: dict):
    return RobotSpec.model_validate(d.get("robot") or {}).build(d.get("base_dir"))


class PathViewer:
    """A path result on a running :class:`viser.ViserServer`.

    Args:
        server: a viser server.
        data: the replay mapping of :func:`check_path_dir`.
        robot: the robot (default: built from the stored robot section).
    """

    def __init__(self, server, data: dict, robot=None):
        self.server = server
        self.data = data
        self.robot = robot if robot is not None else _robot(data)
        res = data["result"]
        self.q = np.asarray(res["q"], float)
        if self.q.shape[1] != self.robot.n:
            raise FileFormatError(f"path result has {self.q.shape[1]} joints, robot {self.robot.name} has {self.robot.n}")
        self.metric = np.array([np.nan if v is None else v for v in res["metric"]], float)
        self.points = np.asarray(data["points"], float)
        self.axes = np.asarray(data["axes"], float)
        self.times = np.asarray(data["time_from_start"], float)
        self.reconf = [int(r["after_waypoint"]) for r in res.get("reconfigurations", [])]
        self.better = "lower"
        self.nodes: dict[str, object] = {}
        self.index = 0
        self._lock = threading.RLock()
        self._player: threading.Thread | None = None
        self._stop = threading.Event()
        self._build_scene()
        self._build_gui()
        self.show(0)

    @property
    def W(self) -> int:
        return self.q.shape[0]

    def _build_scene(self):
        sc = self.server.scene
        sc.set_up_direction("+z")
        self.nodes["/grid"] = sc.add_grid("/grid", width=2.5, height=2.5, cell_size=0.1, plane="xy")
        self.colors, (vmin, vmax) = metric_colors(self.metric, None, self.better)
        self.color_range = (vmin, vmax)
        P = self.points.astype(np.float32)
        cont = np.ones(self.W - 1, bool)
        cont[self.reconf] = False
        seg = np.stack([P[:-1], P[1:]], axis=1)
        col = np.stack([self.colors[:-1], self.colors[1:]], axis=1)
        self.nodes["/path/segments"] = sc.add_line_segments("/path/segments", points=seg[cont], colors=col[cont],
                                                            thickness=4.0)
        if self.reconf:
            self.nodes["/path/reconfigurations"] = sc.add_line_segments(
                "/path/reconfigurations", points=seg[~cont], colors=(230, 30, 30), thickness=4.0)
        verts, faces = arrow_mesh(length=0.03, shaft_radius=0.0015, head_radius=0.004, head_length=0.01)
        h = sc.add_batched_meshes_simple(
            "/path/axes", vertices=verts, faces=faces,
            batched_wxyzs=np.array([wxyz(frame_from_z_axis(a)) for a in self.axes]),
            batched_positions=P, batched_colors=self.colors, cast_shadow=False, lod="off")

        @h.on_click
        def _(ev):
            if ev.instance_index is not None:
                self.show(int(ev.instance_index))

        self.nodes["/path/axes"] = h
        for k, b in enumerate(self.data.get("cell_boxes") or []):  # the cell (e.g. a study's table and vice)
            T = np.asarray(b["T_base_box"], float)
            self.nodes[f"/cell/{k}"] = sc.add_box(f"/cell/{k}", dimensions=tuple(float(x) for x in b["size"]),
                                                  color=(150, 140, 125), opacity=0.35, wxyz=wxyz(T[:3, :3]),
                                                  position=tuple(float(x) for x in T[:3, 3]), cast_shadow=False)
        poses = geometry_poses(self.robot, self.q[0])
        add_robot(self.server, "/robot/path", poses, nodes=self.nodes)
        add_tool(self.server, "/robot/path", self.robot, nodes=self.nodes)
        self.nodes["/selected"] = sc.add_icosphere("/selected", radius=0.01, color=(255, 40, 200), opacity=0.7,
                                                   cast_shadow=False)

    def _build_gui(self):
        gui = self.server.gui
        r = self.data["result"]
        gui.add_markdown(f"**{self.data.get('kind', '')} path**, {self.W} waypoints, metric "
                         f"{r.get('metric_name', '')}: objective ({r.get('objective_kind')}) {r.get('objective')}, "
                         f"lower bound {r.get('lower_bound')}, naive {r.get('naive')}; "
                         f"{len(self.reconf)} reconfigurations; {self.times[-1]:.2f} s")
        self.colorbar = gui.add_image(colorbar_image(*self.color_range, r.get("metric_name", "metric"), self.better),
                                      label="colour bar")
        self.slider = gui.add_slider("waypoint", min=0, max=max(self.W - 1, 1), step=1, initial_value=0)
        self.slider.on_update(lambda _e: self.show(int(self.slider.value)))
        self.speed = gui.add_number("speed factor", initial_value=1.0, min=0.01, max=100.0, step=0.1)
        self.play_button = gui.add_button("play")
        self.play_button.on_click(lambda _e: self.play())
        self.stop_button = gui.add_button("stop")
        self.stop_button.on_click(lambda _e: self.stop())
        self.info = gui.add_markdown("")

    def show(self, i: int) -> None:
        """Put the robot at waypoint ``i``'s configuration."""
        if not 0 <= int(i) < self.W:
            raise InputError(f"waypoint {i} is out of range 0..{self.W - 1}")
        with self._lock:
            self.index = int(i)
            q = self.q[self.index]
            move_robot(self.nodes, "/robot/path", geometry_poses(self.robot, q))
            move_tool(self.nodes, "/robot/path", self.robot, q)
            self.nodes["/selected"].position = tuple(self.points[self.index])
            if int(self.slider.value) != self.index:
                self.slider.value = self.index
            self.info.content = self.info_text(self.index)

    def info_text(self, i: int) -> str:
        p = self.points[i]
        note = " (reconfiguration before)" if (i - 1) in self.reconf else ""
        return (f"**waypoint {i}**{note} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m, t = {self.times[i]:.3f} s\n\n"
                f"metric {self.metric[i]:.4g}\n\n"
                f"q [deg]: {np.array2string(np.degrees(self.q[i]), precision=1, separator=', ')}")

    def play(self, block: bool = False) -> None:
        """Run through the waypoints at the trajectory timing / speed factor (in a thread unless
        ``block``)."""
        self.stop()
        self._stop.clear()

        def run():
            t0 = time.perf_counter()
            start = self.times[self.index] if self.index < self.W - 1 else 0.0
            for i in range(self.index if self.index < self.W - 1 else 0, self.W):
                wait = (self.times[i] - start) / max(float(self.speed.value), 1e-6) - (time.perf_counter() - t0)
                if wait > 0 and self._stop.wait(wait):
                    return
                self.show(i)

        if block:
            run()
        else:
            self._player = threading.Thread(target=run, daemon=True)
            self._player.start()

    def stop(self) -> None:
        self._stop.set()
        if self._player is not None and self._player is not threading.current_thread():
            self._player.join(timeout=2.0)
        self._player = None

    def node_names(self) -> list[str]:
        return sorted(self.nodes)


def run_path_viewer(path_dir, host: str = "127.0.0.1", port: int = 8080, open_browser: bool = True,
                    echo=print, block: bool = True):
    """Load ``path_dir`` and serve the playback viewer; blocks until Ctrl-C when ``block``.

    Returns:
        ``(viewer, url)``.
    """
    data = check_path_dir(path_dir)
    robot = _robot(data)
    server, url = _server.start_server(host, port, label=f"stiffopt path: {path_dir}", echo=echo)
    try:
        viewer = PathViewer(server, data, robot)
    except Exception:
        server.stop()
        raise
    echo(f"stiffopt path viewer for {path_dir} at {url}")
    if open_browser:
        _server.open_browser(url, echo)
    if block:
        _server.serve_forever(server, echo)
    return viewer, url
