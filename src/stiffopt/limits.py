"""Resource limits: sizes that are refused *before* anything is allocated.

A study of 10^12 targets, a search with 10^9 IK starts, a feed stroke of 10^9 waypoints or a
bootstrap of 2 million samples would hang or run out of memory long after it started. Each size
has a documented default limit (:data:`DEFAULTS`, see ``docs/study.md``, "Trust"), checked where
the size is known (config validation, :class:`~stiffopt.optimise.SearchOptions`, the runner,
:func:`~stiffopt.identify.validation.spearman`) and refused with a one-line
:class:`~stiffopt.errors.LimitError` that says how to raise it:

- in a study or task file: ``limits: {targets: 2000000}``;
- on the command line: ``stiffopt --limit targets=2000000 study ...`` (any command);
- in Python: ``with stiffopt.limits.raised(targets=2_000_000): ...``.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping

from .errors import InputError, LimitError, suggest

__all__ = ["DEFAULTS", "get", "check", "raised", "parse_limit"]

#: name -> (default limit, what it counts)
DEFAULTS: dict[str, tuple[int, str]] = {
    "targets": (100_000, "targets of a study"),
    "starts": (100_000, "IK starts of a search (search.starts)"),
    "stroke_steps": (100_000, "waypoints of a feed stroke ((approach + depth + exit) / step)"),
    "bootstrap": (20_000_000, "bootstrap resamples x samples of a correlation (memory ~ 40 bytes each)"),
    "workers": (512, "worker processes of a study"),
    # Pinocchio's Data holds nv x nv x nv derivative tensors: ~0.5 GB at 200 joints, ~64 GB at 1,000
    "joints": (200, "joints (and links) of a robot description, checked before it is parsed "
                    "(Pinocchio needs ~64 bytes x joints^3 of memory: 0.5 GB at 200)"),
    "description_mib": (64, "MiB of a robot description file (URDF, xacro, MJCF, an included file)"),
    "xacro_seconds": (30, "seconds to expand a xacro file"),
    "xacro_mib": (1_024, "MiB of memory to expand a xacro file"),
}

_current: dict[str, int] = {k: v for k, (v, _) in DEFAULTS.items()}


def get(name: str) -> int:
    """The limit ``name`` in force."""
    return _current[name]


def check(name: str, value: float, what: str) -> None:
    """Refuse ``value`` above the limit ``name``.

    Raises:
        LimitError: one line naming ``what``, the value, the limit and how to raise it.
    """
    lim = _current[name]
    if value > lim:
        shown = f"{int(value)}" if value < 1e15 else f"{value:.4g}"
        raise LimitError(f"{what} = {shown} is more than the limit of {lim} {DEFAULTS[name][1]}; "
                         f"raise it with 'limits: {{{name}: N}}' in the config or --limit {name}=N")


@contextlib.contextmanager
def raised(**limits: int) -> Iterator[None]:
    """Use other limits inside the block (e.g. ``raised(targets=2_000_000)``).

    Raises:
        InputError: an unknown limit name or a value that is not a positive integer.
    """
    new = _validated(limits)
    old = dict(_current)
    _current.update(new)
    try:
        yield
    finally:
        _current.clear()
        _current.update(old)


def _validated(limits: Mapping[str, object]) -> dict[str, int]:
    out = {}
    for k, v in limits.items():
        if k not in DEFAULTS:
            raise InputError(suggest("limit", k, list(DEFAULTS)))
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 1 or v != v or v > 10**15:
            raise InputError(f"limit {k} = {v!r}; must be an integer >= 1")
        out[k] = int(v)
    return out


def parse_limit(text: str) -> dict[str, int]:
    """``"targets=2000000"`` (also ``2e6``) -> ``{"targets": 2000000}``.

    Raises:
        InputError: not NAME=N, an unknown name, or not a positive integer.
    """
    name, eq, val = text.partition("=")
    if not eq:
        raise InputError(f"--limit {text!r}: give NAME=N, e.g. --limit targets=2000000 (names: "
                         f"{', '.join(DEFAULTS)})")
    try:
        v = float(val)
    except ValueError:
        raise InputError(f"--limit {name}: {val!r} is not a number") from None
    if v != v or v in (float("inf"),) or v != int(v):
        raise InputError(f"--limit {name}: {val!r} is not a whole number")
    return _validated({name.strip(): int(v)})
