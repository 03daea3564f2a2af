"""Inverse kinematics: a solver interface and a batched numeric solver.

:class:`IKSolver` is the extension point: ``solve(robot, T_targets, seeds) -> (q, success)`` for full
6-D TCP poses. An analytic solver (e.g. the SRS / arm-angle IK of 7-DOF arms like the iiwa, which
would read the arm angle from the seed) can replace :class:`NumericIK` in the global stage of
:func:`stiffopt.optimise.optimise`: as an object (``SearchOptions(ik=...)``) or by the name of an
entry point of the group ``stiffopt.ik_solvers`` (``search: {ik: NAME}`` in a task or study file;
``numeric`` is :class:`NumericIK`), built by :meth:`IKSolver.for_search`; conformance check
:func:`stiffopt.testing.check_ik_solver`.

:class:`NumericIK` is damped least squares / Levenberg-Marquardt on the batched geometric
Jacobian of :mod:`stiffopt.kinematics`, run for every seed at once. The residual is expressed in
the target frame, rows ``[x y z rx ry rz]``; rows can be freed (rotation about target z, offset
along target z within a range), which is how the same code projects onto a task's constraint
manifold. Joint limits are respected by projection (clipping) after every step.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, ShapeError
from ..geometry import quat_from_rotation
from ..plugins import IK_SOLVERS, PluginError
from ..kinematics import use_compiled

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["IKSolver", "NumericIK", "ik_solver", "task_residual", "joint_bounds"]

Array = NDArray[np.float64]


class IKSolver(ABC):
    """Inverse kinematics for full TCP poses, batched over targets."""

    @abstractmethod
    def solve(self, robot: "Robot", T_targets: ArrayLike, seeds: ArrayLike) -> tuple[Array, NDArray[np.bool_]]:
        """Solve ``robot.fk(q) = T_targets`` from ``seeds``.

        Args:
            robot: the robot (TCP included).
            T_targets: (B, 4, 4) target ``T_base_tcp`` poses.
            seeds: (B, n) rad, one seed per target (an analytic solver may use it to pick the
                branch and redundancy parameter).

        Returns:
            ``(q (B, n), success (B,))``; ``q`` within the joint limits where ``success``.
        """

    @classmethod
    def for_search(cls, *, max_iter: int, margin: float, stall: int = 0) -> "IKSolver":
        """The solver the search uses when it is selected by name (``search.ik``): ``max_iter``
        is ``search.ik_iters``, ``margin`` the joint-limit margin (rad) and ``stall`` the early
        stop of :class:`NumericIK`; a solver without such settings ignores them (default ``cls()``)."""
        return cls()


def ik_solver(ik: "IKSolver | str | None", *, max_iter: int, margin: float, stall: int = 0) -> IKSolver:
    """The IK solver ``ik`` names: an :class:`IKSolver` as it is, a name of the entry-point group
    ``stiffopt.ik_solvers`` built by :meth:`IKSolver.for_search`, None the built-in ``numeric``.

    Raises:
        UnknownNameError: no such solver (installed ones listed).
        PluginError: the entry point is not an IKSolver subclass (one line naming it).
    """
    if ik is None:
        return NumericIK.for_search(max_iter=max_iter, margin=margin, stall=stall)
    if not isinstance(ik, str):
        return ik
    cls = IK_SOLVERS.get(ik)
    if not (isinstance(cls, type) and issubclass(cls, IKSolver)):
        raise PluginError(f"IK solver plugin {ik!r} ({cls!r}) is not an IKSolver subclass "
                          "(stiffopt.optimise.IKSolver)")
    solver = cls.for_search(max_iter=max_iter, margin=margin, stall=stall)
    if not isinstance(solver, IKSolver):
        raise PluginError(f"IK solver plugin {ik!r}: {cls.__name__}.for_search returned "
                          f"{type(solver).__name__}, not an IKSolver")
    return solver


def joint_bounds(robot: "Robot", margin: float = 0.0) -> tuple[Array, Array]:
    """Joint bounds shrunk by ``margin`` (rad); unlimited joints get ``[-2 pi, 2 pi]`` for sampling."""
    lo = np.where(np.isfinite(robot.lower), robot.lower + margin, -2 * np.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper - margin, 2 * np.pi)
    bad = lo > hi
    if np.any(bad):
        j = int(np.argmax(bad))
        raise InputError(f"joint limit margin {margin} rad is larger than half the range of joint "
                         f"{robot.joint_names[j]!r}")
    return lo, hi


def _rotvec(R: Array) -> Array:
    """Rotation vectors (..., 3) of rotations (..., 3, 3), angle in [0, pi].

    ``theta / sin(theta) * vee(R - R^T) / 2`` away from pi; the quaternion route near pi."""
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1) * 0.5
    c = (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0) * 0.5
    s = np.linalg.norm(w, axis=-1)
    th = np.arctan2(s, c)
    scale = np.where(s > 1e-12, th / np.maximum(s, 1e-300), 1.0)
    out = w * scale[..., None]
    near_pi = c < -0.99
    if np.any(near_pi):
        qt = quat_from_rotation(R[near_pi])
        v = qt[..., 1:]
        sv = np.linalg.norm(v, axis=-1)
        ang = 2 * np.arctan2(sv, qt[..., 0])
        out[near_pi] = v * np.where(sv > 1e-12, ang / np.maximum(sv, 1e-300), 0.0)[..., None]
    return out


def task_residual(T_base_tcp: Array, J_base: Array, T_base_target: Array, *,
                  free_rotation: bool = False, axial: tuple[float, float] = (0.0, 0.0)
                  ) -> tuple[Array, Array]:
    """Pose residual in the target frame and its Jacobian.

    Args:
        T_base_tcp: (B, 4, 4) TCP poses; J_base: (B, 6, n) Jacobians at the TCP, base axes.
        T_base_target: (B, 4, 4) or (4, 4) targets.
        free_rotation: rotation about target z is free (row ``rz`` is zero).
        axial: allowed range of the offset along target z, m (row ``z`` is the distance outside it).

    Returns:
        ``(r (B, 6), Jr (B, 6, n))``: position error (m) and rotation vector (rad) of the TCP
        relative to the target, target axes; ``Jr`` is their first-order Jacobian
        ``[R_t^T J_v; R_t^T J_w]`` with the freed rows zeroed.
    """
    B = T_base_tcp.shape[:-2]
    RtT = np.swapaxes(T_base_target[..., :3, :3], -1, -2)
    r = np.empty(B + (6,))
    Jr = np.empty(B + (6, J_base.shape[-1]))
    dp = T_base_tcp[..., :3, 3] - T_base_target[..., :3, 3]
    r[..., :3] = (RtT @ dp[..., None])[..., 0]
    Jr[..., :3, :] = RtT @ J_base[..., :3, :]
    Jr[..., 3:, :] = RtT @ J_base[..., 3:, :]
    Rerr = RtT @ T_base_tcp[..., :3, :3]  # TCP orientation in target axes
    if free_rotation:
        zx, zy, zz = Rerr[..., 0, 2], Rerr[..., 1, 2], Rerr[..., 2, 2]
        s = np.sqrt(zx * zx + zy * zy)  # |e_z x z|
        ang = np.arctan2(s, zz)
        scale = np.where(s > 1e-12, ang / np.maximum(s, 1e-300), 1.0)
        r[..., 3] = -zy * scale
        r[..., 4] = zx * scale
        r[..., 5] = 0.0
        anti = (s <= 1e-12) & (zz < 0)
        if np.any(anti):
            r[anti, 3:] = [np.pi, 0.0, 0.0]
        Jr[..., 5, :] = 0.0
    else:
        r[..., 3:] = _rotvec(Rerr)
    lo, hi = axial
    if hi > lo:
        ez = r[..., 2]
        clipped = np.clip(ez, lo, hi)
        inside = ez == clipped
        r[..., 2] = ez - clipped
        Jr[..., 2, :] *= (~inside)[..., None]
    elif lo != 0.0:
        r[..., 2] -= lo
    return r, Jr


def _dls_step(J: Array, r: Array, lam: Array, eye6: Array) -> Array:
    """Damped least-squares step ``-J^T (J J^T + lam I)^-1 r``; J (B, 6, n), r (B, 6) -> (B, n)."""
    Jt = np.swapaxes(J, 1, 2)
    A = J @ Jt + lam[:, None, None] * eye6
    return -(Jt @ np.linalg.solve(A, r[..., None]))[..., 0]


@dataclass
class NumericIK(IKSolver):
    """Batched damped-least-squares (Levenberg-Marquardt) IK from the geometric Jacobian.

    Each iteration solves ``(Jr Jr^T + lambda I) y = r``, ``dq = -Jr^T y`` for every seed at once,
    with ``lambda = mu |r|^2`` (Sugihara-style damping) and ``mu`` adapted per seed (accepted
    steps halve it, rejected steps revert and multiply it by 4). Steps are capped at ``max_step``
    (rad, infinity norm) and clipped into the joint limits shrunk by ``margin``.

    Attributes:
        max_iter: iterations.
        tol_pos: converged when the position error is below this, m.
        tol_rot: ... and the rotation error below this, rad.
        max_step: largest joint step per iteration, rad.
        margin: joint-limit margin kept by the solution, rad.
        stall: stop a seed early when its squared residual has not halved over the last
            ``stall`` iterations while its residual is still above 1e3 times the tolerances (a
            start in the basin of an unreachable pose, or pinned at a joint limit); 0: never.
        compiled: use the compiled (numba) loop of :func:`stiffopt._kernels.solve_lm` (same
            algorithm, every seed iterated in compiled code); ``None``: when
            :func:`stiffopt.kinematics.use_compiled` says so. ``False``: the numpy reference path.
    """

    max_iter: int = 80
    tol_pos: float = 1e-8
    tol_rot: float = 1e-7
    max_step: float = 0.4
    margin: float = 0.0
    compiled: bool | None = None
    stall: int = 0

    @classmethod
    def for_search(cls, *, max_iter: int, margin: float, stall: int = 0) -> "NumericIK":
        return cls(max_iter=max_iter, margin=margin, stall=stall)

    def solve(self, robot: "Robot", T_targets: ArrayLike, seeds: ArrayLike) -> tuple[Array, NDArray[np.bool_]]:
        T = np.asarray(T_targets, dtype=float)
        q0 = np.asarray(seeds, dtype=float)
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise ShapeError(f"T_targets must have shape (B, 4, 4), got {T.shape}")
        if q0.shape != (T.shape[0], robot.n):
            raise ShapeError(f"seeds must have shape ({T.shape[0]}, {robot.n}), got {q0.shape}")
        q, ok, _ = self.solve_task(robot, T, q0)
        return q, ok

    def _use_compiled(self) -> bool:
        if self.compiled is not None:
            return bool(self.compiled)
        return use_compiled()

    def solve_task(self, robot: "Robot", T_targets: Array, seeds: Array, *,
                   free_rotation: bool = False, axial: tuple[float, float] = (0.0, 0.0),
                   max_iter: int | None = None, bounds: tuple[Array, Array] | None = None,
                   ) -> tuple[Array, NDArray[np.bool_], int]:
        """IK onto a task with free rows (see :func:`task_residual`).

        Args:
            T_targets: (B, 4, 4) or (4, 4) target frames.
            seeds: (B, n) rad.
            bounds: joint bounds ``(lo, hi)``; default the limits shrunk by ``margin``.

        Returns:
            ``(q (B, n), converged (B,), iterations)``.
        """
        lo, hi = bounds if bounds is not None else joint_bounds(robot, self.margin)
        iters = self.max_iter if max_iter is None else max_iter
        stall = int(self.stall)
        if self._use_compiled():
            from .._kernels import solve_lm

            return solve_lm(robot.chain, T_targets, seeds, free_rotation=free_rotation, axial=axial,
                            lo=lo, hi=hi, max_iter=iters, tol_pos=self.tol_pos, tol_rot=self.tol_rot,
                            max_step=self.max_step, stall=stall)
        q = np.clip(np.array(seeds, dtype=float), lo, hi)
        B = q.shape[0]
        T_targets = np.asarray(T_targets, dtype=float)
        shared = T_targets.ndim == 2  # one target for every seed: no per-seed indexing
        Tt = T_targets if shared else np.broadcast_to(T_targets, (B, 4, 4))

        def evaluate(qq, TT):
            Tq, J = robot.fk_and_jacobian(qq, check=False)
            return task_residual(Tq, J, TT, free_rotation=free_rotation, axial=axial)

        r, Jr = evaluate(q, Tt)
        err = np.einsum("bi,bi->b", r, r)
        mu = np.ones(B)
        done = (np.linalg.norm(r[:, :3], axis=1) < self.tol_pos) & (np.linalg.norm(r[:, 3:], axis=1) < self.tol_rot)
        eye6 = np.eye(6)
        it = 0
        idx = np.flatnonzero(~done)
        hist = np.empty((max(stall, 1) + 1, B))
        tol2 = self.tol_pos ** 2 + self.tol_rot ** 2
        while it < iters and idx.size:
            if stall > 0:
                hist[it % (stall + 1), idx] = err[idx]
            it += 1
            Ji, ri, qi = Jr[idx], r[idx], q[idx]
            lam = mu[idx] * err[idx] + 1e-12
            dq = _dls_step(Ji, ri, lam, eye6)
            # joints at a bound that the step pushes outwards are frozen and the step recomputed
            blocked = ((qi <= lo + 1e-12) & (dq < 0)) | ((qi >= hi - 1e-12) & (dq > 0))
            rows = np.flatnonzero(blocked.any(axis=1))
            if rows.size:
                Jb = Ji[rows] * (~blocked[rows])[:, None, :]
                dq[rows] = _dls_step(Jb, ri[rows], lam[rows], eye6)
            big = np.max(np.abs(dq), axis=1)
            dq *= np.minimum(1.0, self.max_step / np.maximum(big, 1e-300))[:, None]
            qn = np.clip(q[idx] + dq, lo, hi)
            rn, Jn = evaluate(qn, Tt if shared else Tt[idx])
            en = np.einsum("bi,bi->b", rn, rn)
            acc = en < err[idx]
            ia = idx[acc]
            q[ia], r[ia], Jr[ia], err[ia] = qn[acc], rn[acc], Jn[acc], en[acc]
            mu[ia] = np.maximum(mu[ia] * 0.5, 1e-4)
            mu[idx[~acc]] *= 4.0
            stuck = mu[idx] > 1e8
            if stall > 0 and it > stall:  # no halving in `stall` iterations, far from converged
                e = err[idx]
                stuck |= (e > 0.5 * hist[(it - stall) % (stall + 1), idx]) & (e > 1e6 * tol2)
            conv = (np.linalg.norm(r[idx, :3], axis=1) < self.tol_pos) & (np.linalg.norm(r[idx, 3:], axis=1) < self.tol_rot)
            done[idx[conv]] = True
            idx = idx[~(conv | stuck)]
        return q, done, it
