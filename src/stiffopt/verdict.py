"""Verdicts: does a metric value meet the process requirement?

The tolerance metric ``m = sqrt(dX^T T dX)`` (thesis eq. 3.11) is scaled so that the deflection
``dX`` stays inside the tolerance volume exactly when ``m <= 1``; the probability of staying within
under a Gaussian wrench, ``P(m^2 <= 1)`` (eq. C.24), meets the requirement when it reaches the
required level (default 0.95). Other metrics (compliances, isometry, expected values) carry no
requirement of their own: their verdict is ``None``.

This module is part of the core: it imports nothing from optimise, study, viewer or cli.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Verdict", "verdict", "DEFAULT_LEVEL", "has_verdict", "verdict_word"]

#: required probability of staying within tolerance when none is given
DEFAULT_LEVEL = 0.95

_TOLERANCE = ("tolerance",)
_PROBABILITY = ("probability_within",)


@dataclass(frozen=True)
class Verdict:
    """Whether one value meets the requirement.

    Attributes:
        within: True when met, False when not.
        requirement: the rule, e.g. ``"m <= 1"`` or ``"P >= 0.95"``.
        margin: how far from the limit: ``m`` as a multiple of the limit 1 (tolerance metric:
            ``m / 1``), or ``P - level`` (probability); dimensionless.
    """

    within: bool
    requirement: str
    margin: float

    def text(self) -> str:
        """``within (m <= 1)`` / ``NOT within (m = 24.6 x the tolerance)``."""
        if self.requirement.startswith("m"):
            return (f"within tolerance ({self.requirement})" if self.within else
                    f"NOT within tolerance: m = {self.margin:.3g} x the limit 1")
        return (f"meets {self.requirement}" if self.within else
                f"misses {self.requirement} by {-self.margin:.3g}")


def has_verdict(metric: str) -> bool:
    """The metric carries a process requirement (tolerance metric or its probability)."""
    return metric in _TOLERANCE or metric in _PROBABILITY


def verdict(metric: str, value: float | None, level: float = DEFAULT_LEVEL) -> Verdict | None:
    """The verdict of ``value`` of ``metric`` (None: no requirement, or no value)."""
    if value is None or not math.isfinite(float(value)) or not has_verdict(metric):
        return None
    v = float(value)
    if metric in _TOLERANCE:
        return Verdict(v <= 1.0, "m <= 1", v)
    return Verdict(v >= level, f"P >= {level:g}", v - level)


def verdict_word(metric: str, value: float | None, level: float = DEFAULT_LEVEL) -> str:
    """``"yes"``/``"no"`` for tables, ``""`` when the metric has no requirement."""
    v = verdict(metric, value, level)
    return "" if v is None else ("yes" if v.within else "no")
