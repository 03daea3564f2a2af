"""Whole toolpaths optimised as one motion (thesis 7.7): drilling sequences and milling contours.

Public names: :class:`Toolpath` (the problem), :func:`plan_path` (sample -> graph -> refine ->
minimax -> certificate), :class:`PathResult`, :class:`Reconfiguration` (with its planned motion),
:class:`Certificate` and :class:`Limit`, :func:`minimax_refine`, :class:`PathFrameMetric` (metrics in the path frame
for milling), the path file :func:`load_path_file` / :func:`path_file_from_dict`, :func:`toolpath_from_setup`
and the exports in :mod:`stiffopt.path.export`.
"""

from __future__ import annotations

from ..optimise.search import _make_checker
from .certificate import Certificate, Limit
from .frame_metric import PathFrameMetric
from .graph import exhaustive_layers, solve_layers
from .minimax import minimax_refine
from .plan import PathResult, Reconfiguration, plan_path
from .problem import Toolpath
from .spec import PathFile, PathSetup, load_path_file, path_file_from_dict

__all__ = ["Toolpath", "plan_path", "PathResult", "Reconfiguration", "PathFrameMetric", "solve_layers",
           "exhaustive_layers", "PathFile", "PathSetup", "load_path_file", "path_file_from_dict",
           "toolpath_from_setup", "plan_path_file", "Certificate", "Limit", "minimax_refine"]


def toolpath_from_setup(setup: PathSetup, checker=None) -> Toolpath:
    """The :class:`Toolpath` of a built path file (collision checker from its obstacles and search
    settings unless given)."""
    if checker is None:
        checker = _make_checker(setup.robot, setup.obstacles, setup.options)
    p = setup.path
    return Toolpath(setup.robot, setup.tasks, setup.metric, setup.processes, kind=p.kind,
                    objective=setup.objective, max_joint_step=p.max_joint_step, deviation=p.deviation,
                    axis_deviation=p.axis_deviation, options=setup.options, checker=checker,
                    reconfiguration_cost=p.reconfiguration_cost, retract=p.retract)


def plan_path_file(setup: PathSetup, checker=None) -> tuple[Toolpath, PathResult]:
    """Build the toolpath of a path file and optimise it with the file's sample/refine settings."""
    tp = toolpath_from_setup(setup, checker)
    return tp, plan_path(tp, samples=setup.path.samples, refine_iters=setup.path.refine_iters)
