"""Viewer logic without a browser: deflected configurations, geometry poses, ellipsoids, metric.

Everything here is plain NumPy/Pinocchio so that it is unit-tested without viser or a browser.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import metrics
from ..errors import InputError, ShapeError
from ..process.tolerance import cylinder
from ..stiffness import ElementDeflections
from ..stiffness.deflected import DeflectedFrames, deflected_frames

__all__ = [
    "GeometryPose",
    "cylinder_tolerance_matrix",
    "tolerance_metric",
    "geometry_poses",
    "wrench_in_base",
    "ellipsoid_from_quadratic_form",
    "compliance_ellipsoid",
    "DeflectionState",
    "compute_state",
]


def cylinder_tolerance_matrix(radius: float = 0.5e-3, length: float = 5e-3) -> np.ndarray:
    """Drilling (cylinder) tolerance ``T`` (6, 6) at the TCP in TCP axes, thesis eq. C.17.

    The tip and a point ``length`` up the tool axis may move laterally by at most ``radius`` (m).
    Built by :func:`stiffopt.process.tolerance.cylinder`. Units 1/m^2, 1/(m rad), 1/rad^2.
    """
    return np.asarray(cylinder(radius=float(radius), length=float(length)).matrix,
                      dtype=float)


def tolerance_metric(C_tcp, T, F_tcp) -> np.ndarray:
    """Tolerance metric ``m = sqrt(dX^T T dX)``, ``dX = C_x F`` (eq. 3.11, C.1); shape (...).

    All at the TCP point in TCP axes; computed by :func:`stiffopt.metrics.tolerance`.

    Args:
        C_tcp: (..., 6, 6) compliance at the TCP, TCP axes.
        T: (6, 6) tolerance matrix, TCP axes.
        F_tcp: (..., 6) wrench at the TCP, TCP axes, N and N m.
    """
    return np.asarray(metrics.tolerance(C_tcp, T, F_tcp), dtype=float)


def wrench_in_base(wrench, R_base_tcp, axes: str) -> np.ndarray:
    """Re-express a wrench at the TCP given in ``axes`` ("base" or "tcp") in base axes; (6,)."""
    F = np.asarray(wrench, dtype=float)
    if F.shape != (6,):
        raise ShapeError(f"wrench must have 6 values [Fx Fy Fz Mx My Mz], got shape {F.shape}")
    if axes == "base":
        return F.copy()
    if axes == "tcp":
        R = np.asarray(R_base_tcp, dtype=float)
        return np.concatenate([R @ F[:3], R @ F[3:]])
    raise InputError(f"wrench axes must be 'base' or 'tcp', got {axes!r}")


@dataclass(frozen=True)
class GeometryPose:
    """One primitive of the robot's geometry model, posed in the base frame.

    Attributes:
        name: geometry object name (e.g. ``iiwa_link_3_0``).
        kind: ``cylinder`` | ``box`` | ``sphere`` | ``capsule`` | ``mesh``.
        size: cylinder/capsule ``(radius, length)``, box ``(x, y, z)``, sphere ``(radius,)``, m.
        T_base_geom: (4, 4) pose; a cylinder's axis is its local z.
        color: RGB 0..255.
        mesh_path: file for ``mesh`` geometry (else "").
        mesh_scale: (3,) scale of the mesh.
    """

    name: str
    kind: str
    size: tuple[float, ...]
    T_base_geom: np.ndarray
    color: tuple[int, int, int]
    mesh_path: str = ""
    mesh_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)


def _shape(geom) -> tuple[str, tuple[float, ...]]:
    t = type(geom).__name__
    if t == "Cylinder":
        return "cylinder", (float(geom.radius), 2.0 * float(geom.halfLength))
    if t == "Capsule":
        return "capsule", (float(geom.radius), 2.0 * float(geom.halfLength))
    if t == "Box":
        return "box", tuple(float(v) for v in 2.0 * np.asarray(geom.halfSide))
    if t == "Sphere":
        return "sphere", (float(geom.radius),)
    return "mesh", ()


def _joint_frame_offsets(robot) -> dict[int, np.ndarray]:
    """Pinocchio joint id -> the constant pose (4, 4) of that joint's frame in the chain's joint
    frame (:func:`stiffopt.kinematics.joint_frames`, z along the axis); 0 (the universe) -> I."""
    import pinocchio as pin

    data = robot.model.createData()
    q0 = np.zeros(robot.n)
    pin.forwardKinematics(robot.model, data, robot.q_to_pinocchio(q0))
    R, p = robot.joint_frames(q0, check=False)
    out = {0: np.eye(4)}
    for k, name in enumerate(robot.joint_names):
        jid = robot.model.getJointId(name)
        T_c = np.eye(4)
        T_c[:3, :3], T_c[:3, 3] = R[k], p[k]
        out[jid] = np.linalg.solve(T_c, _T_base_world(robot) @ data.oMi[jid].homogeneous)
    return out


def _T_base_world(robot) -> np.ndarray:
    """Pinocchio's world (the description's root) in the robot's base frame (identity unless the
    base link is not the root, e.g. an arm on a torso)."""
    return np.linalg.inv(np.asarray(getattr(robot, "T_world_base", np.eye(4)), dtype=float))


def geometry_poses(robot, q, which: str = "visual", frames=None) -> list[GeometryPose]:
    """Poses of the robot's visual or collision primitives for configuration q (n,).

    Uses Pinocchio's ``updateGeometryPlacements`` on ``robot.model`` and the geometry model.
    Poses are in the robot base (URDF root) frame. With ``frames`` (a
    :class:`stiffopt.stiffness.deflected.DeflectedFrames`) every primitive rides on its joint's
    deflected frame instead (joint, link, tool and base deflections: the deflected robot).
    """
    import pinocchio as pin

    gm = {"visual": robot.visual_model, "collision": robot.collision_model}.get(which)
    if gm is None:
        raise InputError(f"geometry must be 'visual' or 'collision', got {which!r}")
    q = np.asarray(q, dtype=float)
    if q.shape != (robot.n,):
        raise ShapeError(f"q must have shape ({robot.n},), got {q.shape}")
    data = robot.model.createData()
    gdata = pin.GeometryData(gm)
    pin.updateGeometryPlacements(robot.model, data, gm, gdata, robot.q_to_pinocchio(q))
    if frames is not None:
        off = _joint_frame_offsets(robot)
        T_joint = {0: frames.T_base @ _T_base_world(robot)}
        for k, name in enumerate(robot.joint_names):
            T_k = np.eye(4)
            T_k[:3, :3], T_k[:3, 3] = frames.R[k], frames.p[k]
            T_joint[robot.model.getJointId(name)] = T_k @ off[robot.model.getJointId(name)]
    out = []
    for k, g in enumerate(gm.geometryObjects):
        kind, size = _shape(g.geometry)
        c = np.asarray(g.meshColor, dtype=float)[:3]
        color = tuple(int(round(255 * float(np.clip(v, 0, 1)))) for v in c)
        out.append(GeometryPose(
            name=str(g.name), kind=kind, size=size,
            T_base_geom=(_T_base_world(robot) @ np.asarray(gdata.oMg[k].homogeneous, dtype=float) if frames is None
                         else T_joint[int(g.parentJoint)] @ g.placement.homogeneous),
            color=color,  # type: ignore[arg-type]
            mesh_path=str(getattr(g, "meshPath", "")) if kind == "mesh" else "",
            mesh_scale=tuple(float(v) for v in np.asarray(getattr(g, "meshScale", np.ones(3)))),  # type: ignore[arg-type]
        ))
    return out


def ellipsoid_from_quadratic_form(P, free_extent: float) -> tuple[np.ndarray, np.ndarray]:
    """Semi-axes and axes of ``{x : x^T P x <= 1}`` for P (3, 3) symmetric PSD.

    Directions with zero weight are unbounded; they are clipped to ``free_extent`` (m) for drawing.

    Returns:
        ``(radii (3,), R (3, 3))``, R's columns the axis directions (a rotation, det +1).
    """
    P = 0.5 * (np.asarray(P, dtype=float) + np.asarray(P, dtype=float).T)
    w, V = np.linalg.eigh(P)
    tiny = 1e-12 * max(float(np.max(np.abs(w))), 1e-300)
    radii = np.where(w > tiny, 1.0 / np.sqrt(np.maximum(w, tiny)), free_extent)
    if np.linalg.det(V) < 0:
        V[:, 0] = -V[:, 0]
    return radii, V


def compliance_ellipsoid(C, force: float) -> tuple[np.ndarray, np.ndarray]:
    """Translational deflection ellipsoid ``{C_tt f : |f| <= force}``: ``(radii (3,), R (3, 3))``.

    Args:
        C: (6, 6) compliance at the TCP (any axes; R is in the same axes), m/N.
        force: force magnitude, N.
    """
    Ct = np.asarray(C, dtype=float)[:3, :3]
    w, V = np.linalg.eigh(0.5 * (Ct + Ct.T))
    if np.linalg.det(V) < 0:
        V[:, 0] = -V[:, 0]
    return float(force) * np.abs(w), V


@dataclass(frozen=True)
class GravityState:
    """The gravity sag and the compensated command the robot viewer draws (VJM joints, first
    order; see :mod:`stiffopt.gravity`), base frame.

    Attributes:
        tau: (n,) gravity torque ``g(q)`` of the links and the payload, N m.
        dq: (n,) joint sag ``-C_q g(q)``, rad; q_sag: (n,) ``q + scale * dq`` (drawn).
        dX: (6,) TCP sag ``J dq`` (m, rad; TCP point, base axes), not exaggerated.
        T_base_tcp_sag: (4, 4) the exaggerated sagged TCP pose.
        q_command: (n,) compensated command ``q + C_q (g(q) - J^T F)`` (gravity and the wrench),
            rad; q_command_drawn: ``q + scale * (q_command - q)`` (drawn: the arm bent the other way).
    """

    tau: np.ndarray
    dq: np.ndarray
    q_sag: np.ndarray
    dX: np.ndarray
    T_base_tcp_sag: np.ndarray
    q_command: np.ndarray
    q_command_drawn: np.ndarray


def compute_gravity_state(robot, q, F_base, scale: float) -> GravityState:
    """:class:`GravityState` for q (n,) rad, the wrench F_base (6,) at the TCP in base axes (N, N m)
    and the exaggeration ``scale``; refuses (one line) a robot without link inertials."""
    tau = robot.gravity_torque(q, check=False)
    dq = -robot.joint_compliance * tau
    J = robot.jacobian(q, check=False)
    q_sag = q + scale * dq
    q_cmd = q + robot.joint_compliance * (tau - J.T @ np.asarray(F_base, float))
    return GravityState(tau=tau, dq=dq, q_sag=q_sag, dX=J @ dq, T_base_tcp_sag=robot.fk(q_sag, check=False),
                        q_command=q_cmd, q_command_drawn=q + scale * (q_cmd - q))


@dataclass(frozen=True)
class DeflectionState:
    """Everything the robot viewer draws for one (q, wrench, scale), base frame unless noted.

    Attributes:
        q: (n,) rad; dq: (n,) joint deflection ``C_q J^T F`` (eq. B.6), rad;
        q_deflected: (n,) ``q + scale * dq``; scale: exaggeration.
        deflections: the stiffness model's per-element deflections (joints, links, tool, base).
        frames: the deflected robot drawn (:func:`stiffopt.stiffness.deflected_frames` of
            ``deflections`` times ``scale``); equals ``FK(q_deflected)`` for a VJM model.
        F_base: (6,) wrench at the TCP in base axes; F_tcp: the same in TCP axes.
        T_base_tcp, T_base_tcp_deflected: (4, 4) nominal and exaggerated deflected TCP poses.
        dX_tcp: (6,) predicted TCP deflection ``C_x F`` in TCP axes, m and rad (eq. 2.5).
        C_tcp: (6, 6) compliance at the TCP, TCP axes.
        metric: tolerance metric ``m`` (eq. 3.11) of ``dX_tcp`` against ``T``.
        compliance_radii, compliance_R: deflection ellipsoid for |f| = |F_force| (or 1 N),
            exaggerated by ``scale``, axes in base axes (m).
        tolerance_radii, tolerance_R: translational tolerance region ``x^T T_tt x <= 1``,
            exaggerated by ``scale``, axes in base axes (m); free directions clipped.
    """

    q: np.ndarray
    dq: np.ndarray
    q_deflected: np.ndarray
    scale: float
    F_base: np.ndarray
    F_tcp: np.ndarray
    T_base_tcp: np.ndarray
    T_base_tcp_deflected: np.ndarray
    dX_tcp: np.ndarray
    C_tcp: np.ndarray
    metric: float
    compliance_radii: np.ndarray
    compliance_R: np.ndarray
    tolerance_radii: np.ndarray | None
    tolerance_R: np.ndarray | None
    deflections: ElementDeflections | None = None
    frames: DeflectedFrames | None = None
    gravity: GravityState | None = None


def compute_state(robot, q, wrench, scale: float, tolerance=None, wrench_axes: str = "base",
                  free_extent: float = 0.05, gravity: bool = False) -> DeflectionState:
    """Compute the viewer state for one configuration and wrench.

    Args:
        robot: a :class:`stiffopt.Robot`.
        q: (n,) rad, within limits.
        wrench: (6,) ``[Fx Fy Fz Mx My Mz]`` at the TCP in ``wrench_axes``, N and N m.
        scale: exaggeration of the drawn deflection (>= 0).
        tolerance: (6, 6) tolerance matrix at the TCP in TCP axes (or an object with ``.matrix``);
            None: no tolerance, metric NaN.
        wrench_axes: ``"base"`` or ``"tcp"``.
        free_extent: drawn half-length (m, before exaggeration is irrelevant: it is in metres of
            the scene) of tolerance directions that are not constrained.
        gravity: also the gravity sag and the compensated command (:class:`GravityState`).
    """
    q = robot.check_q(q)
    if q.shape != (robot.n,):
        raise ShapeError(f"q must have shape ({robot.n},), got {q.shape}")
    scale = float(scale)
    if not np.isfinite(scale) or scale < 0:
        raise InputError(f"scale = {scale!r}; must be a finite number >= 0")
    T_base_tcp = robot.fk(q, check=False)
    R = T_base_tcp[:3, :3]
    F_base = wrench_in_base(wrench, R, wrench_axes)
    if not np.all(np.isfinite(F_base)):
        raise InputError("wrench contains NaN or inf")
    F_tcp = np.concatenate([R.T @ F_base[:3], R.T @ F_base[3:]])
    parts = robot.element_deflections(q, F_base, check=False)  # the model's, eq. B.6 for the joints
    dq = parts.dq
    q_def = q + scale * dq
    frames = deflected_frames(robot, q, parts, scale)
    T_def = frames.T_base_tcp
    C_tcp = robot.compliance(q, axes="tcp", check=False)
    dX_tcp = robot.deflection(q, F_tcp, axes="tcp", check=False)
    fmag = float(np.linalg.norm(F_base[:3])) or 1.0
    radii_c, Rc = compliance_ellipsoid(C_tcp, fmag)
    Tm = None
    if tolerance is not None:
        Tm = np.asarray(getattr(tolerance, "matrix", tolerance), dtype=float)
        if Tm.shape != (6, 6):
            raise ShapeError(f"tolerance matrix must have shape (6, 6), got {Tm.shape}")
        metric = float(tolerance_metric(C_tcp, Tm, F_tcp))
        radii_t, Rt = ellipsoid_from_quadratic_form(Tm[:3, :3], free_extent / max(scale, 1e-12))
        radii_t, Rt = scale * radii_t, R @ Rt
    else:
        metric = float("nan")
        radii_t = Rt = None
    return DeflectionState(
        q=q, dq=dq, q_deflected=q_def, scale=scale, F_base=F_base, F_tcp=F_tcp,
        T_base_tcp=T_base_tcp, T_base_tcp_deflected=T_def, dX_tcp=dX_tcp, C_tcp=C_tcp,
        metric=metric, compliance_radii=scale * radii_c, compliance_R=R @ Rc,
        tolerance_radii=radii_t, tolerance_R=Rt, deflections=parts, frames=frames,
        gravity=compute_gravity_state(robot, q, F_base, scale) if gravity else None,
    )
