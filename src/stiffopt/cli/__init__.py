"""The ``stiffopt`` command line (typer). Each command family lives in its own module.

Errors of the stiffopt family print one line ``error: ...`` on stderr and exit with code 2; there
is never a traceback for bad input.
"""

from __future__ import annotations

import typer

app = typer.Typer(
    name="stiffopt",
    help="Stiffness-optimal joint configurations, tools and cell layouts for serial robots.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# command modules register themselves on `app`
from . import core_cmds  # noqa: E402,F401

for _mod in ("metrics_cmds", "optimise_cmds", "study_cmds", "identify_cmds", "view_cmds",
             "plot_cmds", "path_cmds"):
    try:
        __import__(f"{__name__}.{_mod}")
    except ModuleNotFoundError as _exc:  # a command family not built yet
        if _exc.name != f"{__name__}.{_mod}":
            raise


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the CLI, mapping stiffopt errors to exit code 2 without a traceback."""
    from ..errors import StiffoptError

    try:
        # in non-standalone mode click *returns* the code of a `typer.Exit(code)` (and the command's
        # own return value otherwise), so an int result is the exit code
        rv = app(args=argv, standalone_mode=False)
    except StiffoptError as exc:
        typer.echo(f"error: {exc}", err=True)
        return 2
    except (typer.Exit, SystemExit) as exc:
        code = getattr(exc, "exit_code", getattr(exc, "code", 0))
        return int(code or 0)
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        return 130
    except Exception as exc:  # click (vendored by typer) usage errors and aborts
        if hasattr(exc, "show") and hasattr(exc, "exit_code"):
            exc.show()
            return int(exc.exit_code)
        if type(exc).__name__ == "Abort":
            typer.echo("aborted", err=True)
            return 130
        raise
    return rv if isinstance(rv, int) and not isinstance(rv, bool) else 0


def run() -> None:
    """Console-script entry point."""
    raise SystemExit(main())
