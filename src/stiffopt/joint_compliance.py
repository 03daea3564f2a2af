"""Joint compliances given to a robot: compliance files, lists, mappings by joint name, or an
assumed value.

A compliance file is YAML ``joint_compliance: {joint_name: c}`` in rad/(N m) (m/N for prismatic
joints), as written by ``stiffopt identify`` / ``identify-cartesian`` (:func:`write_compliance_file`),
optionally with the identification ``covariance`` (rad^2/(N m)^2). Read as untrusted input
(:func:`stiffopt.configfile.read_yaml_file`: size-limited, recorded as a study input).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .errors import FileFormatError, InputError, OutputError, ShapeError, UnknownNameError, suggest

__all__ = ["read_compliance_file", "read_compliance_covariance", "write_compliance_file",
           "resolve_joint_compliance", "PlaceholderComplianceWarning", "MAX_JOINT_COMPLIANCE"]

Array = NDArray[np.float64]

#: the largest joint compliance, rad/(N m) (m/N for a prismatic joint): 1e4 x softer than any arm
MAX_JOINT_COMPLIANCE = 1.0


class PlaceholderComplianceWarning(UserWarning):
    """Joint compliances were not given: a 1e-4 rad/(N m) placeholder is used. Commands that
    refuse such a robot (:func:`require_known_compliance`) silence it, their error says it all."""


def read_compliance_file(path: str | Path) -> dict[str, float]:
    """Read a joint-compliance YAML file (as written by ``stiffopt identify``).

    The file holds a mapping ``joint_compliance: {joint_name: c}`` in rad/(N m).

    Returns:
        joint name -> compliance, rad/(N m).
    """
    from .configfile import read_yaml_file

    p = Path(path)
    data = read_yaml_file(p, "compliance file", f"compliance file {str(p)!r} is not valid YAML")  # records the file's hash for the study store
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


def read_compliance_covariance(path: str | Path, names: tuple[str, ...]) -> Array | None:
    """The identification covariance of the joint compliances ``names`` (n, n), rad^2/(N m)^2,
    from a compliance file's ``covariance`` key (written by ``stiffopt identify-cartesian``), or None
    when the file has none. Joints the file has no covariance for (filled from a model) get zero rows.

    Raises:
        FileFormatError: a malformed ``covariance`` entry.
    """
    from .configfile import read_yaml_file

    p = Path(path)
    data = read_yaml_file(p, "compliance file", f"compliance file {str(p)!r} is not valid YAML")
    cv = data.get("covariance") if isinstance(data, dict) else None
    if cv is None:
        return None
    try:
        pn = [str(x) for x in cv["parameters"]]
        M = np.asarray(cv["matrix"], dtype=float)
    except (TypeError, KeyError, ValueError) as exc:
        raise FileFormatError(f"compliance file {str(p)!r}: covariance must have 'parameters' (names) and "
                              "'matrix' (square, numbers)") from exc
    if M.shape != (len(pn), len(pn)) or not np.all(np.isfinite(M)) or not np.allclose(M, M.T, rtol=1e-9, atol=0):
        raise FileFormatError(f"compliance file {str(p)!r}: covariance.matrix must be a symmetric finite "
                              f"{len(pn)} x {len(pn)} matrix (one row per name in covariance.parameters)")
    idx = {nm: i for i, nm in enumerate(pn)}
    out = np.zeros((len(names), len(names)))
    have = [k for k, nm in enumerate(names) if nm in idx]
    sel = [idx[names[k]] for k in have]
    out[np.ix_(have, have)] = M[np.ix_(sel, sel)]
    if np.min(np.linalg.eigvalsh(out)) < -1e-9 * max(float(np.max(np.abs(out))), 1e-300):
        raise FileFormatError(f"compliance file {str(p)!r}: covariance.matrix is not positive semidefinite")
    return out


def write_compliance_file(path: str | Path, compliance: Mapping[str, float], **meta) -> None:
    """Write a joint-compliance YAML file that :meth:`Robot.from_urdf` reads back.

    Args:
        compliance: joint name -> compliance in rad/(N m).
        meta: extra top-level keys (e.g. ``robot``, ``source``), written before the values.
    """
    import yaml

    from .fileio import write_text  # hashlib: not on `import stiffopt`

    data = dict(meta)
    data["units"] = "rad/(N m)"
    data["joint_compliance"] = {str(k): float(v) for k, v in compliance.items()}
    _refuse_foreign_file(Path(path))
    write_text(path, yaml.safe_dump(data, sort_keys=False))  # atomic; a link is replaced


def _refuse_foreign_file(p: Path) -> None:
    """An existing regular file at ``p`` is replaced only when it is a compliance file (one stiffopt
    wrote, or one in its format): never a log, a URDF or the command's own input."""
    if p.is_symlink() or not p.is_file():
        return
    try:
        with open(p, "rb") as f:
            head = f.read(4 << 20).decode("utf-8", "replace")
    except OSError:
        return  # the write reports what is wrong with the path
    if not any(line.startswith("joint_compliance:") for line in head.splitlines()):
        raise OutputError(f"--out {str(p)!r} exists and is not a joint-compliance file (it would be "
                          "overwritten): choose another --out or remove it first")


def resolve_joint_compliance(jc, names: tuple[str, ...], all_names: tuple[str, ...] = (), *,
                             stacklevel: int = 4) -> tuple[Array, str]:
    """Compliances of the chain joints and their basis ("given", "assumed", "placeholder").

    Mapping keys that are joints of the file off the chain (``all_names``) are ignored."""
    n = len(names)
    if jc is None:
        warnings.warn(
            "no joint_compliance given: using 1e-4 rad/(N m) for every joint as a placeholder "
            "(optimise and study refuse it; give joint_compliance, or {assume: 1.0e-4})",
            PlaceholderComplianceWarning, stacklevel=stacklevel,
        )
        return np.full(n, 1e-4), "placeholder"
    basis = "given"
    if isinstance(jc, (str, Path)):
        jc = read_compliance_file(jc)
    if isinstance(jc, Mapping) and set(jc) == {"assume"}:
        v = jc["assume"]
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise InputError(f"joint_compliance.assume = {v!r}; must be a number in rad/(N m)") from None
        jc, basis = [v] * n, "assumed"
    if isinstance(jc, Mapping):
        unknown = [k for k in jc if k not in names and k not in all_names]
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
        if not np.isfinite(v) or v < 0 or v > MAX_JOINT_COMPLIANCE:
            raise InputError(
                f"joint_compliance[{k}] ({names[k]}) = {float(v)!r}; must be finite and >= 0 rad/(N m), "
                f"at most {MAX_JOINT_COMPLIANCE:g}"
            )
    return c, basis
