"""Process wrench models: fixed, direction only (relative metric), Gaussian (thesis 3.3).

Every model is given at a point and in axes of a "wrench frame" W whose pose in the TCP frame is
``pose`` (``T_tcp_W``, default identity: the wrench acts at the TCP in TCP axes). The constructor
moves it to the TCP point and TCP axes with the wrench transform of eq. A.19-A.20
(:func:`stiffopt.screw.wrench_transform_from_pose`), so ``.mean``, ``.cov`` and ``.direction``
are always at the TCP in TCP axes, where the metrics use them.

Wrenches are ``[Fx Fy Fz Mx My Mz]`` in N and N m. The force is the one the process applies to
the tool (for drilling along +z into the part, the reaction on the drill is along -z).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, ShapeError
from ..geometry import check_pose, invert_pose
from ..screw import wrench_transform_from_pose

__all__ = ["WrenchModel", "FixedWrench", "DirectionWrench", "GaussianWrench", "WrenchKind",
           "check_covariance"]

Array = NDArray[np.float64]
WrenchKind = Literal["fixed", "direction", "gaussian"]


def _vector(v: ArrayLike, name: str, n: int) -> Array:
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be {n} numbers, got {v!r}") from None
    if a.shape != (n,):
        raise ShapeError(f"{name} must have {n} values, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} contains NaN or inf: {a.tolist()}")
    if np.any(np.abs(a) > MAX_WRENCH):
        # beyond any process load; squares and deflections would overflow (and be misdiagnosed)
        raise InputError(f"{name} = {a.tolist()}: a component above {MAX_WRENCH:g} (N or N m) is not "
                         f"a process load")
    return a


#: the largest wrench component accepted, N or N m
MAX_WRENCH = 1e9


def _pose(T: ArrayLike | None, name: str = "pose (T_tcp_W)") -> Array:
    try:
        return check_pose(T, name)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"{name} must be a 4x4 pose, got {T!r}") from None


def check_covariance(cov: ArrayLike, name: str = "cov") -> Array:
    """Validate a wrench covariance: shape (6, 6), finite, symmetric, positive semi-definite.

    Singular covariances are allowed (e.g. rank 1 for an uncertain axial force only).
    Returns the exactly symmetrised matrix (N^2, N^2 m, N^2 m^2).
    """
    try:
        S = np.array(cov, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a 6x6 array of numbers, got {cov!r}") from None
    if S.shape != (6, 6):
        raise ShapeError(f"{name} must have shape (6, 6), got {S.shape}")
    if not np.all(np.isfinite(S)):
        raise InputError(f"{name} contains NaN or inf")
    scale = max(float(np.max(np.abs(S))), 1e-300)
    if float(np.max(np.abs(S - S.T))) > 1e-9 * scale:
        raise InputError(f"{name} must be symmetric")
    S = 0.5 * (S + S.T)
    wmin = float(np.linalg.eigvalsh(S)[0])
    if wmin < -1e-9 * scale:
        raise InputError(f"{name} must be positive semi-definite, but has eigenvalue {wmin:.6g} < 0")
    return S


def _to_tcp(pose: Array) -> Array:
    """``wH`` taking a wrench at the origin of W in W axes to the TCP in TCP axes; (6, 6)."""
    # wrench_transform_from_pose(T_C_D) maps origin-of-C/C-axes to origin-of-D/D-axes: C = W, D = tcp
    return wrench_transform_from_pose(invert_pose(pose))


@dataclass(frozen=True, eq=False)
class WrenchModel:
    """Base of the wrench models. ``kind`` is ``"fixed"``, ``"direction"`` or ``"gaussian"``.

    Every model has ``mean`` (6,) at the TCP in TCP axes; ``pose`` is ``T_tcp_W`` (4, 4), where
    the wrench was given; ``magnitude`` is the norm of the (mean) wrench in the frame it was given
    in (1 for a direction), so that ``mean / magnitude`` is the unit direction ``u_f`` of eq. 3.12
    moved to the TCP.
    """

    kind: ClassVar[WrenchKind]

    def to_spec(self) -> dict:  # pragma: no cover - overridden
        """The YAML/dict form (at the TCP in TCP axes) that :meth:`Process.from_spec` reads."""
        raise NotImplementedError


@dataclass(frozen=True, eq=False, init=False)
class FixedWrench(WrenchModel):
    """A known, constant process wrench (metric of eq. 3.11).

    Args:
        force: ``[Fx Fy Fz]`` (3,), N, in W axes at the origin of W.
        moment: ``[Mx My Mz]`` (3,), N m; default zero.
        pose: ``T_tcp_W`` (4, 4); default identity (given at the TCP in TCP axes).

    Attributes:
        mean: the wrench at the TCP in TCP axes, (6,); ``wrench`` is the same.
        cov: zeros (6, 6).
    """

    kind: ClassVar[WrenchKind] = "fixed"
    wrench: Array
    pose: Array = field(repr=False)
    magnitude: float = field(repr=False)
    given: Array = field(repr=False)  # (6,) as given, in W axes at the origin of W

    def __init__(self, force: ArrayLike = (0.0, 0.0, 0.0), moment: ArrayLike = (0.0, 0.0, 0.0),
                 pose: ArrayLike | None = None) -> None:
        f = _vector(force, "force", 3)
        m = _vector(moment, "moment", 3)
        P = _pose(pose)
        fm = np.concatenate([f, m])
        object.__setattr__(self, "pose", P)
        object.__setattr__(self, "given", fm)
        object.__setattr__(self, "magnitude", float(np.linalg.norm(fm)))
        object.__setattr__(self, "wrench", _to_tcp(P) @ fm)

    @property
    def mean(self) -> Array:
        return self.wrench

    @property
    def cov(self) -> Array:
        return np.zeros((6, 6))

    def to_spec(self) -> dict:
        # as given plus the pose of its frame, so that the magnitude survives a round trip
        out = {"type": "fixed", "force": self.given[:3].tolist(), "moment": self.given[3:].tolist()}
        if not np.array_equal(self.pose, np.eye(4)):
            out["at"] = self.pose.tolist()
        return out


@dataclass(frozen=True, eq=False, init=False)
class DirectionWrench(WrenchModel):
    """Only the direction ``u_f`` of the process wrench is known (relative metric, eq. 3.12-3.17).

    The direction is normalised to unit length in the frame it is given in (W), then moved to the
    TCP, so ``m_absolute = |F| m_relative`` (3.16) holds for ``F = |F| u_f`` given in W.

    Args:
        direction: (3,) force direction or (6,) wrench direction, in W axes at the origin of W.
        pose: ``T_tcp_W`` (4, 4); default identity.

    Attributes:
        direction: unit direction moved to the TCP in TCP axes, (6,); ``mean`` is the same.
    """

    kind: ClassVar[WrenchKind] = "direction"
    direction: Array
    pose: Array = field(repr=False)
    given: Array = field(repr=False)
    magnitude: float = field(default=1.0, repr=False)

    def __init__(self, direction: ArrayLike, pose: ArrayLike | None = None) -> None:
        try:
            u = np.array(direction, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"direction must be 3 or 6 numbers, got {direction!r}") from None
        if u.shape not in ((3,), (6,)):
            raise ShapeError(f"direction must have 3 (force) or 6 (wrench) values, got shape {u.shape}")
        if not np.all(np.isfinite(u)):
            raise InputError(f"direction contains NaN or inf: {u.tolist()}")
        if u.shape == (3,):
            u = np.concatenate([u, np.zeros(3)])
        n = float(np.linalg.norm(u))
        if n < 1e-12:
            raise InputError("direction must be non-zero")
        P = _pose(pose)
        object.__setattr__(self, "pose", P)
        object.__setattr__(self, "given", u / n)
        object.__setattr__(self, "direction", _to_tcp(P) @ (u / n))

    @property
    def mean(self) -> Array:
        return self.direction

    def to_spec(self) -> dict:
        # the unit direction in its own frame plus that frame's pose, so that the magnitude
        # convention of eq. 3.16 survives a round trip
        out = {"type": "direction", "direction": self.given.tolist()}
        if not np.array_equal(self.pose, np.eye(4)):
            out["at"] = self.pose.tolist()
        return out


@dataclass(frozen=True, eq=False, init=False)
class GaussianWrench(WrenchModel):
    """A multivariate normal process wrench ``F ~ N(mean, cov)`` (thesis 3.3.1, C.5).

    The covariance may be singular: the thesis' drilling load ``50 +- 5 N`` axial is
    ``GaussianWrench(mean=[0, 0, -50, 0, 0, 0], std=[0, 0, 5, 0, 0, 0])``, of rank 1.

    Args:
        mean: (6,) N, N m, in W axes at the origin of W.
        cov: (6, 6) symmetric PSD, or ``std`` (6,) standard deviations (independent components);
            give one of them (neither: zero covariance).
        pose: ``T_tcp_W`` (4, 4); default identity.

    Attributes:
        mean (6,), cov (6, 6): moved to the TCP in TCP axes (``cov -> H cov H^T``).
    """

    kind: ClassVar[WrenchKind] = "gaussian"
    mean: Array
    cov: Array
    pose: Array = field(repr=False)
    magnitude: float = field(repr=False)
    given_mean: Array = field(repr=False)  # (6,) and (6, 6) as given, in W axes at the origin of W
    given_cov: Array = field(repr=False)

    def __init__(self, mean: ArrayLike, cov: ArrayLike | None = None, *, std: ArrayLike | None = None,
                 pose: ArrayLike | None = None) -> None:
        mu = _vector(mean, "mean", 6)
        if cov is not None and std is not None:
            raise InputError("give either cov or std for a Gaussian wrench, not both")
        if std is not None:
            s = _vector(std, "std", 6)
            if np.any(s < 0):
                raise InputError(f"std must be >= 0, got {s.tolist()}")
            S = np.diag(s**2)
        elif cov is not None:
            S = check_covariance(cov)
        else:
            S = np.zeros((6, 6))
        P = _pose(pose)
        H = _to_tcp(P)
        object.__setattr__(self, "pose", P)
        object.__setattr__(self, "given_mean", mu)
        object.__setattr__(self, "given_cov", S)
        object.__setattr__(self, "magnitude", float(np.linalg.norm(mu)))
        object.__setattr__(self, "mean", H @ mu)
        S_tcp = H @ S @ H.T
        object.__setattr__(self, "cov", 0.5 * (S_tcp + S_tcp.T))

    def to_spec(self) -> dict:
        out = {"type": "gaussian", "mean": self.given_mean.tolist(), "cov": self.given_cov.tolist()}
        if not np.array_equal(self.pose, np.eye(4)):
            out["at"] = self.pose.tolist()
        return out
