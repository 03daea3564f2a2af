"""Compiled (numba) kernels of :class:`stiffopt.stiffness.ExtendedVJM`: ``C_x``, ``dX``, and the fused
``q -> m`` of the tolerance metric (eq. 3.11) and its expected value (eq. C.25).

``BLOCK`` configurations at a time in lanes (structure of arrays, lane index last, so the inner
loops vectorise): per-lane bodies on the one lane loop, FK and wrench sum of
:mod:`stiffopt._kernels.lanes` (:func:`~stiffopt._kernels.lanes.lane_kernel`); the forward
kinematics keeps every joint frame's full rotation (the link elements ride on them), then
``C_x = sum_k c_k J_k J_k^T + sum_e X_e C_e X_e^T`` with the twist transform
``X_e = [[R, -[r]x R], [0, R]]`` from the element's point and axes to the TCP in base axes
(eq. A.27, A.37); ``dX`` uses ``X_e C_e X_e^T F`` without forming ``C_x``. The numpy reference is
:func:`stiffopt.stiffness.extended.compliance_numpy`; tests hold both to 1e-12.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .lanes import HAVE_NUMBA, _flat, _vec, chain_args, warm_chain

__all__ = ["compliance", "deflection", "tolerance", "expected", "expected_from_compliance"]

if HAVE_NUMBA:
    import numba as _nb

    _jit = _nb.njit(cache=True, fastmath=False, nogil=True)
    from .lanes import (
        _WATCHED,
        _inline,
        lane_kernel,
        metric_lanes,
        to_tcp,
        wrench_in_base,
        wrench_lanes,
    )

    # the "compiling kernels, first run only" notice of stiffopt._kernels reports these too
    _WATCHED[__name__] = ("_expected_from_c", "_tolerance_lanes", "_deflection_lanes", "_compliance_lanes")
else:  # pragma: no cover - only without numba; callers use the numpy reference then
    def _jit(f):
        return f


@_jit
def _expected_from_c(C, Ttol, mu, S, out):  # pragma: no cover
    """E[m^2] = tr(T C S C^T) + (C mu)^T T (C mu) for C (N, 6, 6) (eq. C.25)."""
    CS = np.empty((6, 6))
    md = np.empty(6)
    for i in range(C.shape[0]):
        for a in range(6):
            s = 0.0
            for c in range(6):
                s += C[i, a, c] * mu[c]
            md[a] = s
            for c in range(6):
                t = 0.0
                for d in range(6):
                    t += C[i, a, d] * S[d, c]
                CS[a, c] = t
        e = 0.0
        for a in range(6):
            for c in range(6):
                t = Ttol[a, c]
                if t != 0.0:
                    sdx = 0.0
                    for d in range(6):
                        sdx += CS[c, d] * C[i, a, d]
                    e += t * (sdx + md[a] * md[c])
        out[i] = e


def expected_from_compliance(C, T_tol, mu, S) -> np.ndarray:
    """``E[m^2]`` (...,) from C (..., 6, 6) at the TCP in TCP axes (eq. C.25), compiled."""
    batch = C.shape[:-2]
    Cf = _vec(C).reshape(-1, 6, 6)
    out = np.empty(Cf.shape[0])
    _expected_from_c(Cf, _vec(T_tol), _vec(mu),
                     _vec(S), out)
    return out.reshape(batch)


# ---------------------------------------------------------------------- lanes (the fused q -> dX, q -> m)
# Per-lane bodies of lanes.lane_kernel (the one block/lane loop and FK), compiled inline into
# this module's kernels with this module's flags (no fast-math contraction).
if HAVE_NUMBA:
    @_inline
    def _base_frame(n, L, Rk, ok):  # pragma: no cover
        """Entry n + 1 of the joint frames: the robot base frame itself (identity, origin 0),
        the frame of the base/mounting element (lanes.fk_frames leaves the base placement there)."""
        for b in range(L):
            for i in range(9):
                Rk[n + 1, i, b] = 0.0
            Rk[n + 1, 0, b] = 1.0
            Rk[n + 1, 4, b] = 1.0
            Rk[n + 1, 8, b] = 1.0
            for a in range(3):
                ok[n + 1, a, b] = 0.0

    @_jit
    def _dX_lanes(kinds, cq, frame, point, Ce, L, Rk, ok, Fb, dX):  # pragma: no cover
        """dX (6, L) at the TCP in base axes under Fb (6, L) at the TCP in base axes: the joints'
        wrench sum (lanes.wrench_lanes) plus every element's ``X_e C_e X_e^T F``. Compiled once
        (not inlined) for both kernels that use it."""
        n = kinds.shape[0]
        wrench_lanes(kinds, cq, L, Rk, ok, Fb, dX)
        for e in range(frame.shape[0]):
            f = frame[e]
            if f < 0:
                f = n + 1
            x0 = point[e, 0]
            x1 = point[e, 1]
            x2 = point[e, 2]
            for b in range(L):
                r00 = Rk[f, 0, b]
                r01 = Rk[f, 1, b]
                r02 = Rk[f, 2, b]
                r10 = Rk[f, 3, b]
                r11 = Rk[f, 4, b]
                r12 = Rk[f, 5, b]
                r20 = Rk[f, 6, b]
                r21 = Rk[f, 7, b]
                r22 = Rk[f, 8, b]
                rx = ok[n, 0, b] - (ok[f, 0, b] + r00 * x0 + r01 * x1 + r02 * x2)
                ry = ok[n, 1, b] - (ok[f, 1, b] + r10 * x0 + r11 * x1 + r12 * x2)
                rz = ok[n, 2, b] - (ok[f, 2, b] + r20 * x0 + r21 * x1 + r22 * x2)
                f0 = Fb[0, b]
                f1 = Fb[1, b]
                f2 = Fb[2, b]
                me0 = Fb[3, b] + ry * f2 - rz * f1
                me1 = Fb[4, b] + rz * f0 - rx * f2
                me2 = Fb[5, b] + rx * f1 - ry * f0
                w0 = r00 * f0 + r10 * f1 + r20 * f2
                w1 = r01 * f0 + r11 * f1 + r21 * f2
                w2 = r02 * f0 + r12 * f1 + r22 * f2
                w3 = r00 * me0 + r10 * me1 + r20 * me2
                w4 = r01 * me0 + r11 * me1 + r21 * me2
                w5 = r02 * me0 + r12 * me1 + r22 * me2
                v0 = Ce[e, 0, 0] * w0 + Ce[e, 0, 1] * w1 + Ce[e, 0, 2] * w2 + Ce[e, 0, 3] * w3 + Ce[e, 0, 4] * w4 + Ce[e, 0, 5] * w5
                v1 = Ce[e, 1, 0] * w0 + Ce[e, 1, 1] * w1 + Ce[e, 1, 2] * w2 + Ce[e, 1, 3] * w3 + Ce[e, 1, 4] * w4 + Ce[e, 1, 5] * w5
                v2 = Ce[e, 2, 0] * w0 + Ce[e, 2, 1] * w1 + Ce[e, 2, 2] * w2 + Ce[e, 2, 3] * w3 + Ce[e, 2, 4] * w4 + Ce[e, 2, 5] * w5
                v3 = Ce[e, 3, 0] * w0 + Ce[e, 3, 1] * w1 + Ce[e, 3, 2] * w2 + Ce[e, 3, 3] * w3 + Ce[e, 3, 4] * w4 + Ce[e, 3, 5] * w5
                v4 = Ce[e, 4, 0] * w0 + Ce[e, 4, 1] * w1 + Ce[e, 4, 2] * w2 + Ce[e, 4, 3] * w3 + Ce[e, 4, 4] * w4 + Ce[e, 4, 5] * w5
                v5 = Ce[e, 5, 0] * w0 + Ce[e, 5, 1] * w1 + Ce[e, 5, 2] * w2 + Ce[e, 5, 3] * w3 + Ce[e, 5, 4] * w4 + Ce[e, 5, 5] * w5
                a0 = r00 * v0 + r01 * v1 + r02 * v2
                a1 = r10 * v0 + r11 * v1 + r12 * v2
                a2 = r20 * v0 + r21 * v1 + r22 * v2
                t0 = r00 * v3 + r01 * v4 + r02 * v5
                t1 = r10 * v3 + r11 * v4 + r12 * v5
                t2 = r20 * v3 + r21 * v4 + r22 * v5
                dX[0, b] += a0 + t1 * rz - t2 * ry
                dX[1, b] += a1 + t2 * rx - t0 * rz
                dX[2, b] += a2 + t0 * ry - t1 * rx
                dX[3, b] += t0
                dX[4, b] += t1
                dX[5, b] += t2

    @_inline
    def _wrench_scratch(n, L):  # pragma: no cover
        # F in base axes, dX in base axes, dX in the output axes, the metric's sum
        return np.empty((6, L)), np.empty((6, L)), np.empty((6, L)), np.empty(L)

    @_inline
    def _tolerance_body(kinds, start, L, Rk, ok, W, args, LC):  # pragma: no cover
        """m = sqrt(dX^T T dX); args = (cq, frame, point, Ce, F (1, 6), Ttol (6, 6), m_out), F and
        Ttol at the TCP in TCP axes."""
        cq, frame, point, Ce, F, Ttol, m_out = args
        Fb, dX, dY, acc = W
        n = kinds.shape[0]
        _base_frame(n, L, Rk, ok)
        wrench_in_base(Rk[n], L, F, start, Fb, True)
        _dX_lanes(kinds, cq, frame, point, Ce, L, Rk, ok, Fb, dX)
        to_tcp(Rk[n], L, dX, dY, True)
        metric_lanes(Ttol, L, dY, acc, start, m_out)

    @_inline
    def _deflection_body(kinds, start, L, Rk, ok, W, args, LC):  # pragma: no cover
        """dX (N, 6) under F (N, 6) or (1, 6), both at the TCP in base or TCP axes; args = (cq,
        frame, point, Ce, F, tcp_axes, dX_out)."""
        cq, frame, point, Ce, F, tcp_axes, dX_out = args
        Fb, dX, dY, _ = W
        n = kinds.shape[0]
        _base_frame(n, L, Rk, ok)
        wrench_in_base(Rk[n], L, F, start, Fb, tcp_axes)
        _dX_lanes(kinds, cq, frame, point, Ce, L, Rk, ok, Fb, dX)
        to_tcp(Rk[n], L, dX, dY, tcp_axes)
        for b in range(L):
            for a in range(6):
                dX_out[start + b, a] = dY[a, b]

    @_inline
    def _compliance_scratch(n, L):  # pragma: no cover
        # C, X_e (its lower left block stays 0), X_e C_e, one Jacobian column
        return np.empty((6, 6, L)), np.zeros((6, 6, L)), np.empty((6, 6, L)), np.empty((6, L))

    @_inline
    def _compliance_body(kinds, start, L, Rk, ok, W, args, LC):  # pragma: no cover
        """C_out (N, 6, 6) at the TCP, base or TCP axes: sum_k c_k J_k J_k^T + sum_e X_e C_e X_e^T
        (A.37); args = (cq, frame, point, Ce, tcp_axes, C_out)."""
        cq, frame, point, Ce, tcp_axes, C_out = args
        C, X, M, j = W
        n = kinds.shape[0]
        _base_frame(n, L, Rk, ok)
        for a in range(6):
            for c in range(6):
                for b in range(L):
                    C[a, c, b] = 0.0
        for k in range(n):
            rev = kinds[k] == 0
            for b in range(L):
                z0 = Rk[k, 2, b]
                z1 = Rk[k, 5, b]
                z2 = Rk[k, 8, b]
                if rev:
                    dx = ok[n, 0, b] - ok[k, 0, b]
                    dy = ok[n, 1, b] - ok[k, 1, b]
                    dz = ok[n, 2, b] - ok[k, 2, b]
                    j[0, b] = z1 * dz - z2 * dy
                    j[1, b] = z2 * dx - z0 * dz
                    j[2, b] = z0 * dy - z1 * dx
                    j[3, b] = z0
                    j[4, b] = z1
                    j[5, b] = z2
                else:
                    j[0, b] = z0
                    j[1, b] = z1
                    j[2, b] = z2
                    j[3, b] = 0.0
                    j[4, b] = 0.0
                    j[5, b] = 0.0
            ck = cq[k]
            for a in range(6):
                for c in range(a, 6):
                    for b in range(L):
                        C[a, c, b] += ck * j[a, b] * j[c, b]
        for e in range(frame.shape[0]):
            f = frame[e]
            if f < 0:
                f = n + 1
            x0 = point[e, 0]
            x1 = point[e, 1]
            x2 = point[e, 2]
            for b in range(L):
                rx = ok[n, 0, b] - (ok[f, 0, b] + Rk[f, 0, b] * x0 + Rk[f, 1, b] * x1 + Rk[f, 2, b] * x2)
                ry = ok[n, 1, b] - (ok[f, 1, b] + Rk[f, 3, b] * x0 + Rk[f, 4, b] * x1 + Rk[f, 5, b] * x2)
                rz = ok[n, 2, b] - (ok[f, 2, b] + Rk[f, 6, b] * x0 + Rk[f, 7, b] * x1 + Rk[f, 8, b] * x2)
                for c in range(3):
                    R0 = Rk[f, c, b]
                    R1 = Rk[f, 3 + c, b]
                    R2 = Rk[f, 6 + c, b]
                    X[0, c, b] = R0
                    X[1, c, b] = R1
                    X[2, c, b] = R2
                    X[3, 3 + c, b] = R0
                    X[4, 3 + c, b] = R1
                    X[5, 3 + c, b] = R2
                    X[0, 3 + c, b] = rz * R1 - ry * R2  # -[r]x R (A.27)
                    X[1, 3 + c, b] = rx * R2 - rz * R0
                    X[2, 3 + c, b] = ry * R0 - rx * R1
            for a in range(6):
                d0 = 0 if a < 3 else 3  # X[3:, :3] = 0
                for c in range(6):
                    for b in range(L):
                        M[a, c, b] = 0.0
                    for d in range(d0, 6):
                        g = Ce[e, d, c]
                        if g != 0.0:
                            for b in range(L):
                                M[a, c, b] += X[a, d, b] * g
            for a in range(6):
                for c in range(a, 6):
                    d0 = 0 if c < 3 else 3
                    for d in range(d0, 6):
                        for b in range(L):
                            C[a, c, b] += M[a, d, b] * X[c, d, b]
        for a in range(6):
            for c in range(a):
                for b in range(L):
                    C[a, c, b] = C[c, a, b]
        if tcp_axes:  # H^T C H, H = diag(R_tcp, R_tcp)
            for h in range(2):
                for g in range(2):
                    for a in range(3):
                        for c in range(3):
                            for b in range(L):
                                M[3 * h + a, 3 * g + c, b] = 0.0
                            for d in range(3):
                                for e2 in range(3):
                                    for b in range(L):
                                        M[3 * h + a, 3 * g + c, b] += (Rk[n, 3 * d + a, b] * C[3 * h + d, 3 * g + e2, b]
                                                                       * Rk[n, 3 * e2 + c, b])
            for b in range(L):
                for a in range(6):
                    for c in range(6):
                        C_out[start + b, a, c] = M[a, c, b]
        else:
            for b in range(L):
                for a in range(6):
                    for c in range(6):
                        C_out[start + b, a, c] = C[a, c, b]

    # the batch kernels k(lo, hi, G, kinds, q, (cq, frame, point, Ce, ...)) in blocks of BLOCK lanes
    _tolerance_lanes = lane_kernel("_tolerance_lanes", _tolerance_body, _wrench_scratch, jit=_jit)
    _deflection_lanes = lane_kernel("_deflection_lanes", _deflection_body, _wrench_scratch, jit=_jit)
    _compliance_lanes = lane_kernel("_compliance_lanes", _compliance_body, _compliance_scratch, jit=_jit)


def _run(kernel, chain, c_q, b, q, *rest) -> None:
    """``kernel(0, N, G, kinds, q, (c_q, frame, point, C_e, *rest))`` of the bound elements ``b``."""
    G, kinds = chain_args(chain)
    kernel(0, q.shape[0], G, kinds, q, (_vec(c_q), b.frame, _vec(b.point), _vec(b.C), *rest))


def compliance(chain, c_q, b, q, tcp_axes: bool) -> np.ndarray:
    """``C_x`` (..., 6, 6) at the TCP point, base or TCP axes."""
    qf, batch = _flat(q, chain.n)
    C = np.empty((qf.shape[0], 6, 6))
    _run(_compliance_lanes, chain, c_q, b, qf, bool(tcp_axes), C)
    return C.reshape(batch + (6, 6))


def deflection(chain, c_q, b, q, F, tcp_axes: bool) -> np.ndarray:
    """``dX`` (..., 6) at the TCP under ``F`` (..., 6) at the TCP, both in base or TCP axes."""
    q = np.asarray(q, dtype=float)
    F = np.asarray(F, dtype=float)
    batch = np.broadcast_shapes(q.shape[:-1], F.shape[:-1])
    qf, _ = _flat(np.broadcast_to(q, batch + (chain.n,)), chain.n)
    if F.ndim == 1:
        Ff = _vec(F).reshape(1, 6)
    else:
        Ff = _vec(np.broadcast_to(F, batch + (6,)).reshape(-1, 6))
    dX = np.empty((qf.shape[0], 6))
    _run(_deflection_lanes, chain, c_q, b, qf, Ff, bool(tcp_axes), dX)
    return dX.reshape(batch + (6,))


def tolerance(chain, c_q, b, q, T_tol, F) -> np.ndarray:
    """Tolerance metric ``m`` (...,); ``T_tol`` (6, 6), ``F`` (6,) at the TCP in TCP axes."""
    qf, batch = _flat(q, chain.n)
    m = np.empty(qf.shape[0])
    _run(_tolerance_lanes, chain, c_q, b, qf, _vec(F).reshape(1, 6), _vec(T_tol), m)
    return m.reshape(batch)


def expected(chain, c_q, b, q, T_tol, mu, S) -> np.ndarray:
    """``E[m^2]`` (...,) (eq. C.25); ``T_tol``, ``S`` (6, 6), ``mu`` (6,) at the TCP in TCP axes."""
    return expected_from_compliance(compliance(chain, c_q, b, q, True), T_tol, mu, S)


@dataclass(frozen=True)
class _WarmElements:
    """Bound elements (the shape of :meth:`stiffopt.stiffness.ExtendedVJM.bind`'s) for :func:`warmup`."""

    frame: np.ndarray
    point: np.ndarray
    C: np.ndarray


def warmup() -> None:
    """Compile (or load from the disk cache) every kernel of this module with the argument types
    stiffopt uses (for ``stiffopt warmup`` and study workers before they fork)."""
    if not HAVE_NUMBA:
        return
    n = 2
    ch = warm_chain(n)
    b = _WarmElements(np.array([-1, 0, n], dtype=np.int64), np.zeros((3, 3)),
                      np.broadcast_to(np.eye(6), (3, 6, 6)).copy())
    q, c, F, T = np.zeros((1, n)), np.ones(n), np.zeros(6), np.eye(6)
    compliance(ch, c, b, q, True)
    deflection(ch, c, b, q, F, True)
    deflection(ch, c, b, q, np.zeros((1, 6)), False)
    tolerance(ch, c, b, q, T, F)
    expected(ch, c, b, q, T, F, T)
    expected_from_compliance(np.eye(6)[None], T, F, T)


def warmup_steps() -> list[tuple[str, object]]:
    """``(name, call)`` pairs that compile (or load) this family's kernels (see ``warmup``)."""
    return [("extended stiffness kernels", lambda: warmup())]
