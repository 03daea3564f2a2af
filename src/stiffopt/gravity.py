"""Gravity sag, payloads and deflection compensation (absolute accuracy, thesis 7.4).

The model is the VJM with elastic joints (thesis 2.2, appendix B): the motors hold the commanded
joint positions ``theta``; the links sit at ``q``, where the joint springs balance gravity and the
process wrench::

    K_q (theta - q) = g(q) - J(q)^T F                                              (1)

* ``g(q)`` (n,) N m (N for prismatic joints) is the generalised gravity torque of the links and the
  payload, with Pinocchio's sign (``computeGeneralizedGravity``): the motor torque that *holds* the
  arm still against gravity, ``g(q) = -sum_i J_ci(q)^T m_i g_vec`` (``J_ci`` the linear Jacobian
  of body ``i``'s centre of mass, ``g_vec`` the gravity acceleration in base axes);
* ``F`` (6,) N, N m is the process wrench *on the tool* (exerted by the workpiece on the robot) at
  the TCP point in base axes, ``J`` the geometric Jacobian at the TCP (base axes), so ``J^T F`` is
  the joint torque the wrench exerts on the links (the sign of ``dX = C_x F``, eq. 2.5).

Uncommanded (``theta = q_d``), the links settle at ``q = q_d + dq`` with, to first order,
``dq = C_q (J^T F - g(q_d))``: the gravity sag ``dq_g = -C_q g(q_d)`` and ``dX_g = J dq_g``. The
deflection is evaluated at ``q_d`` instead of the deflected ``q`` and the TCP moves by ``J dq``
instead of ``FK(q_d + dq) - FK(q_d)``: both are first order (errors ~ ``|C_q dg/dq| |dq|`` and
``|dq|^2``; :func:`solve_equilibrium` solves (1) exactly).

Compensation: commanding ``theta = q_d + C_q (g(q_d) - J(q_d)^T F)`` makes ``q = q_d`` a solution
of (1) *exactly* (substitute it), so the links and the TCP land on the nominal pose within the
model (rigid links; the wrench fixed in base axes at the nominal TCP pose); it is the equilibrium
reached when ``K_q - d(g - J^T F)/dq`` is positive definite (the arm is stiffer than gravity is
destabilising, always true for real arms). Models with compliant links, tool or base
(``extended_vjm``) are compensated to first order: the joint part exactly, the rest by the
least-squares joint correction ``-J^+ dX_rest`` (see :func:`compensate`).

Gravity is ``g_vec = R_world_base^T [0, 0, -9.80665]`` m/s^2 in base axes, from the robot's mount
``T_world_base`` (:func:`mount_pose`: floor, ceiling, wall or any pose; default: the description's
root frame is level, z up). The payload is a rigid body fixed to the TCP (mass kg, centre of mass
in the TCP frame m, inertia kg m^2 about its centre of mass in TCP axes: statics uses mass and
centre of mass only).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from . import kinematics as kin
from .configfile import format_validation_error
from .errors import ConfigError, IncompatibleError, InputError
from .geometry import check_pose, pose_from_xyz_rpy
from .stiffness.base import check_wrench

if TYPE_CHECKING:
    from .robot import Robot

__all__ = ["STANDARD_GRAVITY", "Payload", "MountSpec", "mount_pose", "gravity_in_base", "link_inertials",
           "gravity_torque", "gravity_torque_numpy", "gravity_deflection", "payload_wrench",
           "Equilibrium", "solve_equilibrium", "Compensation", "compensate", "parse_payload", "MOUNTS",
           "check_compensation", "process_wrench"]

Array = NDArray[np.float64]
STANDARD_GRAVITY = 9.80665  # m/s^2 (CGPM 1901)


# ---------------------------------------------------------------------- payload
class Payload(BaseModel):
    """A rigid payload fixed to the TCP (the tool's mass, a gripped part).

    ``mass`` kg (>= 0); ``com`` its centre of mass in the TCP frame, m; ``inertia`` optional, kg m^2,
    about the centre of mass in TCP axes, as ``[ixx, ixy, ixz, iyy, iyz, izz]`` (URDF order) or a
    3x3 matrix (statics does not use it; it is recorded and passed to appended bodies).
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    mass: float = Field(ge=0, le=1e5)  # kg; more is no robot payload (and overflows g(q))
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[float, float, float, float, float, float] | tuple[tuple[float, float, float], ...] | None = None

    @model_validator(mode="after")
    def _inertia(self):
        if self.inertia is not None:
            I = self.inertia_matrix()
            if I.shape != (3, 3) or not np.allclose(I, I.T):
                raise ValueError("inertia must be [ixx, ixy, ixz, iyy, iyz, izz] or a symmetric 3x3 matrix (kg m^2)")
            if np.linalg.eigvalsh(I)[0] < -1e-12 * max(1.0, float(np.abs(I).max())):
                raise ValueError("inertia must be positive semi-definite (kg m^2)")
        return self

    def inertia_matrix(self) -> Array:
        """(3, 3) kg m^2 about the centre of mass, TCP axes (zeros when not given)."""
        if self.inertia is None:
            return np.zeros((3, 3))
        a = np.asarray(self.inertia, dtype=float)
        if a.shape == (6,):
            ixx, ixy, ixz, iyy, iyz, izz = a
            return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        return a

    def describe(self) -> dict[str, Any]:
        """``{"mass": kg, "com": [m] (TCP frame), "inertia": 3x3 kg m^2 or None}``."""
        return {"mass": self.mass, "com": list(self.com), "com_frame": "tcp",
                "inertia": None if self.inertia is None else self.inertia_matrix().tolist()}


def parse_payload(text: str | None) -> Payload | None:
    """A CLI ``--payload "MASS X Y Z"`` (kg; centre of mass in the TCP frame, m; ``"MASS"`` alone:
    at the TCP) as a :class:`Payload`; None for None."""
    import re

    if text is None:
        return None
    parts = [p for p in re.split(r"[\s,;\[\]]+", text.strip()) if p]
    try:
        v = [float(p) for p in parts]
    except ValueError:
        raise InputError(f"--payload must be 'MASS X Y Z' (kg, m in the TCP frame), got {text!r}") from None
    if len(v) not in (1, 4):
        raise InputError(f"--payload needs 1 or 4 numbers 'MASS X Y Z' (kg, m in the TCP frame), got {len(v)} ({text!r})")
    if not all(np.isfinite(v)) or not 0 <= v[0] <= 1e5 or any(abs(x) > 100.0 for x in v[1:]):
        raise InputError(f"--payload {text!r}: the mass must be in [0, 1e5] kg, the centre of mass finite "
                         "and within +-100 m")
    return Payload(mass=v[0], com=tuple(v[1:4]) if len(v) == 4 else (0.0, 0.0, 0.0))


# ---------------------------------------------------------------------- mounting
#: named mounts: the base's rotation in a world frame whose z is up (gravity along world -z)
MOUNTS: dict[str, tuple[float, float, float]] = {
    "floor": (0.0, 0.0, 0.0),  # base z up
    "ceiling": (np.pi, 0.0, 0.0),  # base z down (rotated half a turn about x)
    "wall": (0.0, np.pi / 2, 0.0),  # base z along world +x (the wall is the plane behind the base)
}


class MountSpec(BaseModel):
    """How the robot base is mounted: ``T_world_base``, the base's pose in a world frame whose z is
    up. A name (``floor``, ``ceiling``, ``wall``: base z along world +x), ``{rpy: [r, p, y]}`` (rad,
    URDF order; ``xyz`` m is accepted and has no effect on gravity) or ``{matrix: 4x4}``."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    name: Literal["floor", "ceiling", "wall"] | None = None
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] | None = None
    matrix: tuple[tuple[float, float, float, float], ...] | None = None

    @model_validator(mode="before")
    @classmethod
    def _from_str(cls, v):
        return {"name": v} if isinstance(v, str) else v

    @model_validator(mode="after")
    def _one(self):
        given = [k for k in ("name", "rpy", "matrix") if getattr(self, k) is not None]
        if len(given) > 1:
            raise ValueError(f"give one of a mount name (floor, ceiling, wall), rpy or matrix, not {' and '.join(given)}")
        if self.matrix is not None:
            try:
                check_pose(np.asarray(self.matrix, float), "mount matrix")
            except InputError as exc:
                raise ValueError(str(exc)) from None
        return self

    def build(self) -> Array:
        """``T_world_base`` (4, 4)."""
        if self.matrix is not None:
            return np.asarray(self.matrix, float)
        rpy = MOUNTS[self.name] if self.name is not None else (self.rpy or (0.0, 0.0, 0.0))
        return pose_from_xyz_rpy(self.xyz, rpy)


def mount_pose(mount: str | ArrayLike | dict | MountSpec) -> Array:
    """``T_world_base`` (4, 4) of a mount: a name (``floor``, ``ceiling``, ``wall``), a mapping
    (``{rpy: ...}``, ``{matrix: ...}``), a :class:`MountSpec` or a 4x4 pose."""
    if isinstance(mount, MountSpec):
        return mount.build()
    if isinstance(mount, (str, dict)):
        try:
            return MountSpec.model_validate(mount).build()
        except ValidationError as exc:
            raise ConfigError(f"mount: {format_validation_error(exc, MountSpec)}") from None

    return check_pose(mount, "mount (T_world_base)")


def gravity_in_base(T_world_base: ArrayLike, g: float = STANDARD_GRAVITY) -> Array:
    """Gravity acceleration (3,) m/s^2 in base axes for a base at ``T_world_base`` (world z up)."""
    R = np.asarray(T_world_base, dtype=float)[:3, :3]
    return R.T @ np.array([0.0, 0.0, -float(g)])


# ---------------------------------------------------------------------- inertials
def link_inertials(robot: "Robot") -> tuple[Array, Array]:
    """Mass (n,) kg and centre of mass (n, 3) m of the body moved by each chain joint, the centre
    of mass in that joint's frame of :mod:`stiffopt.kinematics` (z along the joint axis).

    From the description through Pinocchio (``model.inertias``; bodies fixed to a joint, and the
    joints locked off the chain, are merged into it by Pinocchio). Cached on the robot.
    """
    cached = robot.__dict__.get("_inertials")
    if cached is not None:
        return cached
    import pinocchio as pin

    model = robot.model
    n = robot.n
    if model is None or model.njoints - 1 != n:
        raise IncompatibleError(f"{robot.name}: no Pinocchio model of its {n} chain joints to read inertials from")
    data = model.createData()
    q0 = np.zeros(n)
    pin.forwardKinematics(model, data, robot.q_to_pinocchio(q0))
    R, p = kin.joint_frames(robot._chain0, q0)
    T_base_root = np.linalg.inv(np.asarray(robot.T_world_base, float))
    mass = np.empty(n)
    com = np.empty((n, 3))
    for k in range(n):
        Y = model.inertias[k + 1]
        mass[k] = float(Y.mass)
        c_root = data.oMi[k + 1].act(np.asarray(Y.lever, float))
        c_base = T_base_root[:3, :3] @ c_root + T_base_root[:3, 3]
        com[k] = R[k].T @ (c_base - p[k])
    mass.setflags(write=False)
    com.setflags(write=False)
    robot.__dict__["_inertials"] = (mass, com)
    return mass, com


def require_inertials(robot: "Robot", where: str = "") -> None:
    """Refuse gravity for a robot whose description gives its moving links no mass.

    Raises:
        ConfigError: one line naming the robot and what to give.
    """
    mass, _ = link_inertials(robot)
    if not np.any(mass > 0):
        src = f" ({robot.urdf_path.name})" if getattr(robot, "urdf_path", None) else ""
        raise ConfigError(
            f"{where + ': ' if where else ''}{robot.name}{src} has no link inertials (every moving link's "
            "mass is zero or absent), so its gravity sag is unknown; give <inertial> elements in the "
            "description (URDF/xacro <inertial>, MJCF <inertial> or geom masses), or leave gravity off")


def _pack(robot: "Robot") -> tuple[Array, Array, Array, Array]:
    """The kernel's constants ``(M (n + 1, 4), Mtot (n,), c_q (n,), g_vec (3,))``, C-contiguous:
    rows ``[m, m cx, m cy, m cz]`` per joint body (centre of mass in its joint frame), row n the
    payload (TCP frame); the mass carried by each joint (its body and every one after it, payload
    included); the joint compliances; gravity in base axes. Cached on the robot; refuses (one line)
    a robot without link inertials."""
    cached = robot.__dict__.get("_gravity_pack")
    if cached is not None:
        return cached
    require_inertials(robot)
    mass, com = link_inertials(robot)
    n = robot.n
    M = np.zeros((n + 1, 4))
    M[:n, 0] = mass
    M[:n, 1:] = mass[:, None] * com
    pl = robot.payload
    if pl is not None:
        M[n, 0] = pl.mass
        M[n, 1:] = pl.mass * np.asarray(pl.com, float)
    Mtot = np.cumsum(M[::-1, 0])[::-1][:n].copy()
    out = (np.ascontiguousarray(M), Mtot, np.array(robot.joint_compliance, dtype=float),
           np.array(robot.gravity, dtype=float))
    robot.__dict__["_gravity_pack"] = out
    return out


# ---------------------------------------------------------------------- gravity torque and sag
def gravity_torque_numpy(robot: "Robot", q: ArrayLike) -> Array:
    """Pure-numpy reference of :func:`gravity_torque`: ``g(q)`` (..., n) N m."""
    q = np.asarray(q, dtype=float)
    M, Mtot, _, g = _pack(robot)
    n = robot.n
    R, p = kin.joint_frames(robot.chain, q)
    S = M[n, 0] * p[..., n, :] + np.einsum("...ij,j->...i", R[..., n, :, :], M[n, 1:])
    tau = np.empty(q.shape[:-1] + (n,))
    kinds = robot.chain.kinds
    for k in range(n - 1, -1, -1):
        S = S + M[k, 0] * p[..., k, :] + np.einsum("...ij,j->...i", R[..., k, :, :], M[k, 1:])
        z = R[..., k, :, 2]
        if kinds[k] == kin.REVOLUTE:
            tau[..., k] = -np.einsum("...i,...i->...", z, np.cross(S - Mtot[k] * p[..., k, :], g))
        else:
            tau[..., k] = -Mtot[k] * (z @ g)
    return tau


def gravity_torque(robot: "Robot", q: ArrayLike) -> Array:
    """Generalised gravity torque ``g(q)`` (..., n) N m (N for prismatic joints) of the links and
    the payload, Pinocchio's sign (the torque that holds the arm); q (..., n) rad, unchecked."""
    pack = _pack(robot)
    if kin.use_compiled():
        from ._kernels import gravity as gk

        return gk.gravity_sag(robot.chain, pack, q, None, want_dx=False)[0]
    return gravity_torque_numpy(robot, q)


def payload_wrench(robot: "Robot", q: ArrayLike) -> Array:
    """The payload's weight as a wrench on the tool (..., 6) at the TCP point, base axes
    (N, N m): ``[m g_vec, (R_base_tcp com) x m g_vec]``; zeros without a payload."""
    q = np.asarray(q, dtype=float)
    pl = robot.payload
    out = np.zeros(q.shape[:-1] + (6,))
    if pl is None or pl.mass == 0:
        return out
    T = robot.fk(q, check=False)
    f = pl.mass * np.asarray(robot.gravity, float)
    r = T[..., :3, :3] @ np.asarray(pl.com, float)
    out[..., :3] = f
    out[..., 3:] = np.cross(r, f)
    return out


def gravity_deflection(robot: "Robot", q: ArrayLike, wrench: ArrayLike | None = None) -> tuple[Array, Array]:
    """VJM gravity sag at the TCP, first order: ``(g(q) (..., n) N m, dX (..., 6))`` with
    ``dX = J C_q (J^T F - g(q))`` (m, rad; TCP point, base axes); ``wrench`` F (..., 6) N, N m at
    the TCP in base axes (None: gravity alone). q (..., n) rad, unchecked."""
    pack = _pack(robot)
    q = np.asarray(q, dtype=float)
    if kin.use_compiled():
        from ._kernels import gravity as gk

        return gk.gravity_sag(robot.chain, pack, q, wrench)
    tau = gravity_torque_numpy(robot, q)
    J = robot.jacobian(q, check=False)
    t = -tau
    if wrench is not None:
        t = t + np.einsum("...ji,...j->...i", J, np.asarray(wrench, float))
    dX = np.einsum("...ij,...j->...i", J, robot.joint_compliance * t)
    return tau, dX


# ---------------------------------------------------------------------- equilibrium and compensation
@dataclass(frozen=True)
class Equilibrium:
    """The links' position under commanded joints, solved from eq. (1) without linearising.

    Attributes:
        q: (n,) rad, the links' equilibrium configuration.
        theta: (n,) rad, the commanded (motor-side) joint positions.
        torque: (n,) N m, ``g(q) - J(q)^T F`` at the equilibrium (the joint springs' load).
        residual: N m, ``max |K_q (theta - q) - g(q) + J(q)^T F|`` over the joints with a finite
            stiffness (rigid joints: ``q = theta`` exactly).
        iterations: fixed-point iterations used.
    """

    q: Array
    theta: Array
    torque: Array
    residual: float
    iterations: int


def _joint_load(robot: "Robot", q: Array, F_base: Array | None, gravity: bool) -> Array:
    """``g(q) - J(q)^T F`` (..., n) N m; F (6,) or (..., 6) on the tool at the TCP, base axes."""
    q = np.asarray(q, dtype=float)
    t = gravity_torque(robot, q) if gravity else np.zeros(q.shape)
    if F_base is not None:
        J = robot.jacobian(q, check=False)
        t = t - np.einsum("...ji,...j->...i", J, np.broadcast_to(F_base, q.shape[:-1] + (6,)))
    return t


def solve_equilibrium(robot: "Robot", theta: ArrayLike, wrench: ArrayLike | None = None, *,
                      gravity: bool = True, tol: float = 1e-13, max_iter: int = 200) -> Equilibrium:
    """Solve ``K_q (theta - q) = g(q) - J(q)^T F`` for the links' configuration q; theta (n,) or a
    batch (..., n) rad (then every field of the result has that batch; ``residual`` is the largest).

    Fixed-point iteration ``q <- theta - C_q (g(q) - J(q)^T F)``: a contraction where the joint
    stiffness dominates the gravity and wrench stiffness (``|C_q d(g - J^T F)/dq| < 1``), linear
    rate about that ratio (1e-2 for typical arms). ``wrench`` (6,) or (..., 6) N, N m on the tool at
    the TCP point in base axes, held fixed in base axes while the arm deflects.

    Raises:
        IncompatibleError: no convergence (the arm buckles under its load: gravity is stiffer
            than the joints, or the iteration diverges).
    """
    th = np.asarray(theta, dtype=float)
    F = None if wrench is None else np.asarray(wrench, dtype=float)
    c = robot.joint_compliance
    q = th.copy()
    step = np.inf
    for it in range(1, max_iter + 1):
        q_new = th - c * _joint_load(robot, q, F, gravity)
        step = float(np.max(np.abs(q_new - q))) if q.size else 0.0
        q = q_new
        if not np.isfinite(step):
            break
        if step <= tol * max(1.0, float(np.max(np.abs(q))) if q.size else 1.0):
            break
    else:
        step = np.inf
    if not np.isfinite(step):
        raise IncompatibleError(f"{robot.name}: the elastic-joint equilibrium did not converge in {max_iter} "
                                "iterations: the load is too large for the joint stiffness (the arm would buckle)")
    t = _joint_load(robot, q, F, gravity)
    k = np.where(c > 0, 1.0 / np.where(c > 0, c, 1.0), 0.0)
    res = float(np.max(np.abs(np.where(c > 0, k * (th - q) - t, 0.0)))) if q.size else 0.0
    return Equilibrium(q=q, theta=th, torque=t, residual=res, iterations=it)


@dataclass(frozen=True)
class Compensation:
    """A compensated joint command and the TCP error it removes, for one configuration (n,) or a
    batch (N, n) (every field then has the batch; the residuals are (N,)).

    Attributes:
        q_nominal: (n,) rad, the configuration the program asks for (links' target).
        q_command: (n,) rad, what to send to the controller (motor-side positions).
        torque: (n,) N m, the joint load ``g(q) - J^T F`` at the nominal configuration (gravity
            with payload, and the process wrench; which are included: ``gravity``, ``process``).
        error_uncompensated: (6,) TCP error [m, rad] (TCP point, base axes) when ``q_nominal`` is
            commanded, first order ``J C_q (J^T F - g)`` (:func:`gravity_deflection`).
        error_uncompensated_exact: (6,) the same from the solved equilibrium (position difference
            and the rotation vector of ``R_nominal^T R``, base axes).
        error_compensated: (6,) TCP error when ``q_command`` is commanded, from the solved
            equilibrium (zero up to round-off for the VJM, whose compensation is exact).
        residual_position, residual_rotation: norms of ``error_compensated``, m and rad.
        exact: True when the compensation is exact within the model (VJM); False for models with
            compliant links/tool/base (first order there).
        iterations: fixed-point iterations of the equilibrium solve.
        outside_limits: () or (N,) bool, ``q_command`` beyond a joint limit (by more than 1e-9):
            the controller will refuse or clip that command.
        load_ratio: (n,) ``|torque| / effort_limit`` (the joint-torque check of thesis table 5.2
            with the real load; > 1: the joint cannot hold it); NaN where no limit is known.
    """

    q_nominal: Array
    q_command: Array
    torque: Array
    error_uncompensated: Array
    error_uncompensated_exact: Array
    error_compensated: Array
    residual_position: float | Array
    residual_rotation: float | Array
    gravity: bool
    process: bool
    exact: bool
    iterations: int
    load_ratio: Array
    outside_limits: Array = None  # type: ignore[assignment]

    def describe(self) -> dict[str, Any]:
        """What outputs record: the flags, the largest correction (rad), the largest uncompensated
        error and the largest residual (m, rad; TCP point, base axes), the largest load ratio."""
        e = np.asarray(self.error_uncompensated_exact).reshape(-1, 6)
        return {"gravity": self.gravity, "process": self.process, "exact": self.exact,
                "model": "VJM elastic joints: q_command = q + C_q (g(q) - J^T F)"
                         + ("" if self.exact else " - J^+ dX_rest (first order for link/tool/base compliances)"),
                "max_correction": float(np.max(np.abs(np.asarray(self.q_command) - np.asarray(self.q_nominal)))),
                "max_error_uncompensated_position": float(np.max(np.linalg.norm(e[:, :3], axis=-1))),
                "max_error_uncompensated_rotation": float(np.max(np.linalg.norm(e[:, 3:], axis=-1))),
                "max_residual_position": float(np.max(self.residual_position)),
                "max_residual_rotation": float(np.max(self.residual_rotation)),
                "max_load_ratio": float(np.nanmax(self.load_ratio)) if np.any(np.isfinite(self.load_ratio)) else None,
                "commands_outside_limits": int(np.count_nonzero(self.outside_limits)),
                "units": "rad, m, rad, 1", "point": "tcp", "axes": "base"}


def _pose_error(T: Array, T0: Array) -> Array:
    """``[p - p0, rotvec(R R0^T)]`` (..., 6) in base axes (m, rad)."""
    from scipy.spatial.transform import Rotation

    T = np.asarray(T, float)
    T0 = np.broadcast_to(T0, T.shape)
    d = np.empty(T.shape[:-2] + (6,))
    d[..., :3] = T[..., :3, 3] - T0[..., :3, 3]
    Rr = np.einsum("...ij,...kj->...ik", T[..., :3, :3], T0[..., :3, :3]).reshape(-1, 3, 3)
    d[..., 3:] = Rotation.from_matrix(Rr).as_rotvec().reshape(T.shape[:-2] + (3,))
    return d


def compensate(robot: "Robot", q_nominal: ArrayLike, wrench: ArrayLike | None = None, *,
               gravity: bool = True, wrench_axes: Literal["base", "tcp"] = "tcp") -> Compensation:
    """The joint command that puts the TCP on its nominal pose under gravity and a process wrench.

    ``theta = q_d + C_q (g(q_d) - J(q_d)^T F)`` (exact for the VJM: ``q = q_d`` solves eq. 1).
    For models with compliant links, tool or base the non-joint part ``dX_rest`` of the model's
    deflection is removed to first order by ``theta -= J^+ dX_rest`` (least squares; min-norm for
    redundant arms), and the reported residual is the first-order prediction's.

    Args:
        q_nominal: (n,) or (N, n) rad, within the joint limits.
        wrench: process wrench on the tool (6,) or (N, 6) N, N m at the TCP, in ``wrench_axes`` at
            the nominal pose (``"tcp"``, the convention of every command and config, or
            ``"base"``); None: none.
        gravity: include the gravity load (links and payload); needs inertials.
    """
    q = robot.check_q(q_nominal)
    if q.ndim not in (1, 2):
        raise InputError(f"compensate takes one configuration (n,) or a batch (N, n), got shape {q.shape}")
    if gravity:
        require_inertials(robot, "gravity compensation")
    T0 = robot.fk(q)
    F = None
    if wrench is not None:
        F = np.broadcast_to(check_wrench(wrench).astype(float), q.shape[:-1] + (6,)).copy()
        if wrench_axes == "tcp":
            R = T0[..., :3, :3]
            F = np.concatenate([np.einsum("...ij,...j->...i", R, F[..., :3]),
                                np.einsum("...ij,...j->...i", R, F[..., 3:])], axis=-1)
        elif wrench_axes != "base":
            raise InputError(f"wrench_axes must be 'base' or 'tcp', got {wrench_axes!r}")
    tau = _joint_load(robot, q, F, gravity)
    theta = q + robot.joint_compliance * tau
    J = robot.jacobian(q, check=False)
    dX_joint = np.einsum("...ij,...j->...i", J, -robot.joint_compliance * tau)
    model = robot.stiffness_model
    exact = model.name == "vjm"
    rest = np.zeros(q.shape[:-1] + (6,))
    if not exact:
        # the whole model's first-order deflection: gravity (its own method) plus the wrench
        dX_model = model.gravity_deflection(robot, q, axes="base") if gravity else np.zeros_like(rest)
        if F is not None:
            dX_model = dX_model + model.deflection(robot, q, F, axes="base")
        rest = dX_model - dX_joint
        theta = theta - np.einsum("...ij,...j->...i", np.linalg.pinv(J), rest)
    eq0 = solve_equilibrium(robot, q, F, gravity=gravity)
    err0 = _pose_error(robot.fk(eq0.q, check=False), T0) + rest
    eq1 = solve_equilibrium(robot, theta, F, gravity=gravity)
    # the joints land exactly (VJM); the rest of a richer model is its first-order prediction
    err1 = _pose_error(robot.fk(eq1.q, check=False), T0) + rest
    lim = np.asarray(robot.effort_limit, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(np.isfinite(lim) & (lim > 0), np.abs(tau) / np.where(lim > 0, lim, 1.0), np.nan)
    rp = np.linalg.norm(err1[..., :3], axis=-1)
    rr = np.linalg.norm(err1[..., 3:], axis=-1)
    return Compensation(q_nominal=q, q_command=theta, torque=tau, error_uncompensated=dX_joint + rest,
                        error_uncompensated_exact=err0, error_compensated=err1,
                        residual_position=float(rp) if q.ndim == 1 else rp,
                        residual_rotation=float(rr) if q.ndim == 1 else rr,
                        gravity=bool(gravity), process=F is not None, exact=exact,
                        iterations=eq1.iterations, load_ratio=ratio,
                        outside_limits=np.any((theta < robot.lower - 1e-9) | (theta > robot.upper + 1e-9), axis=-1))


def process_wrench(process) -> Array | None:
    """The mean process wrench (6,) N, N m at the TCP in TCP axes, or None without one."""
    w = getattr(process, "wrench", None)
    return None if w is None else np.asarray(w.mean, dtype=float)


def check_compensation(robot: "Robot", gravity: bool, process_flag: bool, process, where: str = "compensate") -> None:
    """Refuse a ``compensate:`` section that cannot be honoured, in one line: gravity without link
    inertials, process without a process wrench.

    Raises:
        ConfigError: naming the field.
    """
    if gravity:
        require_inertials(robot, f"{where}.gravity")
    if process_flag and process_wrench(process) is None:
        raise ConfigError(f"{where}.process: the process has no wrench to compensate; give process.wrench "
                          "or set compensate.process: false")
