"""Simplified virtual joint model (VJM), thesis section 2.2 and appendix B: only the joints are
compliant, each a linear torsion (or axial) spring (eq. B.3); links, tool and base are rigid."""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

import numpy as np

from .. import kinematics as kin
from .base import (Array, Axes, ElementDeflections, StiffnessModel, check_axes, check_wrench,
                   expected_from_tolerance, wrench_factors)

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["VJM", "vjm_compliance"]



def _axes_mode(axes) -> int:
    """vjm_one's mode bits for ``axes``: check the joint limits (4), TCP axes (8); -1 for anything
    but 'base' or 'tcp' (the checked generic path then reports it)."""
    if type(axes) is str:
        return 4 if axes == "base" else 12 if axes == "tcp" else -1
    return -1

_ZERO6 = np.zeros(6)


def _one(robot: "Robot", q, wrench, axes, checked: bool) -> Array | None:
    """One configuration in one compiled call (``_kernels.vjm_one``): C_x (wrench None) or dX,
    with ``checked`` also the joint-limit check; None when the inputs are not a plain float64
    q (n,) (and wrench (6,)), numba is off, a Robot subclass checks q itself, or a check fails
    (the caller's checked path then raises the one-line error, or computes with the NaN)."""
    if not (type(q) is np.ndarray and q.ndim == 1 and q.dtype == np.float64 and q.shape[0] == robot.n
            and _plain(q) and kin.use_compiled()):
        return None
    if wrench is not None and not (type(wrench) is np.ndarray and wrench.shape == (6,)
                                   and wrench.dtype == np.float64 and _plain(wrench)):
        return None
    mode = _axes_mode(axes)
    if mode < 0 or (checked and not robot._fused_checks):
        return None
    if not checked:
        mode &= ~4
    K = kin.kernels()
    G, kinds = K.chain_args(robot.chain)
    if wrench is None:
        out = np.empty((6, 6))
        code = K.vjm_one(G, kinds, robot._one_pack(), q, _ZERO6, _EYE6, mode, out)
    else:
        out = np.empty(6)
        code = K.vjm_one(G, kinds, robot._one_pack(), q, wrench, _EYE6, mode | 1, out)
    return out if code == 0 else None


def _plain(a: np.ndarray) -> bool:
    """C-contiguous and writeable: the array type the compiled kernels are specialised for."""
    f = a.flags
    return f.c_contiguous and f.writeable

_EYE6 = np.eye(6)


def vjm_compliance(J: Array, c_q: Array) -> Array:
    """``C_x = J C_q J^T`` (eq. 2.4, B.10) with ``C_q = diag(c_q)``.

    Args:
        J: Jacobian (..., 6, n) at the point and in the axes wanted for ``C_x``.
        c_q: joint compliances (n,) or (..., n), rad/(N m).

    Returns:
        (..., 6, 6), symmetric positive semi-definite.
    """
    Jc = J * np.asarray(c_q, float)[..., None, :]
    return Jc @ np.swapaxes(J, -1, -2)


class VJM(StiffnessModel):
    """``C_x = J C_q J^T`` at the TCP (eq. B.10), ``C_q = diag(robot.joint_compliance)``.

    No parameters: the joint compliances are the robot's (``joint_compliance``, rad/(N m)).
    The compiled kernels of :mod:`stiffopt._kernels` give ``C_x``, ``dX`` and the fused
    ``q -> m`` of the tolerance metric without forming ``C_x``; the numpy formulas of
    :mod:`stiffopt.kinematics` are the reference (and the path without numba).
    """

    name: ClassVar[str] = "vjm"
    linear: ClassVar[bool] = True

    def compliance(self, robot: "Robot", q: Array, axes: Axes = "base") -> Array:
        C = _one(robot, q, None, axes, checked=False)
        if C is not None:
            return C
        tcp = check_axes(axes)
        q = np.asarray(q, dtype=float)
        if kin.use_compiled():
            return kin.kernels().compliance_tcp(robot.chain, robot.joint_compliance, q, tcp_axes=tcp)
        _, J = kin.fk_and_jacobian(robot.chain, q, tcp_axes=tcp)
        return vjm_compliance(J, robot.joint_compliance)

    def checked_compliance(self, robot: "Robot", q, axes: Axes = "base") -> Array:
        C = _one(robot, q, None, axes, checked=True)  # one configuration: check and C_x in one call
        if C is not None:
            return C
        return self.compliance(robot, robot.check_q(q), axes=axes)  # batches; the one-line errors

    def checked_deflection(self, robot: "Robot", q, wrench, axes: Axes = "base") -> Array:
        dX = _one(robot, q, wrench, axes, checked=True)
        if dX is not None:
            return dX
        F = check_wrench(wrench)
        return self.deflection(robot, robot.check_q(q), F, axes=axes)

    def deflection(self, robot: "Robot", q: Array, wrench: Array, axes: Axes = "base") -> Array:
        dX = _one(robot, q, wrench, axes, checked=False)
        if dX is not None:
            return dX
        tcp = check_axes(axes)
        F = check_wrench(wrench)
        q = np.asarray(q, dtype=float)
        if kin.use_compiled():
            K = kin.kernels()  # imported on first use (numba)
            if F.ndim == 1:  # one wrench for every configuration: no broadcast copies
                return K.deflection_tcp(robot.chain, robot.joint_compliance, q, F, tcp_axes=tcp)
            batch = np.broadcast_shapes(q.shape[:-1], F.shape[:-1])
            qb = np.broadcast_to(q, batch + q.shape[-1:])
            return K.deflection_tcp(robot.chain, robot.joint_compliance, qb, np.broadcast_to(F, batch + (6,)),
                                    tcp_axes=tcp)
        _, J = kin.fk_and_jacobian(robot.chain, q, tcp_axes=tcp)
        dq = robot.joint_compliance * (np.swapaxes(J, -1, -2) @ F[..., None])[..., 0]
        return (J @ dq[..., None])[..., 0]

    def element_deflections(self, robot: "Robot", q: Array, wrench: Array) -> ElementDeflections:
        F = check_wrench(wrench)
        q = np.asarray(q, dtype=float)
        _, J = kin.fk_and_jacobian(robot.chain, q, tcp_axes=False)
        dq = robot.joint_compliance * (np.swapaxes(J, -1, -2) @ F[..., None])[..., 0]  # eq. B.6
        batch = dq.shape[:-1]
        return ElementDeflections(dq=dq, links=np.zeros(batch + (robot.n, 6)), tool=np.zeros(batch + (6,)),
                                  base=np.zeros(batch + (6,)), tcp=(J @ dq[..., None])[..., 0])

    def checked_gravity_deflection(self, robot: "Robot", q, axes: Axes = "base") -> Array:
        if axes == "base" and robot._fast_one(q):  # one configuration: check and sag in one call
            from .._kernels.gravity import gravity_one_call

            out = gravity_one_call(robot, q, True, True)
            if out is not None:
                return out[1]
        return self.gravity_deflection(robot, robot.check_q(q), axes=axes)

    def gravity_deflection(self, robot: "Robot", q: Array, axes: Axes = "base") -> Array:
        """Gravity sag ``dX = J C_q (-g(q))`` (..., 6) at the TCP (links and payload; first order,
        see :mod:`stiffopt.gravity`), m and rad, in ``axes``; one fused kernel pass."""
        from .. import gravity as grav  # not at import time: it loads pydantic (the payload schema)

        tcp = check_axes(axes)
        q = np.asarray(q, dtype=float)
        _, dX = grav.gravity_deflection(robot, q)
        if tcp:
            R = kin.fk(robot.chain, q)[..., :3, :3]
            dX = np.concatenate([np.einsum("...ji,...j->...i", R, dX[..., :3]),
                                 np.einsum("...ji,...j->...i", R, dX[..., 3:])], axis=-1)
        return dX

    def tolerance_metric(self, robot: "Robot", q: Array, T_tol: Array, wrench: Array) -> Array:
        if kin.use_compiled():
            return kin.kernels().tolerance_metric(robot.chain, robot.joint_compliance, q, T_tol, wrench, True)
        return StiffnessModel.tolerance_metric(self, robot, q, T_tol, wrench)

    def prepare_compliance(self, robot: "Robot"):
        if not kin.use_compiled():
            return StiffnessModel.prepare_compliance(self, robot)
        K = kin.kernels()  # C_x's kernel, its inputs prepared once
        chain, cq = robot.chain, np.array(robot.joint_compliance, dtype=float)  # writeable: no per-call copy

        def compliance(q):
            return K.compliance_tcp(chain, cq, np.asarray(q, dtype=float), tcp_axes=True)

        return compliance

    def prepare_tolerance(self, robot: "Robot", T_tol: Array, wrench: Array):
        if not kin.use_compiled():
            return StiffnessModel.prepare_tolerance(self, robot, T_tol, wrench)
        K = kin.kernels()
        chain, cq = robot.chain, np.array(robot.joint_compliance, dtype=float)
        T_tol, F = np.array(T_tol, dtype=float), np.array(wrench, dtype=float)  # writeable contiguous copies
        return lambda q: K.tolerance_metric(chain, cq, q, T_tol, F, True)

    def prepare_expected_tolerance(self, robot: "Robot", T_tol: Array, mean: Array, cov: Array):
        # m(mu)^2 + sum_j m(s_j)^2 with cov = sum_j s_j s_j^T: rank <= 2 beats forming C_x
        if not kin.use_compiled():
            return None
        Sf = wrench_factors(np.asarray(cov, dtype=float))
        if Sf.shape[0] > 2:
            return None
        K = kin.kernels()
        chain, cq = robot.chain, np.array(robot.joint_compliance, dtype=float)
        T_tol, mu = np.array(T_tol, dtype=float), np.array(mean, dtype=float)
        Sf = [np.array(sj, dtype=float) for sj in Sf]

        def expected(q):
            out = K.tolerance_metric(chain, cq, q, T_tol, mu, True) ** 2
            for sj in Sf:
                out = out + K.tolerance_metric(chain, cq, q, T_tol, sj, True) ** 2
            return out

        return expected

    def expected_tolerance(self, robot: "Robot", q: Array, T_tol: Array, mean: Array, cov: Array) -> Array:
        # rank(cov) <= 2: r + 1 fused q -> m passes beat forming C_x (bench_stiffness.py)
        if kin.use_compiled():
            e = expected_from_tolerance(self, robot, q, T_tol, mean, cov, max_rank=2)
            if e is not None:
                return e
        return StiffnessModel.expected_tolerance(self, robot, q, T_tol, mean, cov)
