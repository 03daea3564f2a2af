"""Robot: a serial chain from a URDF (via Pinocchio), a tool, and joint compliances.

Frames and points:

* ``base``: the URDF root link frame (for the bundled iiwa14, ``iiwa_link_0``).
* ``tip``: the link chosen as the end of the chain (for the iiwa14, the flange ``iiwa_link_ee``).
* ``tcp``: the tool centre point, ``T_base_tcp = T_base_tip @ T_tip_tcp`` where ``T_tip_tcp`` is
  the fixed tool transform (called ``T_flange_tcp`` when the tip is the flange).

Kinematic quantities are returned at the TCP point with base-frame axes unless stated otherwise.
Joint configurations are radians (metres for prismatic joints) in URDF joint order along the
chain; joints of the URDF that are not on the base-to-tip chain are locked at zero.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import kinematics as kin
from .geometry import check_pose
from .errors import (
    FileFormatError,
    InputError,
    JointLimitError,
    ShapeError,
    SingularityError,
    UnknownNameError,
    suggest,
)

__all__ = ["Robot", "Axes", "read_compliance_file", "write_compliance_file"]

Array = NDArray[np.float64]
Axes = Literal["base", "tcp"]


def read_compliance_file(path: str | Path) -> dict[str, float]:
    """Read a joint-compliance YAML file (as written by ``stiffopt identify``).

    The file holds a mapping ``joint_compliance: {joint_name: c}`` in rad/(N m).

    Returns:
        joint name -> compliance, rad/(N m).
    """
    import yaml

    p = Path(path)
    if not p.is_file():
        raise FileFormatError(f"compliance file {str(p)!r} does not exist")
    try:
        data = yaml.safe_load(p.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"compliance file {str(p)!r} is not valid YAML: {exc}".splitlines()[0]) from exc
    if not isinstance(data, dict) or "joint_compliance" not in data:
        raise FileFormatError(
            f"compliance file {str(p)!r} must be a mapping with a 'joint_compliance' key"
        )
    jc = data["joint_compliance"]
    if not isinstance(jc, dict):
        raise FileFormatError(
            f"compliance file {str(p)!r}: 'joint_compliance' must map joint names to rad/(N m)"
        )
    out: dict[str, float] = {}
    for k, v in jc.items():
        try:
            out[str(k)] = float(v)
        except (TypeError, ValueError) as exc:
            raise FileFormatError(
                f"compliance file {str(p)!r}: joint_compliance.{k} = {v!r} is not a number"
            ) from exc
    return out


def write_compliance_file(path: str | Path, compliance: Mapping[str, float], **meta) -> None:
    """Write a joint-compliance YAML file that :meth:`Robot.from_urdf` reads back.

    Args:
        compliance: joint name -> compliance in rad/(N m).
        meta: extra top-level keys (e.g. ``robot``, ``source``), written before the values.
    """
    import yaml

    data = dict(meta)
    data["units"] = "rad/(N m)"
    data["joint_compliance"] = {str(k): float(v) for k, v in compliance.items()}
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False))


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
        tip: name of the tip link; base: name of the base (root) link.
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
    stiffness_model: object = field(default=None, repr=False)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(
        cls,
        path: str | Path,
        tip: str | None = None,
        tool: ArrayLike | None = None,
        joint_compliance: Sequence[float] | Mapping[str, float] | str | Path | None = None,
        name: str | None = None,
        package_dirs: Sequence[str | Path] = (),
        stiffness_model: object | None = None,
    ) -> "Robot":
        """Load a robot from a URDF file.

        Args:
            path: URDF file.
            tip: link that ends the chain; default the deepest link of the longest chain.
            tool: ``T_tip_tcp`` (4, 4), the TCP in the tip frame; default identity.
            joint_compliance: per-joint compliance, rad/(N m): a list in chain order, a mapping
                by joint name (every chain joint), or a compliance YAML file. Default: all 1e-4
                with a warning (a placeholder, not a model of any robot).
            name: model name; default the URDF's robot name.
            package_dirs: folders for resolving ``package://`` mesh paths.
            stiffness_model: a :class:`stiffopt.stiffness.StiffnessModel`; default VJM.

        Raises:
            FileFormatError: missing, empty or malformed URDF.
            UnknownNameError: unknown tip link (close matches listed).
            InputError: invalid compliances or tool.
        """
        import pinocchio as pin

        p = Path(path)
        if not p.is_file():
            raise FileFormatError(f"URDF file {str(p)!r} does not exist")
        raw = p.read_bytes()
        if not raw.strip():
            raise FileFormatError(f"URDF file {str(p)!r} is empty")
        if b"\x00" in raw[:4096]:
            raise FileFormatError(f"URDF file {str(p)!r} is binary, not URDF XML")
        import xml.etree.ElementTree as ET

        try:
            root = ET.fromstring(raw)
        except ET.ParseError as exc:
            raise FileFormatError(f"URDF file {str(p)!r} is not well-formed XML: {exc}") from exc
        if root.tag != "robot":
            raise FileFormatError(f"URDF file {str(p)!r}: root element is <{root.tag}>, expected <robot>")
        try:
            full = pin.buildModelFromUrdf(str(p))
        except Exception as exc:  # pinocchio raises ValueError/RuntimeError with long text
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise FileFormatError(f"URDF file {str(p)!r} could not be parsed: {msg}") from exc

        links = [f.name for f in full.frames if f.type == pin.FrameType.BODY]
        if not links:
            raise FileFormatError(f"URDF file {str(p)!r} has no links")
        base = links[0]
        if tip is None:
            tip = _default_tip(full, pin)
        if not full.existFrame(tip) or full.frames[full.getFrameId(tip)].type != pin.FrameType.BODY:
            raise UnknownNameError(suggest("tip link", tip, links))
        fid = full.getFrameId(tip)
        last_joint = full.frames[fid].parentJoint
        chain_ids = [j for j in full.supports[last_joint] if j != 0]
        if not chain_ids:
            raise InputError(f"tip link {tip!r} is rigidly attached to the base: no joints in the chain")

        # lock every joint not on the chain (at its neutral position)
        locked = [j for j in range(1, full.njoints) if j not in chain_ids]
        geom_c = pin.buildGeomFromUrdf(full, str(p), pin.GeometryType.COLLISION,
                                       package_dirs=[str(d) for d in package_dirs] or None)
        geom_v = pin.buildGeomFromUrdf(full, str(p), pin.GeometryType.VISUAL,
                                       package_dirs=[str(d) for d in package_dirs] or None)
        q0 = pin.neutral(full)
        if locked:
            model, (geom_c, geom_v) = pin.buildReducedModel(full, [geom_c, geom_v], locked, q0)
        else:
            model = full
        fid = model.getFrameId(tip)
        last_joint = model.frames[fid].parentJoint
        chain = [j for j in model.supports[last_joint] if j != 0]

        names = [model.names[j] for j in chain]
        ax_kind = _joint_axes(model, chain)
        axes = [a for a, _ in ax_kind]
        kinds = [k for _, k in ax_kind]
        lower, upper, vel, eff = _limits(model, chain)
        n = len(chain)
        T_lastjoint_tip = model.frames[fid].placement.homogeneous
        chain0 = kin.chain_from_pinocchio(model, chain, axes, kinds, T_lastjoint_tip, np.eye(4))
        T_tool = check_pose(tool, "tool (T_tip_tcp)")
        c = _resolve_compliance(joint_compliance, tuple(names))
        robot = cls(
            name=name or full.name or p.stem,
            joint_names=tuple(names),
            lower=lower, upper=upper, velocity_limit=vel, effort_limit=eff,
            joint_compliance=c,
            T_tip_tcp=T_tool,
            tip=tip, base=base, urdf_path=p.resolve(),
            model=model, collision_model=geom_c, visual_model=geom_v,
            _chain0=chain0, _chain=chain0.with_tcp(T_tool),
            stiffness_model=stiffness_model,
        )
        assert robot.n == n
        return robot

    def with_tool(self, tool: ArrayLike | None) -> "Robot":
        """Same robot with another tool transform ``T_tip_tcp`` (4, 4) (None: identity)."""
        T = check_pose(tool, "tool (T_tip_tcp)")
        return _replace(self, T_tip_tcp=T, _chain=self._chain0.with_tcp(T))

    def with_joint_compliance(self, joint_compliance) -> "Robot":
        """Same robot with other joint compliances (list, mapping by name, or file)."""
        return _replace(self, joint_compliance=_resolve_compliance(joint_compliance, self.joint_names))

    def with_stiffness_model(self, model) -> "Robot":
        """Same robot with another stiffness model (see :mod:`stiffopt.stiffness`)."""
        return _replace(self, stiffness_model=model)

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
        q = np.asarray(q, dtype=float)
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
        q = self.check_q(q) if check else np.asarray(q, dtype=float)
        if axes not in ("base", "tcp"):
            raise InputError(f"axes must be 'base' or 'tcp', got {axes!r}")
        return kin.fk_and_jacobian(self._chain, q, tcp_axes=(axes == "tcp"))

    def joint_frames(self, q: ArrayLike, *, check: bool = True) -> tuple[Array, Array]:
        """Joint origins and axes for drawing: ``(R (..., n+1, 3, 3), p (..., n+1, 3))``.

        Entries 0..n-1 are the joint frames (z along the joint axis), entry n the TCP; base frame.
        """
        q = self.check_q(q) if check else np.asarray(q, dtype=float)
        return kin.joint_frames(self._chain, q)

    # ------------------------------------------------------------------ stiffness
    def _stiffness(self):
        if self.stiffness_model is None:
            from .stiffness.vjm import VJM

            object.__setattr__(self, "stiffness_model", VJM())
        return self.stiffness_model

    def compliance(self, q: ArrayLike, axes: Axes = "base", *, check: bool = True) -> Array:
        """Cartesian compliance ``C_x`` at the TCP point, shape (..., 6, 6) (eq. 2.4).

        For the default VJM model ``C_x = J C_q J^T``. Units: m/N, m/(N m) = 1/N, rad/(N m).

        Args:
            q: (..., n) rad.
            axes: ``"base"`` (default) or ``"tcp"`` axes; the point is always the TCP.
        """
        q = self.check_q(q) if check else np.asarray(q, dtype=float)
        return self._stiffness().compliance(self, q, axes=axes)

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
        F = np.asarray(wrench, dtype=float)
        if F.shape[-1:] != (6,):
            raise ShapeError(f"wrench must have shape (..., 6) [Fx Fy Fz Mx My Mz], got {F.shape}")
        if not np.all(np.isfinite(F)):
            raise InputError("wrench contains NaN or inf")
        C = self.compliance(q, axes=axes, check=check)
        return (C @ F[..., None])[..., 0]

    def joint_deflection(self, q: ArrayLike, wrench: ArrayLike, *, check: bool = True) -> Array:
        """Joint deflection ``dq = C_q J^T F`` (eq. B.6) for a wrench at the TCP in base axes; (..., n)."""
        J = self.jacobian(q, check=check)
        F = np.asarray(wrench, dtype=float)
        tau = (np.swapaxes(J, -1, -2) @ F[..., None])[..., 0]
        return tau * self.joint_compliance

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


def _replace(robot: Robot, **changes) -> Robot:
    import dataclasses

    return dataclasses.replace(robot, **changes)


def _default_tip(model, pin) -> str:
    best, depth = None, -1
    for f in model.frames:
        if f.type != pin.FrameType.BODY:
            continue
        d = len(model.supports[f.parentJoint])
        if d > depth:
            best, depth = f.name, d
    # prefer the deepest body frame of the deepest joint (e.g. the flange after fixed joints)
    for f in model.frames:
        if f.type == pin.FrameType.BODY and len(model.supports[f.parentJoint]) == depth:
            best = f.name
    return best


def _joint_axes(model, chain: list[int]) -> list[tuple[Array, int]]:
    """Unit motion axis (in the joint frame) and kind of each chain joint, from Pinocchio's
    motion subspace ``S`` at the neutral configuration."""
    import pinocchio as pin

    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    out = []
    for j in chain:
        jm = model.joints[j]
        if jm.nv != 1:
            raise InputError(
                f"joint {model.names[j]!r} ({jm.shortname()}) has {jm.nv} DOF; only 1-DOF "
                "revolute, continuous and prismatic joints are supported"
            )
        S = np.asarray(data.joints[j].S).reshape(6)
        lin, ang = S[:3], S[3:]
        if np.linalg.norm(ang) > 1e-12 and np.linalg.norm(lin) < 1e-12:
            out.append((ang / np.linalg.norm(ang), kin.REVOLUTE))
        elif np.linalg.norm(lin) > 1e-12 and np.linalg.norm(ang) < 1e-12:
            out.append((lin / np.linalg.norm(lin), kin.PRISMATIC))
        else:
            raise InputError(
                f"joint {model.names[j]!r} ({jm.shortname()}) is neither revolute nor prismatic"
            )
    return out


def _limits(model, chain: list[int]) -> tuple[Array, Array, Array, Array]:
    lo, hi, vel, eff = [], [], [], []
    for j in chain:
        jm = model.joints[j]
        iq, iv = jm.idx_q, jm.idx_v
        if jm.nq == 2:  # continuous: no position limits
            lo.append(-np.inf)
            hi.append(np.inf)
        else:
            lo.append(float(model.lowerPositionLimit[iq]))
            hi.append(float(model.upperPositionLimit[iq]))
        vel.append(float(model.velocityLimit[iv]))
        eff.append(float(model.effortLimit[iv]))
    lower, upper = np.array(lo), np.array(hi)
    # Pinocchio reports unlimited joints with +-max float; keep them as +-inf
    lower[lower <= -1e300] = -np.inf
    upper[upper >= 1e300] = np.inf
    return lower, upper, np.array(vel), np.array(eff)


def _resolve_compliance(jc, names: tuple[str, ...]) -> Array:
    n = len(names)
    if jc is None:
        warnings.warn(
            "no joint_compliance given: using 1e-4 rad/(N m) for every joint (placeholder)",
            stacklevel=3,
        )
        return np.full(n, 1e-4)
    if isinstance(jc, (str, Path)):
        jc = read_compliance_file(jc)
    if isinstance(jc, Mapping):
        unknown = [k for k in jc if k not in names]
        if unknown:
            raise UnknownNameError(suggest("joint in joint_compliance", unknown[0], names))
        missing = [k for k in names if k not in jc]
        if missing:
            raise InputError(
                f"joint_compliance is missing joint(s) {missing}; give every chain joint: {list(names)}"
            )
        vals = [jc[k] for k in names]
    else:
        vals = list(np.asarray(jc, dtype=float).ravel()) if not isinstance(jc, (list, tuple)) else list(jc)
        if len(vals) != n:
            raise ShapeError(
                f"joint_compliance has {len(vals)} values, expected {n} (one per joint: {list(names)})"
            )
    try:
        c = np.asarray(vals, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"joint_compliance must be numbers in rad/(N m), got {vals!r}") from exc
    for k, v in enumerate(c):
        if not np.isfinite(v) or v < 0:
            raise InputError(
                f"joint_compliance[{k}] ({names[k]}) = {float(v)!r}; must be finite and >= 0 rad/(N m)"
            )
    return c
