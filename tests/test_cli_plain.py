"""The plain printer of command output (stiffopt.cli._plain) prints exactly what rich prints on
a console that is not a terminal, or leaves it to rich."""

from __future__ import annotations

import io
import random
import string

import pytest
from rich.console import Console

from stiffopt.cli._plain import Column, Document, Table, print_rich, render_plain


def _rich(doc: Document, width: int) -> str:
    buf = io.StringIO()
    print_rich(Console(file=buf, width=width, force_terminal=False, force_jupyter=False), doc)
    return buf.getvalue()


def _word(rng: random.Random, brackets: bool) -> str:
    chars = string.ascii_letters + string.digits + ".,;:=+-*/()<>{}'\"!?%&_" + ("[]" if brackets else "")
    return "".join(rng.choice(chars) for _ in range(rng.choice([1, 1, 2, 3, 5, 8, 13])))


def _phrase(rng: random.Random, n: int, brackets: bool = False) -> str:
    seps = [" ", " ", " ", "  ", ", "]
    return "".join(_word(rng, brackets) + rng.choice(seps) for _ in range(n)).rstrip(" ")


def _doc(rng: random.Random) -> Document:
    doc = Document()
    for _ in range(rng.randint(1, 4)):
        kind = rng.random()
        if kind < 0.3:
            doc.text(_phrase(rng, rng.randint(1, 40)))
        elif kind < 0.45:
            doc.literal(_phrase(rng, rng.randint(1, 30), brackets=True), style="bold")
        elif kind < 0.5:
            t = _phrase(rng, 5)
            doc.text("[bold]head[/bold]: " + t, plain="head: " + t)
        else:
            ncol = rng.randint(1, 9)
            cols = []
            for _ in range(ncol):
                h = _phrase(rng, rng.randint(1, 2), brackets=True)
                if rng.random() < 0.4:
                    h += "\n[" + _word(rng, False) + "]"
                cols.append(Column(h, rng.choice(["left", "right"])))
            title = _phrase(rng, rng.randint(1, 12), brackets=True) if rng.random() < 0.8 else None
            t = Table(title, cols)
            for _ in range(rng.randint(1, 6)):
                t.add_row(*(_phrase(rng, rng.randint(0, 2)) if rng.random() < 0.9 else "" for _ in range(ncol)),
                          style=rng.choice([None, "bold green", "red"]))
            doc.append(t)
    return doc


@pytest.mark.parametrize("seed", range(40))
def test_plain_equals_rich(seed):
    rng = random.Random(seed)
    plain_used = 0
    for _ in range(25):
        doc = _doc(rng)
        width = rng.choice([20, 33, 50, 64, 79, 80])
        plain = render_plain(doc, width)
        if plain is not None:
            plain_used += 1
            assert plain == _rich(doc, width)
    assert plain_used > 0


def test_optimise_tables_plain_equal_rich(capsys):
    """`stiffopt optimise` on a hole: the plain output equals what rich prints."""
    from pathlib import Path

    import stiffopt.cli._plain as P
    from stiffopt.cli import main

    hole = str(Path(__file__).resolve().parents[1] / "examples" / "drill_hole.yaml")
    docs = []
    real = P.emit
    P.emit = docs.append
    try:  # the command imports emit when it prints
        assert main(["optimise", hole, "--starts", "16"]) == 0
    finally:
        P.emit = real
    (doc,) = docs
    plain = render_plain(doc, 80)
    assert plain is not None and "joint configurations [deg]" in plain
    assert plain == _rich(doc, 80)


def test_fallbacks():
    d = Document()
    d.text("a [bold]b[/bold]")  # markup without a plain form
    assert render_plain(d, 80) is None
    d = Document()
    d.text("caf\u00e9")  # not ASCII
    assert render_plain(d, 80) is None
    d = Document()
    d.text("see :smile: here")  # an emoji code
    assert render_plain(d, 80) is None
    d = Document()
    d.text("x" * 81)  # a word longer than the line: rich folds it
    assert render_plain(d, 80) is None
    d = Document()
    d.append(Table("t", [Column("c" * 40), Column("d" * 40)]))
    d[-1].add_row("1", "2")  # wider than the console
    assert render_plain(d, 80) is None
