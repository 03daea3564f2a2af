"""Compiled Levenberg-Marquardt IK (one configuration per lane, ``L = 1``) and the task residual
rows, on the shared forward kinematics and Jacobian lanes (the formulas of
:mod:`stiffopt.optimise.ik`, its numpy reference)."""

from __future__ import annotations

import numpy as np

from .lanes import HAVE_NUMBA, _vec, chain_args, warm_chain

if HAVE_NUMBA:
    from .lanes import _jit, _jit_inline, fk_frames, jac_lanes, workspace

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
    def eval_workspace(n):  # pragma: no cover - compiled
        """The work space ``W = (qT, Rk, ok, T, J, E)`` of :func:`_eval_one` (one lane)."""
        qT, Rk, ok, T = workspace(n, 1, 1)
        return qT, Rk, ok, T, np.empty((6, n, 1)), np.empty((3, 3))

    @_jit_inline
    def _eval_one(G, kinds, qv, Tt, free_rot, ax_lo, ax_hi, W, r, Jr):  # pragma: no cover
        """The task residual r (6,) and its Jacobian Jr (6, n) at qv (n,) (:func:`_residual` of the
        FK and the base-axes Jacobian); returns |r|^2. W: :func:`eval_workspace`."""
        qT, Rk, ok, T, J, E = W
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
        W = eval_workspace(n)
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
            err = _eval_one(G, kinds, q, Tt, free_rot, ax_lo, ax_hi, W, r, Jr)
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
                en = _eval_one(G, kinds, qn, Tt, free_rot, ax_lo, ax_hi, W, rn, Jn)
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
        W = eval_workspace(n)
        r = np.empty(6)
        Jr = np.empty((6, n))
        for i in range(N):
            Tt = Tts[0] if shared else Tts[i]
            _eval_one(G, kinds, q[i], Tt, free_rot, ax_lo, ax_hi, W, r, Jr)
            for a in range(6):
                r_out[i, a] = r[a]
                for k in range(n):
                    Jr_out[i, a, k] = Jr[a, k]


    KERNELS = ("solve_lm_kernel", "task_rows_batch")
else:  # pragma: no cover
    KERNELS = ()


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




def warmup_steps() -> list[tuple[str, object]]:
    """``(name, call)`` pairs that compile (or load) this family's kernels (see ``warmup``)."""
    if not HAVE_NUMBA:
        return []
    n = 2
    ch = warm_chain(n)
    q = np.zeros((1, n))
    return [
        ("solve_lm_kernel", lambda: solve_lm(ch, np.eye(4), q, free_rotation=False, axial=(0.0, 0.0),
                                             lo=-np.ones(n), hi=np.ones(n), max_iter=1, tol_pos=1.0,
                                             tol_rot=1.0, max_step=0.1)),
        ("task_rows_batch", lambda: task_rows(ch, q, np.eye(4), free_rotation=True, axial=(0.0, 0.0))),
    ]
