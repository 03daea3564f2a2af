"""The typer application object. The command modules register their commands on it when they are
imported; :mod:`stiffopt.cli` imports only the module of the command being run (and every module
for ``--help``, an unknown command, or ``from stiffopt.cli import app``)."""

from __future__ import annotations

from typing import Annotated

import typer

app = typer.Typer(
    name="stiffopt",
    help="Stiffness-optimal joint configurations, tools and cell layouts for serial robots.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _print_version(value: bool) -> None:
    if value:
        from .. import __version__

        typer.echo(f"stiffopt {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(version: Annotated[bool, typer.Option(
        "--version", help="Print the stiffopt version and exit.", is_eager=True,
        callback=_print_version)] = False) -> None:
    # a callback keeps `app` a command group when only one command module is loaded
    pass
