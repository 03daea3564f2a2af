"""Stiffness models behind one interface (:class:`StiffnessModel`): the simplified VJM (default) and
the VJM with link, tool and base compliance (:class:`ExtendedVJM`, thesis 7.8). See docs/stiffness.md.

The extended model and its element schemas are imported on first use (PEP 562 ``__getattr__``):
they define pydantic schemas, whose creation scans the ``pydantic`` plug-in entry points, and
``import stiffopt`` must not scan entry points.
"""

from importlib import import_module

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
    from ..errors import ConfigError
    from ..plugins import STIFFNESS

    cls = STIFFNESS.get(name)
    try:
        return cls(**params)
    except TypeError as exc:
        raise ConfigError(f"stiffness model {name!r}: {exc}".splitlines()[0]) from None
