"""Geometry of a toolpath: feed directions, path frames, interpolation along segments.

The *path frame* of a milling waypoint has its origin at the waypoint, z along the tool axis, x
along the feed (the direction of travel, central difference of the neighbouring points, made
orthogonal to the axis) and y = z x x (the in-plane normal of the contour). Process wrenches and
tolerances of a milling path are given in this frame ([feed, normal, axial]), so the cutting force
turns with the path.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError

__all__ = ["feed_directions", "path_length", "segment_deviation"]

Array = NDArray[np.float64]


def feed_directions(points: Array, axes: Array) -> Array:
    """Unit feed directions (W, 3) orthogonal to the tool axes (W, 3), base frame.

    Central differences inside, one-sided at the ends.

    Raises:
        InputError: two consecutive waypoints coincide, or the travel is along the tool axis
            (no feed direction in the path plane).
    """
    P = np.asarray(points, float)
    A = np.asarray(axes, float)
    d = np.diff(P, axis=0)
    seg = np.linalg.norm(d, axis=1)
    if np.any(seg < 1e-9):
        i = int(np.argmax(seg < 1e-9))
        raise InputError(f"path.waypoints[{i + 1}] coincides with waypoint {i}; a milling path needs distinct points")
    t = np.empty_like(P)
    t[0], t[-1] = d[0], d[-1]
    t[1:-1] = P[2:] - P[:-2]
    t -= np.sum(t * A, axis=1, keepdims=True) * A
    nt = np.linalg.norm(t, axis=1)
    if np.any(nt < 1e-9 * np.maximum(np.r_[seg, seg[-1]], 1e-12)):
        i = int(np.argmax(nt < 1e-9 * np.maximum(np.r_[seg, seg[-1]], 1e-12)))
        raise InputError(f"path.waypoints[{i}]: the path runs along the tool axis there; a milling "
                         "path needs a feed direction across the axis (use kind: drilling for holes)")
    return t / nt[:, None]


def path_length(points: Array) -> Array:
    """Lengths (W - 1,) of the straight segments between consecutive waypoints, m."""
    return np.linalg.norm(np.diff(np.asarray(points, float), axis=0), axis=1)


def segment_deviation(p_tcp: Array, z_tcp: Array, p0: Array, p1: Array, a0: Array, a1: Array,
                      t: Array) -> tuple[Array, Array]:
    """Deviation of interpolated TCP poses from the straight path segment.

    Args:
        p_tcp, z_tcp: (..., m, 3) TCP positions (m) and tool axes at the interpolation fractions.
        p0, p1: (..., 3) segment ends, m; a0, a1: (..., 3) unit tool axes at the ends.
        t: (m,) fractions in (0, 1).

    Returns:
        ``(distance (...,), angle (...,))``: the largest distance of the TCP from the segment, m,
        and the largest angle between the tool axis and the normalised linear interpolation of
        the end axes, rad, over the fractions.
    """
    d = (p1 - p0)[..., None, :]
    L2 = np.maximum(np.sum(d * d, axis=-1), 1e-300)
    s = np.clip(np.sum((p_tcp - p0[..., None, :]) * d, axis=-1) / L2, 0.0, 1.0)
    foot = p0[..., None, :] + s[..., None] * d
    dist = np.linalg.norm(p_tcp - foot, axis=-1).max(axis=-1)
    a = (1 - t)[:, None] * a0[..., None, :] + t[:, None] * a1[..., None, :]
    a /= np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-300)
    c = np.clip(np.sum(a * z_tcp, axis=-1), -1.0, 1.0)
    return dist, np.arccos(c).max(axis=-1)
