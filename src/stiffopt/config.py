"""Pydantic v2 schemas shared by task files and study files, and the task-file loader.

Every schema forbids unknown keys (``extra="forbid"``). Errors are one line naming the file, the
field path, the problem and, for unknown keys, close matches (difflib)::

    drill_hole.yaml: task.axs: unknown key; did you mean 'axis'? (valid: name, xyz, axis, ...)

A task file (see ``examples/drill_hole.yaml``)::

    robot: {name: iiwa14, tool: {xyz: [0, 0, 0.20]}}           # or urdf: PATH, tip: LINK
    process:                                                    # Process.from_spec form
      tolerance: {type: cylinder, radius: 0.5e-3, length: 5e-3}
      wrench: {type: fixed, force: [0, 0, -50]}
    metric: tolerance                                           # or {name: ..., params: {...}}
    obstacles:
      - {type: plane, name: floor}                              # half-space z < 0
    task:
      xyz: [0.55, 0.10, 0.25]                                   # entry point, m, base frame
      axis: [0, 0, -1]                                          # drill (tool z) direction
      free_rotation: true
    search: {seed: 0, starts: 160}

Several targets: ``tasks: [ {...}, {...} ]`` instead of ``task:``. Relative file paths (URDF,
compliance file, meshes) are resolved against the YAML file's folder.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (AfterValidator, BaseModel, ConfigDict, Field, RootModel, StrictInt, ValidationError, field_validator,
                      model_serializer, model_validator)

from . import load_robot
from .configfile import ConfigFile, Spec, format_validation_error, read_yaml_file, resolve_path
from .errors import ConfigError, StiffoptError, UnknownNameError, check_name
from .geometry import frame_from_z_axis, pose, pose_from_xyz_rpy, rotation_from_rpy
from .gravity import MountSpec, Payload, check_compensation
from .limits import check as check_limit
from .limits import raised as raised_limits
from .metrics import get_metric
from .optimise import Task
from .optimise.collision import Obstacle
from .optimise.options import SearchSpec
from .optimise.task import Stroke
from .process import Process
from .robot import PlaceholderComplianceWarning
from .stiffness import get_model

__all__ = [
    "ToolSpec",
    "RobotSpec",
    "StiffnessSpec",
    "ProcessSpec",
    "MetricSpec",
    "ObstacleSpec",
    "StrokeSpec",
    "TaskSpec",
    "SearchSpec",
    "LimitsSpec",
    "CompensateSpec",
    "TaskFileSpec",
    "TaskFile",
    "TaskSetup",
    "load_task_file",
    "task_file_from_dict",
    "format_validation_error",
]

Vec3 = tuple[float, float, float]
PosFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]


def _plain_name(value: str) -> str:
    return check_name(value, "")


#: a name shown in tables, reports and messages: printable characters only (no NUL, no control
#: or bidirectional-format character such as U+202E), at most 200 characters
Name = Annotated[str, Field(max_length=200), AfterValidator(_plain_name)]


# ---------------------------------------------------------------------- robot
class ToolSpec(Spec):
    """The TCP in the flange (tip) frame: ``xyz`` (m) and URDF ``rpy`` (rad), or a 4x4 ``matrix``."""

    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)
    matrix: tuple[tuple[float, float, float, float], ...] | None = None

    @model_validator(mode="after")
    def _one_form(self):
        if self.matrix is not None:
            if any(self.xyz) or any(self.rpy):
                raise ValueError("give either matrix or xyz/rpy, not both")
            M = np.asarray(self.matrix, float)
            if M.shape != (4, 4):
                raise ValueError(f"matrix must be 4x4, got {len(self.matrix)} rows")
            R = M[:3, :3]
            if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0 \
                    or not np.allclose(M[3], [0, 0, 0, 1]):
                raise ValueError("matrix is not a rigid transform (rotation block and last row [0 0 0 1])")
        return self

    def build(self) -> np.ndarray:
        """``T_flange_tcp`` (4, 4)."""
        if self.matrix is not None:
            return np.asarray(self.matrix, float)
        return pose_from_xyz_rpy(self.xyz, self.rpy)


class RobotSpec(Spec):
    """The robot: a registered ``name`` (``stiffopt robots``) or a description file ``urdf``
    (URDF, xacro or MJCF; see docs/robots.md), the chain (``base`` and ``tip`` links, ``locked``
    joint values), where meshes are (``package_dirs``, relative to the config file), ``xacro_args``,
    ``xacro_env`` (environment variables a xacro file may read; none by default), an ``srdf``
    (disabled collision pairs), the tool, and joint compliances (rad/(N m): a list in
    joint order, a mapping by joint name, a compliance file, or ``{assume: 1.0e-4}`` for a
    relative ranking only), the ``payload`` at the TCP (``{mass: kg, com: [x, y, z] m in the TCP
    frame, inertia: [ixx, ixy, ixz, iyy, iyz, izz] kg m^2}``) and the ``mount`` that sets gravity
    (``floor`` (default), ``ceiling``, ``wall``, ``{rpy: [r, p, y]}`` or ``{matrix: 4x4}``:
    ``T_world_base`` with world z up); see docs/user_guide.md, "Gravity sag and compensation"."""

    name: str = "iiwa14"
    urdf: str | None = None
    tip: str | None = None
    base: str | None = None
    locked: dict[str, float] = {}
    package_dirs: list[str] = []
    xacro_args: dict[str, str] = {}
    xacro_env: list[str] = []
    srdf: str | None = None
    tool: ToolSpec = ToolSpec()
    joint_compliance: list[float] | dict[str, float] | str | None = None
    payload: "Payload | None" = None
    mount: "MountSpec | None" = None
    stiffness: "StiffnessSpec" = Field(default_factory=lambda: StiffnessSpec.model_construct(model="vjm"))

    @model_validator(mode="after")
    def _assume_alone(self):
        jc = self.joint_compliance
        if isinstance(jc, dict) and "assume" in jc:
            if len(jc) != 1:
                raise ValueError("joint_compliance: 'assume' stands alone ({assume: 1.0e-4}), "
                                 "not next to joint names")
            if not jc["assume"] > 0:
                raise ValueError(f"joint_compliance.assume = {jc['assume']!r}; must be > 0 rad/(N m)")
        return self

    def build(self, base_dir: str | Path | None = None, package_dirs=(), geometry: bool | str = True):
        """The :class:`~stiffopt.Robot` (relative paths resolved against ``base_dir``; the
        ``package_dirs`` given here are searched before the config's own; ``geometry`` as in
        :meth:`~stiffopt.Robot.from_file`, e.g. ``"collision"``: no visual meshes)."""
        base = Path(base_dir) if base_dir is not None else None
        jc = self.joint_compliance
        if isinstance(jc, str):
            jc = resolve_path(jc, base)
        kw = dict(tip=self.tip, base=self.base, locked=dict(self.locked) or None,
                  package_dirs=[*package_dirs, *(resolve_path(d, base) for d in self.package_dirs)],
                  xacro_args=dict(self.xacro_args) or None,
                  xacro_env=list(self.xacro_env) or None,
                  srdf=resolve_path(self.srdf, base) if self.srdf else None,
                  geometry=None if geometry is True else geometry)
        source = resolve_path(self.urdf, base) if self.urdf is not None else self.name
        robot = load_robot(source, tool=self.tool.build(), joint_compliance=jc, **kw)
        spec = self.stiffness
        if spec.model != "vjm" or spec.params():
            robot = robot.with_stiffness_model(spec.build())
        if self.payload is not None:
            robot = robot.with_payload(self.payload)
        if self.mount is not None:
            robot = robot.with_mount(self.mount)
        return robot


class StiffnessSpec(BaseModel):
    """The stiffness model by registry name and its parameters (see docs/stiffness.md)::

        stiffness: {model: extended_vjm, tool: {diagonal: [...]}, links: {...}, base: {...}}

    The parameters are validated by the model's constructor (a bare string is the name)."""

    model_config = ConfigDict(extra="allow", frozen=True)
    model: str

    @model_validator(mode="before")
    @classmethod
    def _from_str(cls, v):
        return {"model": v} if isinstance(v, str) else v

    @model_validator(mode="after")
    def _valid(self):
        self.build()  # unknown names and bad parameters: a ConfigError (a ValueError) here
        return self

    @model_serializer(mode="wrap")
    def _dump(self, handler):
        # a model without parameters dumps as its bare name (as the field was before it took parameters)
        return self.model if not self.model_extra else handler(self)

    def params(self) -> dict[str, Any]:
        """The model's parameters (every key but ``model``)."""
        return dict(self.model_extra or {})

    def build(self):
        """The :class:`~stiffopt.stiffness.StiffnessModel` instance."""
        try:
            return get_model(self.model, **self.params())
        except UnknownNameError as exc:
            raise ConfigError(str(exc)) from None


RobotSpec.model_rebuild()  # StiffnessSpec is defined after it


class CompensateSpec(Spec):
    """Deflection compensation of exported joint commands (``compensate:`` in optimise, path and
    study configs): ``gravity`` (the arm's and the payload's weight; needs link inertials) and
    ``process`` (the process wrench's mean). The commanded joints ``q_command = q + C_q (g(q) -
    J^T F)`` (:func:`stiffopt.gravity.compensate`) are written next to the nominal ones."""

    gravity: bool = False
    process: bool = False

    @property
    def active(self) -> bool:
        return self.gravity or self.process


def stiffness_from_option(text: str):
    """The stiffness model of a CLI ``--stiffness`` value: a registered name (``vjm``,
    ``extended_vjm``) or a YAML file holding the ``stiffness`` section (``{model: NAME, ...}``)."""
    p = Path(text).expanduser()
    if p.suffix.lower() in (".yaml", ".yml") or p.is_file():
        data = read_yaml_file(p, "stiffness file")
        if isinstance(data, dict) and "stiffness" in data and "model" not in data:
            data = data["stiffness"]
        where = p.name
    else:
        data, where = text, "--stiffness"
    try:
        return StiffnessSpec.model_validate(data).build()
    except ValidationError as exc:
        raise ConfigError(f"{where}: {format_validation_error(exc, StiffnessSpec)}") from None


# ---------------------------------------------------------------------- process and metric
class ProcessSpec(RootModel[dict[str, Any]]):
    """A process mapping (``tolerance``, ``wrench``, or a plugin ``type``), validated by
    :meth:`stiffopt.process.Process.from_spec`; dumps back to the same mapping."""

    @model_validator(mode="after")
    def _valid(self):
        Process.from_spec(self.root, "process")  # ConfigError is a ValueError: pydantic reports it
        return self

    def build(self):
        """The :class:`~stiffopt.process.Process`."""
        return Process.from_spec(self.root, "process")


class MetricSpec(Spec):
    """A metric by registry ``name`` with constructor ``params`` (a bare string is the name)."""

    name: Name
    params: dict[str, Any] = {}

    @model_validator(mode="before")
    @classmethod
    def _from_str(cls, v):
        return {"name": v} if isinstance(v, str) else v

    def build(self):
        """The metric instance (``stiffopt.metrics.get_metric``)."""
        return get_metric(self.name, **self.params)


# ---------------------------------------------------------------------- obstacles
class ObstacleSpec(Spec):
    """An obstacle in the base frame (or, inside a study workpiece, the vice frame).

    ``type``: ``box`` (``size`` = full extents, m), ``sphere`` (``radius``), ``cylinder``
    (``radius``, ``length``, along its z), ``plane`` (the half-space below the plane through
    ``xyz`` with outward ``normal``, default +z), ``mesh`` (``file`` STL/OBJ/PLY, ``scale``).
    Pose: ``xyz`` (m), ``rpy`` (rad). ``ignore``: links (or ``tool``) not checked against it.
    """

    type: Literal["box", "sphere", "cylinder", "plane", "mesh"]
    name: Name | None = None
    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)
    size: tuple[PosFloat, PosFloat, PosFloat] | None = None
    radius: PosFloat | None = None
    length: PosFloat | None = None
    normal: Vec3 | None = None
    file: str | None = None
    scale: PosFloat = 1.0
    ignore: list[str] = []

    @model_validator(mode="after")
    def _fields_for_type(self):
        need = {"box": ["size"], "sphere": ["radius"], "cylinder": ["radius", "length"],
                "plane": [], "mesh": ["file"]}[self.type]
        for k in need:
            if getattr(self, k) is None:
                raise ValueError(f"a {self.type} obstacle needs '{k}'")
        allowed = set(need) | {"type", "name", "xyz", "rpy", "ignore"} | \
            ({"normal"} if self.type == "plane" else set()) | ({"scale"} if self.type == "mesh" else set())
        # a field set to its default is harmless (e.g. a dumped-and-reloaded mapping)
        extra = [k for k in self.model_fields_set
                 if k not in allowed and getattr(self, k) != type(self).model_fields[k].default]
        if extra:
            raise ValueError(f"'{extra[0]}' does not apply to a {self.type} obstacle "
                             f"(valid: {', '.join(sorted(allowed))})")
        if self.normal is not None and sum(c * c for c in self.normal) < 1e-24:
            raise ValueError("normal must be non-zero")
        return self

    def build(self, base_dir: str | Path | None = None, T_base_frame: np.ndarray | None = None):
        """The :class:`~stiffopt.optimise.collision.Obstacle` (pose composed with ``T_base_frame``)."""
        T_f = np.eye(4) if T_base_frame is None else np.asarray(T_base_frame, float)
        nm = self.name or self.type
        kw = {"name": nm, "ignore": tuple(self.ignore)}
        if self.type == "plane":
            n = np.asarray(self.normal or (0.0, 0.0, 1.0), float)
            return Obstacle("plane", T_f @ pose(frame_from_z_axis(n), np.asarray(self.xyz, float)), **kw)
        T = T_f @ pose_from_xyz_rpy(self.xyz, self.rpy)
        if self.type == "box":
            return Obstacle.box(self.size, T, **kw)
        if self.type == "sphere":
            return Obstacle("sphere", T, radius=self.radius, **kw)
        if self.type == "cylinder":
            return Obstacle.cylinder(self.radius, self.length, T, **kw)
        base = Path(base_dir) if base_dir is not None else None
        kw["name"] = self.name or Path(self.file).stem
        return Obstacle.mesh(resolve_path(self.file, base), T, scale=self.scale, **kw)


# ---------------------------------------------------------------------- tasks
#: the ``stroke:`` schema is the feed stroke itself (:class:`stiffopt.optimise.Stroke`)
StrokeSpec = Stroke


class TaskSpec(Spec):
    """A target: entry point ``xyz`` (m, base frame) and either the tool ``axis`` (tool z; with an
    optional ``x_axis`` hint) or a full orientation ``rpy`` (rad); free directions; a stroke."""

    name: Name = ""
    xyz: Vec3
    axis: Vec3 | None = None
    x_axis: Vec3 | None = None
    rpy: Vec3 | None = None
    free_rotation: bool = True
    axial_offset: tuple[float, float] = (0.0, 0.0)
    allowed_rotations: list[float] | None = None
    stroke: StrokeSpec | None = None

    @model_validator(mode="after")
    def _orientation(self):
        if (self.axis is None) == (self.rpy is None):
            raise ValueError("give the tool direction as either 'axis' or 'rpy' (exactly one)")
        if self.axis is not None and sum(c * c for c in self.axis) < 1e-24:
            raise ValueError("axis must be non-zero")
        if self.x_axis is not None and self.axis is None:
            raise ValueError("x_axis is a hint for 'axis'; with 'rpy' the orientation is already complete")
        self.build()  # the Task's own checks (axial_offset, allowed_rotations; an InputError is a ValueError)
        return self

    def build(self):
        """The :class:`~stiffopt.optimise.Task`."""
        R = frame_from_z_axis(self.axis, self.x_axis) if self.axis is not None else rotation_from_rpy(self.rpy)
        return Task(pose(R, np.asarray(self.xyz, float)), free_rotation=self.free_rotation,
                    axial_offset=tuple(self.axial_offset),
                    allowed_rotations=tuple(self.allowed_rotations) if self.allowed_rotations else None,
                    stroke=self.stroke, name=self.name)


class LimitsSpec(Spec):
    """Raised resource limits (:mod:`stiffopt.limits`): ``targets``, ``starts``, ``stroke_steps``,
    ``bootstrap``, ``workers``, ``joints``, ``description_mib``, ``xacro_seconds``, ``xacro_mib``;
    a size beyond its limit is refused before any work."""

    targets: Annotated[StrictInt, Field(ge=1)] | None = None
    starts: Annotated[StrictInt, Field(ge=1)] | None = None
    stroke_steps: Annotated[StrictInt, Field(ge=1)] | None = None
    bootstrap: Annotated[StrictInt, Field(ge=1)] | None = None
    workers: Annotated[StrictInt, Field(ge=1)] | None = None
    joints: Annotated[StrictInt, Field(ge=1)] | None = None
    description_mib: Annotated[StrictInt, Field(ge=1)] | None = None
    xacro_seconds: Annotated[StrictInt, Field(ge=1)] | None = None
    xacro_mib: Annotated[StrictInt, Field(ge=1)] | None = None

    def active(self):
        """A context manager applying these limits (:func:`stiffopt.limits.raised`)."""
        return raised_limits(**{k: v for k, v in self.model_dump().items() if v is not None})


def stroke_steps(stroke: "StrokeSpec | None") -> float:
    """Waypoints of a feed stroke (float: may be huge), without building it."""
    if stroke is None:
        return 0.0
    return (stroke.approach + stroke.depth + stroke.exit) / stroke.step + 2


def check_search_limits(search: "SearchSpec", strokes, where: str = "") -> None:
    """Refuse ``search.starts`` and stroke waypoint counts beyond :mod:`stiffopt.limits`."""
    check_limit("starts", search.starts, f"{where}search.starts")
    for name, st in strokes:
        check_limit("stroke_steps", stroke_steps(st), f"{name}: stroke waypoints")


class TaskFileSpec(Spec):
    """A task file: robot, process, metric, obstacles, one ``task`` or several ``tasks``, search."""

    robot: RobotSpec = RobotSpec()
    process: ProcessSpec
    metric: MetricSpec
    obstacles: list[ObstacleSpec] = []
    task: TaskSpec | None = None
    tasks: list[TaskSpec] | None = None
    search: SearchSpec = SearchSpec()
    limits: LimitsSpec = LimitsSpec()
    compensate: CompensateSpec = CompensateSpec()

    @model_validator(mode="after")
    def _one_task_key(self):
        if (self.task is None) == (self.tasks is None):
            raise ValueError("give either 'task' (one target) or 'tasks' (a list), exactly one")
        if self.tasks is not None and not self.tasks:
            raise ValueError("'tasks' is empty")
        specs = [("task", self.task)] if self.task is not None else \
            [(f"tasks[{i}]", t) for i, t in enumerate(self.tasks)]
        with self.limits.active():  # LimitError is a ValueError: one line via pydantic
            check_search_limits(self.search, [(n, t.stroke) for n, t in specs if t.stroke])
        return self


@dataclass
class TaskSetup:
    """The built objects of a task file."""

    robot: Any
    process: Any
    metric: Any
    obstacles: list
    tasks: list
    options: Any


@dataclass
class TaskFile(ConfigFile[TaskFileSpec]):
    """A validated task file and the folder its relative paths are resolved against
    (:meth:`load`, :meth:`from_dict`: :class:`~stiffopt.configfile.ConfigFile`)."""

    name: str = "task file"

    schema = TaskFileSpec
    what = "task file"

    def build(self, *, geometry: bool | str = True, **search_overrides) -> TaskSetup:
        """Build robot, process, metric, obstacles, tasks and search options (``geometry``:
        ``"collision"`` reads no visual meshes, see :meth:`~stiffopt.Robot.from_file`).

        Raises:
            StiffoptError: one line prefixed with the file name and the field (e.g. an unknown
                metric name, a missing URDF or mesh file).
        """
        s = self.spec

        def wrap(where, fn):
            try:
                return fn()
            except StiffoptError as exc:
                raise type(exc)(f"{self.name}: {where}: {exc}") from None

        with warnings.catch_warnings():  # refused on the next line, with the error that says it
            warnings.simplefilter("ignore", PlaceholderComplianceWarning)
            with s.limits.active():  # limits: {joints: N, xacro_seconds: N, ...} apply to the robot
                robot = wrap("robot", lambda: s.robot.build(self.base_dir, geometry=geometry))
        wrap("robot", robot.require_known_compliance)
        process = wrap("process", s.process.build)
        metric = wrap("metric", s.metric.build)
        wrap("metric", lambda: metric.check_compatible(robot, process))
        obstacles = [wrap(f"obstacles[{i}]", lambda o=o: o.build(self.base_dir)) for i, o in enumerate(s.obstacles)]
        specs = [s.task] if s.task is not None else list(s.tasks)
        where = (lambda i: "task") if s.task is not None else (lambda i: f"tasks[{i}]")
        tasks = [wrap(where(i), t.build) for i, t in enumerate(specs)]
        if s.compensate.active:
            wrap("compensate", lambda: check_compensation(robot, s.compensate.gravity, s.compensate.process,
                                                          process, "compensate"))
        options = wrap("search", lambda: s.search.build(base_dir=self.base_dir, **search_overrides))
        return TaskSetup(robot, process, metric, obstacles, tasks, options)


def task_file_from_dict(data: Any, *, base_dir: str | Path = ".", name: str = "task file") -> TaskFile:
    """Validate a mapping into a :class:`TaskFile`; ``name`` prefixes error messages."""
    return TaskFile.from_dict(data, base_dir=base_dir, name=name)


def load_task_file(path: str | Path) -> TaskFile:
    """Read a task YAML file (``yaml.safe_load``) and validate it.

    Raises:
        FileFormatError: missing, empty, binary or malformed YAML.
        ConfigError: schema violations (one line with the field path and suggestions).
    """
    return TaskFile.load(path)
