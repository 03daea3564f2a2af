"""Runtime plugin registries (thesis appendix G), loaded from Python entry points.

One small :class:`Registry` type serves every plugin kind:

=================  ======================  ==========================================
registry           entry-point group       entry point names
=================  ======================  ==========================================
``ROBOTS``         ``stiffopt.robots``     a factory ``f(tool=None, joint_compliance=None) -> Robot``
``STIFFNESS``      ``stiffopt.stiffness``  a :class:`stiffopt.stiffness.StiffnessModel` subclass
``PROCESSES``      ``stiffopt.processes``  a process-requirement class or factory
``METRICS``        ``stiffopt.metrics``    a metric class
=================  ======================  ==========================================

Built-ins register the same way, through stiffopt's own entry points. Discovery is lazy (first
lookup, never at import), cached and refreshable (:meth:`Registry.refresh`). A plugin whose import
fails is skipped with a warning; two distributions claiming one name is an error; an unknown name
is an error that lists what is installed and suggests close matches. Only installed entry points are
ever imported: a configuration file can name a plugin, never a file to import.
"""

from __future__ import annotations

import warnings
from importlib import metadata
from typing import Any

from .errors import StiffoptError, UnknownNameError, suggest

__all__ = ["Registry", "PluginError", "ROBOTS", "STIFFNESS", "PROCESSES", "METRICS", "refresh_all"]


class PluginError(StiffoptError):
    """A plugin is declared twice or cannot be loaded."""


class Registry:
    """Name -> object registry backed by one entry-point group.

    Args:
        group: entry-point group, e.g. ``"stiffopt.metrics"``.
        kind: human word for messages, e.g. ``"metric"``.
    """

    def __init__(self, group: str, kind: str) -> None:
        self.group = group
        self.kind = kind
        self._eps: dict[str, metadata.EntryPoint] | None = None
        self._loaded: dict[str, Any] = {}
        self._manual: dict[str, Any] = {}
        self._broken: dict[str, str] = {}

    # discovery -------------------------------------------------------------------------------
    def _discover(self) -> dict[str, metadata.EntryPoint]:
        if self._eps is None:
            found: dict[str, metadata.EntryPoint] = {}
            for ep in metadata.entry_points(group=self.group):
                if ep.name in found and found[ep.name].value != ep.value:
                    raise PluginError(
                        f"{self.kind} plugin name {ep.name!r} is declared twice in entry-point "
                        f"group {self.group!r}: by {_dist_name(found[ep.name])} "
                        f"({found[ep.name].value}) and by {_dist_name(ep)} ({ep.value}); uninstall one"
                    )
                found[ep.name] = ep
            self._eps = found
        return self._eps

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
        from .fileio import note_version, recording

        ep = (self._eps or {}).get(name)
        if ep is not None and recording():  # the distribution's metadata is read only for a record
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


def refresh_all() -> None:
    """Refresh every registry (after installing a plugin in a running process)."""
    for r in (ROBOTS, STIFFNESS, PROCESSES, METRICS):
        r.refresh()
