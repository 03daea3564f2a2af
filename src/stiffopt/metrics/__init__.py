"""Stiffness metrics: pure batched array functions and plugin classes (thesis 3, C, G.1.3).

Pure functions (``C`` (..., 6, 6), ``T`` and wrenches at the same point, in the same axes)::

    tolerance(C, T, F)                      # m = sqrt(dX^T T dX), dX = C F       (3.11)
    relative_tolerance(C, T, u)             # m_rel for a unit direction          (3.15)
    expected_tolerance(C, T, mean, cov)     # E[m^2]                              (C.25)
    probability_within(C, T, mean, cov)     # P(m^2 <= 1)                         (C.24)
    eigen(C); isometry(C); translational_isometry(C); determinant(C)
    desired_stiffness_distance(C, K_d); screw_compliance(C, s); screw_stiffness(C, s)

Plugins: ``get_metric(name, **params)`` returns a :class:`Metric` from the ``stiffopt.metrics``
entry-point registry (:data:`stiffopt.plugins.METRICS`); built-ins register the same way.
"""

from __future__ import annotations

import inspect
from typing import Any

from ..errors import InputError, StiffoptError, suggest
from .. import plugins  # plugins.METRICS read at each call (tests swap the registry)
from .base import Metric
from .desired import DesiredStiffnessMetric, desired_stiffness_distance
from .directional import AxialComplianceMetric, ScrewComplianceMetric, screw_compliance, screw_stiffness
from .spectral import (
    DeterminantMetric,
    EigenDecomposition,
    EigenMetric,
    IsometryMetric,
    TranslationalIsometryMetric,
    determinant,
    eigen,
    isometry,
    stiffness_from_compliance,
    translational_isometry,
)
from .toleranced import (
    ExpectedToleranceMetric,
    ProbabilityWithinMetric,
    RelativeToleranceMetric,
    ToleranceMetric,
    deflection_distribution,
    expected_tolerance,
    probability_within,
    relative_tolerance,
    tolerance,
)

__all__ = [
    "tolerance",
    "relative_tolerance",
    "expected_tolerance",
    "probability_within",
    "deflection_distribution",
    "eigen",
    "EigenDecomposition",
    "isometry",
    "translational_isometry",
    "determinant",
    "stiffness_from_compliance",
    "desired_stiffness_distance",
    "screw_compliance",
    "screw_stiffness",
    "Metric",
    "get_metric",
    "metric_names",
    "metric_class",
    "metric_unit",
    "ToleranceMetric",
    "RelativeToleranceMetric",
    "ExpectedToleranceMetric",
    "ProbabilityWithinMetric",
    "EigenMetric",
    "IsometryMetric",
    "TranslationalIsometryMetric",
    "DeterminantMetric",
    "DesiredStiffnessMetric",
    "ScrewComplianceMetric",
    "AxialComplianceMetric",
]


def metric_names() -> list[str]:
    """Names of the installed metrics (entry-point group ``stiffopt.metrics``), sorted."""
    return plugins.METRICS.names()


def metric_class(name: str) -> Any:
    """The registered object (a :class:`Metric` subclass or factory) for ``name``.

    Raises:
        UnknownNameError: not installed (lists installed names and close matches).
    """
    return plugins.METRICS.get(name)


def metric_unit(name: str) -> str:
    """The unit of a metric's values: ``"dimensionless"`` when it has none, ``"?"`` when the metric
    is not installed or cannot be built without parameters (tables and figures still work)."""
    try:
        u = str(getattr(get_metric(name), "unit", ""))
    except StiffoptError:
        return "?"
    return u or "dimensionless"


def get_metric(name: str | Metric, **params: Any) -> Metric:
    """A metric instance by registry name, built with ``params`` (e.g. ``desired=K``).

    A :class:`Metric` instance is returned unchanged (``params`` must then be empty).

    Raises:
        UnknownNameError: unknown name (with close matches).
        InputError: a parameter the metric does not take, or an invalid value.
    """
    if isinstance(name, Metric):
        if params:
            raise InputError(f"metric {name.name!r} is already built; cannot apply parameters {sorted(params)}")
        return name
    obj = metric_class(str(name))
    if isinstance(obj, Metric):
        if params:
            raise InputError(f"metric {name!r} is registered as an instance and takes no parameters, got {sorted(params)}")
        return obj
    if not callable(obj):
        raise InputError(f"metric plugin {name!r} is {type(obj).__name__}, not a Metric class or factory")
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        sig = None
    if sig is not None:
        accepts_kw = any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values())
        valid = [k for k, p in sig.parameters.items() if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
        unknown = [k for k in params if k not in valid]
        if unknown and not accepts_kw:
            msg = suggest(f"parameter of metric {name!r}", unknown[0], valid)
            raise InputError(msg if valid else f"metric {name!r} takes no parameters, got {unknown[0]!r}")
    m = obj(**params)
    if not isinstance(m, Metric):
        raise InputError(f"metric plugin {name!r} built a {type(m).__name__}, not a stiffopt.metrics.Metric")
    return m
