"""The one exception family of stiffopt.

Every error the package raises on purpose derives from :class:`StiffoptError`.
Where a Python built-in category fits, the subclass also derives from it, so
``except ValueError`` keeps working for callers that do not know stiffopt.

Messages are one line and name the field, the value and what is valid.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable

__all__ = [
    "StiffoptError",
    "InputError",
    "ShapeError",
    "ConfigError",
    "FileFormatError",
    "UnknownNameError",
    "JointLimitError",
    "SingularityError",
    "IncompatibleError",
    "StoreError",
    "OutputError",
    "LimitError",
    "UnreachableError",
    "WorkerTimeoutError",
    "suggest",
    "as_real_array",
    "printable",
    "check_name",
]


class StiffoptError(Exception):
    """Root of every error raised by stiffopt.

    The message is kept on one line: line breaks (which can arrive inside user-given names or
    values) are shown escaped as ``\\n``.
    """

    #: a message never gets longer than this (a huge user-given value is cut, not echoed whole)
    MAX_MESSAGE = 1000

    def __init__(self, *args: object) -> None:
        if args and isinstance(args[0], str):
            msg = printable(args[0])
            if len(msg) > self.MAX_MESSAGE:
                msg = (msg[:self.MAX_MESSAGE - 200] + f" [... {len(msg) - self.MAX_MESSAGE + 100} "
                       f"characters cut ...] " + msg[-100:])
            args = (msg,) + args[1:]
        super().__init__(*args)


class InputError(StiffoptError, ValueError):
    """A value given to stiffopt is invalid (NaN, negative, out of range, ...)."""


class ShapeError(InputError):
    """An array has the wrong shape."""


class ConfigError(InputError):
    """A configuration file or mapping is invalid; the message names the field path."""


class FileFormatError(InputError):
    """A file is missing, empty, binary, truncated or malformed."""


class UnknownNameError(StiffoptError, LookupError):
    """A name (robot, link, joint, metric, plugin) is not known; the message lists close matches."""

    def __str__(self) -> str:  # LookupError would otherwise repr() the message
        return str(self.args[0]) if self.args else ""


class JointLimitError(InputError):
    """A joint configuration lies outside the joint limits."""


class SingularityError(StiffoptError, ArithmeticError):
    """A quantity does not exist at a singular configuration (e.g. stiffness at a singularity)."""


class IncompatibleError(StiffoptError, TypeError):
    """Plugins (robot, stiffness model, process, metric) that cannot be combined."""


class StoreError(StiffoptError, RuntimeError):
    """A results store is corrupt, foreign, locked by another process or from another config."""


class OutputError(StiffoptError, OSError):
    """An output file or folder cannot be written: a full disk, no permission, a name too long,
    a symbolic link where stiffopt writes, a folder where a file goes (or the other way round)."""

    def __str__(self) -> str:  # OSError would otherwise format errno/strerror
        return str(self.args[0]) if self.args else ""


class LimitError(InputError):
    """A size (target count, IK starts, stroke steps, bootstrap samples, workers, file size) is
    beyond its documented limit; the message names the limit and how to raise it."""


class UnreachableError(StiffoptError, RuntimeError):
    """A target cannot be reached (only raised where a result object cannot say so)."""


class WorkerTimeoutError(StiffoptError, TimeoutError):
    """Study workers that do not answer: no target finished within the progress deadline
    (``--worker-timeout``); the message names the workers. Finished targets stay in the store."""


# control (NUL, ESC, ...), format (bidirectional overrides U+202A-U+202E, isolates U+2066-U+2069,
# zero-width characters, BOM), line/paragraph separators and lone surrogates: characters that
# change how a terminal or a page shows the text around them, or hide in it
_HIDDEN = {"Cc", "Cf", "Zl", "Zp", "Cs"}


def _hidden(c: str) -> bool:
    import unicodedata

    return c not in " " and not c.isprintable() and unicodedata.category(c) in _HIDDEN


def printable(text: str) -> str:
    """``text`` with every control, bidirectional-format or separator character shown escaped
    (``\\n``, ``\\x00``, ``\\u202e``): what stiffopt prints can neither reorder nor hide the
    text around it."""
    if text.isprintable():
        return text
    out = []
    for c in text:
        if c == "\n":
            out.append("\\n")
        elif c == "\r":
            out.append("\\r")
        elif c == "\t":
            out.append("\\t")
        elif _hidden(c):
            o = ord(c)
            out.append(f"\\x{o:02x}" if o < 0x100 else f"\\u{o:04x}" if o < 0x10000 else f"\\U{o:08x}")
        else:
            out.append(c)
    return "".join(out)


def check_name(value: str, what: str = "name") -> str:
    """``value`` if it holds no control, bidirectional-format or separator character (a name
    shown in reports, tables and messages), else an :class:`InputError` naming the first one.

    Raises:
        InputError: one line with the character's code point and position.
    """
    if value.isprintable():
        return value
    for i, c in enumerate(value):
        if _hidden(c):
            import unicodedata

            cname = unicodedata.name(c, "control character")
            raise InputError(f"{what + ' ' if what else ''}'{printable(value[:80])}' contains "
                             f"U+{ord(c):04X} ({cname}) at "
                             f"position {i}; names may hold printable characters only (no control "
                             f"or bidirectional-format characters)")
    return value


def suggest(kind: str, name: str, choices: Iterable[str]) -> str:
    """One-line message for an unknown ``name`` of ``kind`` with close matches.

    >>> suggest("link", "iiwa_lnk_7", ["iiwa_link_7", "iiwa_link_6"])
    "unknown link 'iiwa_lnk_7'; did you mean 'iiwa_link_7'? (valid: iiwa_link_7, iiwa_link_6)"
    """
    choices = list(choices)
    name = str(name)
    close = difflib.get_close_matches(name, choices, n=3, cutoff=0.5) if len(name) <= 200 else []
    shown_name = repr(name) if len(name) <= 80 else repr(name[:60]) + f"... ({len(name)} characters)"
    msg = f"unknown {kind} {shown_name}"
    if close:
        msg += "; did you mean " + " or ".join(repr(c) for c in close) + "?"
    if choices:
        shown = ", ".join(choices[:30]) + (", ..." if len(choices) > 30 else "")
        msg += f" (valid: {shown})"
    else:
        msg += " (none installed)"
    return msg


def as_real_array(value: object, name: str = "value"):
    """``value`` as a float ``numpy`` array, or a one-line error: strings or other non-numbers
    (:class:`InputError`), ragged nested lists (:class:`ShapeError`), complex numbers
    (:class:`InputError`: their imaginary part would be dropped silently), integers beyond float.
    """
    import numpy as np

    if type(value) is np.ndarray and value.dtype == np.float64:
        return value

    def shown(v: object) -> str:
        t = repr(v)
        return t if len(t) <= 60 else t[:57] + "..."

    if isinstance(value, (dict, set, str, bytes)):
        raise InputError(f"{name} must be numbers (an array), got a {type(value).__name__} {shown(value)}")
    try:
        a = np.asarray(value)
    except ValueError:
        raise ShapeError(f"{name} is ragged (nested lists of different lengths): {shown(value)}") from None
    if a.dtype.kind == "c":
        raise InputError(f"{name} is complex ({shown(value)}); stiffopt takes real numbers only")
    if a.dtype.kind in "biuf":
        return a.astype(float, copy=False)
    try:
        out = a.astype(float)
    except (TypeError, ValueError, OverflowError):
        flat = a.ravel().tolist()
        bad = next((v for v in flat if not isinstance(v, (int, float)) or isinstance(v, bool)
                    or (isinstance(v, int) and abs(v) > 2**1023)), flat[0] if flat else value)
        raise InputError(f"{name} must be numbers, got {shown(bad)}") from None
    return out
