"""The one compiled (numba) kinematics kernel family: FK, Jacobian, VJM compliance, deflection,
tolerance metric, configuration checks and the Levenberg-Marquardt IK loop.

Every quantity comes from the same two lane-parallel routines, :func:`fk_frames` (joint frames and
TCP pose) and :func:`jac_lanes` (geometric Jacobian at the TCP), which work on ``L`` configurations
at once in structure-of-arrays layout (lane index last), so their inner loops vectorise (SIMD) for
a block of ``BLOCK`` configurations and degrade to scalar code for one configuration (``L = 1``,
used by IK and single calls). Sine and cosine use a branch-free polynomial (:func:`_sincos`) that
vectorises, accurate to 1-2 ulp.

The formulas are those of :mod:`stiffopt.kinematics`, whose numpy functions are the test oracle;
tests check both against Pinocchio to 1e-12. Deflection and the tolerance metric use the wrench
directly (``tau_k = z_k . (m + (p - o_k) x f)``, ``dX = sum_k J_k c_k tau_k``) and never form J.

Entry points (all compiled lazily on first use and cached on disk, ``cache=True``; each takes the
packed chain ``G, kinds`` of :func:`chain_args`):

* block level, over ``N`` configurations ``q (N, n)``: :func:`fk_batch`, :func:`fk_jacobian_batch`,
  :func:`compliance_batch`, :func:`deflection_batch`, :func:`tolerance_batch`,
  :func:`check_q_batch`; each has a ``lo, hi`` range argument (block of rows ``lo..hi``) so
  callers can split a batch over threads (the kernels release the GIL);
* per configuration (``L = 1`` lanes): :func:`solve_lm` (IK), and the block kernels with ``N = 1``.

Python wrappers below (:func:`fk_jacobian`, :func:`compliance_tcp`, :func:`deflection_tcp`,
:func:`tolerance_metric`) keep the names used elsewhere and accept any batch shape (..., n).
"""

from __future__ import annotations

import os
import sys

import numpy as np

try:  # numba is a dependency, but keep the package importable without it
    import numba as _nb

    HAVE_NUMBA = True
except Exception:  # pragma: no cover - exercised only where numba is missing
    _nb = None
    HAVE_NUMBA = False

__all__ = ["HAVE_NUMBA", "BLOCK", "chain_args", "fk_jacobian", "fk_only", "compliance_tcp",
           "tolerance_metric", "deflection_tcp", "tolerance_from_compliance", "check_q",
           "solve_lm", "parallel_map", "set_threads", "warmup", "KERNELS", "one_pack", "vjm_one", "kin_one"]

BLOCK = 64  # configurations per block: structure-of-arrays, so inner loops vectorise

# ---------------------------------------------------------------------------------------------
# compile notice: one line on stderr the first time a kernel has to be compiled in this process
_notice: dict = {"shown": False, "compiled": []}
# modules whose entry kernels the notice reports: {module: kernel names}; other kernel modules add theirs
_WATCHED: dict = {}


def _on_compile(name: str) -> None:
    if not _notice["shown"]:
        _notice["shown"] = True
        print("stiffopt: compiling kernels, first run only (cached afterwards; "
              "`stiffopt warmup` does it ahead)", file=sys.stderr, flush=True)
    _notice["compiled"].append(name)
    print(f"  compiling {name} ...", file=sys.stderr, flush=True)


if HAVE_NUMBA:
    from numba.core import event as _event

    class _CompileListener(_event.Listener):
        """Reports the compilation (not the cache load) of every top-level stiffopt kernel: the
        entry kernels here and those of other stiffopt modules (e.g. the extended stiffness
        model's); kernels compiled inside another's compilation are part of it."""

        depth = 0

        def on_start(self, event):  # pragma: no cover - runs only when compiling
            d = event.data.get("dispatcher") if isinstance(event.data, dict) else None
            f = getattr(d, "py_func", None)
            if self.depth == 0 and str(getattr(f, "__module__", "")).startswith("stiffopt"):
                _on_compile(getattr(f, "__qualname__", "kernel").rsplit(".", 1)[-1])
            self.depth += 1

        def on_end(self, event):  # pragma: no cover
            self.depth = max(0, self.depth - 1)

    _event.register("numba:compile", _CompileListener())

    _jit = _nb.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
    from numba import literally

    _jit_inline = _nb.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})

    # -- sin and cos without libm calls (so loops vectorise): Cody-Waite reduction to
    #    [-pi/4, pi/4] and the fdlibm minimax polynomials; |x| < 1e5 rad (checked by callers)
    _PIO2_1 = 1.57079632673412561417e+00
    _PIO2_1T = 6.07710050650619224932e-11
    _S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
    _S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
    _C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
    _C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11

    @_jit_inline
    def _sincos(x):  # pragma: no cover - compiled
        k = np.floor(x * 0.63661977236758134308 + 0.5)
        r = (x - k * _PIO2_1) - k * _PIO2_1T
        z = r * r
        s = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
        c = 1.0 - 0.5 * z + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
        n = np.int64(k)
        odd = (n & 1) != 0
        ss = c if odd else s
        cc = s if odd else c
        if (n & 2) != 0:
            ss = -ss
        if ((n + 1) & 2) != 0:
            cc = -cc
        return ss, cc

    @_jit_inline
    def fk_frames(G, kinds, qT, L, Rk, ok, T, LC):  # pragma: no cover - compiled
        """Every joint frame and the TCP pose of ``L`` configurations (lanes), base frame.

        G (n + 2, 12): rows 0..n the fixed placements [R row-major, p] (row n: tip to TCP),
        row n + 1 the base. qT (n, L) joint values. Out: Rk (n + 2, 9, L) row-major rotations
        and ok (n + 2, 3, L) origins: entries 0..n-1 the joint frames after their motion (z = the
        joint axis), n the TCP, n + 1 the base. T (9, L) is work space.
        """
        literally(LC)
        if LC > 0:
            L = LC
        n = kinds.shape[0]
        for b in range(L):
            for i in range(9):
                Rk[n + 1, i, b] = G[n + 1, i]
            for a in range(3):
                ok[n + 1, a, b] = G[n + 1, 9 + a]
        for k in range(n + 1):
            Rp = Rk[k - 1]  # k = 0: the base (entry n + 1)
            op = ok[k - 1]
            Rn = Rk[k]
            on = ok[k]
            for a in range(3):
                for b in range(L):
                    on[a, b] = op[a, b]
            # p += R pf[k] (zero entries of pf skipped: uniform over lanes)
            for j in range(3):
                f = G[k, 9 + j]
                if f != 0.0:
                    for a in range(3):
                        for b in range(L):
                            on[a, b] += Rp[3 * a + j, b] * f
            direct = k == n or kinds[k] != 0
            D = Rn if direct else T
            # R Rf[k], one column at a time; most fixed rotations are signed permutations
            for c in range(3):
                g0 = G[k, c]
                g1 = G[k, 3 + c]
                g2 = G[k, 6 + c]
                nz = (g0 != 0.0) + 2 * (g1 != 0.0) + 4 * (g2 != 0.0)
                for a in range(3):
                    i = 3 * a + c
                    if nz == 1:
                        for b in range(L):
                            D[i, b] = Rp[3 * a, b] * g0
                    elif nz == 2:
                        for b in range(L):
                            D[i, b] = Rp[3 * a + 1, b] * g1
                    elif nz == 4:
                        for b in range(L):
                            D[i, b] = Rp[3 * a + 2, b] * g2
                    else:
                        for b in range(L):
                            D[i, b] = Rp[3 * a, b] * g0 + Rp[3 * a + 1, b] * g1 + Rp[3 * a + 2, b] * g2
            if k == n:
                break
            if direct:  # prismatic: along the new z
                for a in range(3):
                    for b in range(L):
                        on[a, b] += Rn[3 * a + 2, b] * qT[k, b]
            else:
                for b in range(L):
                    sn, cs = _sincos(qT[k, b])
                    for a in range(3):
                        x = T[3 * a, b]
                        y = T[3 * a + 1, b]
                        Rn[3 * a, b] = cs * x + sn * y
                        Rn[3 * a + 1, b] = cs * y - sn * x
                        Rn[3 * a + 2, b] = T[3 * a + 2, b]

    @_jit_inline
    def jac_lanes(kinds, L, Rk, ok, tcp_axes, J, LC):  # pragma: no cover - compiled
        """J (6, n, L) at the TCP point, rows [v; w], base axes (or TCP axes), from
        :func:`fk_frames`' output."""
        literally(LC)
        if LC > 0:
            L = LC
        n = kinds.shape[0]
        R = Rk[n]
        p = ok[n]
        o = ok
        for k in range(n):
            rev = kinds[k] == 0
            for b in range(L):
                z0 = Rk[k, 2, b]
                z1 = Rk[k, 5, b]
                z2 = Rk[k, 8, b]
                if rev:
                    dx = p[0, b] - o[k, 0, b]
                    dy = p[1, b] - o[k, 1, b]
                    dz = p[2, b] - o[k, 2, b]
                    v0 = z1 * dz - z2 * dy
                    v1 = z2 * dx - z0 * dz
                    v2 = z0 * dy - z1 * dx
                    w0 = z0
                    w1 = z1
                    w2 = z2
                else:
                    v0 = z0
                    v1 = z1
                    v2 = z2
                    w0 = 0.0
                    w1 = 0.0
                    w2 = 0.0
                if tcp_axes:
                    for a in range(3):
                        J[a, k, b] = R[a, b] * v0 + R[3 + a, b] * v1 + R[6 + a, b] * v2
                        J[3 + a, k, b] = R[a, b] * w0 + R[3 + a, b] * w1 + R[6 + a, b] * w2
                else:
                    J[0, k, b] = v0
                    J[1, k, b] = v1
                    J[2, k, b] = v2
                    J[3, k, b] = w0
                    J[4, k, b] = w1
                    J[5, k, b] = w2

    @_jit_inline
    def wrench_lanes(kinds, cq, L, Rk, ok, Fb, dX, LC):  # pragma: no cover - compiled
        """dX (6, L) = J C_q J^T F for F (6, L), all at the TCP point in base axes, without J."""
        literally(LC)
        if LC > 0:
            L = LC
        n = kinds.shape[0]
        p = ok[n]
        o = ok
        for a in range(6):
            for b in range(L):
                dX[a, b] = 0.0
        for k in range(n):
            ck = cq[k]
            if kinds[k] == 0:
                for b in range(L):
                    dx = p[0, b] - o[k, 0, b]
                    dy = p[1, b] - o[k, 1, b]
                    dz = p[2, b] - o[k, 2, b]
                    z0 = Rk[k, 2, b]
                    z1 = Rk[k, 5, b]
                    z2 = Rk[k, 8, b]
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
                for b in range(L):
                    z0 = Rk[k, 2, b]
                    z1 = Rk[k, 5, b]
                    z2 = Rk[k, 8, b]
                    t = ck * (z0 * Fb[0, b] + z1 * Fb[1, b] + z2 * Fb[2, b])
                    dX[0, b] += t * z0
                    dX[1, b] += t * z1
                    dX[2, b] += t * z2

    @_jit_inline
    def _load_lanes(q, start, L, qT, LC):  # pragma: no cover - compiled
        literally(LC)
        if LC > 0:
            L = LC
        n = qT.shape[0]
        big = 0.0
        for b in range(L):
            for k in range(n):
                v = q[start + b, k]
                qT[k, b] = v
                big = max(big, abs(v))
        return big

    @_jit_inline
    def _libm_lanes(G, kinds, qT, L, Rk, ok, T, LC):  # pragma: no cover - compiled
        literally(LC)
        if LC > 0:
            L = LC
        # |q| >= 1e5 rad somewhere in the block: reduce with libm first (exact), then the fast path
        n = kinds.shape[0]
        for k in range(n):
            if kinds[k] == 0:
                for b in range(L):
                    qT[k, b] = np.arctan2(np.sin(qT[k, b]), np.cos(qT[k, b]))
        fk_frames(G, kinds, qT, L, Rk, ok, T, LC)

    @_jit_inline
    def workspace(n, L, LC):  # pragma: no cover - compiled
        """``(qT (n, L), Rk (n + 2, 9, L), ok (n + 2, 3, L), T (9, L))`` for :func:`fk_frames`."""
        literally(LC)
        if LC > 0:
            L = LC
        return np.empty((n, L)), np.empty((n + 2, 9, L)), np.empty((n + 2, 3, L)), np.empty((9, L))

    @_jit_inline
    def load_lanes(G, kinds, q, start, L, qT, Rk, ok, T, LC):  # pragma: no cover - compiled
        """fk_frames of rows start..start+L-1 of q (N, n)."""
        literally(LC)
        if LC > 0:
            L = LC
        if _load_lanes(q, start, L, qT, LC) < 1e5:
            fk_frames(G, kinds, qT, L, Rk, ok, T, LC)
        else:
            _libm_lanes(G, kinds, qT, L, Rk, ok, T, LC)

    @_jit
    def _fk_batch(G, kinds, q, lo, hi, T_out, LC):  # pragma: no cover - compiled
        """T_out[i] (4, 4) = T_base_tcp(q[i]) for i in lo..hi-1."""
        literally(LC)
        STEP = BLOCK if LC == 0 else LC
        n = kinds.shape[0]
        L0 = min(STEP, hi - lo)
        qT, Rk, ok, T = workspace(n, L0, LC)
        R = Rk[n]
        p = ok[n]
        for start in range(lo, hi, STEP):
            L = min(STEP, hi - start)
            if LC > 0:
                L = LC
            load_lanes(G, kinds, q, start, L, qT, Rk, ok, T, LC)
            for b in range(L):
                i = start + b
                for a in range(3):
                    for c in range(3):
                        T_out[i, a, c] = R[3 * a + c, b]
                    T_out[i, a, 3] = p[a, b]
                    T_out[i, 3, a] = 0.0
                T_out[i, 3, 3] = 1.0

    @_jit
    def _fk_jacobian_batch(G, kinds, q, tcp_axes, lo, hi, T_out, J_out, LC):  # pragma: no cover
        """T_out[i] (4, 4) and J_out[i] (6, n) at the TCP, base (or TCP) axes, i in lo..hi-1."""
        literally(LC)
        STEP = BLOCK if LC == 0 else LC
        n = kinds.shape[0]
        L0 = min(STEP, hi - lo)
        qT, Rk, ok, T = workspace(n, L0, LC)
        R = Rk[n]
        p = ok[n]
        J = np.empty((6, n, L0))
        for start in range(lo, hi, STEP):
            L = min(STEP, hi - start)
            if LC > 0:
                L = LC
            load_lanes(G, kinds, q, start, L, qT, Rk, ok, T, LC)
            jac_lanes(kinds, L, Rk, ok, tcp_axes, J, LC)
            for b in range(L):
                i = start + b
                for a in range(3):
                    for c in range(3):
                        T_out[i, a, c] = R[3 * a + c, b]
                    T_out[i, a, 3] = p[a, b]
                    T_out[i, 3, a] = 0.0
                T_out[i, 3, 3] = 1.0
                for a in range(6):
                    for k in range(n):
                        J_out[i, a, k] = J[a, k, b]

    @_jit
    def _compliance_batch(G, kinds, cq, q, tcp_axes, lo, hi, C_out, LC):  # pragma: no cover
        """C_out[i] (6, 6) = J C_q J^T at the TCP, TCP (or base) axes, i in lo..hi-1."""
        literally(LC)
        STEP = BLOCK if LC == 0 else LC
        n = kinds.shape[0]
        L0 = min(STEP, hi - lo)
        qT, Rk, ok, T = workspace(n, L0, LC)
        R = Rk[n]
        p = ok[n]
        J = np.empty((6, n, L0))
        Jc = np.empty((6, n, L0))
        acc = np.empty((21, L0))  # the upper triangle of C, row by row
        for start in range(lo, hi, STEP):
            L = min(STEP, hi - start)
            if LC > 0:
                L = LC
            load_lanes(G, kinds, q, start, L, qT, Rk, ok, T, LC)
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

    @_jit_inline
    def _wrench_in_base(R, L, F, Fi, Fb, tcp_axes, LC):  # pragma: no cover - compiled
        literally(LC)
        if LC > 0:
            L = LC
        # F (M, 6) with M = 1 (shared) or one row per configuration; Fb (6, L) in base axes
        shared = F.shape[0] == 1
        if tcp_axes:
            for b in range(L):
                r = 0 if shared else Fi + b
                for h in range(2):
                    f0 = F[r, 3 * h]
                    f1 = F[r, 3 * h + 1]
                    f2 = F[r, 3 * h + 2]
                    for a in range(3):
                        Fb[3 * h + a, b] = R[3 * a, b] * f0 + R[3 * a + 1, b] * f1 + R[3 * a + 2, b] * f2
        else:
            for b in range(L):
                r = 0 if shared else Fi + b
                for a in range(6):
                    Fb[a, b] = F[r, a]

    @_jit_inline
    def _to_tcp(R, L, dX, dY, tcp_axes, LC):  # pragma: no cover - compiled
        literally(LC)
        if LC > 0:
            L = LC
        if tcp_axes:
            for b in range(L):
                for h in range(2):
                    x0 = dX[3 * h, b]
                    x1 = dX[3 * h + 1, b]
                    x2 = dX[3 * h + 2, b]
                    for a in range(3):
                        dY[3 * h + a, b] = R[a, b] * x0 + R[3 + a, b] * x1 + R[6 + a, b] * x2
        else:
            for a in range(6):
                for b in range(L):
                    dY[a, b] = dX[a, b]

    @_jit
    def _deflection_batch(G, kinds, cq, q, F, tcp_axes, lo, hi, dX_out, LC):  # pragma: no cover
        """dX_out[i] (6,) = J C_q J^T F at the TCP; F (1, 6) shared or (N, 6), same axes."""
        literally(LC)
        STEP = BLOCK if LC == 0 else LC
        n = kinds.shape[0]
        L0 = min(STEP, hi - lo)
        qT, Rk, ok, T = workspace(n, L0, LC)
        R = Rk[n]
        p = ok[n]
        Fb = np.empty((6, L0))
        dX = np.empty((6, L0))
        dY = np.empty((6, L0))
        for start in range(lo, hi, STEP):
            L = min(STEP, hi - start)
            if LC > 0:
                L = LC
            load_lanes(G, kinds, q, start, L, qT, Rk, ok, T, LC)
            _wrench_in_base(R, L, F, start, Fb, tcp_axes, LC)
            wrench_lanes(kinds, cq, L, Rk, ok, Fb, dX, LC)
            _to_tcp(R, L, dX, dY, tcp_axes, LC)
            for b in range(L):
                for a in range(6):
                    dX_out[start + b, a] = dY[a, b]

    @_jit
    def _tolerance_batch(G, kinds, cq, q, F, Ttol, tcp_axes, lo, hi, m_out, LC):  # pragma: no cover
        """m_out[i] = sqrt(dX^T T dX), dX = J C_q J^T F (eq. 3.11); F (1, 6), Ttol (6, 6) in the
        axes chosen by ``tcp_axes`` at the TCP point."""
        literally(LC)
        STEP = BLOCK if LC == 0 else LC
        n = kinds.shape[0]
        L0 = min(STEP, hi - lo)
        qT, Rk, ok, T = workspace(n, L0, LC)
        R = Rk[n]
        p = ok[n]
        Fb = np.empty((6, L0))
        dX = np.empty((6, L0))
        dY = np.empty((6, L0))
        acc = np.empty(L0)
        for start in range(lo, hi, STEP):
            L = min(STEP, hi - start)
            if LC > 0:
                L = LC
            load_lanes(G, kinds, q, start, L, qT, Rk, ok, T, LC)
            _wrench_in_base(R, L, F, start, Fb, tcp_axes, LC)
            wrench_lanes(kinds, cq, L, Rk, ok, Fb, dX, LC)
            _to_tcp(R, L, dX, dY, tcp_axes, LC)
            for b in range(L):
                acc[b] = 0.0
            for a in range(6):
                for c in range(6):
                    t = Ttol[a, c]
                    if t != 0.0:
                        for b in range(L):
                            acc[b] += dY[a, b] * t * dY[c, b]
            for b in range(L):
                m_out[start + b] = np.sqrt(max(acc[b], 0.0))

    @_jit
    def fk_batch(G, kinds, q, lo, hi, T_out):  # pragma: no cover - compiled
        """Blocks of BLOCK configurations (SIMD lanes); see ``_fk_batch``."""
        _fk_batch(G, kinds, q, lo, hi, T_out, 0)

    @_jit
    def fk_batch1(G, kinds, q, lo, hi, T_out):  # pragma: no cover - compiled
        """One configuration at a time (scalar code); see ``_fk_batch``."""
        _fk_batch(G, kinds, q, lo, hi, T_out, 1)

    @_jit
    def fk_jacobian_batch(G, kinds, q, tcp_axes, lo, hi, T_out, J_out):  # pragma: no cover - compiled
        """Blocks of BLOCK configurations (SIMD lanes); see ``_fk_jacobian_batch``."""
        _fk_jacobian_batch(G, kinds, q, tcp_axes, lo, hi, T_out, J_out, 0)

    @_jit
    def fk_jacobian_batch1(G, kinds, q, tcp_axes, lo, hi, T_out, J_out):  # pragma: no cover - compiled
        """One configuration at a time (scalar code); see ``_fk_jacobian_batch``."""
        _fk_jacobian_batch(G, kinds, q, tcp_axes, lo, hi, T_out, J_out, 1)

    @_jit
    def compliance_batch(G, kinds, cq, q, tcp_axes, lo, hi, C_out):  # pragma: no cover - compiled
        """Blocks of BLOCK configurations (SIMD lanes); see ``_compliance_batch``."""
        _compliance_batch(G, kinds, cq, q, tcp_axes, lo, hi, C_out, 0)

    @_jit
    def compliance_batch1(G, kinds, cq, q, tcp_axes, lo, hi, C_out):  # pragma: no cover - compiled
        """One configuration at a time (scalar code); see ``_compliance_batch``."""
        _compliance_batch(G, kinds, cq, q, tcp_axes, lo, hi, C_out, 1)

    @_jit
    def deflection_batch(G, kinds, cq, q, F, tcp_axes, lo, hi, dX_out):  # pragma: no cover - compiled
        """Blocks of BLOCK configurations (SIMD lanes); see ``_deflection_batch``."""
        _deflection_batch(G, kinds, cq, q, F, tcp_axes, lo, hi, dX_out, 0)

    @_jit
    def deflection_batch1(G, kinds, cq, q, F, tcp_axes, lo, hi, dX_out):  # pragma: no cover - compiled
        """One configuration at a time (scalar code); see ``_deflection_batch``."""
        _deflection_batch(G, kinds, cq, q, F, tcp_axes, lo, hi, dX_out, 1)

    @_jit
    def tolerance_batch(G, kinds, cq, q, F, Ttol, tcp_axes, lo, hi, m_out):  # pragma: no cover - compiled
        """Blocks of BLOCK configurations (SIMD lanes); see ``_tolerance_batch``."""
        _tolerance_batch(G, kinds, cq, q, F, Ttol, tcp_axes, lo, hi, m_out, 0)

    @_jit
    def tolerance_batch1(G, kinds, cq, q, F, Ttol, tcp_axes, lo, hi, m_out):  # pragma: no cover - compiled
        """One configuration at a time (scalar code); see ``_tolerance_batch``."""
        _tolerance_batch(G, kinds, cq, q, F, Ttol, tcp_axes, lo, hi, m_out, 1)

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

    # ---------------------------------------------------------------------------- IK (L = 1)
    @_jit_inline
    def _residual(R, p, J, Tt, free_rot, ax_lo, ax_hi, r, Jr, E):  # pragma: no cover - compiled
        """Task residual r (6,) in target axes and its Jacobian Jr (6, n), as
        :func:`stiffopt.optimise.ik.task_residual`; R (9, 1), p (3, 1), J (6, n, 1) base axes."""
        n = J.shape[1]
        for i in range(3):
            s = 0.0
            for j in range(3):
                s += Tt[j, i] * (p[j, 0] - Tt[j, 3])
            r[i] = s
        for i in range(3):
            for k in range(n):
                a = 0.0
                b = 0.0
                for j in range(3):
                    a += Tt[j, i] * J[j, k, 0]
                    b += Tt[j, i] * J[3 + j, k, 0]
                Jr[i, k] = a
                Jr[3 + i, k] = b
        for i in range(3):  # TCP orientation in target axes
            for j in range(3):
                E[i, j] = Tt[0, i] * R[j, 0] + Tt[1, i] * R[3 + j, 0] + Tt[2, i] * R[6 + j, 0]
        if free_rot:
            zx = E[0, 2]
            zy = E[1, 2]
            zz = E[2, 2]
            s = np.sqrt(zx * zx + zy * zy)
            ang = np.arctan2(s, zz)
            sc = ang / s if s > 1e-12 else 1.0
            r[3] = -zy * sc
            r[4] = zx * sc
            r[5] = 0.0
            if s <= 1e-12 and zz < 0:
                r[3] = np.pi
                r[4] = 0.0
            for k in range(n):
                Jr[5, k] = 0.0
        else:
            wx = 0.5 * (E[2, 1] - E[1, 2])
            wy = 0.5 * (E[0, 2] - E[2, 0])
            wz = 0.5 * (E[1, 0] - E[0, 1])
            c = 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)
            s = np.sqrt(wx * wx + wy * wy + wz * wz)
            if c >= -0.99:
                th = np.arctan2(s, c)
                sc = th / s if s > 1e-12 else 1.0
                r[3] = wx * sc
                r[4] = wy * sc
                r[5] = wz * sc
            else:  # near pi: quaternion (Shepperd), as geometry.quat_from_rotation
                tr = E[0, 0] + E[1, 1] + E[2, 2]
                d0, d1, d2 = E[0, 0], E[1, 1], E[2, 2]
                if tr >= d0 and tr >= d1 and tr >= d2:
                    f = 2.0 * np.sqrt(max(1.0 + tr, 1e-300))
                    qw, qx, qy, qz = f / 4, (E[2, 1] - E[1, 2]) / f, (E[0, 2] - E[2, 0]) / f, (E[1, 0] - E[0, 1]) / f
                elif d0 >= d1 and d0 >= d2:
                    f = 2.0 * np.sqrt(max(1.0 + d0 - d1 - d2, 1e-300))
                    qw, qx, qy, qz = (E[2, 1] - E[1, 2]) / f, f / 4, (E[0, 1] + E[1, 0]) / f, (E[0, 2] + E[2, 0]) / f
                elif d1 >= d2:
                    f = 2.0 * np.sqrt(max(1.0 - d0 + d1 - d2, 1e-300))
                    qw, qx, qy, qz = (E[0, 2] - E[2, 0]) / f, (E[0, 1] + E[1, 0]) / f, f / 4, (E[1, 2] + E[2, 1]) / f
                else:
                    f = 2.0 * np.sqrt(max(1.0 - d0 - d1 + d2, 1e-300))
                    qw, qx, qy, qz = (E[1, 0] - E[0, 1]) / f, (E[0, 2] + E[2, 0]) / f, (E[1, 2] + E[2, 1]) / f, f / 4
                if qw < 0:
                    qw, qx, qy, qz = -qw, -qx, -qy, -qz
                sv = np.sqrt(qx * qx + qy * qy + qz * qz)
                ang = 2.0 * np.arctan2(sv, qw)
                sc = ang / sv if sv > 1e-12 else 0.0
                r[3] = qx * sc
                r[4] = qy * sc
                r[5] = qz * sc
        if ax_hi > ax_lo:
            ez = r[2]
            cl = min(max(ez, ax_lo), ax_hi)
            r[2] = ez - cl
            if ez == cl:
                for k in range(n):
                    Jr[2, k] = 0.0
        elif ax_lo != 0.0:
            r[2] -= ax_lo
        e = 0.0
        for i in range(6):
            e += r[i] * r[i]
        return e

    @_jit_inline
    def _dls(Jr, r, lam, active, dq, A, L, y):  # pragma: no cover - compiled
        """dq = -Jr_a^T (Jr_a Jr_a^T + lam I)^-1 r over the active columns (Cholesky)."""
        n = Jr.shape[1]
        for i in range(6):
            for j in range(i + 1):
                s = 0.0
                for k in range(n):
                    if active[k]:
                        s += Jr[i, k] * Jr[j, k]
                A[i, j] = s
            A[i, i] += lam
        for i in range(6):
            for j in range(i + 1):
                s = A[i, j]
                for k in range(j):
                    s -= L[i, k] * L[j, k]
                if i == j:
                    L[i, i] = np.sqrt(max(s, 1e-300))
                else:
                    L[i, j] = s / L[j, j]
        for i in range(6):
            s = r[i]
            for k in range(i):
                s -= L[i, k] * y[k]
            y[i] = s / L[i, i]
        for i in range(5, -1, -1):
            s = y[i]
            for k in range(i + 1, 6):
                s -= L[k, i] * y[k]
            y[i] = s / L[i, i]
        for k in range(n):
            if active[k]:
                s = 0.0
                for i in range(6):
                    s += Jr[i, k] * y[i]
                dq[k] = -s
            else:
                dq[k] = 0.0

    @_jit_inline
    def _eval_one(G, kinds, qv, Tt, free_rot, ax_lo, ax_hi, qT, Rk, ok, T, J, r, Jr, E):  # pragma: no cover
        n = kinds.shape[0]
        for k in range(n):
            qT[k, 0] = qv[k]
        fk_frames(G, kinds, qT, 1, Rk, ok, T, 1)
        jac_lanes(kinds, 1, Rk, ok, False, J, 1)
        return _residual(Rk[n], ok[n], J, Tt, free_rot, ax_lo, ax_hi, r, Jr, E)

    @_jit
    def solve_lm_kernel(G, kinds, Tts, shared, free_rot, ax_lo, ax_hi, q_in, lo, hi, max_iter,
                        tol_pos, tol_rot, max_step, stall, q_out, ok_out, it_out):  # pragma: no cover
        """Levenberg-Marquardt IK of every seed, one after the other (see ik.NumericIK).

        ``stall`` > 0 stops a seed early when its squared residual has not halved over the last
        ``stall`` iterations and is still far from the tolerance (a start that will not
        converge). Returns the largest iteration count; ``it_out`` (B,) per seed."""
        B, n = q_in.shape
        qT, Rk, ok, T = workspace(n, 1, 1)
        J = np.empty((6, n, 1))
        E = np.empty((3, 3))
        A = np.empty((6, 6))
        Lc = np.zeros((6, 6))
        y = np.empty(6)
        r = np.empty(6)
        Jr = np.empty((6, n))
        rn = np.empty(6)
        Jn = np.empty((6, n))
        q = np.empty(n)
        qn = np.empty(n)
        dq = np.empty(n)
        hist = np.empty(max(stall, 1) + 1)
        active = np.empty(n, dtype=np.bool_)
        tol2 = tol_pos * tol_pos + tol_rot * tol_rot
        it_max = 0
        for b in range(B):
            Tt = Tts[0] if shared else Tts[b]
            for k in range(n):
                q[k] = min(max(q_in[b, k], lo[k]), hi[k])
            err = _eval_one(G, kinds, q, Tt, free_rot, ax_lo, ax_hi, qT, Rk, ok, T, J, r, Jr, E)
            mu = 1.0
            done = (np.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2) < tol_pos
                    and np.sqrt(r[3] ** 2 + r[4] ** 2 + r[5] ** 2) < tol_rot)
            it = 0
            while it < max_iter and not done:
                if stall > 0:
                    hist[it % (stall + 1)] = err
                it += 1
                lam = mu * err + 1e-12
                for k in range(n):
                    active[k] = True
                _dls(Jr, r, lam, active, dq, A, Lc, y)
                anyb = False
                for k in range(n):
                    if (q[k] <= lo[k] + 1e-12 and dq[k] < 0) or (q[k] >= hi[k] - 1e-12 and dq[k] > 0):
                        active[k] = False
                        anyb = True
                if anyb:
                    _dls(Jr, r, lam, active, dq, A, Lc, y)
                big = 0.0
                for k in range(n):
                    big = max(big, abs(dq[k]))
                sc = min(1.0, max_step / max(big, 1e-300))
                for k in range(n):
                    qn[k] = min(max(q[k] + dq[k] * sc, lo[k]), hi[k])
                en = _eval_one(G, kinds, qn, Tt, free_rot, ax_lo, ax_hi, qT, Rk, ok, T, J, rn, Jn, E)
                if en < err:
                    for k in range(n):
                        q[k] = qn[k]
                    for i in range(6):
                        r[i] = rn[i]
                        for k in range(n):
                            Jr[i, k] = Jn[i, k]
                    err = en
                    mu = max(mu * 0.5, 1e-4)
                else:
                    mu *= 4.0
                done = (np.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2) < tol_pos
                        and np.sqrt(r[3] ** 2 + r[4] ** 2 + r[5] ** 2) < tol_rot)
                if mu > 1e8:
                    break
                if stall > 0 and it > stall and not done:
                    # no halving of the squared residual in `stall` iterations, far from converged
                    if err > 0.5 * hist[(it - stall) % (stall + 1)] and err > 1e6 * tol2:
                        break
            it_max = max(it_max, it)
            it_out[b] = it
            for k in range(n):
                q_out[b, k] = q[k]
            ok_out[b] = done
        return it_max

    @_jit
    def task_rows_batch(G, kinds, q, Tts, shared, free_rot, ax_lo, ax_hi, r_out, Jr_out):  # pragma: no cover
        """Task residual r (N, 6) and its Jacobian Jr (N, 6, n) in target axes for every q
        (:func:`stiffopt.optimise.ik.task_residual` of the FK and Jacobian), one target or N."""
        N, n = q.shape
        qT, Rk, ok, T = workspace(n, 1, 1)
        J = np.empty((6, n, 1))
        E = np.empty((3, 3))
        r = np.empty(6)
        Jr = np.empty((6, n))
        for i in range(N):
            Tt = Tts[0] if shared else Tts[i]
            _eval_one(G, kinds, q[i], Tt, free_rot, ax_lo, ax_hi, qT, Rk, ok, T, J, r, Jr, E)
            for a in range(6):
                r_out[i, a] = r[a]
                for k in range(n):
                    Jr_out[i, a, k] = Jr[a, k]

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
        if what == 0:
            _compliance_batch(G, kinds, cq, q2, tcp, 0, 1, out.reshape((1, 6, 6)), 1)
        elif what == 1:
            _deflection_batch(G, kinds, cq, q2, F.reshape((1, 6)), tcp, 0, 1, out[:6].reshape((1, 6)), 1)
        else:
            _tolerance_batch(G, kinds, cq, q2, F.reshape((1, 6)), Ttol, tcp, 0, 1, out[:1], 1)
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
        if mode & 1:
            _fk_jacobian_batch(G, kinds, q2, (mode & 8) != 0, 0, 1, T_out.reshape((1, 4, 4)),
                               J_out.reshape((1, 6, n)), 1)
        else:
            _fk_batch(G, kinds, q2, 0, 1, T_out.reshape((1, 4, 4)), 1)
        return 0

    _FAMILY = ("fk_batch", "fk_jacobian_batch", "compliance_batch", "deflection_batch", "tolerance_batch")
    KERNELS = _FAMILY + tuple(k + "1" for k in _FAMILY) + ("tolerance_from_c", "check_q_batch", "solve_lm_kernel",
                                                          "task_rows_batch", "vjm_one", "kin_one")
else:  # pragma: no cover
    KERNELS = ()


# ------------------------------------------------------------------------------------ wrappers
def chain_args(chain) -> tuple[np.ndarray, np.ndarray]:
    """The packed chain ``(G (n + 2, 12), kinds (n,) int64)`` the kernels take, cached on the chain.

    ``G[k] = [R_fixed[k] (row-major), p_fixed[k]]`` for k = 0..n (n: the tip-to-TCP placement),
    ``G[n + 1] = [R_base, p_base]``.
    """
    cached = chain.__dict__.get("_kernel_args")
    if cached is not None:
        return cached
    n = chain.n
    G = np.empty((n + 2, 12))
    G[: n + 1, :9] = np.asarray(chain.R_fixed, float).reshape(n + 1, 9)
    G[: n + 1, 9:] = chain.p_fixed
    G[n + 1, :9] = np.asarray(chain.R_base, float).reshape(9)
    G[n + 1, 9:] = chain.p_base
    out = (G, np.ascontiguousarray(chain.kinds, dtype=np.int64))
    object.__setattr__(chain, "_kernel_args", out)  # frozen dataclass: a private cache slot
    return out


def _vec(a) -> np.ndarray:
    """``a`` as a C-contiguous, writeable float64 array (one kernel specialisation for all inputs)."""
    if type(a) is np.ndarray and a.dtype == np.float64:
        f = a.flags
        if f.c_contiguous and f.writeable:
            return a
    a = np.ascontiguousarray(a, dtype=np.float64)
    return a if a.flags.writeable else a.copy()


def _flat(q: np.ndarray, n: int) -> tuple[np.ndarray, tuple[int, ...]]:
    q = _vec(q)
    return q.reshape(-1, n), q.shape[:-1]


def _threads(N: int, threads: int | None) -> int:
    if threads is None:
        threads = _DEFAULT_THREADS
    if threads <= 0:
        threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(int(threads), N // (4 * BLOCK)))


def _env_threads() -> int:
    v = os.environ.get("STIFFOPT_THREADS", "").strip()
    try:
        return int(v) if v else 1
    except ValueError:
        return 1


_DEFAULT_THREADS = _env_threads()


def parallel_map(kernel, N: int, threads: int | None, inputs: tuple, outputs: tuple) -> None:
    """Run ``kernel(*inputs, lo, hi, *outputs)`` over rows 0..N-1, split into contiguous ranges
    over ``threads`` threads (the kernels release the GIL). ``threads`` None: the default
    (:func:`set_threads`, initially 1 or the ``STIFFOPT_THREADS`` environment variable);
    0: every core. Batches under a few blocks per thread stay on one thread."""
    t = _threads(N, threads)
    if t <= 1:
        kernel(*inputs, 0, N, *outputs)
        return
    from concurrent.futures import ThreadPoolExecutor

    step = -(-N // t)
    step = -(-step // BLOCK) * BLOCK
    with ThreadPoolExecutor(t) as ex:
        futs = [ex.submit(kernel, *inputs, s, min(N, s + step), *outputs) for s in range(0, N, step)]
        for f in futs:
            f.result()


def set_threads(threads: int) -> None:
    """Default number of threads of the batched kernels (0: every core; 1: one, the default)."""
    global _DEFAULT_THREADS
    _DEFAULT_THREADS = int(threads)


SMALL = 4  # batches up to this size run the one-configuration specialisation


def _run(name: str, N: int, threads: int | None, inputs: tuple, outputs: tuple) -> None:
    """Run kernel ``name`` (one-configuration variant ``name1`` for tiny batches) over rows
    0..N-1, on threads for large batches."""
    if N <= SMALL:
        _ONE[name](*inputs, 0, N, *outputs)
    elif N < 8 * BLOCK or (threads is None and _DEFAULT_THREADS == 1) or threads == 1:
        _BLK[name](*inputs, 0, N, *outputs)
    else:
        parallel_map(_BLK[name], N, threads, inputs, outputs)


if HAVE_NUMBA:
    _BLK = {k: globals()[k] for k in _FAMILY}
    _ONE = {k: globals()[k + "1"] for k in _FAMILY}


def fk_only(chain, q: np.ndarray, threads: int | None = None) -> np.ndarray:
    """``T_base_tcp (..., 4, 4)`` for q (..., n)."""
    G, kinds = chain_args(chain)
    qf, batch = _flat(q, chain.n)
    T = np.empty((qf.shape[0], 4, 4))
    _run("fk_batch", qf.shape[0], threads, (G, kinds, qf), (T,))
    return T.reshape(batch + (4, 4))


def fk_jacobian(chain, q: np.ndarray, tcp_axes: bool = False, threads: int | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """``(T_base_tcp (..., 4, 4), J (..., 6, n))``; J at the TCP point, base or TCP axes."""
    G, kinds = chain_args(chain)
    qf, batch = _flat(q, chain.n)
    T = np.empty((qf.shape[0], 4, 4))
    J = np.empty((qf.shape[0], 6, chain.n))
    _run("fk_jacobian_batch", qf.shape[0], threads, (G, kinds, qf, bool(tcp_axes)), (T, J))
    return T.reshape(batch + (4, 4)), J.reshape(batch + (6, chain.n))


def compliance_tcp(chain, c_q: np.ndarray, q: np.ndarray, tcp_axes: bool = True,
                   threads: int | None = None) -> np.ndarray:
    """VJM ``C_x = J C_q J^T`` (..., 6, 6) at the TCP point, TCP (default) or base axes."""
    G, kinds = chain_args(chain)
    if q.ndim == 1 and type(q) is np.ndarray:  # one configuration: the shortest path
        C = np.empty((6, 6))
        compliance_batch1(G, kinds, _vec(c_q), _vec(q).reshape(1, -1), bool(tcp_axes),
                          0, 1, C.reshape(1, 6, 6))
        return C
    qf, batch = _flat(q, chain.n)
    N = qf.shape[0]
    C = np.empty((N, 6, 6))
    _run("compliance_batch", N, threads, (G, kinds, _vec(c_q), qf, bool(tcp_axes)), (C,))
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
    _run("deflection_batch", qf.shape[0], threads, (G, kinds, _vec(c_q), qf, Ff, bool(tcp_axes)), (dX,))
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
         (G, kinds, _vec(c_q), qf, _vec(F).reshape(1, 6), _vec(T_tol), bool(tcp_axes)), (m,))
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


def solve_lm(chain, T_targets: np.ndarray, seeds: np.ndarray, *, free_rotation: bool,
             axial: tuple[float, float], lo: np.ndarray, hi: np.ndarray, max_iter: int,
             tol_pos: float, tol_rot: float, max_step: float, stall: int = 0):
    """Compiled IK; arguments as :meth:`stiffopt.optimise.ik.NumericIK.solve_task`.

    Returns ``(q, converged, iterations)``."""
    G, kinds = chain_args(chain)
    q0 = _vec(seeds)
    T = _vec(T_targets)
    shared = T.ndim == 2
    Tts = T[None] if shared else T
    q = np.empty_like(q0)
    ok = np.zeros(q0.shape[0], dtype=np.bool_)
    its = np.zeros(q0.shape[0], dtype=np.int64)
    it = solve_lm_kernel(G, kinds, Tts, shared, bool(free_rotation), float(axial[0]), float(axial[1]),
                         q0, _vec(lo), _vec(hi), int(max_iter), float(tol_pos), float(tol_rot),
                         float(max_step), int(stall), q, ok, its)
    return q, ok, int(it)


def task_rows(chain, q: np.ndarray, T_targets: np.ndarray, *, free_rotation: bool,
              axial: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Compiled :func:`stiffopt.optimise.ik.task_residual` of the chain's FK and Jacobian at q (N, n)
    for targets (4, 4) or (N, 4, 4): ``(r (N, 6), Jr (N, 6, n))``, target axes."""
    G, kinds = chain_args(chain)
    qf = _vec(q).reshape(-1, chain.n)
    T = _vec(T_targets)
    shared = T.ndim == 2
    N = qf.shape[0]
    r = np.empty((N, 6))
    Jr = np.empty((N, 6, chain.n))
    task_rows_batch(G, kinds, qf, T[None] if shared else T, shared, bool(free_rotation), float(axial[0]),
                    float(axial[1]), r, Jr)
    return r, Jr


def _warm_one(ch, c: np.ndarray, n: int) -> None:
    G, kinds = chain_args(ch)
    P = one_pack(c, -np.ones(n), np.ones(n))
    q = np.zeros(n)
    vjm_one(G, kinds, P, q, np.zeros(6), np.eye(6), MODE_C | MODE_LIMITS, np.empty((6, 6)))
    vjm_one(G, kinds, P, q, np.zeros(6), np.eye(6), MODE_DX | MODE_LIMITS, np.empty(6))
    kin_one(G, kinds, P, q, MODE_LIMITS, np.empty((4, 4)), np.empty((6, n)))
    kin_one(G, kinds, P, q, MODE_LIMITS | 1, np.empty((4, 4)), np.empty((6, n)))


def _warmup_extended() -> None:
    from .stiffness import _extended_kernels  # the link/tool/base compliance kernels (ExtendedVJM)

    _extended_kernels.warmup()


def _warmup_refine() -> None:
    from .optimise import _refine_kernels  # the search's refinement steps

    _refine_kernels.warmup()


def _warmup_gravity() -> None:
    from . import _gravity_kernels  # the gravity torque and sag (stiffopt.gravity)

    _gravity_kernels.warmup()


def warmup(progress=None) -> list[str]:
    """Compile (or load from the disk cache) every kernel with the argument types stiffopt uses.

    Args:
        progress: called with ``(i, total, name)`` before each kernel.

    Returns:
        the names of the kernels that had to be compiled (empty when all were cached).
    """
    if not HAVE_NUMBA:
        return []
    from .kinematics import Chain

    n = 2
    R = np.broadcast_to(np.eye(3), (n + 1, 3, 3)).copy()
    ch = Chain(R, np.zeros((n + 1, 3)), np.zeros(n, dtype=np.int8), np.eye(3), np.zeros(3))
    q = np.zeros((1, n))
    c = np.ones(n)
    before = len(_notice["compiled"])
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

        ("solve_lm_kernel", lambda: solve_lm(ch, np.eye(4), q, free_rotation=False, axial=(0.0, 0.0),
                                             lo=-np.ones(n), hi=np.ones(n), max_iter=1, tol_pos=1.0,
                                             tol_rot=1.0, max_step=0.1)),
        ("task_rows_batch", lambda: task_rows(ch, q, np.eye(4), free_rotation=True, axial=(0.0, 0.0))),
        ("extended stiffness kernels", _warmup_extended),
        ("refinement kernels", _warmup_refine),
        ("gravity kernel", _warmup_gravity),
    ]
    for i, (name, fn) in enumerate(steps):
        if progress is not None:
            progress(i, len(steps), name)
        fn()
    return list(_notice["compiled"][before:])
