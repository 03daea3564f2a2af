"""Compiled (numba) steps of the local refinement of :mod:`stiffopt.optimise.search` (``_refine``).

One refinement iteration of the reference (numpy) loop is, per candidate: the null-space basis
``N`` of the task Jacobian rows (SVD), the finite-difference probes ``q + h N P`` re-projected onto
the manifold by IK, their costs (the metric), the gradient and Hessian from those costs, the
trust-region trial steps re-projected by IK, their costs and singularity margins, and the
acceptance (collision checks). The metric and the collision checks stay in Python (any metric
plugin works); everything between them is compiled here, in two calls per iteration:

* :func:`probes` -- task Jacobian rows, null-space basis and projected probes of every active
  candidate;
* :func:`trials` -- gradient, Hessian, trust-region steps, projected trials and their task
  Jacobian rows (for the singularity margin).

The arithmetic reproduces the numpy reference operation by operation (the same SVD and
eigen-decomposition LAPACK routines, the same summation orders, no fast-math contraction) and
the projections call the same compiled IK loop (:func:`stiffopt._kernels.ik.solve_lm_kernel`), so
both paths give the same iterates bit for bit; ``tests/test_refine_kernels.py`` holds them to it.
Only null-space dimensions 1 and 2 are compiled (the 4-operand contraction of the Newton step is
matched for those); others use the reference.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from .lanes import HAVE_NUMBA, _vec, chain_args, warm_chain

__all__ = ["HAVE_NUMBA", "probes", "trials", "sigma_rows", "margin_met", "warmup", "SUPPORTED_D"]

SUPPORTED_D = (1, 2)

if HAVE_NUMBA:
    import numba as _nb

    from .ik import _eval_one, eval_workspace, solve_lm_kernel
    from .lanes import _WATCHED

    # no fastmath: every operation rounds as numpy's does
    _jit = _nb.njit(cache=True, nogil=True, error_model="numpy")
    _WATCHED[__name__] = ("probe_kernel", "trial_kernel", "sigma_kernel", "trans_isometry_kernel")

    @_jit
    def _npmax(a, b):  # pragma: no cover - compiled
        """np.maximum: NaN if either is NaN."""
        if np.isnan(a) or np.isnan(b):
            return np.nan
        return a if a >= b else b

    @_jit
    def _npmin(a, b):  # pragma: no cover - compiled
        """np.minimum: NaN if either is NaN."""
        if np.isnan(a) or np.isnan(b):
            return np.nan
        return a if a <= b else b

    @_jit
    def _sigma_min_gram(Jk, A):  # pragma: no cover - compiled
        """Smallest singular value of Jk (k, n), k <= n, from the cyclic Jacobi eigenvalues of the
        Gram matrix ``Jk Jk^T`` (A (k, k) work space); accurate to ~1e-15 |Jk|^2 / sigma_min."""
        k, n = Jk.shape
        for i in range(k):
            for j in range(i + 1):
                t = 0.0
                for m in range(n):
                    t += Jk[i, m] * Jk[j, m]
                A[i, j] = t
                A[j, i] = t
        for _sweep in range(30):
            off = 0.0
            dia = 0.0
            for i in range(k):
                dia += A[i, i] * A[i, i]
                for j in range(i + 1, k):
                    off += A[i, j] * A[i, j]
            if off <= 1e-34 * dia:
                break
            for p_ in range(k - 1):
                for q_ in range(p_ + 1, k):
                    apq = A[p_, q_]
                    if apq == 0.0:
                        continue
                    theta = (A[q_, q_] - A[p_, p_]) / (2.0 * apq)
                    t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
                    c = 1.0 / np.sqrt(t * t + 1.0)
                    sn = t * c
                    for r in range(k):
                        arp = A[r, p_]
                        arq = A[r, q_]
                        A[r, p_] = c * arp - sn * arq
                        A[r, q_] = sn * arp + c * arq
                    for r in range(k):
                        apr = A[p_, r]
                        aqr = A[q_, r]
                        A[p_, r] = c * apr - sn * aqr
                        A[q_, r] = sn * apr + c * aqr
        lam = A[0, 0]
        for i in range(1, k):
            lam = min(lam, A[i, i])
        return np.sqrt(max(lam, 0.0))

    @_jit
    def _decide(Jk, sig, margin):  # pragma: no cover - compiled
        """1: sig >= margin, 0: below, 2: within the error of :func:`_sigma_min_gram` of the margin
        (1e-10 + 1e-13 |Jk|_F^2 / sig): undecided, LAPACK decides."""
        tr = 0.0
        for i in range(Jk.shape[0]):
            for j in range(Jk.shape[1]):
                tr += Jk[i, j] * Jk[i, j]
        band = 1e-10 + 1e-13 * tr / max(sig, 1e-300)
        if abs(sig - margin) <= band:
            return 2
        return 1 if sig >= margin else 0

    @_jit
    def _rows_at(G, kinds, qv, Tt, free_rot, ax_lo, ax_hi, rows, W, r, Jr, out):  # pragma: no cover
        """out (k, n) = the task Jacobian rows ``rows`` at qv (as ``_Problem.jacobian_rows``);
        W, r, Jr: the work space of :func:`stiffopt._kernels.ik._eval_one`."""
        _eval_one(G, kinds, qv, Tt, free_rot, ax_lo, ax_hi, W, r, Jr)
        n = kinds.shape[0]
        for a in range(rows.shape[0]):
            for j in range(n):
                out[a, j] = Jr[rows[a], j]

    @_jit
    def probe_kernel(G, kinds, Ta, free_rot, ax_lo, ax_hi, rows, q, P, h, lo, hi, max_iter,
                     tol_pos, tol_rot, max_step, N_out, Qp_out, okp_out):  # pragma: no cover
        """For every candidate q[a] (Ka, n) with constraint frame Ta[a]: N_out[a] (n, d) = the
        null space of the task Jacobian rows (last rows of V^T of the full SVD), and the probes
        ``q + h N P[j]`` (rows a * p + j of Qp_out) projected by IK (``max_iter`` iterations,
        bounds lo/hi); okp_out their convergence."""
        Ka, n = q.shape
        p, d = P.shape
        k = rows.shape[0]
        W = eval_workspace(n)
        r = np.empty(6)
        Jr = np.empty((6, n))
        Jk = np.empty((k, n))
        Q = np.empty((p, n))
        its = np.empty(p, dtype=np.int64)
        for a in range(Ka):
            Tt = Ta[a]
            _rows_at(G, kinds, q[a], Tt, free_rot, ax_lo, ax_hi, rows, W, r, Jr, Jk)
            _, _, Vt = np.linalg.svd(Jk)
            for i in range(n):
                for e in range(d):
                    N_out[a, i, e] = Vt[k + e, i]
            for j in range(p):
                for i in range(n):
                    s = 0.0
                    for e in range(d):
                        s += N_out[a, i, e] * P[j, e]
                    Q[j, i] = q[a, i] + h * s
            solve_lm_kernel(G, kinds, Ta[a:a + 1], True, free_rot, ax_lo, ax_hi, Q, lo, hi, max_iter,
                            tol_pos, tol_rot, max_step, 0, Qp_out[a * p:(a + 1) * p],
                            okp_out[a * p:(a + 1) * p], its)

    @_jit
    def trial_kernel(G, kinds, Ta, free_rot, ax_lo, ax_hi, rows, q, c0, cp, alpha, N, h2, h_sq,
                     lo, hi, max_iter, tol_pos, tol_rot, max_step, margin, Qt_out, okt_out, Jt_out,
                     pd_out, lN_out, dec_out):  # pragma: no cover
        """Gradient and Hessian from the probe costs cp (Ka, p) (laid out as ``_probe_set``), the
        three trust-region trials (Newton or steepest descent step capped at alpha, steepest
        descent at alpha and alpha / 4) of every candidate, projected by IK into the bounds
        (rows a * 3 + t of Qt_out), and the task Jacobian rows at them (Jt_out); pd_out / lN_out:
        Newton step taken / its length; dec_out the trials' singularity-margin test (:func:`_decide`;
        the caller takes LAPACK's value where it is undecided). ``h2`` = 2 h, ``h_sq`` = h ** 2
        (as Python computes them)."""
        Ka, n = q.shape
        d = N.shape[2]
        k = rows.shape[0]
        nt = 3
        W = eval_workspace(n)
        r = np.empty(6)
        Jr = np.empty((6, n))
        g = np.empty(d)
        H = np.empty((d, d))
        ghat = np.empty(d)
        tr = np.empty((nt, d))
        winv = np.empty(d)
        dN = np.empty(d)
        Qt = np.empty((nt, n))
        its = np.empty(nt, dtype=np.int64)
        Ag = np.empty((k, k))
        for a in range(Ka):
            c = c0[a]
            badfd = False
            for j in range(cp.shape[1]):
                if not np.isfinite(cp[a, j]):
                    badfd = True
            # _fd_grad_hess
            for i in range(d):
                cpl = cp[a, 2 * i]
                cmi = cp[a, 2 * i + 1]
                g[i] = (cpl - cmi) / h2
                H[i, i] = (cpl - 2 * c + cmi) / h_sq
            m = 2 * d
            for i in range(d):
                for j in range(i + 1, d):
                    v = (cp[a, m] - cp[a, 2 * i] - cp[a, 2 * j] + c) / h_sq
                    H[i, j] = v
                    H[j, i] = v
                    m += 1
            s = 0.0
            for i in range(d):
                s += g[i] * g[i]
            gn = np.sqrt(s)
            for i in range(d):
                for j in range(d):
                    if not np.isfinite(H[i, j]):
                        H[i, j] = 0.0
            w, V = np.linalg.eigh(H)
            pd = (w[0] > 1e-12 * _npmax(abs(w[d - 1]), 1e-300)) and not badfd
            for j in range(d):
                winv[j] = 1.0 / w[j] if pd else 0.0
            # dN_i = -sum_l sum_j V_ij winv_j V_lj g_l (numpy's einsum order for d <= 2)
            for i in range(d):
                acc = 0.0
                for ll in range(d):
                    t = 0.0
                    for j in range(d):
                        t += V[i, j] * winv[j] * V[ll, j] * g[ll]
                    acc += t
                dN[i] = -acc
            s = 0.0
            for i in range(d):
                s += dN[i] * dN[i]
            lN = np.sqrt(s)
            aA = alpha[a]
            gm = _npmax(gn, 1e-300)
            for i in range(d):
                v = -g[i] / gm
                ghat[i] = v if np.isfinite(v) else 0.0
            sc = _npmin(1.0, aA / _npmax(lN, 1e-300))
            for i in range(d):
                tr[0, i] = dN[i] * sc if pd else aA * ghat[i]
                tr[1, i] = aA * ghat[i]
                tr[2, i] = 0.25 * aA * ghat[i]
            pd_out[a] = pd
            lN_out[a] = lN
            for t in range(nt):
                for i in range(n):
                    s = 0.0
                    for e in range(d):
                        s += N[a, i, e] * tr[t, e]
                    Qt[t, i] = q[a, i] + s
            sl = slice(a * nt, (a + 1) * nt)
            solve_lm_kernel(G, kinds, Ta[a:a + 1], True, free_rot, ax_lo, ax_hi, Qt, lo, hi, max_iter,
                            tol_pos, tol_rot, max_step, 0, Qt_out[sl], okt_out[sl], its)
            for t in range(nt):
                _rows_at(G, kinds, Qt_out[a * nt + t], Ta[a], free_rot, ax_lo, ax_hi, rows, W, r, Jr,
                         Jt_out[a * nt + t])
                dec_out[a * nt + t] = _decide(Jt_out[a * nt + t], _sigma_min_gram(Jt_out[a * nt + t], Ag),
                                              margin)


if HAVE_NUMBA:
    @_jit
    def sigma_kernel(G, kinds, q, Tts, shared, free_rot, ax_lo, ax_hi, rows, margin, J_out, dec_out):  # pragma: no cover
        """J_out[i] (k, n) = the task Jacobian rows at q[i] (target Tts[0] if shared, else Tts[i]) and
        dec_out[i] the singularity-margin test of their smallest singular value (:func:`_decide`)."""
        N, n = q.shape
        k = rows.shape[0]
        W = eval_workspace(n)
        r = np.empty(6)
        Jr = np.empty((6, n))
        Ag = np.empty((k, k))
        for i in range(N):
            Tt = Tts[0] if shared else Tts[i]
            _rows_at(G, kinds, q[i], Tt, free_rot, ax_lo, ax_hi, rows, W, r, Jr, J_out[i])
            dec_out[i] = _decide(J_out[i], _sigma_min_gram(J_out[i], Ag), margin)


if HAVE_NUMBA:
    @_jit
    def trans_isometry_kernel(C, rcond, out):  # pragma: no cover - compiled
        """out[b] = :func:`stiffopt.metrics.spectral.translational_isometry` of C[b] (6, 6), the same
        operations (eigen-decomposition, inverse from it, eigenvalues of its translational block)
        through the same LAPACK / BLAS routines."""
        winv = np.empty((1, 6))
        for b in range(C.shape[0]):
            M = 0.5 * (C[b] + C[b].T)
            w, V = np.linalg.eigh(M)
            sing = w[0] <= rcond * max(w[5], 1e-300)
            for j in range(6):
                winv[0, j] = 1.0 / (1.0 if sing else max(w[j], 1e-300))
            if sing:
                out[b] = np.inf
                continue
            K = np.dot(V * winv, V.T)
            w2 = np.linalg.eigvalsh(np.ascontiguousarray(K[:3, :3]))
            out[b] = w2[2] / max(w2[0], 1e-300)


def translational_isometry(C, rcond: float):
    """:func:`stiffopt.metrics.spectral.translational_isometry` of finite C (..., 6, 6), compiled."""
    Cf = _vec(C).reshape(-1, 6, 6)
    out = np.empty(Cf.shape[0])
    trans_isometry_kernel(Cf, float(rcond), out)
    return out.reshape(np.shape(C)[:-2])


def margin_met(dec, J, margin: float):
    """``sigma_min(J) >= margin`` from the kernels' decisions ``dec`` (N,) (1 met, 0 not, 2 too
    close to decide: numpy's SVD, the reference, decides those) for J (N, k, n)."""
    ok = dec == 1
    und = dec == 2
    if und.any():
        ok[und] = np.linalg.svd(J[und], compute_uv=False)[:, -1] >= margin
    return ok


def sigma_rows(chain, q, T_targets, free_rotation: bool, axial: tuple[float, float], rows, margin: float):
    """``(J (N, k, n), dec (N,))``: task Jacobian rows and the singularity-margin decisions."""
    G, kinds = chain_args(chain)
    qf = _vec(q)
    T = _vec(T_targets)
    shared = T.ndim == 2
    N, n = qf.shape
    J = np.empty((N, rows.shape[0], n))
    dec = np.empty(N, dtype=np.int8)
    sigma_kernel(G, kinds, qf, T[None] if shared else T, shared, bool(free_rotation), float(axial[0]),
                 float(axial[1]), rows, float(margin), J, dec)
    return J, dec


def probes(chain, Ta, free_rotation: bool, axial: tuple[float, float], rows, q, P, h: float, proj):
    """``(N (Ka, n, d), Qp (Ka * p, n), okp (Ka * p,))``; ``proj`` the projection IK (its tolerances
    and step; 6 iterations, no bounds, as the reference's probes)."""
    G, kinds = chain_args(chain)
    Ka, n = q.shape
    p, d = P.shape
    N = np.empty((Ka, n, d))
    Qp = np.empty((Ka * p, n))
    okp = np.zeros(Ka * p, dtype=np.bool_)
    inf = np.full(n, np.inf)
    probe_kernel(G, kinds, _vec(Ta), bool(free_rotation), float(axial[0]), float(axial[1]), rows, _vec(q),
                 P, float(h), -inf, inf, 6, float(proj.tol_pos), float(proj.tol_rot), float(proj.max_step),
                 N, Qp, okp)
    return N, Qp, okp


def trials(chain, Ta, free_rotation: bool, axial: tuple[float, float], rows, q, c0, cp, alpha, N,
           h: float, bounds, proj, margin: float):
    """``(Qt (Ka * 3, n), okt (Ka * 3,), Jt (Ka * 3, k, n), pd (Ka,), lN (Ka,), dec (Ka * 3,))``: the
    projected trust-region trials (10 iterations, within ``bounds``) and what the acceptance needs
    (dec: singularity-margin decisions, see :func:`margin_met`)."""
    G, kinds = chain_args(chain)
    Ka, n = q.shape
    nt = 3
    Qt = np.empty((Ka * nt, n))
    okt = np.zeros(Ka * nt, dtype=np.bool_)
    Jt = np.empty((Ka * nt, rows.shape[0], n))
    pd = np.zeros(Ka, dtype=np.bool_)
    lN = np.empty(Ka)
    dec = np.empty(Ka * nt, dtype=np.int8)
    lo, hi = (_vec(b) for b in bounds)
    trial_kernel(G, kinds, _vec(Ta), bool(free_rotation), float(axial[0]), float(axial[1]), rows, _vec(q),
                 _vec(c0), _vec(cp), _vec(alpha), N, float(2 * h), float(h ** 2), lo, hi, 10,
                 float(proj.tol_pos), float(proj.tol_rot), float(proj.max_step), float(margin), Qt, okt, Jt, pd,
                 lN, dec)
    return Qt, okt, Jt, pd, lN, dec


def warmup() -> None:
    """Compile (or load) both kernels with the argument types the search uses."""
    if not HAVE_NUMBA:
        return
    n = 3
    ch = warm_chain(n)
    proj = SimpleNamespace(tol_pos=1e-9, tol_rot=1e-8, max_step=0.2)
    rows = np.array([0, 1], dtype=np.int64)
    q = np.zeros((1, n))
    Ta = np.eye(4)[None]
    P = np.array([[1.0], [-1.0]])
    N, Qp, _ = probes(ch, Ta, True, (0.0, 0.0), rows, q, P, 1e-3, proj)
    trials(ch, Ta, True, (0.0, 0.0), rows, q, np.zeros(1), np.zeros((1, 2)), np.ones(1), N, 1e-3,
           (-np.ones(n), np.ones(n)), proj, 0.01)
    sigma_rows(ch, q, np.eye(4), True, (0.0, 0.0), rows, 0.01)
    translational_isometry(np.eye(6)[None], 1e-12)


def warmup_steps() -> list[tuple[str, object]]:
    """``(name, call)`` pairs that compile (or load) this family's kernels (see ``warmup``)."""
    return [("refinement kernels", lambda: warmup())]
