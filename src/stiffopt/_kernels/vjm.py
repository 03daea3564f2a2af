"""Compiled VJM kernels (block level over ``N`` configurations and one configuration per call):
forward kinematics, Jacobian, ``C_x = J C_q J^T``, deflection ``dX = C_x F``, the fused tolerance
metric ``q -> m`` (eq. 3.11), the tolerance metric from given compliances, and configuration checks.

The batch kernels are made by :func:`~stiffopt._kernels.lanes.lane_kernels` from a per-lane body
each: ``kernel(lo, hi, G, kinds, q, *args)`` on the packed chain ``G, kinds`` of
:func:`~stiffopt._kernels.lanes.chain_args` and a row range ``lo, hi``, so callers can split a batch
over threads (they release the GIL); ``kernel1`` is the one-configuration variant. The Python
wrappers (:func:`fk_jacobian`, :func:`compliance_tcp`, :func:`deflection_tcp`,
:func:`tolerance_metric`, ...) accept any batch shape (..., n).
"""

from __future__ import annotations

import numpy as np

from . import lanes as _lanes
from .lanes import BLOCK, HAVE_NUMBA, _flat, _vec, chain_args, parallel_map, warm_chain

if HAVE_NUMBA:
    from .lanes import (
        _inline,
        _jit,
        _jit_inline,
        jac_lanes,
        lane_kernels,
        metric_lanes,
        to_tcp,
        wrench_in_base,
        wrench_lanes,
    )

    # Per-lane bodies of the batch kernels (see lanes.lane_kernel): rows start..start+L-1 from the
    # joint frames Rk (n + 2, 9, L), ok (n + 2, 3, L); W the body's scratch, args the kernel's
    # arguments after q, outputs last.
    @_inline
    def _pose_out(Rk, ok, n, start, L, T_out):  # pragma: no cover - compiled
        R = Rk[n]
        p = ok[n]
        for b in range(L):
            i = start + b
            for a in range(3):
                for c in range(3):
                    T_out[i, a, c] = R[3 * a + c, b]
                T_out[i, a, 3] = p[a, b]
                T_out[i, 3, a] = 0.0
            T_out[i, 3, 3] = 1.0

    @_inline
    def _fk_body(kinds, start, L, Rk, ok, W, args, LC):  # pragma: no cover - compiled
        """T_out[i] (4, 4) = T_base_tcp(q[i]); args = (T_out,)."""
        (T_out,) = args
        _pose_out(Rk, ok, kinds.shape[0], start, L, T_out)

    @_inline
    def _jac_scratch(n, L):  # pragma: no cover - compiled
        return (np.empty((6, n, L)),)

    @_inline
    def _fk_jacobian_body(kinds, start, L, Rk, ok, W, args, LC):  # pragma: no cover - compiled
        """T_out[i] (4, 4) and J_out[i] (6, n) at the TCP, base (or TCP) axes; args = (tcp_axes,
        T_out, J_out)."""
        tcp_axes, T_out, J_out = args
        (J,) = W
        n = kinds.shape[0]
        jac_lanes(kinds, L, Rk, ok, tcp_axes, J, LC)
        _pose_out(Rk, ok, n, start, L, T_out)
        for b in range(L):
            for a in range(6):
                for k in range(n):
                    J_out[start + b, a, k] = J[a, k, b]

    @_inline
    def _compliance_scratch(n, L):  # pragma: no cover - compiled
        # J, J C_q, the upper triangle of C row by row
        return np.empty((6, n, L)), np.empty((6, n, L)), np.empty((21, L))

    @_inline
    def _compliance_body(kinds, start, L, Rk, ok, W, args, LC):  # pragma: no cover - compiled
        """C_out[i] (6, 6) = J C_q J^T at the TCP, TCP (or base) axes; args = (cq, tcp_axes, C_out)."""
        cq, tcp_axes, C_out = args
        J, Jc, acc = W
        n = kinds.shape[0]
        jac_lanes(kinds, L, Rk, ok, tcp_axes, J, LC)
        for a in range(6):  # J C_q, once
            for k in range(n):
                ck = cq[k]
                for b in range(L):
                    Jc[a, k, b] = J[a, k, b] * ck
        e = 0
        for a in range(6):
            for c in range(a, 6):
                for b in range(L):
                    acc[e, b] = 0.0
                for k in range(n):
                    for b in range(L):
                        acc[e, b] += Jc[a, k, b] * J[c, k, b]
                e += 1
        for b in range(L):  # one configuration's matrix at a time (contiguous stores)
            i = start + b
            e = 0
            for a in range(6):
                for c in range(a, 6):
                    v = acc[e, b]
                    C_out[i, a, c] = v
                    C_out[i, c, a] = v
                    e += 1

    @_inline
    def _wrench_scratch(n, L):  # pragma: no cover - compiled
        # F in base axes, dX in base axes, dX in the output axes, the metric's sum
        return np.empty((6, L)), np.empty((6, L)), np.empty((6, L)), np.empty(L)

    @_inline
    def _deflection_body(kinds, start, L, Rk, ok, W, args, LC):  # pragma: no cover - compiled
        """dX_out[i] (6,) = J C_q J^T F at the TCP; args = (cq, F, tcp_axes, dX_out), F (1, 6)
        shared or (N, 6), same axes."""
        cq, F, tcp_axes, dX_out = args
        Fb, dX, dY, _ = W
        R = Rk[kinds.shape[0]]
        wrench_in_base(R, L, F, start, Fb, tcp_axes)
        wrench_lanes(kinds, cq, L, Rk, ok, Fb, dX)
        to_tcp(R, L, dX, dY, tcp_axes)
        for b in range(L):
            for a in range(6):
                dX_out[start + b, a] = dY[a, b]

    @_inline
    def _tolerance_body(kinds, start, L, Rk, ok, W, args, LC):  # pragma: no cover - compiled
        """m_out[i] = sqrt(dX^T T dX), dX = J C_q J^T F (eq. 3.11); args = (cq, F, Ttol, tcp_axes,
        m_out), F (1, 6) and Ttol (6, 6) in the axes chosen by ``tcp_axes`` at the TCP point."""
        cq, F, Ttol, tcp_axes, m_out = args
        Fb, dX, dY, acc = W
        R = Rk[kinds.shape[0]]
        wrench_in_base(R, L, F, start, Fb, tcp_axes)
        wrench_lanes(kinds, cq, L, Rk, ok, Fb, dX)
        to_tcp(R, L, dX, dY, tcp_axes)
        metric_lanes(Ttol, L, dY, acc, start, m_out)

    # the batch kernels ``k(lo, hi, G, kinds, q, *args)``: blocks of BLOCK lanes, and ``k1``: one
    # configuration at a time (scalar code)
    fk_batch, fk_batch1 = lane_kernels("fk_batch", _fk_body)
    fk_jacobian_batch, fk_jacobian_batch1 = lane_kernels("fk_jacobian_batch", _fk_jacobian_body, _jac_scratch)
    compliance_batch, compliance_batch1 = lane_kernels("compliance_batch", _compliance_body, _compliance_scratch)
    deflection_batch, deflection_batch1 = lane_kernels("deflection_batch", _deflection_body, _wrench_scratch)
    tolerance_batch, tolerance_batch1 = lane_kernels("tolerance_batch", _tolerance_body, _wrench_scratch)

    @_jit
    def tolerance_from_c(C, F, Ttol, m_out):  # pragma: no cover - compiled
        """m_out[i] = sqrt(dX^T T dX), dX = C[i] F; C (N, 6, 6), F (M, 6) (M = 1 or N).
        Returns -1, or the index of the first matrix or wrench with a NaN/inf.

        The quadratic form runs over the non-zero entries of T's upper triangle only
        (``T[a, c] + T[c, a]`` off the diagonal: exact for any T), so a sparse tolerance (a
        cylinder has 10 non-zero entries of 36) costs a fraction; NaN/inf in C or F are still
        caught through dX."""
        N = C.shape[0]
        shared = F.shape[0] == 1
        ia = np.empty(21, dtype=np.int64)
        ic = np.empty(21, dtype=np.int64)
        w = np.empty(21)
        nz = 0
        for a in range(6):
            for c in range(a, 6):
                t = Ttol[a, c] if a == c else Ttol[a, c] + Ttol[c, a]
                if t != 0.0:
                    ia[nz] = a
                    ic[nz] = c
                    w[nz] = t
                    nz += 1
        dX = np.empty(6)
        for i in range(N):
            r = 0 if shared else i
            f0, f1, f2, f3, f4, f5 = F[r, 0], F[r, 1], F[r, 2], F[r, 3], F[r, 4], F[r, 5]
            tot = 0.0
            for a in range(6):
                v = (C[i, a, 0] * f0 + C[i, a, 1] * f1 + C[i, a, 2] * f2 + C[i, a, 3] * f3
                     + C[i, a, 4] * f4 + C[i, a, 5] * f5)
                dX[a] = v
                tot += v
            acc = 0.0
            for e in range(nz):
                acc += w[e] * dX[ia[e]] * dX[ic[e]]
            if not (np.isfinite(acc) and np.isfinite(tot)):
                for a in range(6):
                    if not np.isfinite(F[r, a]):
                        return i
                    for c in range(6):
                        if not np.isfinite(C[i, a, c]):
                            return i
            m_out[i] = np.sqrt(max(acc, 0.0))
        return -1

    @_jit
    def check_q_batch(q, lower, upper, tol, limits):  # pragma: no cover - compiled
        """First problem in q (N, n): 0 fine, i + 1 NaN/inf at flat index i, -(i + 1) joint limit
        violated at flat index i (only with ``limits``)."""
        N, n = q.shape
        for i in range(N):
            for k in range(n):
                if not np.isfinite(q[i, k]):
                    return i * n + k + 1
        if limits:
            for i in range(N):
                for k in range(n):
                    v = q[i, k]
                    if v < lower[k] - tol or v > upper[k] + tol:
                        return -(i * n + k + 1)
        return 0


    @_jit_inline
    def _check_one(P, q, n, mode):  # pragma: no cover - compiled
        """0, or 1 + k when q[k] is NaN/inf, or (mode & 4) 1 + n + k when q[k] is outside
        [lower - tol, upper + tol]; P = [c_q (n), lower (n), upper (n), tol]."""
        for k in range(n):
            if not np.isfinite(q[k]):
                return 1 + k
        if mode & 4:
            tol = P[3 * n]
            for k in range(n):
                if q[k] < P[n + k] - tol or q[k] > P[2 * n + k] + tol:
                    return 1 + n + k
        return 0

    @_jit
    def vjm_one(G, kinds, P, q, F, Ttol, mode, out):  # pragma: no cover - compiled
        """One configuration in one call (public single calls): check, then compute (scalar code).

        q (n,) rad; P = [c_q (n), lower (n), upper (n), tol] (see :func:`one_pack`); F (6,) the
        wrench and Ttol (6, 6), both at the TCP in the axes chosen by ``mode``. ``mode`` bits:
        value & 3 = 0 -> C_x into out (6, 6); 1 -> dX into out[:6]; 2 -> m into out[0]; & 4 check
        the joint limits (q within [lower - tol, upper + tol]); & 8 TCP axes (else base axes).
        Returns 0 when done, 1 + k when q[k] is NaN/inf, 1 + n + k when q[k] is outside its
        limits, 1 + 2 n when F has a NaN/inf (nothing computed then).
        """
        n = kinds.shape[0]
        code = _check_one(P, q, n, mode)
        if code != 0:
            return code
        what = mode & 3
        if what != 0:
            for a in range(6):
                if not np.isfinite(F[a]):
                    return 1 + 2 * n
        tcp = (mode & 8) != 0
        cq = P[:n]
        q2 = q.reshape((1, n))
        # rows 0..1 as int64 values, as a Python caller passes them: literal 0, 1 would compile the
        # batch kernel once more, for Literal[int] arguments
        lo, hi = np.int64(0), np.int64(1)
        if what == 0:
            compliance_batch1(lo, hi, G, kinds, q2, (cq, tcp, out.reshape((1, 6, 6))))
        elif what == 1:
            deflection_batch1(lo, hi, G, kinds, q2, (cq, F.reshape((1, 6)), tcp, out[:6].reshape((1, 6))))
        else:
            tolerance_batch1(lo, hi, G, kinds, q2, (cq, F.reshape((1, 6)), Ttol, tcp, out.reshape(-1)[:1]))
        return 0

    @_jit
    def kin_one(G, kinds, P, q, mode, T_out, J_out):  # pragma: no cover - compiled
        """One configuration in one call: check q as :func:`vjm_one` does (mode & 4: the limits),
        then T_base_tcp into T_out (4, 4) and, with mode & 1, the Jacobian at the TCP into
        J_out (6, n) (mode & 8: TCP axes, else base axes). Returns 0 or :func:`vjm_one`'s codes."""
        n = kinds.shape[0]
        code = _check_one(P, q, n, mode)
        if code != 0:
            return code
        q2 = q.reshape((1, n))
        lo, hi = np.int64(0), np.int64(1)  # not literals (see vjm_one)
        if mode & 1:
            fk_jacobian_batch1(lo, hi, G, kinds, q2, ((mode & 8) != 0, T_out.reshape((1, 4, 4)),
                                                      J_out.reshape((1, 6, n))))
        else:
            fk_batch1(lo, hi, G, kinds, q2, (T_out.reshape((1, 4, 4)),))
        return 0

    _FAMILY = ("fk_batch", "fk_jacobian_batch", "compliance_batch", "deflection_batch", "tolerance_batch")
    KERNELS = _FAMILY + tuple(k + "1" for k in _FAMILY) + ("tolerance_from_c", "check_q_batch",
                                                          "vjm_one", "kin_one")
else:  # pragma: no cover
    KERNELS = ()



SMALL = 4  # batches up to this size run the one-configuration specialisation


def _run(name: str, N: int, threads: int | None, args: tuple) -> None:
    """Run batch kernel ``name`` as ``name(0, N, *args)``, ``args = (G, kinds, q, body arguments)``
    (the one-configuration variant ``name1``
    for tiny batches), on threads for large batches."""
    if N <= SMALL:
        _ONE[name](0, N, *args)
    elif N < 8 * BLOCK or (threads is None and _lanes._DEFAULT_THREADS == 1) or threads == 1:
        _BLK[name](0, N, *args)
    else:
        parallel_map(_BLK[name], N, threads, args)


if HAVE_NUMBA:
    _BLK = {k: globals()[k] for k in _FAMILY}
    _ONE = {k: globals()[k + "1"] for k in _FAMILY}


def fk_only(chain, q: np.ndarray, threads: int | None = None) -> np.ndarray:
    """``T_base_tcp (..., 4, 4)`` for q (..., n)."""
    G, kinds = chain_args(chain)
    qf, batch = _flat(q, chain.n)
    T = np.empty((qf.shape[0], 4, 4))
    _run("fk_batch", qf.shape[0], threads, (G, kinds, qf, (T,)))
    return T.reshape(batch + (4, 4))


def fk_jacobian(chain, q: np.ndarray, tcp_axes: bool = False, threads: int | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """``(T_base_tcp (..., 4, 4), J (..., 6, n))``; J at the TCP point, base or TCP axes."""
    G, kinds = chain_args(chain)
    qf, batch = _flat(q, chain.n)
    T = np.empty((qf.shape[0], 4, 4))
    J = np.empty((qf.shape[0], 6, chain.n))
    _run("fk_jacobian_batch", qf.shape[0], threads, (G, kinds, qf, (bool(tcp_axes), T, J)))
    return T.reshape(batch + (4, 4)), J.reshape(batch + (6, chain.n))


def compliance_tcp(chain, c_q: np.ndarray, q: np.ndarray, tcp_axes: bool = True,
                   threads: int | None = None) -> np.ndarray:
    """VJM ``C_x = J C_q J^T`` (..., 6, 6) at the TCP point, TCP (default) or base axes."""
    G, kinds = chain_args(chain)
    if q.ndim == 1 and type(q) is np.ndarray:  # one configuration: the shortest path
        C = np.empty((6, 6))
        compliance_batch1(0, 1, G, kinds, _vec(q).reshape(1, -1), (_vec(c_q), bool(tcp_axes),
                                                                   C.reshape(1, 6, 6)))
        return C
    qf, batch = _flat(q, chain.n)
    N = qf.shape[0]
    C = np.empty((N, 6, 6))
    _run("compliance_batch", N, threads, (G, kinds, qf, (_vec(c_q), bool(tcp_axes), C)))
    return C.reshape(batch + (6, 6))


def deflection_tcp(chain, c_q: np.ndarray, q: np.ndarray, F: np.ndarray, tcp_axes: bool = True,
                   threads: int | None = None) -> np.ndarray:
    """VJM deflection ``dX = J C_q J^T F`` (..., 6); F (6,) or (..., 6) in the same axes."""
    qf, batch = _flat(q, chain.n)
    G, kinds = chain_args(chain)
    F = np.asarray(F, dtype=float)
    if F.ndim == 1:
        Ff = _vec(F).reshape(1, 6)
    else:
        Ff = _vec(np.broadcast_to(F, batch + (6,)).reshape(-1, 6))
    dX = np.empty((qf.shape[0], 6))
    _run("deflection_batch", qf.shape[0], threads, (G, kinds, qf, (_vec(c_q), Ff, bool(tcp_axes), dX)))
    return dX.reshape(batch + (6,))


def tolerance_metric(chain, c_q: np.ndarray, q: np.ndarray, T_tol: np.ndarray, F: np.ndarray,
                     tcp_axes: bool = True, threads: int | None = None) -> np.ndarray:
    """Tolerance metric ``m = sqrt(dX^T T dX)``, ``dX = J C_q J^T F`` (eq. 3.11), shape (...).

    ``T_tol`` (6, 6) and ``F`` (6,) are at the TCP point in TCP axes (``tcp_axes=True``) or base axes.
    ``threads``: None the default (:func:`set_threads`), 0 every core, k that many threads.
    """
    G, kinds = chain_args(chain)
    qf, batch = _flat(q, chain.n)
    m = np.empty(qf.shape[0])
    _run("tolerance_batch", qf.shape[0], threads,
         (G, kinds, qf, (_vec(c_q), _vec(F).reshape(1, 6), _vec(T_tol), bool(tcp_axes), m)))
    return m.reshape(batch)


def tolerance_from_compliance(C: np.ndarray, T_tol: np.ndarray, F: np.ndarray) -> np.ndarray | None:
    """``m = sqrt((C F)^T T (C F))`` for C (..., 6, 6), T (6, 6), F (6,) or (..., 6); None when an
    entry of C or F is NaN/inf (the caller reports it)."""
    batch = C.shape[:-2]
    Cf = _vec(C).reshape(-1, 6, 6)
    F = np.asarray(F, dtype=float)
    Ff = _vec(F).reshape(1, 6) if F.ndim == 1 else _vec(np.broadcast_to(F, batch + (6,)).reshape(-1, 6))
    m = np.empty(Cf.shape[0])
    if tolerance_from_c(Cf, Ff, _vec(T_tol), m) >= 0:
        return None
    return m.reshape(batch)


def one_pack(c_q: np.ndarray, lower: np.ndarray, upper: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """The packed per-robot constants ``P = [c_q (n), lower (n), upper (n), tol]`` of :func:`vjm_one`."""
    return np.concatenate([np.asarray(c_q, float), np.asarray(lower, float), np.asarray(upper, float),
                           [float(tol)]])


MODE_C, MODE_DX, MODE_M, MODE_LIMITS, MODE_TCP = 0, 1, 2, 4, 8  # bits of vjm_one's ``mode``


def check_q(q: np.ndarray, lower: np.ndarray, upper: np.ndarray, tol: float, limits: bool
            ) -> tuple[int, int]:
    """``(code, flat index)`` of the first NaN/inf (code 1) or limit violation (code 2) in q (..., n)."""
    n = lower.shape[0]
    c = check_q_batch(_vec(q).reshape(-1, n), _vec(lower), _vec(upper), float(tol), bool(limits))
    if c == 0:
        return 0, -1
    return (1, c - 1) if c > 0 else (2, -c - 1)




def _warm_one(ch, c: np.ndarray, n: int) -> None:
    G, kinds = chain_args(ch)
    P = one_pack(c, -np.ones(n), np.ones(n))
    q = np.zeros(n)
    vjm_one(G, kinds, P, q, np.zeros(6), np.eye(6), MODE_C | MODE_LIMITS, np.empty((6, 6)))
    vjm_one(G, kinds, P, q, np.zeros(6), np.eye(6), MODE_DX | MODE_LIMITS, np.empty(6))
    kin_one(G, kinds, P, q, MODE_LIMITS, np.empty((4, 4)), np.empty((6, n)))
    kin_one(G, kinds, P, q, MODE_LIMITS | 1, np.empty((4, 4)), np.empty((6, n)))



def warmup_steps() -> list[tuple[str, object]]:
    """``(name, call)`` pairs that compile (or load) this family's kernels (see ``warmup``)."""
    if not HAVE_NUMBA:
        return []
    n = 2
    ch = warm_chain(n)
    q = np.zeros((1, n))
    c = np.ones(n)
    qb = np.zeros((SMALL + 1, n))
    steps = []
    for qq, sfx in ((q, "1"), (qb, "")):
        steps += [
            ("fk_batch" + sfx, lambda qq=qq: fk_only(ch, qq)),
            ("fk_jacobian_batch" + sfx, lambda qq=qq: fk_jacobian(ch, qq)),
            ("compliance_batch" + sfx, lambda qq=qq: compliance_tcp(ch, c, qq)),
            ("deflection_batch" + sfx, lambda qq=qq: deflection_tcp(ch, c, qq, np.zeros(6))),
            ("tolerance_batch" + sfx, lambda qq=qq: tolerance_metric(ch, c, qq, np.eye(6), np.zeros(6))),
        ]
    steps += [
        ("tolerance_from_c", lambda: tolerance_from_compliance(np.eye(6)[None], np.eye(6), np.zeros(6))),
        ("check_q_batch", lambda: check_q(q, np.zeros(n), np.zeros(n), 0.0, True)),
        ("vjm_one", lambda: _warm_one(ch, c, n)),
    ]
    return steps
