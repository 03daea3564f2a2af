"""The typed records of a study's results: one :class:`TargetResult` per target, holding one
:class:`MetricOutcome` per metric.

An evaluator (:mod:`stiffopt.study.evaluate`) returns a :class:`TargetResult`; the store keeps its
:meth:`~TargetResult.to_json` in the ``data`` column of ``results`` and gives it back with
:meth:`~TargetResult.from_json` (validated: a row of the wrong shape is a damaged row, never a
``KeyError`` later); the results, the seeding pass, the misplacement test, the CSV export and the
reports read the fields. The records are frozen pydantic models (one schema; nothing mirrors them).

JSON layout of a target (what ``results.data`` holds; the layout of stores written before these
records existed, which still load and resume)::

    {"target": i, "reached": bool, "reason": str, "best_metric": float|null,
     "worst_metric": float|null, "evaluated": int,
     "metrics": {name: {"reached", "best", "worst", "q_best", "q_worst", "margins", "evaluated",
                        "reason", ["from_other_metric"], ["compliance_uncertainty"], ["path"]}},
     ["first_pass": {name: {"reached", "best", "q_best"}}, "improved": bool,
      "improvements": [[name, before, after], ...]]}

Non-finite numbers are written ``null`` (:func:`stiffopt.fileio.to_jsonable`): a ``clearance``
margin of ``null`` means the robot had nothing to collide with.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError

from ..errors import InputError
from ..fileio import to_jsonable

__all__ = ["MetricOutcome", "FirstPass", "TargetResult"]


def _count(v: Any) -> Any:
    return 0 if v is None else v  # stores from before the records wrote null for "none evaluated"


Count = Annotated[int, BeforeValidator(_count), Field(ge=0)]
Config = tuple[float, ...]


class _Record(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=True)

    def to_json(self) -> dict[str, Any]:
        """The record as JSON data (non-finite numbers ``null``; optional fields left out when
        unset, so the layout is the module docstring's)."""
        return to_jsonable(self.model_dump(exclude=self._optional_unset()))

    def _optional_unset(self) -> set[str]:
        return set()

    @classmethod
    def from_json(cls, data: Mapping[str, Any] | str | bytes):
        """The record from its JSON data (a mapping, or JSON text), validated.

        Raises:
            InputError: one line naming the first field of the wrong kind.
        """
        try:
            if isinstance(data, (str, bytes)):
                return cls.model_validate_json(data)
            return cls.model_validate(data)
        except ValidationError as exc:
            raise InputError(f"not a {cls.__name__}: {_first_error(exc)}") from None


def _first_error(exc: ValidationError) -> str:
    e = exc.errors(include_url=False)[0]
    where = ".".join(str(p) for p in e.get("loc", ())) or "(top level)"
    got = repr(e.get("input"))
    return f"{where}: {e.get('msg', 'invalid')} (got {got[:40] + '...' if len(got) > 40 else got})"


class MetricOutcome(_Record):
    """One metric at one target.

    Attributes:
        reached: the target has a feasible configuration for this metric (one fact per target:
            the same for every metric of a :class:`TargetResult`).
        best, worst: the best and worst metric value found (the metric's unit, ``stiffopt
            metrics``), None when not reached.
        q_best, q_worst: the corresponding joint configurations (n,), rad, URDF joint order.
        margins: at ``q_best``: ``joint_limit`` (rad), ``singularity`` (smallest singular value of
            the Jacobian, the margin's unit), ``clearance`` (m; None when nothing can collide).
        evaluated: configurations evaluated.
        reason: why not reached (``"no IK solution"``, ``"joint limit margin"``, ``"singularity
            margin"``, ``"collision"``, ``"stroke"``, ...), ``""`` when reached.
        from_other_metric: evaluated on other metrics' feasible solutions (one feasibility per
            target, :meth:`stiffopt.study.build.StudyContext.evaluate`).
        compliance_uncertainty: at the primary metric's ``q_best`` with a compliance covariance:
            :meth:`stiffopt.metrics.uncertainty.ComplianceUncertainty.to_dict`.
        path: a path target's plan (:mod:`stiffopt.study.path_target`): every configuration, the
            metric along the path, lower bound, naive value, reconfigurations.
    """

    reached: bool = False
    best: float | None = None
    worst: float | None = None
    q_best: Config | None = None
    q_worst: Config | None = None
    margins: dict[str, float | None] | None = None
    evaluated: Count = 0
    reason: str = ""
    from_other_metric: bool = False
    compliance_uncertainty: dict[str, int | float | None] | None = None
    path: dict[str, Any] | None = None

    @classmethod
    def unreached(cls, reason: str = "", evaluated: int = 0) -> "MetricOutcome":
        """A metric without a solution, and why."""
        return cls(reached=False, reason=reason, evaluated=evaluated)

    def _optional_unset(self) -> set[str]:
        out = set()
        if not self.from_other_metric:
            out.add("from_other_metric")
        if self.compliance_uncertainty is None:
            out.add("compliance_uncertainty")
        if self.path is None:
            out.add("path")
        return out

    def replace(self, **changes: Any) -> "MetricOutcome":
        """A copy with ``changes`` (validated)."""
        return type(self).model_validate({**self.model_dump(), **changes})


class FirstPass(_Record):
    """What the neighbour-seeding pass keeps of a metric's first-pass result (the seeds of its
    neighbours): ``reached``, the ``best`` value and its configuration ``q_best`` (rad)."""

    reached: bool = False
    best: float | None = None
    q_best: Config | None = None


class TargetResult(_Record):
    """One target of a study, evaluated.

    Attributes:
        target: the target index.
        reached: the primary (first) metric's ``reached``, i.e. the target's (one feasibility).
        reason: why not reached (the primary metric's reason, ``"unreachable"`` if it gave none),
            ``""`` when reached.
        best_metric, worst_metric: the primary metric's ``best`` and ``worst``.
        evaluated: configurations evaluated over every metric.
        metrics: name -> :class:`MetricOutcome`, primary first.
        first_pass: after neighbour seeding, each metric's first-pass result (the seeds).
        improved: neighbour seeding improved a metric of this target.
        improvements: neighbour seeding's ``(metric, before, after)`` per optimised metric.
    """

    target: Annotated[int, Field(ge=0)]
    reached: bool = False
    reason: str = ""
    best_metric: float | None = None
    worst_metric: float | None = None
    evaluated: Count = 0
    metrics: dict[str, MetricOutcome] = Field(default_factory=dict)
    first_pass: dict[str, FirstPass] | None = None
    improved: bool = False
    improvements: tuple[tuple[str, float | None, float | None], ...] = ()

    @classmethod
    def of(cls, target: int, primary: str, metrics: Mapping[str, MetricOutcome]) -> "TargetResult":
        """The result of a target from its metrics (``primary`` decides reached, reason and the
        best/worst columns)."""
        p = metrics[primary]
        return cls(target=int(target), reached=p.reached,
                   reason="" if p.reached else (p.reason or "unreachable"),
                   best_metric=p.best, worst_metric=p.worst,
                   evaluated=sum(m.evaluated for m in metrics.values()), metrics=dict(metrics))

    @classmethod
    def coerce(cls, r: "TargetResult | Mapping[str, Any]") -> "TargetResult":
        """``r`` as a record: an evaluator may return the record or its JSON data (a dict in the
        layout of the module docstring)."""
        return r if isinstance(r, cls) else cls.from_json(r)

    def metric(self, name: str) -> MetricOutcome | None:
        """The outcome of metric ``name`` (None when not computed, e.g. a seeding job's others)."""
        return self.metrics.get(name)

    def with_metrics(self, metrics: Mapping[str, MetricOutcome], primary: str, **changes: Any
                     ) -> "TargetResult":
        """A copy with ``metrics`` (the target's reached, reason, best/worst columns from
        ``primary``) and ``changes`` (``first_pass``, ``improved``, ``improvements``)."""
        p = metrics[primary]
        data = {**self.model_dump(), **changes}
        data.update(metrics=dict(metrics), reached=p.reached, best_metric=p.best, worst_metric=p.worst,
                    reason="" if p.reached else (p.reason or self.reason))
        return type(self).model_validate(data)

    def _optional_unset(self) -> set[str]:
        return set() if self.first_pass is not None else {"first_pass", "improved", "improvements"}

    def to_json(self) -> dict[str, Any]:
        out = to_jsonable(self.model_dump(exclude=self._optional_unset() | {"metrics"}))
        metrics = {k: m.to_json() for k, m in self.metrics.items()}
        return {k: (metrics if k == "metrics" else out[k]) for k in type(self).model_fields
                if k == "metrics" or k in out}

    def json_text(self) -> str:
        """:meth:`to_json` as strict JSON text (what the store writes)."""
        return json.dumps(self.to_json(), allow_nan=False)
