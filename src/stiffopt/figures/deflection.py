"""Deflection figure: the robot as links, its exaggerated deflected shape and the wrench arrow.

The deflected shape is the robot's stiffness model's: the forward kinematics of the chain with
every element's deflection (joints ``dq = C_q J(q)^T F``, eq. B.6; links, tool and base for an
extended model) exaggerated by ``scale`` (:func:`stiffopt.stiffness.deflected_frames`), ``F`` the
wrench at the TCP in base axes. For a VJM model it is ``FK(q + scale * dq)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from matplotlib.figure import Figure

from ..errors import InputError, ShapeError
from ..stiffness.deflected import deflected_frames
from ._common import new_figure, styled

__all__ = ["deflected_configuration", "deflection_figure", "VIEWS"]

#: view name -> (horizontal axis, vertical axis) of the base frame
VIEWS: dict[str, tuple[int, int]] = {"side": (0, 2), "front": (1, 2), "top": (0, 1)}
_AXIS = "xyz"

COLOR_NOMINAL = "#4d4d4d"
COLOR_DEFLECTED = "#d62728"
COLOR_WRENCH = "#1f77b4"


def check_wrench(wrench, name: str = "wrench") -> np.ndarray:
    """Validate a wrench ``[Fx Fy Fz Mx My Mz]`` (N, N m): shape (..., 6), finite."""
    F = np.asarray(wrench, dtype=float)
    if F.shape[-1:] != (6,):
        raise ShapeError(f"{name} must have 6 values [Fx Fy Fz Mx My Mz] (N, N m), got shape {F.shape}")
    if not np.all(np.isfinite(F)):
        raise InputError(f"{name} contains NaN or inf")
    return F


def deflected_configuration(robot, q, wrench, scale: float = 1.0) -> np.ndarray:
    """Exaggerated deflected configuration ``q + scale * C_q J(q)^T F`` (eq. B.6), shape (..., n).

    Args:
        robot: a :class:`stiffopt.Robot`.
        q: (..., n) rad.
        wrench: (..., 6) ``[Fx Fy Fz Mx My Mz]`` at the TCP, base axes, N and N m.
        scale: exaggeration factor (1 = the predicted deflection).
    """
    F = check_wrench(wrench)
    scale = float(scale)
    if not np.isfinite(scale):
        raise InputError(f"scale = {scale!r}; must be a finite number")
    q = robot.check_q(q)
    return q + scale * robot.joint_deflection(q, F, check=False)


def _auto_scale(dX, target: float = 0.08) -> float:
    """Exaggeration so that the TCP (displacement ``dX``, m) moves by about ``target`` m (at least 1)."""
    dx = float(np.linalg.norm(np.asarray(dX)[:3]))
    if dx <= 0:
        return 1.0
    s = target / dx
    # round to 1, 2 or 5 times a power of ten for a readable legend
    e = 10 ** np.floor(np.log10(s))
    m = s / e
    return float(max(1.0, (1 if m < 2 else 2 if m < 5 else 5) * e))


@styled
def deflection_figure(robot, q, wrench, scale: float | None = None,
                      views: Sequence[Literal["side", "front", "top"]] = ("side", "top"), *,
                      width: float | None = None, height: float = 4.0) -> Figure:
    """Draw the robot as links (joint origins from ``robot.joint_frames``), nominal and deflected.

    Args:
        robot: a :class:`stiffopt.Robot`.
        q: (n,) joint configuration, rad.
        wrench: (6,) ``[Fx Fy Fz Mx My Mz]`` at the TCP, base axes, N and N m.
        scale: exaggeration of the deflection; None picks one that moves the TCP ~8 cm.
        views: projections of the base frame: ``side`` (x-z), ``front`` (y-z), ``top`` (x-y).
        width, height: figure size, inches (width default 3.6 per view).

    Returns:
        A matplotlib Figure with one panel per view; lengths in m.
    """
    q = robot.check_q(q)
    if q.ndim != 1:
        raise ShapeError(f"q must be one configuration of shape ({robot.n},), got {q.shape}")
    F = check_wrench(wrench)
    if F.ndim != 1:
        raise ShapeError(f"wrench must have shape (6,), got {F.shape}")
    views = list(views)
    if not views:
        raise InputError("views is empty; give one or more of side, front, top")
    for v in views:
        if v not in VIEWS:
            raise InputError(f"view {v!r} is unknown; valid: {', '.join(VIEWS)}")
    parts = robot.element_deflections(q, F, check=False)
    dX = parts.tcp
    if scale is None:
        scale = _auto_scale(dX)
    scale = float(scale)
    if not np.isfinite(scale):
        raise InputError(f"scale = {scale!r}; must be a finite number")
    _, p = robot.joint_frames(q, check=False)
    fr = deflected_frames(robot, q, parts, scale)
    pd, base_d = fr.p, fr.T_base[:3, 3]  # the base moves too when the model has a base compliance

    fig = new_figure(width or 3.6 * len(views) + 0.4, height)
    axs = fig.subplots(1, len(views), squeeze=False)[0]
    allp = np.concatenate([p, pd, [[0, 0, 0]]])
    reach = float(np.max(np.ptp(allp, axis=0)))
    f_len = 0.25 * max(reach, 0.2)
    fnorm = float(np.linalg.norm(F[:3]))
    for ax, v in zip(axs, views):
        i, j = VIEWS[v]
        if j == 2:  # a side or front view: draw the floor under the base
            ax.plot([-0.12, 0.12], [0, 0], color="0.2", lw=2.5, solid_capstyle="butt", zorder=1)
        ax.plot(np.r_[0.0, p[:, i]], np.r_[0.0, p[:, j]], "-o", color=COLOR_NOMINAL, lw=2.4, ms=4.5,
                mfc="white", mew=1.3, zorder=3, label="nominal")
        ax.plot(np.r_[base_d[i], pd[:, i]], np.r_[base_d[j], pd[:, j]], "--o", color=COLOR_DEFLECTED, lw=1.6,
                ms=3.5, mfc="white", mew=1.0, zorder=4, label=f"deflected (x{scale:g})")
        tcp = p[-1]
        if fnorm > 0:
            d = F[:3] / fnorm * f_len
            ax.annotate("", xy=(tcp[i] + d[i], tcp[j] + d[j]), xytext=(tcp[i], tcp[j]), zorder=5,
                        arrowprops=dict(arrowstyle="-|>", color=COLOR_WRENCH, lw=1.6,
                                        mutation_scale=12, shrinkA=0, shrinkB=0))
            ax.plot([], [], color=COLOR_WRENCH, lw=1.6, label=f"force {fnorm:.3g} N")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(f"{_AXIS[i]} [m]")
        ax.set_ylabel(f"{_AXIS[j]} [m]")
        ax.set_title(f"{v} view ({_AXIS[i]}-{_AXIS[j]})")
        ax.margins(0.12)
    axs[0].legend(loc="best", framealpha=0.9)
    M = F[3:]
    fig.suptitle(
        f"{robot.name}: TCP deflection {np.linalg.norm(dX[:3]) * 1e3:.3g} mm, "
        f"{np.linalg.norm(dX[3:]) * 1e3:.3g} mrad under F = [{', '.join(f'{v:g}' for v in F[:3])}] N, "
        f"M = [{', '.join(f'{v:g}' for v in M)}] N m",
        fontsize=9)
    return fig
