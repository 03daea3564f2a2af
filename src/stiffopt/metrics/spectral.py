"""Spectral metrics of the compliance/stiffness matrix (thesis 3.1.1-3.1.3).

All functions take compliances ``C`` (..., 6, 6) (m/N, 1/N, rad/(N m)) at some point and axes,
and are batched. The stiffness ``K = C^-1`` (eq. 2.1-2.3) only exists where ``C`` is invertible:
at a singular configuration (``min eig C <= rcond * max eig C``) stiffness-based values are
``inf`` (infinitely stiff in some direction), so batched studies carry on.
Note the matrices mix units (the thesis makes the point in 3.1.3): eigenvalues and
determinants of the full 6x6 matrices depend on the choice of length unit.
"""

from __future__ import annotations

from typing import ClassVar, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .. import kinematics as kin
from ..errors import InputError
from .base import Array, Metric, check_compliance

__all__ = [
    "EigenDecomposition",
    "eigen",
    "stiffness_from_compliance",
    "isometry",
    "translational_isometry",
    "determinant",
    "EigenMetric",
    "IsometryMetric",
    "TranslationalIsometryMetric",
    "DeterminantMetric",
]

RCOND = 1e-12


class EigenDecomposition(NamedTuple):
    """Eigen-decomposition of a compliance ``C = V diag(w) V^T`` (thesis 3.1.1).

    Attributes:
        compliance: eigenvalues ``w`` (..., 6), ascending (a wrench along ``V[..., :, k]`` deflects
            along the same vector by ``w[k]`` times its magnitude).
        vectors: ``V`` (..., 6, 6), eigenvectors in the columns, unit norm.
        stiffness: ``1 / w`` (..., 6), inf for zero compliance.
    """

    compliance: Array
    vectors: Array
    stiffness: Array


def eigen(C: ArrayLike) -> EigenDecomposition:
    """Eigenvalues and eigenvectors of ``C`` (..., 6, 6) (a report, not a scalar metric)."""
    C = check_compliance(C)
    w, V = np.linalg.eigh(0.5 * (C + np.swapaxes(C, -1, -2)))
    with np.errstate(divide="ignore"):
        k = np.where(w > 0, 1.0 / np.where(w > 0, w, 1.0), np.inf)
    return EigenDecomposition(w, V, k)


def _singular(w: Array, rcond: float) -> Array:
    return w[..., 0] <= rcond * np.maximum(w[..., -1], 1e-300)


def stiffness_from_compliance(C: ArrayLike, rcond: float = RCOND) -> tuple[Array, Array]:
    """``K = C^-1`` (..., 6, 6) via the eigen-decomposition, and the singular mask (...,).

    Singular configurations get ``inf`` in every entry of K.
    """
    C = check_compliance(C)
    w, V = np.linalg.eigh(0.5 * (C + np.swapaxes(C, -1, -2)))
    sing = _singular(w, rcond)
    winv = 1.0 / np.where(sing[..., None], 1.0, np.maximum(w, 1e-300))
    K = (V * winv[..., None, :]) @ np.swapaxes(V, -1, -2)
    K = np.where(sing[..., None, None], np.inf, K)
    return K, sing


def isometry(C: ArrayLike, part: str = "full", rcond: float = RCOND) -> Array:
    """Stiffness isometry: ratio of the largest to the smallest eigenvalue of ``K`` (thesis 3.1.2).

    Args:
        C: compliance (..., 6, 6).
        part: ``"full"``: the 6x6 matrix (the ratio equals that of ``C``'s eigenvalues);
            ``"translational"``: the translational block ``K[:3, :3]`` of ``K = C^-1`` (the
            "translational isometry" of table 6.1 / E.1).
        rcond: singularity threshold on ``min eig C / max eig C``.

    Returns:
        ratio >= 1 (...); 1 is isotropic; inf at singular configurations.
    """
    if part == "translational":
        return translational_isometry(C, rcond)
    if part != "full":
        raise InputError(f"part must be 'full' or 'translational', got {part!r}")
    C = check_compliance(C)
    w = np.linalg.eigvalsh(0.5 * (C + np.swapaxes(C, -1, -2)))
    sing = _singular(w, rcond)
    return np.where(sing, np.inf, w[..., -1] / np.where(sing, 1.0, w[..., 0]))


def translational_isometry(C: ArrayLike, rcond: float = RCOND) -> Array:
    """Isometry of the translational stiffness block: ``max eig / min eig of K[:3, :3]``, ``K = C^-1``.

    Returns:
        ratio >= 1 (...); inf at singular configurations.
    """
    K, sing = stiffness_from_compliance(C, rcond)
    Kt = np.where(sing[..., None, None], np.eye(3), K[..., :3, :3])
    w = np.linalg.eigvalsh(Kt)
    return np.where(sing, np.inf, w[..., -1] / np.maximum(w[..., 0], 1e-300))


def determinant(C: ArrayLike, rcond: float = RCOND) -> Array:
    """Determinant of the stiffness matrix ``det K = 1 / det C`` (thesis 3.1.3); inf if singular.

    Computed as ``exp(-log det C)`` from the eigenvalues for range safety. Units mix N/m, N, N m/rad.
    """
    C = check_compliance(C)
    w = np.linalg.eigvalsh(0.5 * (C + np.swapaxes(C, -1, -2)))
    sing = _singular(w, rcond)
    logdet = np.sum(np.log(np.where(sing[..., None], 1.0, np.maximum(w, 1e-300))), axis=-1)
    with np.errstate(over="ignore"):
        return np.where(sing, np.inf, np.exp(-logdet))


# plugin classes ------------------------------------------------------------------------------
class EigenMetric(Metric):
    """Eigenvalues of ``C_x`` at the TCP in TCP axes (report only; ``evaluate`` -> (..., 6))."""

    name: ClassVar[str] = "eigen"
    better = "lower"
    description = "eigenvalues of the compliance C_x (report only, not optimisable) (thesis 3.1.1)"
    unit = "mixed (m/N, rad/(N m))"
    scalar = False

    def compute(self, C, process):
        return eigen(C).compliance

    def report(self, robot, q, process=None) -> EigenDecomposition:
        """The full :class:`EigenDecomposition` of ``C_x`` at the TCP in TCP axes."""
        return eigen(robot.compliance(q, axes="tcp"))


class IsometryMetric(Metric):
    """Ratio of the extreme eigenvalues of the full stiffness matrix (thesis 3.1.2)."""

    name: ClassVar[str] = "isometry"
    better = "lower"
    description = "ratio of extreme eigenvalues of the 6x6 stiffness K (1 = isotropic) (thesis 3.1.2)"

    def compute(self, C, process):
        return isometry(C, "full")


class TranslationalIsometryMetric(Metric):
    """Ratio of the extreme eigenvalues of the translational stiffness ``K[:3, :3]`` (table 6.1)."""

    name: ClassVar[str] = "translational_isometry"
    better = "lower"
    description = "ratio of extreme eigenvalues of the translational stiffness block K[:3,:3] (table 6.1)"

    def compute(self, C, process):
        return translational_isometry(C)

    def prepare(self, robot, process=None):
        """The model's prepared ``C_x`` then the compiled eigenvalue ratio (the same LAPACK calls)."""
        p = self._prepared_process(robot, process, TranslationalIsometryMetric)
        if p is None or not kin.use_compiled():
            return super().prepare(robot, process)
        from .._kernels.refine import translational_isometry as compiled

        compliance = robot.stiffness_model.prepare_compliance(robot)

        def trans_iso(q):
            C = compliance(q)
            if not np.all(np.isfinite(C)):
                return self.compute(C, p)  # it says what is wrong
            return compiled(C, RCOND)

        return trans_iso


class DeterminantMetric(Metric):
    """Determinant of the stiffness matrix (thesis 3.1.3); higher is stiffer."""

    name: ClassVar[str] = "determinant"
    better = "higher"
    description = "determinant of the stiffness K = C^-1 (thesis 3.1.3; units mixed)"
    unit = "N^6/rad^3"

    def compute(self, C, process):
        return determinant(C)
