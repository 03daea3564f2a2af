"""Robot: a serial chain from a URDF (via Pinocchio), a tool, and joint compliances.

Frames and points:

* ``base``: the URDF root link frame (for the bundled iiwa14, ``iiwa_link_0``).
* ``tip``: the link chosen as the end of the chain (for the iiwa14, the flange ``iiwa_link_ee``).
* ``tcp``: the tool centre point, ``T_base_tcp = T_base_tip @ T_tip_tcp`` where ``T_tip_tcp`` is
  the fixed tool transform (called ``T_flange_tcp`` when the tip is the flange).

Kinematic quantities are returned at the TCP point with base-frame axes unless stated otherwise.
Joint configurations are radians (metres for prismatic joints) in URDF joint order along the
chain; joints of the description that are not on the base-to-tip chain are locked at their
``locked`` value or neutral position. The base is the root link unless another ``base`` link is
given (an arm on a torso or mobile base). This module holds the Robot; description files (URDF,
xacro, MJCF and format plugins) are read by the robot sources (:mod:`stiffopt.robots`:
``robots/load.py`` and one module per format, on the services of :mod:`stiffopt.description`),
which :meth:`Robot.from_file` calls; see docs/robots.md.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import kinematics as kin
from .geometry import check_pose
from .errors import (
    ConfigError,
    IncompatibleError,
    InputError,
    JointLimitError,
    ShapeError,
    SingularityError,
    UnknownNameError,
    as_real_array,
    suggest,
)
from .joint_compliance import (
    PlaceholderComplianceWarning,  # noqa: F401  (imported from here by config and study)
    read_compliance_covariance,
    read_compliance_file,
    resolve_joint_compliance,
    write_compliance_file,
)
from .stiffness.base import ElementDeflections, StiffnessModel, as_model, check_wrench
from .stiffness.vjm import VJM

__all__ = ["Robot", "Axes", "read_compliance_file", "read_compliance_covariance", "write_compliance_file"]
# (the compliance-file functions live in stiffopt.joint_compliance; Robot uses them and they stay
# importable from here, where they always were)

Array = NDArray[np.float64]
Axes = Literal["base", "tcp"]


@dataclass(frozen=True, eq=False)
class Robot:
    """A serial robot with a tool and joint compliances.

    Build one with :meth:`from_urdf` or :func:`stiffopt.load_robot`. Instances are immutable; use
    :meth:`with_tool` or :meth:`with_joint_compliance` for variants.

    Attributes:
        name: model name.
        joint_names: names of the n chain joints, base to tip.
        lower, upper: (n,) position limits from the URDF, rad (m for prismatic joints).
        velocity_limit: (n,) rad/s; effort_limit: (n,) N m.
        joint_compliance: (n,) rad/(N m) (m/N for prismatic joints), diagonal of ``C_q``.
        T_tip_tcp: (4, 4) fixed tool transform from the tip link to the TCP.
        tip: name of the tip link; base: name of the base link (the frame of every result).
        T_world_base: (4, 4) pose of the base link in the description's root frame (identity
            when the base is the root link), with the joints before it locked.
        disabled_collision_pairs: link pairs never checked against each other (from an SRDF).
        unchecked_links: links whose collision meshes could not be loaded (no collision checks).
        compliance_basis: ``"given"`` (compliances from data), ``"assumed"`` (one assumed value,
            ``joint_compliance: {assume: c}``: relative ranking only) or ``"placeholder"`` (none
            given; refused by optimisation commands).
        locked: (joint, value) of every joint of the file held fixed (rad or m).
        joint_compliance_covariance: (n, n) covariance of the joint compliances, rad^2/(N m)^2,
            when they come from a compliance file that has one (tracker identification), else None.
        payload: a :class:`stiffopt.gravity.Payload` fixed to the TCP (mass kg, centre of mass in
            the TCP frame m), or None.
        gravity: (3,) gravity acceleration in base axes, m/s^2; default ``-9.80665`` along the
            description root's z (a level floor mount); see :meth:`with_mount`.
    """

    name: str
    joint_names: tuple[str, ...]
    lower: Array
    upper: Array
    velocity_limit: Array
    effort_limit: Array
    joint_compliance: Array
    T_tip_tcp: Array
    tip: str
    base: str
    urdf_path: Path | None
    model: object = field(repr=False)
    collision_model: object = field(repr=False)
    visual_model: object = field(repr=False)
    _chain0: kin.Chain = field(repr=False)  # chain ending at the tip (no tool)
    _chain: kin.Chain = field(repr=False)  # chain ending at the TCP
    stiffness_model: StiffnessModel = field(default=None, repr=False)  # type: ignore[assignment]
    T_world_base: Array = field(default_factory=lambda: np.eye(4), repr=False)
    disabled_collision_pairs: frozenset = field(default=frozenset(), repr=False)
    unchecked_links: tuple[str, ...] = ()
    compliance_basis: Literal["given", "assumed", "placeholder"] = "given"
    locked: tuple[tuple[str, float], ...] = field(default=(), repr=False)
    package_dirs: tuple[str, ...] = field(default=(), repr=False)
    joint_compliance_covariance: Array | None = field(default=None, repr=False)
    payload: "Payload | None" = field(default=None, repr=False)
    gravity: Array = field(default=None, repr=False)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        model = VJM() if self.stiffness_model is None else as_model(self.stiffness_model)
        object.__setattr__(self, "stiffness_model", model)
        for f in ("lower", "upper", "joint_compliance"):  # immutable (a frozen robot; kernels cache them)
            a = np.array(as_real_array(getattr(self, f), f), dtype=float)
            if a.shape != (len(self.joint_names),):
                raise ShapeError(f"{f} must have one value per joint ({len(self.joint_names)}: "
                                 f"{', '.join(self.joint_names)}), got shape {a.shape}")
            a.setflags(write=False)
            object.__setattr__(self, f, a)
        self._check_geometry()
        from .gravity import Payload, gravity_in_base

        if self.gravity is None:
            g = gravity_in_base(self.T_world_base)
        else:
            g = np.array(as_real_array(self.gravity, "gravity"), dtype=float)
            if g.shape != (3,) or not np.all(np.isfinite(g)):
                raise ShapeError(f"gravity must be 3 finite numbers (m/s^2, base axes), got {g.tolist()}")
        g.setflags(write=False)
        object.__setattr__(self, "gravity", g)
        if self.payload is not None and not isinstance(self.payload, Payload):
            object.__setattr__(self, "payload", _as_payload(self.payload))

    def _check_geometry(self) -> None:
        """Limits in order and offsets a real cell can have (one line each): an inverted limit or a
        joint origin of 1e308 m in a description would otherwise load and overflow downstream."""
        for k, name in enumerate(self.joint_names):
            if not self.lower[k] <= self.upper[k]:
                raise InputError(f"joint {name!r}: lower limit {float(self.lower[k])!r} is above the upper "
                                 f"limit {float(self.upper[k])!r}; valid: lower <= upper")
        offsets = [("joint origin offsets", np.asarray(self._chain0.p_fixed, float)),
                   ("tool offset (T_tip_tcp)", np.asarray(self.T_tip_tcp, float)[:3, 3])]
        for what, p in offsets:
            big = float(np.max(np.abs(p))) if p.size else 0.0
            if not big <= MAX_OFFSET:
                raise InputError(f"{what} of robot {self.name!r}: {big:g} m; valid: finite and at most "
                                 f"{MAX_OFFSET:g} m")

    # the compiled single-configuration calls check q themselves; a subclass with its own
    # check_q gets the generic path, which calls it
    _fused_checks: ClassVar[bool] = True

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if "check_q" in cls.__dict__:
            cls._fused_checks = False

    def _one_pack(self) -> Array:
        """``[c_q, lower, upper, tol]`` packed for the single-configuration kernel (cached)."""
        P = self.__dict__.get("_one")
        if P is None:
            P = np.concatenate([self.joint_compliance, self.lower, self.upper, [1e-9]])
            self.__dict__["_one"] = P
        return P

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_file(
        cls,
        path: str | Path,
        tip: str | None = None,
        tool: ArrayLike | None = None,
        joint_compliance: Sequence[float] | Mapping[str, float] | str | Path | None = None,
        name: str | None = None,
        package_dirs: Sequence[str | Path] = (),
        stiffness_model: object | None = None,
        *,
        base: str | None = None,
        locked: Mapping[str, float] | None = None,
        xacro_args: Mapping[str, str] | None = None,
        xacro_env: Sequence[str] = (),
        srdf: str | Path | None = None,
        geometry: bool | Literal["collision"] = True,
    ) -> "Robot":
        """Load a robot from a URDF, xacro or MJCF file (see :mod:`stiffopt.description`).

        Args:
            path: ``.urdf``, ``.xacro`` / ``.urdf.xacro``, or MJCF ``.xml``.
            tip: link that ends the chain; default the deepest link of the longest chain. Always
                a link (body frame), even where a joint has the same name.
            tool: ``T_tip_tcp`` (4, 4), the TCP in the tip frame; default identity.
            joint_compliance: per-joint compliance, rad/(N m) (m/N for prismatic joints): a list
                in chain order, a mapping by joint name (every chain joint; joints of the file
                that are not on the chain are ignored), a compliance YAML file, or
                ``{"assume": c}`` (every joint ``c``, results flagged "relative ranking only").
                Default: 1e-4 on every joint as a placeholder, with a warning; optimise, study
                and path commands refuse such a robot (:meth:`require_known_compliance`).
            name: model name; default the file's robot name.
            package_dirs: folders searched first for ``package://`` meshes and ``$(find PKG)``.
            stiffness_model: a :class:`stiffopt.stiffness.StiffnessModel`; default VJM.
            base: link the chain starts from (its frame is the base frame of every result);
                default the root link. Joints between the root and ``base`` are locked.
            locked: joint name -> value (rad, or m for prismatic joints) for joints that are not
                part of the chain; every other joint off the base-to-tip chain is locked at its
                neutral position (0; for continuous joints angle 0). A chain joint named here is
                locked too and leaves the chain.
            xacro_args: ``$(arg NAME)`` values for a xacro file.
            xacro_env: environment variables a xacro file may read with ``$(env NAME)`` /
                ``$(optenv NAME)`` (none by default; docs/robots.md, "Trust").
            srdf: SRDF file whose ``disable_collisions`` pairs the collision checker skips.
            geometry: load collision and visual geometry (meshes); ``"collision"`` the collision
                geometry only (no visual meshes read: ``visual_model`` is empty); False
                kinematics only.

        Raises:
            FileFormatError: missing, empty or malformed file (Pinocchio's errors included).
            UnknownNameError: unknown tip/base link or locked joint (close matches listed).
            InputError: invalid compliances, tool, locked values or chain.
        """
        from .robots.load import load_file  # the robot sources build on Robot: imported on use

        return load_file(cls, path, tip=tip, tool=tool, joint_compliance=joint_compliance, name=name,
                         package_dirs=package_dirs, stiffness_model=stiffness_model, base=base,
                         locked=locked, xacro_args=xacro_args, xacro_env=xacro_env, srdf=srdf,
                         geometry=geometry)

    #: :meth:`from_file` under its historical name (it reads every supported format)
    from_urdf = from_file

    def with_tool(self, tool: ArrayLike | None) -> "Robot":
        """Same robot with another tool transform ``T_tip_tcp`` (4, 4) (None: identity)."""
        T = check_pose(tool, "tool (T_tip_tcp)")
        return _replace(self, T_tip_tcp=T, _chain=self._chain0.with_tcp(T))

    def with_joint_compliance(self, joint_compliance) -> "Robot":
        """Same robot with other joint compliances (list, mapping by name, file, or
        ``{"assume": c}``)."""
        c, basis = resolve_joint_compliance(joint_compliance, self.joint_names)
        cov = (read_compliance_covariance(joint_compliance, self.joint_names)
               if isinstance(joint_compliance, (str, Path)) else None)
        return _replace(self, joint_compliance=c, compliance_basis=basis, joint_compliance_covariance=cov)

    def with_compliance_covariance(self, cov: ArrayLike | None) -> "Robot":
        """Same robot with a covariance (n, n) of its joint compliances, rad^2/(N m)^2 (None: none)."""
        if cov is None:
            return _replace(self, joint_compliance_covariance=None)
        M = np.array(as_real_array(cov, "joint_compliance_covariance"), dtype=float)
        if M.shape != (self.n, self.n) or not np.allclose(M, M.T) or np.min(np.linalg.eigvalsh(M)) < -1e-12 * max(
                float(np.max(np.abs(M))), 1e-300):
            raise ShapeError(f"joint_compliance_covariance must be a symmetric PSD ({self.n}, {self.n}) matrix, "
                             f"got shape {M.shape}")
        M.setflags(write=False)
        return _replace(self, joint_compliance_covariance=M)

    def with_payload(self, payload) -> "Robot":
        """Same robot carrying a payload at the TCP: a :class:`stiffopt.gravity.Payload`, a mapping
        ``{mass: kg, com: [x, y, z] m in the TCP frame, inertia: ...}``, or None (no payload)."""
        return _replace(self, payload=None if payload is None else _as_payload(payload))

    def with_mount(self, mount) -> "Robot":
        """Same robot mounted differently: ``mount`` is ``T_world_base`` (4, 4), the base's pose in a
        world frame whose z is up, or a name (``floor``, ``ceiling``, ``wall``) or mapping
        (``{rpy: [...]}``) of :func:`stiffopt.gravity.mount_pose`. Sets :attr:`gravity` to
        ``R_world_base^T [0, 0, -9.80665]`` m/s^2; kinematics and results stay in the base frame."""
        from .gravity import gravity_in_base, mount_pose

        return _replace(self, gravity=gravity_in_base(mount_pose(mount)))

    def with_gravity(self, gravity: ArrayLike) -> "Robot":
        """Same robot with another gravity acceleration (3,) m/s^2 in base axes."""
        return _replace(self, gravity=np.asarray(gravity, dtype=float))

    @property
    def has_inertials(self) -> bool:
        """True when the description gives a moving link a mass (gravity can be computed)."""
        from .gravity import link_inertials

        return bool(np.any(link_inertials(self)[0] > 0))

    def require_known_compliance(self, where: str = "") -> None:
        """Raise a one-line :class:`~stiffopt.errors.ConfigError` if the compliances are a
        placeholder (see :func:`require_known_compliance`)."""
        require_known_compliance(self, where)

    @property
    def compliance_assumed(self) -> bool:
        """True when the compliances are not data (assumed or placeholder): results rank
        configurations relative to each other only."""
        return self.compliance_basis != "given"

    def with_stiffness_model(self, model: StiffnessModel) -> "Robot":
        """Same robot with another stiffness model (see :mod:`stiffopt.stiffness`); the model
        checks that it fits this robot (e.g. its link names) before it is attached."""
        robot = _replace(self, stiffness_model=model)
        robot.stiffness_model.check_robot(robot)
        return robot

    # ------------------------------------------------------------------ basic properties
    @property
    def n(self) -> int:
        """Number of joints in the chain."""
        return len(self.joint_names)

    @property
    def display_q(self) -> Array:
        """A configuration away from the limits and, for arms, away from the stretched-out
        singularity: each joint a quarter of its half-range above the middle of its limits
        (0.3 rad for unlimited joints), rad. Used as the default of displays and CLI commands;
        for the iiwa14 it is 42.5, 30, 42.5, 30, 42.5, 30, 43.75 deg."""
        lo = np.where(np.isfinite(self.lower), self.lower, -1.2)
        hi = np.where(np.isfinite(self.upper), self.upper, 1.2)
        return 0.5 * (lo + hi) + 0.25 * 0.5 * (hi - lo)

    @property
    def continuous(self) -> NDArray[np.bool_]:
        """(n,) True for revolute joints without position limits (URDF ``continuous``)."""
        return (self._chain0.kinds == kin.REVOLUTE) & ~np.isfinite(self.lower) & ~np.isfinite(self.upper)

    @property
    def periodic(self) -> NDArray[np.bool_]:
        """(n,) True for revolute joints whose range spans at least 2 pi: there ``q`` and
        ``q + 2 pi`` are the same configuration (continuous joints, UR-style +-2 pi joints)."""
        rev = self._chain0.kinds == kin.REVOLUTE
        with np.errstate(invalid="ignore"):
            span = self.upper - self.lower
        return rev & ((span >= 2 * np.pi - 1e-9) | ~np.isfinite(span))

    def wrap_q(self, q: ArrayLike) -> Array:
        """q (..., n) with continuous joints wrapped to [-pi, pi) rad; other joints unchanged."""
        q = np.array(q, dtype=float, copy=True)
        c = self.continuous
        if np.any(c):
            q[..., c] = (q[..., c] + np.pi) % (2 * np.pi) - np.pi
        return q

    def canonical_q(self, q: ArrayLike) -> Array:
        """The same configuration(s) with every periodic joint (:attr:`periodic`) moved by a
        multiple of 2 pi into [-pi, pi) where that stays within its limits (continuous joints
        always); rad. FK, Jacobian and compliance are unchanged."""
        q = np.array(q, dtype=float, copy=True)
        per = self.periodic
        if np.any(per):
            w = (q[..., per] + np.pi) % (2 * np.pi) - np.pi
            ok = (w >= self.lower[per]) & (w <= self.upper[per])
            q[..., per] = np.where(ok, w, q[..., per])
        return q

    def joint_distance(self, qa: ArrayLike, qb: ArrayLike) -> Array:
        """Joint-space distance (rad; m for prismatic joints), Euclidean over the joints, where
        periodic joints count the shorter way round (``q`` and ``q + 2 pi`` are distance 0);
        broadcasts over leading dimensions -> (...)."""
        d = np.asarray(qa, dtype=float) - np.asarray(qb, dtype=float)
        per = self.periodic
        if np.any(per):
            d = d.copy()
            d[..., per] = (d[..., per] + np.pi) % (2 * np.pi) - np.pi
        return np.linalg.norm(d, axis=-1)

    @property
    def T_flange_tcp(self) -> Array:
        """Alias of :attr:`T_tip_tcp` (the tip of an arm is its flange)."""
        return self.T_tip_tcp

    @property
    def C_q(self) -> Array:
        """Diagonal joint compliance matrix (n, n), rad/(N m) (thesis eq. 2.4, B.4)."""
        return np.diag(self.joint_compliance)

    @property
    def chain(self) -> kin.Chain:
        """The array form of the base-to-TCP chain (see :mod:`stiffopt.kinematics`)."""
        return self._chain

    def joint_index(self, name: str) -> int:
        """Index of a chain joint by name."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise UnknownNameError(suggest("joint", name, self.joint_names)) from None

    # ------------------------------------------------------------------ checks
    def check_q(self, q: ArrayLike, limits: Literal["error", "warn", "ignore"] = "error",
                tol: float = 1e-9, name: str = "q") -> Array:
        """Validate joint configurations: shape (..., n), finite, and (by default) within limits.

        Args:
            q: (..., n) rad.
            limits: what to do when a joint is outside its limits by more than ``tol``.

        Returns:
            q as a float array.
        """
        if getattr(q, "dtype", None) is not None and q.dtype.kind in "biuf":
            q = np.asarray(q, dtype=float)
        else:  # lists, strings, complex, ragged: one-line errors
            q = as_real_array(q, name)
        if q.ndim == 0 or q.shape[-1] != self.n:
            raise ShapeError(
                f"{name} must have shape (..., {self.n}) for the {self.n} joints of {self.name}, "
                f"got shape {q.shape}"
            )
        if kin.use_compiled():  # one compiled pass, no temporaries
            code, idx = kin.kernels().check_q(q, self.lower, self.upper, tol, limits != "ignore")
            if code == 0:
                return q
            if code == 1:
                raise InputError(f"{name} contains NaN or inf")
            j = idx % self.n
            val = float(q.reshape(-1)[idx])
        else:
            if not np.all(np.isfinite(q)):
                raise InputError(f"{name} contains NaN or inf")
            if limits == "ignore":
                return q
            bad = (q < self.lower - tol) | (q > self.upper + tol)
            if not np.any(bad):
                return q
            j = int(np.argwhere(bad)[0][-1])
            val = float(q.reshape(-1, self.n)[np.argwhere(bad.reshape(-1, self.n))[0][0], j])
        msg = (
            f"{name}[{j}] ({self.joint_names[j]}) = {val:.6g} rad is outside the joint "
            f"limits [{self.lower[j]:.6g}, {self.upper[j]:.6g}]"
        )
        if limits == "error":
            raise JointLimitError(msg)
        warnings.warn(msg, stacklevel=3)
        return q

    def within_limits(self, q: ArrayLike, margin: float = 0.0) -> NDArray[np.bool_]:
        """True where every joint is at least ``margin`` (rad) inside its limits; shape (...)."""
        q = np.asarray(q, dtype=float)
        return np.all((q >= self.lower + margin) & (q <= self.upper - margin), axis=-1)

    def limit_margin(self, q: ArrayLike) -> Array:
        """Smallest distance to a joint limit over the joints, rad; shape (...). Negative outside."""
        q = np.asarray(q, dtype=float)
        return np.min(np.minimum(q - self.lower, self.upper - q), axis=-1)

    # ------------------------------------------------------------------ kinematics
    def fk(self, q: ArrayLike, *, check: bool = True) -> Array:
        """TCP pose ``T_base_tcp`` (..., 4, 4) for q (..., n).

        Args:
            q: joint configuration(s), rad.
            check: validate shape, finiteness and joint limits (raises ``JointLimitError``).
        """
        one = self._kin_one(q, 4 if check else 0)
        if one is not None:
            return one[0]
        q = self.check_q(q) if check else np.asarray(q, dtype=float)
        return kin.fk(self._chain, q)

    def fk_tip(self, q: ArrayLike, *, check: bool = True) -> Array:
        """Tip (flange) pose ``T_base_tip`` (..., 4, 4), without the tool."""
        q = self.check_q(q) if check else np.asarray(q, dtype=float)
        return kin.fk(self._chain0, q)

    def jacobian(self, q: ArrayLike, axes: Axes = "base", *, check: bool = True) -> Array:
        """Geometric Jacobian at the TCP point, rows ``[v; w]``, shape (..., 6, n).

        Args:
            q: (..., n) rad.
            axes: ``"base"`` (default) expresses v and w in base axes (Pinocchio
                LOCAL_WORLD_ALIGNED); ``"tcp"`` in TCP axes (Pinocchio LOCAL).
        """
        return self.fk_and_jacobian(q, axes, check=check)[1]

    def fk_and_jacobian(self, q: ArrayLike, axes: Axes = "base", *, check: bool = True
                        ) -> tuple[Array, Array]:
        """``(T_base_tcp (..., 4, 4), J (..., 6, n))`` in one pass; see :meth:`jacobian`."""
        if type(axes) is str and (axes == "base" or axes == "tcp"):
            one = self._kin_one(q, (1 if axes == "base" else 9) | (4 if check else 0))
            if one is not None:
                return one
        q = self.check_q(q) if check else np.asarray(q, dtype=float)
        if axes not in ("base", "tcp"):
            raise InputError(f"axes must be 'base' or 'tcp', got {axes!r}")
        return kin.fk_and_jacobian(self._chain, q, tcp_axes=(axes == "tcp"))

    def _kin_one(self, q, mode: int) -> tuple[Array, Array] | None:
        """One configuration checked (finite; limits with mode & 4) and its TCP pose (and Jacobian
        with mode & 1; TCP axes with mode & 8) in one compiled call; None when q is not a plain
        float vector of n joints, numba is off, or q fails a check (the caller's check_q raises
        then, or the unchecked path computes with the NaN)."""
        if not (type(q) is np.ndarray and q.ndim == 1 and q.dtype == np.float64 and q.shape[0] == self.n):
            return None
        f = q.flags
        if not (f.c_contiguous and f.writeable and (self._fused_checks or not mode & 4) and kin.use_compiled()):
            return None
        K = kin.kernels()
        G, kinds = K.chain_args(self._chain)
        T = np.empty((4, 4))
        J = np.empty((6, self.n))
        if K.kin_one(G, kinds, self._one_pack(), q, mode, T, J) != 0:
            return None
        return T, J

    def joint_frames(self, q: ArrayLike, *, check: bool = True) -> tuple[Array, Array]:
        """Joint origins and axes for drawing: ``(R (..., n+1, 3, 3), p (..., n+1, 3))``.

        Entries 0..n-1 are the joint frames (z along the joint axis), entry n the TCP; base frame.
        """
        q = self.check_q(q) if check else np.asarray(q, dtype=float)
        return kin.joint_frames(self._chain, q)

    # ------------------------------------------------------------------ stiffness
    def _stiffness(self) -> StiffnessModel:
        return self.stiffness_model

    def compliance(self, q: ArrayLike, axes: Axes = "base", *, check: bool = True) -> Array:
        """Cartesian compliance ``C_x`` at the TCP point, shape (..., 6, 6) (eq. 2.4), from the
        robot's stiffness model. For the default VJM ``C_x = J C_q J^T``.

        Units: m/N, m/(N m) = 1/N, rad/(N m).

        Args:
            q: (..., n) rad.
            axes: ``"base"`` (default) or ``"tcp"`` axes; the point is always the TCP.
        """
        if check:  # shape, finite, limits (fused with the computation where the model can)
            return self.stiffness_model.checked_compliance(self, q, axes=axes)
        return self.stiffness_model.compliance(self, np.asarray(q, dtype=float), axes=axes)

    def stiffness(self, q: ArrayLike, axes: Axes = "base", *, check: bool = True,
                  singular: Literal["error", "inf"] = "error", rcond: float = 1e-10) -> Array:
        """Cartesian stiffness ``K_x = C_x^-1`` at the TCP (eq. 2.1, 2.3), shape (..., 6, 6).

        ``K_x`` exists only where ``C_x`` is invertible, i.e. where the Jacobian has rank 6 and
        no joint is rigid. At a singular configuration the robot is infinitely stiff in some
        direction: ``singular="error"`` raises :class:`SingularityError`; ``singular="inf"``
        returns ``inf`` in every entry of that configuration's matrix (so batched studies go on).
        Singularity is judged by ``min eig / max eig < rcond``.
        """
        C = self.compliance(q, axes=axes, check=check)
        w = np.linalg.eigvalsh(C)
        sing = w[..., 0] <= rcond * w[..., -1]
        if np.any(sing):
            if singular == "error":
                raise SingularityError(
                    "stiffness K_x does not exist: C_x is singular at this configuration "
                    f"(eigenvalue ratio {float(np.min(w[..., 0] / np.maximum(w[..., -1], 1e-300))):.3g}"
                    f" < rcond {rcond:g}); use compliance() or singular='inf'"
                )
            Csafe = np.where(sing[..., None, None], np.eye(6), C)
            K = np.linalg.inv(Csafe)
            return np.where(sing[..., None, None], np.inf, K)
        return np.linalg.inv(C)

    def deflection(self, q: ArrayLike, wrench: ArrayLike, axes: Axes = "base", *,
                   check: bool = True) -> Array:
        """Predicted small TCP displacement ``dX = C_x F`` (eq. 2.5), shape (..., 6).

        Args:
            q: (..., n) rad.
            wrench: ``[Fx Fy Fz Mx My Mz]`` applied at the TCP, in ``axes``, shape (..., 6), N, N m.
            axes: axes of both the wrench and the returned displacement.

        Returns:
            ``[dx dy dz rx ry rz]`` of the TCP, m and rad, in ``axes``.
        """
        if check:  # q: shape, finite, limits; the wrench: shape, finite (fused where the model can)
            return self.stiffness_model.checked_deflection(self, q, wrench, axes=axes)
        F = wrench if type(wrench) is np.ndarray and wrench.dtype == np.float64 else check_wrench(wrench)
        return self.stiffness_model.deflection(self, np.asarray(q, dtype=float), F, axes=axes)  # it checks F

    def element_deflections(self, q: ArrayLike, wrench: ArrayLike, *, check: bool = True) -> ElementDeflections:
        """Deflection of every compliant element (joints, links, tool, base) under ``wrench``
        ``[Fx Fy Fz Mx My Mz]`` (..., 6) at the TCP in base axes, from the stiffness model; see
        :class:`stiffopt.stiffness.ElementDeflections` (base axes; m, rad)."""
        F = check_wrench(wrench)
        q = self.check_q(q) if check else np.asarray(q, dtype=float)
        return self.stiffness_model.element_deflections(self, q, F)

    def joint_deflection(self, q: ArrayLike, wrench: ArrayLike, *, check: bool = True) -> Array:
        """Joint deflection ``dq = C_q J^T F`` (eq. B.6) for a wrench at the TCP in base axes; (..., n) rad.

        Raises:
            IncompatibleError: the stiffness model does not resolve its joints.
        """
        d = self.element_deflections(q, wrench, check=check)
        if not d.resolved:
            raise IncompatibleError(
                f"stiffness model {self.stiffness_model.name!r} does not resolve joint deflections; "
                "use deflection() for the TCP displacement")
        return d.dq

    # ------------------------------------------------------------------ gravity (stiffopt.gravity)
    def gravity_torque(self, q: ArrayLike, *, check: bool = True) -> Array:
        """Generalised gravity torque ``g(q)`` (..., n) N m (N for prismatic joints) of the links and
        the payload, with Pinocchio's sign (``computeGeneralizedGravity``: the torque that holds
        the arm against gravity). Gravity is :attr:`gravity` (base axes).

        Raises:
            ConfigError: the description has no link inertials (one line; never zeros).
        """
        if self._fast_one(q):
            out = _gravity_one(self, q, False, check)
            if out is not None:
                return out[0]
        from .gravity import gravity_torque

        q = self.check_q(q) if check else np.asarray(q, dtype=float)
        return gravity_torque(self, q)

    def gravity_deflection(self, q: ArrayLike, axes: Axes = "base", *, check: bool = True) -> Array:
        """Gravity sag of the TCP (..., 6) ``[dx dy dz rx ry rz]`` m and rad, TCP point, in ``axes``,
        from the stiffness model (VJM: ``J C_q (-g(q))``, first order; see :mod:`stiffopt.gravity`)."""
        if check:
            return self.stiffness_model.checked_gravity_deflection(self, q, axes=axes)
        return self.stiffness_model.gravity_deflection(self, np.asarray(q, dtype=float), axes=axes)

    def _fast_one(self, q) -> bool:
        """q is one plain float64 configuration the fused single-call kernels take (and this robot
        does not check q itself)."""
        return (type(q) is np.ndarray and q.ndim == 1 and q.dtype == np.float64 and q.shape[0] == self.n
                and q.flags.c_contiguous and q.flags.writeable and self._fused_checks and kin.use_compiled())

    def gravity_joint_deflection(self, q: ArrayLike, *, check: bool = True) -> Array:
        """Joint sag ``dq = -C_q g(q)`` (..., n) rad (links relative to the commanded joints)."""
        return -self.joint_compliance * self.gravity_torque(q, check=check)

    # ------------------------------------------------------------------ pinocchio bridge
    def q_to_pinocchio(self, q: ArrayLike) -> Array:
        """Configuration in Pinocchio's representation (continuous joints as cos/sin), (model.nq,)."""
        q = np.asarray(q, dtype=float)
        if self.model.nq == self.n:
            return q.copy()
        out = []
        for k, j in enumerate(range(1, self.model.njoints)):
            jm = self.model.joints[j]
            if jm.nq == 2:
                out += [np.cos(q[..., k]), np.sin(q[..., k])]
            else:
                out.append(q[..., k])
        return np.stack(out, axis=-1)

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, n={self.n}, tip={self.tip!r}, joints={list(self.joint_names)})"


_GRAVITY_ONE = []  # the compiled single call, imported on first use (numba loads lazily)


#: the largest fixed offset (joint origin, tool) a robot may have, m
MAX_OFFSET = 1e3



def _gravity_one(robot, q, want_dx: bool, check: bool):
    if not _GRAVITY_ONE:
        from ._kernels.gravity import gravity_one_call

        _GRAVITY_ONE.append(gravity_one_call)
    return _GRAVITY_ONE[0](robot, q, want_dx, check)


def _as_payload(p):
    from pydantic import ValidationError

    from .configfile import format_validation_error  # pydantic: not on `import stiffopt`
    from .gravity import Payload

    if isinstance(p, Payload):
        return p
    try:
        return Payload.model_validate(p)
    except ValidationError as exc:
        raise ConfigError(f"payload: {format_validation_error(exc, Payload)}") from None


def _replace(robot: Robot, **changes) -> Robot:
    return dataclasses.replace(robot, **changes)


def require_known_compliance(robot: "Robot", where: str = "") -> None:
    """Refuse a robot whose joint compliances are a placeholder (none were given).

    Raises:
        ConfigError: one line saying how to give the compliances.
    """
    if robot.compliance_basis == "placeholder":
        raise ConfigError(
            f"{where + ': ' if where else ''}{robot.name} has no known joint compliances; give robot.joint_compliance "
            "in the task or study YAML (a list in joint order, a mapping by joint name, or a compliance file from "
            "`stiffopt identify` or `stiffopt identify-cartesian`), or joint_compliance: {assume: 1.0e-4} "
            "for a relative ranking only")
