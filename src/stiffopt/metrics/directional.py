"""Compliance and stiffness along a screw (thesis 3.1.5; axial compliance of table E.1)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from ..errors import IncompatibleError, InputError
from .base import Array, Metric, as_process, check_compliance, wrench_vector

__all__ = ["screw_compliance", "screw_stiffness", "ScrewComplianceMetric", "AxialComplianceMetric"]


def _unit(s: ArrayLike, name: str = "screw") -> Array:
    s = wrench_vector(s, name)
    n = np.linalg.norm(s, axis=-1, keepdims=True)
    if np.any(n < 1e-300):
        raise InputError(f"{name} must be a non-zero 6-vector")
    return s / n


def screw_compliance(C: ArrayLike, screw: ArrayLike) -> Array:
    """Compliance along a unit screw ``s``: ``s^T C s`` (the deflection along ``s`` per unit
    wrench along ``s``). ``screw`` (6,) or (..., 6) is normalised here.

    Example: the axial compliance of table E.1 is ``s = [0, 0, 1, 0, 0, 0]`` in tool axes, m/N.

    Returns:
        (...), m/N for a pure force direction, rad/(N m) for a pure moment.
    """
    C = check_compliance(C)
    s = _unit(screw)
    return np.einsum("...i,...ij,...j->...", s, C, s)


def screw_stiffness(C: ArrayLike, screw: ArrayLike) -> Array:
    """Stiffness along a unit screw, ``1 / (s^T C s)`` (thesis 3.1.5); inf where the compliance is 0."""
    c = screw_compliance(C, screw)
    with np.errstate(divide="ignore"):
        return np.where(c > 0, 1.0 / np.where(c > 0, c, 1.0), np.inf)


class ScrewComplianceMetric(Metric):
    """``s^T C_x s`` at the TCP in TCP axes along the parameter ``screw`` (6,), or, if it is not
    given, along the direction of the process wrench (its mean)."""

    name: ClassVar[str] = "screw_compliance"
    better = "lower"
    description = "compliance s^T C s along a screw (param screw, 6-vector; default: the process wrench direction)"
    unit = "m/N (force screw)"

    def __init__(self, screw: ArrayLike | None = None) -> None:
        self.screw = None if screw is None else _unit(np.asarray(screw, dtype=float).reshape(-1))
        if self.screw is None:  # the direction comes from the process wrench: declare it
            self.requires_wrench = ("fixed", "direction", "gaussian")

    def params(self) -> dict[str, Any]:
        return {"screw": None if self.screw is None else self.screw.tolist()}

    def check_compatible(self, robot, process) -> None:
        if self.screw is None:
            p = as_process(process)
            if p is None or p.wrench is None:
                raise IncompatibleError(
                    "metric 'screw_compliance' needs the parameter screw or a process wrench to take the direction from"
                )
            if float(np.linalg.norm(p.wrench.mean)) == 0.0:
                raise IncompatibleError("metric 'screw_compliance': the process wrench mean is zero, so it has no direction; give screw")
        super().check_compatible(robot, process)

    def compute(self, C, process):
        s = self.screw if self.screw is not None else process.wrench.mean
        return screw_compliance(C, s)


class AxialComplianceMetric(Metric):
    """Compliance along the tool z axis for a force along it, ``C_x[2, 2]`` in TCP axes (table E.1)."""

    name: ClassVar[str] = "axial_compliance"
    better = "lower"
    description = "compliance along tool z for a force along tool z, u^T C u, u = [0 0 1 0 0 0] (table E.1)"
    unit = "m/N"

    def compute(self, C, process):
        return screw_compliance(C, np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]))
