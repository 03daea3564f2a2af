"""Weighted linear least squares with the statistics identification needs: standard errors and
Student-t intervals (:func:`wls_fit`, batched over right-hand sides), the block deletion test for
outlying measurements, and the identifiability report (:func:`identifiability`).

Used by :mod:`stiffopt.identify.cartesian` (tracker identification) and
:mod:`stiffopt.identify.design` (D-optimal planning); see their docstrings for the rules.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from ..errors import InputError, ShapeError

__all__ = ["LinearFit", "wls_fit", "Identifiability", "identifiability", "deletion_test", "find_inseparable"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LinearFit:
    """Weighted least squares of ``y = A theta`` (batched over the columns of y).

    Attributes:
        theta: (p,) or (p, b) estimates.
        se: standard errors, same shape as theta.
        ci_low, ci_high: ``confidence`` intervals (Student's t, ``dof`` degrees of freedom).
        s2: (,) or (b,) residual variance of the *weighted* residuals (1 when the weights are the
            true noise levels).
        dof: N - p.
        cov_unscaled: (p, p) ``(A^T W A)^-1``; the covariance is ``s2 * cov_unscaled``.
        residual: (N,) or (N, b) unweighted residuals ``y - A theta``.
        U: (N, p) left singular vectors of the weighted, equilibrated design (hat matrix ``U U^T``).
        singular_values: (p,) of the weighted, equilibrated design.
        confidence: level of the intervals.
    """

    theta: Array
    se: Array
    ci_low: Array
    ci_high: Array
    s2: Array
    dof: int
    cov_unscaled: Array
    residual: Array
    U: Array = field(repr=False)
    singular_values: Array = field(repr=False)
    confidence: float = 0.95

    @property
    def condition_number(self) -> float:
        """Condition number of the weighted, column-equilibrated design (unit-free)."""
        s = self.singular_values
        return float(s[0] / s[-1]) if s[-1] > 0 else math.inf


def _r_factor(E: Array) -> Array:
    """The (p, p) R of the reduced QR of E (N, p): same singular values and right vectors as E."""
    return np.linalg.qr(E, mode="r")


def find_inseparable(Aw: Array, observed: NDArray[np.bool_], names: Sequence[str]) -> dict[str, str]:
    """Parameters whose column a combination of the others reproduces exactly (a null vector of the
    equilibrated weighted design ``Aw``): the last member of each such set is fixed (``observed``
    set False in place) and named with the others, until the rest has full rank.

    Returns:
        name -> reason, for the parameters fixed.
    """
    out: dict[str, str] = {}
    norms = np.linalg.norm(Aw, axis=0)
    while np.any(observed):
        idx = np.flatnonzero(observed)
        _, sv, Vt = np.linalg.svd(_r_factor(Aw[:, idx] / norms[idx]))
        if sv[-1] > 1e-9 * sv[0]:
            break
        members = idx[np.abs(Vt[-1]) > 0.05]
        drop = int(members[-1])
        others = [names[i] for i in members if i != drop]
        what = (f"from {others[0]}: it has the same effect" if len(others) == 1 else
                "from " + ", ".join(others) + ": a combination of them has the same effect")
        out[names[drop]] = (f"not separable {what} on every measurement (their axes or points coincide); "
                            "fix one of them or add measurements that separate them")
        observed[drop] = False
    return out


def wls_fit(A: ArrayLike, y: ArrayLike, weights: ArrayLike | None = None, confidence: float = 0.95) -> LinearFit:
    """Weighted least squares ``min sum w_r (y_r - A_r theta)^2`` via the SVD of the equilibrated design.

    Args:
        A: (N, p) design; y: (N,) or (N, b) (b right-hand sides solved at once, e.g. many seeds).
        weights: (N,) row weights ``1 / sigma_r^2`` (default 1).
        confidence: interval level in (0, 1).

    Raises:
        InputError: N <= p, a zero column or a rank-deficient design (names the column index).
    """
    A = np.asarray(A, dtype=float)
    y = np.asarray(y, dtype=float)
    if A.ndim != 2 or y.shape[0] != A.shape[0] or y.ndim not in (1, 2):
        raise ShapeError(f"A must be (N, p) and y (N,) or (N, b); got {A.shape} and {y.shape}")
    if not 0.0 < confidence < 1.0:
        raise InputError(f"confidence must be in (0, 1), got {confidence}")
    N, p = A.shape
    if N <= p:
        raise InputError(f"{N} measured rows for {p} parameters; need more rows than parameters")
    w = np.ones(N) if weights is None else np.asarray(weights, dtype=float)
    sw = np.sqrt(w)
    Aw = A * sw[:, None]
    norms = np.linalg.norm(Aw, axis=0)
    if np.any(norms == 0):
        raise InputError(f"design column {int(np.argmax(norms == 0))} is zero: that parameter is not observed")
    D = 1.0 / norms
    E = Aw * D
    _, s, Vt = np.linalg.svd(_r_factor(E))  # the SVD of the small R of E = Q R: fast for N >> p
    if s[-1] <= s[0] * 1e-13:
        raise InputError(f"the design is rank deficient (condition number {s[0] / max(s[-1], 1e-300):.3g}); "
                         "some parameters cannot be separated")
    yw = y * (sw if y.ndim == 1 else sw[:, None])
    V = Vt.T
    U = (E @ V) / s  # left singular vectors of E
    z = U.T @ yw
    theta = (D[:, None] * V) @ (z / (s if y.ndim == 1 else s[:, None]))
    cov = (D[:, None] * V / s**2) @ (V.T * D[None, :])
    res = y - A @ theta
    rw = res * (sw if y.ndim == 1 else sw[:, None])
    dof = N - p
    s2 = np.sum(rw**2, axis=0) / dof
    d = np.sqrt(np.diag(cov))
    se = d * np.sqrt(s2) if y.ndim == 1 else d[:, None] * np.sqrt(s2)[None, :]
    tq = float(stats.t.ppf(0.5 + confidence / 2, dof))
    return LinearFit(theta=theta, se=se, ci_low=theta - tq * se, ci_high=theta + tq * se, s2=np.asarray(s2),
                     dof=dof, cov_unscaled=cov, residual=res, U=U, singular_values=s, confidence=confidence)



@dataclass(frozen=True)
class Identifiability:
    """Identifiability of a design (measurements, or a planned experiment).

    Attributes:
        condition_number: of the weighted, column-equilibrated design over the observable
            parameters (unit-free; inf if they are still not separable).
        log_det: log det of the information matrix ``A^T W A`` in relative parameters
            (each parameter divided by its nominal value), i.e. the D-criterion.
        rank: numerical rank; n_params: parameters.
        names: parameter names; vif, rel_se (predicted from the nominal values and noise when
            planning), max_load: per parameter.
        poor: names of poorly observed parameters -> reason.
        rule: the thresholds used, in words.
    """

    condition_number: float
    log_det: float
    rank: int
    n_params: int
    names: tuple[str, ...]
    vif: Array
    rel_se: Array
    max_load: Array
    poor: dict[str, str]
    rule: str

    def to_dict(self) -> dict:
        f = lambda x: float(x) if math.isfinite(x) else None  # noqa: E731
        return {"condition_number": f(self.condition_number), "log_det": f(self.log_det), "rank": self.rank,
                "n_params": self.n_params, "rule": self.rule,
                "parameters": [{"name": nm, "vif": f(v), "rel_se": f(r), "max_load": float(ml),
                                "poorly_observed": nm in self.poor, "reason": self.poor.get(nm, "")}
                               for nm, v, r, ml in zip(self.names, self.vif, self.rel_se, self.max_load)]}



def identifiability(A: ArrayLike, weights: ArrayLike | None = None, *, names: Sequence[str],
                    nominal: ArrayLike | None = None, max_load: ArrayLike | None = None,
                    sigma: float | None = None, poor_rel_se: float = 0.05, poor_vif: float = 10.0,
                    rel_se: ArrayLike | None = None, kinds: Sequence[str] | None = None,
                    rotations: bool = False) -> Identifiability:
    """Identifiability report of a stacked design ``A`` (N, p) with row ``weights`` (N,).

    Args:
        names: (p,) parameter names; kinds: ``"joint"``/``"tool"`` per parameter (for the reasons).
        nominal: (p,) nominal parameter values (relative parameters for ``log_det`` and the
            predicted relative SE); default 1.
        max_load: (p,) largest load per parameter (N m for joints), for the reasons.
        sigma: noise level the weights are relative to (predicted SE = sigma * sqrt(cov_jj)).
        rel_se: (p,) relative SE from a fit (overrides the prediction).
        poor_rel_se, poor_vif: thresholds of the rule.
        rotations: whether rotations are measured (for the reasons).
    """
    A = np.asarray(A, dtype=float)
    N, p = A.shape
    names = tuple(names)
    kinds = tuple(kinds) if kinds is not None else ("joint",) * p
    w = np.ones(N) if weights is None else np.asarray(weights, float)
    nom = np.ones(p) if nominal is None else np.abs(np.asarray(nominal, float))
    nom = np.where(nom > 0, nom, 1.0)
    ml = np.full(p, math.nan) if max_load is None else np.asarray(max_load, float)
    Aw = A * np.sqrt(w)[:, None]
    norms = np.linalg.norm(Aw, axis=0)
    scale_ref = float(np.max(norms * nom)) if np.any(norms > 0) else 0.0
    zero = norms * nom <= 1e-9 * max(scale_ref, 1e-300)
    safe = np.where(zero, 1.0, norms)
    s = np.linalg.svd(_r_factor(Aw / safe), compute_uv=False)
    rank = int(np.sum(s > s[0] * 1e-10)) if s.size and s[0] > 0 else 0
    so = np.linalg.svd(_r_factor(Aw[:, ~zero] / safe[~zero]), compute_uv=False) if np.any(~zero) else np.zeros(1)
    cond = float(so[0] / so[-1]) if so[-1] > 0 else math.inf  # over the observable parameters
    M = (Aw * nom).T @ (Aw * nom)
    sign, logdet = np.linalg.slogdet(M)
    logdet = float(logdet) if sign > 0 else -math.inf
    vif = np.full(p, math.inf)
    pred = np.full(p, math.inf)
    ok = ~zero
    inseparable = find_inseparable(Aw / safe, ok, names) if np.any(ok) else {}
    if np.any(ok):
        Mo = (Aw[:, ok] / safe[ok]).T @ (Aw[:, ok] / safe[ok])
        try:
            inv = np.linalg.inv(Mo)
            if np.all(np.isfinite(inv)) and np.linalg.cond(Mo) < 1e14:
                vif[ok] = np.diag(inv)
                covd = np.diag(inv) / safe[ok] ** 2
                pred[ok] = (sigma if sigma is not None else 1.0) * np.sqrt(np.maximum(covd, 0)) / nom[ok]
        except np.linalg.LinAlgError:
            pass
    rs = pred if rel_se is None else np.asarray(rel_se, float)
    poor: dict[str, str] = {}
    corr = None
    if np.any(ok) and np.all(np.isfinite(vif[ok])):
        Mo = (Aw[:, ok] / safe[ok]).T @ (Aw[:, ok] / safe[ok])
        inv = np.linalg.inv(Mo)
        d = np.sqrt(np.diag(inv))
        corr = np.full((p, p), 0.0)
        corr[np.ix_(ok, ok)] = inv / np.outer(d, d)
    finite_ml = ml[np.isfinite(ml) & (np.array(kinds) == "joint")]
    ml_ref = float(np.max(finite_ml)) if finite_ml.size else math.nan
    for j, nm in enumerate(names):
        if nm in inseparable:
            poor[nm] = inseparable[nm]
            continue
        if zero[j]:
            if kinds[j] == "joint" and np.isfinite(ml[j]) and ml_ref > 0 and ml[j] <= 1e-6 * ml_ref:
                poor[nm] = ("not observable: no measurement loads it (|J_j^T F| ~ 0 N m in every measurement: "
                            "every applied wrench passes through its axis, no moment about it); apply moments "
                            "or measure a point off its axis")
            elif kinds[j] == "joint":
                poor[nm] = ("not observable: its deflection does not move the measured point (the point lies on "
                            "its axis)" + ("" if rotations else "; measure rotations (drx dry drz)"))
            else:
                poor[nm] = ("not observable: this tool compliance entry does not move the measured point"
                            + ("" if rotations else " (a rotation at the point; measure drx dry drz)"))
            continue
        why = []
        if np.isfinite(ml[j]) and kinds[j] == "joint" and ml_ref > 0 and ml[j] < 0.05 * ml_ref:
            why.append(f"weakly loaded: largest |tau| {ml[j]:.3g} N m ({ml[j] / ml_ref:.1%} of the largest on "
                       "any joint)")
        if vif[j] > poor_vif and corr is not None:
            c = corr[j].copy()
            c[j] = 0
            o = int(np.argmax(np.abs(c)))
            why.append(f"correlated with {names[o]} (r = {corr[j, o]:+.3f}, VIF {vif[j]:.3g} > {poor_vif:g}): "
                       "the design cannot separate them")
        elif vif[j] > poor_vif:
            why.append(f"VIF {vif[j]:.3g} > {poor_vif:g}")
        if rs[j] > poor_rel_se:
            why.append(f"relative standard error {rs[j]:.1%} > {poor_rel_se:.0%}")
        if why:
            poor[nm] = "; ".join(why)
    rule = (f"poorly observed: zero sensitivity, or relative standard error > {poor_rel_se:.0%}, or variance "
            f"inflation factor > {poor_vif:g}; condition number of the column-equilibrated weighted design")
    return Identifiability(condition_number=cond, log_det=logdet, rank=rank, n_params=p, names=names,
                           vif=vif, rel_se=np.asarray(rs, float), max_load=ml, poor=poor, rule=rule)



def with_inseparable(rep: Identifiability, names: Sequence[str], inseparable: Mapping[str, str]) -> Identifiability:
    """The report over all parameters: the inseparable ones (dropped before the report) added back."""
    pos = {nm: i for i, nm in enumerate(rep.names)}
    full = lambda arr, fill: np.array([arr[pos[nm]] if nm in pos else fill for nm in names])  # noqa: E731
    poor = {nm: (rep.poor.get(nm) or inseparable.get(nm)) for nm in names if nm in rep.poor or nm in inseparable}
    return Identifiability(condition_number=rep.condition_number, log_det=-math.inf, rank=rep.rank,
                           n_params=len(names), names=tuple(names), vif=full(rep.vif, math.inf),
                           rel_se=full(rep.rel_se, math.inf), max_load=full(rep.max_load, math.nan), poor=poor,
                           rule=rep.rule)



def deletion_test(lf: LinearFit, wrow: Array, k: int, m: int) -> tuple[Array, Array]:
    """Per measurement (blocks of k rows): studentised residual sqrt(F_i) and its p-value."""
    e = (lf.residual * np.tile(np.sqrt(wrow), m)).reshape(m, k)
    U = lf.U.reshape(m, k, -1)
    H = U @ np.swapaxes(U, -1, -2)  # (m, k, k) hat blocks
    I = np.eye(k)
    r = np.einsum("mi,mi->m", e, np.linalg.solve(I - H, e[..., None])[..., 0])
    rss = float(lf.s2) * lf.dof
    dof_i = lf.dof - k
    if dof_i <= 0:
        return np.full(m, math.nan), np.ones(m)
    s2_i = np.maximum(rss - r, 1e-300) / dof_i
    F = r / (k * s2_i)
    return np.sqrt(F), stats.f.sf(F, k, dof_i)


@dataclass(frozen=True)
class BlockFit:
    """Weighted least squares with one noise level per block of rows and lower bounds.

    Attributes:
        linear: the unconstrained fit with the final weights (its ``se``, ``cov_unscaled`` and
            ``s2``: the standard errors are ``linear.se``).
        theta: (p,) the bounded estimate (``min sum w_r (y_r - A_r theta)^2`` subject to
            ``theta >= lower``; equal to ``linear.theta`` when no bound is active).
        ci_low, ci_high: (p,) the ``confidence`` interval of the bounded problem: the Student-t
            interval of the unconstrained estimate intersected with the feasible set
            ``[lower, inf)`` (its coverage is the nominal one whenever the truth is feasible),
            widened to contain ``theta`` when a bound elsewhere moved it.
        at_bound: (p,) bool, the lower bound is active (theta equals it).
        sigma: (B,) noise standard deviation of each block, in the unit of its rows (estimated,
            or the given ones times the estimated common scale).
        weights: (N,) final row weights ``1 / sigma_block^2``.
        estimated_blocks: True when every block's level was estimated separately.
    """

    linear: LinearFit
    theta: Array
    ci_low: Array
    ci_high: Array
    at_bound: NDArray[np.bool_]
    sigma: Array
    weights: Array
    estimated_blocks: bool


def block_fit(A: ArrayLike, y: ArrayLike, block: ArrayLike, sigma: ArrayLike, *, estimate_blocks: bool = True,
              lower: ArrayLike | None = None, confidence: float = 0.95, max_iter: int = 100,
              tol: float = 1e-8) -> BlockFit:
    """Weighted least squares whose rows fall in noise blocks (e.g. tracker displacements, m, and
    rotations, rad) of unknown levels, with lower bounds on the parameters.

    Noise levels: with ``estimate_blocks`` each block's variance is estimated by the REML fixed
    point ``sigma_b^2 = sum_{r in b} e_r^2 / sum_{r in b} (1 - h_rr)`` (``e`` the residuals, ``h`` the
    leverages of the weighted design; the denominators add up to N - p), iterated with the weights
    ``1 / sigma_b^2`` to convergence; a single pooled scale with a fixed ratio (``estimate_blocks``
    False: the ratio of ``sigma``) gives wrong standard errors whenever that ratio is wrong, because
    the parameters learn from the blocks in other proportions than the residuals do. Otherwise
    ``sigma`` fixes the ratio and one common scale is estimated from the residuals.

    Bounds: the estimate minimises the weighted sum of squares subject to ``theta >= lower``
    (``scipy.optimize.lsq_linear`` on the equilibrated design); the interval is the one of
    :class:`BlockFit`.

    Args:
        A: (N, p); y: (N,); block: (N,) int block index per row (0 .. B-1); sigma: (B,) prior levels.
        lower: (p,) lower bounds (-inf: none); default none.
    """
    from scipy.optimize import lsq_linear

    A = np.asarray(A, float)
    y = np.asarray(y, float)
    block = np.asarray(block, int)
    sig = np.asarray(sigma, float).copy()
    B = sig.size
    present = np.array([np.any(block == b) for b in range(B)])
    lf = wls_fit(A, y, 1.0 / sig[block] ** 2, confidence)
    if estimate_blocks and B > 1 and np.sum(present) > 1:
        for _ in range(max_iter):
            h = np.sum(lf.U ** 2, axis=1)
            new = sig.copy()
            for b in np.flatnonzero(present):
                rows = block == b
                den = float(np.sum(1.0 - h[rows]))
                if den > 0.5:  # at least half a residual degree of freedom in the block
                    new[b] = math.sqrt(max(float(np.sum(lf.residual[rows] ** 2)) / den, 1e-300))
            change = float(np.max(np.abs(np.log(new[present] / sig[present]))))
            sig = new
            lf = wls_fit(A, y, 1.0 / sig[block] ** 2, confidence)
            if change < tol:
                break
        # fold the (converged: ~1) remaining common scale into the levels
        sig = sig * math.sqrt(float(lf.s2))
        lf = wls_fit(A, y, 1.0 / sig[block] ** 2, confidence)
        est = True
    else:
        sig = sig * math.sqrt(float(lf.s2))
        lf = wls_fit(A, y, 1.0 / sig[block] ** 2, confidence)  # the same fit, weights on the estimated scale
        est = False
    w = 1.0 / sig[block] ** 2
    p = A.shape[1]
    lo = np.full(p, -np.inf) if lower is None else np.asarray(lower, float)
    theta = lf.theta.copy()
    at = np.zeros(p, dtype=bool)
    if np.any(theta < lo):
        sw = np.sqrt(w)
        Aw = A * sw[:, None]
        D = 1.0 / np.linalg.norm(Aw, axis=0)
        sol = lsq_linear(Aw * D, y * sw, bounds=(np.where(np.isfinite(lo), lo / D, -np.inf), np.inf),
                         method="bvls", tol=1e-14)
        theta = sol.x * D
        at = np.isfinite(lo) & (sol.active_mask == -1)
        theta[at] = lo[at]
    cl = np.maximum(lf.ci_low, lo)
    ch = np.maximum(lf.ci_high, lo)
    cl = np.minimum(cl, theta)
    ch = np.maximum(ch, theta)
    return BlockFit(linear=lf, theta=theta, ci_low=cl, ci_high=ch, at_bound=at, sigma=sig, weights=w,
                    estimated_blocks=est)
