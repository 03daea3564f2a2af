"""Exports of an optimised path: the CSV table, a ROS JointTrajectory, figures, the replay file.

Files written into ``OUT`` (nothing outside it; each written to a temporary name and renamed):

* ``trajectory.csv``: one row per trajectory point: ``waypoint`` (the waypoint or hole index),
  ``phase`` (milling: ``path``; drilling: ``approach`` from the retract point, ``feed`` through the
  stroke, ``retract`` back up), ``offset`` (m along the tool axis from the entry point, + into the
  material), ``time_from_start`` (s), ``x, y, z`` (TCP position, m, base frame), one column per
  joint (rad, URDF names), ``metric`` (the metric's unit; milling waypoints and drilling feed points,
  empty elsewhere), ``within_tolerance`` (at the waypoint / hole entry point: 1/0, the deflection
  under the mean process wrench lies inside the tolerance, ``m = sqrt(dX^T T dX) <= 1`` (eq. 3.11);
  empty when the process has no tolerance or wrench), ``reconfiguration_before`` (1 on the first
  row of a waypoint whose move from the previous one is a reconfiguration), ``reconfiguration``
  (1 on every row of a reconfiguration motion, its start and end included; phase
  ``reconfiguration`` on the rows planned between them, :mod:`stiffopt.path.reconfigure`).
* ``joint_trajectory.yaml``: the fields of ROS ``trajectory_msgs/JointTrajectory``:
  ``header.frame_id``, ``joint_names``, ``points`` with ``positions`` (rad), ``velocities``
  (rad/s) and ``time_from_start`` ``{sec, nanosec}``, the same points as the CSV, and beside them
  ``reconfigurations``: per reconfiguration ``{after_waypoint, start_point, end_point}`` (indices
  into ``points``; a JointTrajectory consumer that ignores the key still gets the whole motion).
  The time between consecutive points is the larger of the segment length over ``feed_rate`` and
  ``max_j |dq_j| / (velocity_scale * v_max_j)`` (URDF velocity limits), so no joint exceeds its
  limit along the straight joint-space segment (drilling: the stroke at the feed rate, the transfer
  between holes' retract points limited by the joints); a reconfiguration motion's segments at the
  velocity limits alone. Velocities: zero at the first and last point and at both ends of every
  reconfiguration (the robot stops there), elsewhere the central difference
  ``(q[k+1] - q[k-1]) / (t[k+1] - t[k-1])``, which never exceeds the limits the timing keeps.
* ``metric_along_path.png``, ``joints_along_path.png``: figures.
* ``path_result.json``: the result, the waypoints and the robot section (for ``stiffopt view OUT``).

Writing goes through :mod:`stiffopt.fileio` (a link at a file name is replaced, never written
through; a full disk is a one-line :class:`~stiffopt.errors.OutputError`).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import FileFormatError, InputError
from ..fileio import check_may_write, ensure_dir, json_dumps, to_jsonable, write_text  # noqa: F401  (to_jsonable re-exported)
from ..gravity import compensate, process_wrench
from ..metrics.toleranced import tolerance as tol_metric
from .drilling import HolePoint, hole_points
from .frame_metric import PathFrameMetric
from .plan import PathResult
from .problem import Toolpath
from .waypoints import path_length

__all__ = ["trajectory_times", "trajectory_velocities", "joint_trajectory", "read_reconfigurations", "within_tolerance", "write_path_outputs",
           "read_joint_trajectory", "RESULT_NAME"]

RESULT_NAME = "path_result.json"
#: every file :func:`write_path_outputs` writes (checked before the planning)
OUTPUT_NAMES = ("trajectory.csv", "joint_trajectory.yaml", RESULT_NAME, "metric_along_path.png",
                "joints_along_path.png")


def check_outputs(out_dir: str | Path) -> None:
    """Refuse, before any work, a ``--out`` that is a link or a file, or that holds a file of
    :data:`OUTPUT_NAMES` which stiffopt did not write.

    Raises:
        OutputError: one line naming the folder or the file.
    """
    out = ensure_dir(out_dir, "--out folder")
    for name in OUTPUT_NAMES:
        check_may_write(out / name)


def trajectory_times(q, points, velocity_limit, feed_rate: float, velocity_scale: float = 1.0, free=None):
    """``time_from_start`` (W,) s of the waypoints (see the module docstring).

    Args:
        q: (W, n) rad; points: (W, 3) m; velocity_limit: (n,) rad/s (non-positive or infinite
            limits are ignored); feed_rate: m/s; velocity_scale: in (0, 1].
        free: (W - 1,) segments timed at the joint velocity limits alone (reconfiguration
            motions: no feed rate), or None.
    """
    q = np.asarray(q, float)
    if not np.isfinite(feed_rate) or feed_rate <= 0:
        raise InputError(f"feed_rate = {feed_rate!r} m/s; must be > 0")
    v = np.asarray(velocity_limit, float) * velocity_scale
    v = np.where(np.isfinite(v) & (v > 0), v, np.inf)
    dt_feed = path_length(points) / feed_rate
    if free is not None:
        dt_feed = np.where(np.asarray(free, bool), 0.0, dt_feed)
    dt_joint = np.max(np.abs(np.diff(q, axis=0)) / v, axis=1)
    return np.concatenate([[0.0], np.cumsum(np.maximum(dt_feed, dt_joint))])


def trajectory_velocities(q, times, stops=()) -> np.ndarray:
    """(P, n) rad/s at the trajectory points (module docstring): zero at the ends and at the
    point indices ``stops``, else the central difference."""
    q, t = np.asarray(q, float), np.asarray(times, float)
    v = np.zeros_like(q)
    if q.shape[0] > 2:
        dt = t[2:] - t[:-2]
        v[1:-1] = np.where(dt[:, None] > 0, (q[2:] - q[:-2]) / np.where(dt > 0, dt, 1.0)[:, None], 0.0)
    for k in stops:
        v[k] = 0.0
    return v


def joint_trajectory(joint_names, q, times, frame_id: str = "base", velocities=None,
                     reconfigurations=None) -> dict[str, Any]:
    """A ``trajectory_msgs/JointTrajectory`` as a mapping (positions rad, velocities rad/s, times
    s), with ``reconfigurations`` (a list of ``{after_waypoint, start_point, end_point}``) when given."""
    pts = []
    vel = None if velocities is None else np.asarray(velocities, float)
    for k, (qi, t) in enumerate(zip(np.asarray(q, float), np.asarray(times, float))):
        sec = int(np.floor(t))
        nsec = int(round((t - sec) * 1e9))
        if nsec >= 1_000_000_000:
            sec, nsec = sec + 1, nsec - 1_000_000_000
        pts.append({"positions": [float(v) for v in qi],
                    "velocities": [] if vel is None else [float(v) for v in vel[k]], "accelerations": [],
                    "effort": [], "time_from_start": {"sec": sec, "nanosec": nsec}})
    out = {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": frame_id},
           "joint_names": list(joint_names), "points": pts}
    if reconfigurations is not None:
        out["reconfigurations"] = list(reconfigurations)
    return out


def read_joint_trajectory(path: str | Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """``(joint_names, positions (P, n) rad, time_from_start (P,) s)`` from a written YAML file."""
    try:
        d = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
        names = [str(x) for x in d["joint_names"]]
        q = np.array([p["positions"] for p in d["points"]], float)
        t = np.array([p["time_from_start"]["sec"] + 1e-9 * p["time_from_start"]["nanosec"] for p in d["points"]])
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise FileFormatError(f"{path}: not a JointTrajectory file ({exc})") from None
    return names, q, t


def read_reconfigurations(path: str | Path) -> list[dict[str, int]]:
    """The ``reconfigurations`` list of a written joint_trajectory.yaml (empty when none)."""
    try:
        d = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
        return [{k: int(v) for k, v in r.items()} for r in d.get("reconfigurations", [])]
    except (OSError, yaml.YAMLError, AttributeError, TypeError, ValueError) as exc:
        raise FileFormatError(f"{path}: not a JointTrajectory file ({exc})") from None


def within_tolerance(tp: Toolpath, q) -> np.ndarray:
    """(W,) 1.0 / 0.0 where the mean-wrench deflection is inside the tolerance, NaN without a
    tolerance or wrench (compliance in path axes for milling, TCP axes for drilling)."""
    q = np.asarray(q, float)
    out = np.full(q.shape[0], np.nan)
    for i, p in enumerate(tp.processes):
        if p is None or p.tolerance is None or p.wrench is None:
            continue
        C = (PathFrameMetric(None, tp.T[i, :3, :3]).compliance(tp.robot, q[i][None]) if tp.kind == "milling"
             else tp.robot.compliance(q[i][None], axes="tcp", check=False))
        m = float(tol_metric(C, p.tolerance.matrix, p.wrench.mean)[0])
        out[i] = float(m <= 1.0)
    return out


def _comp_flag(spec) -> str:
    return "+".join(k for k in ("gravity", "process") if getattr(spec, k))


def _figures(res: PathResult, out: Path, names) -> list[Path]:
    from ..figures._common import new_figure, save_figure

    W = res.q.shape[0]
    x = np.arange(W)
    fig = new_figure(6.0, 3.2)
    ax = fig.add_subplot()
    ax.plot(x, res.metric, "-o", ms=2.5, label="path")
    ax.plot(x, res.waypoint_optima, "--", lw=1, label="per-waypoint optimum")
    ax.axhline(res.objective, color="k", lw=0.8, ls=":", label=f"objective ({res.objective_kind}) {res.objective:.4g}")
    for r in res.reconfigurations:
        ax.axvline(r.after + 0.5, color="r", lw=1)
    ax.set_xlabel("waypoint")
    ax.set_ylabel(f"metric {res.metric_name}")
    ax.set_title("metric along the path" + (" (red: reconfigurations)" if res.reconfigurations else ""))
    ax.legend()
    paths = [save_figure(fig, out / "metric_along_path.png", owned=True)]
    fig = new_figure(6.0, 3.6)
    ax = fig.add_subplot()
    for j, nm in enumerate(names):
        ax.plot(x, np.degrees(res.q[:, j]), label=nm)
    ax.set_xlabel("waypoint")
    ax.set_ylabel("joint angle [deg]")
    ax.set_title("joints along the path")
    ax.legend(ncol=2, fontsize=6)
    paths.append(save_figure(fig, out / "joints_along_path.png", owned=True))
    return paths


def trajectory_points(tp: Toolpath, res: PathResult) -> list:
    """Every point of the executed motion as :class:`~stiffopt.path.drilling.HolePoint` records:
    milling, one per waypoint (phase "path"); drilling, per hole the approach from the retract
    point, the feed stroke and the retract back up (:func:`~stiffopt.path.drilling.hole_points`)."""
    if tp.kind == "drilling":
        return [p for i in range(tp.W) for p in hole_points(tp, i, res.q[i])]
    return [HolePoint(i, "path", 0.0, tp.T[i, :3, 3], res.q[i], float(res.metric[i])) for i in range(tp.W)]


def compensate_points(tp: Toolpath, pts: list, spec) -> "Any":
    """The :class:`~stiffopt.gravity.Compensation` of every trajectory point (``compensate:`` of
    the path file, ``spec.gravity`` / ``spec.process``): gravity at every point, the waypoint's mean
    process wrench (TCP axes) where the tool is in the material (milling points, drilling feed)."""
    Q = np.array([p.q for p in pts])
    F = None
    if spec.process:
        F = np.zeros((len(pts), 6))
        for k, p in enumerate(pts):
            w = process_wrench(tp.processes[p.hole]) if p.phase in ("feed", "path") else None
            if w is not None:
                F[k] = w
    return compensate(tp.robot, Q, F, gravity=spec.gravity, wrench_axes="tcp")


def with_reconfigurations(tp: Toolpath, res: PathResult, pts: list) -> tuple[list, list[tuple[int, int, int]]]:
    """The points with every planned reconfiguration motion inserted between its waypoints, and
    per reconfiguration ``(after_waypoint, start point index, end point index)``: the last point
    of waypoint ``after`` (drilling: its retract point) and the first of the next one. Inner
    points of the motion get phase ``reconfiguration`` and the next waypoint's index."""
    by_after = {r.after: r for r in res.reconfigurations}
    out: list = []
    spans = []
    for k, p in enumerate(pts):
        out.append(p)
        nxt = pts[k + 1] if k + 1 < len(pts) else None
        if nxt is None or nxt.hole == p.hole or p.hole not in by_after:
            continue
        r = by_after[p.hole]
        a = len(out) - 1
        if r.motion is not None:
            inner = r.motion[1:-1]
            T = tp.robot.fk(inner, check=False) if inner.shape[0] else np.empty((0, 4, 4))
            for q, Tq in zip(inner, T):
                out.append(HolePoint(nxt.hole, "reconfiguration", float("nan"), Tq[:3, 3], q))
        spans.append((r.after, a, len(out)))
    return out, spans


def write_path_outputs(out_dir: str | Path, tp: Toolpath, res: PathResult, *, feed_rate: float = 0.01,
                       velocity_scale: float = 1.0, robot_spec: dict | None = None,
                       base_dir: str | Path | None = None, figures: bool = True,
                       cell_boxes: list | None = None, compensation=None) -> list[Path]:
    """Write the files of the module docstring into ``out_dir`` (created); returns their paths.

    ``cell_boxes``: box obstacles ``(name, size (3,) m, T_base_box (4, 4))`` recorded in
    ``path_result.json`` for the viewer to draw (e.g. a study's table and vice).
    ``compensation``: the path file's ``compensate:`` section (``gravity``, ``process``); when
    active, ``trajectory.csv`` gains ``<joint>_command`` columns (rad) and ``compensated``,
    ``joint_trajectory.yaml`` holds the commanded positions (flagged in its header comment) and
    ``path_result.json`` a ``compensation`` section with the residual (see :mod:`stiffopt.gravity`)."""
    out = ensure_dir(out_dir, "--out folder")
    robot = tp.robot
    P = tp.T[:, :3, 3]
    within = within_tolerance(tp, res.q)
    recon = np.zeros(tp.W, bool)
    for r in res.reconfigurations:
        recon[r.after + 1] = True
    pts, spans = with_reconfigurations(tp, res, trajectory_points(tp, res))
    Qp = np.array([p.q for p in pts])
    Pp = np.array([p.xyz for p in pts])
    free = np.zeros(max(len(pts) - 1, 0), bool)
    in_motion = np.zeros(len(pts), bool)
    for _, a, b in spans:
        free[a:b] = True
        in_motion[a:b + 1] = True
    times = trajectory_times(Qp, Pp, robot.velocity_limit, feed_rate, velocity_scale, free=free)
    stops = [k for _, a, b in spans for k in (a, b)]
    comp = compensate_points(tp, pts, compensation) if compensation is not None and compensation.active else None
    vel = trajectory_velocities(Qp if comp is None else comp.q_command, times, stops)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["waypoint", "phase", "offset", "time_from_start", "x", "y", "z", *robot.joint_names, "metric",
                "within_tolerance", "reconfiguration_before", "reconfiguration"]
               + ([f"{j}_command" for j in robot.joint_names] + ["compensated"] if comp is not None else []))
    first = {}
    for k, p in enumerate(pts):
        i = p.hole
        entry = p.phase in ("feed", "path") and p.offset == 0.0
        if entry:
            first.setdefault(i, k)
        starts = k == 0 or pts[k - 1].hole != i
        w.writerow([i, p.phase, "" if np.isnan(p.offset) else repr(float(p.offset)), repr(float(times[k])), *(repr(float(v)) for v in p.xyz),
                    *(repr(float(v)) for v in p.q), "" if np.isnan(p.metric) else repr(float(p.metric)),
                    "" if (not entry or np.isnan(within[i])) else int(within[i]), int(recon[i] and starts),
                    int(in_motion[k])]
                   + ([*(repr(float(v)) for v in comp.q_command[k]), _comp_flag(compensation)] if comp is not None else []))
    written = [out / "trajectory.csv"]
    write_text(written[0], buf.getvalue(), owned=True)
    jt = joint_trajectory(robot.joint_names, Qp if comp is None else comp.q_command, times, frame_id=robot.base,
                          velocities=vel, reconfigurations=[{"after_waypoint": i, "start_point": a, "end_point": b}
                                                            for i, a, b in spans])
    written.append(out / "joint_trajectory.yaml")
    head = "# trajectory_msgs/JointTrajectory (positions rad, time_from_start s + ns)\n"
    if comp is not None:
        d = comp.describe()
        head += (f"# COMPENSATED ({_comp_flag(compensation)}): positions are the commanded joints q_command = "
                 "q + C_q (g(q) - J^T F) that put the TCP on the planned path (planned q: trajectory.csv); "
                 f"largest correction {d['max_correction']:.6g} rad, residual {d['max_residual_position']:.3g} m\n")
    write_text(written[-1], head + yaml.safe_dump(jt, sort_keys=False, default_flow_style=None), owned=True)
    t_way = np.array([times[first.get(i, 0)] for i in range(tp.W)])
    replay = {"result": res.to_dict(), "points": P.tolist(), "axes": tp.T[:, :3, 2].tolist(),
              "kind": tp.kind, "time_from_start": t_way.tolist(), "within_tolerance": within.tolist(),
              "trajectory": {"waypoint": [p.hole for p in pts], "phase": [p.phase for p in pts],
                             "offset": [p.offset for p in pts], "time_from_start": times.tolist()},
              "robot": robot_spec or {"name": robot.name}, "base_dir": str(base_dir) if base_dir else None,
              "cell_boxes": [{"name": str(n), "size": [float(x) for x in sz], "T_base_box": np.asarray(T, float).tolist()}
                             for n, sz, T in (cell_boxes or [])]}
    if comp is not None:
        replay["compensation"] = {**comp.describe(), "q_command": comp.q_command.tolist(),
                                  "error_uncompensated": comp.error_uncompensated_exact.tolist(),
                                  "residual_position": np.asarray(comp.residual_position).tolist(),
                                  "residual_rotation": np.asarray(comp.residual_rotation).tolist()}
    written.append(out / RESULT_NAME)
    write_text(written[-1], json_dumps(replay, indent=1), owned=True)
    if figures:
        written += _figures(res, out, robot.joint_names)
    return written
