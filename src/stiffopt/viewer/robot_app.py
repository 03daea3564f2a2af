"""Interactive deflection viewer (thesis figure 4.1): ``stiffopt view --robot iiwa14``.

The robot is drawn from its visual geometry (Pinocchio geometry placements), with joint sliders and
a wrench editor (force and moment at the TCP). The predicted deflected robot, the forward
kinematics of ``q + scale * C_q J^T F`` (eq. B.6), is drawn exaggerated in a second colour and
updated live. At the TCP: the wrench arrow, the translational compliance ellipsoid (deflections
under a force of the current magnitude, same exaggeration) and the translational tolerance
ellipsoid (``x^T T_tt x <= 1``, same exaggeration); the tolerance metric (eq. 3.11) is shown.

Scene node names (stable, tested): ``/grid``, ``/robot/nominal/<geometry>``,
``/robot/deflected/<geometry>``, ``/tcp/nominal``, ``/tcp/deflected``, ``/tcp/force``,
``/tcp/moment``, ``/tcp/compliance_ellipsoid``, ``/tcp/tolerance_ellipsoid``.
"""

from __future__ import annotations

import threading

import numpy as np

from ..errors import InputError
from ..gravity import require_inertials
from . import _server
from ._compute import DeflectionState, compute_state, cylinder_tolerance_matrix, geometry_poses
from ._scene import add_robot, add_tool, move_robot, move_tool, set_skeleton, wxyz

__all__ = ["RobotViewer", "run_robot_viewer"]

DEFLECTED_COLOR = (40, 110, 230)
COMPLIANCE_COLOR = (220, 40, 40)
TOLERANCE_COLOR = (40, 170, 60)
FORCE_COLOR = (230, 180, 0)
MOMENT_COLOR = (150, 60, 200)
SAG_COLOR = (240, 120, 20)  # the gravity sag
COMMAND_COLOR = (120, 120, 120)  # the compensated command (motor side)
#: the largest drawn ellipsoid semi-axis, m: both ellipsoids are shrunk together to fit the scene
ELLIPSOID_MAX = 0.2



class RobotViewer:
    """The deflection viewer on a running :class:`viser.ViserServer`.

    Args:
        server: a viser server.
        robot: a :class:`stiffopt.Robot`.
        q: (n,) initial configuration, rad; default the middle of the joint range (0 if unlimited).
        wrench: (6,) initial wrench at the TCP, N and N m, in ``wrench_axes``.
        scale: initial exaggeration; None picks one that makes the drawn TCP deflection ~15 cm.
        tolerance_radius, tolerance_length: cylinder (drilling) tolerance of eq. C.17, m.
        wrench_axes: ``"base"`` or ``"tcp"``.
        gravity: also draw the gravity sag of the arm and its payload (``/robot/sag``, orange,
            same exaggeration) and the compensated command (``/robot/command``, grey ghost: the
            joints to command so that the links land on the nominal pose under gravity and the
            wrench); needs link inertials.
    """

    def __init__(self, server, robot, q=None, wrench=(0.0, 0.0, -50.0, 0.0, 0.0, 0.0),
                 scale: float | None = None, tolerance_radius: float = 0.5e-3,
                 tolerance_length: float = 5e-3, wrench_axes: str = "base", gravity: bool = False):
        self.server = server
        self.robot = robot
        self.gravity = bool(gravity)
        if self.gravity:
            require_inertials(robot, "viewer gravity")
        if q is None:
            q = robot.display_q
        self._q = robot.check_q(np.asarray(q, dtype=float).copy())
        self._wrench = np.asarray(wrench, dtype=float).copy()
        if self._wrench.shape != (6,):
            raise InputError(f"--wrench needs 6 values [Fx Fy Fz Mx My Mz], got {self._wrench.size}")
        if wrench_axes not in ("base", "tcp"):
            raise InputError(f"wrench axes must be 'base' or 'tcp', got {wrench_axes!r}")
        self._wrench_axes = wrench_axes
        self._tol = (float(tolerance_radius), float(tolerance_length))
        self._tolerance = cylinder_tolerance_matrix(*self._tol)
        if scale is None:
            s0 = compute_state(robot, self._q, self._wrench, 1.0, None, wrench_axes)
            d = float(np.linalg.norm(s0.T_base_tcp_deflected[:3, 3] - s0.T_base_tcp[:3, 3]))
            scale = float(np.clip(round(0.15 / d) if d > 0 else 100.0, 1, 1000))
        self._scale = float(scale)
        self._lock = threading.RLock()
        self.nodes: dict[str, object] = {}
        self.state: DeflectionState | None = None
        self.updates = 0
        self._build_scene()
        self._build_gui()
        self.update()

    # ------------------------------------------------------------------ scene
    def _add(self, name: str, handle):
        self.nodes[name] = handle
        return handle

    def _add_geometry(self, prefix: str, poses, color=None, opacity=None):
        add_robot(self.server, prefix, poses, color=color, opacity=opacity, nodes=self.nodes)

    def _build_scene(self):
        sc = self.server.scene
        sc.set_up_direction("+z")
        self._add("/grid", sc.add_grid("/grid", width=2.0, height=2.0, cell_size=0.1,
                                       plane="xy"))
        poses = geometry_poses(self.robot, self._q)
        self._skeleton = not poses  # no URDF geometry: draw the links as lines
        self._add_geometry("/robot/nominal", poses)
        self._add_geometry("/robot/deflected", poses, color=DEFLECTED_COLOR, opacity=0.55)
        add_tool(self.server, "/robot/nominal", self.robot, nodes=self.nodes)
        add_tool(self.server, "/robot/deflected", self.robot, color=DEFLECTED_COLOR, opacity=0.55,
                 nodes=self.nodes)
        if self.gravity:
            self._add_geometry("/robot/sag", poses, color=SAG_COLOR, opacity=0.5)
            self._add_geometry("/robot/command", poses, color=COMMAND_COLOR, opacity=0.3)
            add_tool(self.server, "/robot/sag", self.robot, color=SAG_COLOR, opacity=0.5, nodes=self.nodes)
            self._add("/tcp/sag", sc.add_frame("/tcp/sag", axes_length=0.06, axes_radius=0.003))
        self._add("/tcp/nominal", sc.add_frame("/tcp/nominal", axes_length=0.08, axes_radius=0.004))
        self._add("/tcp/deflected", sc.add_frame("/tcp/deflected", axes_length=0.06,
                                                 axes_radius=0.003))
        self._add("/tcp/compliance_ellipsoid",
                  sc.add_icosphere("/tcp/compliance_ellipsoid", radius=1.0, color=COMPLIANCE_COLOR,
                                   opacity=0.25, subdivisions=3, cast_shadow=False))
        self._add("/tcp/tolerance_ellipsoid",
                  sc.add_icosphere("/tcp/tolerance_ellipsoid", radius=1.0, color=TOLERANCE_COLOR,
                                   opacity=None, subdivisions=3, cast_shadow=False))
        try:
            self.server.initial_camera.position = (0.95, -1.05, 0.85)
            self.server.initial_camera.look_at = (0.3, 0.0, 0.45)
        except AttributeError:  # older viser
            pass

    def _set_arrow(self, name: str, start, vec, color, length: float):
        sc = self.server.scene
        n = float(np.linalg.norm(vec))
        if n == 0:
            pts = np.zeros((1, 2, 3))
            visible = False
        else:
            pts = np.array([[start, start + vec / n * length]])
            visible = True
        self._add(name, sc.add_arrows(name, points=pts, colors=color, shaft_radius=0.006,
                                      head_radius=0.016, head_length=0.04, visible=visible))

    # ------------------------------------------------------------------ GUI
    def _build_gui(self):
        gui = self.server.gui
        r = self.robot
        self.sliders = []
        # the key readout first: visible at 1280 x 800 without scrolling
        self.readout = gui.add_markdown("")
        with gui.add_folder("Joints [deg]"):
            for k, name in enumerate(r.joint_names):
                lo = np.rad2deg(r.lower[k]) if np.isfinite(r.lower[k]) else -180.0
                hi = np.rad2deg(r.upper[k]) if np.isfinite(r.upper[k]) else 180.0
                s = gui.add_slider(name, min=float(round(lo, 1)), max=float(round(hi, 1)), step=0.5,
                                   initial_value=float(np.clip(np.rad2deg(self._q[k]), lo, hi)))
                s.on_update(lambda _e: self._on_joints())
                self.sliders.append(s)
        with gui.add_folder("Wrench at the TCP"):
            self.force_in = gui.add_vector3("force [N]", initial_value=tuple(self._wrench[:3]),
                                            step=1.0)
            self.moment_in = gui.add_vector3("moment [N m]", initial_value=tuple(self._wrench[3:]),
                                             step=0.1)
            self.axes_in = gui.add_dropdown("axes", options=("base", "tcp"),
                                            initial_value=self._wrench_axes)
            for h in (self.force_in, self.moment_in, self.axes_in):
                h.on_update(lambda _e: self._on_wrench())
        with gui.add_folder("Display"):
            self.scale_in = gui.add_slider("exaggeration", min=0.0, max=1000.0, step=1.0,
                                           initial_value=float(np.clip(self._scale, 0, 1000)))
            self.scale_in.on_update(lambda _e: self._on_scale())
            self.show_ellipsoids = gui.add_checkbox("ellipsoids", initial_value=True)
            self.show_ellipsoids.on_update(lambda _e: self.update())
        with gui.add_folder("Tolerance (cylinder, eq. C.17)"):
            self.tol_r_in = gui.add_number("radius [mm]", initial_value=self._tol[0] * 1e3,
                                           min=1e-3, step=0.05)
            self.tol_l_in = gui.add_number("length [mm]", initial_value=self._tol[1] * 1e3,
                                           min=0.0, step=0.5)
            for h in (self.tol_r_in, self.tol_l_in):
                h.on_update(lambda _e: self._on_tolerance())

    def _on_joints(self):
        self.set_q(np.deg2rad([s.value for s in self.sliders]))

    def _on_wrench(self):
        self.set_wrench(np.r_[self.force_in.value, self.moment_in.value], self.axes_in.value)

    def _on_scale(self):
        self.set_scale(self.scale_in.value)

    def _on_tolerance(self):
        try:
            self.set_tolerance(self.tol_r_in.value * 1e-3, self.tol_l_in.value * 1e-3)
        except InputError as exc:
            self.readout.content = f"**error:** {exc}"

    # ------------------------------------------------------------------ public API
    def set_q(self, q) -> DeflectionState:
        """Set the configuration (n,) rad (clipped to the limits) and redraw."""
        with self._lock:
            q = np.clip(np.asarray(q, dtype=float), self.robot.lower, self.robot.upper)
            self._q = self.robot.check_q(q)
            return self.update()

    def set_wrench(self, wrench, axes: str | None = None) -> DeflectionState:
        """Set the wrench (6,) at the TCP (N, N m) in ``axes`` ("base"/"tcp") and redraw."""
        with self._lock:
            w = np.asarray(wrench, dtype=float)
            if w.shape != (6,):
                raise InputError(f"wrench needs 6 values [Fx Fy Fz Mx My Mz], got {w.size}")
            self._wrench = w
            if axes is not None:
                self._wrench_axes = axes
            return self.update()

    def set_scale(self, scale: float) -> DeflectionState:
        """Set the exaggeration factor (>= 0) and redraw."""
        with self._lock:
            self._scale = float(scale)
            return self.update()

    def set_tolerance(self, radius: float, length: float) -> DeflectionState:
        """Set the cylinder tolerance (eq. C.17), m, and redraw."""
        with self._lock:
            self._tolerance = cylinder_tolerance_matrix(radius, length)
            self._tol = (float(radius), float(length))
            return self.update()

    @property
    def tolerance(self) -> np.ndarray:
        """The current tolerance matrix (6, 6) at the TCP, TCP axes."""
        return self._tolerance.copy()

    def update(self) -> DeflectionState:
        """Recompute the deflection and move every scene node; returns the new state."""
        with self._lock:
            st = compute_state(self.robot, self._q, self._wrench, self._scale, self._tolerance,
                               self._wrench_axes, gravity=self.gravity)
            self.state = st
            drawn = [("/robot/nominal", st.q, None), ("/robot/deflected", st.q_deflected, st.frames)]
            if st.gravity is not None:
                drawn += [("/robot/sag", st.gravity.q_sag, None), ("/robot/command", st.gravity.q_command_drawn, None)]
                self.nodes["/tcp/sag"].wxyz = wxyz(st.gravity.T_base_tcp_sag[:3, :3])
                self.nodes["/tcp/sag"].position = tuple(st.gravity.T_base_tcp_sag[:3, 3])
            for prefix, q, fr in drawn:
                move_robot(self.nodes, prefix, geometry_poses(self.robot, q, frames=fr))
                if prefix != "/robot/command":
                    move_tool(self.nodes, prefix, self.robot, q, frames=fr)
                if self._skeleton:
                    color = {"/robot/nominal": (60, 60, 60), "/robot/sag": SAG_COLOR,
                             "/robot/command": COMMAND_COLOR}.get(prefix, DEFLECTED_COLOR)
                    set_skeleton(self.server, f"{prefix}/skeleton", self.robot, q, color, self.nodes,
                                 frames=fr)
            for name, T in (("/tcp/nominal", st.T_base_tcp), ("/tcp/deflected", st.T_base_tcp_deflected)):
                self.nodes[name].wxyz = wxyz(T[:3, :3])
                self.nodes[name].position = tuple(T[:3, 3])
            p = st.T_base_tcp[:3, 3]
            self._set_arrow("/tcp/force", p, st.F_base[:3], FORCE_COLOR, 0.25)
            self._set_arrow("/tcp/moment", p, st.F_base[3:], MOMENT_COLOR, 0.18)
            show = bool(self.show_ellipsoids.value) if hasattr(self, "show_ellipsoids") else True
            big = max([float(np.max(r)) for r in (st.compliance_radii, st.tolerance_radii)
                       if r is not None and np.all(np.isfinite(r)) and np.all(r > 0)] or [0.0])
            self.ellipsoid_factor = min(1.0, ELLIPSOID_MAX / big) if big > 0 else 1.0
            for name, radii, R in (("/tcp/compliance_ellipsoid", st.compliance_radii, st.compliance_R),
                                   ("/tcp/tolerance_ellipsoid", st.tolerance_radii, st.tolerance_R)):
                h = self.nodes[name]
                if radii is None or not np.all(radii > 0):
                    h.visible = False
                    continue
                h.scale = tuple(float(max(v * self.ellipsoid_factor, 1e-6)) for v in radii)
                h.wxyz = wxyz(R)
                h.position = tuple(p)
                h.visible = show
            if hasattr(self, "readout"):
                self.readout.content = self.readout_text(st)
            self.updates += 1
            return st

    def readout_text(self, st: DeflectionState | None = None) -> str:
        """Markdown shown in the GUI: tolerance metric and TCP deflection."""
        st = st or self.state
        assert st is not None
        d, r = st.dX_tcp[:3], st.dX_tcp[3:]
        ok = "within" if st.metric <= 1 else "**outside**"
        f = getattr(self, "ellipsoid_factor", 1.0)
        smin = float(np.linalg.svd(self.robot.jacobian(st.q, check=False), compute_uv=False)[-1])
        warn = (f"\n\n**warning: near a singularity** (smallest singular value of the Jacobian "
                f"{smin:.2g} < 0.01): the metric is not meaningful here" if smin < 0.01 else "")
        ell = f"ellipsoids x{st.scale * f:.3g}" + (" (shrunk to fit)" if f < 1 else "")
        g = st.gravity
        grav = "" if g is None else (
            f"\n\ngravity sag (orange, x{st.scale:g}) |dx| = {np.linalg.norm(g.dX[:3]) * 1e6:.4g} um, "
            f"|dtheta| = {np.linalg.norm(g.dX[3:]) * 1e6:.4g} urad (TCP, base axes; payload "
            + ("none" if self.robot.payload is None else f"{self.robot.payload.mass:g} kg")
            + f"); compensated command (grey, x{st.scale:g}): correction "
            f"{np.abs(g.q_command - st.q).max() * 1e3:.3g} mrad max")
        return (
            f"**tolerance metric m = {st.metric:.4g}** (dimensionless; {ok} tolerance; m <= 1 passes, "
            f"eq. 3.11)\n\n"
            f"TCP deflection |dx| = {np.linalg.norm(d) * 1e3:.4g} mm, "
            f"|dtheta| = {np.linalg.norm(r) * 1e3:.4g} mrad; wrench in {self._wrench_axes} axes\n\n"
            f"tolerance: cylinder r = {self._tol[0] * 1e3:g} mm, l = {self._tol[1] * 1e3:g} mm; "
            f"drawn x{st.scale:g}, {ell}{grav}{warn}"
        )

    def node_names(self) -> list[str]:
        """Names of the scene nodes this viewer created."""
        return sorted(self.nodes)


def run_robot_viewer(robot, q=None, wrench=(0.0, 0.0, -50.0, 0.0, 0.0, 0.0), scale=None,
                     host: str = "127.0.0.1", port: int = 8080, open_browser: bool = True,
                     echo=print, block: bool = True, **kwargs):
    """Start the deflection viewer; blocks until Ctrl-C when ``block``. Returns (viewer, url)."""
    server, url = _server.start_server(host, port, label=f"stiffopt: {robot.name}", echo=echo)
    viewer = RobotViewer(server, robot, q=q, wrench=wrench, scale=scale, **kwargs)
    echo(f"stiffopt viewer for {robot.name} at {url}")
    if open_browser:
        _server.open_browser(url, echo)
    if block:
        _server.serve_forever(server, echo)
    return viewer, url
