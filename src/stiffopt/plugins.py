"""Runtime plugin registries (thesis appendix G), loaded from Python entry points.

One small :class:`Registry` type serves every plugin kind:

=================== ============================ ===================================================
registry            entry-point group            an entry point names
=================== ============================ ===================================================
``ROBOTS``          ``stiffopt.robots``          a factory ``f(tool=None, joint_compliance=None,
                                                 **from_file_kwargs) -> Robot`` (a named robot)
``ROBOT_FORMATS``   ``stiffopt.robot_formats``   a :class:`stiffopt.description.RobotFormat`
                                                 subclass (a description file format)
``STIFFNESS``       ``stiffopt.stiffness``       a :class:`stiffopt.stiffness.StiffnessModel` subclass
``PROCESSES``       ``stiffopt.processes``       a process-requirement class or factory
``METRICS``         ``stiffopt.metrics``         a metric class
``IK_SOLVERS``      ``stiffopt.ik_solvers``      a :class:`stiffopt.optimise.IKSolver` subclass
``TARGET_SOURCES``  ``stiffopt.target_sources``  a pydantic model of a study ``targets:`` entry
                                                 (:class:`stiffopt.study.target_source.TargetSourceSpec`)
=================== ============================ ===================================================

Built-ins register the same way, through stiffopt's own entry points. The registries of the later
groups (robot formats, IK solvers, target sources) also know their built-ins without them
(``builtins``: the same ``module:attribute`` values as pyproject.toml), so an environment installed
before a group existed still finds them; a third-party entry point cannot take a built-in's name.
Discovery is lazy (first lookup, never at import), cached and refreshable (:meth:`Registry.refresh`).
A plugin whose import fails is skipped with a warning; two distributions claiming one name is an
error; an unknown name is an error that lists what is installed and suggests close matches. Only
installed entry points are ever imported: a configuration file can name a plugin, never a file to
import.
"""

from __future__ import annotations

import warnings
from importlib import metadata
from typing import Any

from collections.abc import Mapping

from .errors import StiffoptError, UnknownNameError, suggest
from .fileio import note_version, recording

__all__ = ["Registry", "PluginError", "ROBOTS", "ROBOT_FORMATS", "STIFFNESS", "PROCESSES", "METRICS",
           "IK_SOLVERS", "TARGET_SOURCES", "refresh_all"]


class PluginError(StiffoptError):
    """A plugin is declared twice or cannot be loaded."""


class Registry:
    """Name -> object registry backed by one entry-point group.

    Args:
        group: entry-point group, e.g. ``"stiffopt.metrics"``.
        kind: human word for messages, e.g. ``"metric"``.
        builtins: name -> ``"module:attribute"`` of stiffopt's own plugins of this group, found
            even when the installed metadata has no such entry point (pyproject.toml declares the
            same values); their use is not recorded as a plugin version (stiffopt's own version is).
    """

    def __init__(self, group: str, kind: str, builtins: Mapping[str, str] | None = None) -> None:
        self.group = group
        self.kind = kind
        self.builtins = dict(builtins or {})
        self._eps: dict[str, metadata.EntryPoint] | None = None
        self._loaded: dict[str, Any] = {}
        self._manual: dict[str, Any] = {}
        self._broken: dict[str, str] = {}

    # discovery -------------------------------------------------------------------------------
    def _discover(self) -> dict[str, metadata.EntryPoint]:
        if self._eps is None:
            found: dict[str, metadata.EntryPoint] = {}
            for ep in metadata.entry_points(group=self.group):
                if ep.name in self.builtins and ep.value != self.builtins[ep.name]:
                    self._squatter(ep)  # the same message whether stiffopt's own entry points are installed
                if ep.name in found and found[ep.name].value != ep.value:
                    raise PluginError(
                        f"{self.kind} plugin name {ep.name!r} is declared twice in entry-point "
                        f"group {self.group!r}: by {_dist_name(found[ep.name])} "
                        f"({found[ep.name].value}) and by {_dist_name(ep)} ({ep.value}); uninstall one"
                    )
                found[ep.name] = ep
            for name, value in self.builtins.items():  # known without the metadata (a squatter raised above)
                found.setdefault(name, metadata.EntryPoint(name=name, value=value, group=self.group))
            self._eps = found
        return self._eps

    def _squatter(self, ep: metadata.EntryPoint) -> None:
        raise PluginError(
            f"{self.kind} plugin name {ep.name!r} of entry-point group {self.group!r} is "
            f"taken by {_dist_name(ep)} ({ep.value}), but it is a built-in of stiffopt "
            f"({self.builtins[ep.name]}); rename the plugin")

    def refresh(self) -> None:
        """Forget discovered and loaded plugins; the next lookup scans entry points again."""
        self._eps = None
        self._loaded.clear()
        self._broken.clear()

    # registration ----------------------------------------------------------------------------
    def register(self, name: str, obj: Any, *, replace: bool = False) -> None:
        """Register ``obj`` under ``name`` in this process (for tests and notebooks).

        Raises:
            PluginError: the name exists already and ``replace`` is false.
        """
        if not replace and (name in self._manual or name in self._discover()):
            raise PluginError(f"{self.kind} {name!r} is already registered; pass replace=True")
        self._manual[name] = obj
        self._loaded.pop(name, None)

    def unregister(self, name: str) -> None:
        """Remove a name registered with :meth:`register`."""
        self._manual.pop(name, None)
        self._loaded.pop(name, None)

    # lookup ----------------------------------------------------------------------------------
    def names(self) -> list[str]:
        """Installed names, sorted (plugins that failed to load are left out)."""
        names = set(self._discover()) | set(self._manual)
        return sorted(n for n in names if n not in self._broken)

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name in (set(self._discover()) | set(self._manual))

    def get(self, name: str) -> Any:
        """The object registered as ``name``.

        Raises:
            UnknownNameError: no such name (message lists installed names and close matches).
        """
        if name in self._manual:
            return self._manual[name]
        if name in self._loaded:
            self._note(name)
            return self._loaded[name]
        eps = self._discover()
        if name not in eps:
            raise UnknownNameError(suggest(self.kind, name, self.names()))
        try:
            obj = eps[name].load()
        except Exception as exc:  # a broken third-party plugin must not take stiffopt down
            self._broken[name] = f"{type(exc).__name__}: {exc}"
            warnings.warn(
                f"{self.kind} plugin {name!r} ({eps[name].value}) failed to load: "
                f"{type(exc).__name__}: {exc}",
                stacklevel=2,
            )
            raise UnknownNameError(
                f"{self.kind} plugin {name!r} is installed but failed to load "
                f"({type(exc).__name__}: {exc}); installed and working: {', '.join(self.names())}"
            ) from exc
        self._loaded[name] = obj
        self._note(name)
        return obj

    def _note(self, name: str) -> None:
        """Report the plugin's distribution and version to an active input record (a study store
        refuses to resume with another plugin version)."""
        ep = (self._eps or {}).get(name)
        if ep is not None and self.builtins.get(name) != ep.value and recording():  # the distribution's metadata is read only for a record
            dist = getattr(ep, "dist", None)
            note_version(f"plugin {self.group} {name}",
                         f"{getattr(dist, 'name', '?')} {getattr(dist, 'version', '?')}")

    def load_all(self) -> dict[str, Any]:
        """Load every plugin; broken ones are skipped with a warning. Name -> object."""
        out = {}
        for n in sorted(set(self._discover()) | set(self._manual)):
            try:
                out[n] = self.get(n)
            except UnknownNameError:
                continue
        return out

    def __repr__(self) -> str:
        return f"Registry({self.group!r})"


def _dist_name(ep: metadata.EntryPoint) -> str:
    """The distribution declaring ``ep`` (reads its metadata: only for messages)."""
    return getattr(getattr(ep, "dist", None), "name", "?")


ROBOTS = Registry("stiffopt.robots", "robot")
STIFFNESS = Registry("stiffopt.stiffness", "stiffness model")
PROCESSES = Registry("stiffopt.processes", "process")
METRICS = Registry("stiffopt.metrics", "metric")
ROBOT_FORMATS = Registry("stiffopt.robot_formats", "robot description format", builtins={
    "urdf": "stiffopt.robots.urdf:URDF",
    "xacro": "stiffopt.robots.xacro:Xacro",
    "mjcf": "stiffopt.robots.mjcf:MJCF",
})
IK_SOLVERS = Registry("stiffopt.ik_solvers", "IK solver", builtins={
    "numeric": "stiffopt.optimise.ik:NumericIK",
})
TARGET_SOURCES = Registry("stiffopt.target_sources", "target type", builtins={
    "list": "stiffopt.study.config:ListTargets",
    "grid": "stiffopt.study.config:GridTargets",
    "mesh": "stiffopt.study.config:MeshTargets",
    "workpiece": "stiffopt.study.config:WorkpieceTargets",
    "path": "stiffopt.study.config:PathTargets",
})

REGISTRIES = (ROBOTS, ROBOT_FORMATS, STIFFNESS, PROCESSES, METRICS, IK_SOLVERS, TARGET_SOURCES)


def refresh_all() -> None:
    """Refresh every registry (after installing a plugin in a running process)."""
    for r in REGISTRIES:
        r.refresh()
