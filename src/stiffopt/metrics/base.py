"""The metric plugin interface (thesis G.1.3) and shared array checks.

A metric combines the robot's compliance ``C_x`` at the TCP (TCP axes) with a process requirement
(:class:`stiffopt.process.Process`) into a value per configuration. It declares

* ``better``: ``"lower"`` or ``"higher"``; :meth:`Metric.cost` is the value for lower-better
  metrics and minus the value for higher-better ones, so optimisers always minimise;
* what it needs: ``requires_tolerance``, ``requires_wrench`` (accepted wrench kinds, or None)
  and ``requires_linear`` (the stiffness model must be linear, ``dX = C_x F``, to propagate
  direction-only or Gaussian wrenches, thesis 3.3.2);
* ``scalar``: False for reports (``eigen``) that cannot be optimised.

:meth:`Metric.check_compatible` refuses a robot/process it cannot use with
:class:`stiffopt.errors.IncompatibleError`. Third-party metrics subclass :class:`Metric`, register
through the ``stiffopt.metrics`` entry point and can test themselves with
:func:`stiffopt.testing.check_metric`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import IncompatibleError, InputError, ShapeError, StiffoptError
from ..process import Process
from ..process.tolerance import Tolerance, check_tolerance_matrix

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["Metric", "Better", "as_process", "batch_shape", "check_compliance", "tolerance_matrix",
           "wrench_vector", "covariance_matrix"]

Array = NDArray[np.float64]
Better = Literal["lower", "higher"]
WRENCH_KINDS = ("fixed", "direction", "gaussian")


# array checks shared by the pure functions --------------------------------------------------
def check_compliance(C: ArrayLike, name: str = "C") -> Array:
    """``C`` as a float array of shape (..., 6, 6) with finite entries."""
    C = np.asarray(C, dtype=float)
    if C.ndim < 2 or C.shape[-2:] != (6, 6):
        raise ShapeError(f"{name} must have shape (..., 6, 6), got {C.shape}")
    if not np.all(np.isfinite(C)):
        raise InputError(f"{name} contains NaN or inf")
    return C


def tolerance_matrix(T: Any, name: str = "T") -> Array:
    """Tolerance matrix (..., 6, 6) from a :class:`Tolerance` (``.matrix``) or an array.

    Arrays are validated (finite, symmetric, positive semi-definite).
    """
    if isinstance(T, Tolerance):
        return T.matrix
    if hasattr(T, "matrix"):
        T = T.matrix
    return check_tolerance_matrix(T, name)


def wrench_vector(F: ArrayLike, name: str = "F") -> Array:
    """``F`` as a float array of shape (..., 6) with finite entries."""
    F = np.asarray(F, dtype=float)
    if F.ndim < 1 or F.shape[-1] != 6:
        raise ShapeError(f"{name} must have shape (..., 6) [Fx Fy Fz Mx My Mz], got {F.shape}")
    if not np.all(np.isfinite(F)):
        raise InputError(f"{name} contains NaN or inf")
    return F


def covariance_matrix(S: ArrayLike, name: str = "cov") -> Array:
    """Covariance (..., 6, 6): finite, symmetric and positive semi-definite (singular allowed)."""
    S = np.asarray(S, dtype=float)
    if S.ndim < 2 or S.shape[-2:] != (6, 6):
        raise ShapeError(f"{name} must have shape (..., 6, 6), got {S.shape}")
    if not np.all(np.isfinite(S)):
        raise InputError(f"{name} contains NaN or inf")
    scale = max(float(np.max(np.abs(S))), 1e-300)
    if float(np.max(np.abs(S - np.swapaxes(S, -1, -2)))) > 1e-9 * scale:
        raise InputError(f"{name} must be symmetric")
    S = 0.5 * (S + np.swapaxes(S, -1, -2))
    wmin = float(np.min(np.linalg.eigvalsh(S)))
    if wmin < -1e-9 * scale:
        raise InputError(f"{name} must be positive semi-definite, but has eigenvalue {wmin:.6g} < 0")
    return S


def batch_shape(**arrays: tuple[Array, int]) -> tuple[int, ...]:
    """Broadcast batch shape of ``name=(array, core_ndim)`` pairs; ShapeError naming them if none."""
    shapes = {k: a.shape[: a.ndim - nd] for k, (a, nd) in arrays.items()}
    try:
        return np.broadcast_shapes(*shapes.values())
    except ValueError:
        desc = ", ".join(f"{k} {arrays[k][0].shape}" for k in shapes)
        raise ShapeError(f"incompatible batch shapes: {desc} (leading dimensions must broadcast)") from None


def as_process(process: Any) -> "Process | None":
    """A :class:`Process` from a Process, its dict/YAML form, or None."""
    if process is None:
        return None

    if isinstance(process, Process):
        return process
    if isinstance(process, Mapping):
        return Process.from_spec(process)
    raise InputError(f"process must be a stiffopt.process.Process or its dict form, got {type(process).__name__}")


# the plugin class ----------------------------------------------------------------------------
class Metric(ABC):
    """Base class of stiffness metrics.

    Subclasses set the class attributes and implement :meth:`compute`. Parameters are keyword
    arguments of ``__init__`` (``get_metric(name, **params)`` passes them) and are reported by
    :meth:`params`.

    Class attributes:
        name: registry name.
        better: ``"lower"`` or ``"higher"``.
        description: one line for ``stiffopt metrics``.
        unit: unit of the value (``""`` if dimensionless).
        requires_tolerance: needs ``process.tolerance``.
        requires_wrench: wrench kinds accepted (subset of ``fixed``, ``direction``, ``gaussian``),
            or None if no wrench is needed.
        requires_linear: needs a linear stiffness model (``robot.stiffness_model.linear``).
        scalar: False for reports that cannot be optimised (then :meth:`cost` raises).
    """

    name: ClassVar[str] = ""
    better: ClassVar[Better] = "lower"
    description: ClassVar[str] = ""
    unit: ClassVar[str] = ""
    requires_tolerance: ClassVar[bool] = False
    requires_wrench: ClassVar[tuple[str, ...] | None] = None
    requires_linear: ClassVar[bool] = False
    scalar: ClassVar[bool] = True

    # parameters ------------------------------------------------------------------------------
    def params(self) -> dict[str, Any]:
        """The parameters this instance was built with (name -> value)."""
        return {}

    @classmethod
    def example_params(cls) -> dict[str, Any]:
        """Parameters valid for a conformance check when the metric has required parameters."""
        return {}

    @classmethod
    def requirements(cls) -> dict[str, Any]:
        """What the metric class needs: ``{"tolerance": bool, "wrench": [kinds] | None, "linear": bool}``.

        An instance may need more than its class (e.g. ``screw_compliance`` without a ``screw``
        takes the direction from the process wrench); the instance attributes say so.
        """
        return {"tolerance": bool(cls.requires_tolerance),
                "wrench": None if cls.requires_wrench is None else list(cls.requires_wrench),
                "linear": bool(cls.requires_linear)}

    # compatibility ---------------------------------------------------------------------------
    def wrench_hint(self, kind: str) -> str:
        """Extra advice when the process wrench has an unsupported ``kind`` (override)."""
        return ""

    def check_compatible(self, robot: "Robot | None", process: Any) -> None:
        """Raise :class:`IncompatibleError` if this metric cannot use ``robot`` and ``process``.

        Args:
            robot: the robot (its ``stiffness_model`` is checked when ``requires_linear``); None
                skips the robot checks.
            process: a :class:`stiffopt.process.Process`, its dict form, or None.
        """
        p = as_process(process)
        if self.requires_tolerance and (p is None or p.tolerance is None):
            raise IncompatibleError(
                f"metric {self.name!r} needs a process tolerance (process.tolerance), but the process has none"
            )
        if self.requires_wrench is not None:
            kinds = " or ".join(self.requires_wrench)
            if p is None or p.wrench is None:
                raise IncompatibleError(
                    f"metric {self.name!r} needs a {kinds} process wrench (process.wrench), but the process has none"
                )
            if p.wrench.kind not in self.requires_wrench:
                hint = self.wrench_hint(p.wrench.kind)
                raise IncompatibleError(
                    f"metric {self.name!r} needs a {kinds} wrench, but the process wrench is "
                    f"{p.wrench.kind}" + (f"; {hint}" if hint else "")
                )
        if self.requires_linear and robot is not None:
            model = getattr(robot, "stiffness_model", None)
            if model is not None and not getattr(model, "linear", True):
                mname = getattr(model, "name", type(model).__name__)
                raise IncompatibleError(
                    f"metric {self.name!r} needs a linear stiffness model (dX = C_x F), but robot "
                    f"{getattr(robot, 'name', '?')!r} uses {mname!r}, which is not linear"
                )

    # evaluation ------------------------------------------------------------------------------
    @abstractmethod
    def compute(self, C: Array, process: "Process | None") -> Array:
        """The metric from compliances ``C`` (..., 6, 6) at the TCP in TCP axes; shape (...)
        (reports may add trailing dimensions). ``process`` has passed :meth:`check_compatible`."""

    def evaluate(self, robot: "Robot", q: ArrayLike, process: Any = None, *, check: bool = True) -> Array:
        """Metric value for configurations ``q`` (..., n) rad; shape (...).

        Computes ``C_x = robot.compliance(q, axes="tcp")`` (at the TCP, TCP axes) then
        :meth:`compute`. ``check=False`` skips the configuration checks (hot loops).
        """
        p = as_process(process)
        self.check_compatible(robot, p)
        C = robot.compliance(q, axes="tcp", check=check)
        return self.compute(C, p)

    def prepare(self, robot: "Robot", process: Any = None) -> "Callable[[Array], Array] | None":
        """``q (B, n) -> value (B,)`` equal to ``evaluate(robot, q, process, check=False)``, with the
        process validated once here and no per-call checks (the search's inner loop), through the
        stiffness model's prepared path (``StiffnessModel.prepare_compliance``); None when there is
        none (a report metric, an incompatible process, a metric that overrides ``evaluate`` or
        ``cost`` without overriding this too): the caller then uses :meth:`cost` / :meth:`evaluate`."""
        p = self._prepared_process(robot, process, Metric)
        if p is None:
            return None
        compliance = robot.stiffness_model.prepare_compliance(robot)
        return lambda q: self.compute(compliance(q), p)

    def _prepared_process(self, robot: "Robot", process: Any, owner: type) -> Any:
        """The validated process when ``owner``'s :meth:`prepare` describes this metric (scalar,
        ``evaluate`` and ``cost`` not overridden below ``owner``, a stiffness model, a compatible
        process); None otherwise."""
        cls = type(self)
        if not self.scalar or cls.cost is not Metric.cost or cls.evaluate is not owner.evaluate:
            return None
        if getattr(robot, "stiffness_model", None) is None:
            return None
        try:
            p = as_process(process)
            self.check_compatible(robot, p)
        except StiffoptError:
            return None  # the plain call raises it where it is made
        return p

    def cost(self, robot: "Robot", q: ArrayLike, process: Any = None, *, check: bool = True) -> Array:
        """Lower-is-better cost: the value, or minus the value for ``better == "higher"``."""
        if not self.scalar:
            raise IncompatibleError(f"metric {self.name!r} is a report, not a scalar; it has no cost to optimise")
        v = self.evaluate(robot, q, process, check=check)
        return v if self.better == "lower" else -v

    def cost_from_value(self, value: ArrayLike) -> Array:
        """Cost of already computed values (sign flip for higher-better metrics)."""
        v = np.asarray(value, dtype=float)
        return v if self.better == "lower" else -v

    def __repr__(self) -> str:
        ps = ", ".join(f"{k}={v!r}" for k, v in self.params().items())
        return f"{type(self).__name__}({ps})"
