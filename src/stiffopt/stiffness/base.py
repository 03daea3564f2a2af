"""The stiffness-model interface: the one owner of ``q -> C_x``, ``dX``, element deflections and ``m``.

A stiffness model maps a robot and joint configurations to everything a caller needs:

* :meth:`StiffnessModel.compliance`: ``C_x`` (..., 6, 6) at the TCP point, base or TCP axes;
* :meth:`StiffnessModel.deflection`: the TCP displacement ``dX`` (..., 6) under a wrench at the TCP;
* :meth:`StiffnessModel.element_deflections`: the deflection of every compliant element (joints,
  links, tool, base) as an :class:`ElementDeflections` record, for drawing;
* the fused ``q -> m`` paths of the metrics, :meth:`StiffnessModel.tolerance_metric` (eq. 3.11) and
  :meth:`StiffnessModel.expected_tolerance` (eq. C.25), which a model may compile.

Callers (``Robot``, :mod:`stiffopt.batch`, the metrics, the optimiser, studies, the viewer) only call
these methods; none tests a model's type or re-derives its formulas. A subclass that overrides
:meth:`compliance` but not a derived method gets the generic derived method (computed from its
``compliance``), so a model can never be silently bypassed by a fast path it inherited.

Models read only the robot's data (``robot.chain``, ``robot.joint_compliance``, ``robot.T_tip_tcp``,
``robot.joint_names``, ``robot.model``) and :mod:`stiffopt.kinematics`; they never call back into
``Robot`` methods. Plug-ins register a subclass under the ``stiffopt.stiffness`` entry point and are
chosen from YAML as ``robot: {stiffness: {model: NAME, ...parameters}}``; check one with
:func:`stiffopt.testing.check_stiffness_model`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import kinematics as kin
from ..errors import IncompatibleError, InputError, ShapeError, as_real_array
from ..screw import frame_change

if TYPE_CHECKING:
    from ..robot import Robot

Array = NDArray[np.float64]
Axes = Literal["base", "tcp"]

__all__ = ["StiffnessModel", "ElementDeflections", "Array", "check_axes", "tcp_axes_matrix",
           "check_wrench", "as_model", "expected_from_tolerance", "wrench_factors"]


def check_axes(axes: Any) -> bool:
    """True for ``"tcp"``, False for ``"base"``; anything else is an :class:`InputError`."""
    if axes not in ("base", "tcp"):
        raise InputError(f"axes must be 'base' or 'tcp', got {axes!r}")
    return axes == "tcp"


def check_wrench(wrench: ArrayLike, name: str = "wrench") -> Array:
    """A wrench ``[Fx Fy Fz Mx My Mz]`` (..., 6), N and N m, finite."""
    F = np.asarray(as_real_array(wrench, name), dtype=float)
    if F.shape[-1:] != (6,):
        raise ShapeError(f"{name} must have shape (..., 6) [Fx Fy Fz Mx My Mz], got {F.shape}")
    if not np.all(np.isfinite(F)):
        raise InputError(f"{name} contains NaN or inf")
    return F


def tcp_axes_matrix(R_base_tcp: Array) -> Array:
    """``H = diag(R, R)`` (..., 6, 6) (eq. A.17) with ``v_base = H v_tcp`` for 6-vectors at one point."""
    return frame_change(R_base_tcp)


@dataclass(frozen=True)
class ElementDeflections:
    """Small deflection of every compliant element under a wrench at the TCP, all in base axes.

    Each 6-vector is ``[dx dy dz rx ry rz]`` (m, rad): the small rigid displacement of the body
    after the element relative to the body before it, referred to a stated point:

    Attributes:
        dq: (..., n) joint deflections ``C_q J^T F`` (eq. B.6), rad (m for prismatic joints).
        links: (..., n, 6) link ``k`` (the body moved by joint ``k``): its distal end relative to
            its proximal end, at the distal point (the origin of joint ``k+1``, the tip for the
            last link); zero for rigid links.
        tool: (..., 6) the TCP relative to the flange (tip), at the TCP.
        base: (..., 6) the robot base relative to the ground, at the base frame origin.
        tcp: (..., 6) the total TCP displacement at the TCP (= :meth:`StiffnessModel.deflection`).
        resolved: False when the model does not resolve its elements (then ``tool`` holds the
            whole ``tcp`` displacement and the rest is zero; the robot is drawn rigid).
    """

    dq: Array
    links: Array
    tool: Array
    base: Array
    tcp: Array
    resolved: bool = True


_DERIVED = ("deflection", "element_deflections", "tolerance_metric", "expected_tolerance",
            "checked_compliance", "checked_deflection", "gravity_deflection", "checked_gravity_deflection",
            "prepare_compliance", "prepare_tolerance", "prepare_expected_tolerance")
# a checked (validating) entry point falls back to the generic one when its unchecked method is overridden
_CHECKED_OF = {"checked_compliance": "compliance", "checked_deflection": "deflection",
               "checked_gravity_deflection": "gravity_deflection"}


class StiffnessModel(ABC):
    """Computes the compliance of a robot at its TCP and everything derived from it.

    Class attributes:
        name: registry name (the ``model:`` of the YAML ``stiffness`` section).
        linear: True when the displacement is linear in the wrench (``dX = C_x F``). Metrics that
            propagate uncertain or direction-only wrenches require it (thesis 3.3.2).
    """

    name: ClassVar[str] = "base"
    linear: ClassVar[bool] = True

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "compliance" in cls.__dict__:
            # a new compliance(): derived methods inherited from a parent model (whose fused
            # kernels know only the parent's formula) fall back to the generic ones
            for name in _DERIVED:
                if name not in cls.__dict__:
                    setattr(cls, name, StiffnessModel.__dict__[name])
        for name, plain in _CHECKED_OF.items():
            if plain in cls.__dict__ and name not in cls.__dict__:
                setattr(cls, name, StiffnessModel.__dict__[name])

    # ------------------------------------------------------------------ parameters
    def params(self) -> dict[str, Any]:
        """The YAML parameters this instance was built with: ``type(self)(**params())`` rebuilds it."""
        return {}

    @classmethod
    def example_params(cls) -> dict[str, Any]:
        """Parameters valid for a conformance check (on the bundled iiwa14)."""
        return {}

    def describe(self) -> dict[str, Any]:
        """What outputs record of the model: ``{"model": name, "parameters_given": bool,
        "parameters_hash": first 12 hex digits of the SHA-256 of the canonical JSON of params()}``
        (the hash is ``None`` when no parameters were given)."""
        import hashlib
        import json

        p = self.params()
        h = (hashlib.sha256(json.dumps(p, sort_keys=True, default=str).encode()).hexdigest()[:12]
             if p else None)
        return {"model": self.name, "parameters_given": bool(p), "parameters_hash": h}

    def summary(self) -> str:
        """One line for printed outputs, e.g. ``stiffness model extended_vjm (parameters given, hash 1a2b3c4d5e6f)``."""
        d = self.describe()
        return (f"stiffness model {d['model']} (parameters given, hash {d['parameters_hash']})"
                if d["parameters_given"] else f"stiffness model {d['model']} (no parameters)")

    def check_robot(self, robot: "Robot") -> None:
        """Raise a :class:`stiffopt.StiffoptError` if this model cannot be used with ``robot``
        (e.g. a link name that is not on its chain). Called by ``Robot.with_stiffness_model``."""

    # ------------------------------------------------------------------ the model
    @abstractmethod
    def compliance(self, robot: "Robot", q: Array, axes: Axes = "base") -> Array:
        """``C_x`` (..., 6, 6) at the TCP point, in base or TCP axes, for q (..., n) rad.

        Units: m/N, 1/N (= m/(N m) = rad/N), rad/(N m).
        """

    def deflection(self, robot: "Robot", q: Array, wrench: Array, axes: Axes = "base") -> Array:
        """TCP displacement ``[dx dy dz rx ry rz]`` (..., 6), m and rad, in ``axes``, under
        ``wrench`` (..., 6) N, N m at the TCP in ``axes``. Linear models: ``C_x F`` (eq. 2.5)."""
        F = check_wrench(wrench)
        C = self.compliance(robot, q, axes=axes)
        return (C @ F[..., None])[..., 0]

    def checked_compliance(self, robot: "Robot", q: ArrayLike, axes: Axes = "base") -> Array:
        """:meth:`compliance` of q validated by ``robot.check_q`` (shape, finite, within the joint
        limits): the entry point of ``Robot.compliance``. Models may fuse the check with the
        computation (VJM does for one configuration); the result and errors are the same."""
        return self.compliance(robot, robot.check_q(q), axes=axes)

    def checked_deflection(self, robot: "Robot", q: ArrayLike, wrench: ArrayLike, axes: Axes = "base") -> Array:
        """:meth:`deflection` with q validated by ``robot.check_q`` and the wrench by
        :func:`check_wrench`: the entry point of ``Robot.deflection``."""
        F = check_wrench(wrench)
        return self.deflection(robot, robot.check_q(q), F, axes=axes)

    def element_deflections(self, robot: "Robot", q: Array, wrench: Array) -> ElementDeflections:
        """Per-element deflections (see :class:`ElementDeflections`) under ``wrench`` (..., 6) at
        the TCP in base axes, for q (..., n) rad.

        This generic version does not resolve elements: ``tool`` holds the whole TCP deflection.
        """
        q = np.asarray(q, dtype=float)
        dX = self.deflection(robot, q, wrench, axes="base")
        batch = np.broadcast_shapes(q.shape[:-1], dX.shape[:-1])
        z6 = np.zeros(batch + (6,))
        return ElementDeflections(dq=np.zeros(batch + (robot.n,)), links=np.zeros(batch + (robot.n, 6)),
                                  tool=np.broadcast_to(dX, batch + (6,)).copy(), base=z6,
                                  tcp=np.broadcast_to(dX, batch + (6,)).copy(), resolved=False)

    def checked_gravity_deflection(self, robot: "Robot", q, axes: Axes = "base") -> Array:
        """:meth:`gravity_deflection` of a configuration checked first (shape, finite, limits: the
        robot's one-line errors); models may fuse the check and the computation (VJM)."""
        return self.gravity_deflection(robot, robot.check_q(q), axes=axes)

    def gravity_deflection(self, robot: "Robot", q: Array, axes: Axes = "base") -> Array:
        """Gravity sag of the TCP ``[dx dy dz rx ry rz]`` (..., 6), m and rad, TCP point, in
        ``axes``, for q (..., n) rad (first order; see :mod:`stiffopt.gravity`).

        This generic version: the links' own weight through the joints, ``J C_q (-g_links(q))``
        (links, tool and base elements are not loaded by the links' weight: no beam self-weight),
        plus the payload's weight as a wrench on the tool through the whole model,
        ``deflection(q, W_payload)``. Models may override with a fused kernel.

        Raises:
            ConfigError: the robot has no link inertials.
        """
        from .. import gravity as grav

        tcp = check_axes(axes)
        q = np.asarray(q, dtype=float)
        no_payload = robot.payload is None or robot.payload.mass == 0
        links = robot if no_payload else robot.with_payload(None)
        _, dX = grav.gravity_deflection(links, q)  # J C_q (-g_links)
        if not no_payload:
            dX = dX + self.deflection(robot, q, grav.payload_wrench(robot, q), axes="base")
        if tcp:
            R = kin.fk(robot.chain, q)[..., :3, :3]
            dX = np.concatenate([np.einsum("...ji,...j->...i", R, dX[..., :3]),
                                 np.einsum("...ji,...j->...i", R, dX[..., 3:])], axis=-1)
        return dX

    # ------------------------------------------------------------------ fused q -> m paths
    def tolerance_metric(self, robot: "Robot", q: Array, T_tol: Array, wrench: Array) -> Array:
        """``m = sqrt(dX^T T dX)``, ``dX`` under ``wrench`` (eq. 3.11), for q (..., n) -> (...).

        ``T_tol`` (6, 6) and ``wrench`` (6,) are at the TCP point in TCP axes; both are already
        validated by the caller (:mod:`stiffopt.batch`). Models may override with a compiled kernel.
        """
        dX = self.deflection(robot, q, wrench, axes="tcp")
        return np.sqrt(np.maximum(np.einsum("...i,ij,...j->...", dX, T_tol, dX), 0.0))

    # prepared paths: inputs validated once, then q -> value with no per-call checks (the search) --
    def prepare_compliance(self, robot: "Robot") -> "Callable[[Array], Array]":
        """``q (B, n) -> C_x (B, 6, 6)`` at the TCP point in TCP axes, unchecked (the caller checked
        q); models may return a compiled path with its inputs packed once."""
        return lambda q: self.compliance(robot, q, axes="tcp")

    def prepare_tolerance(self, robot: "Robot", T_tol: Array, wrench: Array) -> "Callable[[Array], Array]":
        """``q (B, n) -> m (B,)`` of :meth:`tolerance_metric` for validated ``T_tol`` (6, 6) and
        ``wrench`` (6,) at the TCP in TCP axes."""
        return lambda q: self.tolerance_metric(robot, q, T_tol, wrench)

    def prepare_expected_tolerance(self, robot: "Robot", T_tol: Array, mean: Array,
                                   cov: Array) -> "Callable[[Array], Array] | None":
        """``q (B, n) -> E[m^2] (B,)`` (eq. C.25) for validated inputs at the TCP in TCP axes, or
        None when the model has no prepared path for them (the caller evaluates the metric)."""
        return None

    def expected_tolerance(self, robot: "Robot", q: Array, T_tol: Array, mean: Array, cov: Array) -> Array:
        """``E[m^2] = tr(T S_dX) + mu_dX^T T mu_dX`` (eq. C.25), ``mu_dX = C mu``, ``S_dX = C S C^T``.

        ``T_tol``, ``cov`` (6, 6) and ``mean`` (6,) at the TCP in TCP axes; q (..., n) -> (...).
        """
        C = self.compliance(robot, q, axes="tcp")
        if kin.use_compiled():
            from .._kernels.extended import expected_from_compliance  # numba on first use

            return expected_from_compliance(np.asarray(C, dtype=float), T_tol, mean, cov)
        m = C @ mean
        CtTC = np.swapaxes(C, -1, -2) @ T_tol @ C
        return np.einsum("...ij,ji->...", CtTC, cov) + np.einsum("...i,...i->...", m, m @ T_tol)

    def __repr__(self) -> str:
        ps = ", ".join(f"{k}={v!r}" for k, v in self.params().items())
        return f"{type(self).__name__}({ps})"


def wrench_factors(cov: Array) -> Array:
    """``s_j`` (r, 6) with ``sum_j s_j s_j^T = cov`` (r = rank of the PSD ``cov``, eigenvectors
    scaled by the root of their eigenvalue; eigenvalues under 1e-14 of the largest dropped)."""
    w, V = np.linalg.eigh(0.5 * (cov + cov.T))
    keep = w > 1e-14 * max(float(w[-1]), 1e-300)
    return (V[:, keep] * np.sqrt(w[keep])).T


def expected_from_tolerance(model: StiffnessModel, robot: "Robot", q: Array, T_tol: Array, mean: Array,
                            cov: Array, max_rank: int = 6) -> Array | None:
    """``E[m^2]`` (eq. C.25) through a model's fused tolerance path, for a linear model: with
    ``cov = sum_j s_j s_j^T``, ``tr(T C S C^T) = sum_j m(s_j)^2`` and ``mu_dX^T T mu_dX = m(mu)^2``,
    so ``E[m^2] = m(mu)^2 + sum_j m(s_j)^2`` (r + 1 fused ``q -> m`` passes, ``C_x`` never formed).
    None when the rank of ``cov`` exceeds ``max_rank`` (then forming ``C_x`` is cheaper)."""
    Sf = wrench_factors(np.asarray(cov, dtype=float))
    if Sf.shape[0] > max_rank:
        return None
    out = model.tolerance_metric(robot, q, T_tol, mean) ** 2
    for sj in Sf:
        out = out + model.tolerance_metric(robot, q, T_tol, sj) ** 2
    return out


class _Adapted(StiffnessModel):
    """A duck-typed model (an object with ``compliance(robot, q, axes)``, ``name``, ``linear``)
    behind the interface: every derived method comes from its ``compliance``."""

    def __init__(self, obj: Any) -> None:
        self.obj = obj
        self.name = str(getattr(obj, "name", type(obj).__name__))  # type: ignore[misc]
        self.linear = bool(getattr(obj, "linear", True))  # type: ignore[misc]

    def compliance(self, robot, q, axes="base"):
        check_axes(axes)
        return np.asarray(self.obj.compliance(robot, q, axes=axes), dtype=float)

    def __repr__(self) -> str:
        return f"{type(self.obj).__name__}()"


def as_model(obj: Any) -> StiffnessModel:
    """``obj`` if it is a :class:`StiffnessModel`; an object with a ``compliance(robot, q, axes)``
    method wrapped so that it has the whole interface; anything else is an IncompatibleError."""
    if isinstance(obj, StiffnessModel):
        return obj
    if callable(getattr(obj, "compliance", None)):
        return _Adapted(obj)
    raise IncompatibleError(f"a stiffness model must be a stiffopt.stiffness.StiffnessModel (or have a "
                            f"compliance(robot, q, axes) method), got {type(obj).__name__}")
