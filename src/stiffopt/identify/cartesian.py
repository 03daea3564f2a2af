"""Joint (and tool) compliance identification from tracker measurements (thesis eq. 2.4, 2.5, A.38).

A tracker measurement ``i`` is a configuration ``q_i`` (rad), a wrench ``F_i = [Fx Fy Fz Mx My Mz]``
applied at the *measured point* P (N, N m, base axes) and the measured small displacement of P
under that wrench, ``[dx dy dz]`` (m, base axes) and optionally ``[drx dry drz]`` (rad, base axes).
P is fixed in the tip (flange) frame: ``T_tip_point`` (the ``--tool`` of the command).

Model (VJM, eq. 2.4/2.5, with an optional tool compliance in series, appendix A.2.1 / A.38)::

    dX_i = J_i diag(c) J_i^T F_i  +  H_i C_t H_i^T F_i,        H_i = blkdiag(R_i, R_i)

``J_i`` (6, n) is the geometric Jacobian at P in base axes, ``c`` (n,) the joint compliances
(rad/(N m)), ``R_i = R_base_tip(q_i)`` and ``C_t`` (6, 6) the tool compliance at P in tip axes
(m/N, 1/N, rad/(N m)); optionally link compliances (the diagonal of a link's 6x6 at its URDF frame
origin, link axes, as :class:`stiffopt.stiffness.ExtendedVJM` takes them), whose columns come from
that model itself. The model is *linear in the parameters*: with ``tau_i = J_i^T F_i`` the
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
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from ..errors import InputError, ShapeError, UnknownNameError, suggest
from ..fileio import ensure_dir, save_figure
from .joint_logs import BOUNDS
from .least_squares import (
    Identifiability,
    LinearFit,
    block_fit,
    deletion_test,
    find_inseparable,
    identifiability,
    wls_fit,
    with_inseparable,
)
from ..robot import write_compliance_file
from ..screw import frame_change
from ..stiffness import ExtendedVJM
from ..stiffness.elements import check_compliance_matrix
from ..stiffness.extended import link_names
from .tracker_data import (
    DISPLACEMENT_COLUMNS,
    ROTATION_COLUMNS,
    WRENCH_COLUMNS,
    TrackerMeasurements,
    read_measurements,
    tool_point,
    write_measurements,
)

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = [
    "ToolCompliance",
    "parameter_names",
    "design_matrix",
    "ParameterEstimate",
    "CartesianIdentification",
    "identify_cartesian",
    "plot_cartesian_identification",
    # re-exported: the measurement data (tracker_data) and the fit (least_squares)
    "TrackerMeasurements",
    "read_measurements",
    "write_measurements",
    "tool_point",
    "LinearFit",
    "wls_fit",
    "Identifiability",
    "identifiability",
    "WRENCH_COLUMNS",
    "DISPLACEMENT_COLUMNS",
    "ROTATION_COLUMNS",
]

Array = NDArray[np.float64]
ToolCompliance = Literal["none", "diagonal", "full"]

_AXES = ("x", "y", "z", "rx", "ry", "rz")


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


def parameter_names(robot: "Robot", tool_compliance: ToolCompliance = "none",
                    links: Sequence[str] = ()) -> list[tuple[str, str, str]]:
    """``(name, kind, unit)`` of the identified parameters, in the column order of :func:`design_matrix`.

    Joint compliances carry the joint names (kind ``"joint"``, rad/(N m)); tool entries are
    ``tool_<a>_<b>`` with a, b in x, y, z, rx, ry, rz (kind ``"tool"``, tip axes, at the point);
    link entries ``<link>_<a>_<a>`` (kind ``"link"``: the diagonal of the link's compliance at its
    URDF frame origin, in its frame's axes, as :class:`stiffopt.stiffness.ExtendedVJM` takes it).
    """
    out = [(nm, "joint", "rad/(N m)") for nm in robot.joint_names]
    out += [(f"tool_{_AXES[a]}_{_AXES[b]}", "tool", _tool_unit(a, b)) for a, b in _tool_pairs(tool_compliance)]
    out += [(f"{ln}_{_AXES[a]}_{_AXES[a]}", "link", _tool_unit(a, a)) for ln in links for a in range(6)]
    return out


def _link_columns(robot: "Robot", q: Array, F: Array, links: Sequence[str], k: int) -> list[Array]:
    """Columns of the link diagonal entries, from :class:`stiffopt.stiffness.ExtendedVJM` itself (the
    model owns the formula): the TCP deflection with only that entry compliant (unit value)."""
    valid = link_names(robot)
    for ln in links:
        if ln not in valid:
            raise UnknownNameError(suggest("link (moved by a chain joint)", ln, valid))
    rigid = robot.with_joint_compliance(np.zeros(robot.n))
    cols = []
    for ln in links:
        for a in range(6):
            d = [0.0] * 6
            d[a] = 1.0
            r = rigid.with_stiffness_model(ExtendedVJM(links={ln: {"diagonal": d}}))
            cols.append(r.deflection(q, F, check=False)[..., :k])
    return cols


def _point_robot(robot: "Robot", T_tip_point: ArrayLike | None) -> "Robot":
    return robot if T_tip_point is None else robot.with_tool(T_tip_point)


def design_matrix(robot: "Robot", q: ArrayLike, wrench: ArrayLike, *, T_tip_point: ArrayLike | None = None,
                  tool_compliance: ToolCompliance = "none", rotations: bool = False,
                  links: Sequence[str] = ()) -> Array:
    """The linear model ``dX_i = A_i theta`` of the module docstring, batched.

    Args:
        robot: the robot (its kinematics; its compliances are not used).
        q: (..., n) rad; wrench: (..., 6) at the measured point, base axes, N and N m.
        T_tip_point: (4, 4) measured point in the tip (flange) frame; default ``robot.T_tip_tcp``.
        tool_compliance: extra tool-compliance parameters (``"none"``, ``"diagonal"``: 6, ``"full"``:
            the 21 entries of a symmetric 6x6), at the point in tip axes.
        rotations: include the three rotation rows (rad) after the three displacement rows (m).
        links: URDF links whose diagonal compliance (at the link frame origin, link axes) is identified.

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
        H = frame_change(R)  # tip axes -> base axes, diag(R, R) (eq. A.17)
        G = np.einsum("...ra,...r->...a", H, F)  # wrench in tip axes
        tc = []
        for a, b in pairs:
            c = H[..., :k, a] * G[..., b, None]
            if a != b:
                c = c + H[..., :k, b] * G[..., a, None]
            tc.append(c)
        cols.append(np.stack(tc, axis=-1))
    if links:
        cols.append(np.stack(_link_columns(r, q, F, links, k), axis=-1))
    return np.concatenate(cols, axis=-1)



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
    at_bound: bool = False
    lower_bound: float = -math.inf

    def row(self, confidence: float = 0.95) -> dict:
        """JSON-ready (SI units); joints use the key ``joint`` and ``compliance``."""
        f = lambda x: x if math.isfinite(x) else None  # noqa: E731
        d = {"joint" if self.kind == "joint" else "parameter": self.name, "kind": self.kind, "unit": self.unit,
             "compliance" if self.kind == "joint" else "value": f(self.value), "se": f(self.se),
             "ci_low": f(self.ci_low), "ci_high": f(self.ci_high), "confidence": confidence,
             "identified": self.identified, "poorly_observed": self.poorly_observed, "reason": self.reason,
             "rel_se": f(self.rel_se), "vif": f(self.vif), "max_load": self.max_load,
             "lower_bound": f(self.lower_bound), "at_bound": self.at_bound}
        return d



def _max_loads(robot: "Robot", q: Array, wrench: Array, T_tip_point, tool_compliance, n_link: int = 0) -> Array:
    r = _point_robot(robot, T_tip_point)
    T, J = r.fk_and_jacobian(r.check_q(q, limits="ignore"), check=False)
    tau = np.abs(np.einsum("...rj,...r->...j", J, wrench)).max(axis=0)
    pairs = _tool_pairs(tool_compliance)
    out = [tau]
    if pairs:
        R = (T @ np.linalg.inv(r.T_tip_tcp))[..., :3, :3]
        G = np.concatenate([np.einsum("...ra,...r->...a", R, wrench[..., :3]),
                            np.einsum("...ra,...r->...a", R, wrench[..., 3:])], axis=-1)
        Gm = np.abs(G).max(axis=0)
        out.append(np.array([max(Gm[a], Gm[b]) for a, b in pairs]))
    if n_link:
        out.append(np.full(n_link, float(np.max(np.linalg.norm(wrench[..., :3], axis=-1)))))
    return np.concatenate(out)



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
        noise_estimated: both levels were estimated separately (no ``sigma_*`` given).
        covariance: (p, p) covariance of the estimates (unconstrained fit, the units of the
            parameters; nan rows and columns for parameters not identified), in parameter order.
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
    links: tuple[str, ...] = ()
    outlier_alpha: float = 0.05
    notes: tuple[str, ...] = ()
    covariance: Array | None = field(default=None, repr=False)
    noise_estimated: bool = False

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
        (``joint_compliance: file``) read; the intervals, the covariance and the tool compliance are
        extra keys. Every number appears once with one value: the bounded estimate (a compliance at
        its bound 0 is 0 in ``joint_compliance``, ``tool_compliance`` and ``stiffness`` alike).

        Joints that were not identified (not observable, or at the bound 0) take ``fill``'s value and
        are listed under ``filled_from_model``; without a fill they are left out of
        ``joint_compliance`` and listed under ``unobservable`` with the reason (the file then loads
        only after they are added: the loader names the missing joints)."""
        usable = lambda p: p.identified and p.value > 0  # noqa: E731
        cmap = {p.name: float(p.value) for p in self.joints if usable(p)}
        filled = [p.name for p in self.joints if not usable(p) and fill is not None and p.name in fill]
        cmap.update({nm: float(fill[nm]) for nm in filled})  # type: ignore[index]
        cmap = {nm: cmap[nm] for nm in self.joint_names if nm in cmap}  # joint order
        meta: dict = {"robot": self.robot,
                      "source": f"stiffopt identify-cartesian {self.source} (weighted least squares, VJM eq. 2.4)"}
        meta["confidence"] = self.confidence
        meta["ci"] = {p.name: [float(p.ci_low), float(p.ci_high)] for p in self.joints if usable(p)}
        meta["standard_error"] = {p.name: float(p.se) for p in self.joints if usable(p)}
        if filled:
            meta["filled_from_model"] = filled
        missing = {p.name: (p.reason or ("at the bound 0" if p.at_bound else "not identified"))
                   for p in self.joints if not usable(p) and p.name not in filled}
        if missing:
            meta["unobservable"] = missing
        at = [p.name for p in self.parameters if p.at_bound]
        if at:
            meta["at_bound"] = at
        if self.covariance is not None:
            ids = [j for j, p in enumerate(self.parameters) if p.identified and (p.kind != "joint" or usable(p))]
            meta["covariance"] = {
                "parameters": [self.parameters[j].name for j in ids],
                "units": [f"({self.parameters[j].unit})" for j in ids],
                "note": "covariance of the estimates (unconstrained weighted least squares; entry (i, j) in the "
                        "product of the units of parameters i and j)",
                "matrix": [[float(self.covariance[i, j]) for j in ids] for i in ids]}
        st = self.stiffness_spec()
        if self.tool_compliance != "none":
            C = self.tool_matrix
            if st is not None and "matrix" in st.get("tool", {}):
                C = np.asarray(st["tool"]["matrix"])  # the PSD matrix the model uses, one value everywhere
            un = [p.name for p in self.parameters if p.kind == "tool" and not p.identified]
            meta["tool_compliance"] = {
                "point_in_tip_m": self.T_tip_point[:3, 3].tolist(), "axes": "tip",
                "units": "m/N (linear-linear), 1/N (coupling), rad/(N m) (angular-angular)",
                "matrix": [[float(v) if math.isfinite(v) else 0.0 for v in row] for row in C]}
            if un:
                meta["tool_compliance"]["unobservable_set_to_0"] = un
        if st is not None:
            meta["stiffness"] = st
        write_compliance_file(path, cmap, **meta)

    def stiffness_spec(self) -> dict | None:
        """The identified link and tool compliances as ``robot: {stiffness: ...}`` parameters of
        :class:`stiffopt.stiffness.ExtendedVJM` (tool at the TCP = the measured point, TCP axes = tip
        axes), or None when none were identified. Negative (unphysical) diagonal estimates are set to 0."""
        if not self.links and self.tool_compliance == "none":
            return None

        st: dict = {"model": "extended_vjm"}
        C = self.tool_matrix
        if C is not None:
            C = np.where(np.isfinite(C), C, 0.0)
            if self.tool_compliance == "diagonal":
                st["tool"] = {"diagonal": [max(float(v), 0.0) for v in np.diag(C)]}
            else:
                try:
                    st["tool"] = {"matrix": check_compliance_matrix(C, "identified tool compliance").tolist()}
                except InputError:
                    w, V = np.linalg.eigh(0.5 * (C + C.T))
                    st["tool"] = {"matrix": ((V * np.maximum(w, 0)) @ V.T).tolist()}  # nearest PSD
        if self.links:
            by = {p.name: p for p in self.parameters if p.kind == "link"}
            st["links"] = {ln: {"diagonal": [max(float(by[f"{ln}_{a}_{a}"].value), 0.0)
                                             if by[f"{ln}_{a}_{a}"].identified else 0.0 for a in _AXES]}
                           for ln in self.links}
        return st


def identify_cartesian(
    robot: "Robot",
    measurements: TrackerMeasurements | str | Path,
    *,
    T_tip_point: ArrayLike | None = None,
    tool_compliance: ToolCompliance = "none",
    links: Sequence[str] = (),
    sigma_displacement: float | None = None,
    sigma_rotation: float | None = None,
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
        links: also identify these links' diagonal compliances (see :func:`parameter_names`).
        sigma_displacement, sigma_rotation: noise levels of the displacement (m) and rotation (rad)
            rows. Both given: they fix the relative weight and one common scale is estimated from
            the residuals. Either None (default): each level is estimated from its own residuals
            (REML, :func:`~stiffopt.identify.least_squares.block_fit`), so the weights and the
            standard errors are right whatever the ratio.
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

    for nm, v, kind, opt in (("sigma_displacement", sigma_displacement, "displacement", "--sigma-d"),
                             ("sigma_rotation", sigma_rotation, "rotation", "--sigma-r")):
        if v is None:  # estimated from the residuals (REML)
            continue
        hi, unit = BOUNDS[kind]
        # below 1e-12 the weights 1/sigma^2 overflow; above the bound no tracker is that noisy
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not (
                np.isfinite(v) and SIGMA_MIN <= v <= hi):
            raise InputError(f"{nm} ({opt}) must be in [{SIGMA_MIN:g}, {hi:.4g}] {unit}, got {v!r}")
    if not 0.0 < outlier_alpha < 1.0:
        raise InputError(f"outlier_alpha must be in (0, 1), got {outlier_alpha}")
    T_pt = robot.T_tip_tcp if T_tip_point is None else np.asarray(T_tip_point, float)
    rot = meas.has_rotation
    links = tuple(links)
    info = parameter_names(robot, tool_compliance, links)
    names = [i[0] for i in info]
    kinds = [i[1] for i in info]
    units = [i[2] for i in info]
    k = 6 if rot else 3
    A3 = design_matrix(robot, meas.q, meas.wrench, T_tip_point=T_pt, tool_compliance=tool_compliance, rotations=rot,
                       links=links)
    y3 = meas.observations()
    max_load = _max_loads(robot, meas.q, meas.wrench, T_pt, tool_compliance, 6 * len(links))
    nominal = np.concatenate([np.where(robot.joint_compliance > 0, robot.joint_compliance, 1e-4),
                              np.full(len(names) - robot.n, 1e-7)])
    used = np.ones(meas.m, dtype=bool)
    inseparable: dict[str, str] = {}
    estimate_blocks = sigma_displacement is None or sigma_rotation is None
    sig0 = np.array([5e-6 if sigma_displacement is None else sigma_displacement,
                     2e-5 if sigma_rotation is None else sigma_rotation])
    block_row = np.array([0, 0, 0, 1, 1, 1][:k])
    lower_all = np.where(_bounded(info, tool_compliance), 0.0, -np.inf)

    def fit(mask):
        A = A3[mask].reshape(-1, A3.shape[-1])
        y = y3[mask].reshape(-1)
        w = np.tile(1.0 / sig0[block_row] ** 2, int(mask.sum()))
        norms = np.linalg.norm(A * np.sqrt(w)[:, None], axis=0)
        ref = float(np.max(norms * nominal))
        obs = norms * nominal > 1e-9 * ref
        inseparable.update(find_inseparable(A * np.sqrt(w)[:, None], obs, names))
        if A.shape[0] <= int(obs.sum()):
            raise InputError(f"{meas.source}: {A.shape[0]} measured rows for {int(obs.sum())} parameters; "
                             "need more measurements")
        bf = block_fit(A[:, obs], y, np.tile(block_row, int(mask.sum())), sig0, estimate_blocks=estimate_blocks,
                       lower=lower_all[obs], confidence=confidence)
        return A, y, bf.weights, obs, bf

    A, y, w, obs, bf = fit(used)
    lf = bf.linear
    wrow = 1.0 / bf.sigma[block_row] ** 2
    stat, pval = deletion_test(lf, wrow, k, int(used.sum()))
    out_mask = np.zeros(meas.m, dtype=bool)
    out_mask[np.flatnonzero(used)] = pval < outlier_alpha / meas.m
    if drop_outliers and out_mask.any():
        used = ~out_mask
        A, y, w, obs, bf = fit(used)
        lf = bf.linear
        wrow = 1.0 / bf.sigma[block_row] ** 2
    # full residuals (all measurements) from the final (bounded) estimate
    theta = np.zeros(len(names))
    theta[obs] = bf.theta
    residual = y3 - np.einsum("mkp,p->mk", A3, theta)
    stat_all = np.full(meas.m, math.nan)
    p_all = np.full(meas.m, math.nan)
    st, pv = deletion_test(lf, wrow, k, int(used.sum()))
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
    keep = np.array([nm not in inseparable for nm in names])
    rep = identifiability(A[:, keep], w, names=[nm for nm, k_ in zip(names, keep) if k_], nominal=nominal[keep],
                          max_load=max_load[keep], rel_se=rel_se[keep], kinds=[kd for kd, k_ in zip(kinds, keep) if k_],
                          poor_rel_se=poor_rel_se, poor_vif=poor_vif, rotations=rot)
    if inseparable:
        rep = with_inseparable(rep, names, inseparable)
    params = []
    oi = np.cumsum(obs) - 1
    for j, nm in enumerate(names):
        if obs[j]:
            i = oi[j]
            params.append(ParameterEstimate(nm, kinds[j], units[j], float(bf.theta[i]), float(lf.se[i]),
                                            float(bf.ci_low[i]), float(bf.ci_high[i]), True, nm in rep.poor,
                                            rep.poor.get(nm, ""), float(rel_se[j]), float(rep.vif[j]),
                                            float(max_load[j]), at_bound=bool(bf.at_bound[i]),
                                            lower_bound=float(lower_all[j])))
        else:
            params.append(ParameterEstimate(nm, kinds[j], units[j], math.nan, math.nan, math.nan, math.nan, False,
                                            True, rep.poor.get(nm, "not observable"), math.inf, math.inf,
                                            float(max_load[j]), lower_bound=float(lower_all[j])))
    cov = np.full((len(names), len(names)), math.nan)
    cov[np.ix_(obs, obs)] = float(lf.s2) * lf.cov_unscaled
    notes = []
    s = float(bf.sigma[0] / sig0[0])
    if s > 3.0:
        notes.append(f"the displacement residuals are {s:.3g} times the "
                     + ("assumed noise (sigma_displacement = " if sigma_displacement is not None else
                        "noise of a laser tracker (")
                     + f"{sig0[0]:.3g} m): the measured point (--tool), the robot model or the data may be "
                     "wrong, or the noise is larger than assumed")
    bounded = [p.name for p in params if p.at_bound]
    if bounded:
        notes.append("at the bound 0 (the unconstrained estimate was negative; the constrained fit holds it at 0, "
                     "its interval is the unconstrained one cut at 0): " + ", ".join(bounded))
    return CartesianIdentification(
        notes=tuple(notes),
        parameters=tuple(params), joint_names=tuple(robot.joint_names), robot=robot.name, source=meas.source,
        residual=residual, statistic=stat_all, p_value=p_all, outlier=out_mask, used=used,
        sigma_displacement=float(bf.sigma[0]), sigma_rotation=float(bf.sigma[1]) if rot else None,
        dof=lf.dof, confidence=confidence, identifiability=rep, T_tip_point=T_pt,
        tool_compliance=tool_compliance, links=links, outlier_alpha=outlier_alpha, covariance=cov,
        noise_estimated=bool(estimate_blocks and rot))


def _bounded(info, tool_compliance) -> NDArray[np.bool_]:
    """Which parameters are compliances >= 0: joints, link diagonals, tool diagonal entries."""
    pairs = _tool_pairs(tool_compliance)
    out, t = [], 0
    for _, kind, _ in info:
        if kind == "tool":
            a, b = pairs[t]
            t += 1
            out.append(a == b)
        else:
            out.append(True)
    return np.array(out, dtype=bool)



# ---------------------------------------------------------------------------------------- figures
#: smallest noise level accepted (m or rad): the weights 1/sigma^2 stay far from overflowing
SIGMA_MIN = 1e-12


def plot_cartesian_identification(result: CartesianIdentification, directory: str | Path,
                                  formats: Sequence[str] = ("png", "svg")) -> list[Path]:
    """Figures: ``residuals`` (per measurement, displacement residual norm in um and studentised
    residual with the outlier threshold) and ``compliance_ci`` (joint estimates with their
    intervals, urad/(N m))."""
    from matplotlib.figure import Figure  # heavy, only for figures


    d = ensure_dir(directory, "--plots folder")  # a file or a link there is refused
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
        save_figure(fig, p, dpi=110, owned=True)  # temporary file renamed; a link is replaced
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
        save_figure(fig, p, dpi=110, owned=True)  # temporary file renamed; a link is replaced
        out.append(p)
    return out
