"""Batched forward kinematics and Jacobians of a serial chain, in numpy.

The chain is extracted once from a Pinocchio model (:func:`chain_from_pinocchio`); evaluation
is then pure array code over any batch of configurations, equal to Pinocchio's
``computeFrameJacobian(..., LOCAL_WORLD_ALIGNED)`` to round-off (tests check 1e-12).

Each joint is re-expressed so that it moves about (or along) its local z axis: the fixed rotation
``Q`` taking z to the joint axis is folded into the joint's placement and ``Q^T`` into the next
placement. A revolute step then only mixes two columns of the rotation matrix, which keeps the
work per configuration near the arithmetic floor (about 60 flops per joint for FK and 15 for the
Jacobian column).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

REVOLUTE = 0
PRISMATIC = 1


@dataclass(frozen=True)
class Chain:
    """A serial chain as arrays.

    Attributes:
        R_fixed: (n + 1, 3, 3) rotation of each joint frame (z along the joint axis) in its parent
            joint frame at zero motion; the last entry is the tip-to-TCP placement.
        p_fixed: (n + 1, 3) matching translations, m.
        kinds: (n,) REVOLUTE or PRISMATIC.
        R_base: (3, 3), p_base: (3,): pose of the first joint's parent frame in the base frame.
    """

    R_fixed: Array
    p_fixed: Array
    kinds: NDArray[np.int8]
    R_base: Array
    p_base: Array

    @property
    def n(self) -> int:
        return int(self.kinds.shape[0])

    def with_tcp(self, T_tip_tcp: Array) -> "Chain":
        """Same chain with another tip-to-TCP transform appended after the tip frame."""
        R = self.R_fixed.copy()
        p = self.p_fixed.copy()
        p[-1] = p[-1] + R[-1] @ T_tip_tcp[:3, 3]
        R[-1] = R[-1] @ T_tip_tcp[:3, :3]
        return Chain(R, p, self.kinds, self.R_base, self.p_base)


def _rotation_z_to(axis: Array) -> Array:
    """A rotation Q with Q @ e_z = axis (unit)."""
    a = axis / np.linalg.norm(axis)
    z = np.array([0.0, 0.0, 1.0])
    if np.allclose(a, z):
        return np.eye(3)
    if np.allclose(a, -z):
        return np.diag([1.0, -1.0, -1.0])
    v = np.cross(z, a)
    s = np.linalg.norm(v)
    c = float(a @ z)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]]) / s
    ang = np.arctan2(s, c)
    return np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * (K @ K)


def chain_from_pinocchio(model, joint_ids: list[int], axes: list[Array], kinds: list[int],
                         T_lastjoint_tip: Array, T_base_root: Array) -> Chain:
    """Build a :class:`Chain` from a Pinocchio model's joint placements.

    Args:
        model: ``pinocchio.Model`` whose joints ``joint_ids`` form a serial chain (each the parent
            of the next).
        axes: unit motion axis of each joint in its own joint frame, (3,) each.
        kinds: REVOLUTE or PRISMATIC per joint.
        T_lastjoint_tip: (4, 4) placement of the tip (TCP) in the last joint's frame.
        T_base_root: (4, 4) placement of the first joint's parent frame in the base frame.
    """
    n = len(joint_ids)
    R_fixed = np.empty((n + 1, 3, 3))
    p_fixed = np.empty((n + 1, 3))
    Q_prev = np.eye(3)
    for k, jid in enumerate(joint_ids):
        M = model.jointPlacements[jid]
        Q = _rotation_z_to(np.asarray(axes[k], dtype=float))
        R_fixed[k] = Q_prev.T @ M.rotation @ Q
        p_fixed[k] = Q_prev.T @ M.translation
        Q_prev = Q
    R_fixed[n] = Q_prev.T @ T_lastjoint_tip[:3, :3]
    p_fixed[n] = Q_prev.T @ T_lastjoint_tip[:3, 3]
    return Chain(R_fixed, p_fixed, np.asarray(kinds, dtype=np.int8),
                 np.asarray(T_base_root[:3, :3], float), np.asarray(T_base_root[:3, 3], float))


def _step(chain: Chain, R: Array, p: Array, k: int, qk: Array) -> tuple[Array, Array]:
    """Advance the running pose (R, p) through fixed placement k and joint motion qk."""
    p = p + R @ chain.p_fixed[k]
    R = R @ chain.R_fixed[k]  # a new array: its columns 0 and 1 are rotated in place
    if chain.kinds[k] == REVOLUTE:
        c = np.cos(qk)[..., None]
        s = np.sin(qk)[..., None]
        x = R[..., :, 0]
        y = R[..., :, 1]
        x_new = c * x + s * y
        R[..., :, 1] = c * y - s * x
        R[..., :, 0] = x_new
    else:
        p = p + R[..., :, 2] * qk[..., None]
    return R, p


def _cross(a: Array, b: Array) -> Array:
    """``np.cross(a, b)`` over the last axis (length 3), the same products and differences
    (bit-identical) without ``np.cross``'s per-call overhead."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def fk(chain: Chain, q: Array) -> Array:
    """TCP pose ``T_base_tcp`` for configurations ``q`` (..., n) -> (..., 4, 4)."""
    if use_compiled():
        return kernels().fk_only(chain, q)
    return fk_numpy(chain, q)


def fk_numpy(chain: Chain, q: Array) -> Array:
    """Pure-numpy reference of :func:`fk`."""
    batch = q.shape[:-1]
    R = np.broadcast_to(chain.R_base, batch + (3, 3))
    p = np.broadcast_to(chain.p_base, batch + (3,))
    for k in range(chain.n):
        R, p = _step(chain, R, p, k, q[..., k])
    p = p + R @ chain.p_fixed[-1]
    R = R @ chain.R_fixed[-1]
    T = np.zeros(batch + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def joint_frames(chain: Chain, q: Array) -> tuple[Array, Array]:
    """Poses of every joint frame after its motion, and of the TCP.

    Returns:
        ``(R, p)`` with shapes (..., n + 1, 3, 3) and (..., n + 1, 3): entries 0..n-1 are the joint
        frames (z = joint axis), entry n is the TCP, all in the base frame.
    """
    batch = q.shape[:-1]
    n = chain.n
    Rs = np.empty(batch + (n + 1, 3, 3))
    ps = np.empty(batch + (n + 1, 3))
    R = np.broadcast_to(chain.R_base, batch + (3, 3))
    p = np.broadcast_to(chain.p_base, batch + (3,))
    for k in range(n):
        R, p = _step(chain, R, p, k, q[..., k])
        Rs[..., k, :, :] = R
        ps[..., k, :] = p
    ps[..., n, :] = p + R @ chain.p_fixed[-1]
    Rs[..., n, :, :] = R @ chain.R_fixed[-1]
    return Rs, ps


_HAVE_NUMBA: bool | None = None
_FORCED: bool | None = None
_ENV = getattr(os.environ, "_data", None)  # the bytes mapping behind os.environ (posix): cheap lookups
_KEY = os.environ.encodekey("STIFFOPT_NO_NUMBA") if hasattr(os.environ, "encodekey") else "STIFFOPT_NO_NUMBA"


def use_compiled() -> bool:
    """True when the compiled kernels of :mod:`stiffopt._kernels` are used: numba importable, the
    environment variable ``STIFFOPT_NO_NUMBA`` unset (or empty), and not switched off by
    :func:`set_compiled`. Cheap (no import, no environment copy): called on every kinematics call."""
    global _HAVE_NUMBA
    if _FORCED is not None:
        return _FORCED
    if _HAVE_NUMBA is None:
        import importlib.util

        _HAVE_NUMBA = importlib.util.find_spec("numba") is not None
    if not _HAVE_NUMBA:
        return False
    if _ENV is not None:
        return not _ENV.get(_KEY)
    return not os.environ.get("STIFFOPT_NO_NUMBA")


def set_compiled(flag: bool | None) -> None:
    """Force the compiled kernels on (True) or off (False: the numpy reference path, no numba
    import), or back to the default (None: :func:`use_compiled`'s rule). The CLI switches them off
    for small jobs in a fresh process, where loading numba would cost more than the job."""
    global _FORCED
    if flag and _HAVE_NUMBA is False:
        flag = None
    _FORCED = None if flag is None else bool(flag)


_KMOD = None


def kernels():
    """The compiled kernel module :mod:`stiffopt._kernels` (imported on first use: numba)."""
    global _KMOD
    if _KMOD is None:
        from . import _kernels

        _KMOD = _kernels
    return _KMOD


def set_threads(threads: int) -> None:
    """Threads of the batched compiled kernels for large batches (``0``: every core; ``1``: one,
    the default; also the ``STIFFOPT_THREADS`` environment variable). The kernels release the GIL."""
    kernels().set_threads(threads)


def kernels_loaded() -> bool:
    """True when the compiled kernel module is already imported in this process."""
    import sys

    return "stiffopt._kernels" in sys.modules


def fk_and_jacobian(chain: Chain, q: Array, tcp_axes: bool = False) -> tuple[Array, Array]:
    """TCP pose and geometric Jacobian at the TCP, base-frame axes (or TCP axes).

    Dispatches to the compiled kernel when available, else :func:`fk_and_jacobian_numpy`.
    """
    if use_compiled():
        return kernels().fk_jacobian(chain, q, tcp_axes)
    T, J = fk_and_jacobian_numpy(chain, q)
    if tcp_axes:
        Rt = np.swapaxes(T[..., :3, :3], -1, -2)
        J = np.concatenate([Rt @ J[..., :3, :], Rt @ J[..., 3:, :]], axis=-2)
    return T, J


def fk_and_jacobian_numpy(chain: Chain, q: Array) -> tuple[Array, Array]:
    """TCP pose and geometric Jacobian at the TCP with base-frame axes (pure numpy reference).

    Args:
        q: (..., n) joint positions (rad or m).

    Returns:
        ``(T_base_tcp, J)`` with shapes (..., 4, 4) and (..., 6, n); rows ``[v; w]``, i.e. the
        linear velocity of the TCP point and the angular velocity, both in base axes
        (Pinocchio's LOCAL_WORLD_ALIGNED).
    """
    batch = q.shape[:-1]
    n = chain.n
    z = np.empty(batch + (n, 3))
    o = np.empty(batch + (n, 3))
    R = np.broadcast_to(chain.R_base, batch + (3, 3))
    p = np.broadcast_to(chain.p_base, batch + (3,))
    for k in range(n):
        R, p = _step(chain, R, p, k, q[..., k])
        z[..., k, :] = R[..., :, 2]
        o[..., k, :] = p
    p_tcp = p + R @ chain.p_fixed[-1]
    R_tcp = R @ chain.R_fixed[-1]
    J = np.zeros(batch + (6, n))
    rev = chain.kinds == REVOLUTE
    lin = _cross(z, p_tcp[..., None, :] - o)  # (..., n, 3)
    J[..., :3, :] = np.swapaxes(np.where(rev[:, None], lin, z), -1, -2)
    J[..., 3:, :] = np.swapaxes(np.where(rev[:, None], z, 0.0), -1, -2)
    T = np.zeros(batch + (4, 4))
    T[..., :3, :3] = R_tcp
    T[..., :3, 3] = p_tcp
    T[..., 3, 3] = 1.0
    return T, J
