"""The path file: a task file's robot, process, metric, obstacles and search sections plus ``path``.

A path file (see ``examples/drill_pattern.yaml``, ``examples/milling_contour.yaml``)::

    robot: {name: iiwa14, tool: {xyz: [0, 0, 0.20]}}
    process: {tolerance: {...}, wrench: {...}}     # drilling: TCP frame; milling: path frame
    metric: tolerance
    obstacles: [{type: plane, name: floor}]
    search: {seed: 0, starts: 48}                  # the global search run at every waypoint
    path:
      kind: milling                                # or drilling (a hole per waypoint)
      waypoints:                                   # base frame, m; or {csv: FILE} (x,y,z,ax,ay,az)
        - {xyz: [0.45, -0.15, 0.25], axis: [0, 0, -1]}
        - {xyz: [0.46, -0.13, 0.25], axis: [0, 0, -1]}
      free_rotation: true
      max_joint_step: 0.05                         # rad, every joint, between waypoints
    objective: max                                 # or mean, of the metric along the path

The robot, process, metric, obstacles and search sections are the task file's own schemas
(:mod:`stiffopt.config`) with the same defaults; the waypoints become that file's ``tasks``, so a
path is built exactly as a task file with one task per waypoint.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import Discriminator, Field, StrictInt, Tag, ValidationError, model_validator

from ..config import (CompensateSpec, MetricSpec, ObstacleSpec, ProcessSpec, RobotSpec, SearchSpec, TaskFile, TaskFileSpec,
                      TaskSetup, TaskSpec)
from ..configfile import ConfigFile, Spec, format_validation_error, resolve_path
from ..errors import ConfigError, FileFormatError, StiffoptError
from ..fileio import check_input_file, note_input, os_reason
from ..optimise.task import Stroke
from ..process import Process
from ..process.process import wrench_from_spec
from .waypoints import feed_directions

__all__ = ["WaypointSpec", "PathSpec", "JointStep", "Retract", "FeedRate", "VelocityScale", "PathSamples",
           "PathRefineIters", "ReconfigurationCost", "PathFileSpec", "PathFile", "PathSetup", "load_path_file",
           "path_file_from_dict", "read_waypoint_csv", "read_waypoints", "waypoint_task_specs",
           "waypoint_processes"]

Vec3 = tuple[float, float, float]
PosFloat = Annotated[float, Field(gt=0)]
#: the bounds of the path-motion settings, written once (the path file's ``path:`` and a study's
#: ``program:`` use them with their own defaults)
JointStep = Annotated[float, Field(gt=0, le=np.pi)]  # rad, every joint: a larger step constrains nothing
Retract = Annotated[float, Field(ge=0, le=1.0)]  # m above each hole
FeedRate = PosFloat  # m/s TCP speed
VelocityScale = Annotated[float, Field(gt=0, le=1)]  # fraction of the URDF joint velocity limits
PathSamples = Annotated[StrictInt, Field(ge=1, le=1000)]  # configurations kept per waypoint
PathRefineIters = Annotated[StrictInt, Field(ge=0, le=1000)]
ReconfigurationCost = Annotated[float, Field(ge=0)] | None  # metric cost units; None: fewest first
CSV_COLUMNS = ("x", "y", "z", "ax", "ay", "az")
MAX_WAYPOINTS = 100_000
MAX_CSV_BYTES = 64 * 2**20


class WaypointSpec(Spec):
    """A TCP point ``xyz`` (m, base frame) with the tool ``axis`` (tool z, base frame) and an
    optional ``wrench`` (a process wrench mapping) replacing the process wrench at this waypoint."""

    xyz: Vec3
    axis: Vec3
    wrench: dict[str, Any] | None = None

    @model_validator(mode="after")
    def _check(self):
        if sum(c * c for c in self.axis) < 1e-24:
            raise ValueError(f"axis = {list(self.axis)} is zero; give the tool direction (tool z, base frame), "
                             "e.g. [0, 0, -1]")
        if self.wrench is not None:
            wrench_from_spec(self.wrench, "wrench")  # ConfigError is a ValueError: pydantic reports it
        return self


class WaypointCSV(Spec):
    """Waypoints read from a CSV file with the columns ``x,y,z,ax,ay,az`` (m, base frame; any order,
    ``#`` comment lines)."""

    csv: str


class PathSpec(Spec):
    """The ``path`` section.

    Attributes:
        kind: ``milling`` (continuous: consecutive configurations joined by straight joint-space
            segments that keep the TCP on the path; the process wrench and tolerance are given in
            the path frame x = feed, y = normal, z = tool axis) or ``drilling`` (a hole per
            waypoint with the ``stroke``; the tool retracts between holes; process in TCP axes).
        waypoints: the list, or ``{csv: FILE}``.
        free_rotation: rotation about the tool axis free at every waypoint.
        max_joint_step: largest change of any joint between consecutive waypoints, rad, in
            (0, pi] (a larger step would not constrain anything).
        deviation: largest distance of the TCP from the straight segment between two milling
            waypoints along the joint-space interpolation, m.
        axis_deviation: largest angle between the tool axis and the interpolated path axis, rad.
        samples: configurations kept per waypoint (free rotation x self-motion x branches).
        refine_iters: iterations of the continuous refinement of the whole path.
        feed_rate: TCP speed along the path, m/s (trajectory timing).
        velocity_scale: fraction of the URDF joint velocity limits used by the trajectory.
        stroke: drilling only: the feed stroke of every hole (default: none, entry point only).
        reconfiguration_cost: None (default): the fewest reconfigurations first, each where the
            objective suffers least; a number (the metric's cost units): the price of one
            reconfiguration, traded against the objective (e.g. drilling, where the tool retracts
            between holes anyway).
        retract: drilling only: how far above each hole's entry point (m, along the tool axis) the
            tool retracts before the transfer to the next hole (the stroke's approach start if
            that is higher); the approach/retract lines and the straight joint-space transfer
            between retract points are collision checked.
    """

    kind: Literal["milling", "drilling"] = "milling"
    waypoints: Annotated[Union[Annotated[list[WaypointSpec], Field(max_length=MAX_WAYPOINTS), Tag("List")],
                               Annotated[WaypointCSV, Tag("CSV")]],
                         Discriminator(lambda v: "CSV" if isinstance(v, (dict, WaypointCSV)) else "List")]
    free_rotation: bool = True
    max_joint_step: JointStep = 0.05
    deviation: PosFloat = 1e-4
    axis_deviation: PosFloat = 0.01
    samples: PathSamples = 24
    refine_iters: PathRefineIters = 15
    feed_rate: FeedRate = 0.01
    velocity_scale: VelocityScale = 1.0
    stroke: Stroke | None = None
    reconfiguration_cost: ReconfigurationCost = None
    retract: Retract = 0.01

    @model_validator(mode="after")
    def _check(self):
        if self.stroke is not None and self.kind != "drilling":
            raise ValueError("stroke applies to kind: drilling only (a milling path is continuous)")
        if isinstance(self.waypoints, list) and len(self.waypoints) < 2:
            raise ValueError(f"waypoints: a path needs at least 2 waypoints, got {len(self.waypoints)}")
        return self


class PathFileSpec(Spec):
    """A path file: robot, process, metric, obstacles, search (as a task file), path, objective."""

    robot: RobotSpec = RobotSpec()
    process: ProcessSpec
    metric: MetricSpec
    obstacles: list[ObstacleSpec] = []
    search: SearchSpec = SearchSpec()
    path: PathSpec
    objective: Literal["max", "mean"] = "max"
    compensate: CompensateSpec = CompensateSpec()


def read_waypoint_csv(path: str | Path, name: str = "path.waypoints.csv") -> tuple[np.ndarray, np.ndarray]:
    """Points (W, 3) m and axes (W, 3) from a CSV file with the columns ``x,y,z,ax,ay,az`` (in any
    order, named in the first non-comment line; lines starting with ``#`` and blank lines are
    skipped; spaces around values are ignored).

    Raises:
        FileFormatError: missing/unreadable file, wrong header, a bad number (line and column named),
            fewer than 2 rows.
    """
    p = Path(path)
    if not p.exists():
        raise FileFormatError(f"{name}: {p}: file not found")
    try:
        check_input_file(p, "waypoint file", max_bytes=MAX_CSV_BYTES)
        data = p.read_bytes()
        rows = list(csv.reader(io.StringIO(data.decode("utf-8"), newline="")))
    except StiffoptError as exc:
        raise FileFormatError(f"{name}: {exc}") from None
    except OSError as exc:
        raise FileFormatError(f"{name}: {p}: cannot read ({os_reason(exc)})") from None
    except UnicodeDecodeError:
        raise FileFormatError(f"{name}: {p}: not UTF-8 text (a CSV file with the header "
                              f"{','.join(CSV_COLUMNS)})") from None
    note_input(p, data)  # a study refuses to resume when the file changes
    rows = [(ln, r) for ln, r in enumerate(rows, start=1)
            if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    want = ",".join(CSV_COLUMNS)
    if not rows:
        raise FileFormatError(f"{name}: {p}: empty file (no header); expected the columns {want} (any order; "
                              "lines starting with # are comments)")
    head = [c.strip().lower() for c in rows[0][1]]
    missing = [c for c in CSV_COLUMNS if c not in head]
    extra = [c for c in head if c not in CSV_COLUMNS]
    dup = sorted({c for c in head if head.count(c) > 1})
    if missing or extra or dup:
        what = "; ".join(x for x in (f"missing {','.join(missing)}" if missing else "",
                                      f"unknown {','.join(repr(c) for c in extra)}" if extra else "",
                                      f"repeated {','.join(dup)}" if dup else "") if x)
        raise FileFormatError(f"{name}: {p}: header line {rows[0][0]} {','.join(head)!r}: {what}; expected the "
                              f"columns {want} (m, base frame; any order)")
    col = [head.index(c) for c in CSV_COLUMNS]
    body = rows[1:]
    if len(body) > MAX_WAYPOINTS:
        raise FileFormatError(f"{name}: {p}: {len(body)} waypoints; at most {MAX_WAYPOINTS}")
    data = np.empty((len(body), 6))
    for i, (ln, r) in enumerate(body):
        if len(r) != 6:
            raise FileFormatError(f"{name}: {p}: line {ln} has {len(r)} values; expected 6 ({','.join(head)})")
        for j, c in enumerate(col):
            try:
                v = float(r[c])
            except ValueError:
                v = float("nan")
            if not np.isfinite(v):
                raise FileFormatError(f"{name}: {p}: line {ln}, column {CSV_COLUMNS[j]}: {r[c].strip()!r} "
                                      "is not a finite number")
            data[i, j] = v
    lines = [ln for ln, _ in body]
    if data.shape[0] < 2:
        raise FileFormatError(f"{name}: {p}: a path needs at least 2 waypoints, got {data.shape[0]}")
    bad = np.flatnonzero(np.linalg.norm(data[:, 3:], axis=1) < 1e-12)
    if bad.size:
        raise FileFormatError(f"{name}: {p}: line {lines[bad[0]]}: axis (ax, ay, az) must be non-zero")
    return data[:, :3], data[:, 3:]


def read_waypoints(path: PathSpec, base_dir: str | Path | None, name: str = "path.waypoints.csv"
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Points (W, 3) m and unit tool axes (W, 3) of a path section (a CSV file resolved against
    ``base_dir``), in the frame the waypoints are given in."""
    wp = path.waypoints
    if isinstance(wp, WaypointCSV):
        P, A = read_waypoint_csv(resolve_path(wp.csv, base_dir), name)
    else:
        P = np.array([w.xyz for w in wp], float)
        A = np.array([w.axis for w in wp], float)
    return P, A / np.linalg.norm(A, axis=1, keepdims=True)


@dataclass
class PathSetup(TaskSetup):
    """The built objects of a path file: the task file's (robot, process, metric, obstacles,
    options), one :class:`~stiffopt.optimise.Task` per waypoint, the per-waypoint processes and
    the path settings."""

    processes: list
    path: PathSpec
    objective: str


@dataclass
class PathFile(ConfigFile[PathFileSpec]):
    """A validated path file and the folder its relative paths are resolved against
    (:meth:`load`, :meth:`from_dict`: :class:`~stiffopt.configfile.ConfigFile`)."""

    name: str = "path file"

    schema = PathFileSpec
    what = "path file"

    def waypoints(self) -> tuple[np.ndarray, np.ndarray]:
        """Points (W, 3) m and unit tool axes (W, 3), base frame."""
        return read_waypoints(self.spec.path, self.base_dir, f"{self.name}: path.waypoints.csv")

    def build(self, **search_overrides) -> PathSetup:
        """Build everything; the waypoints become the tasks of an equivalent task file.

        Raises:
            StiffoptError: one line prefixed with the file name and the field.
        """
        s = self.spec
        P, A = self.waypoints()
        try:
            tasks = waypoint_task_specs(P, A, s.path)
            tspec = TaskFileSpec(robot=s.robot, process=s.process, metric=s.metric, obstacles=s.obstacles,
                                 tasks=tasks, search=s.search, compensate=s.compensate)
        except ValidationError as exc:
            raise ConfigError(f"{self.name}: path.waypoints: {format_validation_error(exc, TaskFileSpec)}") from None
        except StiffoptError as exc:
            raise type(exc)(f"{self.name}: {exc}") from None
        setup = TaskFile(tspec, self.base_dir, self.source, self.name).build(**search_overrides)
        try:
            processes = waypoint_processes(s.path, setup.process, setup.metric, setup.robot) \
                or [setup.process] * len(P)
        except StiffoptError as exc:
            raise type(exc)(f"{self.name}: {exc}") from None
        return PathSetup(setup.robot, setup.process, setup.metric, setup.obstacles, setup.tasks,
                         setup.options, processes, s.path, s.objective)


def waypoint_task_specs(points: np.ndarray, axes: np.ndarray, path: PathSpec) -> list[TaskSpec]:
    """One task (schema of a task file's ``tasks``) per waypoint: points (W, 3) m and unit tool axes
    (W, 3) in the base frame; for milling the target x axis is the feed direction (path frame)."""
    d = np.linalg.norm(np.diff(points, axis=0), axis=1)
    if np.any(d < 1e-9):
        i = int(np.argmax(d < 1e-9))
        raise ConfigError(f"path.waypoints[{i + 1}] = {np.round(points[i + 1], 6).tolist()} m coincides with "
                          f"waypoint {i}; remove the duplicate (a {path.kind} path needs distinct consecutive points)")
    X = feed_directions(points, axes) if path.kind == "milling" else [None] * len(points)
    return [TaskSpec(name=f"waypoint {i}", xyz=tuple(points[i]), axis=tuple(axes[i]),
                     x_axis=None if X[i] is None else tuple(X[i]), free_rotation=path.free_rotation,
                     stroke=path.stroke) for i in range(len(points))]


def waypoint_processes(path: PathSpec, process, metric, robot) -> list:
    """The process of every waypoint: ``process``, with the tolerance kept and the wrench replaced
    where a waypoint gives its own ``wrench`` (checked against ``metric``)."""
    W = len(path.waypoints) if isinstance(path.waypoints, list) else None
    if W is None:
        return None  # filled by the caller from the CSV length
    out = [process] * W
    for i, w in enumerate(path.waypoints):
        if w.wrench is not None:
            where = f"path.waypoints[{i}].wrench"
            try:
                out[i] = Process(process.tolerance, wrench_from_spec(w.wrench, where))
                metric.check_compatible(robot, out[i])
            except StiffoptError as exc:
                raise type(exc)(f"{where}: {exc}") from None
    return out


def path_file_from_dict(data: Any, *, base_dir: str | Path = ".", name: str = "path file") -> PathFile:
    """Validate a mapping into a :class:`PathFile`; ``name`` prefixes error messages."""
    return PathFile.from_dict(data, base_dir=base_dir, name=name)


def load_path_file(path: str | Path) -> PathFile:
    """Read a path YAML file and validate it (errors: one line naming the file and the field)."""
    return PathFile.load(path)
