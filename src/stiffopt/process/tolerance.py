"""Tolerances: symmetric positive semi-definite 6x6 matrices ``T`` with ``m^2 = dX^T T dX``.

Thesis section 3.2 and appendix C. A deflection ``dX = [dx dy dz rx ry rz]`` (m, rad) of the tool
is within tolerance when ``m = sqrt(dX^T T dX) <= 1`` (eq. 3.11, C.1).

Point and axes: every builder returns a tolerance expressed at the tool tip (the TCP) in tool (TCP)
axes, which is where :meth:`stiffopt.Robot.compliance` with ``axes="tcp"`` gives ``C_x``. A
tolerance defined at another point or in other axes is moved with :meth:`Tolerance.transformed`
(or :meth:`Tolerance.at`), which applies eq. C.22 through
:func:`stiffopt.screw.transform_tolerance_by_pose`.

Units of ``T``: 1/m^2 for translation-translation entries, 1/(m rad) for the coupling entries and
1/rad^2 for rotation-rotation entries.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, ShapeError
from ..geometry import check_pose
from ..screw import frame_change, transform_tolerance_by_pose

__all__ = [
    "Tolerance",
    "check_tolerance_matrix",
    "cylinder",
    "sphere",
    "lateral",
    "angular",
    "ellipsoid",
    "from_matrix",
    "drilling_2d",
]

Array = NDArray[np.float64]

_SYM_RTOL = 1e-9
_PSD_RTOL = 1e-9


def check_tolerance_matrix(M: ArrayLike, name: str = "tolerance matrix") -> Array:
    """Validate and return a tolerance matrix: shape (..., 6, 6), finite, symmetric, PSD.

    Symmetry is judged to a relative tolerance of 1e-9 of the largest entry, positive
    semi-definiteness by ``min eig >= -1e-9 max |eig|``. The returned matrix is symmetrised exactly
    (a new array the caller may modify).

    Raises:
        ShapeError: not (..., 6, 6).
        InputError: NaN/inf, not symmetric, or indefinite.
    """
    if type(M) is np.ndarray and M.shape == (6, 6) and M.dtype == np.float64:
        return _cached(M, name)[0].copy()
    return _check_tolerance_matrix(M, name)


# validated (6, 6) tolerance matrices by content: (read-only, writeable) copies of the symmetrised matrix
_CHECKED: dict[bytes, tuple[Array, Array]] = {}


def _cached(M: Array, name: str) -> tuple[Array, Array]:
    key = M.tobytes()  # the same matrix is checked on every metric call: validate it once
    hit = _CHECKED.get(key)
    if hit is None:
        ro = _check_tolerance_matrix(M, name)
        ro.setflags(write=False)
        hit = (ro, ro.copy())
        if len(_CHECKED) >= 256:
            _CHECKED.clear()
        _CHECKED[key] = hit
    return hit


def checked_tolerance_matrix_cached(M: Any, name: str = "tolerance matrix", *, kernel: bool = False) -> Array:
    """:func:`check_tolerance_matrix` without the copy, for internal fast paths: the validated
    matrix shared from the cache, read-only (``kernel=True``: a writeable twin for compiled
    kernels, which never write it; numba specialises on the write flag)."""
    if hasattr(M, "matrix") and not isinstance(M, np.ndarray):  # a Tolerance
        M = M.matrix
    if type(M) is np.ndarray and M.shape == (6, 6) and M.dtype == np.float64:
        return _cached(M, name)[1 if kernel else 0]
    return check_tolerance_matrix(M, name)


def _check_tolerance_matrix(M: ArrayLike, name: str) -> Array:
    try:
        M = np.array(M, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a 6x6 array of numbers, got {M!r}") from None
    if M.ndim < 2 or M.shape[-2:] != (6, 6):
        raise ShapeError(f"{name} must have shape (6, 6) (rows/cols x y z rx ry rz), got {M.shape}")
    if not np.all(np.isfinite(M)):
        raise InputError(f"{name} contains NaN or inf; every entry must be finite")
    scale = max(float(np.max(np.abs(M))), 1e-300)
    asym = float(np.max(np.abs(M - np.swapaxes(M, -1, -2))))
    if asym > _SYM_RTOL * scale:
        i, j = np.unravel_index(np.argmax(np.abs(M - np.swapaxes(M, -1, -2))), M.shape)[-2:]
        raise InputError(
            f"{name} must be symmetric: entry [{i},{j}] = {M[..., i, j].ravel()[0]:.6g} differs from "
            f"[{j},{i}] = {M[..., j, i].ravel()[0]:.6g}"
        )
    M = 0.5 * M + 0.5 * np.swapaxes(M, -1, -2)  # (halves first: no overflow near the float limit)
    w = np.linalg.eigvalsh(M / scale) * scale  # eigenvalues of the scaled matrix: no overflow
    wmin = float(np.min(w))
    if wmin < -_PSD_RTOL * max(float(np.max(np.abs(w))), 1e-300):
        raise InputError(
            f"{name} must be positive semi-definite, but has eigenvalue {wmin:.6g} < 0 "
            "(an indefinite tolerance would reward some deflections)"
        )
    return M


def _positive(value: Any, name: str, *, allow_zero: bool = False, allow_inf: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    if np.isnan(v) or (np.isinf(v) and not allow_inf):
        raise InputError(f"{name} must be finite, got {value!r}")
    if v < 0 or (v == 0 and not allow_zero):
        valid = ">= 0" if allow_zero else "> 0"
        raise InputError(f"{name} must be {valid}, got {value!r}")
    if np.isfinite(v) and (v > _SIZE_RANGE[1] or (not allow_zero and v < _SIZE_RANGE[0])):
        # 1/eps^2 would underflow or overflow (ZeroDivisionError, inf) outside this range
        raise InputError(f"{name} = {v:g} is outside the range [{_SIZE_RANGE[0]:g}, {_SIZE_RANGE[1]:g}] "
                         f"(m or rad) of a tolerance size")
    return v


_SIZE_RANGE = (1e-12, 1e6)


@dataclass(frozen=True, eq=False)
class Tolerance:
    """A tolerance requirement ``m^2 = dX^T T dX <= 1`` (eq. 3.11, C.1).

    Attributes:
        matrix: ``T``, shape (6, 6), symmetric PSD, rows/cols ``[x y z rx ry rz]``.
        frame: name of the point and axes ``matrix`` is expressed at (``"tcp"``: the TCP point in
            TCP axes, the default and what the metrics expect).
        description: human-readable origin (e.g. ``"cylinder(radius=0.0005, length=0.005)"``).
    """

    matrix: Array
    frame: str = "tcp"
    description: str = "matrix"

    def __post_init__(self) -> None:
        M = check_tolerance_matrix(self.matrix, "tolerance matrix")
        if M.shape != (6, 6):
            raise ShapeError(f"tolerance matrix must have shape (6, 6), got {M.shape}")
        M.setflags(write=False)
        object.__setattr__(self, "matrix", M)

    # algebra ---------------------------------------------------------------------------------
    def __add__(self, other: "Tolerance") -> "Tolerance":
        """Combined tolerance ``T_1 + T_2`` (eq. C.3): more restrictive than either (C.10)."""
        if not isinstance(other, Tolerance):
            return NotImplemented
        if other.frame != self.frame:
            raise InputError(
                f"cannot add tolerances expressed at different frames ({self.frame!r} and "
                f"{other.frame!r}); move one with .transformed() first"
            )
        return Tolerance(self.matrix + other.matrix, self.frame,
                         f"{self.description} + {other.description}")

    def __radd__(self, other: Any) -> "Tolerance":
        if other == 0:  # so that sum([...]) works
            return self
        return NotImplemented

    def scaled(self, factor: float) -> "Tolerance":
        """``factor * T`` (factor >= 0): e.g. 4 halves every bound (m scales with sqrt(factor))."""
        f = _positive(factor, "factor", allow_zero=True)
        return Tolerance(self.matrix * f, self.frame, f"{f:g} * ({self.description})")

    # moving ----------------------------------------------------------------------------------
    def transformed(self, T_C_D: ArrayLike, frame: str = "tcp") -> "Tolerance":
        """This tolerance, given at the origin of frame D in D axes, re-expressed at the origin of
        frame C in C axes (eq. C.22: ``T_A^C = (xH^DC_BA)^T T_B^D xH^DC_BA``).

        Args:
            T_C_D: pose of this tolerance's frame D in the new frame C, shape (4, 4), m.
            frame: name of the new frame C (default ``"tcp"``).

        Returns:
            a new :class:`Tolerance` with the same ``m`` for every rigid displacement.
        """
        T = check_pose(T_C_D, "T_C_D")  # a rigid transform: scaling would change the tolerance
        M = transform_tolerance_by_pose(self.matrix, T)
        return Tolerance(M, frame, f"({self.description}) moved by a pose")

    def at(self, T_tcp_frame: ArrayLike) -> "Tolerance":
        """Place this tolerance at the frame whose pose in the TCP frame is ``T_tcp_frame``, and
        return the equivalent tolerance at the TCP in TCP axes (same as
        ``transformed(T_tcp_frame, frame="tcp")``).

        Example: a drill whose tip is 0.1 m beyond the TCP along tool z:
        ``cylinder(0.5e-3, 5e-3).at(translation([0, 0, 0.1]))``.
        """
        return self.transformed(T_tcp_frame, frame="tcp")

    # evaluation ------------------------------------------------------------------------------
    def m_squared(self, dX: ArrayLike) -> Array:
        """``m^2 = dX^T T dX`` for displacements ``dX`` (..., 6) at this tolerance's frame."""
        d = np.asarray(dX, dtype=float)
        if d.shape[-1:] != (6,):
            raise ShapeError(f"dX must have shape (..., 6) [dx dy dz rx ry rz], got {d.shape}")
        return np.einsum("...i,ij,...j->...", d, self.matrix, d)

    def contains(self, dX: ArrayLike) -> NDArray[np.bool_]:
        """True where ``m^2 <= 1`` (the displacement is within tolerance); shape (...)."""
        return self.m_squared(dX) <= 1.0

    def __array__(self, dtype=None, copy=None):
        return np.asarray(self.matrix, dtype=dtype)

    def __repr__(self) -> str:
        return f"Tolerance({self.description}, frame={self.frame!r})"


# builders ------------------------------------------------------------------------------------
def cylinder(radius: float, length: float) -> Tolerance:
    """Cylindrical hole tolerance of eq. C.17, at the tool tip in tool axes.

    Geometry: the tool z axis is the hole axis and the tip (the TCP) is at the entry point; the
    hole occupies ``[0, l]`` along tool z. Two points of the (rigid) tool axis are constrained to
    stay within ``radius`` of the nominal axis laterally: the tip (C.12, ``dx^2 + dy^2 <= eps^2``)
    and the point at ``+l`` along tool z, whose lateral displacement by eq. A.23 is
    ``(dx + l ry, dy - l rx)`` (C.14). The sum of the two quadratic forms (C.16) divided by
    ``eps^2`` is::

        T = 1/eps^2 [[2, 0, 0,  0,  l,  0],
                     [0, 2, 0, -l,  0,  0],
                     [0, 0, 0,  0,  0,  0],
                     [0,-l, 0, l^2, 0,  0],
                     [l, 0, 0,  0, l^2, 0],
                     [0, 0, 0,  0,  0,  0]]

    The axial displacement dz and the rotation about the axis rz are not penalised.

    Args:
        radius: ``eps`` > 0, m.
        length: ``l`` >= 0, m (0 gives twice the tip's lateral tolerance).
    """
    eps = _positive(radius, "radius")
    l = _positive(length, "length", allow_zero=True)
    e2 = eps**2
    M = np.zeros((6, 6))
    M[0, 0] = M[1, 1] = 2.0 / e2
    M[0, 4] = M[4, 0] = l / e2
    M[1, 3] = M[3, 1] = -l / e2
    M[3, 3] = M[4, 4] = l**2 / e2
    return Tolerance(M, "tcp", f"cylinder(radius={eps:g}, length={l:g})")


def sphere(radius: float) -> Tolerance:
    """Point position tolerance: ``dx^2 + dy^2 + dz^2 <= radius^2``; rotations free.

    Args:
        radius: > 0, m.
    """
    r = _positive(radius, "radius")
    return Tolerance(np.diag([1.0, 1.0, 1.0, 0.0, 0.0, 0.0]) / r**2, "tcp", f"sphere(radius={r:g})")


def lateral(radius: float) -> Tolerance:
    """Lateral-only position tolerance (C.12): ``dx^2 + dy^2 <= radius^2`` in the tool x-y plane.

    Args:
        radius: > 0, m.
    """
    r = _positive(radius, "radius")
    return Tolerance(np.diag([1.0, 1.0, 0.0, 0.0, 0.0, 0.0]) / r**2, "tcp", f"lateral(radius={r:g})")


_AXES = {"x": 0, "y": 1, "z": 2}


def angular(angle: float, axes: str = "xyz") -> Tolerance:
    """Angular tolerance: ``sum of r_k^2 over the chosen axes <= angle^2`` (small rotations).

    Args:
        angle: > 0, rad.
        axes: rotation components to bound, any of ``"x"``, ``"y"``, ``"z"`` (``"xy"`` bounds the
            tilt of the tool z axis, e.g. hole perpendicularity).
    """
    a = _positive(angle, "angle")
    if not isinstance(axes, str) or not axes or any(c not in _AXES for c in axes) or len(set(axes)) != len(axes):
        raise InputError(f"axes must be distinct letters from 'xyz', got {axes!r}")
    d = np.zeros(6)
    for c in axes:
        d[3 + _AXES[c]] = 1.0 / a**2
    return Tolerance(np.diag(d), "tcp", f"angular(angle={a:g}, axes={axes!r})")


def ellipsoid(semi_axes: ArrayLike, rotation: ArrayLike | None = None) -> Tolerance:
    """Any ellipsoidal tolerance with axis-aligned or rotated semi-axes.

    ``T = H diag(1 / a_k^2) H^T`` with ``H = blockdiag(R, R)``: the ellipsoid's principal axes are the
    columns of ``R`` (expressed in tool axes). A semi-axis of ``inf`` leaves that direction free.

    Args:
        semi_axes: shape (3,) translational semi-axes (m; rotations free) or (6,) translational
            (m) then rotational (rad) semi-axes, each > 0 (``inf`` allowed).
        rotation: ``R`` (3, 3), rotation of the ellipsoid axes in tool axes; default identity.
    """
    a = np.asarray(semi_axes, dtype=float) if not isinstance(semi_axes, str) else None
    if a is None or a.shape not in ((3,), (6,)):
        raise ShapeError(f"semi_axes must have 3 or 6 values, got {semi_axes!r}")
    if np.any(np.isnan(a)) or np.any(a <= 0):
        raise InputError(f"semi_axes must be > 0 (inf allowed for a free direction), got {a.tolist()}")
    if a.shape == (3,):
        a = np.concatenate([a, np.full(3, np.inf)])
    w = 1.0 / a**2
    if rotation is None:
        R = np.eye(3)
    else:
        R = np.asarray(rotation, dtype=float)
        if R.shape != (3, 3):
            raise ShapeError(f"rotation must have shape (3, 3), got {R.shape}")
        if not np.all(np.isfinite(R)) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise InputError("rotation must be a finite rotation matrix (R^T R = I, det R = +1)")
    H = frame_change(R)
    M = H @ np.diag(w) @ H.T
    return Tolerance(M, "tcp", f"ellipsoid(semi_axes={np.round(a, 12).tolist()})")


def from_matrix(matrix: ArrayLike, frame: str = "tcp") -> Tolerance:
    """A tolerance from a given 6x6 matrix (validated: finite, symmetric, PSD)."""
    return Tolerance(check_tolerance_matrix(matrix), frame, "matrix")


def drilling_2d(eps: float, l: float) -> Array:
    """The 2-D drilling tolerance of eq. 3.10 (figure 3.2), shape (2, 2), variables ``(dx, dtheta)``.

    ``[dx dtheta] [[2/eps^2, -l/eps^2], [-l/eps^2, l^2/eps^2]] [dx dtheta]^T <= 1`` combines the
    bottom condition ``|dx| <= eps`` (3.5) and the top condition ``|dx - l dtheta| <= eps`` (3.6).

    It is derived from :func:`cylinder` as its ``(y, rx)`` sub-block: by eq. A.23 the point at
    ``+l`` along tool z moves laterally by ``dy - l rx`` in y, which is exactly eq. 3.6 with
    ``dx -> dy`` and ``dtheta -> rx``. In the ``(x, ry)`` plane the same point moves by
    ``dx + l ry`` (C.14), so there eq. 3.10 holds with ``dtheta = -ry`` (the off-diagonal sign
    flips): the thesis' 2-D ``dtheta`` is the rotation that moves the far point towards ``-x``.

    Args:
        eps: tolerance radius > 0, m (figure 3.2: 500e-6).
        l: distance between the constrained points >= 0, m (figure 3.2: 10e-3).
    """
    M = cylinder(eps, l).matrix
    return M[np.ix_([1, 3], [1, 3])].copy()
