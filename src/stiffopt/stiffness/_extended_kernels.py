"""Compiled (numba) kernels of :class:`stiffopt.stiffness.ExtendedVJM`: ``C_x``, ``dX``, and the fused
``q -> m`` of the tolerance metric (eq. 3.11) and its expected value (eq. C.25).

One configuration at a time: forward kinematics keeps every joint frame (the link elements ride on
them), then ``C_x = sum_k c_k J_k J_k^T + sum_e X_e C_e X_e^T`` with the twist transform
``X_e = [[R, -[r]x R], [0, R]]`` from the element's point and axes to the TCP in base axes
(eq. A.27, A.37); ``dX`` uses ``X_e C_e X_e^T F`` without forming ``C_x``. The numpy reference is
:func:`stiffopt.stiffness.extended.compliance_numpy`; tests hold both to 1e-12.
"""

from __future__ import annotations

import numpy as np

from .._kernels import HAVE_NUMBA

__all__ = ["compliance", "deflection", "tolerance", "expected"]

if HAVE_NUMBA:
    import numba as _nb

    _jit = _nb.njit(cache=True, fastmath=False, nogil=True)
else:  # pragma: no cover - only without numba; callers use the numpy reference then
    def _jit(f):
        return f


@_jit
def _frames(Rf, pf, kinds, Rb, pb, q, i, R, Tm, p, Rk, ok):  # pragma: no cover
    """Poses of joint frames 0..n-1 (after their motion) and of the TCP (entry n), base frame."""
    n = kinds.shape[0]
    for a in range(3):
        p[a] = pb[a]
        for c in range(3):
            R[a, c] = Rb[a, c]
    for k in range(n + 1):
        for a in range(3):
            p[a] += R[a, 0] * pf[k, 0] + R[a, 1] * pf[k, 1] + R[a, 2] * pf[k, 2]
        for a in range(3):
            for c in range(3):
                Tm[a, c] = R[a, 0] * Rf[k, 0, c] + R[a, 1] * Rf[k, 1, c] + R[a, 2] * Rf[k, 2, c]
        if k == n or kinds[k] != 0:
            for a in range(3):
                for c in range(3):
                    R[a, c] = Tm[a, c]
            if k < n:
                for a in range(3):
                    p[a] += R[a, 2] * q[i, k]
        else:
            cs = np.cos(q[i, k])
            sn = np.sin(q[i, k])
            for a in range(3):
                x = Tm[a, 0]
                y = Tm[a, 1]
                R[a, 0] = cs * x + sn * y
                R[a, 1] = cs * y - sn * x
                R[a, 2] = Tm[a, 2]
        for a in range(3):
            ok[k, a] = p[a]
            for c in range(3):
                Rk[k, a, c] = R[a, c]


@_jit
def _element_X(frame, point, e, Rk, ok, n, X):  # pragma: no cover
    """X (6, 6): twist at element e's point in its axes -> twist at the TCP in base axes (A.27)."""
    f = frame[e]
    pe0 = point[e, 0]
    pe1 = point[e, 1]
    pe2 = point[e, 2]
    for a in range(6):
        for c in range(6):
            X[a, c] = 0.0
    if f < 0:
        for a in range(3):
            for c in range(3):
                X[a, c] = 1.0 if a == c else 0.0
        px, py, pz = pe0, pe1, pe2
    else:
        for a in range(3):
            for c in range(3):
                X[a, c] = Rk[f, a, c]
        px = ok[f, 0] + Rk[f, 0, 0] * pe0 + Rk[f, 0, 1] * pe1 + Rk[f, 0, 2] * pe2
        py = ok[f, 1] + Rk[f, 1, 0] * pe0 + Rk[f, 1, 1] * pe1 + Rk[f, 1, 2] * pe2
        pz = ok[f, 2] + Rk[f, 2, 0] * pe0 + Rk[f, 2, 1] * pe1 + Rk[f, 2, 2] * pe2
    rx = ok[n, 0] - px
    ry = ok[n, 1] - py
    rz = ok[n, 2] - pz
    for a in range(3):
        for c in range(3):
            X[3 + a, 3 + c] = X[a, c]
    # top-right block: -[r]x R
    for c in range(3):
        R0 = X[0, c]
        R1 = X[1, c]
        R2 = X[2, c]
        X[0, 3 + c] = -(-rz * R1 + ry * R2)
        X[1, 3 + c] = -(rz * R0 - rx * R2)
        X[2, 3 + c] = -(-ry * R0 + rx * R1)


@_jit
def _jcol(kinds, k, Rk, ok, n, j):  # pragma: no cover
    z0 = Rk[k, 0, 2]
    z1 = Rk[k, 1, 2]
    z2 = Rk[k, 2, 2]
    if kinds[k] == 0:
        dx = ok[n, 0] - ok[k, 0]
        dy = ok[n, 1] - ok[k, 1]
        dz = ok[n, 2] - ok[k, 2]
        j[0] = z1 * dz - z2 * dy
        j[1] = z2 * dx - z0 * dz
        j[2] = z0 * dy - z1 * dx
        j[3] = z0
        j[4] = z1
        j[5] = z2
    else:
        j[0] = z0
        j[1] = z1
        j[2] = z2
        j[3] = 0.0
        j[4] = 0.0
        j[5] = 0.0


@_jit
def _C_base(kinds, cq, frame, point, Ce, Rk, ok, C, X, M, j):  # pragma: no cover
    """C (6, 6) at the TCP in base axes for the frames in Rk, ok."""
    n = kinds.shape[0]
    for a in range(6):
        for c in range(6):
            C[a, c] = 0.0
    for k in range(n):
        _jcol(kinds, k, Rk, ok, n, j)
        ck = cq[k]
        for a in range(6):
            t = ck * j[a]
            for c in range(6):
                C[a, c] += t * j[c]
    for e in range(frame.shape[0]):
        _element_X(frame, point, e, Rk, ok, n, X)
        for a in range(6):
            for c in range(6):
                s = 0.0
                for d in range(6):
                    s += X[a, d] * Ce[e, d, c]
                M[a, c] = s
        for a in range(6):
            for c in range(6):
                s = 0.0
                for d in range(6):
                    s += M[a, d] * X[c, d]
                C[a, c] += s


@_jit
def _dX_base(kinds, cq, frame, point, Ce, Rk, ok, Fb, dX, X, w, v, j):  # pragma: no cover
    """dX (6,) at the TCP in base axes under Fb (6,) at the TCP in base axes."""
    n = kinds.shape[0]
    for a in range(6):
        dX[a] = 0.0
    for k in range(n):
        _jcol(kinds, k, Rk, ok, n, j)
        t = 0.0
        for a in range(6):
            t += j[a] * Fb[a]
        t *= cq[k]
        for a in range(6):
            dX[a] += j[a] * t
    for e in range(frame.shape[0]):
        _element_X(frame, point, e, Rk, ok, n, X)
        for a in range(6):
            s = 0.0
            for d in range(6):
                s += X[d, a] * Fb[d]
            w[a] = s
        for a in range(6):
            s = 0.0
            for d in range(6):
                s += Ce[e, a, d] * w[d]
            v[a] = s
        for a in range(6):
            s = 0.0
            for d in range(6):
                s += X[a, d] * v[d]
            dX[a] += s


@_jit
def _rotate6(Rk, n, x, out, to_tcp):  # pragma: no cover
    """out = H^T x (base -> TCP axes) or H x (TCP -> base), H = diag(R_tcp, R_tcp)."""
    for h in range(2):
        for a in range(3):
            s = 0.0
            for c in range(3):
                s += (Rk[n, c, a] if to_tcp else Rk[n, a, c]) * x[3 * h + c]
            out[3 * h + a] = s


@_jit
def _to_tcp66(Rk, n, C, Ct):  # pragma: no cover
    """Ct = H^T C H, H = diag(R_tcp, R_tcp): a compliance at the TCP from base to TCP axes."""
    for h in range(2):
        for g in range(2):
            for a in range(3):
                for c in range(3):
                    s = 0.0
                    for d in range(3):
                        t = 0.0
                        for e in range(3):
                            t += C[3 * h + d, 3 * g + e] * Rk[n, e, c]
                        s += Rk[n, d, a] * t
                    Ct[3 * h + a, 3 * g + c] = s


@_jit
def _work(n):  # pragma: no cover
    return (np.empty((3, 3)), np.empty((3, 3)), np.empty(3), np.empty((n + 1, 3, 3)), np.empty((n + 1, 3)),
            np.empty((6, 6)), np.empty((6, 6)), np.empty(6))


@_jit
def _compliance_kernel(Rf, pf, kinds, Rb, pb, cq, frame, point, Ce, q, tcp_axes, C_out):  # pragma: no cover
    n = kinds.shape[0]
    R, Tm, p, Rk, ok, X, M, j = _work(n)
    C = np.empty((6, 6))
    Ct = np.empty((6, 6))
    for i in range(q.shape[0]):
        _frames(Rf, pf, kinds, Rb, pb, q, i, R, Tm, p, Rk, ok)
        _C_base(kinds, cq, frame, point, Ce, Rk, ok, C, X, M, j)
        if tcp_axes:
            _to_tcp66(Rk, n, C, Ct)
            for a in range(6):
                for c in range(6):
                    C_out[i, a, c] = Ct[a, c]
        else:
            for a in range(6):
                for c in range(6):
                    C_out[i, a, c] = C[a, c]


@_jit
def _deflection_kernel(Rf, pf, kinds, Rb, pb, cq, frame, point, Ce, q, F, tcp_axes, dX_out):  # pragma: no cover
    n = kinds.shape[0]
    R, Tm, p, Rk, ok, X, M, j = _work(n)
    Fb = np.empty(6)
    dX = np.empty(6)
    w = np.empty(6)
    v = np.empty(6)
    out = np.empty(6)
    for i in range(q.shape[0]):
        _frames(Rf, pf, kinds, Rb, pb, q, i, R, Tm, p, Rk, ok)
        if tcp_axes:
            _rotate6(Rk, n, F[i], Fb, False)
        else:
            for a in range(6):
                Fb[a] = F[i, a]
        _dX_base(kinds, cq, frame, point, Ce, Rk, ok, Fb, dX, X, w, v, j)
        if tcp_axes:
            _rotate6(Rk, n, dX, out, True)
            for a in range(6):
                dX_out[i, a] = out[a]
        else:
            for a in range(6):
                dX_out[i, a] = dX[a]


@_jit
def _tolerance_kernel(Rf, pf, kinds, Rb, pb, cq, frame, point, Ce, q, F, Ttol, m_out):  # pragma: no cover
    # F (6,), Ttol (6, 6) at the TCP in TCP axes
    n = kinds.shape[0]
    R, Tm, p, Rk, ok, X, M, j = _work(n)
    Fb = np.empty(6)
    dX = np.empty(6)
    w = np.empty(6)
    v = np.empty(6)
    dt = np.empty(6)
    for i in range(q.shape[0]):
        _frames(Rf, pf, kinds, Rb, pb, q, i, R, Tm, p, Rk, ok)
        _rotate6(Rk, n, F, Fb, False)
        _dX_base(kinds, cq, frame, point, Ce, Rk, ok, Fb, dX, X, w, v, j)
        _rotate6(Rk, n, dX, dt, True)
        s = 0.0
        for a in range(6):
            for c in range(6):
                s += dt[a] * Ttol[a, c] * dt[c]
        m_out[i] = np.sqrt(max(s, 0.0))


@_jit
def _expected_kernel(Rf, pf, kinds, Rb, pb, cq, frame, point, Ce, q, Ttol, mu, S, out):  # pragma: no cover
    # E[m^2] = tr(T C S C^T) + (C mu)^T T (C mu), all at the TCP in TCP axes (eq. C.25)
    n = kinds.shape[0]
    R, Tm, p, Rk, ok, X, M, j = _work(n)
    Cb = np.empty((6, 6))
    C = np.empty((6, 6))
    CS = np.empty((6, 6))
    md = np.empty(6)
    for i in range(q.shape[0]):
        _frames(Rf, pf, kinds, Rb, pb, q, i, R, Tm, p, Rk, ok)
        _C_base(kinds, cq, frame, point, Ce, Rk, ok, Cb, X, M, j)
        _to_tcp66(Rk, n, Cb, C)
        for a in range(6):
            s = 0.0
            for c in range(6):
                s += C[a, c] * mu[c]
            md[a] = s
            for c in range(6):
                t = 0.0
                for d in range(6):
                    t += C[a, d] * S[d, c]
                CS[a, c] = t
        e = 0.0
        for a in range(6):
            for c in range(6):
                sdx = 0.0  # (C S C^T)[c, a]
                for d in range(6):
                    sdx += CS[c, d] * C[a, d]
                e += Ttol[a, c] * sdx + md[a] * Ttol[a, c] * md[c]
        out[i] = e


def _args(chain, c_q, b):
    return (np.ascontiguousarray(chain.R_fixed), np.ascontiguousarray(chain.p_fixed),
            np.ascontiguousarray(chain.kinds.astype(np.int64)), np.ascontiguousarray(chain.R_base),
            np.ascontiguousarray(chain.p_base), np.ascontiguousarray(c_q, dtype=np.float64),
            b.frame, np.ascontiguousarray(b.point), np.ascontiguousarray(b.C))


def _flat(q, n):
    q = np.ascontiguousarray(q, dtype=np.float64)
    return q.reshape(-1, n), q.shape[:-1]


def compliance(chain, c_q, b, q, tcp_axes: bool) -> np.ndarray:
    """``C_x`` (..., 6, 6) at the TCP point, base or TCP axes."""
    qf, batch = _flat(q, chain.n)
    C = np.empty((qf.shape[0], 6, 6))
    _compliance_kernel(*_args(chain, c_q, b), qf, tcp_axes, C)
    return C.reshape(batch + (6, 6))


def deflection(chain, c_q, b, q, F, tcp_axes: bool) -> np.ndarray:
    """``dX`` (..., 6) at the TCP under ``F`` (..., 6) at the TCP, both in base or TCP axes."""
    q = np.asarray(q, dtype=float)
    batch = np.broadcast_shapes(q.shape[:-1], F.shape[:-1])
    qf, _ = _flat(np.broadcast_to(q, batch + (chain.n,)), chain.n)
    Ff = np.ascontiguousarray(np.broadcast_to(F, batch + (6,)).reshape(-1, 6), dtype=np.float64)
    dX = np.empty((qf.shape[0], 6))
    _deflection_kernel(*_args(chain, c_q, b), qf, Ff, tcp_axes, dX)
    return dX.reshape(batch + (6,))


def tolerance(chain, c_q, b, q, T_tol, F) -> np.ndarray:
    """Tolerance metric ``m`` (...,); ``T_tol`` (6, 6), ``F`` (6,) at the TCP in TCP axes."""
    qf, batch = _flat(q, chain.n)
    m = np.empty(qf.shape[0])
    _tolerance_kernel(*_args(chain, c_q, b), qf, np.ascontiguousarray(F, dtype=np.float64),
                      np.ascontiguousarray(T_tol, dtype=np.float64), m)
    return m.reshape(batch)


def expected(chain, c_q, b, q, T_tol, mu, S) -> np.ndarray:
    """``E[m^2]`` (...,) (eq. C.25); ``T_tol``, ``S`` (6, 6), ``mu`` (6,) at the TCP in TCP axes."""
    qf, batch = _flat(q, chain.n)
    out = np.empty(qf.shape[0])
    _expected_kernel(*_args(chain, c_q, b), qf, np.ascontiguousarray(T_tol, dtype=np.float64),
                     np.ascontiguousarray(mu, dtype=np.float64), np.ascontiguousarray(S, dtype=np.float64), out)
    return out.reshape(batch)
