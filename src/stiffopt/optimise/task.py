"""Process tasks: a target TCP pose with declared free directions, and an optional feed stroke.

Frames: the *target* frame ``T_base_target`` puts its origin at the hole entry point and its z
axis along the drill axis (the tool z axis must coincide with it, pointing into the material).
A configuration q solves the task when ``T_base_tcp(q) = T_base_target @ Rz(phi) @ Tz(s)`` for
some free rotation ``phi`` about the axis (if free) and some axial offset ``s`` in
``axial_offset`` (m, along target z).

The constraint is written row-wise in the target frame, ``[x y z rx ry rz]``: the rows that a task
fixes are its *constrained rows*; the free rotation removes ``rz``, a non-empty axial range
removes ``z``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, model_validator

from ..configfile import Options
from ..errors import InputError, ShapeError
from ..geometry import frame_from_z_axis, pose

__all__ = ["Task", "Stroke"]

Array = NDArray[np.float64]
NonNegFloat = Annotated[float, Field(ge=0)]
PosFloat = Annotated[float, Field(gt=0)]


class Stroke(Options):
    """The feed motion of a drilling task along the tool axis (the ``stroke:`` section of task,
    path and study files, and the Python object).

    Waypoints are axial offsets ``s`` (m, along target z, positive into the material) from
    ``-approach`` to ``depth + exit`` spaced at most ``step`` apart, always including ``s = 0``
    (the entry point, where the start configuration is optimised).

    Attributes:
        depth: feed depth through the material, m (e.g. 5e-3 for the thesis' 5 mm blank).
        approach: distance above the entry point where the feed starts, m.
        exit: overtravel beyond ``depth``, m.
        step: maximum spacing of waypoints, m.
        aggregate: stroke metric over the waypoints: ``"worst"`` (default) or ``"mean"``.
        max_joint_step: largest joint change allowed between consecutive waypoints, rad; a larger
            jump means the IK flipped branch and the stroke is infeasible from that start.
    """

    _label: ClassVar[str] = "stroke"
    _joiner: ClassVar[str] = "."

    depth: NonNegFloat = 5e-3
    approach: NonNegFloat = 0.0
    exit: NonNegFloat = 0.0
    step: PosFloat = 1e-3
    aggregate: Literal["worst", "mean"] = "worst"
    max_joint_step: PosFloat = 0.05

    @model_validator(mode="after")
    def _length(self):
        if self.depth + self.approach + self.exit <= 0:
            raise ValueError("zero length (depth + approach + exit = 0 m); give depth, approach or exit > 0")
        return self

    def build(self) -> "Stroke":
        """The stroke itself: the schema is the object (every config spec has ``build()``)."""
        return self

    def offsets(self) -> Array:
        """Axial offsets of the waypoints, m, ascending, including 0; shape (w,)."""
        lo, hi = -self.approach, self.depth + self.exit
        parts = []
        if lo < 0:
            k = int(np.ceil(-lo / self.step - 1e-9))
            parts.append(np.linspace(lo, 0.0, k + 1)[:-1])
        k = max(int(np.ceil(hi / self.step - 1e-9)), 1)
        parts.append(np.linspace(0.0, hi, k + 1))
        return np.concatenate(parts)


@dataclass(frozen=True)
class Task:
    """A target TCP pose and its free directions.

    Attributes:
        T_base_target: (4, 4) target frame in the base frame: origin at the entry point, z along
            the tool (drill) axis.
        free_rotation: the rotation about the target z axis is free (drilling).
        axial_offset: ``(lo, hi)`` range of the TCP offset along target z, m; ``(0, 0)`` fixes it.
        allowed_rotations: with ``free_rotation=False``, a discrete set of allowed rotations about
            target z (rad); each is searched and the best kept. ``None``: only the given pose.
        stroke: optional feed motion evaluated from each start solution.
        name: label for reports.
    """

    T_base_target: Array
    free_rotation: bool = True
    axial_offset: tuple[float, float] = (0.0, 0.0)
    allowed_rotations: tuple[float, ...] | None = None
    stroke: Stroke | None = None
    name: str = ""
    _rows: tuple[int, ...] = field(default=(), repr=False, compare=False)

    def __post_init__(self) -> None:
        T = np.asarray(self.T_base_target, dtype=float)
        if T.shape != (4, 4):
            raise ShapeError(f"task T_base_target must be a 4x4 pose, got shape {T.shape}")
        if not np.all(np.isfinite(T)):
            raise InputError("task T_base_target contains NaN or inf")
        R = T[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise InputError("task T_base_target[:3, :3] is not a rotation matrix")
        object.__setattr__(self, "T_base_target", T)
        lo, hi = (float(v) for v in self.axial_offset)
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi:
            raise InputError(f"task axial_offset = {self.axial_offset!r}; must be finite (lo, hi) with lo <= hi")
        object.__setattr__(self, "axial_offset", (lo, hi))
        if self.allowed_rotations is not None:
            if self.free_rotation:
                raise InputError("task allowed_rotations needs free_rotation: false (a free rotation "
                                 "already allows every angle)")
            rots = tuple(float(a) for a in np.atleast_1d(np.asarray(self.allowed_rotations, float)))
            if not rots or not np.all(np.isfinite(rots)):
                raise InputError("task allowed_rotations must be a non-empty list of finite angles (rad)")
            object.__setattr__(self, "allowed_rotations", rots)
        rows = [0, 1, 3, 4]
        if hi == lo:
            rows.insert(2, 2)
        if not self.free_rotation:
            rows.append(5)
        object.__setattr__(self, "_rows", tuple(rows))

    # ------------------------------------------------------------------ construction
    @classmethod
    def drill(cls, point: ArrayLike, axis: ArrayLike, *, x_hint: ArrayLike | None = None,
              **kwargs) -> "Task":
        """Drilling task at entry ``point`` (3,) m with the drill pointing along ``axis`` (3,) (base
        frame); the rotation about the axis is free unless ``free_rotation=False`` is passed."""
        p = np.asarray(point, dtype=float)
        if p.shape != (3,):
            raise ShapeError(f"task point must have 3 values (m), got shape {p.shape}")
        R = frame_from_z_axis(axis, x_hint)
        return cls(T_base_target=pose(R, p), **kwargs)

    # ------------------------------------------------------------------ properties
    @property
    def constrained_rows(self) -> tuple[int, ...]:
        """Rows of ``[x y z rx ry rz]`` (target frame) fixed by the task."""
        return self._rows

    @property
    def free_axial(self) -> bool:
        """True when the axial offset has a non-empty range."""
        return self.axial_offset[1] > self.axial_offset[0]

    @property
    def n_free(self) -> int:
        """Number of free task directions (0, 1 or 2)."""
        return 6 - len(self._rows)

    def redundancy(self, n_joints: int) -> int:
        """Dimension of the self-motion manifold for a robot with ``n_joints`` joints."""
        return n_joints - len(self._rows)

    def rotations(self) -> tuple[float, ...]:
        """Discrete rotations searched when the rotation is not free (``(0.0,)`` by default)."""
        if self.free_rotation:
            return ()
        return self.allowed_rotations if self.allowed_rotations is not None else (0.0,)

    def targets(self, phi: ArrayLike, s: ArrayLike | float = 0.0) -> Array:
        """Full 6-D TCP poses ``T_base_target @ Rz(phi) @ Tz(s)``, shape (..., 4, 4).

        Args:
            phi: rotation about target z, rad, shape (...).
            s: axial offset along target z, m, broadcastable to phi.
        """
        phi = np.asarray(phi, dtype=float)
        s = np.broadcast_to(np.asarray(s, dtype=float), phi.shape)
        c, sn = np.cos(phi), np.sin(phi)
        R0 = self.T_base_target[:3, :3]
        p0 = self.T_base_target[:3, 3]
        x = c[..., None] * R0[:, 0] + sn[..., None] * R0[:, 1]
        y = -sn[..., None] * R0[:, 0] + c[..., None] * R0[:, 1]
        z = np.broadcast_to(R0[:, 2], x.shape)
        R = np.stack([x, y, z], axis=-1)
        return pose(R, p0 + s[..., None] * R0[:, 2])

    def pose_parameters(self, T_base_tcp: ArrayLike) -> tuple[Array, Array]:
        """``(phi, s)``: rotation about and offset along target z of TCP poses (..., 4, 4)."""
        T = np.asarray(T_base_tcp, dtype=float)
        R0 = self.T_base_target[:3, :3]
        x = T[..., :3, 0] @ R0
        phi = np.arctan2(x[..., 1], x[..., 0])
        s = (T[..., :3, 3] - self.T_base_target[:3, 3]) @ R0[:, 2]
        return phi, s
