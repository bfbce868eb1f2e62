"""How the ``driftnav`` command reports a failure: one line on stderr with the cause (the
messages of the project's errors name the flag or config key that fixes them), the traceback
only with ``--debug``, and an exit code that says what kind of failure it was (EXIT_CODES).
Applies to every command, mounted groups included, because ``run`` wraps the whole command tree.
"""

from __future__ import annotations

import errno
import logging
import os
import traceback

import httpx
import typer
from typer import Abort, Exit
from typer._click.exceptions import ClickException, NoSuchOption, UsageError  # typer vendors click

from flows.settings import Settings

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
EXIT_CODES = {EXIT_OK: "success",
              EXIT_FAILED: "the run failed (forecast unavailable, solver error, unwritable workspace...)",
              EXIT_USAGE: "bad command line or input (unknown flag, bad date, missing region file, "
                          "invalid config key, port in use, existing drifter, unknown catalog id...): "
                          "nothing was started or written",
              EXIT_INTERRUPTED: "interrupted (Ctrl-C)"}
EPILOG = "Exit codes: " + "; ".join(f"{k} {v}" for k, v in EXIT_CODES.items()) + \
    ". Errors print one line; add --debug (before the command) for the traceback."


class BadInput(Exception):
    """Bad input found after the command line was parsed (an existing drifter, an unknown
    catalog id, a port in use...): ``run`` prints ``error: <message>`` and exits 2, as for a
    bad flag. Raise it with a message that names the flag or setting that fixes it, e.g.
    ``raise BadInput("drifter fsn-07 exists: pass --rotate for a new token")``."""


FORECAST_SETTING = "--forecast-url or the region config's forecast.url"
EPHEMERAL_TIMEOUT = "Timed out while attempting to connect to ephemeral Prefect API server"  # Prefect's text


def network_cause(exc: BaseException) -> httpx.HTTPError | OSError | None:
    """The network error behind ``exc`` (itself, or in its ``__cause__``/``__context__``
    chain): an httpx transport error that knows its URL, else a refused/unreachable OSError."""
    seen = set()
    e: BaseException | None = exc
    found = None
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, httpx.TransportError):
            return e
        if isinstance(e, OSError) and e.errno in (errno.ECONNREFUSED, errno.EHOSTUNREACH, errno.ENETUNREACH,
                                                   errno.ETIMEDOUT) and found is None:
            found = e
        e = e.__cause__ or e.__context__
    return found


def setting_for_url(url: str, settings: Settings | None = None) -> str:
    """The flag or variable that sets ``url``: the gateway's, Prefect's, else the forecast's."""
    s = settings or Settings.from_env()
    for base, says in ((s.gateway_url, "--gateway or DRIFTNAV_GATEWAY_URL"),
                       (os.environ.get("PREFECT_API_URL"), "PREFECT_API_URL")):
        if base and url.startswith(base.rstrip("/")):
            return says
    return FORECAST_SETTING


def network_line(exc: BaseException) -> str | None:
    """``cannot reach URL (reason); check SETTING`` for a network failure, else None."""
    cause = network_cause(exc)
    if cause is None:
        return None
    url = ""
    if isinstance(cause, httpx.HTTPError):
        try:
            url = str(cause.request.url)
        except RuntimeError:  # an httpx error raised without its request
            url = ""
    reason = (str(cause).strip().splitlines() or [type(cause).__name__])[0]
    if not url:
        return f"network error: {reason} ({type(cause).__name__}); check {FORECAST_SETTING}, " \
               "--gateway/DRIFTNAV_GATEWAY_URL or PREFECT_API_URL"
    return f"cannot reach {url} ({reason}); check {setting_for_url(url)}"


def _is_source_error(exc: BaseException) -> bool:
    """A forecast source's error (:class:`tasks.ingest.sources.SourceError`)."""
    try:
        from tasks.ingest.sources import SourceError  # shore libraries (fsspec, netCDF4): not on a drifter
    except ImportError:
        return False
    return isinstance(exc, SourceError)


def one_line(exc: BaseException) -> str:
    """``exc`` as one line: its first line of text (the project's messages put cause and fix
    there), prefixed with the exception type when that says more than the text; a network
    failure names the URL and the setting that sets it (:func:`network_line`)."""
    net = network_line(exc)
    if net is not None and not isinstance(exc, (ValueError, PermissionError)):
        return net
    text = (str(exc).strip().splitlines() or [""])[0]
    if _is_source_error(exc) and "--forecast-url" not in text:  # it names the URL, not who set it
        text = f"{text}; check {FORECAST_SETTING}"
    if text.startswith(EPHEMERAL_TIMEOUT):  # no server configured, and the temporary one was slow to start
        wait = os.environ.get("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "?")
        text = (f"{text} (waited {wait} s): set PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS higher, "
                "or PREFECT_API_URL to a running server (prefect server start)")
    if isinstance(exc, (ValueError, PermissionError, FileNotFoundError)) and text:
        return text
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class _NoPrefectErrors(logging.Filter):
    """On the console, drop Prefect's ERROR records (each a traceback, several per failure):
    the one line ``run`` prints says the same. With ``below`` set, also Prefect's records under
    ERROR (a one-shot command's "Beginning flow run", "Finished in state Failed" lines: its own
    summary and warning lines say what happened). Prefect's API handler still sends every
    record to the UI in full."""

    def __init__(self, below: bool = False):
        super().__init__()
        self.below = below

    def filter(self, record: logging.LogRecord) -> bool:
        if not record.name.startswith("prefect"):
            return True
        return False if self.below else record.levelno < logging.ERROR


def quiet_prefect_console(all_records: bool = False) -> None:
    """Install ``_NoPrefectErrors`` on Prefect's console handlers (call after Prefect set up its
    logging, i.e. once a flow module is imported); ``all_records``: every Prefect record off the
    console (one-shot commands), not only the errors (``driftnav serve`` keeps its log)."""
    from prefect.logging.handlers import PrefectConsoleHandler

    seen = set()
    loggers = [logging.root] + [lg for lg in logging.root.manager.loggerDict.values()
                                if isinstance(lg, logging.Logger)]
    for lg in loggers:
        for h in lg.handlers:
            if isinstance(h, PrefectConsoleHandler) and id(h) not in seen:
                seen.add(id(h))
                for f in [f for f in h.filters if isinstance(f, _NoPrefectErrors)]:
                    h.removeFilter(f)
                h.addFilter(_NoPrefectErrors(below=all_records))


def run(command, args: list[str], prog_name: str, *, debug: bool) -> int:
    """Run a click/typer command tree with ``args``; return the exit code (EXIT_CODES)."""
    try:
        rv = command.main(args=args, prog_name=prog_name, standalone_mode=False)
        return rv if isinstance(rv, int) else EXIT_OK
    except Exit as exc:
        return exc.exit_code
    except NoSuchOption as exc:
        if exc.option_name in ("--debug", "--version"):
            typer.echo(f"error: {exc.option_name} goes before the command: {prog_name} {exc.option_name} "
                       f"{' '.join(a for a in args if a != exc.option_name)}".rstrip(), err=True)
            return EXIT_USAGE
        return _usage(exc, debug)
    except UsageError as exc:
        return _usage(exc, debug)
    except BadInput as exc:
        if debug:
            traceback.print_exc()
        typer.echo(f"error: {one_line_text(str(exc))}", err=True)
        return EXIT_USAGE
    except ClickException as exc:
        typer.echo(f"error: {one_line_text(exc.format_message())}", err=True)
        return exc.exit_code
    except (Abort, KeyboardInterrupt):
        typer.echo("interrupted", err=True)
        return EXIT_INTERRUPTED
    except OSError as exc:
        if debug:
            traceback.print_exc()
        if exc.errno == errno.EADDRINUSE:  # a server's port: input the operator changes
            typer.echo(f"error: address already in use ({exc.strerror}): pass another --port or stop the "
                       "program using it", err=True)
            return EXIT_USAGE
        typer.echo(f"error: {one_line(exc)}" + ("" if debug else "  (--debug shows the traceback)"), err=True)
        return EXIT_FAILED
    except Exception as exc:  # noqa: BLE001 - the CLI's last line of defence: one line, code 1
        if debug:
            traceback.print_exc()
        typer.echo(f"error: {one_line(exc)}" + ("" if debug else "  (--debug shows the traceback)"), err=True)
        code = getattr(exc, "exit_code", EXIT_FAILED)   # a refusal (tasks.solve.checks.PolicyRefused) says 2
        return code if isinstance(code, int) else EXIT_FAILED


def _usage(exc: UsageError, debug: bool) -> int:
    if debug:
        traceback.print_exc()
    hint = f" (see: {exc.ctx.command_path} --help)" if exc.ctx is not None else ""
    typer.echo(f"error: {one_line_text(exc.format_message())}{hint}", err=True)
    return EXIT_USAGE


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

