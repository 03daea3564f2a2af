"""Laser-tracker measurements: one measured point P under known loads (input of
:mod:`stiffopt.identify.cartesian` and output of :mod:`stiffopt.identify.synthetic_tracker`).

CSV columns (any order, others ignored, ``#`` comments): ``q_1..q_n`` (rad, URDF joint order),
``fx fy fz mx my mz`` (the wrench applied at P, base axes, N and N m), ``dx dy dz`` (the measured
displacement of P under it, base axes, m) and optionally ``drx dry drz`` (rad, base axes).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import FileFormatError, InputError, ShapeError
from ..geometry import pose
from ..fileio import replacing
from .joint_logs import _to_float, check_bounds, read_table

__all__ = ["TrackerMeasurements", "read_measurements", "write_measurements", "tool_point",
           "WRENCH_COLUMNS", "DISPLACEMENT_COLUMNS", "ROTATION_COLUMNS"]

Array = NDArray[np.float64]

WRENCH_COLUMNS = ("fx", "fy", "fz", "mx", "my", "mz")
DISPLACEMENT_COLUMNS = ("dx", "dy", "dz")
ROTATION_COLUMNS = ("drx", "dry", "drz")
_Q = re.compile(r"^q_(\d+)$")


@dataclass(frozen=True)
class TrackerMeasurements:
    """Tracker measurements of one measured point P under known loads.

    Attributes:
        q: (m, n) joint configurations, rad.
        wrench: (m, 6) wrench applied at P, base axes, ``[Fx Fy Fz Mx My Mz]``, N and N m.
        displacement: (m, 3) measured displacement of P, base axes, m.
        rotation: (m, 3) measured small rotation of the body at P, base axes, rad; or None.
        source: where it came from (file name), for messages.
    """

    q: Array
    wrench: Array
    displacement: Array
    rotation: Array | None = None
    source: str = "measurements"

    @classmethod
    def from_arrays(cls, q: ArrayLike, wrench: ArrayLike, displacement: ArrayLike,
                    rotation: ArrayLike | None = None, source: str = "measurements") -> "TrackerMeasurements":
        """Validate shapes and finiteness (the message names the array and the first bad row)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        F = np.atleast_2d(np.asarray(wrench, dtype=float))
        d = np.atleast_2d(np.asarray(displacement, dtype=float))
        r = None if rotation is None else np.atleast_2d(np.asarray(rotation, dtype=float))
        m = q.shape[0]
        for name, a, k in (("wrench", F, 6), ("displacement", d, 3), ("rotation", r, 3)):
            if a is None:
                continue
            if a.ndim != 2 or a.shape != (m, k):
                raise ShapeError(f"{source}: {name} must have shape ({m}, {k}), got {a.shape}")
        if q.ndim != 2 or m == 0:
            raise ShapeError(f"{source}: q must have shape (m, n) with m >= 1, got {q.shape}")
        for name, a in (("q", q), ("wrench", F), ("displacement", d), ("rotation", r)):
            if a is not None and not np.all(np.isfinite(a)):
                row = int(np.argwhere(~np.isfinite(a))[0][0])
                raise InputError(f"{source}: {name} is NaN or inf in measurement {row + 1}")

        n = q.shape[1]
        check_bounds(source, [f"q_{j}" for j in range(1, n + 1)], q, ["joint angle"] * n, "measurement")
        check_bounds(source, list(WRENCH_COLUMNS), F, ["force"] * 3 + ["moment"] * 3, "measurement")
        check_bounds(source, list(DISPLACEMENT_COLUMNS), d, ["displacement"] * 3, "measurement")
        if r is not None:
            check_bounds(source, list(ROTATION_COLUMNS), r, ["rotation"] * 3, "measurement")
        return cls(q, F, d, r, source)

    @property
    def m(self) -> int:
        """Number of measurements."""
        return self.q.shape[0]

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.q.shape[1]

    @property
    def has_rotation(self) -> bool:
        return self.rotation is not None

    def observations(self) -> Array:
        """(m, k) measured rows: ``[dx dy dz]`` (m) and, when measured, ``[drx dry drz]`` (rad)."""
        return self.displacement if self.rotation is None else np.hstack([self.displacement, self.rotation])

    def subset(self, keep: NDArray[np.bool_]) -> "TrackerMeasurements":
        """The measurements where ``keep`` (m,) is True."""
        return TrackerMeasurements(self.q[keep], self.wrench[keep], self.displacement[keep],
                                   None if self.rotation is None else self.rotation[keep], self.source)


def read_measurements(path: str | Path, n: int | None = None) -> TrackerMeasurements:
    """Read tracker measurements from CSV.

    Columns (any order, extra columns ignored): ``q_1..q_n`` (rad), ``fx fy fz mx my mz`` (N, N m,
    at the measured point, base axes), ``dx dy dz`` (m, base axes), optionally ``drx dry drz``
    (rad, base axes; all three or none).

    Args:
        path: CSV file (lines starting with ``#`` are comments).
        n: the robot's joint count (default: inferred from the ``q_j`` columns).

    Raises:
        FileFormatError: missing file or columns (named), non-numeric cells.
        InputError: NaN cells, joint count different from ``n``.
    """
    p = Path(path)
    header, body = read_table(p)
    joints = sorted(int(mt.group(1)) for c in header if (mt := _Q.match(c)))
    if n is None:
        n = max(joints) if joints else 0
    if n == 0:
        raise FileFormatError(f"{p.name}: no joint columns q_1..q_n (columns found: {', '.join(header[:12])})")
    extra = [j for j in joints if j > n]
    if extra:
        raise InputError(f"{p.name}: has column q_{extra[0]} but the robot has {n} joints")
    need = [f"q_{j}" for j in range(1, n + 1)] + list(WRENCH_COLUMNS) + list(DISPLACEMENT_COLUMNS)
    missing = [c for c in need if c not in header]
    if missing:
        raise FileFormatError(f"{p.name}: missing column(s) {', '.join(missing[:8])} (need q_1..q_{n}, "
                              f"{' '.join(WRENCH_COLUMNS)}, {' '.join(DISPLACEMENT_COLUMNS)}; optional "
                              f"{' '.join(ROTATION_COLUMNS)})")
    rot_present = [c for c in ROTATION_COLUMNS if c in header]
    if rot_present and len(rot_present) != 3:
        raise FileFormatError(f"{p.name}: rotation columns must be all of drx dry drz or none, found "
                              f"{' '.join(rot_present)}")
    if not body:
        raise FileFormatError(f"{p.name}: no data rows (need one row per measurement)")
    cols = need + (list(ROTATION_COLUMNS) if rot_present else [])
    data = _to_float(header, body, p.name, cols)
    bad = np.argwhere(~np.isfinite(data))
    if bad.size:
        i, k = bad[0]
        raise InputError(f"{p.name}: column {cols[k]!r} row {i + 1} is empty, NaN or inf")
    q = data[:, :n]
    F = data[:, n:n + 6]
    d = data[:, n + 6:n + 9]
    r = data[:, n + 9:n + 12] if rot_present else None
    return TrackerMeasurements.from_arrays(q, F, d, r, source=p.name)


def write_measurements(path: str | Path, meas: TrackerMeasurements) -> None:
    """Write measurements as CSV in the :func:`read_measurements` format (SI units)."""
    cols = [f"q_{j}" for j in range(1, meas.n + 1)] + list(WRENCH_COLUMNS) + list(DISPLACEMENT_COLUMNS)
    parts = [meas.q, meas.wrench, meas.displacement]
    if meas.rotation is not None:
        cols += list(ROTATION_COLUMNS)
        parts.append(meas.rotation)

    with replacing(path, "w") as fh:  # atomic; a link at the name is replaced, never followed
        np.savetxt(fh, np.hstack(parts), delimiter=",", header=",".join(cols), comments="", fmt="%.12g")



def tool_point(xyz: ArrayLike | None) -> Array:
    """``T_tip_point`` (4, 4) for a measured point ``xyz`` (3,) m in the tip frame (identity rotation)."""
    if xyz is None:
        return np.eye(4)
    p = np.asarray(xyz, dtype=float).ravel()
    if p.shape != (3,) or not np.all(np.isfinite(p)) or float(np.max(np.abs(p))) > 100.0:
        raise InputError(f"measured point must be 3 finite numbers x y z within +-100 m, got {np.ravel(xyz).tolist()}")
    return pose(np.eye(3), p)
