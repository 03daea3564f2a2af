"""Target sources as plugins: the ``targets:`` entries of a study, by their ``type``.

A target source is a pydantic model whose ``type`` field is ``Literal["<its name>"]``, registered
in the entry-point group ``stiffopt.target_sources`` under that name. The built-ins (``list``,
``grid``, ``mesh``, ``workpiece``, ``path``) are the models of :mod:`stiffopt.study.config`,
expanded by :func:`stiffopt.study.targets.generate_targets`; a plugin subclasses
:class:`TargetSourceSpec` and expands itself (:meth:`TargetSourceSpec.expand` yields its
placements, each with its targets). A study entry is validated against the model its ``type``
names, with pydantic's discriminated-union errors (``targets[0].positons: unknown key; did you
mean 'positions'?``, ``unknown target type 'gird'; did you mean 'grid'?``). Conformance check:
:func:`stiffopt.testing.check_target_source`.

Frames: every ``T_base_*`` is a pose in the robot base frame, m; a target's z axis is the tool
axis pointing into the workpiece (docs/study.md).
"""

from __future__ import annotations

import typing
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter

from ..errors import UnknownNameError
from ..plugins import TARGET_SOURCES, PluginError

__all__ = ["TargetSourceSpec", "Placed", "target_source_classes", "validate_target_source", "target_types"]


@dataclass(frozen=True)
class Placed:
    """One placement of a target source and its targets.

    Attributes:
        position, orientation: indices within the source (a grid point and one of its
            orientations; 0 when the source has no such notion).
        name: the orientation's (or the placement's) name, e.g. ``"horizontal"``.
        T_base_frame: (4, 4) the placement frame (where the work sits) in the base frame.
        xyz: (3,) the position drawn in the top-view heat maps, m, base frame.
        T_base_targets: (k, 4, 4) the TCP targets of this placement (k >= 1; the holes of a
            workpiece), base frame, tool z into the surface.
    """

    position: int
    orientation: int
    name: str
    T_base_frame: np.ndarray = field(repr=False)
    xyz: np.ndarray = field(repr=False)
    T_base_targets: np.ndarray = field(repr=False)


class TargetSourceSpec(BaseModel):
    """Base of a target-source plugin: unknown keys refused, frozen, no inf/NaN.

    A subclass declares ``type: Literal["<entry point name>"]`` and its settings, and implements
    :meth:`expand`."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    type: str

    def expand(self, base_dir: Path) -> Iterable[Placed]:
        """The placements of this source, in order (``base_dir``: the study file's folder, for
        files the source reads)."""
        raise NotImplementedError(f"target source {type(self).__name__} does not implement expand()")


def _tag_of(cls: type) -> str | None:
    f = getattr(cls, "model_fields", {}).get("type")
    args = typing.get_args(f.annotation) if f is not None else ()
    return args[0] if len(args) == 1 and isinstance(args[0], str) else None


_BAD: dict[str, str] = {}  # type name -> why its plugin is unusable (reported when a study names it)
_ADAPTER: list = []  # (classes, TypeAdapter of their discriminated union), rebuilt when they change


def target_source_classes() -> dict[str, type[BaseModel]]:
    """Type name -> model of every usable target source (broken plugins are left out with a
    warning; a study that names one gets a one-line :class:`~stiffopt.plugins.PluginError`)."""
    out = {}
    for name in TARGET_SOURCES.names():
        try:
            cls = TARGET_SOURCES.get(name)
        except UnknownNameError as exc:  # its import failed (warned once by the registry)
            _BAD[name] = str(exc)
            continue
        why = ""
        if not (isinstance(cls, type) and issubclass(cls, BaseModel)):
            why = f"{cls!r} is not a pydantic model (subclass stiffopt.study.target_source.TargetSourceSpec)"
        elif _tag_of(cls) != name:
            why = f"{cls.__name__}.type must be Literal[{name!r}]"
        elif name not in TARGET_SOURCES.builtins and not (
                issubclass(cls, TargetSourceSpec) and cls.expand is not TargetSourceSpec.expand):
            why = f"{cls.__name__} must subclass TargetSourceSpec and implement expand()"
        if why:
            if name not in _BAD:
                warnings.warn(f"target type plugin {name!r} is not usable: {why}", stacklevel=2)
            _BAD[name] = why
            continue
        out[name] = cls
    return out


def target_types() -> tuple[str, ...]:
    """The ``type`` names a study's targets may have."""
    return tuple(target_source_classes())


def validate_target_source(value: Any) -> BaseModel:
    """A study ``targets:`` entry validated against the model its ``type`` names.

    Raises:
        ValidationError: as pydantic's discriminated union (unknown type, unknown key, ...).
        PluginError: the type's plugin is broken (one line naming it).
    """
    classes = target_source_classes()
    tag = value.get("type") if isinstance(value, dict) else getattr(value, "type", None)
    if isinstance(tag, str) and tag in _BAD and tag not in classes:
        raise PluginError(f"target type plugin {tag!r} is not usable: {_BAD[tag]}")
    key = tuple(classes.values())
    if not _ADAPTER or _ADAPTER[0][0] != key:
        union = Annotated[Union[key], Field(discriminator="type")]  # type: ignore[valid-type]
        _ADAPTER[:] = [(key, TypeAdapter(union))]
    return _ADAPTER[0][1].validate_python(value)
