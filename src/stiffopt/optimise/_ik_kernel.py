"""Compiled Levenberg-Marquardt IK: kept as an import location; the kernel lives in
:mod:`stiffopt._kernels` (:func:`~stiffopt._kernels.solve_lm`), next to the forward kinematics and
Jacobian it shares with every other compiled path."""

from __future__ import annotations

from .._kernels import HAVE_NUMBA, solve_lm

__all__ = ["HAVE_NUMBA", "solve_lm"]
