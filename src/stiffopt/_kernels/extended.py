"""Compiled (numba) kernels of :class:`stiffopt.stiffness.ExtendedVJM`: ``C_x``, ``dX``, and the fused
``q -> m`` of the tolerance metric (eq. 3.11) and its expected value (eq. C.25).

``BLOCK`` configurations at a time in lanes (structure of arrays, lane index last, so the inner
loops vectorise), on the packed chain and the polynomial sine of :mod:`stiffopt._kernels.lanes`; the
forward kinematics keeps every joint frame's full rotation (the link elements ride on them), then ``C_x = sum_k c_k J_k J_k^T + sum_e X_e C_e X_e^T`` with the twist transform
``X_e = [[R, -[r]x R], [0, R]]`` from the element's point and axes to the TCP in base axes
(eq. A.27, A.37); ``dX`` uses ``X_e C_e X_e^T F`` without forming ``C_x``. The numpy reference is
:func:`stiffopt.stiffness.extended.compliance_numpy`; tests hold both to 1e-12.
"""

from __future__ import annotations

import numpy as np

from .lanes import BLOCK, HAVE_NUMBA, _vec, chain_args

__all__ = ["compliance", "deflection", "tolerance", "expected", "expected_from_compliance"]

if HAVE_NUMBA:
    import numba as _nb

    _jit = _nb.njit(cache=True, fastmath=False, nogil=True)
    from .lanes import _WATCHED, _load_lanes, fk_frames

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
@_jit
def _frames_lanes(G, kinds, qT, L, R, p, T, Rk, ok):  # pragma: no cover
    """Every joint frame of ``L`` lanes by the kernel family's :func:`stiffopt._kernels.lanes.fk_frames`
    (the one FK implementation): Rk (n + 2, 9, L), ok (n + 2, 3, L); entry n the TCP, n + 1 the
    robot base frame itself (identity, origin 0: the frame of the base/mounting element)."""
    n = kinds.shape[0]
    fk_frames(G, kinds, qT, L, Rk, ok, T, 0)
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
    """dX (6, L) at the TCP in base axes under Fb (6, L) at the TCP in base axes (see _dX_base)."""
    n = kinds.shape[0]
    for a in range(6):
        for b in range(L):
            dX[a, b] = 0.0
    for k in range(n):
        ck = cq[k]
        rev = kinds[k] == 0
        for b in range(L):
            z0 = Rk[k, 2, b]
            z1 = Rk[k, 5, b]
            z2 = Rk[k, 8, b]
            if rev:
                dx = ok[n, 0, b] - ok[k, 0, b]
                dy = ok[n, 1, b] - ok[k, 1, b]
                dz = ok[n, 2, b] - ok[k, 2, b]
                u0 = z1 * dz - z2 * dy
                u1 = z2 * dx - z0 * dz
                u2 = z0 * dy - z1 * dx
                t = ck * (u0 * Fb[0, b] + u1 * Fb[1, b] + u2 * Fb[2, b]
                          + z0 * Fb[3, b] + z1 * Fb[4, b] + z2 * Fb[5, b])
                dX[0, b] += t * u0
                dX[1, b] += t * u1
                dX[2, b] += t * u2
                dX[3, b] += t * z0
                dX[4, b] += t * z1
                dX[5, b] += t * z2
            else:
                t = ck * (z0 * Fb[0, b] + z1 * Fb[1, b] + z2 * Fb[2, b])
                dX[0, b] += t * z0
                dX[1, b] += t * z1
                dX[2, b] += t * z2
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


@_jit
def _load(q, start, L, qT, kinds):  # pragma: no cover
    """Load a block of lanes; angles of 1e5 rad or more reduced with libm first (the polynomial
    sine of :mod:`stiffopt._kernels.lanes` needs |q| < 1e5 rad), as ``_kernels.lanes._libm_lanes``."""
    if _load_lanes(q, start, L, qT, 0) >= 1e5:  # 0: the block (SIMD) lane family
        for k in range(kinds.shape[0]):
            if kinds[k] == 0:
                for b in range(L):
                    qT[k, b] = np.arctan2(np.sin(qT[k, b]), np.cos(qT[k, b]))


@_jit
def _lane_work(n, L):  # pragma: no cover
    Rk = np.zeros((n + 2, 9, L))
    ok = np.zeros((n + 2, 3, L))
    for b in range(L):
        Rk[n + 1, 0, b] = 1.0
        Rk[n + 1, 4, b] = 1.0
        Rk[n + 1, 8, b] = 1.0
    return (np.empty((n, L)), np.empty((9, L)), np.empty((3, L)), np.empty((9, L)), Rk, ok,
            np.empty((6, L)), np.empty((6, L)))


@_jit
def _tolerance_lanes(G, kinds, cq, frame, point, Ce, q, F, Ttol, m_out):  # pragma: no cover
    # m = sqrt(dX^T T dX); F (6,), Ttol (6, 6) at the TCP in TCP axes
    n = kinds.shape[0]
    N = q.shape[0]
    qT, R, p, T, Rk, ok, Fb, dX = _lane_work(n, min(BLOCK, max(N, 1)))
    for start in range(0, N, BLOCK):
        L = min(BLOCK, N - start)
        _load(q, start, L, qT, kinds)
        _frames_lanes(G, kinds, qT, L, R, p, T, Rk, ok)
        for b in range(L):
            for a in range(3):
                Fb[a, b] = Rk[n, 3 * a, b] * F[0] + Rk[n, 3 * a + 1, b] * F[1] + Rk[n, 3 * a + 2, b] * F[2]
                Fb[3 + a, b] = Rk[n, 3 * a, b] * F[3] + Rk[n, 3 * a + 1, b] * F[4] + Rk[n, 3 * a + 2, b] * F[5]
        _dX_lanes(kinds, cq, frame, point, Ce, L, Rk, ok, Fb, dX)
        for b in range(L):
            d0 = Rk[n, 0, b] * dX[0, b] + Rk[n, 3, b] * dX[1, b] + Rk[n, 6, b] * dX[2, b]
            d1 = Rk[n, 1, b] * dX[0, b] + Rk[n, 4, b] * dX[1, b] + Rk[n, 7, b] * dX[2, b]
            d2 = Rk[n, 2, b] * dX[0, b] + Rk[n, 5, b] * dX[1, b] + Rk[n, 8, b] * dX[2, b]
            d3 = Rk[n, 0, b] * dX[3, b] + Rk[n, 3, b] * dX[4, b] + Rk[n, 6, b] * dX[5, b]
            d4 = Rk[n, 1, b] * dX[3, b] + Rk[n, 4, b] * dX[4, b] + Rk[n, 7, b] * dX[5, b]
            d5 = Rk[n, 2, b] * dX[3, b] + Rk[n, 5, b] * dX[4, b] + Rk[n, 8, b] * dX[5, b]
            Fb[0, b] = d0
            Fb[1, b] = d1
            Fb[2, b] = d2
            Fb[3, b] = d3
            Fb[4, b] = d4
            Fb[5, b] = d5
        for b in range(L):
            m_out[start + b] = 0.0
        for a in range(6):
            for c in range(6):
                t = Ttol[a, c]
                if t != 0.0:
                    for b in range(L):
                        m_out[start + b] += Fb[a, b] * t * Fb[c, b]
        for b in range(L):
            m_out[start + b] = np.sqrt(max(m_out[start + b], 0.0))


@_jit
def _deflection_lanes(G, kinds, cq, frame, point, Ce, q, F, tcp_axes, dX_out):  # pragma: no cover
    # dX (N, 6) under F (N, 6) or (1, 6), both at the TCP in base or TCP axes
    n = kinds.shape[0]
    N = q.shape[0]
    one = F.shape[0] == 1
    qT, R, p, T, Rk, ok, Fb, dX = _lane_work(n, min(BLOCK, max(N, 1)))
    for start in range(0, N, BLOCK):
        L = min(BLOCK, N - start)
        _load(q, start, L, qT, kinds)
        _frames_lanes(G, kinds, qT, L, R, p, T, Rk, ok)
        for b in range(L):
            i = 0 if one else start + b
            for h in range(2):
                for a in range(3):
                    if tcp_axes:
                        Fb[3 * h + a, b] = (Rk[n, 3 * a, b] * F[i, 3 * h] + Rk[n, 3 * a + 1, b] * F[i, 3 * h + 1]
                                            + Rk[n, 3 * a + 2, b] * F[i, 3 * h + 2])
                    else:
                        Fb[3 * h + a, b] = F[i, 3 * h + a]
        _dX_lanes(kinds, cq, frame, point, Ce, L, Rk, ok, Fb, dX)
        for b in range(L):
            for h in range(2):
                for a in range(3):
                    if tcp_axes:
                        dX_out[start + b, 3 * h + a] = (Rk[n, a, b] * dX[3 * h, b] + Rk[n, 3 + a, b] * dX[3 * h + 1, b]
                                                        + Rk[n, 6 + a, b] * dX[3 * h + 2, b])
                    else:
                        dX_out[start + b, 3 * h + a] = dX[3 * h + a, b]


@_jit
def _compliance_lanes(G, kinds, cq, frame, point, Ce, q, tcp_axes, C_out):  # pragma: no cover
    """C_out (N, 6, 6) at the TCP, base or TCP axes: sum_k c_k J_k J_k^T + sum_e X_e C_e X_e^T (A.37)."""
    n = kinds.shape[0]
    N = q.shape[0]
    L0 = min(BLOCK, max(N, 1))
    qT, R, p, T, Rk, ok, Fb, dX = _lane_work(n, L0)
    C = np.empty((6, 6, L0))
    X = np.zeros((6, 6, L0))
    M = np.empty((6, 6, L0))
    j = np.empty((6, L0))
    for start in range(0, N, BLOCK):
        L = min(BLOCK, N - start)
        _load(q, start, L, qT, kinds)
        _frames_lanes(G, kinds, qT, L, R, p, T, Rk, ok)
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


def _flat(q, n):
    q = _vec(q)
    return q.reshape(-1, n), q.shape[:-1]


def compliance(chain, c_q, b, q, tcp_axes: bool) -> np.ndarray:
    """``C_x`` (..., 6, 6) at the TCP point, base or TCP axes."""
    qf, batch = _flat(q, chain.n)
    C = np.empty((qf.shape[0], 6, 6))
    _compliance_lanes(*_lane_args(chain, c_q, b), qf, tcp_axes, C)
    return C.reshape(batch + (6, 6))


def _lane_args(chain, c_q, b):
    G, kinds = chain_args(chain)
    return (G, kinds, _vec(c_q), b.frame, _vec(b.point),
            _vec(b.C))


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
    _deflection_lanes(*_lane_args(chain, c_q, b), qf, Ff, tcp_axes, dX)
    return dX.reshape(batch + (6,))


def tolerance(chain, c_q, b, q, T_tol, F) -> np.ndarray:
    """Tolerance metric ``m`` (...,); ``T_tol`` (6, 6), ``F`` (6,) at the TCP in TCP axes."""
    qf, batch = _flat(q, chain.n)
    m = np.empty(qf.shape[0])
    _tolerance_lanes(*_lane_args(chain, c_q, b), qf, _vec(F),
                     _vec(T_tol), m)
    return m.reshape(batch)


def expected(chain, c_q, b, q, T_tol, mu, S) -> np.ndarray:
    """``E[m^2]`` (...,) (eq. C.25); ``T_tol``, ``S`` (6, 6), ``mu`` (6,) at the TCP in TCP axes."""
    return expected_from_compliance(compliance(chain, c_q, b, q, True), T_tol, mu, S)


def warmup() -> None:
    """Compile (or load from the disk cache) every kernel of this module with the argument types
    stiffopt uses (for ``stiffopt warmup`` and study workers before they fork)."""
    if not HAVE_NUMBA:
        return
    from dataclasses import dataclass

    from ..kinematics import Chain

    @dataclass(frozen=True)
    class _B:
        frame: np.ndarray
        point: np.ndarray
        C: np.ndarray

    n = 2
    ch = Chain(np.broadcast_to(np.eye(3), (n + 1, 3, 3)).copy(), np.zeros((n + 1, 3)), np.zeros(n, dtype=np.int8),
               np.eye(3), np.zeros(3))
    b = _B(np.array([-1, 0, n], dtype=np.int64), np.zeros((3, 3)), np.broadcast_to(np.eye(6), (3, 6, 6)).copy())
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
