"""Target generation: the ``targets:`` sources of a study config -> arrays of ``T_base_target``.

Every target is a TCP pose ``T_base_target`` (4, 4) in the robot base frame whose z axis is the
tool (drill) axis pointing *into* the workpiece; rotation about that axis is free in the search.
Each target carries indices so that results can be aggregated and drawn:

- ``source``: which entry of ``targets:`` it came from;
- ``position``: the position index within the source (grid point, vice position, mesh sample,
  list entry);
- ``orientation``: the orientation index within the source (grid/vice orientation; 0 otherwise);
- ``hole``: the hole index within the workpiece (0 for non-workpiece sources);
- ``placement``: a study-wide id of (source, position, orientation): one vice placement with all
  its holes, or one grid point in one orientation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..geometry import frame_from_z_axis, pose, pose_from_xyz_rpy, translation
from ..meshfile import load_mesh
from .path_target import first_waypoint_pose

__all__ = ["TargetSet", "Placement", "generate_targets", "axis_values"]


@dataclass(frozen=True)
class Placement:
    """One placement: a (source, position, orientation) triple and the frame it puts the work in.

    Attributes:
        index: study-wide placement id.
        source, position, orientation: indices (see module docstring).
        orientation_name: the orientation's name (``"horizontal"``, ...).
        T_base_frame: (4, 4) the placement frame (vice frame for workpieces, the target itself for
            list/grid/mesh targets) in the base frame.
        xyz: (3,) the position drawn in the top-view heat maps, m, base frame.
    """

    index: int
    source: int
    position: int
    orientation: int
    orientation_name: str
    T_base_frame: np.ndarray = field(repr=False)
    xyz: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class TargetSet:
    """The targets of a study (T targets). Arrays are indexed by target.

    Attributes:
        T_base_target: (T, 4, 4) TCP target poses, base frame, tool z into the surface.
        source, position, orientation, hole, placement: (T,) int indices.
        placements: the placements, indexed by placement id.
        source_types: type of each source (``"list"``, ``"grid"``, ``"mesh"``, ``"workpiece"``).
    """

    T_base_target: np.ndarray
    source: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    hole: np.ndarray
    placement: np.ndarray
    placements: list[Placement]
    source_types: list[str]

    def __len__(self) -> int:
        return int(self.T_base_target.shape[0])

    def table(self) -> dict[str, np.ndarray]:
        """The arrays the results store keeps."""
        return {"T_base_target": self.T_base_target, "source": self.source,
                "position": self.position, "orientation": self.orientation, "hole": self.hole,
                "placement": self.placement}


def axis_values(spec) -> np.ndarray:
    """Grid axis values: a number, a list of numbers, or ``{start, stop, step}`` (stop included
    when it falls on the grid)."""
    if spec is None:
        return np.zeros(1)
    if isinstance(spec, (int, float)):
        return np.array([float(spec)])
    if isinstance(spec, (list, tuple)):
        return np.asarray(spec, dtype=float)
    start, stop, step = float(spec.start), float(spec.stop), float(spec.step)
    n = int(np.floor((stop - start) / step + 1e-9)) + 1
    return start + step * np.arange(max(n, 0))


def _orientation_rotation(o) -> np.ndarray:
    if getattr(o, "z_axis", None) is not None:
        return frame_from_z_axis(np.asarray(o.z_axis, float),
                                 None if o.x_axis is None else np.asarray(o.x_axis, float))
    return pose_from_xyz_rpy(np.zeros(3), np.asarray(o.rpy, float))[:3, :3]


def _pose_of(p) -> np.ndarray:
    """T from a pose spec with ``xyz`` and either ``rpy`` or ``z_axis`` (+ optional ``x_axis``)."""
    return pose(_orientation_rotation(p), np.asarray(p.xyz, float))


# drilling into the surface: tool z = -(workpiece z); tool x = workpiece x
_FLIP = pose_from_xyz_rpy([0.0, 0.0, 0.0], [np.pi, 0.0, 0.0])


def _within(xyz: np.ndarray, lo: float | None, hi: float | None) -> bool:
    d = float(np.linalg.norm(xyz))
    return (lo is None or d >= lo - 1e-12) and (hi is None or d <= hi + 1e-12)


def generate_targets(sources, base_dir: str | Path = ".") -> TargetSet:
    """Expand the ``targets:`` sources of a validated study config into a :class:`TargetSet`.

    Args:
        sources: the ``StudySpec.targets`` list (pydantic models of :mod:`stiffopt.study.config`).
        base_dir: folder that relative mesh paths are resolved against (the config's folder).

    Raises:
        ConfigError: a source yields no target (the message names it).
        FileFormatError: a mesh file is missing or unreadable.
    """
    Ts, src, pos, ori, hole, plc = [], [], [], [], [], []
    placements: list[Placement] = []
    types: list[str] = []

    def add_placement(s, p, o, oname, T_frame, xyz) -> int:
        placements.append(Placement(len(placements), s, p, o, oname, T_frame, np.asarray(xyz, float)))
        return len(placements) - 1

    def add(T, s, p, o, h, pl):
        Ts.append(T)
        src.append(s)
        pos.append(p)
        ori.append(o)
        hole.append(h)
        plc.append(pl)

    for s, spec in enumerate(sources):
        types.append(spec.type)
        n_before = len(Ts)
        if spec.type == "list":
            for p, ps in enumerate(spec.poses):
                T = _pose_of(ps)
                add(T, s, p, 0, 0, add_placement(s, p, 0, ps.name or f"pose {p}", T, T[:3, 3]))
        elif spec.type == "grid":
            xs, ys, zs = axis_values(spec.x), axis_values(spec.y), axis_values(spec.z)
            p = -1
            for x in xs:
                for y in ys:
                    for z in zs:
                        xyz = np.array([x, y, z])
                        if not _within(xyz, spec.min_distance, spec.max_distance):
                            continue
                        p += 1
                        for o, os_ in enumerate(spec.orientations):
                            T = pose(_orientation_rotation(os_), xyz)
                            add(T, s, p, o, 0, add_placement(s, p, o, os_.name or f"orientation {o}", T, xyz))
        elif spec.type == "mesh":
            for p, T in enumerate(_mesh_targets(spec, Path(base_dir))):
                add(T, s, p, 0, 0, add_placement(s, p, 0, "surface", T, T[:3, 3]))
        elif spec.type == "workpiece":
            holes = _hole_positions(spec.holes)
            xs, ys = axis_values(spec.positions.x), axis_values(spec.positions.y)
            z = float(spec.positions.z)
            p = -1
            for x in xs:
                for y in ys:
                    xyz = np.array([x, y, z])
                    if not _within(xyz, spec.positions.min_distance, spec.positions.max_distance):
                        continue
                    p += 1
                    for o, os_ in enumerate(spec.orientations):
                        T_base_vice = translation(xyz) @ pose(_orientation_rotation(os_),
                                                              np.asarray(os_.xyz, float))
                        pl = add_placement(s, p, o, os_.name or f"orientation {o}", T_base_vice, xyz)
                        for h, hxyz in enumerate(holes):
                            add(T_base_vice @ translation(hxyz) @ _FLIP, s, p, o, h, pl)
        elif spec.type == "path":  # one target per placement, at the first waypoint (docs/path.md)
            T_frame_wp0 = first_waypoint_pose(spec, base_dir)
            xs, ys = axis_values(spec.positions.x), axis_values(spec.positions.y)
            p = -1
            for x in xs:
                for y in ys:
                    xyz = np.array([x, y, float(spec.positions.z)])
                    if not _within(xyz, spec.positions.min_distance, spec.positions.max_distance):
                        continue
                    p += 1
                    for o, os_ in enumerate(spec.orientations):
                        T_base_frame = translation(xyz) @ pose(_orientation_rotation(os_), np.asarray(os_.xyz, float))
                        pl = add_placement(s, p, o, os_.name or f"orientation {o}", T_base_frame, xyz)
                        add(T_base_frame @ T_frame_wp0, s, p, o, 0, pl)
        else:  # a target-source plugin (stiffopt.target_sources): it expands itself
            for placed in spec.expand(Path(base_dir)):
                T_t = np.asarray(placed.T_base_targets, dtype=float).reshape(-1, 4, 4)
                pl = add_placement(s, int(placed.position), int(placed.orientation), str(placed.name),
                                   np.asarray(placed.T_base_frame, dtype=float), placed.xyz)
                for h, T in enumerate(T_t):
                    add(T, s, int(placed.position), int(placed.orientation), h, pl)
        if len(Ts) == n_before:
            raise ConfigError(f"targets[{s}] ({spec.type}) yields no target (check its ranges and "
                              f"min_distance/max_distance)")
    if not Ts:
        raise ConfigError("targets: the study has no target")
    return TargetSet(np.stack(Ts), *(np.asarray(a, dtype=np.int64) for a in (src, pos, ori, hole, plc)),
                     placements, types)


def _hole_positions(holes) -> np.ndarray:
    """Hole entry points (k, 3) in the vice/workpiece frame, m."""
    if isinstance(holes, list):
        return np.asarray([h for h in holes], dtype=float).reshape(-1, 3)
    k = int(holes.count)
    axis = {"x": 0, "y": 1}[holes.axis]
    pts = np.zeros((k, 3))
    pts[:, axis] = (np.arange(k) - (k - 1) / 2) * float(holes.spacing)
    return pts + np.asarray(holes.offset, float)


def _mesh_targets(spec, base_dir: Path) -> list[np.ndarray]:
    """Points sampled uniformly (area-weighted, seeded) on a mesh surface, tool z = -normal."""
    import trimesh

    path = (base_dir / spec.file) if not Path(spec.file).is_absolute() else Path(spec.file)
    mesh = load_mesh(path, "targets mesh file")
    points, face = trimesh.sample.sample_surface(mesh, int(spec.count), seed=int(spec.seed))
    normals = np.asarray(mesh.face_normals)[face]
    T_base_mesh = _pose_of(spec.pose)
    R = T_base_mesh[:3, :3]
    p_base = (points * float(spec.scale)) @ R.T + T_base_mesh[:3, 3]
    z_tool = -(normals @ R.T)
    return [pose(frame_from_z_axis(z_tool[i]), p_base[i]) for i in range(len(p_base))]
