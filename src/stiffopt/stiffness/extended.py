"""VJM with link, tool and base compliance (thesis 7.8), in the screw formulation of appendix A.

The robot is a series of compliant elements between rigid bodies, from the ground to the TCP:
the base mounting, then for each joint ``k`` its spring ``c_k`` (eq. B.3) and the link ``k`` it
moves, then the tool. Every element carries the whole TCP wrench (a serial chain is statically
determinate), so each element ``e`` with compliance ``C_e`` at its point ``P_e`` in its axes adds

    ``C_x += xH^{base,e}_{TCP,P_e} C_e wH^{e,base}_{P_e,TCP}``          (eq. A.37, A.38)

and the TCP compliance is the sum (the series rule: move each compliance to the TCP, add).
The joints give ``J C_q J^T`` (eq. B.10), the other elements move with the frames they are
attached to (base frame, joint frame ``k``, TCP frame), so ``C_x`` depends on ``q``.

Frames: a link element is stated in the URDF frame of the child link of its joint; the beam
model places it at the link's distal point (the next joint's origin, the tip for the last link)
with beam axes x along the link (from its joint origin to that point), z along the joint axis
projected normal to x (the joint frame's x axis when the joint axis is along the link).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from .. import kinematics as kin
from .. import screw
from ..configfile import format_validation_error
from ..errors import ConfigError, InputError, UnknownNameError, suggest
from .base import (Array, Axes, ElementDeflections, StiffnessModel, check_axes, check_wrench,
                   expected_from_tolerance, tcp_axes_matrix)
from .deflected import distal_points
from .elements import ComplianceSpec, LinkSpec, axes_change
from .vjm import vjm_compliance

if TYPE_CHECKING:
    from ..robot import Robot


class _LazyKernels:
    """The compiled kernels module, imported on first use (numba is not loaded by ``import stiffopt``)."""

    def __getattr__(self, name):
        from .._kernels import extended as _extended_kernels

        return getattr(_extended_kernels, name)


_xk = _LazyKernels()

__all__ = ["ExtendedVJM", "ExtendedSpec", "BoundElements", "link_names"]

BASE = -1  # element frame index of the robot base (fixed to the ground)


class ExtendedSpec(BaseModel):
    """Parameters of :class:`ExtendedVJM`: ``links`` by URDF link name, ``tool``, ``base``."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    links: dict[str, LinkSpec] = {}
    tool: ComplianceSpec | None = None
    base: ComplianceSpec | None = None


@dataclass(frozen=True)
class BoundElements:
    """The elements of an :class:`ExtendedVJM` on one robot, as arrays.

    Attributes:
        frame: (m,) int64: ``-1`` base frame, ``k`` chain joint frame ``k`` (z = joint axis, after
            the joint's motion), ``n`` the TCP frame.
        point: (m, 3) the element's point in that frame, m.
        C: (m, 6, 6) its compliance at that point in that frame's axes.
        link: (m,) int64: the link index ``k`` of a link element, ``-1`` for base, ``n`` for tool.
        distal: (n, 3) distal point of each link in its joint frame, m.
    """

    frame: np.ndarray
    point: np.ndarray
    C: np.ndarray
    link: np.ndarray
    distal: np.ndarray


def link_names(robot: "Robot") -> list[str]:
    """URDF name of the child link of each chain joint (the link joint ``k`` moves), base to tip."""
    m = robot.model
    out = []
    for name in robot.joint_names:
        jid = m.getJointId(name)
        body = [f.name for f in m.frames if f.parentJoint == jid and int(f.type) == _BODY]
        out.append(body[0] if body else name)
    return out


_BODY = 8  # pinocchio.FrameType.BODY


def _link_frame_offsets(robot: "Robot") -> np.ndarray:
    """(n, 3, 3): rotation of each URDF link frame in the chain's joint frame (a constant)."""
    import pinocchio as pin  # heavy; needed once per robot and model

    m = robot.model
    data = m.createData()
    q0 = np.zeros(robot.n)
    pin.forwardKinematics(m, data, pin.neutral(m))  # the chain's q = 0 (continuous joints: cos 1, sin 0)
    pin.updateFramePlacements(m, data)
    Rc, pc = kin.joint_frames(robot.chain, q0)
    out = np.empty((robot.n, 3, 3))
    for k, name in enumerate(link_names(robot)):
        fid = m.getFrameId(name)
        T = data.oMf[fid].homogeneous
        off = Rc[k].T @ (T[:3, 3] - pc[k])
        if np.linalg.norm(off) > 1e-9:
            raise InputError(f"link {name!r}: its URDF frame is not at its joint's origin "
                             f"(offset {np.linalg.norm(off):.3g} m); give its compliance in another link")
        out[k] = Rc[k].T @ T[:3, :3]
    return out


def _beam_axes(d: np.ndarray) -> np.ndarray:
    """Beam axes (3, 3) in the joint frame: x along ``d``, z along the joint axis (e_z) normal to x."""
    x = d / np.linalg.norm(d)
    z = np.array([0.0, 0.0, 1.0]) - x[2] * x
    if np.linalg.norm(z) < 1e-6:
        z = np.array([1.0, 0.0, 0.0]) - x[0] * x
    z /= np.linalg.norm(z)
    return np.column_stack([x, np.cross(z, x), z])


class ExtendedVJM(StiffnessModel):
    """Joint springs (the robot's ``joint_compliance``) plus link, tool and base compliances.

    Args:
        links: URDF link name -> :class:`~stiffopt.stiffness.elements.LinkSpec` (or its dict):
            ``{beam: {...}}`` or ``{matrix | diagonal, xyz, rpy}`` in the URDF link frame.
            Links not named are rigid.
        tool: :class:`~stiffopt.stiffness.elements.ComplianceSpec` in the TCP frame (default at
            the TCP, TCP axes), or None (rigid tool).
        base: the mounting compliance in the base frame (default at its origin), or None.

    YAML: ``robot: {stiffness: {model: extended_vjm, links: {...}, tool: {...}, base: {...}}}``.
    """

    name: ClassVar[str] = "extended_vjm"
    linear: ClassVar[bool] = True

    def __init__(self, links: dict | None = None, tool: Any = None, base: Any = None, **unknown: Any) -> None:
        data = {"links": links or {}, "tool": tool, "base": base, **unknown}  # unknown keys: named by pydantic
        try:
            self.spec = ExtendedSpec.model_validate(
                {k: (v.model_dump() if isinstance(v, BaseModel) else v) for k, v in data.items()})
        except ValidationError as exc:
            raise ConfigError(f"stiffness {self.name}: {format_validation_error(exc, ExtendedSpec)}") from None
        self._bound: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

    def __getstate__(self):
        return {"spec": self.spec}

    def __setstate__(self, state):
        self.spec = state["spec"]
        self._bound = weakref.WeakKeyDictionary()

    def params(self) -> dict[str, Any]:
        d = self.spec.model_dump(exclude_none=True, exclude_defaults=True)
        return {k: d.get(k) for k in ("links", "tool", "base") if k in d}

    @classmethod
    def example_params(cls) -> dict[str, Any]:
        beam = {"section": {"type": "circle", "outer_diameter": 0.14, "inner_diameter": 0.11},
                "E": 70e9, "G": 26e9, "shear": True}
        return {"links": {"iiwa_link_2": {"beam": beam}, "iiwa_link_4": {"beam": beam},
                          "iiwa_link_5": {"diagonal": [1e-8, 1e-8, 2e-9, 2e-7, 2e-7, 1e-7],
                                          "xyz": [0.0, 0.0, 0.1]}},
                "tool": {"diagonal": [3e-7, 3e-7, 5e-8, 2e-6, 2e-6, 1e-6]},
                "base": {"diagonal": [1e-9, 1e-9, 1e-9, 5e-9, 5e-9, 5e-9], "xyz": [0.0, 0.0, -0.05]}}

    # ------------------------------------------------------------------ binding to a robot
    def check_robot(self, robot: "Robot") -> None:
        self.bind(robot)

    def bind(self, robot: "Robot") -> BoundElements:
        """The elements on ``robot`` as arrays (computed once per robot, cached)."""
        b = self._bound.get(robot)
        if b is None:
            b = self._build(robot)
            self._bound[robot] = b
        return b

    def _build(self, robot: "Robot") -> BoundElements:
        n = robot.n
        names = link_names(robot)
        distal = distal_points(robot)
        frame, point, C, link = [], [], [], []
        if self.spec.base is not None:
            p, Cb = self.spec.base.in_frame()
            frame.append(BASE), point.append(p), C.append(Cb), link.append(-1)
        offsets = _link_frame_offsets(robot) if self.spec.links else None
        for lname, ls in self.spec.links.items():
            if lname not in names:
                raise UnknownNameError(suggest(f"link in stiffness {self.name} links (links moved by a "
                                               f"joint of {robot.name})", lname, names))
            k = names.index(lname)
            if ls.beam is not None:
                d = distal[k]
                L = float(np.linalg.norm(d))
                if L < 1e-9:
                    raise InputError(f"stiffness {self.name} links.{lname}: the link has zero length between "
                                     "its joint origins; give its compliance as matrix or diagonal")
                Ck = axes_change(ls.beam.compliance(L), _beam_axes(d))
                p = d
            else:
                pl, Cl = ls.in_frame()
                p, Ck = offsets[k] @ pl, axes_change(Cl, offsets[k])
            frame.append(k), point.append(p), C.append(Ck), link.append(k)
        if self.spec.tool is not None:
            p, Ct = self.spec.tool.in_frame()
            frame.append(n), point.append(p), C.append(Ct), link.append(n)
        return BoundElements(frame=np.asarray(frame, dtype=np.int64).reshape(-1),
                             point=np.asarray(point, dtype=float).reshape(-1, 3),
                             C=np.asarray(C, dtype=float).reshape(-1, 6, 6),
                             link=np.asarray(link, dtype=np.int64).reshape(-1),
                             distal=distal)

    # ------------------------------------------------------------------ the model
    def compliance(self, robot: "Robot", q: Array, axes: Axes = "base") -> Array:
        tcp = check_axes(axes)
        b = self.bind(robot)
        q = np.asarray(q, dtype=float)
        if kin.use_compiled():
            return _xk.compliance(robot.chain, robot.joint_compliance, b, q, tcp)
        return compliance_numpy(robot.chain, robot.joint_compliance, b, q, tcp)

    def deflection(self, robot: "Robot", q: Array, wrench: Array, axes: Axes = "base") -> Array:
        tcp = check_axes(axes)
        F = check_wrench(wrench)
        b = self.bind(robot)
        q = np.asarray(q, dtype=float)
        if kin.use_compiled():
            return _xk.deflection(robot.chain, robot.joint_compliance, b, q, F, tcp)
        C = compliance_numpy(robot.chain, robot.joint_compliance, b, q, tcp)
        return (C @ F[..., None])[..., 0]

    def element_deflections(self, robot: "Robot", q: Array, wrench: Array) -> ElementDeflections:
        F = check_wrench(wrench)
        return element_deflections_numpy(robot.chain, robot.joint_compliance, self.bind(robot),
                                         np.asarray(q, dtype=float), F)

    def tolerance_metric(self, robot: "Robot", q: Array, T_tol: Array, wrench: Array) -> Array:
        if kin.use_compiled():
            return _xk.tolerance(robot.chain, robot.joint_compliance, self.bind(robot),
                                 np.asarray(q, dtype=float), T_tol, wrench)
        return StiffnessModel.tolerance_metric(self, robot, q, T_tol, wrench)

    def expected_tolerance(self, robot: "Robot", q: Array, T_tol: Array, mean: Array, cov: Array) -> Array:
        if kin.use_compiled():
            # rank(cov) + 1 fused q -> m passes (eq. C.25 factored) are cheaper than C_x up to rank 5
            e = expected_from_tolerance(self, robot, q, T_tol, mean, cov, max_rank=5)
            if e is not None:
                return e
            return _xk.expected(robot.chain, robot.joint_compliance, self.bind(robot),
                                np.asarray(q, dtype=float), T_tol, mean, cov)
        return StiffnessModel.expected_tolerance(self, robot, q, T_tol, mean, cov)


# ---------------------------------------------------------------------- numpy reference (the oracle)
def _element_frames(chain, b: BoundElements, q: Array):
    """Per element: rotation (..., m, 3, 3) of its frame and its point (..., m, 3), base frame;
    and the TCP pose parts (..., 3, 3), (..., 3)."""
    Rs, ps = kin.joint_frames(chain, q)  # (..., n+1, 3, 3), (..., n+1, 3); entry n = TCP
    batch = q.shape[:-1]
    m = b.frame.shape[0]
    Re = np.empty(batch + (m, 3, 3))
    oe = np.empty(batch + (m, 3))
    for i, f in enumerate(b.frame):
        if f == BASE:
            Re[..., i, :, :] = np.eye(3)
            oe[..., i, :] = 0.0
        else:
            Re[..., i, :, :] = Rs[..., f, :, :]
            oe[..., i, :] = ps[..., f, :]
    pe = oe + (Re @ b.point[..., None])[..., 0]
    return Re, pe, Rs[..., -1, :, :], ps[..., -1, :]


def compliance_numpy(chain, c_q: Array, b: BoundElements, q: Array, tcp_axes: bool = False) -> Array:
    """Reference ``C_x`` (..., 6, 6) at the TCP: ``J C_q J^T`` plus every element moved to the TCP
    with :func:`stiffopt.screw.transform_compliance` (eq. A.37) and summed (series rule)."""
    _, J = kin.fk_and_jacobian_numpy(chain, q)
    parts = [vjm_compliance(J, c_q)]
    if b.frame.size:
        Re, pe, R_tcp, p_tcp = _element_frames(chain, b, q)
        r = (np.swapaxes(Re, -1, -2) @ (p_tcp[..., None, :] - pe)[..., None])[..., 0]  # P_e -> TCP in e axes
        parts.append(screw.transform_compliance(b.C, Re, r).sum(axis=-3))
    C = screw.combine_series(*parts)
    if tcp_axes:
        T = kin.fk_numpy(chain, q)
        H = tcp_axes_matrix(T[..., :3, :3])
        C = np.swapaxes(H, -1, -2) @ C @ H
    return C


def element_deflections_numpy(chain, c_q: Array, b: BoundElements, q: Array, F: Array) -> ElementDeflections:
    """Per-element deflections (base axes) under ``F`` (..., 6) at the TCP in base axes."""
    _, J = kin.fk_and_jacobian_numpy(chain, q)
    batch = np.broadcast_shapes(q.shape[:-1], F.shape[:-1])
    J = np.broadcast_to(J, batch + J.shape[-2:])
    F = np.broadcast_to(F, batch + (6,))
    n = chain.n
    dq = c_q * (np.swapaxes(J, -1, -2) @ F[..., None])[..., 0]  # eq. B.6
    tcp = (J @ dq[..., None])[..., 0]
    links = np.zeros(batch + (n, 6))
    tool = np.zeros(batch + (6,))
    base = np.zeros(batch + (6,))
    if b.frame.size:
        qb = np.broadcast_to(q, batch + (n,))
        Re, pe, R_tcp, p_tcp = _element_frames(chain, b, qb)
        Rs, ps = kin.joint_frames(chain, qb)
        for i, f in enumerate(b.frame):
            R, p = Re[..., i, :, :], pe[..., i, :]
            Rt = np.swapaxes(R, -1, -2)
            # X = xH^{base,e}_{TCP,P_e} (A.27): twist at P_e in e axes -> at the TCP in base axes;
            # X^T = wH^{e,base}_{P_e,TCP} (A.30) moves the TCP wrench to the element
            X = screw.twist_transform(R, (Rt @ (p_tcp - p)[..., None])[..., 0])
            w = (np.swapaxes(X, -1, -2) @ F[..., None])[..., 0]
            d_e = (b.C[i] @ w[..., None])[..., 0]                         # twist at P_e, e axes
            d_base = np.concatenate([(R @ d_e[..., :3, None])[..., 0], (R @ d_e[..., 3:, None])[..., 0]], -1)
            tcp = tcp + _move_twist(d_base, p, p_tcp)
            k = int(b.link[i])
            if f == BASE:
                base = base + _move_twist(d_base, p, np.zeros(3))
            elif k == n:
                tool = tool + _move_twist(d_base, p, p_tcp)
            else:
                D = ps[..., k, :] + (Rs[..., k, :, :] @ b.distal[k])
                links[..., k, :] += _move_twist(d_base, p, D)
    return ElementDeflections(dq=dq, links=links, tool=tool, base=base, tcp=tcp)


def _move_twist(d: Array, a: Array, b: Array) -> Array:
    """A twist at point ``a`` to point ``b`` (same axes): ``dx_b = dx_a - r_ba x dtheta`` (A.23)."""
    r = np.broadcast_to(b - a, d.shape[:-1] + (3,))
    out = d.copy()
    out[..., :3] = d[..., :3] - np.cross(r, d[..., 3:])
    return out
