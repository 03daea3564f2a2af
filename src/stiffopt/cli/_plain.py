"""Command output as a small document (text lines and tables), printed by rich or, when that
gives the same characters, without importing rich.

Importing and first use of rich cost about 50 ms, a tenth of ``stiffopt optimise`` on one hole.
When the output is not a terminal (a pipe, a file, a CI log) rich prints no colours, and for
plain ASCII text and tables that fit the width its output is simple to reproduce: the document is
then printed here, character for character what rich prints (tests compare both). On a terminal,
or for anything else (markup-like or emoji-like text, non-ASCII, a table wider than the console,
words longer than a line), rich prints it as before.
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass, field

#: the console width of the command tables (at most this many columns)
MAX_WIDTH = 80


@dataclass
class Text:
    """One ``console.print`` of a string: ``rich`` is what rich is given (markup applies unless
    ``escape``; a function returning it when building it needs rich), ``plain`` what it prints
    without styles (None: the same as ``rich``)."""

    rich: str | Callable[[], str]
    plain: str | None = None
    style: str | None = None
    escape: bool = False


@dataclass
class Column:
    header: str
    justify: str = "left"
    escape: bool = True  # the header is given to rich escaped (literal brackets)


@dataclass
class Table:
    title: str | None
    columns: list[Column]
    rows: list[tuple[list[str], str | None]] = field(default_factory=list)

    def add_row(self, *cells: str, style: str | None = None) -> None:
        self.rows.append((list(cells), style))


class Document(list):
    """Items (:class:`Text`, :class:`Table`) printed in order by :func:`emit`."""

    def text(self, rich: str, plain: str | None = None, style: str | None = None) -> None:
        self.append(Text(rich, plain, style))

    def literal(self, text: str, style: str | None = None) -> None:
        """Text printed as is (given to rich escaped: no markup)."""
        self.append(Text(text, text, style, escape=True))


# ---------------------------------------------------------------------- printing
def emit(doc: Document) -> None:
    """Print ``doc`` on stdout (plain when that is exactly what rich prints, else rich)."""
    width = _plain_width()
    out = render_plain(doc, width) if width is not None else None
    if out is None:
        _emit_rich(doc)
    else:
        sys.stdout.write(out)
        sys.stdout.flush()


def _emit_rich(doc: Document) -> None:
    from rich.console import Console

    print_rich(Console(width=min(Console().width, MAX_WIDTH)), doc)


def print_rich(con, doc: Document) -> None:
    """Print ``doc`` on the rich console ``con``."""
    from rich.markup import escape
    from rich.table import Table as RichTable

    for item in doc:
        if isinstance(item, Text):
            text = item.rich() if callable(item.rich) else item.rich
            con.print(escape(text) if item.escape else text, style=item.style)
            continue
        t = RichTable(title=None if item.title is None else escape(item.title), title_justify="left")
        for c in item.columns:
            t.add_column(escape(c.header) if c.escape else c.header, justify=c.justify)
        for cells, style in item.rows:
            t.add_row(*cells, style=style)
        con.print(t)


_EMOJI = re.compile(r":\S+:")
_PLAIN_CHARS = re.compile(r"[ -~\n]*")  # printable ASCII and newlines


def _plain_width() -> int | None:
    """The width rich would use for ``Console(width=min(Console().width, 80))`` writing to
    stdout, or None when rich would print styles or behave otherwise (a terminal, a notebook,
    FORCE_COLOR / TTY_COMPATIBLE set, Windows)."""
    env = os.environ
    if os.name != "posix" or "IPython" in sys.modules or "idlelib" in sys.modules:
        return None
    if env.get("FORCE_COLOR") is not None or env.get("TTY_COMPATIBLE", "") != "":
        return None
    try:
        if sys.stdout.isatty():
            return None
    except (AttributeError, ValueError):
        return None
    cols = env.get("COLUMNS")
    if cols is not None and cols.isdigit():
        width = int(cols)
    else:
        width = None
        for fd in (0, 1, 2):  # rich's order: the first standard stream that is a terminal
            try:
                width, _ = os.get_terminal_size(fd)
            except (AttributeError, ValueError, OSError):
                continue
            break
        width = width or 80
    width = min(width, MAX_WIDTH)
    return width if width >= 20 else None


def _ok(s: str, markup: bool) -> bool:
    """``s`` prints as its own characters in rich: printable ASCII, no emoji code, and (when
    rich parses it as markup) no bracket."""
    return (_PLAIN_CHARS.fullmatch(s) is not None and _EMOJI.search(s) is None
            and not (markup and "[" in s))


def render_plain(doc: Document, width: int) -> str | None:
    """What rich prints for ``doc`` on a non-terminal console of ``width`` columns, or None when
    that is not plain text this function reproduces."""
    out: list[str] = []
    for item in doc:
        if isinstance(item, Text):
            plain = item.rich if item.plain is None else item.plain
            if callable(plain):
                return None
            if not _ok(plain, markup=item.plain is None and not item.escape):
                return None
            lines = []
            for line in plain.split("\n"):
                wrapped = _wrap(line, width)
                if wrapped is None:
                    return None
                lines += wrapped
            out += [ln + "\n" for ln in lines]
            continue
        lines = _table(item, width) if item.rows else None
        if lines is None:
            return None
        out += [ln + "\n" for ln in lines]
    return "".join(out)


_WORD = re.compile(r"\s*\S+\s*")


def _wrap(line: str, width: int) -> list[str] | None:
    """rich's word wrap (``rich._wrap.divide_line`` then ``Text.rstrip_end``) of one ASCII line;
    None when a word is longer than the line (rich folds it)."""
    breaks: list[int] = []
    offset = 0
    for m in _WORD.finditer(line):
        start, word = m.start(), m.group(0)
        length = len(word.rstrip())
        if width - offset >= length:
            offset += len(word)
        elif length > width:
            return None
        elif offset and start:
            breaks.append(start)
            offset = len(word)
    pieces = [line[a:b] for a, b in zip([0] + breaks, breaks + [len(line)])]
    out = []
    for p in pieces:
        if len(p) > width:
            trail = len(p) - len(p.rstrip())
            p = p[:len(p) - min(trail, len(p) - width)]
            if len(p) > width:
                return None
        out.append(p)
    return out


def _table(t: Table, width: int) -> list[str] | None:
    """rich's ``Table`` (box HEAVY_HEAD, padding 1, header bottom-aligned) for cells that fit."""
    ncol = len(t.columns)
    if ncol == 0:
        return None
    heads = [c.header.split("\n") for c in t.columns]
    for c in t.columns:
        if not _ok(c.header, markup=not c.escape):
            return None
    body = []
    for cells, _style in t.rows:
        if len(cells) != ncol:
            return None
        for s in cells:
            if not _ok(s, markup=True):
                return None
        body.append([s.split("\n") for s in cells])
    widths = [max([len(x) for x in heads[j]] + [len(x) for row in body for x in row[j]]) + 2
              for j in range(ncol)]
    total = sum(widths) + ncol + 1
    if total > width:
        return None  # rich shrinks and wraps the columns

    def cell_line(j: int, text: str) -> str:
        w = widths[j] - 2
        just = t.columns[j].justify
        if just == "right":
            return " " + text.rjust(w) + " "
        if just == "left":
            return " " + text.ljust(w) + " "
        raise ValueError(just)

    for c in t.columns:
        if c.justify not in ("left", "right"):
            return None
    lines: list[str] = []
    if t.title is not None:
        if not _ok(t.title, markup=False):
            return None
        for part in t.title.split("\n"):
            wrapped = _wrap(part, total)
            if wrapped is None:
                return None
            lines += [x.ljust(total) for x in wrapped]
    lines.append("┏" + "┳".join("━" * w for w in widths) + "┓")
    h = max(len(x) for x in heads)
    for i in range(h):  # header cells bottom-aligned
        cells = [cell_line(j, heads[j][i - (h - len(heads[j]))] if i >= h - len(heads[j]) else "")
                 for j in range(ncol)]
        lines.append("┃" + "┃".join(cells) + "┃")
    lines.append("┡" + "╇".join("━" * w for w in widths) + "┩")
    for row in body:
        rh = max(len(x) for x in row)
        for i in range(rh):  # body cells top-aligned
            cells = [cell_line(j, row[j][i] if i < len(row[j]) else "") for j in range(ncol)]
            lines.append("│" + "│".join(cells) + "│")
    lines.append("└" + "┴".join("─" * w for w in widths) + "┘")
    return lines
