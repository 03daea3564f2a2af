"""Validation of stiffness metrics against measured process performance (thesis section 6).

Two parts:

* Tracking error from a drilling log (section 6.6.1): forward kinematics of the desired and the
  actual joint states give the desired and actual TCP (drill tip) poses; the *lateral offset* is
  the distance of the actual TCP from the desired drill axis (the line through the desired TCP
  along its z axis), the *perpendicularity error* is the angle between the actual and the desired
  tool z axes. Axial position and rotation about the drill axis do not affect the hole and are
  ignored. Per hole the 90th percentile is the robust performance measure (the punch-through
  spike is short compared to the sampling period).
* Metric-vs-measurement statistics (section 6.7, table 6.1): Spearman's rank correlation of each
  metric with each performance measure, a seeded percentile-bootstrap confidence interval and the
  p-value (scipy's t-distribution test), overall and per group (e.g. workpiece position), and the
  scatter plots of figures 6.8, 6.9 and F.1 grouped by that column.

Samples are tables (CSV) with metric value columns, or joint configuration columns named by the
robot's joint names, from which every installed metric is computed (:func:`compute_metrics`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import metrics as M
from ..errors import FileFormatError, IncompatibleError, InputError, ShapeError, StiffoptError, suggest
from ..fileio import ensure_dir, save_figure
from ..limits import check
from .joint_logs import _to_float, read_table

__all__ = [
    "TrackingError",
    "Correlation",
    "ValidationResult",
    "lateral_and_perpendicularity",
    "tracking_error",
    "read_drilling_log",
    "read_samples",
    "table_e1",
    "spearman",
    "correlate",
    "compute_metrics",
    "label_columns",
    "validate",
    "plot_validation",
]

Array = NDArray[np.float64]


# ------------------------------------------------------------------------------- tracking error
def lateral_and_perpendicularity(T_base_desired: ArrayLike, T_base_actual: ArrayLike) -> tuple[Array, Array]:
    """Lateral offset from the desired drill axis and perpendicularity error (section 6.6.1).

    Args:
        T_base_desired: (..., 4, 4) desired TCP poses; the drill axis is their z axis through
            their origin.
        T_base_actual: (..., 4, 4) actual TCP poses.

    Returns:
        ``(lateral (...,) m, perpendicularity (...,) rad)``: the distance of the actual TCP point
        from the desired drill axis, and the angle between the actual and desired z axes.
    """
    Td = np.asarray(T_base_desired, dtype=float)
    Ta = np.asarray(T_base_actual, dtype=float)
    if Td.shape[-2:] != (4, 4) or Ta.shape[-2:] != (4, 4):
        raise ShapeError(f"poses must have shape (..., 4, 4), got {Td.shape} and {Ta.shape}")
    z_d = Td[..., :3, 2]
    z_a = Ta[..., :3, 2]
    dp = Ta[..., :3, 3] - Td[..., :3, 3]
    lateral_vec = dp - np.sum(dp * z_d, axis=-1, keepdims=True) * z_d
    lateral = np.linalg.norm(lateral_vec, axis=-1)
    perp = np.arctan2(np.linalg.norm(np.cross(z_d, z_a), axis=-1), np.sum(z_d * z_a, axis=-1))
    return lateral, perp


@dataclass(frozen=True)
class TrackingError:
    """Per-sample controller tracking error and its per-hole percentiles.

    Attributes:
        time: (N,) s; hole: (N,) hole labels (str).
        lateral: (N,) lateral offset of the TCP from the desired drill axis, m.
        perpendicularity: (N,) angle between actual and desired tool z, rad.
        percentile: the per-hole percentile (thesis: 90).
        holes: one dict per hole: ``hole, samples, lateral_p<P>, perpendicularity_p<P>,
            lateral_max, perpendicularity_max`` (m, rad).
    """

    time: Array
    hole: NDArray
    lateral: Array
    perpendicularity: Array
    percentile: float
    holes: list[dict] = field(default_factory=list)


def tracking_error(robot, q_desired: ArrayLike, q_actual: ArrayLike, *, hole: ArrayLike | None = None,
                   time: ArrayLike | None = None, percentile: float = 90.0) -> TrackingError:
    """Tracking error of a drilling log via the robot's FK (thesis section 6.6.1).

    Args:
        robot: :class:`stiffopt.Robot` whose TCP is the drill tip (tool z along the drill).
        q_desired, q_actual: (N, n) desired and actual joint states, rad.
        hole: (N,) hole label per sample (default: one hole ``"all"``).
        time: (N,) s (default sample index).
        percentile: per-hole percentile, in (0, 100].
    """
    qd = np.asarray(q_desired, dtype=float)
    qa = np.asarray(q_actual, dtype=float)
    if qd.shape != qa.shape or qd.ndim != 2:
        raise ShapeError(f"q_desired and q_actual must both have shape (N, {robot.n}), got {qd.shape}, {qa.shape}")
    if not 0 < percentile <= 100:
        raise InputError(f"percentile must be in (0, 100], got {percentile}")
    N = qd.shape[0]
    if N == 0:
        raise InputError("drilling log has no samples")
    qd = robot.check_q(qd, name="q_desired")
    qa = robot.check_q(qa, limits="ignore", name="q_actual")
    lat, perp = lateral_and_perpendicularity(robot.fk(qd, check=False), robot.fk(qa, check=False))
    h = np.full(N, "all", dtype=object) if hole is None else np.asarray(hole, dtype=object)
    if h.shape != (N,):
        raise ShapeError(f"hole must have shape ({N},), got {h.shape}")
    t = np.arange(N, dtype=float) if time is None else np.asarray(time, dtype=float)
    rows = []
    for lab in _unique_in_order(h):
        m = h == lab
        p = f"p{percentile:g}"
        rows.append({"hole": lab, "samples": int(m.sum()),
                     f"lateral_{p}": float(np.percentile(lat[m], percentile)),
                     f"perpendicularity_{p}": float(np.percentile(perp[m], percentile)),
                     "lateral_max": float(lat[m].max()), "perpendicularity_max": float(perp[m].max())})
    return TrackingError(time=t, hole=h, lateral=lat, perpendicularity=perp, percentile=percentile,
                         holes=rows)


def _unique_in_order(a) -> list:
    seen = {}
    for v in a:
        seen.setdefault(v, None)
    return list(seen)


def read_drilling_log(path: str | Path, n: int) -> tuple[Array, NDArray, Array, Array]:
    """Read a drilling log CSV: ``time``, optional ``hole``, ``q_cmd_j`` (desired) and ``q_msr_j``
    (actual) for j = 1..n, rad.

    Returns:
        ``(time (N,), hole (N,) str, q_desired (N, n), q_actual (N, n))``.
    """
    p = Path(path)
    header, body = read_table(p)
    need = ["time"] + [f"q_cmd_{j}" for j in range(1, n + 1)] + [f"q_msr_{j}" for j in range(1, n + 1)]
    missing = [c for c in need if c not in header]
    if missing:
        shown = ", ".join(missing[:8]) + (", ..." if len(missing) > 8 else "")
        raise FileFormatError(f"{p.name}: missing column(s) {shown} (need time, q_cmd_j, q_msr_j for "
                              f"j = 1..{n}, optional hole)")
    data = _to_float(header, body, p.name, need)
    if np.any(~np.isfinite(data)):
        r, c = np.argwhere(~np.isfinite(data))[0]
        raise InputError(f"{p.name}: column {need[c]} is NaN or empty at data row {r + 1}")
    t = data[:, 0]
    if np.any(np.diff(t) <= 0):
        k = int(np.argmax(np.diff(t) <= 0)) + 1
        raise InputError(f"{p.name}: time is not strictly increasing at sample {k}")
    hole = (np.array([r[header.index("hole")].strip() for r in body], dtype=object) if "hole" in header
            else np.full(len(body), "all", dtype=object))
    return t, hole, data[:, 1:n + 1], data[:, n + 1:]


# ------------------------------------------------------------------------------- samples
def read_samples(path: str | Path) -> dict[str, NDArray]:
    """Read a samples CSV: column name -> (N,) float array, or str array for non-numeric columns.

    Empty cells in numeric columns become NaN. Lines starting with ``#`` are comments.
    """
    p = Path(path)
    header, body = read_table(p)
    if not body:
        raise FileFormatError(f"{p.name}: no data rows")
    out: dict[str, NDArray] = {}
    for i, name in enumerate(header):
        cells = [r[i].strip() for r in body]
        try:
            col = np.array([float(c) if c else math.nan for c in cells])
        except ValueError:
            out[name] = np.array(cells, dtype=object)
            continue
        bad = np.flatnonzero(~np.isfinite(col) & np.array([bool(c) for c in cells]))
        if bad.size:  # an empty cell is a missing value; a written "inf" or "nan" is not a measurement
            k = int(bad[0])
            raise InputError(f"{p.name}: column {name!r} row {k + 1} is {cells[k]!r}, not a finite "
                             f"number (leave the cell empty for a missing value)")
        out[name] = col
    return out


def table_e1() -> dict[str, NDArray]:
    """Thesis table E.1: metric values of the 14 drilling configurations (mean over 5 holes).

    Columns: ``workpiece_position``, ``sample_number``, ``tolerance_metric`` (the drilling metric of
    section 6.4), ``axial_compliance`` (unit not legible in the source), ``translational_isometry``,
    ``distance_to_workpiece`` (m). The table has no performance columns (the measured tracking
    errors and hole diameters are only plotted in the thesis), so it is an example of metric values,
    not a validation data set.
    """
    ref = resources.files("stiffopt") / "data" / "table_e1.csv"
    with resources.as_file(ref) as p:
        return read_samples(p)


# ------------------------------------------------------------------------------- statistics
@dataclass(frozen=True)
class Correlation:
    """Spearman rank correlation of a metric with a performance measure.

    Attributes:
        metric, performance: column names; group: the group value, or None for all samples.
        rho: Spearman's rho (nan when flagged); p_value: two-sided, scipy's t-distribution test.
        ci_low, ci_high: percentile-bootstrap confidence interval of rho at ``confidence``.
        n: pairs used (NaN pairs dropped); n_boot: bootstrap resamples with a defined rho.
        flag: None, or why there is no number ("fewer than 3 samples", "constant ...").
    """

    metric: str
    performance: str
    rho: float
    p_value: float
    ci_low: float
    ci_high: float
    n: int
    n_boot: int
    confidence: float
    group: str | None = None
    flag: str | None = None

    def row(self) -> dict:
        f = lambda v: None if not np.isfinite(v) else float(v)  # noqa: E731
        return {"metric": self.metric, "performance": self.performance, "group": self.group,
                "rho": f(self.rho), "p_value": f(self.p_value), "ci_low": f(self.ci_low),
                "ci_high": f(self.ci_high), "confidence": self.confidence, "n": self.n,
                "n_boot": self.n_boot, "flag": self.flag}


def _rank_rows(a: Array) -> Array:
    from scipy.stats import rankdata

    return rankdata(a, axis=-1)


def _pearson_rows(a: Array, b: Array) -> Array:
    a = a - a.mean(axis=-1, keepdims=True)
    b = b - b.mean(axis=-1, keepdims=True)
    den = np.sqrt(np.sum(a * a, axis=-1) * np.sum(b * b, axis=-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, np.sum(a * b, axis=-1) / np.where(den > 0, den, 1.0), np.nan)


def _flagged(metric, performance, n, n_boot, confidence, group, flag) -> Correlation:
    return Correlation(metric, performance, math.nan, math.nan, math.nan, math.nan, n, 0, confidence,
                       group, flag)


def spearman(x: ArrayLike, y: ArrayLike, *, n_boot: int = 2000, confidence: float = 0.95, seed: int = 0,
             metric: str = "x", performance: str = "y", group: str | None = None,
             strict: bool = True) -> Correlation:
    """Spearman's rank correlation with a bootstrap confidence interval and the p-value.

    rho is the Pearson correlation of the (average-tie) ranks; the p-value is scipy's
    (``scipy.stats.spearmanr``, t-distribution with n - 2 degrees of freedom). The interval is the
    percentile bootstrap over ``n_boot`` resamples of the pairs drawn with ``numpy.random.
    default_rng(seed)`` (deterministic); resamples with a constant column are skipped.

    Args:
        x, y: (N,) paired values; pairs with NaN are dropped.
        strict: raise for fewer than 3 pairs or a constant column; otherwise return a flagged
            result (rho nan, ``flag`` says why).

    Raises:
        InputError: (strict) fewer than 3 pairs, constant data, or shape mismatch.
    """
    from scipy.stats import spearmanr

    xv = np.asarray(x, dtype=float).ravel()
    yv = np.asarray(y, dtype=float).ravel()
    if xv.shape != yv.shape:
        raise ShapeError(f"{metric} and {performance} have different lengths ({xv.size} and {yv.size})")
    if not 0 < confidence < 1:
        raise InputError(f"confidence must be in (0, 1), got {confidence}")
    if n_boot < 0:
        raise InputError(f"n_boot must be >= 0, got {n_boot}")
    ok = np.isfinite(xv) & np.isfinite(yv)
    xv, yv = xv[ok], yv[ok]
    n = int(xv.size)
    where = f" in group {group}" if group is not None else ""
    flag = None
    if n < 3:
        flag = f"fewer than 3 samples ({n}) for {metric} vs {performance}{where}"
    elif np.ptp(xv) == 0 or np.ptp(yv) == 0:
        which = metric if np.ptp(xv) == 0 else performance
        flag = f"{which} is constant ({(xv if np.ptp(xv) == 0 else yv)[0]:.6g}) over the {n} samples{where}"
    if flag is not None:
        if strict:
            raise InputError(f"no rank correlation: {flag}")
        return _flagged(metric, performance, n, n_boot, confidence, group, flag)
    rho = float(_pearson_rows(_rank_rows(xv), _rank_rows(yv)))
    p = float(spearmanr(xv, yv).pvalue)
    lo = hi = math.nan
    nb = 0
    if n_boot > 0:
        # refused before the (n_boot, n) resample matrices are allocated (~40 bytes per entry)
        check("bootstrap", n_boot * n, f"bootstrap size ({n_boot} resamples x {n} samples)")
        rng = np.random.default_rng(seed)
        idx = rng.integers(0, n, size=(n_boot, n))
        r = _pearson_rows(_rank_rows(xv[idx]), _rank_rows(yv[idx]))
        r = r[np.isfinite(r)]
        nb = int(r.size)
        if nb:
            a = (1 - confidence) / 2
            lo, hi = (float(v) for v in np.quantile(r, [a, 1 - a]))
    return Correlation(metric, performance, rho, p, lo, hi, n, nb, confidence, group, None)


@dataclass(frozen=True)
class ValidationResult:
    """Correlations of metrics with performance measures, and the data they came from.

    Attributes:
        correlations: overall rows (group None) then per-group rows.
        values: column name -> (N,) values used (metrics, performances, group).
        metrics, performances: column names; group: the group column or None.
        better: metric name -> "lower"/"higher" for computed metrics.
        skipped: metric name -> why it was not computed.
    """

    correlations: list[Correlation]
    values: dict[str, NDArray]
    metrics: list[str]
    performances: list[str]
    group: str | None = None
    better: dict[str, str] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    labels: list[str] = field(default_factory=list)

    def overall(self) -> list[Correlation]:
        return [c for c in self.correlations if c.group is None]

    def get(self, metric: str, performance: str, group: str | None = None) -> Correlation:
        for c in self.correlations:
            if c.metric == metric and c.performance == performance and c.group == group:
                return c
        raise KeyError((metric, performance, group))

    def to_dict(self) -> dict:
        return {"metrics": self.metrics, "performances": self.performances, "group": self.group,
                "labels": self.labels,
                "samples": int(len(next(iter(self.values.values())))) if self.values else 0,
                "better": self.better, "skipped": self.skipped,
                "correlations": [c.row() for c in self.correlations]}


def correlate(values: Mapping[str, ArrayLike], metrics: Sequence[str], performances: Sequence[str], *,
              group: str | None = None, n_boot: int = 2000, confidence: float = 0.95, seed: int = 0
              ) -> list[Correlation]:
    """Spearman correlation of every metric with every performance measure (table 6.1).

    Overall rows first, then one row per group value (when ``group`` is given); groups with fewer
    than 3 samples or constant data give flagged rows rather than numbers. Fewer than 3 samples
    overall is an error.
    """
    for c in list(metrics) + list(performances) + ([group] if group else []):
        if c not in values:
            raise InputError(f"unknown column {c!r} (columns: {', '.join(values)})")
    N = len(np.asarray(values[performances[0]]))
    if N < 3:
        raise InputError(f"{N} sample(s); a rank correlation needs at least 3")
    out = []
    groups = [None]
    gv = None
    if group:
        gv = np.asarray([_label(v) for v in values[group]], dtype=object)
        groups += _unique_in_order(gv)
    for g in groups:
        m = np.ones(N, dtype=bool) if g is None else (gv == g)
        for met in metrics:
            for perf in performances:
                out.append(spearman(np.asarray(values[met], dtype=float)[m],
                                    np.asarray(values[perf], dtype=float)[m], n_boot=n_boot,
                                    confidence=confidence, seed=seed, metric=met, performance=perf,
                                    group=g, strict=False))
    return out


def _label(v) -> str:
    if isinstance(v, (float, np.floating)) and float(v).is_integer():
        return str(int(v))
    return str(v)


def compute_metrics(robot, q: ArrayLike, process, names: Sequence[str] | None = None
                    ) -> tuple[dict[str, Array], dict[str, str], dict[str, str]]:
    """Every installed scalar metric (``stiffopt.metrics``) for each configuration.

    Args:
        robot: :class:`stiffopt.Robot` (its TCP is where the process acts).
        q: (N, n) joint configurations, rad (checked against the joint limits).
        process: :class:`stiffopt.process.Process`.
        names: metric names (default ``metrics.metric_names()``).

    Returns:
        ``(values {name: (N,)}, better {name: "lower"|"higher"}, skipped {name: reason})``:
        metrics that are incompatible with the process or not scalar (report-only) are skipped.
    """
    qv = robot.check_q(np.asarray(q, dtype=float), name="joint configuration")
    if qv.ndim != 2:
        raise ShapeError(f"q must have shape (N, {robot.n}), got {qv.shape}")
    values, better, skipped = {}, {}, {}
    for name in (names if names is not None else M.metric_names()):
        try:
            m = M.get_metric(name)
        except StiffoptError as exc:  # e.g. a metric that needs parameters
            skipped[name] = f"not computed with default parameters: {exc}"
            continue
        try:
            m.check_compatible(robot, process)
            v = np.asarray(m.evaluate(robot, qv, process), dtype=float)
        except IncompatibleError as exc:
            skipped[name] = f"incompatible: {exc}"
            continue
        except StiffoptError as exc:
            skipped[name] = f"{type(exc).__name__}: {exc}"
            continue
        if v.shape != (qv.shape[0],):
            skipped[name] = f"not a scalar metric (value shape {v.shape[1:]}, report only)"
            continue
        values[name] = v
        better[name] = str(getattr(m, "better", "lower"))
    return values, better, skipped


#: column names that identify samples rather than measure them (whole words of a snake_case name)
_LABEL_WORDS = {"id", "ids", "number", "no", "num", "nr", "index", "idx", "label", "position", "wpp",
                "sample", "hole", "group", "blank", "seq", "sequence", "name", "order"}


def label_columns(values: Mapping[str, ArrayLike], declared: Sequence[str] = ()) -> list[str]:
    """The label columns of a samples table: ``declared`` ones, non-numeric ones, and integer-valued
    columns whose name says they identify a sample (a word such as ``id``, ``number``, ``position``,
    ``sample``, ``hole``: e.g. table E.1's ``workpiece_position`` and ``sample_number``, the
    blank's ID). Labels group or identify samples; they are never ranked as metrics."""
    out = []
    for c, v in values.items():
        a = np.asarray(v)
        if c in declared or a.dtype == object:
            out.append(c)
            continue
        words = set(re.split(r"[^a-z0-9]+", c.lower()))
        f = a.astype(float)
        fin = f[np.isfinite(f)]
        if words & _LABEL_WORDS and fin.size and np.all(fin == np.round(fin)):
            out.append(c)
    return out


def validate(samples: Mapping[str, ArrayLike] | str | Path, performance: Sequence[str] | str, *,
             group: str | None = None, metrics: Sequence[str] | None = None,
             exclude: Sequence[str] = (), robot=None, process=None, n_boot: int = 2000,
             confidence: float = 0.95, seed: int = 0, labels: Sequence[str] = ()) -> ValidationResult:
    """Correlate metric values with measured performance (thesis section 6.7, table 6.1).

    Columns have roles: performances (given), the group (given), labels (``labels`` given, or
    inferred by :func:`label_columns`: identifiers such as a workpiece position or a blank's
    number), joint columns, and metrics. Metric columns are ``metrics`` if given, else every
    numeric column that is not a performance, group, label or joint column (nor in ``exclude``):
    a label is never ranked as a metric. When the samples hold a column for every joint of
    ``robot`` (named by ``robot.joint_names``) and a ``process`` is given, every installed metric
    is computed for each configuration and added (a column already in the samples wins).

    Args:
        samples: column name -> (N,) values, or a CSV file (:func:`read_samples`).
        performance: one or more performance columns (e.g. tracking error, hole diameter).
        group: column to group by (e.g. workpiece position): per-group rows and plot markers.
    """
    vals = dict(read_samples(samples) if isinstance(samples, (str, Path)) else samples)
    perfs = [performance] if isinstance(performance, str) else list(performance)
    if not perfs:
        raise InputError("give at least one performance column")
    cols = list(vals)
    for c in perfs + ([group] if group else []) + list(metrics or []):
        if c not in vals:
            raise InputError(suggest("column", c, cols))
    for c in perfs:
        if np.asarray(vals[c]).dtype == object:
            raise InputError(f"performance column {c!r} is not numeric")
    joint_cols = list(robot.joint_names) if robot is not None else []
    has_q = bool(joint_cols) and all(c in vals for c in joint_cols)
    better: dict[str, str] = {}
    skipped: dict[str, str] = {}
    if has_q and process is not None:
        q = np.column_stack([np.asarray(vals[c], dtype=float) for c in joint_cols])
        computed, better, skipped = compute_metrics(robot, q, process)
        for k, v in computed.items():
            if k in vals:
                skipped[k] = "column already in the samples (kept)"
                better.pop(k, None)
            else:
                vals[k] = v
    for c in labels:
        if c not in vals:
            raise InputError(suggest("label column", c, cols))
    labs = [c for c in label_columns(vals, labels) if c not in perfs and c not in (metrics or [])]
    if metrics is not None:
        mets = list(metrics)
    else:
        skip = set(perfs) | {group} | set(joint_cols) | set(exclude) | set(labs)
        mets = [c for c in vals if c not in skip and np.asarray(vals[c]).dtype != object]
    if not mets:
        if has_q:
            raise InputError("samples have joint columns but no metric columns; give a process to "
                             "compute every installed metric")
        raise InputError(f"no metric columns (columns: {', '.join(cols)}); give metric value columns "
                         f"or joint columns with a process")
    for c in mets:
        if np.asarray(vals[c]).dtype == object:
            raise InputError(f"metric column {c!r} is not numeric")
    corr = correlate(vals, mets, perfs, group=group, n_boot=n_boot, confidence=confidence, seed=seed)
    keep = {c: np.asarray(vals[c]) for c in mets + perfs + ([group] if group else [])}
    return ValidationResult(corr, keep, mets, perfs, group, better, skipped, labs)


# ------------------------------------------------------------------------------- figures
_MARKERS = "osD^v<>pPX*h"


def _spans_decades(v: Array) -> bool:
    v = v[np.isfinite(v)]
    return v.size > 0 and np.all(v > 0) and v.max() / v.min() > 10.0


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "col"


def _scatter(ax, x, y, groups, group_name):
    if groups is None:
        ax.plot(x, y, "o", ms=4, color="C0")
    else:
        for k, g in enumerate(_unique_in_order(groups)):
            m = groups == g
            ax.plot(x[m], y[m], _MARKERS[k % len(_MARKERS)], ms=5, color=f"C{k % 10}", label=f"{group_name} {g}")
    if _spans_decades(x):
        ax.set_xscale("log")
    if _spans_decades(y):
        ax.set_yscale("log")
    ax.grid(True, alpha=0.3, which="both")


def plot_validation(result: ValidationResult, directory: str | Path, *,
                    formats: Sequence[str] = ("png", "svg")) -> list[Path]:
    """Figures 6.8/6.9 (one metric vs one performance measure per file) and F.1 (the grid).

    Markers are grouped by ``result.group`` (e.g. workpiece position, "WPP"); an axis is
    logarithmic when its (positive) data spans more than a decade. Files:
    ``<metric>_vs_<performance>.<fmt>`` and ``metrics_vs_performance.<fmt>``.
    """
    from matplotlib.figure import Figure


    d = ensure_dir(directory, "--plots folder")  # a file or a link there is refused
    groups = (np.asarray([_label(v) for v in result.values[result.group]], dtype=object)
              if result.group else None)
    files: list[Path] = []

    def save(fig, stem):
        for fmt in formats:
            p = d / f"{stem}.{fmt}"
            save_figure(fig, p, dpi=110, owned=True)
            files.append(p)

    def label(c: Correlation) -> str:
        return "no correlation: " + c.flag if c.flag else f"Spearman rho = {c.rho:.2f} (p = {c.p_value:.2g})"

    for met in result.metrics:
        for perf in result.performances:
            x = np.asarray(result.values[met], dtype=float)
            y = np.asarray(result.values[perf], dtype=float)
            fig = Figure(figsize=(5.2, 4.0), layout="constrained")
            ax = fig.add_subplot(1, 1, 1)
            _scatter(ax, x, y, groups, result.group)
            ax.set_xlabel(met)
            ax.set_ylabel(perf)
            ax.set_title(label(result.get(met, perf)), fontsize=9)
            if groups is not None:
                ax.legend(fontsize=7)
            save(fig, f"{_safe(met)}_vs_{_safe(perf)}")
    nr, nc = len(result.metrics), len(result.performances)
    fig = Figure(figsize=(3.6 * nc + 1.5, 2.8 * nr), layout="constrained")
    for i, met in enumerate(result.metrics):
        for k, perf in enumerate(result.performances):
            ax = fig.add_subplot(nr, nc, i * nc + k + 1)
            _scatter(ax, np.asarray(result.values[met], float), np.asarray(result.values[perf], float),
                     groups, result.group)
            ax.set_xlabel(met, fontsize=8)
            ax.set_ylabel(perf, fontsize=8)
            ax.set_title(label(result.get(met, perf)), fontsize=7)
    if groups is not None:
        h, lab = fig.axes[0].get_legend_handles_labels()
        fig.legend(h, lab, loc="outside right upper", fontsize=7)
    save(fig, "metrics_vs_performance")
    return files
