"""Joint-configuration optimisation for process tasks, global over the redundancy.

Public names: :class:`Task`, :class:`Stroke`, :class:`SearchOptions`, :func:`optimise`,
:func:`optimise_many`, :class:`OptimiseResult`, :class:`Solution`, :class:`StrokeResult`,
:class:`MultiResult`, the IK interface :class:`IKSolver`, :class:`NumericIK` and :func:`ik_solver`
(a solver by its ``stiffopt.ik_solvers`` name); collision objects
live in :mod:`stiffopt.optimise.collision` (imported lazily: it loads coal).
"""

from __future__ import annotations

from .ik import IKSolver, NumericIK, ik_solver
from .result import OptimiseResult, Solution, StrokeResult
from .search import MultiResult, Pool, SearchOptions, evaluate_stroke, optimise, optimise_many, search_pool
from .task import Stroke, Task

__all__ = [
    "Task",
    "Stroke",
    "SearchOptions",
    "optimise",
    "optimise_many",
    "evaluate_stroke",
    "search_pool",
    "Pool",
    "OptimiseResult",
    "Solution",
    "StrokeResult",
    "MultiResult",
    "IKSolver",
    "NumericIK",
    "ik_solver",
]
