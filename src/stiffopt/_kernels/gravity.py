"""Compiled (numba) kernel of the gravity sag: the generalised gravity torque ``g(q)`` of the links
and the payload and the VJM TCP deflection ``dX = J C_q (J^T F - g(q))`` in one pass.

``BLOCK`` configurations at a time in lanes (structure of arrays, lane index last) on the packed
chain, on the one lane loop, FK and wrench sum of :mod:`stiffopt._kernels.lanes`
(:func:`~stiffopt._kernels.lanes.lane_kernel`, :func:`~stiffopt._kernels.lanes.wrench_lanes`).
The gravity torque is accumulated from the tip to the base: with ``S_k`` the first moment
``sum_{i >= k} m_i c_i`` (centres of mass in the base frame, payload included) and ``M_k`` the mass
carried by joint ``k``, ``g_k = -z_k . ((S_k - M_k o_k) x g_vec)`` for a revolute joint and
``g_k = -M_k z_k . g_vec`` for a prismatic one (Pinocchio's ``computeGeneralizedGravity`` sign);
O(n) per configuration, J never formed. The numpy reference is
:func:`stiffopt.gravity.gravity_torque_numpy`; tests hold both to Pinocchio at 1e-12.
"""

from __future__ import annotations

import numpy as np

from .lanes import HAVE_NUMBA, _flat, _vec, chain_args, warm_chain

__all__ = ["gravity_sag", "gravity_one_call", "warmup"]

if HAVE_NUMBA:
    from .lanes import (
        _WATCHED,
        _inline,
        _jit,
        lane_kernel,
        wrench_in_base,
        wrench_lanes,
    )
    from .vjm import _check_one

    _WATCHED[__name__] = ("gravity_sag_batch", "gravity_one")

    @_inline
    def _sag_scratch(n, L):  # pragma: no cover - compiled
        # the first moment S, the torque, F in base axes, dX
        return np.empty((3, L)), np.empty((n, L)), np.empty((6, L)), np.empty((6, L))

    @_inline
    def _sag_body(kinds, start, L, Rk, ok, W, args, LC):  # pragma: no cover - compiled
        """tau_out[i] (n,) = g(q_i); with ``want_dx`` dX_out[i] (6,) = J C_q (J^T F - g(q_i)) at the
        TCP point, base axes. args = (cq, M, Mtot, grav, F, want_dx, tau_out, dX_out): M (n + 1, 4)
        [m, m c] per joint body (joint frame) and the payload (row n, TCP frame); Mtot (n,) the mass
        carried by each joint; grav (3,) base axes, m/s^2; F (1, 6) shared or (N, 6) on the tool at
        the TCP, base axes (zeros: gravity alone)."""
        cq, M, Mtot, grav, F, want_dx, tau_out, dX_out = args
        S, tau, Fb, dX = W
        n = kinds.shape[0]
        g0 = grav[0]
        g1 = grav[1]
        g2 = grav[2]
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
        if want_dx:
            wrench_in_base(Rk[n], L, F, start, Fb, False)
            wrench_lanes(kinds, cq, L, Rk, ok, Fb, dX, tau)
            for b in range(L):
                for a in range(6):
                    dX_out[start + b, a] = dX[a, b]

    gravity_sag_batch = lane_kernel("gravity_sag_batch", _sag_body, _sag_scratch)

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
        # literal rows 0, 1: the block kernel compiled once more for them, one lane at compile time
        gravity_sag_batch(0, 1, G, kinds, q.reshape((1, n)), (P[:n], M, W[:n], W[n:], _ZF1, (mode & 1) != 0,
                                                              tau_out.reshape((1, n)), dX_out.reshape((1, 6))))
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
    gravity_sag_batch(0, N, G, kinds, qf, (cq, M, Mtot, grav, Ff, bool(want_dx), tau, dX))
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
