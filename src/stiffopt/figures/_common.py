"""Shared figure helpers: a fresh Agg figure (no pyplot global state) and saving to PNG/SVG."""

from __future__ import annotations

import functools
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..errors import InputError
from ..fileio import save_figure as _save_atomic

__all__ = ["new_figure", "save_figure", "FORMATS", "RC"]

FORMATS = (".png", ".svg")

#: matplotlib rc settings applied to every stiffopt figure (via ``matplotlib.rc_context``).
RC = {
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.6,
    "savefig.dpi": 200,
    "svg.fonttype": "none",
}


def new_figure(width: float = 6.0, height: float = 4.0) -> Figure:
    """A new :class:`~matplotlib.figure.Figure` with an Agg canvas; size in inches.

    The figure is not registered with pyplot, so nothing leaks into global state and it is freed
    when it goes out of scope.
    """
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def check_out_path(path: str | Path) -> Path:
    """Validate an output path for a figure: suffix ``.png`` or ``.svg``, parent folder exists."""
    p = Path(path)
    if p.suffix.lower() not in FORMATS:
        raise InputError(f"--out {str(p)!r}: the file name must end in .png or .svg, got {p.suffix or 'no suffix'!r}")
    if not p.parent.exists():
        raise InputError(f"--out {str(p)!r}: folder {str(p.parent)!r} does not exist")
    return p


def save_figure(fig: Figure, path: str | Path, dpi: int = 200, *, owned: bool = False) -> Path:
    """Save ``fig`` to ``path`` (PNG or SVG chosen by the suffix) and return the path; ``owned``:
    in a folder stiffopt writes into, never over a file it did not write
    (:func:`stiffopt.fileio.may_write`)."""
    p = check_out_path(path)
    with matplotlib.rc_context(RC):
        _save_atomic(fig, p, dpi=dpi, format=p.suffix.lower()[1:], metadata=_metadata(p), owned=owned)
    return p


def _metadata(p: Path) -> dict:
    # deterministic SVG output (no date); PNG keeps the Software tag only
    if p.suffix.lower() == ".svg":
        return {"Date": None, "Creator": "stiffopt"}
    return {"Software": "stiffopt"}


def styled(func):
    """Decorator: build the figure inside ``matplotlib.rc_context(RC)`` (fonts, grid, spines)."""
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with matplotlib.rc_context(RC):
            return func(*args, **kwargs)

    return wrapper


def ellipse_points(M, num: int = 361):
    """Boundary ``{y : y^T M y = 1}`` of a 2-D ellipse, M (2, 2) symmetric positive definite.

    Returns:
        (num, 2) points, the first equal to the last.
    """
    w, V = np.linalg.eigh(np.asarray(M, dtype=float))
    if w[0] <= 0:
        raise InputError(f"ellipse matrix must be positive definite, eigenvalues {w.tolist()}")
    t = np.linspace(0.0, 2 * np.pi, num)
    circle = np.stack([np.cos(t), np.sin(t)], axis=-1)
    return circle @ (V / np.sqrt(w)).T


def project_quadratic_form(P, keep):
    """Shape matrix of the projection of ``{x : x^T P x <= 1}`` onto the coordinates ``keep``.

    The projection is ``{y : y^T S y <= 1}`` with ``S`` the Schur complement of the dropped
    coordinates (``S = P_kk - P_kd P_dd^+ P_dk``); a pseudo-inverse handles free (zero-weight)
    directions, where the projection is a band or the whole plane.

    Args:
        P: (k, k) symmetric positive semi-definite.
        keep: indices of the kept coordinates.

    Returns:
        S (len(keep), len(keep)).
    """
    P = np.asarray(P, dtype=float)
    keep = list(keep)
    drop = [i for i in range(P.shape[0]) if i not in keep]
    Pkk = P[np.ix_(keep, keep)]
    if not drop:
        return Pkk
    Pkd = P[np.ix_(keep, drop)]
    Pdd = P[np.ix_(drop, drop)]
    return Pkk - Pkd @ np.linalg.pinv(Pdd, rcond=1e-12, hermitian=True) @ Pkd.T
