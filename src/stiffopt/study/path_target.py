"""Path targets of a study (``targets: - type: path``): a hole pattern or a contour on the
workpiece, moved with the placement and valued by its path objective (``docs/path.md``).

A path source yields one study target per placement, at the first waypoint. Its evaluation plans
the whole path (:func:`stiffopt.path.plan_path`) in that placement, with the study's robot,
process, search options, obstacles and the source's own obstacles moved with the workpiece, and
stores per metric:

* ``best``: the path objective (worst or mean metric along the path) when the path is one
  continuous motion; a path that needs a reconfiguration is *not reached* (``reason`` says where),
  so the recommended placement is always executable as a single motion;
* ``worst``: the objective of the naive path (first optimum followed by continuous IK; the path
  objective when the naive path fails);
* ``q_best``: the configuration at the first waypoint, ``q_worst`` the naive path's;
* ``margins``: the smallest joint-limit margin (rad), singularity margin and clearance (m) along
  the path;
* ``path``: every configuration, the metric along the path, lower bound, naive value and
  reconfigurations.

With ``compare: evaluate`` the other metrics are evaluated along the primary metric's path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import StiffoptError
from ..fileio import to_jsonable
from ..geometry import frame_from_z_axis, pose
from ..optimise import SearchOptions
from ..path import Toolpath, plan_path
from ..path.spec import read_waypoints, waypoint_processes, waypoint_task_specs
from .record import MetricOutcome, TargetResult

__all__ = ["first_waypoint_pose", "path_in_base", "evaluate_path"]


def first_waypoint_pose(spec, base_dir: str | Path = ".") -> np.ndarray:
    """``T_frame_wp0`` (4, 4): the first waypoint's pose in the workpiece frame (z = tool axis)."""
    P, A = read_waypoints(spec.path, base_dir)
    return pose(frame_from_z_axis(A[0]), P[0])


def path_in_base(spec, T_base_frame, base_dir: str | Path = ".", waypoints=None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Waypoints (W, 3) m and tool axes (W, 3) of a path source in the base frame for a placement
    (``waypoints``: the source's ``(points, axes)`` already read, else read from its file)."""
    P, A = read_waypoints(spec.path, base_dir) if waypoints is None else waypoints
    T = np.asarray(T_base_frame, float)
    return P @ T[:3, :3].T + T[:3, 3], A @ T[:3, :3].T


def _entry(tp, res, checker) -> MetricOutcome:
    path = to_jsonable({k: v for k, v in res.to_dict().items() if k not in ("joint_names", "stats")})
    if not res.continuous:
        where = ", ".join(f"{r.after}-{r.after + 1}" for r in res.reconfigurations)
        return MetricOutcome(evaluated=int(res.stats.get("evaluated", 0)), path=path,
                             reason=f"no continuous motion: {len(res.reconfigurations)} reconfiguration(s) "
                                    f"(between waypoints {where})")
    idx = np.arange(tp.W)
    margins = {"joint_limit": float(np.min(tp.robot.limit_margin(res.q))),
               "singularity": float(np.min(tp.sigma_min(idx, res.q))),
               "clearance": float(np.min(checker.clearance(res.q))) if checker is not None else float("inf")}
    naive_ok = np.isfinite(res.naive)
    return MetricOutcome(reached=True, best=float(res.objective),
                         worst=float(res.naive if naive_ok else res.objective),
                         q_best=res.q[0].tolist(), q_worst=(res.naive_q[0] if naive_ok else res.q[0]).tolist(),
                         margins=margins, evaluated=int(res.stats.get("evaluated", 0)), path=path)


def evaluate_path(ctx, job, spec) -> TargetResult:
    """Plan the path of source ``spec`` in the placement of ``job`` for the study's metrics."""
    opts = SearchOptions(seed=job.seed, **ctx.search)
    P, A = path_in_base(spec, job.T_base_frame, ctx.base_dir,
                        (getattr(ctx, "path_waypoints", None) or {}).get(job.source))
    tasks = [t.build() for t in waypoint_task_specs(P, A, spec.path)]
    checker = ctx._checker(job, opts)
    out: dict[str, MetricOutcome] = {}

    def plan(metric):
        processes = waypoint_processes(spec.path, ctx.process, metric, ctx.robot) or [ctx.process] * len(tasks)
        tp = Toolpath(ctx.robot, tasks, metric, processes, kind=spec.path.kind, objective=spec.objective,
                      max_joint_step=spec.path.max_joint_step, deviation=spec.path.deviation,
                      axis_deviation=spec.path.axis_deviation, options=opts, checker=checker,
                      reconfiguration_cost=spec.path.reconfiguration_cost, retract=spec.path.retract)
        # a placement whose path needs a reconfiguration is not reached: no motion to plan
        return tp, plan_path(tp, samples=spec.path.samples, refine_iters=spec.path.refine_iters,
                             plan_reconfigurations=False)

    names = ctx.metric_names
    if ctx.compare == "optimise":
        only = set(job.q_seeds) or set(names)
        for metric, name in zip(ctx.metrics, names):
            if name not in only:
                continue
            try:
                tp, res = plan(metric)
                out[name] = _entry(tp, res, checker)
            except StiffoptError as exc:
                out[name] = MetricOutcome.unreached(str(exc))
    else:
        try:
            tp, res = plan(ctx.metrics[0])
            out[names[0]] = _entry(tp, res, checker)
        except StiffoptError as exc:
            tp, res = None, None
            out[names[0]] = MetricOutcome.unreached(str(exc))
        for metric, name in zip(ctx.metrics[1:], names[1:]):
            if res is None or not res.continuous:
                out[name] = MetricOutcome.unreached(out[names[0]].reason)
                continue
            tpm = Toolpath(ctx.robot, tasks, metric, tp.processes, kind=tp.kind, objective=tp.objective,
                           max_joint_step=tp.max_joint_step, options=opts)
            v = tpm.values(np.arange(tp.W), res.q)
            c = np.asarray(metric.cost_from_value(v), float)
            agg = float(metric.cost_from_value(np.max(c) if tp.objective == "max" else np.mean(c)))
            e = out[names[0]]
            out[name] = e.replace(best=agg, worst=agg, path={**e.path, "metric": v.tolist()})
    return TargetResult.of(job.target, names[0], out)
