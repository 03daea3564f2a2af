"""The motion of a drilling path around its holes: approach, feed, retract and transfer.

At every hole the tool comes down its axis from the *retract point* (``retract`` m above the entry
point, or the stroke's approach start if that is higher), feeds through the stroke
(``-approach .. depth + exit``, followed from the hole's configuration by
:func:`stiffopt.optimise.evaluate_strokes`) and goes back up the same line to the retract point.
Between holes the robot moves in a straight joint-space line from one hole's retract
configuration to the next hole's (the *transfer*), collision checked at samples no more than
``TRANSFER_RESOLUTION`` rad apart in every joint (both ends included).

Offsets ``s`` are along the tool axis (target z), m, positive into the material; the TCP of a
configuration at offset s is the hole's TCP pose translated by ``s`` along its axis (the
orientation is kept, as in the stroke).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..optimise import NumericIK
from ..optimise.search import evaluate_strokes

__all__ = ["HolePoint", "TRANSFER_RESOLUTION", "RETRACT_STEP", "retract_line", "transfer_samples", "hole_points"]

Array = NDArray[np.float64]
TRANSFER_RESOLUTION = 0.02  # rad: largest joint change between collision-checked transfer samples
RETRACT_STEP = 5e-3  # m: largest spacing of the IK steps along the approach/retract line


@dataclass(frozen=True)
class HolePoint:
    """One exported point of a hole: ``phase`` ("approach", "feed", "retract"), axial ``offset``
    (m, + into the material), TCP position ``xyz`` (m, base frame), ``q`` (n,) rad and the metric
    value there (NaN outside the feed)."""

    hole: int
    phase: str
    offset: float
    xyz: Array
    q: Array
    metric: float = float("nan")


def retract_offsets(distance: float) -> Array:
    """Offsets (k,) from 0 (exclusive) up to ``-distance`` (inclusive), at most RETRACT_STEP apart."""
    if distance <= 0:
        return np.empty(0)
    k = max(1, int(np.ceil(distance / RETRACT_STEP - 1e-9)))
    return -np.linspace(0.0, distance, k + 1)[1:]


def retract_line(tp, Q: Array) -> tuple[Array, NDArray[np.bool_], list[str]]:
    """Follow the tool axis from the hole configurations Q (B, n) up to the retract point.

    Returns:
        ``(L (B, k + 1, n), ok (B,), reasons)``: L[:, 0] = Q, L[:, -1] the retract configuration
        (rad); ok: every step solved by IK within the joint-limit and singularity margins, no joint
        moving more than ``max_joint_step`` of the stroke (or of the path) per step, collision free.
    """
    Q = np.atleast_2d(np.asarray(Q, float))
    B, n = Q.shape
    offs = retract_offsets(tp.retract_distance)
    L = np.repeat(Q[:, None, :], offs.size + 1, axis=1)
    ok = np.all(np.isfinite(Q), axis=1)
    reasons = ["" if o else "configuration is not finite" for o in ok]
    if offs.size == 0 or not np.any(ok):
        if np.any(ok):
            free = tp.collision_free(Q[ok])
            for r, f in zip(np.flatnonzero(ok), free):
                if not f:
                    ok[r], reasons[r] = False, "collision at the hole"
        return L, ok, reasons
    st = tp.tasks[0].stroke
    jump = min(st.max_joint_step if st is not None else tp.max_joint_step, tp.max_joint_step)
    solver = NumericIK(max_iter=30, tol_pos=1e-9, tol_rot=1e-8, max_step=jump, margin=tp.options.limit_margin)
    T0 = tp.robot.fk(np.where(np.isfinite(Q), Q, 0.0), check=False)
    z = T0[:, :3, 2]
    for j, s in enumerate(offs, start=1):
        a = np.flatnonzero(ok)
        if a.size == 0:
            break
        T = T0[a].copy()
        T[:, :3, 3] += s * z[a]
        qi, conv, _ = solver.solve_task(tp.robot, T, L[a, j - 1])
        step = np.max(np.abs(qi - L[a, j - 1]), axis=1)
        good = conv & (step <= jump) & tp.robot.within_limits(qi, tp.options.limit_margin - 1e-9)
        for k, g in zip(a, good):
            if not g:
                ok[k], reasons[k] = False, f"retract point {-s * 1e3:.3g} mm above the hole not reached continuously"
        L[a[good], j:] = qi[good][:, None, :]
    a = np.flatnonzero(ok)
    if a.size:  # every point of the line, hole included, collision free
        free = tp.collision_free(L[a].reshape(-1, n)).reshape(a.size, -1).all(axis=1)
        for k, f in zip(a, free):
            if not f:
                ok[k], reasons[k] = False, "collision on the approach/retract line"
    return L, ok, reasons


def transfer_samples(Ra: Array, Rb: Array, resolution: float = TRANSFER_RESOLUTION) -> list[Array]:
    """Per pair, the straight joint-space samples (m_p, n) from Ra[p] to Rb[p], ends included,
    no joint changing more than ``resolution`` rad between samples."""
    out = []
    for a, b in zip(np.atleast_2d(Ra), np.atleast_2d(Rb)):
        m = max(1, int(np.ceil(np.max(np.abs(b - a)) / resolution - 1e-12)))
        t = np.linspace(0.0, 1.0, m + 1)
        out.append(a[None, :] + t[:, None] * (b - a)[None, :])
    return out


def hole_points(tp, i: int, q: Array) -> list[HolePoint]:
    """The exported points of hole i from its configuration q (n,): approach (retract point down
    to the stroke start), feed (the stroke, or the entry point alone), retract (back up)."""
    q = np.asarray(q, float)
    task = tp.tasks[i]
    T0 = tp.robot.fk(q[None], check=False)[0]
    z = T0[:3, 2]

    def xyz(s: float) -> Array:
        return T0[:3, 3] + s * z

    approach = task.stroke.approach if task.stroke is not None else 0.0
    if task.stroke is not None:
        sr = evaluate_strokes(tp.robot, task, q[None], tp.metric, tp.processes[i], tp.options, tp.checker)[0]
        feed = [HolePoint(i, "feed", float(s), xyz(s), sr.q[k], float(sr.metric[k])) for k, s in enumerate(sr.offsets)]
    else:
        m = float(tp.values(np.array([i]), q[None])[0])
        feed = [HolePoint(i, "feed", 0.0, xyz(0.0), q, m)]
    L, _, _ = retract_line(tp, q)
    offs = np.r_[0.0, retract_offsets(tp.retract_distance)]
    keep = offs < -approach - 1e-12  # the line above the stroke's own start
    up = [HolePoint(i, "retract", float(s), xyz(s), L[0, k]) for k, s in enumerate(offs) if keep[k]]
    down = [HolePoint(i, "approach", p.offset, p.xyz, p.q) for p in reversed(up)]
    # after the feed the tool goes back up the line: the stroke points above the entry in reverse
    back = [HolePoint(i, "retract", p.offset, p.xyz, p.q) for p in reversed(feed[:-1])]
    return down + feed + back + up
