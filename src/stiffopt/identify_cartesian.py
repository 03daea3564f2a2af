"""Joint (and tool) compliance identification from tracker measurements (thesis eq. 2.4, 2.5, A.38).

A tracker measurement ``i`` is a configuration ``q_i`` (rad), a wrench ``F_i = [Fx Fy Fz Mx My Mz]``
applied at the *measured point* P (N, N m, base axes) and the measured small displacement of P
under that wrench, ``[dx dy dz]`` (m, base axes) and optionally ``[drx dry drz]`` (rad, base axes).
P is fixed in the tip (flange) frame: ``T_tip_point`` (the ``--tool`` of the command).

Model (VJM, eq. 2.4/2.5, with an optional tool compliance in series, appendix A.2.1 / A.38)::

    dX_i = J_i diag(c) J_i^T F_i  +  H_i C_t H_i^T F_i,        H_i = blkdiag(R_i, R_i)

``J_i`` (6, n) is the geometric Jacobian at P in base axes, ``c`` (n,) the joint compliances
(rad/(N m)), ``R_i = R_base_tip(q_i)`` and ``C_t`` (6, 6) the tool compliance at P in tip axes
(m/N, 1/N, rad/(N m)). The model is *linear in the parameters*: with ``tau_i = J_i^T F_i`` the
column of joint ``j`` is ``J_i[:, j] tau_ij`` and the column of tool entry ``(a, b)`` is
``H_i[:, a] G_ib + H_i[:, b] G_ia`` (``G_i = H_i^T F_i``, the wrench in tip axes). So

    y = A theta + noise,     theta = [c_1 .. c_n, tool entries]

is solved by weighted least squares (rows weighted by ``1/sigma_d`` for displacements and
``1/sigma_r`` for rotations; only their ratio matters for the estimate, the overall noise level is
estimated from the residuals). Standard errors ``s sqrt(diag((A^T W A)^-1))`` with ``s^2 = RSS /
(N - p)``; confidence intervals from Student's t with ``N - p`` degrees of freedom.

Outliers: for each measurement the block of its k residual rows is tested with the deletion
statistic ``F_i = e_i^T (I - H_ii)^-1 e_i / (k s_(i)^2)`` (``H_ii`` the k x k block of the hat
matrix, ``s_(i)`` the noise level fitted without measurement i), which is F(k, N - p - k)
distributed for a good measurement. **Rule: a measurement is an outlier when its p-value is below
``alpha / m`` (Bonferroni over the m measurements, alpha = 0.05).** ``sqrt(F_i)`` is reported as its
studentised residual (for k = 1 it is the externally studentised residual).

Identifiability: the condition number of the column-equilibrated weighted design ``A W^1/2 D``
(D makes every column unit length, so the number is free of the parameters' units); per parameter
its relative standard error, its variance inflation factor (VIF, from its correlation with the
other parameters), the largest torque/load it saw, and a reason when it is poorly observed
(relative standard error above ``poor_rel_se`` or VIF above ``poor_vif``). Parameters with no
sensitivity at all (a zero column: e.g. the last joint when every force passes through its axis and
no moment is applied) are not estimated: they are reported ``identified = False`` with the reason.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from .errors import FileFormatError, InputError, ShapeError
from .geometry import pose

if TYPE_CHECKING:
    from .robot import Robot

__all__ = [
    "TrackerMeasurements",
    "read_measurements",
    "write_measurements",
    "ToolCompliance",
    "parameter_names",
    "design_matrix",
    "LinearFit",
    "wls_fit",
    "ParameterEstimate",
    "Identifiability",
    "identifiability",
    "CartesianIdentification",
    "identify_cartesian",
    "plot_cartesian_identification",
    "WRENCH_COLUMNS",
    "DISPLACEMENT_COLUMNS",
    "ROTATION_COLUMNS",
]

Array = NDArray[np.float64]
ToolCompliance = Literal["none", "diagonal", "full"]

WRENCH_COLUMNS = ("fx", "fy", "fz", "mx", "my", "mz")
DISPLACEMENT_COLUMNS = ("dx", "dy", "dz")
ROTATION_COLUMNS = ("drx", "dry", "drz")
_AXES = ("x", "y", "z", "rx", "ry", "rz")
_Q = re.compile(r"^q_(\d+)$")


# ---------------------------------------------------------------------------------------- data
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
    from .identify import _to_float, read_table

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
    from .fileio import replacing

    with replacing(path, "w") as fh:  # atomic; a link at the name is replaced, never followed
        np.savetxt(fh, np.hstack(parts), delimiter=",", header=",".join(cols), comments="", fmt="%.12g")


# ---------------------------------------------------------------------------------------- model
def _tool_pairs(tool_compliance: ToolCompliance) -> list[tuple[int, int]]:
    if tool_compliance == "none":
        return []
    if tool_compliance == "diagonal":
        return [(a, a) for a in range(6)]
    if tool_compliance == "full":
        return [(a, b) for a in range(6) for b in range(a, 6)]
    raise InputError(f"tool_compliance must be 'none', 'diagonal' or 'full', got {tool_compliance!r}")


def _tool_unit(a: int, b: int) -> str:
    lin = (a < 3) + (b < 3)
    return {2: "m/N", 1: "1/N", 0: "rad/(N m)"}[lin]


def parameter_names(robot: "Robot", tool_compliance: ToolCompliance = "none") -> list[tuple[str, str, str]]:
    """``(name, kind, unit)`` of the identified parameters, in the column order of :func:`design_matrix`.

    Joint compliances carry the joint names (kind ``"joint"``, rad/(N m)); tool entries are
    ``tool_<a>_<b>`` with a, b in x, y, z, rx, ry, rz (kind ``"tool"``, tip axes, at the point).
    """
    out = [(nm, "joint", "rad/(N m)") for nm in robot.joint_names]
    out += [(f"tool_{_AXES[a]}_{_AXES[b]}", "tool", _tool_unit(a, b)) for a, b in _tool_pairs(tool_compliance)]
    return out


def _point_robot(robot: "Robot", T_tip_point: ArrayLike | None) -> "Robot":
    return robot if T_tip_point is None else robot.with_tool(T_tip_point)


def design_matrix(robot: "Robot", q: ArrayLike, wrench: ArrayLike, *, T_tip_point: ArrayLike | None = None,
                  tool_compliance: ToolCompliance = "none", rotations: bool = False) -> Array:
    """The linear model ``dX_i = A_i theta`` of the module docstring, batched.

    Args:
        robot: the robot (its kinematics; its compliances are not used).
        q: (..., n) rad; wrench: (..., 6) at the measured point, base axes, N and N m.
        T_tip_point: (4, 4) measured point in the tip (flange) frame; default ``robot.T_tip_tcp``.
        tool_compliance: extra tool-compliance parameters (``"none"``, ``"diagonal"``: 6, ``"full"``:
            the 21 entries of a symmetric 6x6), at the point in tip axes.
        rotations: include the three rotation rows (rad) after the three displacement rows (m).

    Returns:
        A: (..., k, p) with k = 3 (or 6) rows and p parameters (:func:`parameter_names`);
        units: m (rad) per unit of each parameter.
    """
    r = _point_robot(robot, T_tip_point)
    q = r.check_q(q, limits="ignore")
    F = np.asarray(wrench, dtype=float)
    if F.shape[-1:] != (6,):
        raise ShapeError(f"wrench must have shape (..., 6) [Fx Fy Fz Mx My Mz], got {F.shape}")
    T, J = r.fk_and_jacobian(q, check=False)
    k = 6 if rotations else 3
    tau = np.einsum("...rj,...r->...j", J, F)  # (..., n) joint torques, N m
    cols = [J[..., :k, :] * tau[..., None, :]]
    pairs = _tool_pairs(tool_compliance)
    if pairs:
        R = (T @ np.linalg.inv(r.T_tip_tcp))[..., :3, :3]  # R_base_tip
        H = np.zeros(R.shape[:-2] + (6, 6))
        H[..., :3, :3] = R
        H[..., 3:, 3:] = R
        G = np.einsum("...ra,...r->...a", H, F)  # wrench in tip axes
        tc = []
        for a, b in pairs:
            c = H[..., :k, a] * G[..., b, None]
            if a != b:
                c = c + H[..., :k, b] * G[..., a, None]
            tc.append(c)
        cols.append(np.stack(tc, axis=-1))
    return np.concatenate(cols, axis=-1)


# ---------------------------------------------------------------------------------------- fit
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
    U, s, Vt = np.linalg.svd(Aw * D, full_matrices=False)
    if s[-1] <= s[0] * 1e-13:
        raise InputError(f"the design is rank deficient (condition number {s[0] / max(s[-1], 1e-300):.3g}); "
                         "some parameters cannot be separated")
    yw = y * (sw if y.ndim == 1 else sw[:, None])
    V = Vt.T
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


# ---------------------------------------------------------------------------------------- results
@dataclass(frozen=True)
class ParameterEstimate:
    """One identified parameter.

    Attributes:
        name, kind (``"joint"`` or ``"tool"``), unit.
        value: estimate (nan when not identified); se: standard error; ci_low/ci_high: interval.
        identified: False when the parameter had no sensitivity and was not estimated.
        poorly_observed: relative SE above the threshold, VIF above the threshold, or not identified.
        reason: why it is poorly observed ("" otherwise).
        rel_se: se / |value|; vif: variance inflation factor (1 = uncorrelated with the others).
        max_load: largest load it saw: |tau_j| (N m) for joints, |wrench entry| (N or N m) for tool.
    """

    name: str
    kind: str
    unit: str
    value: float
    se: float
    ci_low: float
    ci_high: float
    identified: bool
    poorly_observed: bool
    reason: str
    rel_se: float
    vif: float
    max_load: float

    def row(self, confidence: float = 0.95) -> dict:
        """JSON-ready (SI units); joints use the key ``joint`` and ``compliance``."""
        f = lambda x: x if math.isfinite(x) else None  # noqa: E731
        d = {"joint" if self.kind == "joint" else "parameter": self.name, "kind": self.kind, "unit": self.unit,
             "compliance" if self.kind == "joint" else "value": f(self.value), "se": f(self.se),
             "ci_low": f(self.ci_low), "ci_high": f(self.ci_high), "confidence": confidence,
             "identified": self.identified, "poorly_observed": self.poorly_observed, "reason": self.reason,
             "rel_se": f(self.rel_se), "vif": f(self.vif), "max_load": self.max_load}
        return d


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


def _max_loads(robot: "Robot", q: Array, wrench: Array, T_tip_point, tool_compliance) -> Array:
    r = _point_robot(robot, T_tip_point)
    T, J = r.fk_and_jacobian(r.check_q(q, limits="ignore"), check=False)
    tau = np.abs(np.einsum("...rj,...r->...j", J, wrench)).max(axis=0)
    pairs = _tool_pairs(tool_compliance)
    if not pairs:
        return tau
    R = (T @ np.linalg.inv(r.T_tip_tcp))[..., :3, :3]
    G = np.concatenate([np.einsum("...ra,...r->...a", R, wrench[..., :3]),
                        np.einsum("...ra,...r->...a", R, wrench[..., 3:])], axis=-1)
    Gm = np.abs(G).max(axis=0)
    return np.concatenate([tau, [max(Gm[a], Gm[b]) for a, b in pairs]])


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
    s = np.linalg.svd(Aw / safe, compute_uv=False)
    rank = int(np.sum(s > s[0] * 1e-10)) if s.size and s[0] > 0 else 0
    so = np.linalg.svd(Aw[:, ~zero] / safe[~zero], compute_uv=False) if np.any(~zero) else np.zeros(1)
    cond = float(so[0] / so[-1]) if so[-1] > 0 else math.inf  # over the observable parameters
    M = (Aw * nom).T @ (Aw * nom)
    sign, logdet = np.linalg.slogdet(M)
    logdet = float(logdet) if sign > 0 else -math.inf
    vif = np.full(p, math.inf)
    pred = np.full(p, math.inf)
    ok = ~zero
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


@dataclass(frozen=True)
class CartesianIdentification:
    """Result of :func:`identify_cartesian`.

    Attributes:
        parameters: one :class:`ParameterEstimate` per parameter (joints first, then tool entries).
        joint_names: the robot's joints; robot: its name; source: the measurement file.
        residual: (m, k) residuals ``measured - predicted`` at the measured point, base axes, m / rad.
        statistic: (m,) studentised residual per measurement (``sqrt`` of the deletion F statistic).
        p_value: (m,) of that statistic; outlier: (m,) bool by the Bonferroni rule (module docstring).
        used: (m,) bool, measurements used in the final fit (all, unless outliers were dropped).
        sigma_displacement, sigma_rotation: estimated noise level of the displacement rows (m) and
            of the rotation rows (rad; None without rotations).
        dof: degrees of freedom; confidence: interval level; condition_number: see the module.
        identifiability: the report; T_tip_point: (4, 4) the measured point in the tip frame.
        tool_compliance: ``"none"``, ``"diagonal"`` or ``"full"``.
        notes: warnings about the fit (e.g. residuals far above the assumed noise).
    """

    parameters: tuple[ParameterEstimate, ...]
    joint_names: tuple[str, ...]
    robot: str
    source: str
    residual: Array = field(repr=False)
    statistic: Array = field(repr=False)
    p_value: Array = field(repr=False)
    outlier: NDArray[np.bool_] = field(repr=False)
    used: NDArray[np.bool_] = field(repr=False)
    sigma_displacement: float
    sigma_rotation: float | None
    dof: int
    confidence: float
    identifiability: Identifiability
    T_tip_point: Array = field(repr=False)
    tool_compliance: str = "none"
    outlier_alpha: float = 0.05
    notes: tuple[str, ...] = ()

    @property
    def joints(self) -> tuple[ParameterEstimate, ...]:
        return tuple(p for p in self.parameters if p.kind == "joint")

    @property
    def compliance(self) -> Array:
        """(n,) joint compliances, rad/(N m), nan where not identified."""
        return np.array([p.value for p in self.joints])

    @property
    def tool_matrix(self) -> Array | None:
        """(6, 6) identified tool compliance at the point, tip axes (nan where not identified), or None."""
        if self.tool_compliance == "none":
            return None
        C = np.zeros((6, 6))
        for (a, b), p in zip(_tool_pairs(self.tool_compliance), [p for p in self.parameters if p.kind == "tool"]):
            C[a, b] = C[b, a] = p.value
        return C

    @property
    def outliers(self) -> list[int]:
        """0-based indices of the measurements flagged as outliers."""
        return [int(i) for i in np.flatnonzero(self.outlier)]

    def compliance_map(self, fill: Mapping[str, float] | None = None) -> dict[str, float]:
        """joint name -> compliance (rad/(N m)); ``fill`` supplies joints that were not identified.

        Raises:
            InputError: a joint was not identified (or is <= 0) and has no fill value.
        """
        out = {}
        for p in self.joints:
            if p.identified and p.value > 0:
                out[p.name] = float(p.value)
            elif fill is not None and p.name in fill:
                out[p.name] = float(fill[p.name])
            else:
                why = p.reason or f"estimate {p.value:.3g} <= 0"
                raise InputError(f"joint {p.name} has no usable compliance ({why}); change the measurements "
                                 "or fill it from the model (--fill-from-robot)")
        return out

    def rows(self) -> list[dict]:
        """JSON rows: per joint ``joint``, ``compliance``, ``ci_low``, ``ci_high`` (+ se, reasons ...)."""
        return [p.row(self.confidence) for p in self.parameters]

    def to_dict(self) -> dict:
        """Everything JSON-ready (SI units; residuals at the measured point, base axes)."""
        return {
            "robot": self.robot, "source": self.source, "confidence": self.confidence,
            "tool_compliance": self.tool_compliance,
            "measured_point_in_tip": self.T_tip_point[:3, 3].tolist(),
            "sigma_displacement_m": self.sigma_displacement, "sigma_rotation_rad": self.sigma_rotation,
            "dof": self.dof, "parameters": self.rows(), "notes": list(self.notes),
            "identifiability": self.identifiability.to_dict(),
            "outlier_rule": (f"p-value of the deletion F statistic < {self.outlier_alpha:g} / m (Bonferroni over "
                             f"{self.outlier.size} measurements)"),
            "measurements": [{"index": i + 1, "residual": self.residual[i].tolist(),
                              "studentised": float(self.statistic[i]), "p_value": float(self.p_value[i]),
                              "outlier": bool(self.outlier[i]), "used": bool(self.used[i])}
                             for i in range(self.residual.shape[0])],
        }

    def write(self, path: str | Path, fill: Mapping[str, float] | None = None) -> None:
        """Write a compliance YAML file that ``load_robot(..., joint_compliance=path)`` and robot configs
        (``joint_compliance: file``) read; the intervals and tool compliance are extra keys."""
        from .robot import write_compliance_file

        cmap = self.compliance_map(fill)
        meta: dict = {"robot": self.robot,
                      "source": f"stiffopt identify-cartesian {self.source} (weighted least squares, VJM eq. 2.4)"}
        meta["confidence"] = self.confidence
        meta["ci"] = {p.name: [float(p.ci_low), float(p.ci_high)] for p in self.joints if p.identified}
        meta["standard_error"] = {p.name: float(p.se) for p in self.joints if p.identified}
        filled = [p.name for p in self.joints if not (p.identified and p.value > 0)]
        if filled:
            meta["filled_from_model"] = filled
        if self.tool_compliance != "none":
            C = self.tool_matrix
            meta["tool_compliance"] = {
                "point_in_tip_m": self.T_tip_point[:3, 3].tolist(), "axes": "tip",
                "units": "m/N (linear-linear), 1/N (coupling), rad/(N m) (angular-angular)",
                "matrix": [[None if not math.isfinite(v) else float(v) for v in row] for row in C]}
        write_compliance_file(path, cmap, **meta)


def identify_cartesian(
    robot: "Robot",
    measurements: TrackerMeasurements | str | Path,
    *,
    T_tip_point: ArrayLike | None = None,
    tool_compliance: ToolCompliance = "none",
    sigma_displacement: float = 5e-6,
    sigma_rotation: float = 2e-5,
    confidence: float = 0.95,
    outlier_alpha: float = 0.05,
    drop_outliers: bool = False,
    poor_rel_se: float = 0.05,
    poor_vif: float = 10.0,
) -> CartesianIdentification:
    """Identify joint (and tool) compliances from tracker measurements by weighted least squares.

    Args:
        robot: the robot (kinematics; its compliances are the nominal values of the report).
        measurements: :class:`TrackerMeasurements` or a CSV file (:func:`read_measurements`).
        T_tip_point: (4, 4) the measured point in the tip (flange) frame; default ``robot.T_tip_tcp``.
        tool_compliance: also identify a tool compliance at the point (``"diagonal"`` or ``"full"``).
        sigma_displacement, sigma_rotation: prior noise levels, m and rad; they set the relative
            weight of displacement and rotation rows (the overall level is estimated).
        confidence: level of the intervals.
        outlier_alpha: family-wise level of the outlier test (Bonferroni, module docstring).
        drop_outliers: refit once without the flagged measurements.
        poor_rel_se, poor_vif: thresholds of the identifiability rule.

    Raises:
        InputError: fewer measured rows than parameters, joint count mismatch, bad sigma.
    """
    meas = measurements if isinstance(measurements, TrackerMeasurements) else read_measurements(measurements, robot.n)
    if meas.n != robot.n:
        raise InputError(f"{meas.source} has {meas.n} joint columns but robot {robot.name} has {robot.n} joints")
    for nm, v in (("sigma_displacement", sigma_displacement), ("sigma_rotation", sigma_rotation)):
        if not (np.isfinite(v) and v > 0):
            raise InputError(f"{nm} must be > 0, got {v!r}")
    if not 0.0 < outlier_alpha < 1.0:
        raise InputError(f"outlier_alpha must be in (0, 1), got {outlier_alpha}")
    T_pt = robot.T_tip_tcp if T_tip_point is None else np.asarray(T_tip_point, float)
    rot = meas.has_rotation
    info = parameter_names(robot, tool_compliance)
    names = [i[0] for i in info]
    kinds = [i[1] for i in info]
    units = [i[2] for i in info]
    k = 6 if rot else 3
    A3 = design_matrix(robot, meas.q, meas.wrench, T_tip_point=T_pt, tool_compliance=tool_compliance, rotations=rot)
    y3 = meas.observations()
    wrow = np.array([1 / sigma_displacement**2] * 3 + [1 / sigma_rotation**2] * (k - 3))
    max_load = _max_loads(robot, meas.q, meas.wrench, T_pt, tool_compliance)
    nominal = np.concatenate([np.where(robot.joint_compliance > 0, robot.joint_compliance, 1e-4),
                              np.full(len(names) - robot.n, 1e-7)])
    used = np.ones(meas.m, dtype=bool)

    def fit(mask):
        A = A3[mask].reshape(-1, A3.shape[-1])
        y = y3[mask].reshape(-1)
        w = np.tile(wrow, int(mask.sum()))
        norms = np.linalg.norm(A * np.sqrt(w)[:, None], axis=0)
        ref = float(np.max(norms * nominal))
        obs = norms * nominal > 1e-9 * ref
        if A.shape[0] <= int(obs.sum()):
            raise InputError(f"{meas.source}: {A.shape[0]} measured rows for {int(obs.sum())} parameters; "
                             "need more measurements")
        return A, y, w, obs, wls_fit(A[:, obs], y, w, confidence)

    A, y, w, obs, lf = fit(used)
    stat, pval = _deletion_test(lf, wrow, k, int(used.sum()))
    out_mask = np.zeros(meas.m, dtype=bool)
    out_mask[np.flatnonzero(used)] = pval < outlier_alpha / meas.m
    if drop_outliers and out_mask.any():
        used = ~out_mask
        A, y, w, obs, lf = fit(used)
    # full residuals (all measurements) from the final estimate
    theta = np.zeros(len(names))
    theta[obs] = lf.theta
    residual = y3 - np.einsum("mkp,p->mk", A3, theta)
    stat_all = np.full(meas.m, math.nan)
    p_all = np.full(meas.m, math.nan)
    st, pv = _deletion_test(lf, wrow, k, int(used.sum()))
    stat_all[used], p_all[used] = st, pv
    if not used.all():  # dropped ones: prediction-error statistic against the final fit
        cov = lf.s2 * lf.cov_unscaled
        for i, idx in enumerate(np.flatnonzero(~used)):
            Ai = A3[idx][:, obs] * np.sqrt(wrow)[:, None]
            S = np.eye(k) * lf.s2 + Ai @ cov @ Ai.T
            e = residual[idx] * np.sqrt(wrow)
            F = float(e @ np.linalg.solve(S, e)) / k
            stat_all[idx] = math.sqrt(F)
            p_all[idx] = float(stats.f.sf(F, k, lf.dof))
    rel_se = np.full(len(names), math.inf)
    rel_se[obs] = lf.se / np.maximum(np.abs(lf.theta), 1e-300)
    rep = identifiability(A, w, names=names, nominal=nominal, max_load=max_load, rel_se=rel_se, kinds=kinds,
                          poor_rel_se=poor_rel_se, poor_vif=poor_vif, rotations=rot)
    params = []
    oi = np.cumsum(obs) - 1
    for j, nm in enumerate(names):
        if obs[j]:
            i = oi[j]
            params.append(ParameterEstimate(nm, kinds[j], units[j], float(lf.theta[i]), float(lf.se[i]),
                                            float(lf.ci_low[i]), float(lf.ci_high[i]), True, nm in rep.poor,
                                            rep.poor.get(nm, ""), float(rel_se[j]), float(rep.vif[j]),
                                            float(max_load[j])))
        else:
            params.append(ParameterEstimate(nm, kinds[j], units[j], math.nan, math.nan, math.nan, math.nan, False,
                                            True, rep.poor.get(nm, "not observable"), math.inf, math.inf,
                                            float(max_load[j])))
    s = math.sqrt(float(lf.s2))
    notes = []
    if s > 3.0:
        notes.append(f"the residuals are {s:.3g} times the assumed noise (sigma_displacement = "
                     f"{sigma_displacement:.3g} m): the measured point (--tool), the robot model or the data "
                     "may be wrong, or the noise is larger than assumed")
    return CartesianIdentification(
        notes=tuple(notes),
        parameters=tuple(params), joint_names=tuple(robot.joint_names), robot=robot.name, source=meas.source,
        residual=residual, statistic=stat_all, p_value=p_all, outlier=out_mask, used=used,
        sigma_displacement=s * sigma_displacement, sigma_rotation=s * sigma_rotation if rot else None,
        dof=lf.dof, confidence=confidence, identifiability=rep, T_tip_point=T_pt,
        tool_compliance=tool_compliance, outlier_alpha=outlier_alpha)


def _deletion_test(lf: LinearFit, wrow: Array, k: int, m: int) -> tuple[Array, Array]:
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


# ---------------------------------------------------------------------------------------- figures
def plot_cartesian_identification(result: CartesianIdentification, directory: str | Path,
                                  formats: Sequence[str] = ("png", "svg")) -> list[Path]:
    """Figures: ``residuals`` (per measurement, displacement residual norm in um and studentised
    residual with the outlier threshold) and ``compliance_ci`` (estimates with intervals vs the
    robot model's nominal values is not known here: estimates and intervals only), urad/(N m)."""
    from matplotlib.figure import Figure

    from .fileio import ensure_dir, save_figure

    d = ensure_dir(directory, "--plots folder", allow_link=True)  # a file or a link there is refused
    out: list[Path] = []
    m = result.residual.shape[0]
    fig = Figure(figsize=(8, 5), layout="constrained")
    ax1 = fig.add_subplot(2, 1, 1)
    idx = np.arange(1, m + 1)
    ax1.bar(idx, np.linalg.norm(result.residual[:, :3], axis=1) * 1e6,
            color=np.where(result.outlier, "C3", "C0"))
    ax1.set_ylabel("|displacement residual| [um]")
    ax1.set_title(f"residuals at the measured point (base axes), {result.source}", fontsize=9)
    ax2 = fig.add_subplot(2, 1, 2)
    ax2.plot(idx, result.statistic, "o", ms=3)
    k = result.residual.shape[1]
    thr = math.sqrt(float(stats.f.isf(result.outlier_alpha / m, k, max(result.dof - k, 1))))
    ax2.axhline(thr, color="C3", lw=0.8, label=f"outlier threshold (Bonferroni {result.outlier_alpha:g}/m)")
    ax2.set_xlabel("measurement")
    ax2.set_ylabel("studentised residual")
    ax2.legend(fontsize=7)
    for fmt in formats:
        p = d / f"residuals.{fmt}"
        save_figure(fig, p, dpi=110)  # temporary file renamed; a link is replaced
        out.append(p)
    fig = Figure(figsize=(7, 3.5), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    js = result.joints
    x = np.arange(len(js))
    v = np.array([p.value for p in js]) * 1e6
    lo = np.array([p.ci_low for p in js]) * 1e6
    hi = np.array([p.ci_high for p in js]) * 1e6
    ax.errorbar(x, v, yerr=[v - lo, hi - v], fmt="o", capsize=3)
    ax.set_xticks(x, [p.name for p in js], rotation=30, fontsize=7)
    ax.set_ylabel("joint compliance [urad/(N m)]")
    ax.set_title(f"identified joint compliances with {result.confidence:.0%} intervals", fontsize=9)
    ax.grid(True, alpha=0.3)
    for fmt in formats:
        p = d / f"compliance_ci.{fmt}"
        save_figure(fig, p, dpi=110)  # temporary file renamed; a link is replaced
        out.append(p)
    return out


def tool_point(xyz: ArrayLike | None) -> Array:
    """``T_tip_point`` (4, 4) for a measured point ``xyz`` (3,) m in the tip frame (identity rotation)."""
    if xyz is None:
        return np.eye(4)
    p = np.asarray(xyz, dtype=float).ravel()
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise InputError(f"measured point must be 3 finite numbers x y z in m, got {np.ravel(xyz).tolist()}")
    return pose(np.eye(3), p)
