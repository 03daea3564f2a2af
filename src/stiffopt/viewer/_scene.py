"""Scene helpers shared by the viewers: robots from geometry poses, arrows, colour bars."""

from __future__ import annotations

import numpy as np

from ..geometry import frame_from_z_axis, quat_from_rotation

__all__ = ["wxyz", "add_robot", "move_robot", "arrow_mesh", "colorbar_image", "metric_colors"]


def wxyz(R) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a rotation matrix (3, 3), as viser wants it."""
    return tuple(float(v) for v in quat_from_rotation(np.asarray(R)))  # type: ignore[return-value]


def add_robot(server, prefix: str, poses, color=None, opacity=None, nodes: dict | None = None) -> dict:
    """Add one scene node per geometry pose under ``prefix`` (``prefix/<geometry name>``).

    Args:
        poses: list of :class:`stiffopt.viewer._compute.GeometryPose`.
        color: RGB 0..255 for every part; None keeps the URDF colours.
        opacity: None (opaque) or 0..1.
        nodes: dict to add the handles to (name -> handle); a new one if None.
    """
    nodes = {} if nodes is None else nodes
    sc = server.scene
    for g in poses:
        name = f"{prefix}/{g.name}"
        c = color or g.color
        T = g.T_base_geom
        kw = dict(wxyz=wxyz(T[:3, :3]), position=tuple(T[:3, 3]))
        if g.kind in ("cylinder", "capsule"):
            h = sc.add_cylinder(name, radius=g.size[0], height=g.size[1], color=c, opacity=opacity, **kw)
        elif g.kind == "box":
            h = sc.add_box(name, dimensions=g.size, color=c, opacity=opacity, **kw)
        elif g.kind == "sphere":
            h = sc.add_icosphere(name, radius=g.size[0], color=c, opacity=opacity, **kw)
        else:
            import trimesh

            mesh = trimesh.load(g.mesh_path, force="mesh")
            mesh.apply_scale(g.mesh_scale)
            h = sc.add_mesh_simple(name, vertices=np.asarray(mesh.vertices), faces=np.asarray(mesh.faces),
                                   color=c, opacity=opacity, **kw)
        nodes[name] = h
    return nodes


def move_robot(nodes: dict, prefix: str, poses, visible: bool = True) -> None:
    """Move the nodes added by :func:`add_robot` to new geometry poses."""
    for g in poses:
        h = nodes[f"{prefix}/{g.name}"]
        h.wxyz = wxyz(g.T_base_geom[:3, :3])
        h.position = tuple(g.T_base_geom[:3, 3])
        h.visible = visible


def arrow_mesh(length: float = 0.10, shaft_radius: float = 0.005, head_radius: float = 0.013,
               head_length: float = 0.03, sections: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """An arrow along +z whose tip is at the origin (it comes from -z): ``(vertices, faces)``."""
    import trimesh

    shaft_len = length - head_length
    shaft = trimesh.creation.cylinder(radius=shaft_radius, height=shaft_len, sections=sections)
    shaft.apply_translation([0, 0, -length + shaft_len / 2])
    head = trimesh.creation.cone(radius=head_radius, height=head_length, sections=sections)
    head.apply_translation([0, 0, -head_length])
    m = trimesh.util.concatenate([shaft, head])
    return np.asarray(m.vertices, dtype=np.float32), np.asarray(m.faces, dtype=np.uint32)


def metric_colors(values, reached, better: str = "lower", cmap: str | None = None,
                  unreached=(0, 0, 0), missing=(170, 170, 170), vmin=None, vmax=None,
                  scale: str | None = None):
    """RGB 0..255 per target, on the same colour map, direction and scale as the report's heat
    maps (:func:`stiffopt.figures.study_maps.color_scale` and ``colormap_name``: viridis, yellow =
    worst; log where the values span more than a factor 20); black where unreachable, grey where
    not computed.

    Args:
        values: (T,) metric values (NaN where none).
        reached: (T,) bool, or None (reached where the value is finite).
        better: ``"lower"`` or ``"higher"``.
        scale: ``"log"`` or ``"linear"``; default as the heat maps choose.

    Returns:
        ``(colors (T, 3) uint8, (vmin, vmax))``.
    """
    from matplotlib import colormaps

    from ..figures.study_maps import color_scale, colormap_name

    v = np.asarray(values, dtype=float)
    ok = np.isfinite(v) if reached is None else (np.asarray(reached, bool) & np.isfinite(v))
    kind, lo, hi = color_scale(v[ok])
    if vmin is None or vmax is None:
        vmin, vmax = (lo, hi) if ok.any() else (0.0, 1.0)
    scale = scale or kind
    if vmax <= vmin:
        vmax = vmin + (abs(vmin) * 1e-6 or 1.0)
    if scale == "log" and vmin > 0:
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.log(np.where(ok, v, vmin) / vmin) / np.log(vmax / vmin)
    else:
        t = (v - vmin) / (vmax - vmin)
    t = np.clip(np.where(ok, t, 0), 0, 1)
    rgba = colormaps[cmap or colormap_name(better)](t)
    out = (rgba[:, :3] * 255).round().astype(np.uint8)
    out[~ok] = missing
    if reached is not None:
        out[~np.asarray(reached, bool)] = unreached
    return out, (vmin, vmax)


def colorbar_image(vmin: float, vmax: float, label: str, better: str = "lower", cmap: str | None = None,
                   width: float = 3.2, height: float = 0.9, dpi: int = 110, scale: str | None = None,
                   unit: str = "") -> np.ndarray:
    """A horizontal colour bar (RGB uint8 image) matching :func:`metric_colors` (and the heat
    maps: same colour map, direction and log/linear scale), with the unit, plus a black swatch
    for unreachable targets."""
    import matplotlib
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import LogNorm, Normalize

    from ..figures._common import RC, new_figure
    from ..figures.study_maps import color_scale, colormap_name

    scale = scale or color_scale([vmin, vmax])[0]
    with matplotlib.rc_context(RC):
        fig = new_figure(width, height)
        fig.set_dpi(dpi)
        gs = fig.add_gridspec(1, 8)
        ax = fig.add_subplot(gs[0, :7])
        cm = colormaps[cmap or colormap_name(better)]
        norm = LogNorm(vmin, vmax) if scale == "log" and vmin > 0 and vmax > vmin else Normalize(vmin, vmax)
        sm = ScalarMappable(norm=norm, cmap=cm)
        cb = fig.colorbar(sm, cax=ax, orientation="horizontal")
        cb.set_label(f"{label} [{unit or 'dimensionless'}] ({better} is better)", fontsize=8)
        cb.ax.tick_params(labelsize=7)
        ax2 = fig.add_subplot(gs[0, 7])
        ax2.set_facecolor("black")
        ax2.set_xticks([])
        ax2.set_yticks([])
        ax2.set_xlabel("unreach.", fontsize=7)
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    return img


def tool_length(robot) -> float:
    """Distance from the flange (tip) origin to the TCP, m."""
    return float(np.linalg.norm(np.asarray(robot.T_tip_tcp)[:3, 3]))


def add_tool(server, prefix: str, robot, color=(90, 90, 90), opacity=None, nodes: dict | None = None,
             radius: float = 0.008) -> dict:
    """The tool as a thin cylinder ``prefix/tool`` from the flange origin to the TCP (if any)."""
    nodes = {} if nodes is None else nodes
    L = tool_length(robot)
    if L > 1e-6:
        nodes[f"{prefix}/tool"] = server.scene.add_cylinder(f"{prefix}/tool", radius=radius, height=L,
                                                            color=color, opacity=opacity)
    return nodes


def move_tool(nodes: dict, prefix: str, robot, q, visible: bool = True, frames=None) -> None:
    """Place ``prefix/tool`` (if it exists) for configuration q (n,), or between the tip and the
    TCP of the deflected robot ``frames`` (:class:`stiffopt.stiffness.deflected.DeflectedFrames`)."""
    h = nodes.get(f"{prefix}/tool")
    if h is None:
        return
    if frames is None:
        T_tip = robot.fk_tip(q, check=False)
        a, b = T_tip[:3, 3], (T_tip @ robot.T_tip_tcp)[:3, 3]
    else:
        a, b = frames.T_tip[:3, 3], frames.p[-1]
    h.wxyz = wxyz(frame_from_z_axis(b - a))
    h.position = tuple(0.5 * (a + b))
    h.visible = visible


def set_skeleton(server, name: str, robot, q, color, nodes: dict, thickness: float = 0.02,
                 frames=None) -> None:
    """Links drawn as line segments between the joint origins (``robot.joint_frames``, or the
    deflected ``frames``) and the TCP; used for robots whose URDF has no geometry. Re-adding the
    node replaces it."""
    if frames is None:
        _, p = robot.joint_frames(q, check=False)
        p = np.concatenate([np.zeros((1, 3)), p])
    else:
        p = np.concatenate([frames.T_base[None, :3, 3], frames.p])
    seg = np.stack([p[:-1], p[1:]], axis=1).astype(np.float32)
    nodes[name] = server.scene.add_line_segments(name, points=seg, colors=color,
                                                   thickness=thickness)
