"""The study YAML schema (pydantic v2, ``extra="forbid"``) and its loader.

A study names a robot and tool, a process (tolerance, wrench), one or more metrics (the first is the
primary one: it decides ``reached``/``best_metric``/``worst_metric`` and the recommended placement),
obstacles, search options and one or more target sources::

    name: drilling
    seed: 0
    robot: {name: iiwa14, tool: {xyz: [0, 0, 0.20]}}
    process:
      tolerance: {type: cylinder, radius: 0.5e-3, length: 5e-3}
      wrench: {type: gaussian, mean: [0, 0, -50, 0, 0, 0], std: [0, 0, 5, 0, 0, 0]}
    metrics: [tolerance, axial_compliance]
    obstacles: [{type: box, name: table, size: [2, 2, 0.05], xyz: [0, 0, -0.025]}]
    targets:
      - type: workpiece
        holes: {count: 5, spacing: 0.008}
        positions: {x: {start: 0.3, stop: 0.9, step: 0.2}, y: [0, 0.3], z: 0.0}
        orientations:
          - {name: horizontal, xyz: [0, 0, 0.10]}
        obstacles: [{type: box, name: vice, size: [0.15, 0.1, 0.09], xyz: [0, 0, -0.05]}]

Target sources (``type``): ``list`` (explicit poses), ``grid`` (positions x orientations),
``mesh`` (points sampled on an STL/OBJ surface, tool axis into the surface), ``workpiece`` (holes
of a workpiece in a vice placed over a grid of table positions and a set of orientations; the
vice's own obstacles move with it). Files are resolved relative to the config file.

Errors are one line with the field path, e.g. ``drilling.yaml: targets[0].positons: unknown key;
did you mean 'positions'?``.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Union

from pydantic import Field, PlainValidator, SerializeAsAny, StrictInt, field_validator, model_validator

from ..limits import check as check_limit
# robot/process/metric/obstacle/search schemas are shared with task files
from ..config import (CompensateSpec, LimitsSpec, MetricSpec, Name, ObstacleSpec, ProcessSpec, RobotSpec, SearchSpec,
                      check_search_limits)
from ..configfile import ConfigFile, Spec, format_validation_error
from ..errors import FileFormatError, InputError
from ..optimise.task import Stroke
from ..path.spec import (FeedRate, JointStep, PathRefineIters, PathSamples, PathSpec, ReconfigurationCost, Retract,
                         VelocityScale)
from .target_source import target_types, validate_target_source

__all__ = ["StudySpec", "Study", "load_study", "study_from_dict", "format_validation_error"]

Vec3 = tuple[float, float, float]


def _metric_from_str(v: Any) -> Any:
    return {"name": v} if isinstance(v, str) else v


# ---------------------------------------------------------------------- target sources
class Range(Spec):
    """Evenly spaced values ``start, start+step, ...`` up to and including ``stop``."""

    start: float
    stop: float
    step: Annotated[float, Field(gt=0)]


Axis = Union[float, list[float], Range]


def _check_rotation(spec):
    if spec.z_axis is not None and any(spec.rpy):
        raise ValueError("give either rpy or z_axis, not both")
    if spec.z_axis is not None and sum(c * c for c in spec.z_axis) < 1e-24:
        raise ValueError("z_axis must be non-zero")
    return spec


class PoseSpec(Spec):
    """A pose: position ``xyz`` (m) and either URDF ``rpy`` (rad) or the tool axis ``z_axis``
    (optionally ``x_axis`` as a hint for the free rotation's start)."""

    name: Name | None = None
    xyz: Vec3
    rpy: Vec3 = (0.0, 0.0, 0.0)
    z_axis: Vec3 | None = None
    x_axis: Vec3 | None = None

    @model_validator(mode="after")
    def _one_rotation(self):
        return _check_rotation(self)


class OrientationSpec(Spec):
    """An orientation: ``rpy`` (rad) or ``z_axis``; for workpieces also the vice frame offset ``xyz``
    (m) from the table position (e.g. the height of the blank's top face)."""

    name: Name | None = None
    rpy: Vec3 = (0.0, 0.0, 0.0)
    z_axis: Vec3 | None = None
    x_axis: Vec3 | None = None
    xyz: Vec3 = (0.0, 0.0, 0.0)

    @model_validator(mode="after")
    def _one_rotation(self):
        return _check_rotation(self)


class ListTargets(Spec):
    type: Literal["list"]
    poses: list[PoseSpec]


class GridTargets(Spec):
    type: Literal["grid"]
    x: Axis
    y: Axis
    z: Axis = 0.0
    orientations: list[OrientationSpec] = [OrientationSpec(rpy=(3.141592653589793, 0.0, 0.0))]
    min_distance: Annotated[float, Field(ge=0)] | None = None
    max_distance: Annotated[float, Field(gt=0)] | None = None


class MeshTargets(Spec):
    type: Literal["mesh"]
    file: str
    count: Annotated[StrictInt, Field(ge=1, le=100000)]
    seed: StrictInt = 0
    scale: Annotated[float, Field(gt=0)] = 1.0
    pose: PoseSpec = PoseSpec(xyz=(0.0, 0.0, 0.0))


class HoleRow(Spec):
    """``count`` holes spaced ``spacing`` (m) along the workpiece ``axis``, centred on ``offset``."""

    count: Annotated[StrictInt, Field(ge=1, le=1000)]
    spacing: Annotated[float, Field(ge=0)]
    axis: Literal["x", "y"] = "x"
    offset: Vec3 = (0.0, 0.0, 0.0)


class Positions(Spec):
    """Table positions of the vice: a grid ``x`` x ``y`` at height ``z`` (m, base frame), kept when
    their distance to the base origin is within ``[min_distance, max_distance]``."""

    x: Axis
    y: Axis
    z: float = 0.0
    min_distance: Annotated[float, Field(ge=0)] | None = None
    max_distance: Annotated[float, Field(gt=0)] | None = None


class WorkpieceTargets(Spec):
    """A workpiece in a vice: hole entry points in the vice frame (vice z = outward normal of the
    drilled face; the tool drills along -z), the vice on ``positions`` x ``orientations``.
    ``obstacles`` are in the vice frame and move with it."""

    type: Literal["workpiece"]
    name: Name = "workpiece"
    holes: HoleRow | list[Vec3]
    positions: Positions
    orientations: list[OrientationSpec]
    obstacles: list[ObstacleSpec] = []


class PathTargets(Spec):
    """A toolpath on a workpiece (a hole pattern or a contour, ``docs/path.md``) placed like a
    workpiece: the ``path`` section of a path file with its waypoints (``xyz``, tool ``axis``) in
    the workpiece frame, the frame on ``positions`` x ``orientations``, ``obstacles`` moving with
    it. One target per placement (at the first waypoint), valued by the path ``objective``."""

    type: Literal["path"]
    name: Name = "path"
    path: PathSpec
    objective: Literal["max", "mean"] = "max"
    positions: Positions
    orientations: list[OrientationSpec]
    obstacles: list[ObstacleSpec] = []


# a `targets:` entry: the model its `type` names in the registry of target sources (entry-point
# group stiffopt.target_sources: these five built-ins and plugins; study/target_source.py)
# (the JSON schema is the built-ins' discriminated union, as before the registry: plugins add their own)
_BuiltinTargets = Annotated[Union[ListTargets, GridTargets, MeshTargets, WorkpieceTargets, PathTargets],
                            Field(discriminator="type")]
TargetSource = Annotated[_BuiltinTargets,
                         PlainValidator(validate_target_source, json_schema_input_type=_BuiltinTargets),
                         SerializeAsAny()]


TARGET_TYPES = ("list", "grid", "mesh", "workpiece", "path")  # the built-in `type` tags (target_types(): all)


class TableSpec(Spec):
    """The table outline drawn in the reports (top view), m, base frame."""

    xy_min: tuple[float, float]
    xy_max: tuple[float, float]


class SeedingSpec(Spec):
    """Neighbour seeding (reach's optimisation step): re-optimise every target from the best
    configurations of the targets within ``radius`` (m) of it; keep what improves. ``metrics``:
    re-optimise the ``primary`` metric only (default) or ``all`` (with ``compare: optimise``)."""

    enabled: bool = False
    radius: Annotated[float, Field(gt=0)] = 0.3
    max_neighbours: Annotated[StrictInt, Field(ge=1)] = 4
    metrics: Literal["primary", "all"] = "primary"


class TaskOptions(Spec):
    """How every target is treated: ``free_rotation`` about the tool axis (drilling), and an
    optional feed ``stroke`` (:class:`stiffopt.optimise.Stroke`: depth, approach, exit, step,
    aggregate) followed from each solution by continuous IK; the stroke's metric then ranks them.
    ``home_q``: the robot's home configuration (rad, URDF joint order; default the zero
    configuration, clipped into the joint limits): the report's *naive* configuration of a hole is
    the IK solution nearest to it (``docs/study.md``, :mod:`stiffopt.optimise.nearest`)."""

    free_rotation: bool = True
    stroke: Stroke | None = None
    home_q: Annotated[list[float], Field(min_length=1, max_length=64)] | None = None


class ProgramSpec(Spec):
    """The recommended placement's holes as one ``stiffopt path`` drilling program, written to
    ``OUT/recommended/`` (``docs/study.md``, ``docs/path.md``): ``max_joint_step`` (rad, every
    joint, between consecutive holes and along the transfer), ``retract`` (m above each hole the
    tool retracts to), ``feed_rate`` (m/s TCP speed), ``velocity_scale`` (fraction of the URDF
    joint velocity limits), ``samples`` and ``refine_iters`` (the path optimiser's), and
    ``reconfiguration_cost`` (None: the fewest reconfigurations first). ``enabled: false`` skips it."""

    enabled: bool = True
    max_joint_step: JointStep = 0.2
    retract: Retract = 0.01
    feed_rate: FeedRate = 0.05
    velocity_scale: VelocityScale = 1.0
    samples: PathSamples = 24
    refine_iters: PathRefineIters = 15
    reconfiguration_cost: ReconfigurationCost = None


#: the margins every optimum of a study keeps unless its ``search:`` says otherwise (search
#: constraints, thesis 7.7: an optimum on a joint limit, at a singularity or touching an obstacle
#: leaves the motion planner no room): 5 deg from every joint limit (``search.limit_margin``, rad),
#: task-Jacobian smallest singular value 0.02 (``search.singularity_margin``), 5 mm clearance
#: (``search.clearance``, m). Why these values: docs/study.md, "Margins".
STUDY_MARGINS = {"limit_margin": 0.08726646259971647, "singularity_margin": 0.02, "clearance": 0.005}


class PlacementToleranceSpec(Spec):
    """How far a bolted vice (or any placement frame) may really sit from where it was planned:
    ``xyz`` (m) on each base axis and ``rpy_deg`` (deg) about each base axis through the frame's
    origin, as +- half-widths. A number alone is ``xyz`` (m)."""

    xyz: Annotated[float, Field(ge=0, le=0.5)] = 0.005
    rpy_deg: Annotated[float, Field(ge=0, le=30)] = 1.0


class RobustSpec(Spec):
    """The misplacement test of the leading placements (``docs/study.md``, "Robust"): ``samples``
    seeded misplacements within ``placement_tolerance`` per placement, every hole re-optimised at
    each (warm-started from the nominal optima, ``starts`` random starts more, ``refine`` kept);
    ``candidates`` placements (best nominal first) are tested, more (up to ``max_candidates``)
    while none of them is robustly within."""

    samples: Annotated[int, Field(ge=1, le=4096)] = 16
    candidates: Annotated[int, Field(ge=1, le=10000)] = 8
    max_candidates: Annotated[int, Field(ge=1, le=10000)] = 64
    starts: Annotated[int, Field(ge=1)] = 16
    refine: Annotated[int, Field(ge=1)] = 2


class PlacementRefineSpec(Spec):
    """Continuous refinement of the vice pose around the best ``cells`` robust grid placements:
    ``x, y`` within ``+- xy_range`` (m; default half the grid step) and the table outline, ``z``
    raised by ``0..z_range`` (m, a riser), yaw within ``+- yaw_range_deg``; objective the robust
    value (every evaluation re-optimises the holes at every misplacement sample); scipy's
    derivative-free ``method`` with at most ``max_evaluations`` evaluations per cell. Off by
    default (it costs ``cells x max_evaluations x (samples + 1) x holes`` re-optimisations: about
    0.3x the main job's CPU time); turning it on and running the study again resumes and computes
    only the refinement."""

    enabled: bool = False
    cells: Annotated[int, Field(ge=1, le=100)] = 1
    max_evaluations: Annotated[int, Field(ge=1, le=10000)] = 16
    method: Literal["Nelder-Mead", "Powell", "COBYLA"] = "Nelder-Mead"
    xy_range: Annotated[float, Field(ge=0)] | None = None
    z_range: Annotated[float, Field(ge=0)] = 0.0
    yaw_range_deg: Annotated[float, Field(ge=0, le=180)] = 10.0


#: study keys that only change the recommendation, not any target's result: left out of the
#: store's config hash (editing them resumes), kept in the store's ``recommend`` metadata
RECOMMEND_KEYS = ("placement_tolerance", "robust", "refine_placement", "program")


class StudySpec(Spec):
    """A whole study (see the module docstring). ``placement_tolerance``: how far a workpiece may
    really sit from its planned placement (:class:`PlacementToleranceSpec`); ``robust``: the
    misplacement test of the leading placements; ``refine_placement``: the continuous vice-pose
    refinement; ``required_probability``: the level P(m^2 <= 1) must reach for a verdict "within".
    The search's ``limit_margin``, ``singularity_margin`` and ``clearance`` default to
    :data:`STUDY_MARGINS` in a study: they are the margins every reported optimum keeps."""

    name: Name = "study"
    seed: Annotated[StrictInt, Field(ge=0, le=2**32 - 1)] = 0
    robot: RobotSpec = RobotSpec()
    process: ProcessSpec
    metrics: Annotated[list[Annotated[MetricSpec, Field()]], Field(min_length=1)]
    compare: Literal["optimise", "evaluate"] = "optimise"
    aggregate: Literal["worst", "mean"] = "worst"
    obstacles: list[ObstacleSpec] = []
    task: TaskOptions = TaskOptions()
    search: SearchSpec = SearchSpec()
    targets: Annotated[list[TargetSource], Field(min_length=1)]
    table: TableSpec | None = None
    neighbour_seeding: SeedingSpec = SeedingSpec()
    placement_tolerance: PlacementToleranceSpec = PlacementToleranceSpec()
    robust: RobustSpec = RobustSpec()
    refine_placement: PlacementRefineSpec = PlacementRefineSpec()
    required_probability: Annotated[float, Field(gt=0, lt=1)] = 0.95
    limits: LimitsSpec = LimitsSpec()
    program: ProgramSpec = ProgramSpec()
    compensate: CompensateSpec = CompensateSpec()

    @model_validator(mode="before")
    @classmethod
    def _study_defaults(cls, data):
        # a study never stops at one singular target: unless the file says otherwise, such a
        # target is unreachable (SearchSpec's own default is to raise)
        if isinstance(data, dict):
            if "recommend_margins" in data:
                raise ValueError("recommend_margins: removed; the margins a recommendation keeps are "
                                 "the search's constraints: set search.limit_margin (rad), "
                                 "search.singularity_margin and search.clearance (m)")
            search = data.get("search")
            if search is None or isinstance(search, dict):
                search = {**(search or {})}
                search.setdefault("on_singular", "unreachable")
                for k, v in STUDY_MARGINS.items():  # the study's margins (see STUDY_MARGINS)
                    search.setdefault(k, v)
                data = {**data, "search": search}
            tol = data.get("placement_tolerance")
            if isinstance(tol, (int, float)) and not isinstance(tol, bool):
                data = {**data, "placement_tolerance": {"xyz": tol}}
        return data

    @field_validator("metrics", mode="before")
    @classmethod
    def _metric_names(cls, v):
        return [_metric_from_str(m) for m in v] if isinstance(v, list) else v

    @model_validator(mode="after")
    def _checks(self):
        names = [m.name for m in self.metrics]
        dup = next((n for n in names if names.count(n) > 1), None)
        if dup is not None:
            raise ValueError(f"metrics: {dup!r} is listed twice")
        if "seed" in getattr(self.search, "model_fields_set", ()):
            raise ValueError("search.seed: not used in a study; each target's seed is derived from "
                             "the study's top-level 'seed'")
        with self.limits.active():  # sizes refused before anything is allocated
            check_limit("targets", count_targets(self.targets), "targets: the study's target count")
            check_search_limits(self.search, [("task", self.task.stroke)] if self.task.stroke else [])
        return self


def _axis_count(spec) -> float:
    if isinstance(spec, (int, float)):
        return 1.0
    if isinstance(spec, (list, tuple)):
        return float(len(spec))
    n = (float(spec.stop) - float(spec.start)) / float(spec.step)  # may be inf (step 5e-324)
    return max(math.floor(n + 1e-9) + 1.0, 0.0) if math.isfinite(n) else math.inf


def count_targets(sources) -> float:
    """The number of targets the sources generate, computed without generating them (float:
    it may be astronomically large)."""
    total = 0.0
    for t in sources:
        if t.type == "list":
            total += len(t.poses)
        elif t.type == "grid":
            total += _axis_count(t.x) * _axis_count(t.y) * _axis_count(t.z) * len(t.orientations)
        elif t.type == "mesh":
            total += t.count
        elif t.type == "workpiece":
            holes = t.holes.count if isinstance(t.holes, HoleRow) else len(t.holes)
            total += holes * _axis_count(t.positions.x) * _axis_count(t.positions.y) * len(t.orientations)
        elif t.type == "path":  # one target per placement
            total += _axis_count(t.positions.x) * _axis_count(t.positions.y) * len(t.orientations)
    return total


@dataclass(eq=False)
class Study(ConfigFile[StudySpec]):
    """A validated study config with the folder its relative paths are resolved against
    (:meth:`load`, :meth:`from_dict`: :class:`~stiffopt.configfile.ConfigFile`).

    Attributes:
        spec: the :class:`StudySpec`.
        base_dir: the config file's folder.
        source: the config file path (or ``None``).
        name: the prefix of error messages (the file name).
    """

    name: str = "study"

    schema = StudySpec
    what = "study config"
    union_tags = staticmethod(target_types)  # the built-ins and installed target-source plugins
    union_kind = "target type"

    # a study is one object, compared and hashed by identity (as before it was a dataclass)
    __eq__ = object.__eq__
    __hash__ = object.__hash__

    @classmethod
    def from_dict(cls, data: Any, *, base_dir: str | Path = ".", name: str | None = "study") -> "Study":
        """Validate a mapping; ``name`` prefixes error messages. (A normalised config, see
        :meth:`normalised`, is accepted too: its ``_files`` hashes are dropped.)"""
        if isinstance(data, dict) and "_files" in data:
            data = {k: v for k, v in data.items() if k != "_files"}
        return super().from_dict(data, base_dir=base_dir, name=name)

    @property
    def metric_names(self) -> list[str]:
        return [m.name for m in self.spec.metrics]

    def with_seed(self, seed: int) -> "Study":
        """The same study with another seed (0 <= seed < 2^32: larger seeds would alias smaller
        ones).

        Raises:
            InputError: a seed outside [0, 2^32).
        """
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
            raise InputError(f"--seed {str(seed)[:40]}: must be an integer in 0..{2**32 - 1}")
        return Study(self.spec.model_copy(update={"seed": int(seed)}), self.base_dir, self.source, self.name)

    def normalised(self) -> dict[str, Any]:
        """The config as plain JSON data in canonical form: values equal to their defaults left out
        (so an explicit default and an omitted key hash alike), plus ``_files``: the SHA-256 of
        every mesh file (so that the store's config hash changes when a mesh changes)."""
        data = self.spec.model_dump(mode="json", exclude_defaults=True)
        # kept explicitly: their study defaults differ from SearchSpec's (see _study_defaults)
        data.setdefault("search", {})["on_singular"] = self.spec.search.on_singular
        for k in STUDY_MARGINS:
            data["search"][k] = getattr(self.spec.search, k)
        for k in RECOMMEND_KEYS:  # the recommendation's settings: not part of a target's result
            data.pop(k, None)
        files = {}
        for t in self.spec.targets:
            if t.type == "mesh":
                p = Path(t.file)
                p = p if p.is_absolute() else self.base_dir / p
                try:
                    files[t.file] = hashlib.sha256(p.read_bytes()).hexdigest()
                except OSError:
                    raise FileFormatError(f"targets mesh file: {str(p)!r} does not exist") from None
        data["_files"] = files
        return data

    def recommend_settings(self) -> dict[str, Any]:
        """The settings that only change the recommendation (:data:`RECOMMEND_KEYS`), as JSON data
        with their defaults."""
        return {k: getattr(self.spec, k).model_dump(mode="json") for k in RECOMMEND_KEYS}

    def config_json(self) -> str:
        """Canonical JSON of :meth:`normalised` (sorted keys): what the store hashes."""
        return json.dumps(self.normalised(), sort_keys=True, separators=(",", ":"))

    def targets(self):
        from .targets import generate_targets

        return generate_targets(self.spec.targets, self.base_dir)


def study_from_dict(data: Any, *, base_dir: str | Path = ".", name: str = "study") -> Study:
    """Validate a mapping into a :class:`Study`; ``name`` prefixes error messages. (A normalised
    config, see :meth:`Study.normalised`, is accepted too: its ``_files`` hashes are dropped.)"""
    return Study.from_dict(data, base_dir=base_dir, name=name)


def load_study(path: str | Path) -> Study:
    """Read a study YAML file (``yaml.safe_load``) and validate it.

    Raises:
        FileFormatError: missing, empty, binary or malformed YAML.
        ConfigError: schema violations (one line with the field path and suggestions).
    """
    return Study.load(path)
