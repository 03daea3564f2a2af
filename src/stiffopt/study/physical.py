"""What the recommended placement means physically: the process, per hole the predicted deflection
in micrometres next to the tolerance, E[m^2], and the gain over a naive configuration.

All deflections are the TCP (drill tip) displacement ``dX = C_x w`` (``stiffopt.Robot.deflection``)
under the process wrench's *mean* ``w``, with the compliance ``C_x`` at the TCP in **TCP axes** (z =
the drill axis = the hole axis; the process wrench and tolerance are given in those axes). Per
hole, at the stroke point that decides its value (the largest tolerance metric m along the feed;
the entry point without a stroke):

* ``radial_entry_um``: ``sqrt(dx^2 + dy^2)``, the tip's displacement across the hole axis;
* ``radial_depth_um``: ``sqrt((dx + l ry)^2 + (dy - l rx)^2)``, the tool axis' displacement across
  the hole axis at depth ``l`` (the tolerance's length, eq. C.14; cylinder tolerances only);
* ``axial_um``: ``dz``, along the drill axis (+ = along tool z, into the material); a cylinder
  tolerance does not limit it (shown for information);
* ``m``: the tolerance metric ``sqrt(dX^T T dX)`` (eq. 3.11; whatever the study's primary metric;
  None without a tolerance, the largest translation then decides the point); for the cylinder of eq. C.17
  ``m = sqrt(radial_entry^2 + radial_depth^2) / radius``, so m <= 1 is the tolerance;
* ``expected_m2``: E[m^2] over the wrench distribution (eq. C.25; the ``expected_tolerance``
  metric), at the same configurations (its worst point along the feed).

The *naive* configuration of a hole (:func:`stiffopt.optimise.nearest.nearest_configuration`) is
the IK solution nearest to the home configuration ``task.home_q``; the gain is
``m_naive / m`` per hole (and for the worst hole, tolerance metric m), > 1 when the optimised
program is better.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..config import MetricSpec
from ..errors import StiffoptError
from ..optimise.nearest import home_configuration, nearest_configuration
from ..optimise.search import evaluate_strokes

__all__ = ["process_statement", "deflection_components", "hole_physics", "naive_hole",
           "physical_summary"]

UM = 1e6


def _tolerance_spec(config: dict) -> dict:
    t = (config.get("process") or {}).get("tolerance")
    return t if isinstance(t, dict) else {}


def process_statement(robot, process, config: dict) -> dict:
    """The process as an engineer states it: tolerance (type; ``radius_mm``, ``length_mm`` for a
    cylinder, other lengths in mm, angles in deg), wrench (``mean_force_N``, ``mean_moment_Nm``,
    ``std_force_N``, ``std_moment_Nm``: per TCP axis; ``type``), tool offset (``xyz_mm`` and
    ``rpy_deg`` of the TCP in the tip/flange frame), and the frame they are given in."""
    from scipy.spatial.transform import Rotation

    tol = _tolerance_spec(config)
    t_out: dict[str, Any] = {"type": tol.get("type"), "description": getattr(process.tolerance, "description", None)
                             or repr(process.tolerance)}
    for k, v in tol.items():
        if k == "type":
            continue
        if k in ("radius", "length") and isinstance(v, (int, float)):
            t_out[f"{k}_mm"] = float(v) * 1e3
        elif k == "angle" and isinstance(v, (int, float)):
            t_out["angle_deg"] = float(np.degrees(v))
        else:
            t_out[k] = v
    w = process.wrench
    wspec = (config.get("process") or {}).get("wrench")
    mean = np.asarray(w.mean, float) if w is not None else np.zeros(6)
    cov = np.asarray(w.cov, float) if w is not None else np.zeros((6, 6))
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    T = np.asarray(robot.T_tip_tcp, float)
    return {"frame": "TCP (drill tip), TCP axes: z = drill axis",
            "tolerance": t_out,
            "wrench": {"type": wspec.get("type") if isinstance(wspec, dict) else None,
                       "mean_force_N": mean[:3].tolist(), "mean_moment_Nm": mean[3:].tolist(),
                       "std_force_N": std[:3].tolist(), "std_moment_Nm": std[3:].tolist(),
                       "force_magnitude_N": float(np.linalg.norm(mean[:3]))},
            "tool": {"xyz_mm": (T[:3, 3] * 1e3).tolist(),
                     "rpy_deg": Rotation.from_matrix(T[:3, :3]).as_euler("xyz", degrees=True).tolist(),  # URDF rpy
                     "frame": f"TCP in the {robot.tip} frame"}}


def deflection_components(dX, length: float | None) -> dict:
    """``radial_entry_um``, ``radial_depth_um`` (None without a length), ``axial_um`` of TCP
    displacements dX (..., 6) ``[dx dy dz rx ry rz]`` (m, rad) in TCP axes (see the module
    docstring)."""
    d = np.asarray(dX, float)
    out = {"radial_entry_um": np.hypot(d[..., 0], d[..., 1]) * UM, "axial_um": d[..., 2] * UM,
           "radial_depth_um": None}
    if length is not None:
        out["radial_depth_um"] = np.hypot(d[..., 0] + length * d[..., 4], d[..., 1] - length * d[..., 3]) * UM
    return out


def _length(config: dict) -> float | None:
    tol = _tolerance_spec(config)
    if tol.get("type") == "cylinder":
        return float(tol.get("length", 0.0))
    return None


def _feed(robot, task, q, metric, process, options, checker):
    """``(offsets (k,) m, Q (k, n) rad, m (k,), feasible, reason)`` of the hole's feed from q."""
    q = np.asarray(q, float)
    if task.stroke is None:
        m = float(np.asarray(metric.evaluate(robot, q[None], process), float).reshape(-1)[0])
        return np.zeros(1), q[None], np.array([m]), True, ""
    sr = evaluate_strokes(robot, task, q[None], metric, process, options, checker)[0]
    return sr.offsets, sr.q, np.asarray(sr.metric, float), bool(sr.feasible), sr.reason


def hole_physics(robot, task, q, process, config: dict, metric, options, checker=None,
                 expected_metric=None) -> dict:
    """One hole's numbers at configuration q (n,) rad (see the module docstring): the feed from q
    (``stroke_points``), the deciding point's ``offset_mm``, ``m``, deflections in um, ``expected_m2``
    and the ``dX`` (m, rad; TCP axes) behind them."""
    w = np.asarray(process.wrench.mean, float) if process.wrench is not None else np.zeros(6)
    if metric is None:  # no tolerance: the feed followed with a stand-in metric, the largest deflection decides
        offs, Q, _, feasible, reason = _feed(robot, task, q, MetricSpec(name="translational_isometry").build(),
                                             process, options, checker)
        ok = np.all(np.isfinite(Q), axis=1)
        D = np.full((len(Q), 6), np.nan)
        if ok.any():
            D[ok] = np.asarray(robot.deflection(Q[ok], np.broadcast_to(w, (int(ok.sum()), 6)), axes="tcp"), float)
        m = np.linalg.norm(D[:, :3], axis=1)
    else:
        offs, Q, m, feasible, reason = _feed(robot, task, q, metric, process, options, checker)
        ok = np.all(np.isfinite(Q), axis=1) & np.isfinite(m)
    out: dict[str, Any] = {"q_rad": np.asarray(q, float).tolist(), "feasible": feasible, "reason": reason,
                           "stroke_points": int(offs.size)}
    if not ok.any():
        return {**out, "m": None}
    k = int(np.flatnonzero(ok)[np.argmax(m[ok])])
    dX = np.asarray(robot.deflection(Q[k], w, axes="tcp"), float)
    comp = deflection_components(dX, _length(config))
    out.update(offset_mm=float(offs[k] * 1e3), m=float(m[k]) if metric is not None else None,
               q_deciding_rad=Q[k].tolist(), dX_tcp=dX.tolist(),
               radial_entry_um=float(comp["radial_entry_um"]), axial_um=float(comp["axial_um"]),
               radial_depth_um=None if comp["radial_depth_um"] is None else float(comp["radial_depth_um"]))
    if expected_metric is not None:
        e = np.asarray(expected_metric.evaluate(robot, Q[ok], process), float).reshape(-1)
        out["expected_m2"] = float(np.max(e)) if e.size else None
    return out


def naive_hole(robot, task, process, config: dict, metric, options, checker=None, home_q=None,
               expected_metric=None) -> dict:
    """The naive configuration of one hole (nearest IK to home) and its :func:`hole_physics`
    (``{"error": ...}`` when there is none)."""
    try:
        nr = nearest_configuration(robot, task, home_q, limit_margin=options.limit_margin, checker=checker,
                                   clearance=options.clearance, seed=options.seed)
    except StiffoptError as exc:
        return {"error": str(exc), "m": None}
    out = hole_physics(robot, task, nr.q, process, config, metric, options, checker, expected_metric)
    out["distance_from_home_rad"] = nr.distance
    return out


def _named_metric(ctx, robot, process, name: str):
    """The metric ``name`` (the study's own if it lists it, else built); None when the process does
    not fit it (e.g. no tolerance)."""
    if name in ctx.metric_names:
        return ctx.metrics[ctx.metric_names.index(name)]
    if process.tolerance is None or process.wrench is None:
        return None
    try:
        m = MetricSpec(name=name).build()
        m.check_compatible(robot, process)
    except StiffoptError:
        return None
    return m


def _expected_metric(ctx, robot, process):
    """The ``expected_tolerance`` metric (E[m^2], eq. C.25): the study's own if it lists it, else
    built; None when the process has no tolerance or wrench."""
    return _named_metric(ctx, robot, process, "expected_tolerance")


def physical_summary(res, program, ctx) -> dict:
    """The report's physical numbers for a planned :class:`~stiffopt.study.program.Program`:
    ``process`` (:func:`process_statement`), ``home_q_rad``, ``holes`` (per hole: ``program`` =
    :func:`hole_physics` at the program's configuration, ``study_best_m`` = the study's per-hole
    optimum, ``naive`` = :func:`naive_hole`, ``gain`` = naive m / program m), ``worst`` (the
    worst hole of each and the worst-hole gain), and the conventions in words."""
    robot, process = ctx.robot, ctx.process
    metric = _named_metric(ctx, robot, process, "tolerance")  # m, whatever the primary metric
    tp, r = program.toolpath, program.result
    home_cfg = (res.config.get("task") or {}).get("home_q")
    home = home_configuration(robot, home_cfg)
    em = _expected_metric(ctx, robot, process)
    prim = res.metrics[res.primary]
    holes = []
    for i, t in enumerate(program.targets):
        task = tp.tasks[i]
        ph = hole_physics(robot, task, r.q[i], process, res.config, metric, program.options, program.checker, em)
        nv = naive_hole(robot, task, process, res.config, metric, program.options, program.checker, home, em)
        gain = (nv["m"] / ph["m"]) if (nv.get("m") is not None and ph.get("m")) else None
        best = float(prim.best[t]) if res.primary == "tolerance" else None
        holes.append({"hole": int(program.holes[i]), "target": int(t), "study_best_m": best,
                      "program": ph, "naive": nv, "gain": gain})

    def worst(key):
        vals = [h[key]["m"] for h in holes if h[key].get("m") is not None]
        return float(max(vals)) if len(vals) == len(holes) else None

    wp, wn = worst("program"), worst("naive")
    return {"process": process_statement(robot, process, res.config), "home_q_rad": home.tolist(),
            "home_q_source": "task.home_q" if home_cfg is not None else "default: zero configuration clipped into the joint limits",
            "holes": holes,
            "worst": {"program_m": wp, "naive_m": wn, "gain": (wn / wp) if (wp and wn is not None) else None,
                      "study_best_m": (float(max(h["study_best_m"] for h in holes))
                                       if all(h["study_best_m"] is not None for h in holes) else None)},
            "deflection_axes": "TCP (drill tip), TCP axes (z = drill axis); radial = across the hole axis, "
                               "axial = along it; under the mean process wrench, at the stroke point with "
                               "the largest m",
            "gain_definition": "gain = m(naive) / m(program): naive = the IK solution nearest the home "
                               "configuration (docs/study.md)"}
