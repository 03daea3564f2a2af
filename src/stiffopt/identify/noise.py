"""Rest stretches, sensor noise and a noise-corrected loading compliance for joint-log identification.

**Rest level (gravity offset) from the quiet stretches.** The thesis takes the first readings as the
zero point (section 5.1). A real log may start (or end) under load, so :func:`rest_level` finds the
*quiet* samples anywhere in the log: samples whose centred moving window (``window`` s, at least 5
samples) has a standard deviation below ``quiet_sigmas`` times the noise level, in runs of at least
``min_stretch`` (0.5 s; the flat top of a slow load is quiet for a moment only). The noise level is
the second-difference estimate :func:`difference_sigma` (robust to the loads, which are
smooth), raised to the 10th percentile of the window standard deviations when that is larger, by
at most a factor 3 (correlated sensor noise). Quiet stretches can also be holds under load; the rest level is the level
at which the log is quiet the longest (the densest bin, ``4 sigma`` wide, of the quiet window means),
and the rest samples are the quiet samples within ``4 sigma`` of it. The offset is their median.
A hold under load that lasts longer in total than all the rests together would be taken for the
rest: such a log needs the offset given by hand.

**Noise bias of the 90 % line.** The loading compliance of section 5.4 is the ``fraction`` quantile
of ``e / tau`` over the loading points. Sensor noise on ``e`` and ``tau`` widens the spread of the
ratios and so moves the upper quantile up: the thesis' estimator is biased upward by noise
(measured on the synthetic logs: about +0.3 % at the generator's default noise, +4 to +5 % at five
times that, +7 to +9 % at ten times). :func:`simex_loading_compliance` corrects this by
simulation-extrapolation (SIMEX, Cook & Stefanski 1994), an errors-in-variables method: the noise
levels ``sigma_e`` and ``sigma_tau`` are measured on the rest stretches (second-difference estimate
within each stretch); the estimator is recomputed with extra noise of variance ``lambda sigma^2``
added to both variables (``lambda`` = 0.5, 1, 1.5, 2, ``replicates`` draws each, averaged); a
quadratic in ``lambda`` through these points, extrapolated to ``lambda = -1`` (no noise), is the
corrected compliance, and ``naive - corrected`` the estimated noise bias.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, ShapeError

__all__ = ["RestLevel", "rest_level", "difference_sigma", "loading_compliance", "simex_loading_compliance", "SimexResult"]

Array = NDArray[np.float64]


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """(start, end) index pairs (end exclusive) of the True runs of ``mask``."""
    d = np.diff(mask.astype(np.int8), prepend=0, append=0)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def difference_sigma(x: ArrayLike, mask: ArrayLike | None = None) -> float:
    """Robust white-noise standard deviation from second differences,
    ``1.4826 MAD(x[k+1] - 2 x[k] + x[k-1]) / sqrt 6`` (a smooth signal - a load, a slow decay - has
    almost no second difference at the sampling rate; white noise has variance 6 sigma^2).

    Args:
        x: (N,) signal; mask: (N,) bool, only differences inside contiguous True runs count.

    Returns:
        sigma in the unit of x (nan with fewer than 2 differences).
    """
    x = np.asarray(x, dtype=float)
    if mask is None:
        d = np.diff(x, 2)
    else:
        m = np.asarray(mask, dtype=bool)
        d = np.concatenate([np.diff(x[s:e], 2) for s, e in _runs(m) if e - s >= 3] or [np.zeros(0)])
    if d.size < 2:
        return math.nan
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(6.0))


def _moving(x: Array, w: int, chunk: int = 8192) -> tuple[Array, Array]:
    """Centred moving mean and standard deviation over w samples (edge windows shifted inside),
    computed window by window (in chunks) so that round-off does not grow with the log length."""
    from numpy.lib.stride_tricks import sliding_window_view

    w = max(1, min(w, x.size))
    win = sliding_window_view(x, w)  # (N - w + 1, w), window k covers k .. k + w - 1
    start = np.clip(np.arange(x.size) - w // 2, 0, x.size - w)
    mean = np.empty(x.size)
    std = np.empty(x.size)
    for a in range(0, x.size, chunk):
        rows = win[start[a:a + chunk]]
        mean[a:a + chunk] = rows.mean(axis=1)
        std[a:a + chunk] = rows.std(axis=1, ddof=1) if w > 1 else 0.0
    return mean, std


@dataclass(frozen=True)
class RestLevel:
    """The rest (gravity) level of one joint's torque and its rest samples.

    Attributes:
        offset: rest torque, N m (nan when no quiet stretch was found).
        sigma: torque noise standard deviation, N m (from the rest samples).
        rest: (N,) bool, the rest samples.
        rest_time: total time of the rest samples, s.
        stretches: number of separate rest stretches.
    """

    offset: float
    sigma: float
    rest: NDArray[np.bool_]
    rest_time: float
    stretches: int


def rest_level(time: ArrayLike, torque: ArrayLike, *, window: float = 0.25, quiet_sigmas: float = 3.0,
               level_sigmas: float = 4.0, min_stretch: float = 0.5) -> RestLevel:
    """Find the rest samples and the rest torque of one joint anywhere in the log (module docstring).

    Args:
        time: (N,) s, increasing; torque: (N,) N m as logged.
        window: moving window for quietness, s (at least 5 samples are used).
        quiet_sigmas: a window is quiet when its standard deviation is below this many noise sigmas.
        level_sigmas: rest samples lie within this many sigmas of the rest level.
        min_stretch: quiet runs shorter than this (s) are not rest (the flat top of a slow load).
    """
    t = np.asarray(time, dtype=float)
    x = np.asarray(torque, dtype=float)
    if t.shape != x.shape or t.ndim != 1:
        raise ShapeError(f"time and torque must be (N,) of one length, got {t.shape} and {x.shape}")
    if not (window > 0 and quiet_sigmas > 0 and level_sigmas > 0):
        raise InputError(f"window, quiet_sigmas and level_sigmas must be > 0, got {window}, {quiet_sigmas}, "
                         f"{level_sigmas}")
    dt = float(np.median(np.diff(t)))
    w = max(5, int(round(window / dt)))
    mean, std = _moving(x, min(w, x.size))
    scale = float(np.max(np.abs(x))) if x.size else 0.0
    floor = 1e-12 * max(scale, 1e-300)
    sd = difference_sigma(x)
    sd = sd if np.isfinite(sd) else 0.0
    sq = float(np.percentile(std, 10))
    sigma_n = max(sd, min(sq, 3.0 * sd), floor)
    quiet = std <= quiet_sigmas * sigma_n
    for a, b in _runs(quiet):  # a rest lasts: shorter quiet runs are the tops of loads
        if t[b - 1] - t[a] < min_stretch:
            quiet[a:b] = False
    if not np.any(quiet):
        return RestLevel(math.nan, sigma_n, quiet, 0.0, 0)
    lv = mean[quiet]
    bw = level_sigmas * sigma_n
    edges = np.arange(lv.min() - bw, lv.max() + 2 * bw, bw)
    hist, edges = np.histogram(lv, bins=edges)
    k = int(np.argmax(hist))
    centre = float(np.median(lv[(lv >= edges[k]) & (lv <= edges[k + 1])]))
    rest = quiet & (np.abs(mean - centre) <= bw)
    offset = float(np.median(x[rest]))
    dev = x[rest] - offset
    sigma = 1.4826 * float(np.median(np.abs(dev - np.median(dev))))
    runs = _runs(rest)
    return RestLevel(offset, max(sigma, floor), rest, float(rest.sum()) * dt, len(runs))


@dataclass(frozen=True)
class SimexResult:
    """Noise-corrected loading compliance.

    Attributes:
        corrected: the SIMEX estimate (extrapolated to no noise), rad/(N m).
        naive: the thesis' estimate on the data (lambda = 0), rad/(N m).
        bias: ``naive - corrected``, rad/(N m) (the estimated noise bias of the thesis' estimate).
        lambdas: (L,) added-noise levels (0 first); curve: (L,) the averaged estimates at them.
    """

    corrected: float
    naive: float
    bias: float
    lambdas: Array
    curve: Array


def loading_compliance(error: ArrayLike, torque: ArrayLike, fraction: float = 0.9) -> float:
    """Slope of the line through the origin with ``fraction`` of the points below it (section 5.4).

    "Below" is in the loading direction: ``|e| < c |tau|`` for points in the first and third
    quadrants, i.e. ``c`` is the ``fraction`` quantile of ``e / tau``.

    Args:
        error: (k,) position errors of loading points, rad.
        torque: (k,) torques of the same points (non-zero), N m.
        fraction: in (0, 1).

    Returns:
        c in rad/(N m) (nan for no points).
    """
    e = np.asarray(error, dtype=float).ravel()
    tau = np.asarray(torque, dtype=float).ravel()
    if e.shape != tau.shape:
        raise ShapeError(f"error and torque must have the same shape, got {e.shape} and {tau.shape}")
    if not 0.0 < fraction < 1.0:
        raise InputError(f"fraction must be in (0, 1), got {fraction}")
    ok = np.isfinite(e) & np.isfinite(tau) & (tau != 0)
    if not np.any(ok):
        return math.nan
    return float(np.quantile(e[ok] / tau[ok], fraction))


def simex_loading_compliance(error: ArrayLike, torque: ArrayLike, sigma_error: float, sigma_torque: float,
                             fraction: float = 0.9, *, lambdas: Sequence[float] = (0.5, 1.0, 1.5, 2.0),
                             replicates: int = 40, seed: int = 0) -> SimexResult:
    """The ``fraction`` line of section 5.4 corrected for noise by SIMEX (module docstring).

    Args:
        error: (k,) position errors of the loading points, rad; torque: (k,) their torques, N m.
        sigma_error, sigma_torque: noise standard deviations of error (rad) and torque (N m).
        fraction: in (0, 1) (thesis 0.9).
        lambdas: added-noise levels (> 0); replicates: draws per level; seed: random seed.
    """
    e = np.asarray(error, dtype=float).ravel()
    tau = np.asarray(torque, dtype=float).ravel()
    if e.shape != tau.shape:
        raise ShapeError(f"error and torque must have the same shape, got {e.shape} and {tau.shape}")
    for nm, v in (("sigma_error", sigma_error), ("sigma_torque", sigma_torque)):
        if not (np.isfinite(v) and v >= 0):
            raise InputError(f"{nm} must be finite and >= 0, got {v!r}")
    lam = np.asarray(lambdas, dtype=float)
    if lam.ndim != 1 or lam.size < 2 or np.any(lam <= 0):
        raise InputError(f"lambdas must be at least two levels > 0, got {list(lambdas)}")
    if replicates < 1:
        raise InputError(f"replicates must be >= 1, got {replicates}")
    naive = loading_compliance(e, tau, fraction)
    if not np.isfinite(naive) or e.size == 0:
        return SimexResult(math.nan, naive, math.nan, np.r_[0.0, lam], np.full(lam.size + 1, math.nan))
    if sigma_error == 0 and sigma_torque == 0:
        return SimexResult(naive, naive, 0.0, np.r_[0.0, lam], np.full(lam.size + 1, naive))
    rng = np.random.default_rng(seed)
    curve = [naive]
    for lv in lam:
        s = math.sqrt(lv)
        ee = e[None, :] + rng.normal(0.0, s * sigma_error, size=(replicates, e.size))
        tt = tau[None, :] + rng.normal(0.0, s * sigma_torque, size=(replicates, e.size))
        ok = np.sign(tt) == np.sign(tau)[None, :]  # a point whose torque flips sign is no loading point
        r = np.where(ok, ee / np.where(tt == 0, np.inf, tt), np.nan)
        curve.append(float(np.mean(np.nanquantile(r, fraction, axis=1))))
    L = np.r_[0.0, lam]
    coef = np.polyfit(L, np.array(curve), 2)
    corrected = float(np.polyval(coef, -1.0))
    return SimexResult(corrected, naive, naive - corrected, L, np.array(curve))
