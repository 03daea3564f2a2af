"""Stiffness models behind one interface (:class:`StiffnessModel`): the simplified VJM (default) and
the VJM with link, tool and base compliance (:class:`ExtendedVJM`, thesis 7.8). See docs/stiffness.md.

The extended model and its element schemas are imported on first use (PEP 562 ``__getattr__``):
they define pydantic schemas, whose creation scans the ``pydantic`` plug-in entry points, and
``import stiffopt`` must not scan entry points.
"""

from importlib import import_module

from ..errors import ConfigError
from .base import ElementDeflections, StiffnessModel
from .deflected import deflected_frames
from .vjm import VJM, vjm_compliance

__all__ = ["StiffnessModel", "ElementDeflections", "VJM", "vjm_compliance", "ExtendedVJM",
           "ComplianceSpec", "LinkSpec", "BeamSpec", "beam_compliance", "deflected_frames",
           "get_model"]

_LAZY = {"ExtendedVJM": ".extended", "ComplianceSpec": ".elements", "LinkSpec": ".elements",
         "BeamSpec": ".elements", "beam_compliance": ".elements"}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def get_model(name: str, **params) -> StiffnessModel:
    """The stiffness model registered as ``name`` (entry points ``stiffopt.stiffness``), built
    with ``params`` (the YAML ``robot: {stiffness: {model: name, ...parameters}}``)."""
    from ..plugins import STIFFNESS

    cls = STIFFNESS.get(name)
    bad = [k for k in params if _accepts(cls, k) is False]
    if bad:
        valid = _parameter_names(cls)
        other = [m for m in STIFFNESS.names() if m != name
                 and all(k in _parameter_names(STIFFNESS.get(m)) for k in params)]
        raise ConfigError(
            f"stiffness model {name!r}: unknown parameter(s) {', '.join(f'{k} = {_short(params[k])}' for k in bad)}; "
            f"valid parameters: {', '.join(valid) or 'none'}"
            + (f" (model {other[0]!r} takes {', '.join(params)})" if other else ""))
    try:
        return cls(**params)
    except TypeError as exc:
        raise ConfigError(f"stiffness model {name!r}: {exc}".splitlines()[0]) from None


def _parameter_names(cls) -> list[str]:
    import inspect

    try:
        ps = inspect.signature(cls).parameters.values()
    except (TypeError, ValueError):
        return []
    return [p.name for p in ps if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]


def _accepts(cls, key: str) -> bool | None:
    """Whether ``cls(**{key: ...})`` accepts the keyword (None when its signature is unknown)."""
    import inspect

    try:
        ps = inspect.signature(cls).parameters
    except (TypeError, ValueError):
        return None
    if any(p.kind is p.VAR_KEYWORD for p in ps.values()):
        return True
    return key in ps and ps[key].kind in (ps[key].POSITIONAL_OR_KEYWORD, ps[key].KEYWORD_ONLY)


def _short(v, n: int = 80) -> str:
    t = repr(v)
    return t if len(t) <= n else t[: n - 3] + "..."
