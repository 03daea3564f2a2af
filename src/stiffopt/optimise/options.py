"""The settings of the global search: one schema, written once.

:class:`SearchSpec` is the ``search:`` section of task, path and study files; :class:`SearchOptions`
is the same schema plus the runtime-only IK solver (``ik``), what :func:`stiffopt.optimise.optimise`
takes. Every bound is written once, in the field annotations of :class:`SearchSpec`; a bad value
is a one-line :class:`~stiffopt.errors.ConfigError` in a file (with the file and the field path) and
a one-line :class:`~stiffopt.errors.InputError` from Python (``SearchOptions(starts=0)``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import Field, StrictInt, field_validator

from ..configfile import Options, resolve_path
from ..errors import suggest
from ..plugins import IK_SOLVERS

__all__ = ["SearchSpec", "SearchOptions", "SEED_LIMIT"]

#: seeds are below 2^32: a study folds larger seeds into 32 bits, where they would alias smaller ones
SEED_LIMIT = 2**32

NonNegFloat = Annotated[float, Field(ge=0)]
PosFloat = Annotated[float, Field(gt=0)]
Count = Annotated[StrictInt, Field(ge=1)]


class SearchSpec(Options):
    """Search settings (the ``search:`` section of task, path and study files).

    Attributes:
        seed: random seed; the same seed gives the same result (0 <= seed < 2^32).
        starts: number of random IK seeds in the global stage.
        refine: number of distinct candidates refined locally.
        max_solutions: number of ranked solutions reported.
        limit_margin: joint-limit margin, rad.
        singularity_margin: minimum smallest-singular-value of the task Jacobian (rows of
            ``[x y z rx ry rz]`` constrained by the task, target axes; m/rad mixed).
        clearance: minimum clearance to obstacles and between checked link pairs, m.
        self_collision: check self-collision (adjacent links and links two apart excluded).
        tool_radius: radius of the tool cylinder (tip origin to TCP) for collision checks, m;
            default 0.02 m (None: no tool geometry). The tool is checked against obstacles and
            the robot's links.
        tool_mesh: a mesh file (tip frame, m) used as the tool body instead of the cylinder.
        strict_collision: refuse a robot whose links lack collision geometry (missing meshes)
            instead of reporting them as unchecked (``OptimiseResult.unchecked_links``).
        tip_allowance: length at the tool tip left out of the tool cylinder, m (the drill bit that
            enters the workpiece).
        distinct_tol: joint-space distance (rad) below which two solutions are the same.
        refine_iters: maximum refinement iterations.
        fd_step: finite-difference step along the manifold, rad (at most 0.5: larger steps are
            not a derivative).
        ik_iters: iterations of the default numeric IK in the global stage.
        ik: the IK solver of the global stage, by its name in the entry-point group
            ``stiffopt.ik_solvers`` (``numeric``: :class:`~stiffopt.optimise.ik.NumericIK`).
        on_singular: when every solution violates the singularity margin: ``"error"`` raises
            :class:`~stiffopt.errors.SingularityError`, ``"unreachable"`` returns an unreachable
            result with ``reason="singularity margin"``.
    """

    _label: ClassVar[str] = "search option"

    seed: Annotated[StrictInt, Field(ge=0, le=SEED_LIMIT - 1)] = 0
    starts: Count = 160
    refine: Count = 8
    max_solutions: Count = 10
    limit_margin: NonNegFloat = 0.02
    singularity_margin: NonNegFloat = 0.01
    clearance: NonNegFloat = 0.0
    self_collision: bool = True
    tool_radius: PosFloat | None = 0.02
    tool_mesh: str | None = None
    strict_collision: bool = False
    tip_allowance: NonNegFloat = 0.02
    distinct_tol: PosFloat = 0.5
    refine_iters: Annotated[StrictInt, Field(ge=0)] = 40
    fd_step: Annotated[float, Field(gt=0, le=0.5)] = 2e-3
    ik_iters: Count = 40
    ik: Annotated[str, Field(max_length=200)] = "numeric"
    on_singular: Literal["error", "unreachable"] = "error"

    @field_validator("seed", "starts", "refine", "max_solutions", "refine_iters", "ik_iters", mode="before")
    @classmethod
    def _numpy_int(cls, v: Any) -> Any:
        # a numpy integer (a seed drawn by numpy) is an integer; a bool or a float is not
        return int(v) if isinstance(v, np.integer) else v

    @field_validator("ik")
    @classmethod
    def _known_ik(cls, v: Any) -> Any:
        if isinstance(v, str) and v not in IK_SOLVERS:  # SearchOptions also takes a solver object
            raise ValueError(suggest("IK solver", v, IK_SOLVERS.names()))
        return v

    def build(self, base_dir: str | Path | None = None, **overrides: Any) -> "SearchOptions":
        """The :class:`SearchOptions` of these settings (``tool_mesh`` resolved against
        ``base_dir``; ``overrides`` that are not None replace settings, e.g. the CLI's
        ``--starts``; ``ik=`` sets the IK solver)."""
        d = {k: getattr(self, k) for k in SearchSpec.model_fields}
        if d.get("tool_mesh"):
            d["tool_mesh"] = str(resolve_path(d["tool_mesh"], base_dir))
        d.update({k: v for k, v in overrides.items() if v is not None})
        return SearchOptions(**d)


class SearchOptions(SearchSpec):
    """Settings of :func:`~stiffopt.optimise.optimise`: the fields of :class:`SearchSpec` (the same
    bounds; see there), except that ``ik``, the IK solver of the global stage, is an object (any
    :class:`~stiffopt.optimise.ik.IKSolver`) or a name of the entry-point group
    ``stiffopt.ik_solvers``; None (the default) is :class:`NumericIK` with ``ik_iters`` and
    ``limit_margin``. Frozen: :meth:`replace` makes a validated copy."""

    ik: Annotated[Any, Field(exclude=True)] = None
