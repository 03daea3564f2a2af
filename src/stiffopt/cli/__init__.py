"""The ``stiffopt`` command line (typer). Each command family lives in its own module.

Errors of the stiffopt family print one line ``error: ...`` on stderr and exit with code 2; there
is never a traceback for bad input.

Start-up: :func:`main` imports only the module of the command being run (:data:`COMMANDS`), so
``stiffopt optimise`` never imports the study, identification, viewer or plotting code; the
command modules import what their commands need at module level. ``--help``, no command and an
unknown command import no command module (the root group lists :data:`SUMMARIES`);
``from stiffopt.cli import app`` loads every command module.
"""

from __future__ import annotations

import importlib
import sys
import warnings

from .. import __version__, limits
from ..errors import InputError, StiffoptError

#: the command modules (every command of a module needs the same layers of stiffopt)
MODULES = ("core_cmds", "compensate_cmds", "metrics_cmds", "optimise_cmds", "study_cmds", "identify_cmds",
           "tracker_cmds", "view_cmds", "path_cmds", "kernel_cmds", "plot_cmds")

#: command name -> the module that registers it, in the order ``stiffopt --help`` lists them
#: (tests check this against every module)
COMMANDS = {
    "robots": "core_cmds", "compliance": "core_cmds", "small-angle": "core_cmds",
    "compensate": "compensate_cmds",
    "metrics": "metrics_cmds", "evaluate": "metrics_cmds",
    "optimise": "optimise_cmds",
    "study": "study_cmds", "study-export": "study_cmds", "study-check": "study_cmds",
    "recommend": "study_cmds",
    "identify": "identify_cmds", "validate": "identify_cmds", "tracking-error": "identify_cmds",
    "synthetic-log": "identify_cmds",
    "identify-cartesian": "tracker_cmds", "design-measurements": "tracker_cmds",
    "synthetic-measurements": "tracker_cmds",
    "view": "view_cmds",
    "path": "path_cmds",
    "warmup": "kernel_cmds",
    "plot": "plot_cmds",
}

#: command name -> the line ``stiffopt --help`` prints for it, without importing the command's module
#: (``stiffopt COMMAND --help`` prints the command's docstring); at most 52 characters, so that the
#: list has one line per command on an 80-column terminal
SUMMARIES = {
    "robots": "List the installed robot models.",
    "compliance": "C_x = J C_q J^T at the TCP; the deflection C_x F.",
    "small-angle": "Table 5.2: joint deflection and small-angle error.",
    "compensate": "Joint command that cancels the TCP deflection.",
    "metrics": "List the installed metrics.",
    "evaluate": "Metric values and verdicts at given configurations.",
    "optimise": "The stiffness-optimal configurations of a task.",
    "study": "Run (or resume) a workcell study into --out.",
    "study-export": "Rewrite a study's results.csv and report/.",
    "study-check": "Check (and --repair) a study's results store.",
    "recommend": "Re-rank a study's placements from its store.",
    "identify": "Joint compliances from a hand-loading log (5.4).",
    "validate": "Rank correlation of metrics with performance (6.1).",
    "tracking-error": "Tracking error per hole of a drilling log (6.6.1).",
    "synthetic-log": "Write a synthetic loading log to try identify on.",
    "identify-cartesian": "Joint compliances from laser-tracker measurements.",
    "design-measurements": "Plan D-optimal tracker measurements.",
    "synthetic-measurements": "Write synthetic tracker measurements.",
    "view": "Open the deflection, results or path viewer.",
    "path": "Optimise a toolpath as one continuous motion.",
    "warmup": "Compile the numba kernels into the kernel cache.",
    "plot": "Write figures (PNG or SVG, chosen by --out).",
}


def load_commands(command: str | None = None):
    """Import the module registering ``command`` (every command module when ``command`` is None;
    none for a name not in :data:`COMMANDS`) and return the typer app."""
    from ._app import app  # typer: not imported for --version

    mods = MODULES if command is None else (COMMANDS[command],) if command in COMMANDS else ()
    for mod in mods:
        importlib.import_module(f"{__name__}.{mod}")
    return app


def __getattr__(name: str):
    # `from stiffopt.cli import app`: the app with every command registered
    if name == "app":
        return load_commands()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the CLI, mapping stiffopt errors to exit code 2 without a traceback."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args == ["--version"]:  # answered before typer and the command modules are imported
        sys.stdout.write(f"stiffopt {__version__}\n")
        return 0
    import typer

    try:
        _check_paths(args)
        args, raised = _limit_options(args)
        args, env_names = _xacro_env_options(args)
        from ..description import xacro_env_allowed  # not imported for --version

        # numerical RuntimeWarnings (overflow, invalid value) never print next to the one error
        # line; other warnings print as one line "warning: ..."
        with warnings.catch_warnings(), limits.raised(**raised), xacro_env_allowed(env_names):
            warnings.simplefilter("ignore", RuntimeWarning)
            warnings.showwarning = _show_warning
            # in non-standalone mode click *returns* the code of a `typer.Exit(code)` (and the
            # command's own return value otherwise), so an int result is the exit code
            app = load_commands(args[0] if args else "")
            rv = app(args=args, standalone_mode=False)
    except StiffoptError as exc:
        typer.echo(f"error: {_clip(str(exc))}", err=True)
        return 2
    except RecursionError:
        typer.echo("error: the input is nested too deeply (a YAML or JSON value within a value ... "
                   "more than the limit)", err=True)
        return 2
    except (typer.Exit, SystemExit) as exc:
        code = getattr(exc, "exit_code", getattr(exc, "code", 0))
        return int(code or 0)
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        return 130
    except Exception as exc:  # click (vendored by typer) usage errors and aborts
        if hasattr(exc, "format_message") and hasattr(exc, "exit_code"):
            # a usage error: one line (no "Usage:" / "Try --help" lines)
            msg = " ".join(str(exc.format_message()).split())
            if msg:  # no message: the help was printed (no command given)
                typer.echo(f"error: {_clip(msg)} (see --help)", err=True)
            return int(exc.exit_code)
        if type(exc).__name__ == "Abort":
            typer.echo("aborted", err=True)
            return 130
        raise
    return rv if isinstance(rv, int) and not isinstance(rv, bool) else 0


_PATH_OPTIONS = ("--out", "-o", "--plots", "--report")
_MAX_LINE = 400  # an error line never echoes more than this many characters of user input


def _clip(msg: str) -> str:
    return msg if len(msg) <= _MAX_LINE else msg[:_MAX_LINE - 30] + f"... ({len(msg)} characters)"


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    import typer

    typer.echo(f"warning: {' '.join(str(message).split())}", err=True)


def _take_option(args: list[str], name: str, example: str) -> tuple[list[str], list[str]]:
    """Take every ``NAME VALUE`` / ``NAME=VALUE`` of the global option ``name`` (any position,
    repeatable; none after ``--``) out of the arguments: ``(the other arguments, the values)``."""
    rest: list[str] = []
    values: list[str] = []
    i = 0
    while i < len(args):
        a = args[i]
        if a == "--":
            rest += args[i:]
            break
        if a == name or a.startswith(name + "="):
            if a == name:
                if i + 1 >= len(args):
                    raise InputError(f"{name} needs {example}")
                values.append(args[i + 1])
                i += 2
            else:
                values.append(a.partition("=")[2])
                i += 1
            continue
        rest.append(a)
        i += 1
    return rest, values


def _limit_options(args: list[str]) -> tuple[list[str], dict[str, int]]:
    """Take ``--limit NAME=N`` (any position, repeatable) out of the arguments: raised resource
    limits (:mod:`stiffopt.limits`) for this command."""
    rest, values = _take_option(args, "--limit", "NAME=N, e.g. --limit targets=2000000")
    raised: dict[str, int] = {}
    for val in values:
        raised.update(limits.parse_limit(val))
    return rest, raised


def _xacro_env_options(args: list[str]) -> tuple[list[str], list[str]]:
    """Take ``--xacro-env NAME`` (any position, repeatable, also ``NAME1,NAME2``) out of the
    arguments: environment variables a xacro robot description may read (none otherwise)."""
    rest, values = _take_option(args, "--xacro-env", "an environment variable name, e.g. --xacro-env ARM_LENGTH")
    return rest, [n.strip() for val in values for n in val.split(",")]


def _check_paths(args: list[str]) -> None:
    """An empty path option (``--out ""``) would mean the current folder: refuse it."""
    for i, a in enumerate(args):
        name, eq, val = a.partition("=")
        if name in _PATH_OPTIONS and ((eq and val.strip() == "") or
                                      (not eq and i + 1 < len(args) and args[i + 1].strip() == "")):
            raise InputError(f"{name} is an empty path; give a file or folder name")


def run() -> None:
    """Console-script entry point."""
    raise SystemExit(main())
