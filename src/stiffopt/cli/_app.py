"""The typer application object. The command modules register their commands on it when they are
imported; :mod:`stiffopt.cli` imports only the module of the command being run (every module for
``from stiffopt.cli import app``). ``stiffopt --help`` imports none: the root group lists
:data:`stiffopt.cli.COMMANDS` with their one-line :data:`stiffopt.cli.SUMMARIES`."""

from __future__ import annotations

import importlib
from typing import Annotated

import typer
import typer.core
import typer.main

from .. import __version__
from . import COMMANDS, SUMMARIES

_CLI = __name__.rsplit(".", 1)[0]  # stiffopt.cli


class CommandGroup(typer.core.TyperGroup):
    """The root command group: every command of :data:`~stiffopt.cli.COMMANDS` in that order, each
    listed by ``--help`` with its summary, then any other command registered on :data:`app`. A
    command whose module is not imported stands in as :class:`_Unloaded` (its summary only) until
    it is run."""

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        loaded = self.commands
        self.commands = {name: loaded.get(name) or _Unloaded(name) for name in COMMANDS}
        for name, cmd in self.commands.items():
            cmd.short_help = SUMMARIES[name]
        self.commands.update((k, v) for k, v in loaded.items() if k not in COMMANDS)  # registered elsewhere


class _Unloaded(typer.core.TyperCommand):
    """A command whose module is not imported: its summary for ``--help``; run, it imports its
    module and hands over to the real command (:func:`stiffopt.cli.main` imports the module first,
    so this is only reached by calling the app directly)."""

    def __init__(self, name: str) -> None:
        super().__init__(name, help=SUMMARIES[name], short_help=SUMMARIES[name])

    def make_context(self, info_name, args, parent=None, **extra):
        importlib.import_module(f"{_CLI}.{COMMANDS[self.name]}")
        real = typer.main.get_command(app).commands[self.name]
        return real.make_context(info_name, args, parent=parent, **extra)


app = typer.Typer(
    name="stiffopt",
    cls=CommandGroup,
    help="Stiffness-optimal joint configurations, tools and cell layouts for serial robots.",
    epilog="stiffopt COMMAND --help shows a command's options and what it prints.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"stiffopt {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(version: Annotated[bool, typer.Option(
        "--version", help="Print the stiffopt version and exit.", is_eager=True,
        callback=_print_version)] = False) -> None:
    # a callback keeps `app` a command group when only one command module is loaded
    pass
