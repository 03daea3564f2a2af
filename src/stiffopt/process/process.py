"""A process requirement: a tolerance and a process wrench model (thesis G.1.2).

YAML form (also accepted without the top-level ``process:`` key)::

    process:
      tolerance: {type: cylinder, radius: 0.5e-3, length: 5e-3}      # or a list, summed (C.3)
      wrench: {type: gaussian, mean: [0, 0, -50, 0, 0, 0], std: [0, 0, 5, 0, 0, 0]}

Tolerance types: ``cylinder {radius, length}``, ``sphere {radius}``, ``lateral {radius}``,
``angular {angle, axes}``, ``ellipsoid {semi_axes, rpy}``, ``matrix {matrix}``. Wrench types:
``fixed {force, moment}``, ``direction {direction}``, ``gaussian {mean, cov | std}``. Each may
carry ``at: {xyz: [..], rpy: [..]}``, the pose (m, rad) in the TCP frame of the frame it is given
in (default: the TCP). A process may instead name an installed process plugin:
``process: {type: drilling, radius: 0.5e-3}`` (entry-point group ``stiffopt.processes``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError, InputError, StiffoptError, suggest
from ..geometry import check_pose, pose_from_xyz_rpy, rotation_from_rpy
from ..plugins import PROCESSES
from . import tolerance as tol
from .tolerance import Tolerance
from .wrench import DirectionWrench, FixedWrench, GaussianWrench, WrenchModel

__all__ = ["Process", "drilling", "tolerance_from_spec", "wrench_from_spec"]


@dataclass(frozen=True, eq=False)
class Process:
    """What a process needs: a tolerance (eq. 3.11) and a process wrench model (3.3).

    Both are at the TCP point in TCP axes. Either may be ``None`` for metrics that need neither
    (isometry, determinant, ...).

    Attributes:
        tolerance: a :class:`Tolerance` (``.matrix`` (6, 6)) or None.
        wrench: a :class:`FixedWrench`, :class:`DirectionWrench` or :class:`GaussianWrench`, or None.
        name: optional label.
    """

    tolerance: Tolerance | None = None
    wrench: WrenchModel | None = None
    name: str = ""

    def __post_init__(self) -> None:
        t = self.tolerance
        if t is not None and not isinstance(t, Tolerance):
            if hasattr(t, "matrix"):
                t = tol.from_matrix(t.matrix)
            else:
                t = tol.from_matrix(t)
            object.__setattr__(self, "tolerance", t)
        w = self.wrench
        if w is not None and not isinstance(w, WrenchModel):
            a = np.asarray(w, dtype=float)
            if a.shape != (6,):
                raise InputError(
                    "wrench must be a FixedWrench, DirectionWrench or GaussianWrench (or a 6-vector "
                    f"[Fx Fy Fz Mx My Mz]), got {type(w).__name__} of shape {a.shape}"
                )
            object.__setattr__(self, "wrench", FixedWrench(a[:3], a[3:]))

    @property
    def wrench_kind(self) -> str | None:
        """``"fixed" | "direction" | "gaussian"``, or None when there is no wrench."""
        return None if self.wrench is None else self.wrench.kind

    @classmethod
    def from_spec(cls, spec: Mapping[str, Any], path: str = "process") -> "Process":
        """Build a process from its YAML/dict form (see the module docstring).

        Raises:
            ConfigError: one line naming the field path, the value and what is valid.
        """
        if isinstance(spec, Mapping) and set(spec) == {"process"}:
            spec = spec["process"]
        if not isinstance(spec, Mapping):
            raise ConfigError(f"{path} must be a mapping with 'tolerance' and 'wrench', got {spec!r}")
        spec = dict(spec)
        if "type" in spec:
            return _from_plugin(spec, path)
        allowed = {"tolerance", "wrench", "name"}
        extra = sorted(set(spec) - allowed)
        if extra:
            raise ConfigError(f"{path}.{extra[0]}: unknown field (valid: {', '.join(sorted(allowed))})")
        t = spec.get("tolerance")
        w = spec.get("wrench")
        return cls(
            tolerance=None if t is None else tolerance_from_spec(t, f"{path}.tolerance"),
            wrench=None if w is None else wrench_from_spec(w, f"{path}.wrench"),
            name=str(spec.get("name", "")),
        )

    def to_spec(self) -> dict:
        """Dict form at the TCP (tolerance as a matrix), readable by :meth:`from_spec`."""
        out: dict[str, Any] = {}
        if self.tolerance is not None:
            out["tolerance"] = {"type": "matrix", "matrix": self.tolerance.matrix.tolist()}
        if self.wrench is not None:
            out["wrench"] = self.wrench.to_spec()
        if self.name:
            out["name"] = self.name
        return {"process": out}


def drilling(radius: float = 0.5e-3, length: float = 5e-3, force: float = 50.0,
             force_std: float = 5.0) -> Process:
    """The thesis' drilling process (section 6.4): cylinder tolerance (C.17) and an axial load.

    The tool z axis points into the part along the hole and the TCP is the drill tip at the entry
    point, so the reaction force on the drill is ``-force`` along tool z.

    Args:
        radius: hole tolerance, m (thesis: 0.5 mm).
        length: hole depth, m (thesis: 5 mm, the blank thickness).
        force: mean axial force, N (thesis: 50 N).
        force_std: standard deviation of the axial force, N (thesis: 5 N); 0 gives a fixed wrench.
    """
    f = tol._positive(force, "force", allow_zero=True)
    s = tol._positive(force_std, "force_std", allow_zero=True)
    T = tol.cylinder(radius, length)
    if s == 0:
        w: WrenchModel = FixedWrench(force=[0.0, 0.0, -f])
    else:
        w = GaussianWrench(mean=[0, 0, -f, 0, 0, 0], std=[0, 0, s, 0, 0, 0])
    return Process(T, w, name="drilling")


# spec parsing --------------------------------------------------------------------------------
def _coerce(v: Any) -> Any:
    """YAML 1.1 reads ``5e-3`` (no dot) as a string: turn numeric strings into floats."""
    if isinstance(v, str):
        try:
            return float(v)
        except ValueError:
            return v
    if isinstance(v, Mapping):
        return {k: _coerce(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_coerce(x) for x in v]
    return v


def _pose_from_spec(at: Any, path: str) -> np.ndarray:
    if isinstance(at, Mapping):
        extra = sorted(set(at) - {"xyz", "rpy"})
        if extra:
            raise ConfigError(f"{path}.{extra[0]}: unknown field (valid: xyz, rpy)")
        xyz, rpy = at.get("xyz", [0, 0, 0]), at.get("rpy", [0, 0, 0])
        for k, v in (("xyz", xyz), ("rpy", rpy)):
            a = np.asarray(v, dtype=float) if isinstance(v, (list, tuple)) else None
            if a is None or a.shape != (3,) or not np.all(np.isfinite(a)):
                raise ConfigError(f"{path}.{k}: must be 3 finite numbers, got {v!r}")
        return pose_from_xyz_rpy(np.asarray(xyz, float), np.asarray(rpy, float))
    a = np.asarray(at, dtype=float) if isinstance(at, (list, tuple)) else None
    if a is None or a.shape != (4, 4):
        raise ConfigError(f"{path}: must be {{xyz: [x, y, z], rpy: [r, p, y]}} or a 4x4 pose, got {at!r}")
    try:
        return check_pose(a, path)
    except StiffoptError as exc:
        raise ConfigError(str(exc)) from None


_TOL_FIELDS = {
    "cylinder": ({"radius", "length"}, {"radius", "length"}),
    "sphere": ({"radius"}, {"radius"}),
    "lateral": ({"radius"}, {"radius"}),
    "angular": ({"angle"}, {"angle", "axes"}),
    "ellipsoid": ({"semi_axes"}, {"semi_axes", "rpy"}),
    "matrix": ({"matrix"}, {"matrix"}),
}


def _check_fields(spec: Mapping, path: str, kind: str, required: set, allowed: set) -> None:
    import difflib

    # an unknown field first: a misspelt required field would otherwise be reported as missing
    valid = sorted(allowed | {"type", "at"})
    extra = sorted(str(k) for k in set(spec) - allowed - {"type", "at"})
    if extra:
        close = difflib.get_close_matches(extra[0], valid, n=2, cutoff=0.6)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"{path}.{extra[0]}: unknown field for type {kind!r}{hint} (valid: {', '.join(valid)})")
    missing = sorted(required - set(spec))
    if missing:
        raise ConfigError(f"{path}.{missing[0]}: required for type {kind!r} (fields: {', '.join(sorted(allowed))})")


def tolerance_from_spec(spec: Any, path: str = "tolerance") -> Tolerance:
    """A :class:`Tolerance` from its dict form, or the sum of a list of them (eq. C.3)."""
    if isinstance(spec, (list, tuple)):
        if not spec:
            raise ConfigError(f"{path}: an empty list; give at least one tolerance")
        parts = [tolerance_from_spec(s, f"{path}[{i}]") for i, s in enumerate(spec)]
        return sum(parts[1:], parts[0])
    if not isinstance(spec, Mapping) or "type" not in spec:
        raise ConfigError(f"{path}: must be a mapping with a 'type' (valid: {', '.join(_TOL_FIELDS)}), got {spec!r}")
    spec = _coerce(dict(spec))
    kind = spec["type"]
    if not isinstance(kind, str) or kind not in _TOL_FIELDS:
        raise ConfigError(f"{path}.type: {suggest('tolerance type', str(kind), list(_TOL_FIELDS))}")
    _check_fields(spec, path, kind, *_TOL_FIELDS[kind])
    try:
        if kind == "cylinder":
            T = tol.cylinder(spec["radius"], spec["length"])
        elif kind in ("sphere", "lateral"):
            T = getattr(tol, kind)(spec["radius"])
        elif kind == "angular":
            T = tol.angular(spec["angle"], spec.get("axes", "xyz"))
        elif kind == "ellipsoid":
            R = None
            if "rpy" in spec:
                R = rotation_from_rpy(np.asarray(spec["rpy"], dtype=float))
            T = tol.ellipsoid(spec["semi_axes"], R)
        else:
            T = tol.from_matrix(spec["matrix"])
        if "at" in spec:
            T = T.at(_pose_from_spec(spec["at"], f"{path}.at"))
    except ConfigError:
        raise
    except (StiffoptError, ValueError, TypeError) as exc:
        raise ConfigError(f"{path}: {exc}") from exc
    return T


_WRENCH_FIELDS = {
    "fixed": (set(), {"force", "moment"}),
    "direction": ({"direction"}, {"direction"}),
    "gaussian": ({"mean"}, {"mean", "cov", "std"}),
}


def wrench_from_spec(spec: Any, path: str = "wrench") -> WrenchModel:
    """A wrench model from its dict form (see the module docstring)."""
    if not isinstance(spec, Mapping) or "type" not in spec:
        raise ConfigError(f"{path}: must be a mapping with a 'type' (valid: {', '.join(_WRENCH_FIELDS)}), got {spec!r}")
    spec = _coerce(dict(spec))
    kind = spec["type"]
    if not isinstance(kind, str) or kind not in _WRENCH_FIELDS:
        raise ConfigError(f"{path}.type: {suggest('wrench type', str(kind), list(_WRENCH_FIELDS))}")
    _check_fields(spec, path, kind, *_WRENCH_FIELDS[kind])
    pose = _pose_from_spec(spec["at"], f"{path}.at") if "at" in spec else None
    try:
        if kind == "fixed":
            if "force" not in spec and "moment" not in spec:
                raise ConfigError(f"{path}.force: a fixed wrench needs force and/or moment")
            return FixedWrench(spec.get("force", [0, 0, 0]), spec.get("moment", [0, 0, 0]), pose=pose)
        if kind == "direction":
            return DirectionWrench(spec["direction"], pose=pose)
        if "cov" in spec and "std" in spec:
            raise ConfigError(f"{path}: give either cov or std, not both")
        return GaussianWrench(spec["mean"], spec.get("cov"), std=spec.get("std"), pose=pose)
    except ConfigError:
        raise
    except (StiffoptError, ValueError, TypeError) as exc:
        # name the offending field when the message starts with it
        msg = str(exc)
        field = msg.split(" ", 1)[0]
        if field in _WRENCH_FIELDS[kind][1]:
            raise ConfigError(f"{path}.{field}: {msg.split(' ', 1)[1]}") from exc
        raise ConfigError(f"{path}: {msg}") from exc


def _from_plugin(spec: dict, path: str) -> Process:
    name = spec.pop("type")
    try:
        factory = PROCESSES.get(str(name))
    except StiffoptError as exc:
        raise ConfigError(f"{path}.type: {exc}") from exc
    params = _coerce(spec)
    try:
        out = factory(**params)
    except TypeError as exc:
        raise ConfigError(f"{path}: process {name!r} does not accept these fields: {exc}") from exc
    except StiffoptError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
    if isinstance(out, Mapping):
        return Process.from_spec(out, path)
    if not isinstance(out, Process):
        raise ConfigError(f"{path}.type: process plugin {name!r} returned {type(out).__name__}, not a Process")
    return out
