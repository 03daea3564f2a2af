"""The motion of a reconfiguration: planned collision free in joint space, timed at the velocity limits.

A reconfiguration (a move between consecutive waypoints that is not continuous, see
:mod:`stiffopt.path.problem`) is a free joint-space motion. Drilling: from the retract
configuration of hole i to that of hole i + 1 (the tool is out of the material); milling: from the
configuration of waypoint i to that of waypoint i + 1 (the tool leaves the contour: retract it
before, the export flags the motion).

1. The straight joint-space line is tried first: it is the motion when every sample of it, no
   joint changing more than ``resolution`` rad between samples, is collision free.
2. Otherwise OMPL's RRT-Connect (``ompl.geometric.RRTConnect``, the Open Motion Planning Library's
   Python bindings) plans in the joint box shrunk by the limit margin, with the project's collision
   checker as the state validity checker (clearance >= ``search.clearance``) and a motion checking
   resolution of ``resolution`` rad; the path is shortcut-simplified by OMPL.
3. The result is checked again at samples no more than ``resolution`` rad apart in every joint
   (both ends included); a path failing that check is not used.

Timing: every straight segment of the motion takes ``max_j |dq_j| / v_max_j`` (URDF velocity
limits), so one joint moves at its limit along each segment (the export scales by
``velocity_scale``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from .drilling import transfer_samples

__all__ = ["plan_motion", "motion_times", "motion_collision_free", "plan_reconfiguration_motions"]

Array = NDArray[np.float64]
_SEEDED = False
RESOLUTION = 0.01  # rad: the finest joint change between checked samples of a reconfiguration motion


def motion_collision_free(tp, motion: Array, resolution: float = RESOLUTION) -> bool:
    """Every sample of the piecewise-linear joint motion (m, n), no joint changing more than
    ``resolution`` rad between samples, is within the joint limits (with margin) and collision free."""
    S = np.vstack(transfer_samples(motion[:-1], motion[1:], resolution)) if motion.shape[0] > 1 else motion
    lo, hi = tp.bounds
    if not np.all((S >= lo - 1e-9) & (S <= hi + 1e-9)):
        return False
    return bool(np.all(tp.collision_free(S)))


def motion_times(motion: Array, velocity_limit: Array, velocity_scale: float = 1.0) -> Array:
    """(m,) s: each straight segment at the joints' velocity limits (module docstring)."""
    v = np.asarray(velocity_limit, float) * velocity_scale
    v = np.where(np.isfinite(v) & (v > 0), v, np.inf)
    dt = np.max(np.abs(np.diff(motion, axis=0)) / v, axis=1) if motion.shape[0] > 1 else np.empty(0)
    return np.concatenate([[0.0], np.cumsum(dt)])


def plan_motion(tp, qa: Array, qb: Array, *, seed: int = 0, time_limit: float = 5.0,
                resolution: float = RESOLUTION) -> tuple[Array | None, str]:
    """A collision-free joint motion from ``qa`` to ``qb`` (n,) rad: ``(motion (m, n) or None, note)``."""
    qa, qb = np.asarray(qa, float), np.asarray(qb, float)
    line = np.stack([qa, qb])
    if not motion_collision_free(tp, qa[None]) or not motion_collision_free(tp, qb[None]):
        return None, "not planned: an end of the motion collides"
    if motion_collision_free(tp, line, resolution):
        return line, "straight joint-space line (collision free)"
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError:
        return None, "not planned: OMPL's Python bindings are not installed (pip install ompl)"
    n = qa.size
    lo, hi = tp.bounds
    ou.setLogLevel(ou.LOG_NONE)
    global _SEEDED
    if not _SEEDED:  # OMPL takes one seed per process, before its first random number
        ou.RNG.setSeed(int(seed) + 1)
        _SEEDED = True
    space = ob.RealVectorStateSpace(n)
    b = ob.RealVectorBounds(n)
    for j in range(n):
        b.setLow(j, float(lo[j]))
        b.setHigh(j, float(hi[j]))
    space.setBounds(b)
    ss = og.SimpleSetup(space)

    def valid(state) -> bool:
        q = np.array([state[j] for j in range(n)])
        return bool(tp.collision_free(q[None])[0])

    ss.setStateValidityChecker(valid)
    start, goal = space.allocState(), space.allocState()
    for j in range(n):
        start[j], goal[j] = float(qa[j]), float(qb[j])
    ss.setStartAndGoalStates(start, goal)
    si = ss.getSpaceInformation()
    # the resolution is a fraction of the space's extent (Euclidean): at most `resolution` rad per joint
    si.setStateValidityCheckingResolution(resolution / space.getMaximumExtent())
    ss.setPlanner(og.RRTConnect(si))
    solved = ss.solve(float(time_limit))
    motion = None
    if solved and ss.haveExactSolutionPath():
        ss.simplifySolution()
        p = ss.getSolutionPath()
        motion = np.array([[p.getState(k)[j] for j in range(n)] for k in range(p.getStateCount())])
    del ss, si, space, start, goal, b  # release the bindings' objects while their owners live
    if motion is None:
        return None, f"not planned: OMPL RRT-Connect found no collision-free motion in {time_limit:g} s"
    motion[0], motion[-1] = qa, qb
    if not motion_collision_free(tp, motion, resolution):
        return None, "not planned: the RRT-Connect motion collides between its checked states"
    return motion, f"OMPL RRT-Connect, {motion.shape[0]} joint-space waypoints, checked every {resolution:g} rad"


def plan_reconfiguration_motions(tp, Q: Array, recs: list, *, seed: int = 0, time_limit: float = 5.0) -> list:
    """The reconfigurations ``recs`` of the path Q (W, n) with their planned motions and times."""
    out = []
    for r in recs:
        i = r.after
        if tp.kind == "drilling":
            R, ok, why = tp.retract_configs(Q[[i, i + 1]])
            if not np.all(ok):
                k = int(np.argmin(ok))
                out.append(dataclasses.replace(r, plan_note=f"not planned: hole {i + k}: {why[k]}"))
                continue
            qa, qb = R[0], R[1]
        else:
            qa, qb = Q[i], Q[i + 1]
        motion, note = plan_motion(tp, qa, qb, seed=seed + i, time_limit=time_limit)
        times = None if motion is None else motion_times(motion, tp.robot.velocity_limit)
        out.append(dataclasses.replace(r, motion=motion, times=times, plan_note=note))
    return out
