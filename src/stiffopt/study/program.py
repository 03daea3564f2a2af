"""The recommended placement's holes as one program the robot can run: ``OUT/recommended/``.

Per hole, the study stores the best configuration found for that hole alone; consecutive holes'
optima may sit on different IK branches (the main job's joint 3 jumps by 180 deg from hole to
hole), which no robot program can follow. :func:`program_for_placement` plans the holes of one
placement as a single ``stiffopt path`` drilling sequence (:func:`stiffopt.path.plan_path`,
``docs/path.md``): per hole the approach down the drill axis from the retract point, the feed
stroke and the retract, and between holes a straight joint-space transfer, every joint moving at
most ``program.max_joint_step`` rad from one hole to the next. It uses the study's robot, tool,
process, primary metric, task (free rotation, stroke), search options (margins, clearance) and
obstacles with the placement's own (the vice) moved with it, so every hole keeps the study's
rules; holes are drilled in hole-index order.

:func:`write_program` writes the path exports (:func:`stiffopt.path.export.write_path_outputs`:
``trajectory.csv``, ``joint_trajectory.yaml`` (ROS ``trajectory_msgs/JointTrajectory``),
``path_result.json`` for ``stiffopt view OUT/recommended``, two figures) into the results folder's
``recommended/`` through :mod:`stiffopt.fileio` (atomic files, never through a link, nothing
outside the results folder).

The interface reads a placement index and the study's store only, so it does not depend on how
the recommended placement is chosen (:mod:`stiffopt.study.report` passes the record's
``placement``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from ..errors import InputError
from ..fileio import output_error
from ..optimise import SearchOptions, Task
from ..path import Toolpath, plan_path
from ..path.export import trajectory_points, trajectory_times, write_path_outputs
from .build import StudyContext
from .config import ProgramSpec
from .evaluate import target_seed
from .results import StudyResults, cell_boxes, load_results

__all__ = ["Program", "PROGRAM_DIR", "PROGRAM_FILES", "program_for_placement", "write_program",
           "remove_program", "trajectory_rows", "check_program", "program_settings", "study_context", "placement_tasks"]

PROGRAM_DIR = "recommended"
#: the files :func:`write_program` writes (and removes when a program can no longer be planned)
PROGRAM_FILES = ("trajectory.csv", "joint_trajectory.yaml", "path_result.json", "metric_along_path.png",
                 "joints_along_path.png")


@dataclass
class Program:
    """One placement's holes as one drilling motion.

    Attributes:
        placement: the placement index (study store).
        targets: (H,) study target index of every hole, in drilling order.
        holes: (H,) hole index of each.
        toolpath: the :class:`~stiffopt.path.Toolpath` (robot, one task per hole, metric, processes).
        result: the :class:`~stiffopt.path.PathResult` (``q`` (H, n) rad: the configuration at each
            hole's entry point).
        settings: the study's ``program`` section (a :class:`~stiffopt.study.config.ProgramSpec`).
        robot_spec, base_dir: the robot section and the folder it is resolved against (replay).
        checker, options: the collision checker and search options the holes were planned with.
        cell_boxes: the cell's box obstacles ``(name, size (3,) m, T_base_box (4, 4))`` with the
            placement's vice (drawn by ``stiffopt view``).
    """

    placement: int
    targets: np.ndarray
    holes: np.ndarray
    toolpath: Any
    result: Any
    settings: Any
    robot_spec: dict = field(default_factory=dict)
    base_dir: str | None = None
    checker: Any = None
    options: Any = None
    cell_boxes: list = field(default_factory=list)

    def summary(self) -> dict:
        """The program as JSON data for ``recommended.json`` (units in the key names or stated)."""
        r = self.result
        return {"dir": PROGRAM_DIR, "placement": int(self.placement), "targets": [int(t) for t in self.targets],
                "holes": [int(h) for h in self.holes], "continuous": bool(r.continuous),
                "reconfigurations": [x.to_dict() for x in r.reconfigurations],
                "objective": float(r.objective), "objective_kind": r.objective_kind,
                "metric_name": r.metric_name, "metric_per_hole": [float(v) for v in r.metric],
                "hole_optima": [float(v) for v in r.waypoint_optima],
                "max_joint_step_rad": float(r.max_joint_step), "step_limit_rad": float(r.step_limit),
                "q_rad": np.asarray(r.q, float).tolist(),
                "view": f"stiffopt view {PROGRAM_DIR}"}


def program_settings(res: StudyResults):
    """The study's ``program`` section (:class:`~stiffopt.study.config.ProgramSpec`; defaults when
    the stored config has none)."""
    return ProgramSpec.model_validate(res.config.get("program") or {})


def study_context(res: StudyResults):
    """The study's :class:`~stiffopt.study.build.StudyContext` (robot, process, metrics,
    obstacles, search options) from the stored config."""
    return StudyContext.from_config(res.config, str(res.meta.extra.get("base_dir") or "."))


def placement_tasks(res: StudyResults, placement: int, ctx) -> tuple[np.ndarray, list]:
    """``(targets (H,), tasks)``: the placement's study targets in hole order and one
    :class:`~stiffopt.optimise.Task` per hole (the study's free rotation and stroke)."""
    idx = np.flatnonzero(res.placement == placement)
    if idx.size == 0:
        raise InputError(f"placement = {placement!r}: the study has no such placement "
                         f"(0..{len(res.placements) - 1})")
    idx = idx[np.argsort(res.hole[idx], kind="stable")]
    tasks = [Task(res.T_base_target[t], free_rotation=ctx.free_rotation, stroke=ctx.stroke,
                  name=f"hole {int(res.hole[t])}") for t in idx]
    return idx, tasks


def _placement_frame(res: StudyResults, placement: int) -> tuple[int, np.ndarray]:
    p = next((p for p in res.placements if p["placement"] == placement), None)
    if p is None:
        raise InputError(f"placement = {placement!r}: the study has no such placement")
    return int(p["source"]), np.asarray(p["T_base_frame"], float)


def program_for_placement(results: StudyResults | str | Path, placement: int, *, settings=None,
                          context=None) -> Program:
    """Plan the holes of ``placement`` as one drilling program (see the module docstring).

    Args:
        results: a :class:`StudyResults` or a results folder.
        placement: the placement index (e.g. ``recommended.json``'s ``placement``).
        settings: a :class:`~stiffopt.study.config.ProgramSpec` (default: the study's ``program``).
        context: a :class:`~stiffopt.study.build.StudyContext` already built (default: from the
            stored config).

    Raises:
        InputError: no such placement, or a placement with fewer than 2 holes (one hole needs no
            sequence: its study optimum is the program).
        StiffoptError: the path cannot be planned (e.g. a hole unreachable within the margins).
    """
    res = results if isinstance(results, StudyResults) else load_results(results)
    ctx = context if context is not None else study_context(res)
    st = settings if settings is not None else program_settings(res)
    targets, tasks = placement_tasks(res, int(placement), ctx)
    if len(tasks) < 2:
        raise InputError(f"placement {placement} has {len(tasks)} hole; a program needs at least 2 "
                         "(one hole's study optimum is its program)")
    source, T_frame = _placement_frame(res, int(placement))
    opts = SearchOptions(seed=target_seed(int(res.config.get("seed", 0)), int(targets[0])), **ctx.search)
    checker = ctx._checker(SimpleNamespace(source=source, T_base_frame=T_frame), opts)
    tp = Toolpath(ctx.robot, tasks, ctx.metrics[0], [ctx.process] * len(tasks), kind="drilling",
                  objective="max" if res.config.get("aggregate", "worst") == "worst" else "mean",
                  max_joint_step=st.max_joint_step, options=opts, checker=checker,
                  reconfiguration_cost=st.reconfiguration_cost, retract=st.retract)
    result = plan_path(tp, samples=st.samples, refine_iters=st.refine_iters)
    return Program(int(placement), targets, res.hole[targets].astype(int), tp, result, st,
                   dict(res.config.get("robot") or {}), res.meta.extra.get("base_dir"), checker, opts,
                   cell_boxes(res, int(placement)))


def write_program(program: Program, out_dir: str | Path) -> list[Path]:
    """Write the program's files (:data:`PROGRAM_FILES`) into ``out_dir`` (created; a link there
    is refused); returns their paths."""
    st = program.settings
    return write_path_outputs(out_dir, program.toolpath, program.result, feed_rate=st.feed_rate,
                              velocity_scale=st.velocity_scale, robot_spec=program.robot_spec,
                              base_dir=program.base_dir, cell_boxes=program.cell_boxes)


def remove_program(out_dir: str | Path) -> list[Path]:
    """Remove the files :func:`write_program` writes from ``out_dir`` (a stale program of an earlier
    recommendation must not be run); links are removed, never followed. Returns what was removed."""
    import os

    d = Path(out_dir)
    if d.is_symlink() or not d.is_dir():
        return []
    gone = []
    for name in PROGRAM_FILES:
        p = d / name
        if p.is_symlink() or p.is_file():
            try:
                os.unlink(p)
            except OSError as exc:
                raise output_error(p, exc, "remove") from None
            gone.append(p)
    return gone


def trajectory_rows(program: Program) -> list:
    """Every point of the program (:func:`stiffopt.path.export.trajectory_points`) with its
    ``time_from_start`` (s), as written to ``trajectory.csv``: ``(points, times (P,))``."""
    pts = trajectory_points(program.toolpath, program.result)
    Q = np.array([p.q for p in pts])
    P = np.array([p.xyz for p in pts])
    t = trajectory_times(Q, P, program.toolpath.robot.velocity_limit, program.settings.feed_rate,
                         program.settings.velocity_scale)
    return pts, t



def check_program(program: Program, T_base_target) -> dict:
    """Check the written motion against the study's own targets, not the planner's bookkeeping:
    every trajectory point's TCP (forward kinematics of its configuration) on its hole's target
    line (entry point + offset along the hole axis, m) with the tool z on the hole axis, every
    configuration within the URDF joint limits, and every joint step between consecutive points
    (the transfers included) within ``max_joint_step``.

    Args:
        T_base_target: (T, 4, 4) the study's target poses (``StudyResults.T_base_target``).

    Returns:
        ``position_error_max_m``, ``axis_error_max_rad``, ``within_joint_limits``,
        ``joint_limit_margin_min_rad``, ``max_joint_step_rad`` (consecutive points),
        ``step_limit_rad``, ``points``, ``ok`` (errors <= 1e-6 m / 1e-6 rad, limits and steps kept).
    """
    pts, _ = trajectory_rows(program)
    robot = program.toolpath.robot
    Q = np.array([p.q for p in pts])
    T = np.asarray(T_base_target, float)[program.targets[[p.hole for p in pts]]]
    off = np.array([p.offset for p in pts])
    want = T[:, :3, 3] + off[:, None] * T[:, :3, 2]
    F = robot.fk(Q, check=False)
    pos = float(np.max(np.linalg.norm(F[:, :3, 3] - want, axis=1)))
    ang = float(np.max(np.arccos(np.clip(np.einsum("bi,bi->b", F[:, :3, 2], T[:, :3, 2]), -1.0, 1.0))))
    lim = bool(np.all((Q >= robot.lower - 1e-12) & (Q <= robot.upper + 1e-12)))
    margin = float(np.min(np.minimum(Q - robot.lower, robot.upper - Q)))
    step = float(np.max(np.abs(np.diff(Q, axis=0)))) if len(Q) > 1 else 0.0
    limit = float(program.settings.max_joint_step)
    return {"points": len(pts), "position_error_max_m": pos, "axis_error_max_rad": ang,
            "within_joint_limits": lim, "joint_limit_margin_min_rad": margin, "max_joint_step_rad": step,
            "step_limit_rad": limit,
            "ok": bool(pos <= 1e-6 and ang <= 1e-6 and lim and step <= limit + 1e-12)}
