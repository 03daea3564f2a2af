"""A robot description file -> :class:`~stiffopt.robot.Robot` (what :meth:`Robot.from_file` does).

The format of the file (:func:`stiffopt.description.format_for`: URDF, xacro, MJCF or a format
plugin of ``stiffopt.robot_formats``) reads it, resolves its meshes and builds the Pinocchio
model; everything after that is common to every format and lives here: the base-to-tip chain,
the joints off it locked (:func:`pinocchio.buildReducedModel`), limits, joint axes, the geometry
(a mesh Pinocchio cannot read is dropped with a warning and the build retried), the SRDF's
disabled collision pairs, the joint compliances, and every file read recorded as an input of an
active study record.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import kinematics as kin
from ..description import (
    MissingMesh,
    PreparedDescription,
    RobotFormat,
    drop_mesh,
    format_for,
    prepare_as,
    read_srdf,
    warn_missing,
)
from ..errors import FileFormatError, InputError, JointLimitError, UnknownNameError, suggest
from ..fileio import check_input_file, native_stderr, note_input
from ..geometry import check_pose
from ..joint_compliance import read_compliance_covariance, resolve_joint_compliance
from ..robot import Robot

__all__ = ["load_file"]

Array = NDArray[np.float64]


def load_file(
    cls: type[Robot],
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
) -> Robot:
    """A ``cls`` (:class:`Robot` or a subclass) from a description file; the arguments and errors
    are those of :meth:`Robot.from_file`."""
    import pinocchio as pin

    p = check_input_file(Path(path).expanduser(), "robot description file")  # missing, folder, FIFO
    fmt = format_for(p)
    prep = prepare_as(fmt, p, package_dirs=package_dirs, xacro_args=xacro_args, xacro_env=xacro_env)
    try:
        try:
            with native_stderr() as cpp:  # urdfdom's "Error: ..." lines: into the one error line
                full = fmt.build_model(prep, pin)
        except Exception as exc:  # Pinocchio raises ValueError/RuntimeError with long text
            raise FileFormatError(f"{fmt.kind} file {str(p)!r} could not be parsed: "
                                  f"{_first_line(exc)}{cpp.folded()}") from exc
        cpp.warn(p)
        links = [f.name for f in full.frames if f.type == pin.FrameType.BODY]
        if not links:
            raise FileFormatError(f"{fmt.kind} file {str(p)!r} has no links")
        root_link = links[0]
        base = root_link if base is None else base
        if tip is None:
            tip = _default_tip(full, pin)
        for what, nm in (("tip link", tip), ("base link", base)):
            if not full.existFrame(nm, pin.FrameType.BODY):
                raise UnknownNameError(suggest(what, nm, links))
        jt = full.frames[full.getFrameId(tip, pin.FrameType.BODY)].parentJoint
        jb = full.frames[full.getFrameId(base, pin.FrameType.BODY)].parentJoint
        sup_t = list(full.supports[jt])
        if jb not in sup_t:
            raise InputError(f"base link {base!r} is not on the path from the root to the tip link "
                             f"{tip!r}: choose a base between the root ({root_link!r}) and the tip")
        locked = dict(locked or {})
        joint_names_all = [full.names[j] for j in range(1, full.njoints)]
        for jn in locked:
            if jn not in joint_names_all:
                raise UnknownNameError(suggest("joint in locked", jn, joint_names_all))
        chain_ids = [j for j in sup_t[sup_t.index(jb) + 1:] if full.names[j] not in locked]
        if not chain_ids:
            raise InputError(f"no moving joint between base link {base!r} and tip link {tip!r}")
        q0 = _locked_configuration(full, locked, pin)

        # geometry: meshes resolved by prepare_description; a mesh Pinocchio cannot read is
        # dropped with a warning and the build retried
        if geometry not in (True, False, "collision"):
            raise InputError(f"geometry = {geometry!r}; give True, False or 'collision'")
        missing = [m for m in prep.missing if geometry is True or (geometry and m.kind == "collision")]
        geoms = []
        xml = prep.xml
        for gtype in (pin.GeometryType.COLLISION, pin.GeometryType.VISUAL):
            if not geometry or (geometry == "collision" and gtype == pin.GeometryType.VISUAL):
                geoms.append(pin.GeometryModel())
                continue
            g, xml = _build_geometry(fmt, full, prep, xml, gtype, missing, pin)
            geoms.append(g)
        if missing:
            warn_missing(p, missing, stacklevel=4)  # the caller of Robot.from_file
        # the study store records every input file (a changed one refuses a resume)
        note_input(p)
        for g in geoms:
            for go in g.geometryObjects:
                if getattr(go, "meshPath", "") and Path(go.meshPath).is_file():
                    note_input(go.meshPath)
    finally:
        prep.cleanup()
    lock_ids = [j for j in range(1, full.njoints) if j not in chain_ids]
    if lock_ids:
        try:
            model, geoms = pin.buildReducedModel(full, geoms, lock_ids, q0)
        except Exception as exc:
            raise FileFormatError(f"{str(p)!r}: locking the joints off the chain failed: "
                                  f"{_first_line(exc)}") from exc
    else:
        model = full
    geom_c, geom_v = geoms
    fid = model.getFrameId(tip, pin.FrameType.BODY)
    last_joint = model.frames[fid].parentJoint
    chain = [j for j in model.supports[last_joint] if j != 0]
    fb = model.frames[model.getFrameId(base, pin.FrameType.BODY)]
    T_world_base = model.frames[model.getFrameId(base, pin.FrameType.BODY)].placement.homogeneous
    if fb.parentJoint != 0 or len(chain) != model.njoints - 1:  # pragma: no cover - guarded above
        raise InputError(f"chain from {base!r} to {tip!r} is not serial after locking")

    names = [model.names[j] for j in chain]
    ax_kind = _joint_axes(model, chain)
    axes = [a for a, _ in ax_kind]
    kinds = [k for _, k in ax_kind]
    lower, upper, vel, eff = _limits(model, chain)
    n = len(chain)
    T_lastjoint_tip = model.frames[fid].placement.homogeneous
    chain0 = kin.chain_from_pinocchio(model, chain, axes, kinds, T_lastjoint_tip,
                                      np.linalg.inv(T_world_base))
    T_tool = check_pose(tool, "tool (T_tip_tcp)")
    c, basis = resolve_joint_compliance(joint_compliance, tuple(names), tuple(joint_names_all), stacklevel=5)
    cov = (read_compliance_covariance(joint_compliance, tuple(names))
           if isinstance(joint_compliance, (str, Path)) else None)
    pairs = frozenset()
    if srdf is not None:
        pairs = read_srdf(srdf, links)
    unchecked = tuple(sorted({m.link for m in missing if m.kind == "collision"}))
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
        T_world_base=T_world_base,
        disabled_collision_pairs=pairs,
        unchecked_links=unchecked,
        compliance_basis=basis,
        locked=tuple((full.names[j], float(_q_value(full, q0, j))) for j in lock_ids),
        package_dirs=tuple(str(Path(d).expanduser().resolve()) for d in package_dirs),
        joint_compliance_covariance=cov,
    )
    assert robot.n == n
    return robot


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
    import pinocchio as pin  # heavy: loaded with the first description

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


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    if not text:
        return type(exc).__name__
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    # Pinocchio/coal put "From file: ... in function: ... message: <the message>" first
    for ln in lines:
        if ln.lower().startswith("message:"):
            return ln[len("message:"):].strip()
    return lines[0]


def _q_value(model, q0: Array, j: int) -> float:
    jm = model.joints[j]
    if jm.nq == 2:
        return float(np.arctan2(q0[jm.idx_q + 1], q0[jm.idx_q]))
    return float(q0[jm.idx_q])


def _locked_configuration(model, locked: Mapping[str, float], pin) -> Array:
    """Pinocchio configuration with ``locked`` joints at their values, others neutral."""
    q0 = np.array(pin.neutral(model), dtype=float)
    for jn, v in locked.items():
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise InputError(f"locked.{jn} = {v!r}; must be a number (rad, or m for prismatic joints)") from None
        if not np.isfinite(v):
            raise InputError(f"locked.{jn} = {v!r}; must be finite")
        jm = model.joints[model.getJointId(jn)]
        if jm.nv != 1:
            raise InputError(f"locked.{jn}: joint {jn!r} ({jm.shortname()}) has {jm.nv} DOF; only "
                             "1-DOF joints can be given a value")
        if jm.nq == 2:
            q0[jm.idx_q:jm.idx_q + 2] = np.cos(v), np.sin(v)
        else:
            lo, hi = model.lowerPositionLimit[jm.idx_q], model.upperPositionLimit[jm.idx_q]
            if lo < hi and not (lo - 1e-9 <= v <= hi + 1e-9):
                raise JointLimitError(f"locked.{jn} = {v:.6g} is outside the joint limits [{lo:.6g}, {hi:.6g}]")
            q0[jm.idx_q] = v
    return q0


def _build_geometry(fmt: RobotFormat, full, prep: PreparedDescription, xml: str | None, gtype,
                    missing: list[MissingMesh], pin):
    """One GeometryModel; a mesh Pinocchio cannot read is dropped (recorded in ``missing``) and
    the build retried; a failure naming no mesh leaves the robot without that geometry."""
    kind = "collision" if gtype == pin.GeometryType.COLLISION else "visual"
    for _ in range(200):
        try:
            with native_stderr() as cpp:  # assimp/urdfdom messages: folded into the warning
                g = fmt.build_geometry(full, prep, xml, gtype, pin)
            cpp.warn(prep.path)
            return g, xml
        except Exception as exc:  # assimp/coal errors: ValueError/RuntimeError with long text
            msg = str(exc)
            culprit = None
            if xml is not None:
                for m in ET.fromstring(xml).iter("mesh"):
                    f = m.get("filename", "")
                    if f and f in msg:
                        culprit = f
                        break
            if culprit is None:
                missing.append(MissingMesh("(all)", "(all links)", kind,
                                           f"{kind} geometry could not be loaded: {_first_line(exc)}"
                                           f"{cpp.folded()}"))
                return pin.GeometryModel(), xml
            xml, removed = drop_mesh(xml, culprit)
            for link, k in removed:
                missing.append(MissingMesh(culprit, link, k, f"unreadable mesh: {_first_line(exc)}"))
    return pin.GeometryModel(), xml  # pragma: no cover
