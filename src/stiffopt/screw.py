"""Screw algebra of thesis appendix A: moving wrenches, twists, compliances and tolerances.

Conventions (as the thesis):

* 6-vectors are linear first, angular second: a wrench ``F = [Fx Fy Fz Mx My Mz]`` (N, N m),
  a small displacement (twist) ``dX = [dx dy dz rx ry rz]`` (m, rad).
* ``R_DC`` (3, 3) maps coordinates in frame C to frame D: ``v^D = R_DC v^C``. With poses named
  ``T_<from>_<to>``, ``R_DC = T_C_D[:3, :3].T``.
* ``r_BA`` (3,) is the vector from point A to point B (the thesis' eq. A.9), expressed in frame C
  unless stated otherwise.
* Every function is batched: leading dimensions ``(...)`` broadcast.

The thesis writes ``wH^DC_BA`` for the wrench transform taking a wrench applied at A, expressed in
C, to the equivalent wrench at B, expressed in D; ``xH^DC_BA`` does the same for twists.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError, ShapeError, SingularityError

__all__ = [
    "skew",
    "wrench_offset",
    "twist_offset",
    "frame_change",
    "wrench_transform",
    "wrench_transform_inverse",
    "twist_transform",
    "twist_transform_inverse",
    "twist_transform_from_pose",
    "wrench_transform_from_pose",
    "transform_compliance",
    "transform_compliance_by_pose",
    "transform_tolerance",
    "transform_tolerance_by_pose",
    "combine_parallel",
    "combine_series",
    "selection_matrix",
    "partial_constraint",
]

Array = NDArray[np.float64]


def _vec3(r: ArrayLike, name: str) -> Array:
    r = np.asarray(r, dtype=float)
    if r.shape[-1:] != (3,):
        raise ShapeError(f"{name} must have shape (..., 3), got {r.shape}")
    return r


def _rot(R: ArrayLike, name: str = "R_DC") -> Array:
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3):
        raise ShapeError(f"{name} must have shape (..., 3, 3), got {R.shape}")
    return R


def _mat6(M: ArrayLike, name: str) -> Array:
    M = np.asarray(M, dtype=float)
    if M.shape[-2:] != (6, 6):
        raise ShapeError(f"{name} must have shape (..., 6, 6), got {M.shape}")
    return M


def skew(r: ArrayLike) -> Array:
    """Cross-product matrix ``[r]x`` (eq. A.12), so that ``r x v = [r]x v`` (A.13).

    Args:
        r: shape (..., 3).

    Returns:
        shape (..., 3, 3).
    """
    r = _vec3(r, "r")
    S = np.zeros(r.shape[:-1] + (3, 3))
    S[..., 0, 1] = -r[..., 2]
    S[..., 0, 2] = r[..., 1]
    S[..., 1, 0] = r[..., 2]
    S[..., 1, 2] = -r[..., 0]
    S[..., 2, 0] = -r[..., 1]
    S[..., 2, 1] = r[..., 0]
    return S


def _blocks(a: Array, b: Array, c: Array, d: Array) -> Array:
    shape = np.broadcast_shapes(a.shape, b.shape, c.shape, d.shape)[:-2]
    H = np.empty(shape + (6, 6))
    H[..., :3, :3] = a
    H[..., :3, 3:] = b
    H[..., 3:, :3] = c
    H[..., 3:, 3:] = d
    return H


def wrench_offset(r_BA: ArrayLike) -> Array:
    """``wH_BA`` (eq. A.15): wrench at point A to the equivalent wrench at point B, same axes.

    ``F_B = wH_BA F_A`` (A.16) with ``M_B = M_A - r_BA x F_A`` (A.11).

    Args:
        r_BA: vector from A to B, shape (..., 3), m.

    Returns:
        shape (..., 6, 6).
    """
    S = skew(r_BA)
    eye = np.broadcast_to(np.eye(3), S.shape)
    return _blocks(eye, np.zeros_like(S), -S, eye)


def twist_offset(r_BA: ArrayLike) -> Array:
    """``xH_BA`` (eq. A.26): small displacement of a body at A to its displacement at B, same axes.

    ``dx_B = dx_A - r_BA x dtheta_A`` (A.23), ``dtheta_B = dtheta_A`` (A.24).

    Args:
        r_BA: vector from A to B, shape (..., 3), m.

    Returns:
        shape (..., 6, 6).
    """
    S = skew(r_BA)
    eye = np.broadcast_to(np.eye(3), S.shape)
    return _blocks(eye, -S, np.zeros_like(S), eye)


def frame_change(R_DC: ArrayLike) -> Array:
    """``H^DC`` (eq. A.17): re-express a wrench or twist from frame C in frame D, same point.

    Args:
        R_DC: rotation from C coordinates to D coordinates, shape (..., 3, 3).

    Returns:
        shape (..., 6, 6).
    """
    R = _rot(R_DC)
    return _blocks(R, np.zeros_like(R), np.zeros_like(R), R)


def wrench_transform(R_DC: ArrayLike, r_BA: ArrayLike) -> Array:
    """``wH^DC_BA`` (eq. A.19-A.20): wrench at A in frame C to the equivalent wrench at B in frame D.

    Args:
        R_DC: shape (..., 3, 3).
        r_BA: vector from A to B expressed in C, shape (..., 3), m.

    Returns:
        ``[[R, 0], [-R [r]x, R]]``, shape (..., 6, 6).
    """
    R = _rot(R_DC)
    S = skew(r_BA)
    return _blocks(R, np.zeros(np.broadcast_shapes(R.shape, S.shape)), -R @ S, R)


def wrench_transform_inverse(R_DC: ArrayLike, r_BA: ArrayLike) -> Array:
    """``wH^CD_AB = (wH^DC_BA)^-1`` (eq. A.21-A.22): wrench at B in D back to A in C.

    Args:
        R_DC: shape (..., 3, 3).
        r_BA: vector from A to B expressed in C, shape (..., 3), m.

    Returns:
        ``[[R^T, 0], [[r]x R^T, R^T]]``, shape (..., 6, 6).
    """
    Rt = np.swapaxes(_rot(R_DC), -1, -2)
    S = skew(r_BA)
    return _blocks(Rt, np.zeros(np.broadcast_shapes(Rt.shape, S.shape)), S @ Rt, Rt)


def twist_transform(R_DC: ArrayLike, r_BA: ArrayLike) -> Array:
    """``xH^DC_BA`` (eq. A.27): twist at A in frame C to the twist at B in frame D.

    Args:
        R_DC: shape (..., 3, 3).
        r_BA: vector from A to B expressed in C, shape (..., 3), m.

    Returns:
        ``[[R, -R [r]x], [0, R]]``, shape (..., 6, 6).
    """
    R = _rot(R_DC)
    S = skew(r_BA)
    return _blocks(R, -R @ S, np.zeros(np.broadcast_shapes(R.shape, S.shape)), R)


def twist_transform_inverse(R_DC: ArrayLike, r_BA: ArrayLike) -> Array:
    """``xH^CD_AB = (xH^DC_BA)^-1`` (eq. A.28): twist at B in D back to A in C.

    Args:
        R_DC: shape (..., 3, 3).
        r_BA: vector from A to B expressed in C, shape (..., 3), m.

    Returns:
        ``[[R^T, [r]x R^T], [0, R^T]]``, shape (..., 6, 6).
    """
    Rt = np.swapaxes(_rot(R_DC), -1, -2)
    S = skew(r_BA)
    return _blocks(Rt, S @ Rt, np.zeros(np.broadcast_shapes(Rt.shape, S.shape)), Rt)


def _pose(T: ArrayLike, name: str) -> Array:
    T = np.asarray(T, dtype=float)
    if T.shape[-2:] != (4, 4):
        raise ShapeError(f"{name} must have shape (..., 4, 4), got {T.shape}")
    return T


def twist_transform_from_pose(T_C_D: ArrayLike) -> Array:
    """``xH^DC_BA`` for the frame D whose pose in frame C is ``T_C_D``.

    Point A is the origin of C and point B the origin of D, so ``R_DC = R_C_D^T`` and
    ``r_BA^C = p_C_D``. This equals Pinocchio's action matrix of ``T_C_D^-1`` on motions
    (linear first).

    Args:
        T_C_D: shape (..., 4, 4).

    Returns:
        shape (..., 6, 6).
    """
    T = _pose(T_C_D, "T_C_D")
    return twist_transform(np.swapaxes(T[..., :3, :3], -1, -2), T[..., :3, 3])


def wrench_transform_from_pose(T_C_D: ArrayLike) -> Array:
    """``wH^DC_BA`` for the frame D whose pose in frame C is ``T_C_D`` (see
    :func:`twist_transform_from_pose`). Equals Pinocchio's ``T_C_D.inverse().toActionMatrix``
    dual on forces, linear first.

    Args:
        T_C_D: shape (..., 4, 4).

    Returns:
        shape (..., 6, 6).
    """
    T = _pose(T_C_D, "T_C_D")
    return wrench_transform(np.swapaxes(T[..., :3, :3], -1, -2), T[..., :3, 3])


def transform_compliance(C_A: ArrayLike, R_DC: ArrayLike, r_BA: ArrayLike) -> Array:
    """Compliance at point A in frame C to point B in frame D (eq. A.37-A.38).

    ``C_B^D = xH^DC_BA C_A^C wH^CD_AB = (wH^CD_AB)^T C_A^C wH^CD_AB``.

    Args:
        C_A: compliance at A in C, shape (..., 6, 6), SI units (m/N, rad/(N m), ...).
        R_DC: shape (..., 3, 3).
        r_BA: vector from A to B expressed in C, shape (..., 3), m.

    Returns:
        compliance at B in D, shape (..., 6, 6).
    """
    C = _mat6(C_A, "C_A")
    xH = twist_transform(R_DC, r_BA)
    wH_inv = wrench_transform_inverse(R_DC, r_BA)
    return xH @ C @ wH_inv


def transform_compliance_by_pose(C_A: ArrayLike, T_C_D: ArrayLike) -> Array:
    """:func:`transform_compliance` to the frame D with pose ``T_C_D`` in C (B = origin of D).

    Args:
        C_A: compliance at the origin of C, in C axes, shape (..., 6, 6).
        T_C_D: shape (..., 4, 4).

    Returns:
        compliance at the origin of D, in D axes, shape (..., 6, 6).
    """
    T = _pose(T_C_D, "T_C_D")
    return transform_compliance(C_A, np.swapaxes(T[..., :3, :3], -1, -2), T[..., :3, 3])


def transform_tolerance(T_B: ArrayLike, R_DC: ArrayLike, r_BA: ArrayLike) -> Array:
    """Tolerance given at point B in frame D, re-expressed at point A in frame C (eq. C.22-C.23).

    ``T_A^C = (xH^DC_BA)^T T_B^D xH^DC_BA``, so that ``dX_A^T T_A dX_A = dX_B^T T_B dX_B`` for
    every rigid displacement.

    Args:
        T_B: tolerance matrix at B in D, shape (..., 6, 6).
        R_DC: shape (..., 3, 3).
        r_BA: vector from A to B expressed in C, shape (..., 3), m.

    Returns:
        tolerance at A in C, shape (..., 6, 6).
    """
    T = _mat6(T_B, "T_B")
    xH = twist_transform(R_DC, r_BA)
    return np.swapaxes(xH, -1, -2) @ T @ xH


def transform_tolerance_by_pose(T_tol_D: ArrayLike, T_C_D: ArrayLike) -> Array:
    """Tolerance at the origin of D in D axes, re-expressed at the origin of C in C axes.

    Args:
        T_tol_D: tolerance matrix, shape (..., 6, 6).
        T_C_D: pose of D in C, shape (..., 4, 4).

    Returns:
        shape (..., 6, 6).
    """
    T = _pose(T_C_D, "T_C_D")
    return transform_tolerance(T_tol_D, np.swapaxes(T[..., :3, :3], -1, -2), T[..., :3, 3])


def combine_parallel(C_A: ArrayLike, C_B: ArrayLike) -> Array:
    """Compliance of two independent systems acting in parallel at one point (eq. A.8).

    ``C^-1 = C_A^-1 + C_B^-1``, computed as ``C_A (C_A + C_B)^-1 C_B``, which equals it when both
    are invertible and stays finite when either is singular (rigid in some direction).

    Args:
        C_A, C_B: compliances at the same point in the same axes, shape (..., 6, 6).

    Returns:
        shape (..., 6, 6).

    Raises:
        SingularityError: ``C_A + C_B`` is singular (both free in a common direction).
    """
    A = _mat6(C_A, "C_A")
    B = _mat6(C_B, "C_B")
    S = A + B
    try:
        X = np.linalg.solve(S, B)
    except np.linalg.LinAlgError as exc:
        raise SingularityError(
            "combine_parallel: C_A + C_B is singular (both systems are infinitely stiff or "
            "both unconstrained in a common direction)"
        ) from exc
    out = A @ X
    return 0.5 * (out + np.swapaxes(out, -1, -2))


def combine_series(*compliances: ArrayLike) -> Array:
    """Compliance of systems in series (e.g. robot, then tool), all at one point in one axes.

    The same wrench passes through each and the displacements add: ``C = sum(C_i)``.
    Move each to the common point first with :func:`transform_compliance`.

    Args:
        compliances: each shape (..., 6, 6).

    Returns:
        shape (..., 6, 6).
    """
    if not compliances:
        raise InputError("combine_series needs at least one compliance, got none")
    mats = [_mat6(c, f"compliances[{i}]") for i, c in enumerate(compliances)]
    out = mats[0]
    for m in mats[1:]:
        out = out + m
    return out


def selection_matrix(known: ArrayLike) -> Array:
    """Matrix ``P`` of eq. A.42: rows of the identity for the constrained (known) displacements.

    Args:
        known: either indices into ``[x y z rx ry rz]`` or a boolean mask of shape (6,).

    Returns:
        shape (k, 6).
    """
    try:
        k = np.asarray(known)
    except ValueError:
        raise ShapeError(f"known must be indices 0..5 or a (6,) mask, got a ragged {known!r:.60}") from None
    if k.dtype == bool:
        if k.shape != (6,):
            raise ShapeError(f"known mask must have shape (6,), got {k.shape}")
        idx = np.flatnonzero(k)
    else:
        if k.size and k.dtype.kind not in "iu":
            bad = next((v for v in k.ravel().tolist() if not isinstance(v, int) or isinstance(v, bool)),
                       k.ravel().tolist()[0])
            raise InputError(f"known indices must be integers in 0..5 (or a (6,) bool mask), got "
                             f"{bad!r:.60}")
        idx = k.astype(np.int64).ravel()
        if idx.size and (idx.min() < 0 or idx.max() > 5 or len(set(idx.tolist())) != idx.size):
            raise InputError(f"known indices must be distinct and in 0..5, got {idx.tolist()}")
    return np.eye(6)[idx]


def partial_constraint(C_x: ArrayLike, P: ArrayLike, dX_known: ArrayLike) -> tuple[Array, Array]:
    """Reaction wrench and full displacement under partial constraints (eq. A.39-A.46).

    Components of the displacement selected by ``P`` are imposed (``P dX = dX_known``); the wrench
    components paired with the free displacements are zero (no friction). Then
    ``F = P^T (P C P^T)^-1 dX_known`` (A.45) and ``dX = C F`` (A.46).

    Args:
        C_x: compliance, shape (..., 6, 6).
        P: selection matrix from :func:`selection_matrix`, shape (k, 6).
        dX_known: imposed displacement components, shape (..., k).

    Returns:
        ``(F, dX)``, each shape (..., 6): reaction wrench and full displacement, at the point and
        in the axes of ``C_x``.
    """
    C = _mat6(C_x, "C_x")
    P = np.asarray(P, dtype=float)
    if P.ndim != 2 or P.shape[1] != 6:
        raise ShapeError(f"P must have shape (k, 6), got {P.shape}")
    d = np.asarray(dX_known, dtype=float)
    if d.shape[-1:] != (P.shape[0],):
        raise ShapeError(f"dX_known must have shape (..., {P.shape[0]}), got {d.shape}")
    Ckk = P @ C @ P.T
    try:
        f = np.linalg.solve(Ckk, d[..., None])[..., 0]
    except np.linalg.LinAlgError as exc:
        raise SingularityError(
            "partial_constraint: P C P^T is singular: the robot cannot resist the constrained "
            "directions"
        ) from exc
    F = f @ P
    dX = (C @ F[..., None])[..., 0]
    return F, dX
