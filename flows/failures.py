"""How the ``driftnav`` command reports a failure: one line on stderr with the cause (the
messages of the project's errors name the flag or config key that fixes them), the traceback
only with ``--debug``, and an exit code that says what kind of failure it was (EXIT_CODES).
Applies to every command, mounted groups included, because ``run`` wraps the whole command tree.
"""

from __future__ import annotations

import logging
import traceback

import typer
from typer import Abort, Exit
from typer._click.exceptions import ClickException, UsageError  # typer vendors click

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
EXIT_CODES = {EXIT_OK: "success",
              EXIT_FAILED: "the run failed (forecast unavailable, solver error, unwritable workspace...)",
              EXIT_USAGE: "bad command line or input (unknown flag, bad date, missing region file, "
                          "invalid config key...): nothing was started or written",
              EXIT_INTERRUPTED: "interrupted (Ctrl-C)"}
EPILOG = "Exit codes: " + "; ".join(f"{k} {v}" for k, v in EXIT_CODES.items()) + \
    ". Errors print one line; add --debug (before the command) for the traceback."


def one_line(exc: BaseException) -> str:
    """``exc`` as one line: its first line of text (the project's messages put cause and fix
    there), prefixed with the exception type when that says more than the text."""
    text = (str(exc).strip().splitlines() or [""])[0]
    if isinstance(exc, (ValueError, PermissionError, FileNotFoundError)) and text:
        return text
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class _NoPrefectErrors(logging.Filter):
    """On the console, drop Prefect's ERROR records (each a traceback, several per failure):
    the one line ``run`` prints says the same. Prefect's API handler still sends them to the
    UI in full."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not (record.levelno >= logging.ERROR and record.name.startswith("prefect"))


def quiet_prefect_console() -> None:
    """Install ``_NoPrefectErrors`` on Prefect's console handlers (call after Prefect set up its
    logging, i.e. once a flow module is imported)."""
    from prefect.logging.handlers import PrefectConsoleHandler

    seen = set()
    loggers = [logging.root] + [lg for lg in logging.root.manager.loggerDict.values()
                                if isinstance(lg, logging.Logger)]
    for lg in loggers:
        for h in lg.handlers:
            if isinstance(h, PrefectConsoleHandler) and id(h) not in seen:
                seen.add(id(h))
                if not any(isinstance(f, _NoPrefectErrors) for f in h.filters):
                    h.addFilter(_NoPrefectErrors())


def run(command, args: list[str], prog_name: str, *, debug: bool) -> int:
    """Run a click/typer command tree with ``args``; return the exit code (EXIT_CODES)."""
    try:
        rv = command.main(args=args, prog_name=prog_name, standalone_mode=False)
        return rv if isinstance(rv, int) else EXIT_OK
    except Exit as exc:
        return exc.exit_code
    except UsageError as exc:
        if debug:
            traceback.print_exc()
        hint = f" (see: {exc.ctx.command_path} --help)" if exc.ctx is not None else ""
        typer.echo(f"error: {one_line_text(exc.format_message())}{hint}", err=True)
        return EXIT_USAGE
    except ClickException as exc:
        typer.echo(f"error: {one_line_text(exc.format_message())}", err=True)
        return exc.exit_code
    except (Abort, KeyboardInterrupt):
        typer.echo("interrupted", err=True)
        return EXIT_INTERRUPTED
    except Exception as exc:  # noqa: BLE001 - the CLI's last line of defence: one line, code 1
        if debug:
            traceback.print_exc()
        typer.echo(f"error: {one_line(exc)}" + ("" if debug else "  (--debug shows the traceback)"), err=True)
        code = getattr(exc, "exit_code", EXIT_FAILED)   # a refusal (tasks.solve.checks.PolicyRefused) says 2
        return code if isinstance(code, int) else EXIT_FAILED


def one_line_text(text: str) -> str:
    return " ".join(text.split())


def debug_requested(argv: list[str]) -> bool:
    """``--debug`` given as a global option (before the command)."""
    for a in argv:
        if a == "--debug":
            return True
        if not a.startswith("-"):
            return False
    return False

