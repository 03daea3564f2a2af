"""Study results viewer (thesis figure 4.2): ``stiffopt view RESULTS_DIR``.

Each target pose of the study is an arrow along the tool z axis whose tip is at the target point,
coloured by the best metric value found for it on the same colour map, direction and (log or
linear) scale as the report's heat maps (the colour bar is in the GUI); unreachable targets are
black (or, with "colour unreachable by reason", one colour per reason), targets not computed yet
grey. The cell (the study's box obstacles: table, and the vice of the selected target's placement)
is drawn, and the recommended placement is marked by a red ring. Clicking a target (or choosing it in the GUI) shows the
optimised configuration (``q_best``) in the robot's own colours and the worst one found
(``q_worst``) translucent red. A dropdown switches between the metrics the study computed.

Scene node names (stable, tested): ``/grid``, ``/targets`` (one batched mesh, instance i is
target i), ``/robot/best/<geometry>``, ``/robot/worst/<geometry>``, ``/selected``,
``/cell/<k>`` (box obstacles), ``/cell/vice/<k>`` (the selected placement's), ``/recommended``.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from ..config import RobotSpec
from ..errors import FileFormatError, InputError, UnknownNameError, suggest
from ..metrics import metric_unit
from ..study import load_results
from ..study.export import required_level
from ..study.report import cell_boxes
from ..verdict import verdict
from . import _server
from ._compute import geometry_poses
from ._scene import (
    add_robot,
    add_tool,
    arrow_mesh,
    colorbar_image,
    metric_colors,
    move_robot,
    move_tool,
    wxyz,
)

__all__ = ["check_results_dir", "ResultsViewer", "robot_from_results", "run_results_viewer",
           "target_colors", "TARGETS"]

WORST_COLOR = (220, 50, 50)
CELL_COLOR = (150, 140, 125)
#: colours of unreachable targets per reason (the "unreachable because" layer)
REASON_COLORS = {"no IK solution": (40, 40, 40), "joint limit margin": (230, 120, 20),
                 "singularity margin": (200, 30, 160), "collision": (210, 30, 30), "stroke": (30, 120, 220)}
OTHER_REASON = (110, 110, 110)
TARGETS = "/targets"
STORE = "results.sqlite"


def check_results_dir(path) -> Path:
    """A results folder must exist and hold ``results.sqlite``; one-line :class:`FileFormatError`
    naming the folder otherwise."""
    p = Path(path)
    if not p.exists():
        raise FileFormatError(f"results folder {str(p)!r} does not exist")
    if not p.is_dir():
        raise FileFormatError(f"results folder {str(p)!r} is a file, not a folder")
    if not (p / STORE).is_file():
        raise FileFormatError(
            f"results folder {str(p)!r} holds no results (no {STORE}); "
            f"run 'stiffopt study CONFIG --out {p}' first")
    return p


def robot_from_results(results):
    """The study's robot with its tool: :meth:`StudyResults.build_robot` (relative URDF paths
    resolved against the study file's folder), else from the config with
    :class:`stiffopt.config.RobotSpec`."""
    build = getattr(results, "build_robot", None)
    if callable(build):
        return build()
    return RobotSpec.model_validate(results.config.get("robot", {}) or {}).build(results.out_dir)


def target_colors(viewer) -> np.ndarray:
    """The (T, 3) RGB colours the targets are drawn with."""
    return np.asarray(viewer.nodes[TARGETS].batched_colors)


class ResultsViewer:
    """A study's results on a running :class:`viser.ViserServer`.

    Args:
        server: a viser server.
        results: a :class:`stiffopt.study.StudyResults` (from :func:`stiffopt.study.load_results`).
        robot: the study's robot; default built from ``results.config["robot"]``.
    """

    def __init__(self, server, results, robot=None):
        self.server = server
        self.results = results
        if robot is None:
            robot = robot_from_results(results)
        self.robot = robot
        if results.n_targets == 0:
            raise FileFormatError(f"results folder {str(results.out_dir)!r} holds no targets")
        if not results.metric_names:
            raise FileFormatError(f"results folder {str(results.out_dir)!r} holds no metric results")
        self.metric = results.metric_names[0]
        self.selected: int | None = None
        self.nodes: dict[str, object] = {}
        self.colors: np.ndarray | None = None
        self.color_range: tuple[float, float] = (0.0, 1.0)
        self._lock = threading.RLock()
        self._build_scene()
        self._build_gui()
        self.set_metric(self.metric)
        first = self._best_target()
        if first is not None:
            self.select(first)

    # ------------------------------------------------------------------ scene
    def _build_scene(self):
        sc = self.server.scene
        sc.set_up_direction("+z")
        self.nodes["/grid"] = sc.add_grid("/grid", width=2.5, height=2.5, cell_size=0.1, plane="xy")
        verts, faces = arrow_mesh()
        T = self.results.T_base_target
        # one batched node for all targets (thousands stay fast); a click reports the instance
        h = sc.add_batched_meshes_simple(
            TARGETS, vertices=verts, faces=faces,
            batched_wxyzs=np.array([wxyz(Ti[:3, :3]) for Ti in T]),
            batched_positions=T[:, :3, 3].astype(np.float32),
            batched_colors=np.full((len(T), 3), 170, np.uint8), cast_shadow=False, lod="off")

        @h.on_click
        def _(ev):
            if ev.instance_index is not None:
                self.select(int(ev.instance_index))

        self.nodes[TARGETS] = h
        q0 = np.clip(np.zeros(self.robot.n), self.robot.lower, self.robot.upper)
        poses = geometry_poses(self.robot, q0)
        add_robot(self.server, "/robot/best", poses, nodes=self.nodes)
        add_robot(self.server, "/robot/worst", poses, color=WORST_COLOR, opacity=0.35, nodes=self.nodes)
        add_tool(self.server, "/robot/best", self.robot, nodes=self.nodes)
        add_tool(self.server, "/robot/worst", self.robot, color=WORST_COLOR, opacity=0.35, nodes=self.nodes)
        self.nodes["/selected"] = sc.add_icosphere("/selected", radius=0.02, color=(255, 40, 200),
                                                   opacity=0.6, cast_shadow=False, visible=False)
        self._build_cell()
        try:
            c = np.nanmean(self.results.T_base_target[:, :3, 3], axis=0)
            self.server.initial_camera.position = (float(c[0]) + 1.1, float(c[1]) - 1.5, 1.3)
            self.server.initial_camera.look_at = (float(c[0]) * 0.6, float(c[1]) * 0.6, 0.3)
        except AttributeError:
            pass

    def _build_cell(self):
        """The cell's boxes (table, obstacles) and the recommended placement's ring."""
        sc = self.server.scene
        for k, (name, size, T) in enumerate(cell_boxes(self.results)):
            self.nodes[f"/cell/{k}"] = sc.add_box(f"/cell/{k}", dimensions=tuple(float(x) for x in size),
                                                  color=CELL_COLOR, opacity=0.35, wxyz=wxyz(T[:3, :3]),
                                                  position=tuple(float(x) for x in T[:3, 3]),
                                                  cast_shadow=False)
        self._vice_nodes: list[str] = []
        rec = self.results.recommended_placement()
        self.recommended = None if rec is None else rec.placement
        if rec is not None:
            idx = np.flatnonzero(self.results.placement == rec.placement)
            c = self.results.T_base_target[idx, :3, 3].mean(axis=0)
            self.nodes["/recommended"] = sc.add_icosphere("/recommended", radius=0.06, color=(230, 20, 20),
                                                          opacity=0.3, position=tuple(float(x) for x in c),
                                                          cast_shadow=False)

    def _show_vice(self, i: int) -> None:
        sc = self.server.scene
        for name in self._vice_nodes:
            self.nodes.pop(name).remove()
        self._vice_nodes = []
        n_global = len(cell_boxes(self.results))
        for k, (name, size, T) in enumerate(cell_boxes(self.results, int(self.results.placement[i]))[n_global:]):
            key = f"/cell/vice/{k}"
            self.nodes[key] = sc.add_box(key, dimensions=tuple(float(x) for x in size), color=CELL_COLOR,
                                         opacity=0.6, wxyz=wxyz(T[:3, :3]),
                                         position=tuple(float(x) for x in T[:3, 3]), cast_shadow=False)
            self._vice_nodes.append(key)

    def _build_gui(self):
        gui = self.server.gui
        r = self.results
        counts = r.reason_counts()
        # the key readouts first, so that they are visible at 1280 x 800 without scrolling
        self.info = gui.add_markdown("click a target arrow")
        self.colorbar = gui.add_image(colorbar_image(0, 1, self.metric), label="colour bar")
        self.metric_in = gui.add_dropdown("metric", options=tuple(r.metric_names), initial_value=self.metric)
        self.metric_in.on_update(lambda _e: self.set_metric(self.metric_in.value))
        self.target_in = gui.add_number("target", initial_value=0, min=0, max=max(r.n_targets - 1, 0), step=1)
        self.target_in.on_update(lambda _e: self.select(int(self.target_in.value)))
        self.show_worst = gui.add_checkbox("show worst configuration", initial_value=True)
        self.show_worst.on_update(lambda _e: self._refresh_robot())
        self.by_reason = gui.add_checkbox("colour unreachable by reason", initial_value=False)
        self.by_reason.on_update(lambda _e: self.set_metric(self.metric))
        legend = ", ".join(f"{k}: {v}" for k, v in counts.items()) or "none"
        self.summary = gui.add_markdown(
            f"**study {r.config.get('name', '')}**: {r.n_targets} targets, {int(r.done.sum())} computed, "
            f"{100 * r.reach_fraction:.1f} % reachable. Unreachable because: {legend}. "
            f"Red ring: the recommended placement.")

    # ------------------------------------------------------------------ behaviour
    def _metric_results(self, name: str | None = None):
        return self.results.metrics[name or self.metric]

    def _best_target(self) -> int | None:
        m = self._metric_results()
        ok = m.reached & np.isfinite(m.best)
        if not ok.any():
            return None
        cost = m.cost(m.best)
        return int(np.flatnonzero(ok)[np.argmin(cost[ok])])

    def set_metric(self, name: str) -> None:
        """Colour the targets by metric ``name`` (one of the study's metrics)."""
        if name not in self.results.metrics:
            raise UnknownNameError(suggest("metric of this study", name, self.results.metric_names))
        with self._lock:
            self.metric = name
            m = self._metric_results()
            reached = m.reached & self.results.done
            values = np.where(self.results.done, m.best, np.nan)
            cols, (vmin, vmax) = metric_colors(values, None, m.better)
            unreached = np.flatnonzero(self.results.done & ~m.reached)
            cols[unreached] = (0, 0, 0)
            if getattr(self, "by_reason", None) is not None and bool(self.by_reason.value):
                for t in unreached:
                    cols[t] = REASON_COLORS.get(self.results.reason[t], OTHER_REASON)
            self.colors, self.color_range = cols, (vmin, vmax)
            self.nodes[TARGETS].batched_colors = cols
            self.colorbar.image = colorbar_image(vmin, vmax, name, m.better, unit=metric_unit(name))
            self._reached = reached
            if self.selected is not None:
                self.select(self.selected)

    def select(self, i: int) -> None:
        """Show target ``i``: its optimised and worst configurations and the metric values."""
        n = self.results.n_targets
        if not 0 <= int(i) < n:
            raise InputError(f"target {i} is out of range 0..{n - 1}")
        with self._lock:
            self.selected = int(i)
            if int(self.target_in.value) != self.selected:
                self.target_in.value = self.selected
            T = self.results.T_base_target[self.selected]
            sel = self.nodes["/selected"]
            sel.position = tuple(T[:3, 3])
            sel.visible = True
            self._show_vice(self.selected)
            self._refresh_robot()

    def _refresh_robot(self) -> None:
        with self._lock:
            i = self.selected
            m = self._metric_results()
            if i is None:
                return
            qb, qw = m.q_best[i], m.q_worst[i]
            reached = bool(m.reached[i] and self.results.done[i])
            have_b = reached and np.all(np.isfinite(qb))
            have_w = reached and np.all(np.isfinite(qw)) and bool(self.show_worst.value)
            if have_b:
                move_robot(self.nodes, "/robot/best", geometry_poses(self.robot, qb))
                move_tool(self.nodes, "/robot/best", self.robot, qb)
            else:
                self._hide("/robot/best")
            if have_w:
                move_robot(self.nodes, "/robot/worst", geometry_poses(self.robot, qw))
                move_tool(self.nodes, "/robot/worst", self.robot, qw)
            else:
                self._hide("/robot/worst")
            self.info.content = self.info_text(i)

    def _hide(self, prefix: str) -> None:
        for k, h in self.nodes.items():
            if k.startswith(prefix + "/"):
                h.visible = False

    def info_text(self, i: int) -> str:
        """Markdown describing target ``i`` for the current metric."""
        m = self._metric_results()
        p = self.results.T_base_target[i][:3, 3]
        head = f"**target {i}** at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m"
        if not self.results.done[i]:
            return head + ": not computed yet"
        if not m.reached[i]:
            return head + f": **unreachable** ({self.results.reason[i] or 'no reason stored'})"
        deg = np.rad2deg
        unit = metric_unit(self.metric)
        u = "" if unit == "dimensionless" else f" {unit}"
        v = verdict(self.metric, m.best[i], required_level(self.results))
        vt = "" if v is None else (" - within tolerance" if v.within else " - **NOT within tolerance**") \
            + ("" if v is None else f" ({v.requirement})")
        return (f"{head}\n\n{self.metric}: best **{m.best[i]:.4g}{u}**{vt}, worst {m.worst[i]:.4g}{u} "
                f"({m.better} is better)\n\n"
                f"q best [deg]: {np.array2string(deg(m.q_best[i]), precision=1, separator=', ')}\n\n"
                f"q worst [deg]: {np.array2string(deg(m.q_worst[i]), precision=1, separator=', ')}")

    def node_names(self) -> list[str]:
        """Names of the scene nodes this viewer created."""
        return sorted(self.nodes)


def run_results_viewer(results_dir, host: str = "127.0.0.1", port: int = 8080, open_browser: bool = True,
                       echo=print, block: bool = True):
    """Load ``results_dir`` and serve the results viewer; blocks until Ctrl-C when ``block``.

    Returns:
        ``(viewer, url)``.
    """
    check_results_dir(results_dir)
    results = load_results(results_dir)
    if not results.done.any():
        raise FileFormatError(f"results folder {str(results_dir)!r} holds no computed targets yet")
    server, url = _server.start_server(host, port, label=f"stiffopt: {results_dir}", echo=echo)
    try:
        viewer = ResultsViewer(server, results)
    except Exception:
        server.stop()
        raise
    echo(f"stiffopt results viewer for {results_dir} at {url}")
    if open_browser:
        _server.open_browser(url, echo)
    if block:
        _server.serve_forever(server, echo)
    return viewer, url
