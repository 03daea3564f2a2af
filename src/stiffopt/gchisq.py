"""The generalised chi-squared distribution (thesis section 3.3.1, appendix C.5).

``Q = sum_i w_i * chi2'(k_i, lambda_i) + offset + normal_sd * Z`` with independent non-central
chi-squared variables (weight ``w_i`` of either sign, ``k_i`` degrees of freedom, non-centrality
``lambda_i``) and an independent standard normal ``Z``. It is the law of the tolerance metric
``m^2 = dX^T T dX`` for a Gaussian deflection ``dX ~ N(mu, S)`` (C.24); :func:`quadratic_form`
reduces such a quadratic form to these parameters exactly, also for a singular ``S`` and a mean
outside the range of ``S``.

Method
------
Closed forms are used where they exist (``method="auto"``): no chi-squared term (a normal or a
constant), and a single term without normal part, e.g. the rank-1 wrench of the thesis
(``50 +- 5 N`` axial): ``Q = w (z + delta)^2 + c`` gives
``P(Q <= x) = Phi(sqrt(y) - delta) - Phi(-sqrt(y) - delta)``, ``y = (x - c) / w``; for ``k != 1``
scipy's non-central chi-squared CDF.

Everything else is computed from the inversion integral of Imhof (1961) / Gil-Pelaez, written as
the Laplace-inversion (Bromwich) integral of the cumulant generating function
``K(s) = sum_i [-k_i/2 log(1 - 2 w_i s) + lambda_i w_i s / (1 - 2 w_i s)] + sigma^2 s^2 / 2``::

    P(Q <= x) = H(c) - 1/(2 pi i) * integral_C exp(K(s) - s (x - offset)) / s ds,

``C`` running upwards across the real axis at ``c`` (``H(c) = 1`` for ``c > 0``, ``0`` for
``c < 0``). The integrand is analytic off the real axis, so the path of Imhof's integral (the
imaginary axis) may be moved: it is taken through the saddle point of ``K(s) - s x`` (moved away
from the pole at ``s = 0`` when the saddle point is near it) and bent into the hyperbola
``s(u) = c + rho (alpha (cosh u - 1) + i sinh u)``, whose arms tend to rays on the side where
``exp(-s x)`` decays. Along it the integrand decays exponentially (double-exponentially in ``u``
once ``exp(-s x)`` takes over), instead of the slow algebraic decay on the imaginary axis that
forces Imhof/Davies to use thousands of terms for few degrees of freedom.

Error control (design target 1e-14 each, accepted a-posteriori estimate 1e-7; contract: absolute
error <= 1e-6).

* Discretisation. In ``u`` the integrand is analytic in the strip ``|Im u| < d``: the strip is
  mapped into a neighbourhood of the path that keeps clear of the pole and the branch points
  (``rho`` is a fixed fraction of their distance to ``c``) and stays in the sector where
  ``exp(-s x)`` and the normal factor are bounded (``phi + d <= pi/2``; ``phi - d >= pi/4``
  with a normal term). The trapezoidal rule with step ``h`` then has error
  ``<= 2 M / (exp(2 pi d / h) - 1)`` (Trefethen & Weideman 2014, thm 5.1, the analogue of
  Davies 1973's aliasing bound); ``h`` is set so that this is ``1e-14`` for ``M = 20``. Because
  ``M`` (the integrand's size on the strip) is not known in advance, it is checked: the modulus
  of the integrand is scanned along the path and a steeper geometry (arms closer to the
  imaginary axis, smaller ``d``) is taken when it grows by more than 30x over its value at
  ``c`` (this happens with large non-centralities on small weights); and each result carries
  the a-posteriori estimate ``|T_h - T_2h|`` (the even nodes give ``T_2h`` for free): where it
  exceeds 1e-7 the step is halved (twice at most), then the next geometry is tried. With
  exponential convergence ``|T_h - I| < |T_2h - I| / 2``, so ``|T_h - T_2h|`` bounds the error.
* Truncation. ``U`` is chosen per member from the same scan so that the integrand is below
  ``1e-14 pi k/2`` beyond it (its tail decays at least like ``exp(-u k/2)``, ``k`` the total
  degrees of freedom): the analogue of Imhof's truncation bound.

Problems are normalised by the standard deviation of ``Q``. All members of a batch use one
``u`` grid (grouped by the number of nodes they need, normally 30-60), so the work is a few
vectorised numpy passes (chunks of 512 members: bounded memory) and no per-member quadrature.
Measured: ``< 1e-9`` absolute against closed forms, scipy and QUADPACK's Imhof integral on
the tests; on 30,000 random extreme cases (mixed signs, weights spread over 1e6,
non-centralities up to ~1e4, normal terms, heavy-tailed x) the largest difference to a run
with a 1e-17 design target and another crossing point is 4e-9 (typically < 1e-11). The truncation
scan stops at ``u = 50``: distributions with total dofs < 1 whose x is near a kink of the
density may then lose accuracy (none seen).

``method="saddlepoint"`` is the Lugannani-Rice saddle-point APPROXIMATION (error typically
1e-3 relative; not controlled), for speed comparisons only.

References: J. P. Imhof, Biometrika 48 (1961) 419-426; R. B. Davies, Appl. Statist. 29 (1980)
323-333 (AS 155); L. N. Trefethen, J. A. C. Weideman, SIAM Review 56 (2014) 385-458;
R. Lugannani, S. Rice, Adv. Appl. Prob. 12 (1980) 475-490.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special

from .errors import InputError, ShapeError, as_real_array

__all__ = [
    "GChiSqParams",
    "cdf",
    "quadratic_form",
    "quadratic_form_cdf",
    "quadratic_form_mean",
    "mean",
    "variance",
]

Array = NDArray[np.float64]
Method = Literal["auto", "inversion", "saddlepoint"]

_CHUNK = 512           # batch members per vectorised pass (bounded memory)
_TOL = 1e-14           # design target of discretisation and truncation error (a small
                       # target costs less overall than refining more members afterwards)
_U_SCAN = np.array([1.5, 3.0, 4.0, 5.0, 6.0, 7.0, 8.5, 11, 15, 21, 29, 39, 50])  # scan points
_C_MIN = 0.25          # closest approach of the path to the pole s = 0 (normalised units)


class GChiSqParams(NamedTuple):
    """Parameters of ``Q = sum_i w_i chi2'(k_i, lambda_i) + offset + normal_sd Z``.

    Attributes:
        weights: ``w`` (..., r); any sign, zeros are ignored.
        dofs: ``k`` (..., r), >= 0.
        noncentralities: ``lambda`` (..., r), >= 0 (sum of squared means of the normals).
        offset: (...), the constant term.
        normal_sd: (...), >= 0, standard deviation of the independent normal term.
    """

    weights: Array
    dofs: Array
    noncentralities: Array
    offset: Array
    normal_sd: Array


# ---------------------------------------------------------------------------------------------
# validation
def _finite(a: ArrayLike, name: str) -> Array:
    arr = as_real_array(a, name)
    if not np.all(np.isfinite(arr)):
        bad = float(arr[~np.isfinite(arr)].ravel()[0])
        raise InputError(f"{name} must be finite, got a value {bad}")
    return arr


def _nonneg(arr: Array, name: str) -> None:
    if np.any(arr < 0):
        raise InputError(f"{name} must be >= 0, got {float(arr[arr < 0].ravel()[0]):g}")


def _params(weights: ArrayLike, dofs: ArrayLike, noncentralities: ArrayLike,
            offset: ArrayLike, normal_sd: ArrayLike) -> GChiSqParams:
    w = _finite(weights, "weights")
    k = _finite(dofs, "dofs")
    lam = _finite(noncentralities, "noncentralities")
    m = _finite(offset, "offset")
    sd = _finite(normal_sd, "normal_sd")
    for a, name in ((w, "weights"), (k, "dofs"), (lam, "noncentralities")):
        if a.ndim == 0:
            raise ShapeError(f"{name} must have shape (..., r), got a scalar")
        if a.shape[-1] == 0:
            raise ShapeError(f"{name} is empty: give at least one term (shape (..., r), r >= 1)")
    try:
        shape = np.broadcast_shapes(w.shape, k.shape, lam.shape)
    except ValueError:
        raise ShapeError(f"weights {w.shape}, dofs {k.shape} and noncentralities {lam.shape} "
                         "must have the same shape (..., r)") from None
    _nonneg(k, "dofs")
    _nonneg(lam, "noncentralities")
    _nonneg(sd, "normal_sd")
    w, k, lam = (np.broadcast_to(a, shape) for a in (w, k, lam))
    if np.any((k == 0) & (lam > 0) & (w != 0)):
        raise InputError("dofs == 0 with noncentralities > 0 (a point mass at zero) is not "
                         "supported; give each non-central term dofs > 0")
    return GChiSqParams(w, k, lam, m, sd)


# ---------------------------------------------------------------------------------------------
# moments
def mean(weights: ArrayLike, dofs: ArrayLike, noncentralities: ArrayLike,
         offset: ArrayLike = 0.0) -> Array:
    """``E[Q] = sum_i w_i (k_i + lambda_i) + offset``, shape (...)."""
    w, k, lam = (np.asarray(a, dtype=float) for a in (weights, dofs, noncentralities))
    return np.sum(w * (k + lam), axis=-1) + np.asarray(offset, dtype=float)


def variance(weights: ArrayLike, dofs: ArrayLike, noncentralities: ArrayLike,
             normal_sd: ArrayLike = 0.0) -> Array:
    """``Var[Q] = sum_i 2 w_i^2 (k_i + 2 lambda_i) + normal_sd^2``, shape (...)."""
    w, k, lam = (np.asarray(a, dtype=float) for a in (weights, dofs, noncentralities))
    return np.sum(2 * w * w * (k + 2 * lam), axis=-1) + np.asarray(normal_sd, dtype=float) ** 2


# ---------------------------------------------------------------------------------------------
# public CDF
def cdf(x: ArrayLike, weights: ArrayLike, dofs: ArrayLike, noncentralities: ArrayLike,
        offset: ArrayLike = 0.0, normal_sd: ArrayLike = 0.0, *, method: Method = "auto") -> Array:
    """``P(Q <= x)`` for ``Q = sum_i w_i chi2'(k_i, lambda_i) + offset + normal_sd Z``.

    Args:
        x: (...) points, broadcast against the batch shape of the parameters.
        weights: (..., r) term weights, any sign; zero weights are dropped.
        dofs: (..., r) degrees of freedom ``k_i >= 0`` (need not be integers).
        noncentralities: (..., r) ``lambda_i >= 0``.
        offset: (...) constant term.
        normal_sd: (...) standard deviation ``>= 0`` of the independent normal term.
        method: ``"auto"`` (closed forms where they exist, else the inversion integral),
            ``"inversion"`` (always the integral), or ``"saddlepoint"`` (the Lugannani-Rice
            APPROXIMATION, error not controlled).

    Returns:
        Probabilities, shape ``broadcast(x.shape, batch shape)``; absolute error ``<= 1e-6``
        (in practice ``~1e-10``) except for ``"saddlepoint"``.

    Raises:
        InputError: NaN/inf, negative dofs, noncentralities or normal_sd, unknown method.
        ShapeError: weights/dofs/noncentralities of different shapes, or x not broadcastable.
    """
    if method not in ("auto", "inversion", "saddlepoint"):
        raise InputError(f"method must be 'auto', 'inversion' or 'saddlepoint', got {method!r}")
    p = _params(weights, dofs, noncentralities, offset, normal_sd)
    xa = _finite(x, "x")
    try:
        batch = np.broadcast_shapes(xa.shape, p.weights.shape[:-1], p.offset.shape,
                                    p.normal_sd.shape)
    except ValueError:
        raise ShapeError(f"x {xa.shape} does not broadcast with the parameters' batch shape "
                         f"{p.weights.shape[:-1]}") from None
    r = p.weights.shape[-1]
    w = np.broadcast_to(p.weights, batch + (r,)).reshape(-1, r)
    k = np.broadcast_to(p.dofs, batch + (r,)).reshape(-1, r)
    lam = np.broadcast_to(p.noncentralities, batch + (r,)).reshape(-1, r)
    m = np.broadcast_to(p.offset, batch).ravel()
    sd = np.broadcast_to(p.normal_sd, batch).ravel()
    xf = np.broadcast_to(xa, batch).ravel()
    out = _cdf_flat(xf, w, k, lam, m, sd, method)
    return out.reshape(batch)


def _cdf_flat(x: Array, w: Array, k: Array, lam: Array, m: Array, sd: Array,
              method: str) -> Array:
    """CDF for flat arrays: x, m, sd (n,); w, k, lam (n, r)."""
    n = x.shape[0]
    out = np.empty(n)
    # terms with weights below 1e-14 of the largest are replaced by their mean w (k + lambda):
    # their spread, |w| sqrt(2 (k + 2 lambda)), moves the CDF by far less than 1e-12, while
    # their distant poles would otherwise spoil the integration path
    wmax = np.max(np.abs(w), axis=1, keepdims=True)
    negligible = (w != 0) & (np.abs(w) < 1e-14 * wmax)
    if np.any(negligible):
        m = m + np.sum(np.where(negligible, w * (k + lam), 0.0), axis=1)
        w = np.where(negligible, 0.0, w)
    active = (w != 0) & ((k > 0) | (lam > 0))
    n_act = active.sum(axis=1)
    none = n_act == 0
    # no chi-squared term: constant or normal
    if np.any(none):
        i = np.flatnonzero(none)
        out[i] = _normal_cdf(x[i] - m[i], sd[i])
    single = (n_act == 1) & (sd == 0) & (method == "auto")
    if np.any(single):
        i = np.flatnonzero(single)
        j = np.argmax(active[i], axis=1)
        out[i] = _single_term_cdf(x[i] - m[i], w[i, j], k[i, j], lam[i, j])
    rest = np.flatnonzero(~none & ~single)
    if rest.size:
        wz, kz, lz = _compact(active[rest], w[rest], k[rest], lam[rest])
        fn = _saddlepoint_cdf if method == "saddlepoint" else _inversion_cdf
        # P(Q <= y) is invariant to scaling Q and y together: bring the weights to order one first
        # so that squares of tiny or huge weights cannot underflow or overflow
        scale = np.maximum(np.max(np.abs(wz), axis=1), sd[rest])
        y = (x[rest] - m[rest]) / scale
        wz = wz / scale[:, None]
        sdr = sd[rest] / scale
        tiny = _far_lower_tail(y, wz, kz, lz, sdr)
        # all weights negative: P(Q <= y) = 1 - P(-Q < -y), and -Q has positive weights
        huge = _far_lower_tail(-y, -wz, kz, lz, sdr) & np.all(wz <= 0, axis=1)
        out[rest[tiny]] = 0.0
        out[rest[huge]] = 1.0
        go = ~tiny & ~huge
        if np.any(go):
            out[rest[go]] = fn(y[go], wz[go], kz[go], lz[go], sdr[go])
    return out


def _far_lower_tail(y: Array, w: Array, k: Array, lam: Array, sd: Array) -> NDArray[np.bool_]:
    """Members whose CDF a rigorous bound puts below 1e-12 (deep lower tail): set to 0.

    For non-negative weights and no normal term, ``Q >= w_min chi2'(sum k, sum lambda)``, so
    ``P(Q <= y) <= P(chi2'(sum k, sum lambda) <= y / w_min)``. Where that bound is below 1e-12 the
    inversion integral only adds round-off (and for ``y`` near 1e-300 it overflows), so those
    members are set to 0, an absolute error below 1e-12, and skip the integral.
    """
    act = (w != 0) & ((k > 0) | (lam > 0))
    ok = np.all(w >= 0, axis=1) & (sd == 0)
    tiny = ok & (y <= 0)  # a positive combination of chi-squares is > 0 almost surely
    ok &= y > 0
    if not np.any(ok):
        return tiny
    i = np.flatnonzero(ok)
    wmin = np.min(np.where(act[i], w[i], np.inf), axis=1)
    t = y[i] / wmin
    ktot = np.sum(np.where(act[i], k[i], 0.0), axis=1)
    ltot = np.sum(np.where(act[i], lam[i], 0.0), axis=1)
    bound = np.where(ltot > 0, special.chndtr(t, ktot, np.maximum(ltot, 1e-300)), special.chdtr(ktot, t))
    tiny[i] = bound < 1e-12
    return tiny


def _compact(active: Array, w: Array, k: Array, lam: Array) -> tuple[Array, Array, Array]:
    """Move the active terms to the front and drop columns that are inactive for all members."""
    order = np.argsort(~active, axis=1, kind="stable")
    r = int(active.sum(axis=1).max())
    take = order[:, :r]
    act = np.take_along_axis(active, take, axis=1)
    wz = np.where(act, np.take_along_axis(w, take, axis=1), 0.0)
    kz = np.where(act, np.take_along_axis(k, take, axis=1), 0.0)
    lz = np.where(act, np.take_along_axis(lam, take, axis=1), 0.0)
    return wz, kz, lz


# ---------------------------------------------------------------------------------------------
# closed forms
def _normal_cdf(y: Array, sd: Array) -> Array:
    """``P(sd Z <= y)``; for ``sd == 0`` the step ``y >= 0``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(sd > 0, y / np.where(sd > 0, sd, 1.0), 0.0)
    return np.where(sd > 0, special.ndtr(z), (y >= 0).astype(float))


def _single_term_cdf(y: Array, w: Array, k: Array, lam: Array) -> Array:
    """``P(w chi2'(k, lambda) <= y)``, exact (normal CDFs for ``k == 1``)."""
    t = y / w                                      # P(chi2' <= t) if w > 0, P(chi2' >= t) if w < 0
    lower = np.zeros_like(t)
    pos = t > 0
    one = pos & (k == 1)
    if np.any(one):
        r = np.sqrt(t[one])
        delta = np.sqrt(lam[one])
        # P(|z + delta| <= r) = Phi(r - delta) - Phi(-r - delta), z ~ N(0, 1)
        lower[one] = special.ndtr(r - delta) - special.ndtr(-r - delta)
    other = pos & (k != 1)
    if np.any(other):
        central = other & (lam == 0)
        lower[central] = special.chdtr(k[central], t[central])
        nc = other & (lam > 0)
        lower[nc] = special.chndtr(t[nc], k[nc], lam[nc])
    return np.where(w > 0, lower, 1.0 - lower)


# ---------------------------------------------------------------------------------------------
# cumulant generating function and saddle point (normalised problem)
def _kprime(s: Array, w: Array, k: Array, lam: Array, sig: Array) -> tuple[Array, Array]:
    """``K'(s)`` and ``K''(s)`` for real s (n,), parameters (n, r), sig (n,)."""
    k1 = sig * sig * s
    k2 = sig * sig + 0.0 * s
    for j in range(w.shape[1]):
        wj = w[:, j]
        inv = 1.0 / (1.0 - 2.0 * wj * s)
        wi = wj * inv
        lj = lam[:, j] * inv
        k1 += wi * (k[:, j] + lj)
        k2 += 2.0 * wi * wi * (k[:, j] + 2.0 * lj)
    return k1, k2


def _domain(w: Array) -> tuple[Array, Array]:
    """Ends ``(s_-, s_+)`` of the real interval where ``K`` is analytic, shape (n,) each."""
    wmax = np.max(w, axis=1, initial=0.0)
    wmin = np.min(w, axis=1, initial=0.0)
    with np.errstate(divide="ignore"):
        s_plus = np.where(wmax > 0, 0.5 / np.where(wmax > 0, wmax, 1.0), np.inf)
        s_minus = np.where(wmin < 0, 0.5 / np.where(wmin < 0, wmin, -1.0), -np.inf)
    return s_minus, s_plus


def _saddle(xi: Array, w: Array, k: Array, lam: Array, sig: Array,
            s_minus: Array, s_plus: Array, iters: int = 28) -> Array:
    """Root of ``K'(s) = xi`` in ``(s_-, s_+)`` by bisection in a log-distance variable.

    On the upper side ``s = s_+ (1 - exp(-v))`` (or ``s = v`` without a finite ``s_+``) and the
    bisection runs over ``log v``, which resolves roots close to 0 and close to the branch point
    alike; likewise below. Roots with ``|s| < 0.01`` are returned as about 0.01 (the path then
    keeps the fixed distance ``_C_MIN`` from the pole anyway).
    """
    k0, _ = _kprime(np.zeros_like(xi), w, k, lam, sig)
    upper = xi >= k0
    end = np.where(upper, s_plus, -s_minus)          # distance from 0 to the singular end
    finite = np.isfinite(end)
    # unbounded side: bracket |s| <= smax (K' is dominated by sig^2 s or decays like 1/|s|)
    ktot = np.sum(np.abs(w) * (k + lam), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        smax_sig = (np.abs(xi) + ktot + 1.0) / np.where(sig > 0, sig * sig, np.nan)
        smax_dec = ktot / np.maximum(np.abs(xi), 1e-300)
    smax = np.where(sig > 0, np.fmin(smax_sig, np.fmax(smax_dec, 0.01)), smax_dec) * 1.01 + 0.02
    endf = np.where(finite, end, 1.0)
    lo = np.where(finite, np.log(0.01 / endf), np.log(0.01))
    hi = np.where(finite, np.log(80.0), np.log(np.maximum(smax, 0.02)))
    sign = np.where(upper, 1.0, -1.0)

    def s_of(t: Array) -> tuple[Array, Array]:
        v = np.exp(t)
        em = np.exp(-v)
        s = sign * np.where(finite, endf * (1.0 - em), v)
        ds_dt = sign * v * np.where(finite, endf * em, 1.0)
        return s, ds_dt

    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        f, _ = _kprime(s_of(mid)[0], w, k, lam, sig)
        below = sign * (f - xi) < 0                 # root further out than mid
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return s_of(0.5 * (lo + hi))[0]


# ---------------------------------------------------------------------------------------------
# inversion integral along the hyperbolic path
# Path geometries, least steep first: (phi, d) = asymptotic angle of the arms to the real axis
# and half-width of the analyticity strip in u. Constraints: d < phi (singularities on the real
# axis), phi + d <= pi/2 (exp(-s x) stays bounded), with a normal term phi - d >= pi/4.
_GEOMS = ((0.30 * np.pi, 0.55), (0.375 * np.pi, 0.35), (0.44 * np.pi, 0.18), (0.47 * np.pi, 0.09))
_MAX_GROWTH = np.log(30.0)   # accepted growth of |integrand| along the path over its value at c
_MAX_EST = 1e-7              # accepted a-posteriori estimate |T_h - T_2h| (or |T_h/2 - T_h|)


def _centre(xi: Array, w: Array, k: Array, lam: Array, sig: Array
            ) -> tuple[Array, Array, Array]:
    """Crossing point ``c`` of the path, distance to the nearest singularity, ``K''(c)``."""
    s_minus, s_plus = _domain(w)
    shat = _saddle(xi, w, k, lam, sig, s_minus, s_plus)
    k0, _ = _kprime(np.zeros_like(xi), w, k, lam, sig)
    side = np.where(xi >= k0, 1.0, -1.0)
    room = np.where(side > 0, s_plus, -s_minus)      # distance from 0 to the singular end
    cmin = np.minimum(_C_MIN, 0.5 * room)
    c = np.where(np.abs(shat) >= cmin, shat, side * cmin)
    _, k2 = _kprime(c, w, k, lam, sig)
    dist = np.minimum(np.abs(c), np.minimum(s_plus - c, c - s_minus))
    return c, dist, k2


def _path(xi: Array, dist: Array, k2: Array, geom: tuple[float, float]
          ) -> tuple[Array, Array, float]:
    """``alpha``, ``rho`` (n,) and the step ``h`` of the hyperbola for one geometry."""
    phi, d = geom
    alpha = np.where(xi >= 0, 1.0, -1.0) / np.tan(phi)
    reach = np.sin(d) + np.abs(alpha) * (1.0 - np.cos(d))
    rho = np.minimum(0.5 * dist / reach, 1.5 / (d * np.sqrt(k2)))
    h = 2.0 * np.pi * d / np.log(2.0 * 20.0 / _TOL)
    return alpha, rho, h


def _im_integrand(u: Array, xi: Array, w: Array, k: Array, lam: Array, sig: Array,
                  c: Array, alpha: Array, rho: Array) -> Array:
    """``Im[exp(K(s) - s xi) s'(u) / s]`` at nodes u (N,) for each member, shape (n, N).

    Real arithmetic, one (n, N) pass per term (numpy's complex log and division, and sums over
    a short last axis, are several times slower).
    """
    a, b = alpha[:, None], rho[:, None]
    ch, sh = np.cosh(u)[None, :], np.sinh(u)[None, :]
    sr = c[:, None] + a * b * (ch - 1.0)                  # s = sr + i si, (n, N)
    si = b * sh
    s2 = (sig * sig)[:, None]
    er = 0.5 * s2 * (sr * sr - si * si) - xi[:, None] * sr
    ei = s2 * sr * si - xi[:, None] * si
    for j in range(w.shape[1]):
        wj, kj, lj = w[:, j:j + 1], k[:, j:j + 1], lam[:, j:j + 1]
        wsr = wj * sr                                     # w s
        wsi = wj * si
        zr = 1.0 - 2.0 * wsr                              # z = 1 - 2 w s
        zi = -2.0 * wsi
        z2 = zr * zr + zi * zi
        lz = lj / z2                                      # lam w s / z = lam w s conj(z) / |z|^2
        er += lz * (wsr * zr + wsi * zi) - (0.25 * kj) * np.log(z2)
        ei += lz * (wsi * zr - wsr * zi) - (0.5 * kj) * np.arctan2(zi, zr)
    dr, di = a * b * sh, b * ch                           # s'(u)
    inv = 1.0 / (sr * sr + si * si)
    qr = (dr * sr + di * si) * inv                        # s'/s = qr + i qi
    qi = (di * sr - dr * si) * inv
    return np.exp(er) * (np.cos(ei) * qi + np.sin(ei) * qr)


def _log_abs_integrand(u: Array, xi: Array, w: Array, k: Array, lam: Array, sig: Array,
                       c: Array, alpha: Array, rho: Array) -> Array:
    """``log |integrand|`` at nodes u (N,), shape (n, N) (for the truncation scan)."""
    a, b = alpha[:, None], rho[:, None]
    ch, sh = np.cosh(u)[None, :], np.sinh(u)[None, :]
    sr = c[:, None] + a * b * (ch - 1.0)
    si = b * sh
    e = 0.5 * (sig * sig)[:, None] * (sr * sr - si * si) - sr * xi[:, None]
    for j in range(w.shape[1]):
        wj, kj, lj = w[:, j:j + 1], k[:, j:j + 1], lam[:, j:j + 1]
        wsr, wsi = wj * sr, wj * si
        zr, zi = 1.0 - 2.0 * wsr, -2.0 * wsi
        z2 = zr * zr + zi * zi
        e += lj * (wsr * zr + wsi * zi) / z2 - (0.25 * kj) * np.log(z2)   # Re(lam w s / z)
    dsa = b * np.sqrt((a * sh) ** 2 + ch ** 2)
    return e + np.log(dsa) - 0.5 * np.log(sr * sr + si * si)


def _scan(xi: Array, w: Array, k: Array, lam: Array, sig: Array, c: Array, alpha: Array,
          rho: Array, h: float) -> tuple[Array, Array]:
    """Growth of ``log |integrand|`` along the path over its value at ``c``, and the number of
    nodes ``ceil(U / h) + 1`` with the truncation point U from a coarse scan of ``u``."""
    la = _log_abs_integrand(np.concatenate(([0.0], _U_SCAN)), xi, w, k, lam, sig, c, alpha, rho)
    growth = np.max(la[:, 1:], axis=1) - la[:, 0]
    la = la[:, 1:]
    ktot = np.sum(np.where(w != 0, k, 0.0), axis=1)
    rate = np.maximum(0.5 * ktot, 0.25)              # tail decays at least like exp(-rate u)
    big = la > np.log(_TOL * np.pi * rate)[:, None]
    last = np.where(big.any(axis=1), _U_SCAN.size - 1 - np.argmax(big[:, ::-1], axis=1), -1)
    u_end = np.where(last >= 0, _U_SCAN[np.minimum(last + 1, _U_SCAN.size - 1)], _U_SCAN[0])
    return growth, np.ceil(u_end / h).astype(int) + 1


def _inversion_cdf(xi_raw: Array, w_raw: Array, k: Array, lam: Array, sd_raw: Array) -> Array:
    """``P(sum w chi2' + sd Z <= xi_raw)`` by the inversion integral; inputs (n,) / (n, r)."""
    scale = np.sqrt(variance(w_raw, k, lam, sd_raw))
    w = w_raw / scale[:, None]
    sig = sd_raw / scale
    xi = xi_raw / scale
    out = np.empty(xi.shape)
    # supports bounded on one side: exact 0 / 1 beyond the bound
    no_neg = (np.min(w, axis=1, initial=0.0) >= 0) & (sig == 0)
    no_pos = (np.max(w, axis=1, initial=0.0) <= 0) & (sig == 0)
    zero = no_neg & (xi <= 0)
    one = no_pos & (xi >= 0)
    out[zero] = 0.0
    out[one] = 1.0
    todo = ~zero & ~one
    for has_sig in (False, True):
        i = np.flatnonzero(todo & ((sig > 0) == has_sig))
        if i.size:
            out[i] = _inversion_group(xi[i], w[i], k[i], lam[i], sig[i], has_sig)
    return np.clip(out, 0.0, 1.0)


def _inversion_group(xi: Array, w: Array, k: Array, lam: Array, sig: Array,
                     has_sig: bool) -> Array:
    """Inversion integral for members without (or all with) a normal term."""
    c, dist, k2 = _centre(xi, w, k, lam, sig)
    geoms = _GEOMS[1:] if has_sig else _GEOMS
    out = np.full(xi.shape, np.nan)
    todo = np.arange(xi.size)
    for gi, geom in enumerate(geoms):
        alpha, rho, h = _path(xi[todo], dist[todo], k2[todo], geom)
        growth = np.empty(todo.size)
        nodes = np.empty(todo.size, dtype=int)
        for a in range(0, todo.size, 4 * _CHUNK):
            j, t = slice(a, a + 4 * _CHUNK), todo[a:a + 4 * _CHUNK]
            growth[j], nodes[j] = _scan(xi[t], w[t], k[t], lam[t], sig[t], c[t], alpha[j],
                                        rho[j], h)
        last = gi == len(geoms) - 1
        ok = (growth <= _MAX_GROWTH) | last
        sel = np.flatnonzero(ok)
        res, est = _trapezoid(todo[sel], nodes[sel], h, xi, w, k, lam, sig, c, alpha[sel],
                              rho[sel])
        for level in (1, 2):                         # halve h where |T_h - T_2h| is too big
            bad = np.flatnonzero(est > _MAX_EST)
            if bad.size == 0:
                break
            f = 2 ** level
            finer, _ = _trapezoid(todo[sel[bad]], f * (nodes[sel[bad]] - 1) + 1, h / f, xi, w,
                                  k, lam, sig, c, alpha[sel[bad]], rho[sel[bad]])
            est[bad] = np.where(np.isfinite(finer), np.abs(finer - res[bad]), np.inf)
            res[bad] = finer
        good = (est <= _MAX_EST) | last
        out[todo[sel[good]]] = res[good]
        keep = np.ones(todo.size, dtype=bool)
        keep[sel[good]] = False
        todo = todo[keep]
        if todo.size == 0:
            break
    return out


def _trapezoid(idx: Array, nodes: Array, h: float, xi: Array, w: Array, k: Array, lam: Array,
               sig: Array, c: Array, alpha: Array, rho: Array) -> tuple[Array, Array]:
    """Trapezoid sums with step h for members ``idx`` (path alpha, rho per member), and the
    a-posteriori estimate ``|T_h - T_2h|`` from the even nodes."""
    nodes = 8 * ((nodes + 6) // 8) + 1              # few distinct grids -> few passes
    res = np.empty(idx.size)
    est = np.empty(idx.size)
    for n_u in np.unique(nodes):
        grp = np.flatnonzero(nodes == n_u)
        u = h * np.arange(n_u)
        for a in range(0, grp.size, _CHUNK):
            j = grp[a:a + _CHUNK]
            i = idx[j]
            g = _im_integrand(u, xi[i], w[i], k[i], lam[i], sig[i], c[i], alpha[j], rho[j])
            g[:, 0] *= 0.5
            base = np.where(c[i] > 0, 1.0, 0.0)
            full = np.sum(g, axis=1)
            res[j] = base - (h / np.pi) * full
            # |T_h - T_2h|: bounds the error of T_h when that is below half the error of T_2h
            # (exponential convergence). Sharper extrapolations from T_4h as well were tried
            # and fooled by large non-centralities, so this conservative estimate is used.
            est[j] = np.abs((h / np.pi) * (full - 2.0 * np.sum(g[:, ::2], axis=1)))
    est = np.where(np.isfinite(res), est, np.inf)
    return res, est


# ---------------------------------------------------------------------------------------------
# saddle-point approximation (Lugannani-Rice), APPROXIMATE
def _saddlepoint_cdf(xi_raw: Array, w_raw: Array, k: Array, lam: Array, sd_raw: Array) -> Array:
    """Lugannani-Rice approximation of ``P(sum w chi2' + sd Z <= xi_raw)``; error uncontrolled."""
    scale = np.sqrt(variance(w_raw, k, lam, sd_raw))
    w, sig, xi = w_raw / scale[:, None], sd_raw / scale, xi_raw / scale
    s_minus, s_plus = _domain(w)
    s = _saddle(xi, w, k, lam, sig, s_minus, s_plus, iters=60)
    # refine with Newton steps (the bisection stops at |s| = 0.01)
    for _ in range(4):
        f, f2 = _kprime(s, w, k, lam, sig)
        s = np.clip(s - (f - xi) / f2, 0.5 * (s + np.where(np.isfinite(s_minus), s_minus, s - 1)),
                    0.5 * (s + np.where(np.isfinite(s_plus), s_plus, s + 1)))
    _, k2 = _kprime(s, w, k, lam, sig)
    z = 1.0 - 2.0 * w * s[:, None]
    kval = np.sum(-0.5 * k * np.log(z) + lam * w * s[:, None] / z, axis=1) + 0.5 * sig * sig * s * s
    r = np.sign(s) * np.sqrt(np.maximum(2.0 * (s * xi - kval), 0.0))
    q = s * np.sqrt(k2)
    k0, k20 = _kprime(np.zeros_like(xi), w, k, lam, sig)
    small = np.abs(s) < 1e-4
    with np.errstate(divide="ignore", invalid="ignore"):
        lr = special.ndtr(r) + np.exp(-0.5 * r * r) / np.sqrt(2 * np.pi) * (1.0 / r - 1.0 / q)
    normal = special.ndtr((xi - k0) / np.sqrt(k20))
    no_neg = (np.min(w, axis=1, initial=0.0) >= 0) & (sig == 0)
    no_pos = (np.max(w, axis=1, initial=0.0) <= 0) & (sig == 0)
    out = np.where(small, normal, lr)
    out = np.where(no_neg & (xi <= 0), 0.0, np.where(no_pos & (xi >= 0), 1.0, out))
    return np.clip(out, 0.0, 1.0)


# ---------------------------------------------------------------------------------------------
# quadratic forms in normal vectors
def _sym_batch(a: ArrayLike, name: str, k: int | None = None) -> Array:
    arr = np.asarray(a)
    if arr.ndim < 2 or arr.shape[-1] != arr.shape[-2] or (k is not None and arr.shape[-1] != k):
        want = f"(..., {k}, {k})" if k is not None else "(..., k, k)"
        raise ShapeError(f"{name} must have shape {want}, got {arr.shape}")
    one = _shared_matrix(arr)                        # one matrix broadcast over a batch
    if one is not None and arr.ndim > 2:
        return np.broadcast_to(_sym_batch(one, name, k), arr.shape)
    arr = _finite(arr, name)
    scale = np.max(np.abs(arr), axis=(-1, -2), keepdims=True)
    asym = np.abs(arr - np.swapaxes(arr, -1, -2))
    bad = asym > 1e-10 * scale
    if np.any(bad):
        idx = np.unravel_index(np.argmax(asym - 1e-10 * scale), asym.shape)
        i, j = idx[-2], idx[-1]
        raise InputError(f"{name} must be symmetric: {name}[..., {i}, {j}] = {float(arr[idx])!r} "
                         f"but {name}[..., {j}, {i}] = {float(arr[idx[:-2] + (j, i)])!r}")
    return 0.5 * (arr + np.swapaxes(arr, -1, -2))


def _inputs(T: ArrayLike, mean: ArrayLike, cov: ArrayLike) -> tuple[Array, Array, Array]:
    Tm = _sym_batch(T, "T")
    k = Tm.shape[-1]
    S = _sym_batch(cov, "cov", k)
    mu = _finite(mean, "mean")
    if mu.ndim < 1 or mu.shape[-1] != k:
        raise ShapeError(f"mean must have shape (..., {k}) to match T {Tm.shape}, got {mu.shape}")
    try:
        batch = np.broadcast_shapes(Tm.shape[:-2], S.shape[:-2], mu.shape[:-1])
    except ValueError:
        raise ShapeError(f"batch shapes of T {Tm.shape}, mean {mu.shape} and cov {S.shape} "
                         "do not broadcast") from None
    return (np.broadcast_to(Tm, batch + (k, k)), np.broadcast_to(mu, batch + (k,)),
            np.broadcast_to(S, batch + (k, k)))


def quadratic_form_mean(T: ArrayLike, mean: ArrayLike, cov: ArrayLike) -> Array:
    """``E[X^T T X] = tr(T S) + mu^T T mu`` for ``X ~ N(mu, S)`` (thesis C.25).

    Args:
        T: (..., k, k) symmetric.
        mean: (..., k).
        cov: (..., k, k) symmetric (PSD is not needed for the formula and not checked here).

    Returns:
        (...) expected value.
    """
    Tm, mu, S = _inputs(T, mean, cov)
    return np.einsum("...ij,...ji->...", Tm, S) + np.einsum("...i,...ij,...j->...", mu, Tm, mu)


def quadratic_form(T: ArrayLike, mean: ArrayLike, cov: ArrayLike) -> GChiSqParams:
    """Reduce ``X^T T X``, ``X ~ N(mean, cov)``, to generalised chi-squared parameters.

    With ``cov = L L^T`` (``L = V sqrt(E)`` from the eigen-decomposition, rank-deficient allowed),
    ``X = mu + L z`` and ``X^T T X = z^T A z + 2 b'^T z + mu^T T mu`` with ``A = L^T T L = U
    diag(w) U^T`` and ``b = U^T L^T T mu``. A component with ``w_i != 0`` is
    ``w_i (z_i + b_i / w_i)^2 - b_i^2 / w_i``: one dof, non-centrality ``(b_i / w_i)^2``; a
    component with ``w_i = 0`` (``|w_i| <= 1e-10 max |w|``) contributes the normal term
    ``2 b_i z_i`` (non-zero only for indefinite ``T`` with a mean outside the range of ``cov``).
    A PSD ``T`` shared by the whole batch (no batch dimensions, or broadcast) takes the cheaper
    exact route of :func:`_psd_shared_form` (one ``(rank T)``-sized eigen-decomposition).

    Args:
        T: (..., k, k) symmetric (indefinite allowed).
        mean: (..., k).
        cov: (..., k, k) symmetric positive semi-definite, possibly singular.

    Returns:
        GChiSqParams with weights, dofs, noncentralities (..., q) (zero weights for the null
        space; ``q = k``, or ``rank T`` on the shared-PSD route), offset (...), normal_sd (...).

    Raises:
        InputError: non-symmetric T or cov, cov not PSD (eigenvalue < -1e-12 * largest), NaN/inf.
        ShapeError: inconsistent shapes.
    """
    Tm, mu, S = _inputs(T, mean, cov)
    T0 = _shared_matrix(Tm)
    if T0 is not None:
        et, Vt = np.linalg.eigh(T0)
        if et[0] >= -1e-12 * max(abs(et[-1]), abs(et[0])):
            return _psd_shared_form(et, Vt, mu, S)
    e, V = np.linalg.eigh(S)
    e = _check_psd(e, "cov")
    L = V * np.sqrt(e)[..., None, :]
    A = np.swapaxes(L, -1, -2) @ Tm @ L
    A = 0.5 * (A + np.swapaxes(A, -1, -2))
    w, U = np.linalg.eigh(A)
    Ttmu = np.einsum("...ij,...j->...i", Tm, mu)
    b = np.einsum("...ji,...j->...i", U, np.einsum("...ji,...j->...i", L, Ttmu))
    c0 = np.einsum("...i,...i->...", mu, Ttmu)
    wtop = np.max(np.abs(w), axis=-1, keepdims=True)
    nz = np.abs(w) > 1e-10 * wtop
    wsafe = np.where(nz, w, 1.0)
    lam = np.where(nz, (b / wsafe) ** 2, 0.0)
    offset = c0 - np.sum(np.where(nz, b * b / wsafe, 0.0), axis=-1)
    var_chi = np.sum(np.where(nz, 2 * w * w * (1 + 2 * lam), 0.0), axis=-1)
    normal_var = 4.0 * np.sum(np.where(nz, 0.0, b * b), axis=-1)
    normal_var = np.where(normal_var > 1e-26 * var_chi, normal_var, 0.0)  # round-off of b
    weights = np.where(nz, w, 0.0)
    dofs = np.where(nz, 1.0, 0.0)
    return GChiSqParams(weights, dofs, lam, offset, np.sqrt(normal_var))


def _shared_matrix(Tm: Array) -> Array | None:
    """The single (k, k) matrix if ``Tm`` is one matrix broadcast over the batch, else None."""
    nb = Tm.ndim - 2
    if nb == 0 or all(st == 0 for st in Tm.strides[:nb]):
        return np.asarray(Tm[(0,) * nb])
    return None


def _check_psd(e: Array, name: str) -> Array:
    """Raise unless eigenvalues ``e`` (..., k) are >= -1e-12 * largest; return them with the
    round-off ones (``|e| <= 1e-12 * largest``) set to zero."""
    top = np.max(np.abs(e), axis=-1, keepdims=True)
    neg = e < -1e-12 * top
    if np.any(neg):
        idx = np.unravel_index(np.argmax(neg), neg.shape)
        raise InputError(f"{name} must be positive semi-definite: eigenvalue {e[idx]:.6g} < "
                         f"-1e-12 * {float(top[idx[:-1]][0]):.6g}")
    return np.where(e > 1e-12 * top, e, 0.0)


def _check_psd_fast(S: Array) -> None:
    """Raise unless every ``S`` (..., k, k) has eigenvalues >= -1e-12 * largest (by a Cholesky
    factorisation of ``S + 1e-12 * max|S| I``; the eigenvalues only to report a failure)."""
    k = S.shape[-1]
    top = np.max(np.abs(S), axis=(-1, -2), keepdims=True)
    try:
        np.linalg.cholesky(S + (1e-12 * top + 1e-300) * np.eye(k))
    except np.linalg.LinAlgError:
        _check_psd(np.linalg.eigvalsh(S), "cov")


def _psd_shared_form(et: Array, Vt: Array, mu: Array, S: Array) -> GChiSqParams:
    """Reduction for one PSD ``T = R^T R`` shared by the batch: ``Q = |Y|^2``, ``Y = R X``.

    ``Y ~ N(R mu, R S R^T)`` lives in the range of ``T`` (dimension ``q = rank T``), so one
    (q, q) eigen-decomposition per member replaces the two (k, k) ones of the general path.
    With ``R S R^T = W diag(e) W^T`` and ``nu = W^T R mu``: terms ``e_i chi2'(1, nu_i^2 / e_i)``
    for ``e_i > 0`` and the constant ``nu_i^2`` for ``e_i = 0``.
    """
    _check_psd_fast(S)
    # T mixes units (1/m^2 beside 1/rad^2), so only eigenvalues at round-off level are dropped
    keep = et > 64 * np.finfo(float).eps * max(abs(et[-1]), 1e-300)
    if not np.any(keep):  # T = 0: Q is identically 0
        z = np.zeros(mu.shape[:-1] + (1,))
        return GChiSqParams(z, z.copy(), z.copy(), np.zeros(mu.shape[:-1]), np.zeros(mu.shape[:-1]))
    R = (Vt[:, keep] * np.sqrt(et[keep])).T                 # (q, k), T = R^T R
    Sy = np.einsum("ij,...jk,lk->...il", R, S, R)
    Sy = 0.5 * (Sy + np.swapaxes(Sy, -1, -2))
    ey, W = np.linalg.eigh(Sy)
    ey = _check_psd(ey, "cov")
    nu = np.einsum("...ji,...j->...i", W, np.einsum("ij,...j->...i", R, mu))
    pos = ey > 0
    esafe = np.where(pos, ey, 1.0)
    lam = np.where(pos, nu * nu / esafe, 0.0)
    offset = np.sum(np.where(pos, 0.0, nu * nu), axis=-1)
    return GChiSqParams(ey, np.where(pos, 1.0, 0.0), lam, offset, np.zeros(offset.shape))


def quadratic_form_cdf(x: ArrayLike, T: ArrayLike, mean: ArrayLike, cov: ArrayLike, *,
                       method: Method = "auto") -> Array:
    """``P(X^T T X <= x)`` for ``X ~ N(mean, cov)`` (thesis C.24 with ``x = 1``).

    Rank-1 covariances (``Q = c0 + 2 c1 z + c2 z^2`` in one standard normal ``z``) are solved
    exactly with normal CDFs; otherwise see :func:`cdf`.

    Args:
        x: (...) threshold, broadcast against the batch shape.
        T: (..., k, k) symmetric; mean (..., k); cov (..., k, k) symmetric PSD, possibly singular.
        method: as for :func:`cdf`.

    Returns:
        (...) probabilities.
    """
    p = quadratic_form(T, mean, cov)
    return cdf(x, *p, method=method)
