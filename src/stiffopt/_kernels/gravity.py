"""Compiled (numba) kernel of the gravity sag: the generalised gravity torque ``g(q)`` of the links
and the payload and the VJM TCP deflection ``dX = J C_q (J^T F - g(q))`` in one pass.

``BLOCK`` configurations at a time in lanes (structure of arrays, lane index last) on the packed
chain and the one FK implementation of :mod:`stiffopt._kernels` (:func:`~stiffopt._kernels.load_lanes`).
The gravity torque is accumulated from the tip to the base: with ``S_k`` the first moment
``sum_{i >= k} m_i c_i`` (centres of mass in the base frame, payload included) and ``M_k`` the mass
carried by joint ``k``, ``g_k = -z_k . ((S_k - M_k o_k) x g_vec)`` for a revolute joint and
``g_k = -M_k z_k . g_vec`` for a prismatic one (Pinocchio's ``computeGeneralizedGravity`` sign);
O(n) per configuration, J never formed. The numpy reference is
:func:`stiffopt.gravity.gravity_torque_numpy`; tests hold both to Pinocchio at 1e-12.
"""

from __future__ import annotations

import numpy as np

from .lanes import BLOCK, HAVE_NUMBA, _flat, _vec, chain_args, warm_chain

__all__ = ["gravity_sag", "gravity_one_call", "warmup"]

if HAVE_NUMBA:
    import numba as _nb

    from .lanes import _WATCHED, load_lanes, workspace
    from .vjm import _check_one

    _jit = _nb.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
    _WATCHED[__name__] = ("gravity_sag_batch", "gravity_one")

    @_jit
    def gravity_sag_batch(G, kinds, cq, M, Mtot, grav, q, F, want_dx, lo, hi, tau_out, dX_out):  # pragma: no cover
        """tau_out[i] (n,) = g(q_i); with ``want_dx`` dX_out[i] (6,) = J C_q (J^T F - g(q_i)) at the
        TCP point, base axes. M (n + 1, 4) [m, m c] per joint body (joint frame) and the payload
        (row n, TCP frame); Mtot (n,) the mass carried by each joint; grav (3,) base axes, m/s^2;
        F (1, 6) shared or (N, 6) on the tool at the TCP, base axes (zeros: gravity alone)."""
        n = kinds.shape[0]
        L0 = min(BLOCK, hi - lo)
        qT, Rk, ok, T = workspace(n, L0, 0)
        S = np.empty((3, L0))
        tau = np.empty((n, L0))
        dX = np.empty((6, L0))
        g0 = grav[0]
        g1 = grav[1]
        g2 = grav[2]
        shared = F.shape[0] == 1
        for start in range(lo, hi, BLOCK):
            L = min(BLOCK, hi - start)
            load_lanes(G, kinds, q, start, L, qT, Rk, ok, T, 0)
            # the payload, fixed to the TCP (entry n)
            mp = M[n, 0]
            for a in range(3):
                for b in range(L):
                    S[a, b] = mp * ok[n, a, b] + (Rk[n, 3 * a, b] * M[n, 1] + Rk[n, 3 * a + 1, b] * M[n, 2]
                                                  + Rk[n, 3 * a + 2, b] * M[n, 3])
            for k in range(n - 1, -1, -1):
                mk = M[k, 0]
                for a in range(3):
                    for b in range(L):
                        S[a, b] += mk * ok[k, a, b] + (Rk[k, 3 * a, b] * M[k, 1] + Rk[k, 3 * a + 1, b] * M[k, 2]
                                                       + Rk[k, 3 * a + 2, b] * M[k, 3])
                mt = Mtot[k]
                if kinds[k] == 0:
                    for b in range(L):
                        r0 = S[0, b] - mt * ok[k, 0, b]
                        r1 = S[1, b] - mt * ok[k, 1, b]
                        r2 = S[2, b] - mt * ok[k, 2, b]
                        tau[k, b] = -(Rk[k, 2, b] * (r1 * g2 - r2 * g1) + Rk[k, 5, b] * (r2 * g0 - r0 * g2)
                                      + Rk[k, 8, b] * (r0 * g1 - r1 * g0))
                else:
                    for b in range(L):
                        tau[k, b] = -mt * (Rk[k, 2, b] * g0 + Rk[k, 5, b] * g1 + Rk[k, 8, b] * g2)
            for b in range(L):
                for k in range(n):
                    tau_out[start + b, k] = tau[k, b]
            if not want_dx:
                continue
            for a in range(6):
                for b in range(L):
                    dX[a, b] = 0.0
            p = ok[n]
            for k in range(n):
                ck = cq[k]
                rev = kinds[k] == 0
                for b in range(L):
                    r = 0 if shared else start + b
                    z0 = Rk[k, 2, b]
                    z1 = Rk[k, 5, b]
                    z2 = Rk[k, 8, b]
                    if rev:
                        dx = p[0, b] - ok[k, 0, b]
                        dy = p[1, b] - ok[k, 1, b]
                        dz = p[2, b] - ok[k, 2, b]
                        u0 = z1 * dz - z2 * dy
                        u1 = z2 * dx - z0 * dz
                        u2 = z0 * dy - z1 * dx
                        w0 = z0
                        w1 = z1
                        w2 = z2
                    else:
                        u0 = z0
                        u1 = z1
                        u2 = z2
                        w0 = 0.0
                        w1 = 0.0
                        w2 = 0.0
                    t = ck * (u0 * F[r, 0] + u1 * F[r, 1] + u2 * F[r, 2] + w0 * F[r, 3] + w1 * F[r, 4]
                              + w2 * F[r, 5] - tau[k, b])
                    dX[0, b] += t * u0
                    dX[1, b] += t * u1
                    dX[2, b] += t * u2
                    dX[3, b] += t * w0
                    dX[4, b] += t * w1
                    dX[5, b] += t * w2
            for b in range(L):
                for a in range(6):
                    dX_out[start + b, a] = dX[a, b]


    @_jit
    def gravity_one(G, kinds, P, M, W, q, mode, tau_out, dX_out):  # pragma: no cover - compiled
        """One configuration in one call (public single calls): check q, then g(q) into tau_out (n,)
        and (mode & 1) the sag dX into dX_out (6,) (TCP point, base axes). P = [c_q, lower, upper,
        tol] (:func:`stiffopt._kernels.one_pack`), W = [Mtot (n), g_vec (3)]; mode & 4: check the
        joint limits. Returns 0, or the code of :func:`stiffopt._kernels.vjm_one` (nothing computed)."""
        n = kinds.shape[0]
        code = _check_one(P, q, n, mode)
        if code != 0:
            return code
        gravity_sag_batch(G, kinds, P[:n], M, W[:n], W[n:], q.reshape((1, n)), _ZF1, (mode & 1) != 0, 0, 1,
                          tau_out.reshape((1, n)), dX_out.reshape((1, 6)))
        return 0


_ZF = np.zeros((1, 6))
_ZF1 = _ZF


def gravity_one_call(robot, q, want_dx: bool, check: bool):
    """``(tau (n,), dX (6,) or None)`` of one plain float64 q (n,) in one compiled call with the
    checks fused (shape, finite, joint limits); None when a check fails (the caller's checked path
    raises the one-line error)."""
    cached = robot.__dict__.get("_gravity_one")
    if cached is None:
        from ..gravity import _pack

        M, Mtot, _, grav = _pack(robot)
        G, kinds = chain_args(robot.chain)
        cached = (G, kinds, robot._one_pack(), M, np.concatenate([Mtot, grav]))
        robot.__dict__["_gravity_one"] = cached
    G, kinds, P, M, W = cached
    tau = np.empty(robot.n)
    dX = np.empty(6)
    if gravity_one(G, kinds, P, M, W, q, (1 if want_dx else 0) | (4 if check else 0), tau, dX) != 0:
        return None
    return tau, (dX if want_dx else None)


def gravity_sag(chain, pack, q, F=None, want_dx: bool = True):
    """``(g(q) (..., n) N m, dX (..., 6) m/rad or None)``: the gravity torque and, with ``want_dx``,
    ``dX = J C_q (J^T F - g(q))`` at the TCP point in base axes. ``pack`` = ``(M, Mtot, c_q, g_vec)``
    of :func:`stiffopt.gravity._pack` (C-contiguous float64); ``F`` (6,) or (..., 6) on the tool at
    the TCP in base axes, N and N m (None: gravity alone). q (..., n) rad."""
    G, kinds = chain_args(chain)
    M, Mtot, cq, grav = pack
    n = chain.n
    if type(q) is np.ndarray and q.ndim == 1 and q.dtype == np.float64 and q.flags.c_contiguous:
        qf, batch = q.reshape(1, n), ()
    else:
        qf, batch = _flat(q, n)
    N = qf.shape[0]
    if F is None:
        Ff = _ZF
    else:
        F = np.asarray(F, dtype=float)
        Ff = _vec(F).reshape(1, 6) if F.ndim == 1 else _vec(np.broadcast_to(F, batch + (6,)).reshape(-1, 6))
    tau = np.empty((N, n))
    dX = np.empty((N, 6)) if want_dx else _ZF
    gravity_sag_batch(G, kinds, cq, M, Mtot, grav, qf, Ff, bool(want_dx), 0, N, tau, dX)
    return tau.reshape(batch + (n,)), (dX.reshape(batch + (6,)) if want_dx else None)


def warmup() -> None:
    """Compile (or load from the disk cache) the gravity kernel with the argument types stiffopt
    uses (for ``stiffopt warmup`` and study workers before they fork)."""
    if not HAVE_NUMBA:
        return
    n = 2
    ch = warm_chain(n)
    pack = (np.zeros((n + 1, 4)), np.zeros(n), np.ones(n), np.array([0.0, 0.0, -9.81]))
    gravity_sag(ch, pack, np.zeros((1, n)), None)
    gravity_sag(ch, pack, np.zeros(n), np.zeros(6))
    gravity_sag(ch, pack, np.zeros((1, n)), None, want_dx=False)
    G, kinds = chain_args(ch)
    P = np.concatenate([np.ones(n), -np.ones(n), np.ones(n), [1e-9]])
    gravity_one(G, kinds, P, pack[0], np.concatenate([pack[1], pack[3]]), np.zeros(n), 5, np.empty(n), np.empty(6))


def warmup_steps() -> list[tuple[str, object]]:
    """``(name, call)`` pairs that compile (or load) this family's kernels (see ``warmup``)."""
    return [("gravity kernel", lambda: warmup())]
