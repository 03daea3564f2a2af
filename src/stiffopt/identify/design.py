"""D-optimal design of tracker measurements for :mod:`stiffopt.identify.cartesian`.

Candidates: ``candidates`` configurations drawn uniformly inside the joint limits minus ``margin``
(rad), kept when the measured point P lies in the workspace ``box`` (base frame, m) and the
configuration is collision-free (:class:`stiffopt.optimise.collision.CollisionChecker`: self
collision and, by default, the floor plane z = 0, with at least ``clearance`` m), times a set of load
directions (forces of magnitude ``force`` N along the 6 axis and 8 cube-diagonal directions; with
``moment`` > 0 also the 6 axis moments of that magnitude, N m). A measurement is one (configuration,
load) pair; its rows of the linear model are ``A_i`` (3, p) (:func:`~stiffopt.identify.cartesian.design_matrix`,
parameters relative to their nominal values).

Selection maximises ``log det M``, ``M = sum_i A_i^T W A_i`` (D-optimal): a greedy start (each step
adds the candidate with the largest ``log det(I + A_i M^-1 A_i^T)``, the matrix determinant lemma)
followed by Fedorov exchange passes (swap a chosen measurement for a candidate while log det grows).
While ``M`` is singular a small ridge ``eps I`` keeps the criterion finite. The achieved log det and
condition number are compared with random designs of the same size from the same candidates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import FileFormatError, InputError, ShapeError
from ..fileio import replacing
from .joint_logs import BOUNDS, _to_float, check_bounds, read_table
from ..optimise.collision import CollisionChecker, Obstacle
from .synthetic_tracker import random_configurations
from .cartesian import ToolCompliance, design_matrix, parameter_names
from .least_squares import Identifiability, identifiability

__all__ = ["MeasurementDesign", "design_measurements", "load_directions", "write_design", "read_design",
           "last_axis_check", "AxisCheck"]

Array = NDArray[np.float64]


def load_directions(force: float, moment: float = 0.0) -> Array:
    """Candidate wrenches (k, 6) at the measured point, base axes: forces of magnitude ``force`` (N)
    along +-x, +-y, +-z and the 8 cube diagonals; with ``moment`` > 0 also +-Mx, +-My, +-Mz (N m)."""
    dirs = [np.eye(3)[i] * s for i in range(3) for s in (1, -1)]
    dirs += [np.array([a, b, c]) / math.sqrt(3) for a in (1, -1) for b in (1, -1) for c in (1, -1)]
    W = [np.concatenate([d * force, np.zeros(3)]) for d in dirs]
    if moment > 0:
        W += [np.concatenate([np.zeros(3), np.eye(3)[i] * s * moment]) for i in range(3) for s in (1, -1)]
    return np.array(W)


@dataclass(frozen=True)
class MeasurementDesign:
    """A planned set of measurements.

    Attributes:
        q: (m, n) configurations, rad; wrench: (m, 6) loads at the measured point, base axes, N / N m.
        point: (m, 3) position of the measured point, base frame, m.
        names: parameter names (see :func:`~stiffopt.identify.cartesian.parameter_names`).
        report: identifiability of the design (predicted relative SE at noise ``sigma``).
        random_log_det, random_condition_number: medians over ``n_random`` random designs of the
            same size from the same candidates.
        log_det, condition_number: of this design (``report``'s values).
        candidates: feasible (configuration, load) candidates; configurations: feasible configurations.
        rejected: configurations rejected, by reason (``"box"``, ``"collision"``).
    """

    q: Array
    wrench: Array
    point: Array
    names: tuple[str, ...]
    report: Identifiability
    random_log_det: float
    random_condition_number: float
    random_report: Identifiability = field(repr=False)
    candidates: int = 0
    configurations: int = 0
    rejected: dict = field(default_factory=dict)
    sigma: float = 5e-6

    @property
    def log_det(self) -> float:
        return self.report.log_det

    @property
    def condition_number(self) -> float:
        return self.report.condition_number

    def to_dict(self) -> dict:
        f = lambda x: float(x) if math.isfinite(x) else None  # noqa: E731
        return {"measurements": int(self.q.shape[0]), "log_det": f(self.log_det),
                "condition_number": f(self.condition_number), "random_log_det": f(self.random_log_det),
                "random_condition_number": f(self.random_condition_number),
                "candidates": self.candidates, "configurations": self.configurations, "rejected": self.rejected,
                "sigma_m": self.sigma, "identifiability": self.report.to_dict(),
                "random_identifiability": self.random_report.to_dict()}


def write_design(path: str | Path, design: MeasurementDesign) -> None:
    """CSV: ``q_1..q_n`` (rad), ``fx fy fz mx my mz`` (N, N m, at the point, base axes) and ``px py pz``
    (planned point position, base frame, m); add the measured ``dx dy dz`` columns to identify."""
    n = design.q.shape[1]
    cols = [f"q_{j}" for j in range(1, n + 1)] + ["fx", "fy", "fz", "mx", "my", "mz", "px", "py", "pz"]

    with replacing(path, "w") as fh:  # atomic; a link at the name is replaced, never followed
        np.savetxt(fh, np.hstack([design.q, design.wrench, design.point]), delimiter=",",
                   header=",".join(cols), comments="", fmt="%.10g")


def read_design(path: str | Path, n: int) -> tuple[Array, Array]:
    """``(q (m, n), wrench (m, 6))`` from a design CSV (:func:`write_design`) or a measurement CSV."""
    p = Path(path)
    header, body = read_table(p)
    cols = [f"q_{j}" for j in range(1, n + 1)] + ["fx", "fy", "fz", "mx", "my", "mz"]
    missing = [c for c in cols if c not in header]
    if missing:
        raise FileFormatError(f"{p.name}: missing column(s) {', '.join(missing[:8])} (need q_1..q_{n}, "
                              "fx fy fz mx my mz)")
    if not body:
        raise FileFormatError(f"{p.name}: no data rows")
    data = _to_float(header, body, p.name, cols)
    if not np.all(np.isfinite(data)):
        i, k = np.argwhere(~np.isfinite(data))[0]
        raise InputError(f"{p.name}: column {cols[k]!r} row {i + 1} is empty, NaN or inf")

    check_bounds(p.name, cols, data, ["joint angle"] * n + ["force"] * 3 + ["moment"] * 3)
    return data[:, :n], data[:, n:]


@dataclass(frozen=True)
class AxisCheck:
    """Whether the measured point lies on the last joint's axis (then that joint's compliance, and a
    tool rotation about the axis, do not move it: not observable from displacements).

    Attributes:
        on_axis: distance below ``tolerance``; distance: from the axis, m.
        joint: the last joint's name; suggested: (3,) a point 0.05 m off the axis, tip frame, m.
    """

    on_axis: bool
    distance: float
    joint: str
    suggested: Array

    def warning(self, point: ArrayLike) -> str:
        p = np.asarray(point, float)
        return (f"the measured point ({' '.join(f'{v:.4g}' for v in p)}) m in the tip frame is on the axis of "
                f"{self.joint} (distance {self.distance * 1e3:.3g} mm): its compliance is not observable from "
                f"displacements; measure a point off the axis, e.g. --tool \"{' '.join(f'{v:.4g}' for v in self.suggested)}\"")


def last_axis_check(robot, T_tip_point: ArrayLike | None = None, tolerance: float = 1e-3,
                    offset: float = 0.05) -> AxisCheck:
    """Distance of the measured point (``T_tip_point``, default the TCP) from the last joint's axis,
    and a point ``offset`` m off that axis (perpendicular to it, tip frame) to suggest."""
    rp = robot if T_tip_point is None else robot.with_tool(T_tip_point)
    q0 = np.clip(np.zeros(rp.n), rp.lower, rp.upper)
    T, J = rp.fk_and_jacobian(q0, check=False)
    w = J[3:, -1]
    dist = float(np.linalg.norm(J[:3, -1]) / max(np.linalg.norm(w), 1e-300)) if np.linalg.norm(w) > 0 else math.inf
    R_base_tip = (T @ np.linalg.inv(rp.T_tip_tcp))[:3, :3]
    a = R_base_tip.T @ (w / max(np.linalg.norm(w), 1e-300))  # the axis in tip axes
    e = np.eye(3)[int(np.argmin(np.abs(a)))]
    u = np.cross(a, e)
    u /= np.linalg.norm(u)
    p = rp.T_tip_tcp[:3, 3]
    return AxisCheck(on_axis=dist < tolerance, distance=dist, joint=robot.joint_names[-1],
                     suggested=np.round(p + offset * u, 6))


def _logdet(M: Array) -> float:
    s, v = np.linalg.slogdet(M)
    return float(v) if s > 0 else -math.inf


def _greedy_fedorov(A: Array, m: int, passes: int = 10, start: NDArray[np.int64] | None = None
                    ) -> NDArray[np.int64]:
    """Indices of m rows-blocks A (C, k, p) maximising log det(sum A_i^T A_i): greedy from a
    ridge-regularised start (columns equilibrated over all candidates first, so that the ridge is
    small for every parameter alike), or from ``start``, then Fedorov exchange."""
    C, k, p = A.shape
    info = np.einsum("ckp,ckq->cpq", A, A)
    scale = np.sqrt(np.maximum(np.einsum("cpp->p", info), 1e-300))
    A = A / scale  # D-optimality is invariant to column scaling (log det moves by a constant)
    info = info / np.outer(scale, scale)
    eps = 1e-6 * float(np.trace(info.sum(axis=0))) / p / max(C / max(m, 1), 1.0)
    chosen: list[int] = [] if start is None else [int(i) for i in start]
    M = eps * np.eye(p) + (info[chosen].sum(axis=0) if chosen else 0.0)
    avail = np.ones(C, dtype=bool)
    avail[chosen] = False
    for _ in range(m - len(chosen)):
        Minv = np.linalg.inv(M)
        S = np.eye(k) + np.einsum("ckp,pq,cjq->ckj", A, Minv, A)
        gain = np.linalg.slogdet(S)[1]
        gain[~avail] = -np.inf
        i = int(np.argmax(gain))
        chosen.append(i)
        avail[i] = False
        M = M + info[i]
    for _ in range(passes):
        improved = False
        for pos in range(m):
            i = chosen[pos]
            Mi = M - info[i]
            Minv = np.linalg.inv(Mi)
            S = np.eye(k) + np.einsum("ckp,pq,cjq->ckj", A, Minv, A)
            gain = np.linalg.slogdet(S)[1]
            gain[~avail] = -np.inf
            j = int(np.argmax(gain))
            cur = np.linalg.slogdet(np.eye(k) + A[i] @ Minv @ A[i].T)[1]
            if gain[j] > cur + 1e-9:
                chosen[pos] = j
                avail[i], avail[j] = True, False
                M = Mi + info[j]
                improved = True
        if not improved:
            break
    return np.array(chosen, dtype=np.int64)


def design_measurements(
    robot,
    n: int = 30,
    *,
    T_tip_point: ArrayLike | None = None,
    box: ArrayLike | None = None,
    force: float = 100.0,
    moment: float = 0.0,
    margin: float = 0.1,
    candidates: int = 400,
    floor: bool = True,
    clearance: float = 0.01,
    tool_radius: float | None = None,
    tool_compliance: ToolCompliance = "none",
    sigma: float = 5e-6,
    rotations: bool = False,
    sigma_rotation: float = 2e-5,
    n_random: int = 20,
    seed: int = 0,
) -> MeasurementDesign:
    """Pick ``n`` measurements (configuration + load) that maximise identifiability (D-optimal).

    Args:
        robot: the robot (its joint compliances are the nominal values).
        n: measurements to plan.
        T_tip_point: (4, 4) measured point in the tip frame; default the robot's TCP.
        box: ``[xmin, xmax, ymin, ymax, zmin, zmax]`` of the measured point, base frame, m; None: any.
        force: load magnitude, N; moment: moment magnitude, N m (0: forces only).
        margin: distance of the configurations from the joint limits, rad.
        candidates: configurations to draw (before the box and collision filters).
        floor: treat z < 0 (base frame) as an obstacle; clearance: minimum distance, m.
        tool_radius: radius of a tool cylinder from the flange to the point for the collision check, m.
        tool_compliance: also plan for these tool parameters (nominal 1e-7 in their units).
        sigma: tracker noise per axis, m, for the predicted relative standard errors.
        rotations: plan for measured rotations too (a 6-DOF tracker probe), noise ``sigma_rotation`` rad.
        n_random: random designs to compare with.
        seed: random seed.

    Raises:
        InputError: bad arguments, or fewer feasible candidates than ``n``.
    """
    if n < 1:
        raise InputError(f"n must be >= 1 measurement, got {n}")

    if not (np.isfinite(force) and 0 < force <= BOUNDS["force"][0]):
        raise InputError(f"force must be > 0 N and at most {BOUNDS['force'][0]:g} N, got {force!r}")
    if not (np.isfinite(moment) and 0 <= moment <= BOUNDS["moment"][0]):
        raise InputError(f"moment must be >= 0 N m and at most {BOUNDS['moment'][0]:g} N m, got {moment!r}")
    if candidates < 1:
        raise InputError(f"candidates must be >= 1, got {candidates}")
    rp = robot if T_tip_point is None else robot.with_tool(T_tip_point)
    rng = np.random.default_rng(seed)
    q = random_configurations(rp, candidates, rng, margin)
    P = rp.fk(q, check=False)[:, :3, 3]
    keep = np.ones(q.shape[0], dtype=bool)
    rejected = {"box": 0, "collision": 0}
    if box is not None:
        b = np.asarray(box, dtype=float).ravel()
        if b.shape != (6,) or not np.all(np.isfinite(b)) or np.any(b[1::2] <= b[0::2]):
            raise ShapeError(f"box must be 6 finite numbers xmin xmax ymin ymax zmin zmax (m) with min < max, "
                             f"got {np.ravel(box).tolist()}")
        inside = np.all((P >= b[0::2]) & (P <= b[1::2]), axis=1)
        rejected["box"] = int((~inside).sum())
        keep &= inside
    if np.any(keep):
        obstacles = [Obstacle.plane(name="floor")] if floor else []
        checker = CollisionChecker(rp, obstacles, tool_radius=tool_radius)
        idx = np.flatnonzero(keep)
        ok = checker.clearance(q[idx]) >= clearance
        rejected["collision"] = int((~ok).sum())
        keep[idx[~ok]] = False
    q, P = q[keep], P[keep]
    W = load_directions(force, moment)
    nq, nw = q.shape[0], W.shape[0]
    if nq * nw < n:
        raise InputError(f"only {nq} of {candidates} candidate configurations are feasible (box: "
                         f"{rejected['box']} outside, collision: {rejected['collision']}), giving {nq * nw} "
                         f"candidate measurements for n = {n}; enlarge --box, lower --margin or raise candidates")
    qc = np.repeat(q, nw, axis=0)
    Wc = np.tile(W, (nq, 1))
    Pc = np.repeat(P, nw, axis=0)
    names = [nm for nm, _, _ in parameter_names(robot, tool_compliance)]
    kinds = [kd for _, kd, _ in parameter_names(robot, tool_compliance)]
    nominal = np.concatenate([np.where(robot.joint_compliance > 0, robot.joint_compliance, 1e-4),
                              np.full(len(names) - robot.n, 1e-7)])
    A = design_matrix(robot, qc, Wc, T_tip_point=rp.T_tip_tcp, tool_compliance=tool_compliance, rotations=rotations)
    if not (np.isfinite(sigma) and 0 < sigma <= BOUNDS["displacement"][0] and np.isfinite(sigma_rotation)
            and 0 < sigma_rotation <= BOUNDS["rotation"][0]):
        raise InputError(f"sigma and sigma_rotation must be > 0 and at most {BOUNDS['displacement'][0]:g} m "
                         f"and {BOUNDS['rotation'][0]:.4g} rad, got {sigma!r} m and {sigma_rotation!r} rad")
    srow = np.array([sigma] * 3 + [sigma_rotation] * (A.shape[1] - 3))
    Ar = A * nominal / srow[:, None]  # relative parameters, unit noise
    sel = _greedy_fedorov(Ar, n)
    # never worse than random: the exchange is also run from the best of the random designs, and
    # the better of the two (log det of the information, relative parameters) is kept
    rand_ix = [rng.choice(qc.shape[0], size=n, replace=False) for _ in range(n_random)]
    Ir = np.einsum("ckp,ckq->cpq", Ar, Ar)
    ld_r = np.array([_logdet(Ir[ix].sum(axis=0)) for ix in rand_ix])
    if n_random:
        alt = _greedy_fedorov(Ar, n, start=rand_ix[int(np.argmax(ld_r))])
        if _logdet(Ir[alt].sum(axis=0)) > _logdet(Ir[sel].sum(axis=0)):
            sel = alt

    def report(ix):
        Ai = A[ix].reshape(-1, A.shape[-1])
        Jt = np.abs(np.einsum("mrj,mr->mj", rp.jacobian(qc[ix], check=False), Wc[ix])).max(axis=0)
        ml = np.concatenate([Jt, np.full(len(names) - robot.n, np.nan)])
        return identifiability(Ai, np.tile(1 / srow**2, len(ix)), names=names, nominal=nominal,
                               max_load=ml, sigma=1.0, kinds=kinds, rotations=rotations)

    rep = report(sel)
    rand = [(report(ix), ix) for ix in rand_ix]
    ld = np.array([r.log_det for r, _ in rand])
    cn = np.array([r.condition_number for r, _ in rand])
    med = int(np.argsort(ld)[len(ld) // 2])
    return MeasurementDesign(q=qc[sel], wrench=Wc[sel], point=Pc[sel], names=tuple(names), report=rep,
                             random_log_det=float(np.median(ld)), random_condition_number=float(np.median(cn)),
                             random_report=rand[med][0], candidates=int(qc.shape[0]), configurations=int(nq),
                             rejected=rejected, sigma=sigma)
