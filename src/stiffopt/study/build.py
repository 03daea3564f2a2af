"""Building the objects of a study from its normalised config (robot, process, metrics, obstacles,
search options) and evaluating one target with the optimiser (:class:`StudyContext`)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from ..config import RobotSpec
from ..errors import ConfigError, InputError, StiffoptError
from ..gravity import check_compensation
from ..metrics.uncertainty import compliance_uncertainty
from ..optimise import (
    SearchOptions,
    Task,
    evaluate_stroke,
    ik_solver,
    optimise,
    search_pool,
)
from ..optimise.collision import CollisionChecker, Obstacle
from ..optimise.nearest import home_configuration
from ..optimise.search import stroke_for_metric
from ..path.spec import read_waypoints
from ..robot import PlaceholderComplianceWarning
from .config import study_from_dict
from .path_target import evaluate_path
from .record import MetricOutcome, TargetResult

__all__ = ["StudyContext", "joint_names", "SeededIK"]


def joint_names(config: dict[str, Any], base_dir: str = ".") -> list[str]:
    """The joint names of a (normalised) config's robot (``q1..q7`` if it cannot be built)."""
    try:
        return list(RobotSpec.model_validate(config.get("robot", {})).build(base_dir).joint_names)
    except (StiffoptError, ValidationError):  # a robot that cannot be built; nothing else is hidden
        return [f"q{i + 1}" for i in range(7)]


class SeededIK:
    """An IK solver for the global stage that replaces some random starts with given configurations
    (neighbour seeding): each seed configuration takes the start whose sampled free rotation is
    closest to the seed's own TCP orientation, so that it starts near a solution."""

    def __init__(self, base, q_seeds: np.ndarray) -> None:
        self.base = base
        self.q_seeds = np.asarray(q_seeds, float).reshape(-1, np.asarray(q_seeds).shape[-1])

    def solve(self, robot, T_targets, seeds):
        seeds = np.array(seeds, dtype=float, copy=True)
        T_targets = np.asarray(T_targets, float)
        taken: set[int] = set()
        R_seed = robot.fk(self.q_seeds, check=False)[..., :3, :3]
        for k in range(min(len(self.q_seeds), len(seeds))):
            # rotation distance between each start's target and the seed's TCP orientation
            tr = np.einsum("bij,ij->b", T_targets[:, :3, :3], R_seed[k])
            order = np.argsort(-tr, kind="stable")
            i = next(int(j) for j in order if int(j) not in taken)
            taken.add(i)
            seeds[i] = self.q_seeds[k]
        return self.base.solve(robot, T_targets, seeds)


@dataclass
class StudyContext:
    """Everything a worker needs to evaluate targets of one study, built once per worker."""

    robot: Any
    process: Any
    metrics: list
    metric_names: list[str]
    obstacles: list
    source_obstacles: dict[int, list]  # per target source: its obstacles in the placement frame
    search: dict[str, Any]
    free_rotation: bool
    compare: str
    base_dir: str = "."
    stroke: Any = None
    path_sources: dict | None = None  # source index -> PathTargets spec (stiffopt.study.path_target)
    path_waypoints: dict | None = None  # source index -> (points, axes) read from its file once
    tool_mesh: Any = None  # search.tool_mesh loaded once (an Obstacle of kind "mesh")

    @classmethod
    def from_config(cls, config: dict[str, Any], base_dir: str) -> "StudyContext":
        """Build robot, process, metrics, obstacles and search options from a (normalised) study
        config and check that they fit together.

        Raises:
            ConfigError, UnknownNameError, IncompatibleError, FileFormatError: one line naming the
                field.
        """
        spec = study_from_dict(config, base_dir=base_dir).spec

        def wrap(where, fn):
            try:
                return fn()
            except StiffoptError as exc:
                msg = str(exc)
                raise type(exc)(msg if msg.startswith(where) else f"{where}: {msg}") from None

        with warnings.catch_warnings():  # refused on the next line, with the error that says it
            warnings.simplefilter("ignore", PlaceholderComplianceWarning)
            with spec.limits.active():  # limits: {joints: N, xacro_seconds: N, ...} apply to the robot
                robot = wrap("robot", lambda: spec.robot.build(base_dir))
        wrap("robot", robot.require_known_compliance)
        if spec.task.home_q is not None:
            wrap("task.home_q", lambda: home_configuration(robot, spec.task.home_q))
        if spec.search.strict_collision:
            wrap("search.strict_collision", lambda: CollisionChecker(robot, (), self_collision=False, strict=True))
        process = wrap("process", spec.process.build)
        if spec.compensate.active:  # refused before any work: gravity without inertials, process without wrench
            wrap("compensate", lambda: check_compensation(robot, spec.compensate.gravity, spec.compensate.process,
                                                          process, "compensate"))
        mets, names = [], []
        for i, m in enumerate(spec.metrics):
            metric = wrap(f"metrics[{i}]", m.build)
            wrap(f"metrics[{i}]", lambda metric=metric: metric.check_compatible(robot, process))
            mets.append(metric)
            names.append(m.name)
        obstacles = [wrap(f"obstacles[{i}]", lambda o=o: o.build(base_dir))
                     for i, o in enumerate(spec.obstacles)]
        src_obs: dict[int, list] = {}
        for s, t in enumerate(spec.targets):
            if getattr(t, "obstacles", None):
                # built once (mesh files read here, not per target), posed per target by _checker
                src_obs[s] = [wrap(f"targets[{s}].obstacles[{i}]", lambda o=o: o.build(base_dir))
                              for i, o in enumerate(t.obstacles)]
        search = spec.search.model_dump()
        search.pop("seed", None)  # per target, from the study seed
        try:
            SearchOptions(seed=0, **search)
        except InputError as exc:
            raise ConfigError(f"search: {exc}") from None
        ctx = cls(robot, process, mets, names, obstacles, src_obs, search, spec.task.free_rotation,
                  spec.compare)
        ctx.stroke = spec.task.stroke.build() if spec.task.stroke is not None else None
        ctx.base_dir = base_dir
        ctx.path_sources = {s: t for s, t in enumerate(spec.targets) if t.type == "path"}
        # files read here once, so that workers (forked or on a Dask cluster) open none per target
        if spec.search.tool_mesh:
            ctx.tool_mesh = wrap("search.tool_mesh", lambda: Obstacle.mesh(
                str(Path(base_dir) / spec.search.tool_mesh), name="tool"))
        if ctx.path_sources:
            ctx.path_waypoints = {s: wrap(f"targets[{s}].path", lambda t=t: read_waypoints(t.path, base_dir))
                                  for s, t in ctx.path_sources.items()}
        return ctx

    # ------------------------------------------------------------------ per target
    def _checker(self, job, opts):
        """A fresh collision checker for one target (shared by its metrics). Not cached across
        targets: coal warm-starts its distance queries from the previous ones, so a shared checker
        would make clearances depend on which targets a worker saw before (~1e-16 m, but results
        must not depend on the worker count). Building one takes ~1 ms."""
        extra = self.source_obstacles.get(job.source, [])
        if not (self.obstacles or extra or opts.self_collision or opts.tool_radius is not None
                or opts.tool_mesh is not None):
            return None
        T_f = np.asarray(job.T_base_frame, float)
        obs = self.obstacles + [replace(o, T_base_obstacle=T_f @ o.T_base_obstacle) for o in extra]
        mesh = self.tool_mesh
        if mesh is None and opts.tool_mesh:  # pragma: no cover - a context not from from_config
            mesh = str(Path(self.base_dir) / opts.tool_mesh)
        return CollisionChecker(self.robot, obs, self_collision=opts.self_collision,
                                tool_radius=opts.tool_radius, tip_allowance=opts.tip_allowance,
                                tool_mesh=mesh, strict=opts.strict_collision)

    def evaluate(self, job) -> TargetResult:
        """Optimise one target (a :class:`~stiffopt.study.record.TargetResult`).

        One feasibility per target: the IK pool (limits, singularity margin, collision checks) is
        searched once and shared by every metric (:func:`stiffopt.optimise.search_pool`); each
        metric then screens, clusters and refines on it. Where a stroke or an undefined value still
        leaves a metric without a solution while another has one, that metric is evaluated on the
        other metrics' feasible solutions, so a target is reached for all metrics or for none.
        """
        if self.path_sources and job.source in self.path_sources:
            return evaluate_path(self, job, self.path_sources[job.source])

        search = {**self.search, **(getattr(job, "search", None) or {})}
        opts = SearchOptions(seed=job.seed, **search)
        task = Task(np.asarray(job.T_base_target, float), free_rotation=self.free_rotation,
                    stroke=self.stroke)
        checker = self._checker(job, opts)
        out: dict[str, MetricOutcome] = {}
        results: dict[str, Any] = {}
        shared: list = []  # the pool of the unseeded searches (built on first use)

        def run(metric, name):
            o = opts
            seeds = job.q_seeds.get(name)
            try:
                if seeds:
                    base = ik_solver(opts.ik, max_iter=opts.ik_iters, margin=opts.limit_margin)  # search.ik
                    o = SearchOptions(seed=job.seed, **{**search, "ik": SeededIK(base, np.asarray(seeds, float))})
                    return optimise(self.robot, task, metric, self.process, options=o, checker=checker), ""
                if not shared:
                    shared.append(search_pool(self.robot, task, opts, checker=checker))
                return optimise(self.robot, task, metric, self.process, options=o, checker=checker,
                                pool=shared[0]), ""
            except StiffoptError as exc:  # e.g. a singular target: unreachable for this study
                return None, _short_reason(str(exc))

        if self.compare == "optimise":
            only = set(job.q_seeds) or set(self.metric_names)  # a seeding job: the seeded metrics
            for metric, name in zip(self.metrics, self.metric_names):
                if name in only:
                    res, why = run(metric, name)
                    results[name] = res
                    out[name] = _metric_entry(res, why)
            if not getattr(job, "only_seeded", False):
                self._reconcile(out, results, task, opts, checker)
        else:
            res, why = run(self.metrics[0], self.metric_names[0])
            out[self.metric_names[0]] = _metric_entry(res, why)
            for metric, name in zip(self.metrics[1:], self.metric_names[1:]):
                out[name] = self._evaluate_on(res, metric, why)
            if not all(e.reached for e in out.values()):
                _all_unreached(out)
        self._add_uncertainty(out)
        return TargetResult.of(job.target, self.metric_names[0], out)

    def _add_uncertainty(self, out: dict[str, MetricOutcome]) -> None:
        """At the primary metric's best configuration, P(within) and E[m^2] nominal and with the robot's
        joint-compliance covariance (a compliance file from identify-cartesian) as the entry's optional
        ``compliance_uncertainty`` (:meth:`stiffopt.metrics.uncertainty.ComplianceUncertainty.to_dict`)."""
        name = self.metric_names[0]
        e = out.get(name)
        if e is None or not e.reached or self.robot.joint_compliance_covariance is None:
            return
        u = compliance_uncertainty(self.robot, np.asarray(e.q_best, float), self.process, check=False)
        if u is not None:
            out[name] = e.replace(compliance_uncertainty=u.to_dict())

    def _reconcile(self, out: dict[str, MetricOutcome], results: dict, task, opts, checker) -> None:
        """Make ``reached`` one fact per target: a metric left without a solution is evaluated on
        the solutions of the metrics that have one (for a seeding job, the unseeded metrics are
        evaluated like this too); if a metric is still undefined everywhere, no metric is reached."""
        donors = [r for r in results.values() if r is not None and r.reachable]
        if not donors:
            if len(out) < len(self.metric_names):  # seeding job, nothing new: leave the others
                return
            _all_unreached(out)
            return
        for metric, name in zip(self.metrics, self.metric_names):
            if name in out and out[name].reached:
                continue
            e = self._entry_on(donors, metric, task, opts, checker)
            out[name] = e if e is not None else _metric_entry(
                None, f"metric {name} undefined at every feasible configuration")
        if not all(e.reached for e in out.values()):
            _all_unreached(out)

    def _entry_on(self, donors, metric, task, opts, checker) -> MetricOutcome | None:
        """A metric on other metrics' feasible solutions (over their feed strokes when the task
        has one; the stroke's aggregate of the waypoints), best and worst among them; None if the
        metric is undefined on all of them."""
        cands = []
        for r in donors:
            for s in list(r.solutions)[:3] + ([r.worst] if r.worst is not None else []):
                if task.stroke is not None:
                    # the donor followed this stroke already: only the metric is new on its waypoints
                    st = (stroke_for_metric(self.robot, task, s.stroke, metric, self.process)
                          if getattr(s, "stroke", None) is not None else
                          evaluate_stroke(self.robot, task, s.q, metric, self.process, options=opts,
                                          checker=checker))
                    if not st.feasible or not np.isfinite(st.value):
                        continue
                    v = float(st.value)
                else:
                    v = float(np.asarray(metric.evaluate(self.robot, np.asarray(s.q)[None], self.process),
                                         float).reshape(-1)[0])
                if np.isfinite(v):
                    cands.append((v, s))
        if not cands:
            return None
        sign = 1.0 if getattr(metric, "better", "lower") == "lower" else -1.0
        cands.sort(key=lambda vs: sign * vs[0])
        (vb, sb), (vw, sw) = cands[0], cands[-1]
        return MetricOutcome(reached=True, best=vb, worst=vw, q_best=np.asarray(sb.q, float).tolist(),
                             q_worst=np.asarray(sw.q, float).tolist(),
                             margins={k: float(v) for k, v in sb.margins.items()}, evaluated=len(cands),
                             from_other_metric=True)

    def _evaluate_on(self, res, metric, why: str) -> MetricOutcome:
        """Another metric on the primary's ranked solutions (and its worst sample)."""
        if res is None or not res.reachable:
            return _metric_entry(None if res is None else res, why)
        qs = [s.q for s in res.solutions] + ([res.worst.q] if res.worst is not None else [])
        margins = [s.margins for s in res.solutions] + ([res.worst.margins] if res.worst is not None else [])
        Q = np.asarray(qs, float)
        vals = np.asarray(metric.evaluate(self.robot, Q, self.process), float)
        cost = np.asarray(metric.cost(self.robot, Q, self.process), float)
        ok = np.isfinite(cost)
        if not ok.any():
            return MetricOutcome.unreached("metric undefined", evaluated=int(len(Q)))
        idx = np.flatnonzero(ok)
        b, w = idx[np.argmin(cost[ok])], idx[np.argmax(cost[ok])]
        return MetricOutcome(reached=True, best=float(vals[b]), worst=float(vals[w]), q_best=Q[b].tolist(),
                             q_worst=Q[w].tolist(), margins=dict(margins[b]), evaluated=int(len(Q)))


def _value(sol) -> float:
    """A solution's metric: over its feed stroke (worst/mean of the waypoints) when the task has a
    feasible stroke, else at the entry point."""
    st = getattr(sol, "stroke", None)
    if st is not None and st.feasible and np.isfinite(st.value):
        return float(st.value)
    return float(sol.metric)


def _short_reason(msg: str) -> str:
    """A store/CSV reason from an error message: singular targets say ``singularity margin``."""
    return "singularity margin" if "singular" in msg else msg


def _all_unreached(out: dict[str, MetricOutcome]) -> None:
    """Mark every metric of a target unreached, with the first reason given (one feasibility)."""
    why = next((e.reason for e in out.values() if not e.reached and e.reason), "")
    for name, e in list(out.items()):
        if e.reached or not e.reason:
            out[name] = MetricOutcome.unreached(why, evaluated=e.evaluated)


def _metric_entry(res, why: str = "") -> MetricOutcome:
    if res is None or not res.reachable or res.best is None:
        return MetricOutcome.unreached(why or ("" if res is None else res.reason),
                                       evaluated=0 if res is None else int(res.evaluated))
    worst = res.worst if res.worst is not None else res.best
    return MetricOutcome(reached=True, best=_value(res.best), worst=_value(worst),
                         q_best=np.asarray(res.best.q, float).tolist(), q_worst=np.asarray(worst.q, float).tolist(),
                         margins={k: float(v) for k, v in res.best.margins.items()}, evaluated=int(res.evaluated))
