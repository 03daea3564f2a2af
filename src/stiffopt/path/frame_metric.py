"""A metric evaluated in the path frame, for milling: the process turns with the path.

A milling process (tolerance and wrench) is given in the path frame W of each waypoint
([feed, normal, axial], origin at the TCP; see :mod:`stiffopt.path.waypoints`). The tool may turn
about its axis (free rotation), so the TCP axes differ from W by a rotation about z that depends
on q. The compliance is moved into W axes (same point, the TCP): ``C_W = A C_tcp A^T`` with
``A = diag(R_W_tcp, R_W_tcp)`` and ``R_W_tcp = R_base_W^T R_base_tcp(q)``, and the metric's own
:meth:`~stiffopt.metrics.base.Metric.compute` is applied to ``C_W`` with the process in W. Every
metric of the registry (tolerance, expected value, probability, plugins) works unchanged.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..metrics.base import as_process
from ..screw import frame_change

__all__ = ["PathFrameMetric"]

Array = NDArray[np.float64]


class PathFrameMetric:
    """``metric`` evaluated with compliances in path-frame axes.

    Args:
        metric: a :class:`~stiffopt.metrics.base.Metric` (its ``compute`` is used).
        R_base_path: (3, 3) path-frame axes in the base frame, or (B, 3, 3) one per row of the
            configurations later passed to :meth:`evaluate` / :meth:`cost`.

    Duck-types the metric interface used by :func:`stiffopt.optimise.optimise` (``name``,
    ``better``, ``scalar``, ``check_compatible``, ``evaluate``, ``cost``, ``cost_from_value``).
    """

    def __init__(self, metric: Any, R_base_path: ArrayLike) -> None:
        self.metric = metric
        self.R = np.asarray(R_base_path, float)
        self.name = getattr(metric, "name", type(metric).__name__)
        self.better = getattr(metric, "better", "lower")
        self.scalar = getattr(metric, "scalar", True)
        self.unit = getattr(metric, "unit", "")

    def check_compatible(self, robot, process) -> None:
        self.metric.check_compatible(robot, process)

    def compliance(self, robot, q: ArrayLike, *, check: bool = False) -> Array:
        """``C_W`` (B, 6, 6): compliance at the TCP point in path-frame axes, for q (B, n) rad."""
        q = np.atleast_2d(np.asarray(q, float))
        T = robot.fk(q, check=check)
        C = robot.compliance(q, axes="tcp", check=False)
        R = np.swapaxes(self.R, -1, -2) @ T[..., :3, :3]  # R_W_tcp
        A = frame_change(R)  # diag(R_W_tcp, R_W_tcp), eq. A.17
        return A @ C @ np.swapaxes(A, -1, -2)

    def evaluate(self, robot, q: ArrayLike, process: Any = None, *, check: bool = True) -> Array:
        """Metric values (B,) with the process in path-frame axes."""
        q = np.atleast_2d(np.asarray(q, float))
        if q.shape[0] == 0:
            return np.empty(0)
        return np.asarray(self.metric.compute(self.compliance(robot, q, check=check), as_process(process)), float)

    def cost(self, robot, q: ArrayLike, process: Any = None, *, check: bool = True) -> Array:
        return self.cost_from_value(self.evaluate(robot, q, process, check=check))

    def cost_from_value(self, value: ArrayLike) -> Array:
        v = np.asarray(value, float)
        return v if self.better == "lower" else -v
