"""The ``driftnav`` command: daily and mission runs, serving the deployments, the demo, and the
catalog (``driftnav catalog ...``, from ``catalog.cli``).

Every argument is checked (``flows.arguments``) before Prefect starts or anything is written;
every failure is one line with exit code 1 or 2, the traceback only with ``--debug``
(``flows.failures``, which wraps the whole command tree, mounted groups included).
"""

from __future__ import annotations

import re
import sys
from typing import List, Optional

import typer

from flows import arguments as args
from flows.failures import EPILOG, debug_requested, quiet_prefect_console

app = typer.Typer(help="driftnav: navigation policies for river drifters, and the data around them.",
                  epilog=EPILOG, no_args_is_help=True, add_completion=False, rich_markup_mode="rich")

DEMO_DATE = "2026-06-03"
_STATE = {"debug": False}


# Command groups that live in their own module (one per area), each with ``register(app)``.
# Imported only when the CLI starts, so `import flows` stays cheap.
COMMAND_MODULES: tuple[str, ...] = ("flows.cmd_fleet", "flows.cmd_tides", "flows.cmd_onboard", "flows.cmd_assimilate",
                                     "flows.cmd_experiment", "flows.cmd_hydro", "flows.cmd_drifter")
# What a drifter runs, mounted alone when it is the command: a drifter that installed only
# driftnav[onboard] has none of the shore's libraries, and its boot should not wait for them.
DRIFTER_COMMANDS = {"onboard": "flows.cmd_drifter", "agent": "flows.cmd_fleet"}


@app.callback()
def _root(debug: bool = typer.Option(False, "--debug", help="On an error, print the traceback too.")) -> None:
    """driftnav: navigation policies for river drifters, and the data around them."""
    _STATE["debug"] = debug


def _shore_missing(exc: ImportError) -> bool:
    """True when ``exc`` is a library of the shore extra missing (a drifter's install), not a
    broken module of the project."""
    name = (getattr(exc, "name", None) or "").split(".")[0]
    return isinstance(exc, ModuleNotFoundError) and name not in ("flows", "tasks", "hardware", "catalog", "")


def _mount_catalog(only: str | None = None) -> None:
    """Add ``driftnav catalog`` and the COMMAND_MODULES groups to ``app`` (each once per
    process); ``only``: just that module (a drifter command). A group whose shore libraries are
    not installed (``pip install driftnav[onboard]``) is left out, and --help says so."""
    import importlib

    done = _STATE.setdefault("mounted", set())
    missing = []
    if only is None and "catalog" not in done:
        done.add("catalog")
        try:
            from catalog.cli import app as catalog_app

            app.add_typer(catalog_app, name="catalog", help="Find, inspect, query and map every product.")
        except ImportError as exc:
            if not _shore_missing(exc):
                raise
            missing.append(f"catalog ({exc.name})")
    for name in (only,) if only else COMMAND_MODULES:
        if name in done:
            continue
        done.add(name)
        try:
            importlib.import_module(name).register(app)
        except ImportError as exc:
            if not _shore_missing(exc):
                raise
            missing.append(f"{name} ({exc.name})")
    if missing:
        app.info.epilog = (f"Command groups left out, their libraries not installed (the shore extra: pip install "
                           f"'driftnav\\[shore]'): {', '.join(missing)}. " + (app.info.epilog or ""))


def _start_flows() -> None:
    """Just before a flow runs: Prefect's console error records off unless --debug (the one
    line of ``flows.failures`` replaces them; the Prefect UI keeps them)."""
    if not _STATE["debug"]:
        quiet_prefect_console()


def _writable(out: str | None) -> None:
    """The workspace and catalog write check, here before Prefect starts (the flow repeats it
    for served runs); its one-line message names --out/DRIFTNAV_HOME or --catalog/DRIFTNAV_CATALOG."""
    from flows.workspace import Workspace
    from typer._click.exceptions import UsageError

    try:
        Workspace.at(out).check_writable()
    except PermissionError as exc:
        raise UsageError(str(exc)) from None


def _print_locations(result: dict) -> None:
    ws = result["workspace"]
    print(f"policies and plots : {ws}/work/{result.get('region_id', '')}/{result['date']}/policies/".replace("//", "/"))
    print(f"catalog            : {result['catalog']}  (driftnav catalog ls --kind policy --catalog {result['catalog']})")


@app.command()
def daily(
    date: Optional[str] = typer.Option(None, help="Operational day YYYY-MM-DD in the region's timezone (default today)."),
    region: Optional[str] = typer.Option(None, help="Region config YAML (default: embedded Walnut Grove)."),
    phases: Optional[int] = typer.Option(None, help="Number of tide phases, at least 1 (default from the region config)."),
    resolution: Optional[float] = typer.Option(None, help="Grid cell size in metres, > 0 (default from the region config)."),
    variant: Optional[List[str]] = typer.Option(None, help="Path variant(s) to solve (default all)."),
    v_shore_threshold: Optional[float] = typer.Option(None, help="Danger threshold on V_shore, seconds."),
    v_center_threshold: Optional[float] = typer.Option(None, help="Target threshold on V_center, seconds."),
    out: Optional[str] = typer.Option(None, help="Workspace root (default $DRIFTNAV_HOME or ./driftnav-data)."),
    forecast_url: Optional[str] = typer.Option(None, help="Forecast URL (file://, http(s)://, s3://) or file; default from the config."),
    dask_address: Optional[str] = typer.Option(None, help="Existing dask scheduler, e.g. tcp://host:8786."),
    workers: Optional[int] = typer.Option(None, help="Local dask worker threads (default: CPU count)."),
    allow_partial: Optional[bool] = typer.Option(None, "--allow-partial/--strict", help="Build the tide phases a forecast covering part of the day covers (default: the config's forecast.allow_partial_day, strict)."),
    assimilate: bool = typer.Option(False, "--assimilate", help="Use the forecast + the latest corrections from assimilated drifter logs (default: the config's forecast.assimilate)."),
) -> None:
    """Run the daily policy flow once, now."""
    date = args.iso_date(date)
    region_path, cfg = args.region_config(region)
    params = dict(date=date, region=region_path, n_phases=args.at_least_one(phases, "--phases"),
                  resolution=args.positive(resolution, "--resolution", "m"),
                  variants=args.known_variants(variant, cfg.path_variants, cfg.region_id),
                  thresholds=args.thresholds(v_shore_threshold, v_center_threshold), out=args.workspace_root(out),
                  forecast_url=args.forecast_url(forecast_url), allow_partial=allow_partial,
                  assimilate=True if assimilate else None)
    dask_address, workers = args.dask_address(dask_address), args.at_least_one(workers, "--workers")
    _writable(out)
    from flows.daily import run_daily
    from flows.tables import print_summary

    _start_flows()
    result = run_daily(dask_address=dask_address, workers=workers, **params)
    print_summary(result, f"daily policies {result['region_id']} {result['date']}")
    _print_locations(result)
    if result["forecast"].get("assimilation"):
        print(f"forecast           : {result['forecast']['assimilation']}")


@app.command()
def mission(
    name: str = typer.Argument(..., help="Embedded mission name, a mission YAML path, or a new name with --assign."),
    assign: Optional[List[str]] = typer.Option(None, help="VARIANT=COUNT or VARIANT=fsn-11..fsn-30 (repeatable)."),
    date: Optional[str] = typer.Option(None, help="Operational day YYYY-MM-DD (default: the mission file's, else today)."),
    region: Optional[str] = typer.Option(None, help="Region config YAML (default: the mission's, else embedded)."),
    phases: Optional[int] = typer.Option(None, help="Number of tide phases, at least 1."),
    resolution: Optional[float] = typer.Option(None, help="Grid cell size in metres, > 0."),
    out: Optional[str] = typer.Option(None, help="Workspace root (default $DRIFTNAV_HOME or ./driftnav-data)."),
    forecast_url: Optional[str] = typer.Option(None, help="Forecast URL or file."),
    dask_address: Optional[str] = typer.Option(None, help="Existing dask scheduler address."),
    workers: Optional[int] = typer.Option(None, help="Local dask worker threads."),
) -> None:
    """Prepare a mission: build or reuse its policies and register the assignment."""
    from tasks.mission import load_mission

    date = args.iso_date(date)
    assignments = args.assignments(assign)
    if assignments is None:
        try:
            m = load_mission(name)
        except ValueError as exc:
            raise typer.BadParameter(str(exc).splitlines()[0] + "; or give --assign VARIANT=COUNT",
                                     param_hint="NAME") from None
        region_path, cfg = args.region_config(region or m.region_path)
        args.known_variants(m.variants, cfg.path_variants, cfg.region_id, flag=f"the mission {name}")
        args.iso_date(m.date, flag=f"the date of mission {name}")
    else:
        region_path, cfg = args.region_config(region)
        args.known_variants(list(assignments), cfg.path_variants, cfg.region_id, flag="--assign")
    params = dict(name=name, region=region, date=date, assignments=assignments,
                  n_phases=args.at_least_one(phases, "--phases"), resolution=args.positive(resolution, "--resolution", "m"),
                  out=args.workspace_root(out), forecast_url=args.forecast_url(forecast_url))
    dask_address, workers = args.dask_address(dask_address), args.at_least_one(workers, "--workers")
    _writable(out)
    from flows.mission import run_mission
    from flows.tables import print_summary

    _start_flows()
    result = run_mission(dask_address=dask_address, workers=workers, **params)
    counts = ", ".join(f"{n} -> {v}" for v, n in result["counts"].items())
    print_summary(result, f"mission {result['mission']} ({counts})")
    print(f"mission record     : {result['record']}  (catalog id {result['mission_id']})")
    print(f"catalog            : {result['catalog']}")


def prefect_server_reachable() -> tuple[bool, str]:
    """Whether PREFECT_API_URL names a running Prefect server (schedules need one)."""
    from prefect.settings import PREFECT_API_URL

    url = PREFECT_API_URL.value()
    if not url:
        return False, "PREFECT_API_URL is not set"
    try:
        import httpx

        r = httpx.get(url.rstrip("/") + "/health", timeout=3.0)
        return r.status_code == 200, f"{url} answered {r.status_code}"
    except Exception as exc:  # connection refused, DNS, timeout
        return False, f"{url} is not reachable ({type(exc).__name__})"


@app.command()
def serve(
    cron: str = typer.Option("0 4 * * *", help="Cron schedule of the daily flow."),
    timezone: str = typer.Option("America/Los_Angeles", help="Timezone of the cron schedule."),
) -> None:
    """Serve the deployments: daily on a cron schedule, mission manual (needs a Prefect server)."""
    from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

    try:
        ZoneInfo(timezone)
    except (ZoneInfoNotFoundError, ValueError):
        raise typer.BadParameter(f"unknown time zone {timezone!r} (e.g. America/Los_Angeles, UTC)",
                                 param_hint="--timezone") from None
    from prefect.schedules import Cron

    try:
        schedule = Cron(cron, timezone=timezone)
    except ValueError as exc:
        raise typer.BadParameter(f"{cron!r} is not a cron expression ({str(exc).splitlines()[0]})",
                                 param_hint="--cron") from None
    ok, why = prefect_server_reachable()
    if not ok:
        typer.echo(f"No Prefect server reachable: {why}.\n"
                   "Schedules only fire with a server. Start one and point driftnav at it:\n"
                   "  prefect server start            # in another terminal\n"
                   "  export PREFECT_API_URL=http://127.0.0.1:4200/api && driftnav serve", err=True)
        raise typer.Exit(2)
    from prefect import serve as prefect_serve

    from flows.daily import daily as daily_flow
    from flows.mission import mission as mission_flow
    from flows.zombies import install_zombie_automation

    install_zombie_automation()
    _start_flows()
    prefect_serve(
        daily_flow.to_deployment(name="daily", schedules=[schedule],
                                 description="Daily navigation policies for the default region."),
        mission_flow.to_deployment(name="mission", description="Prepare a mission (manual trigger)."),
    )


@app.command()
def demo(
    out: Optional[str] = typer.Option(None, help="Workspace root (default $DRIFTNAV_HOME or ./driftnav-data, where the other commands look)."),
    resolution: Optional[float] = typer.Option(None, help="Grid cell size in metres, > 0 (default from the config)."),
    phases: Optional[int] = typer.Option(None, help="N equal clock windows instead of the region config's tide-following phases (at least 1)."),
) -> None:
    """Run daily on the embedded Walnut Grove scenario for a fixed date and say where the results are."""
    params = dict(out=args.workspace_root(out), date=DEMO_DATE, n_phases=args.at_least_one(phases, "--phases"),
                  resolution=args.positive(resolution, "--resolution", "m"))
    _writable(out)
    from pathlib import Path

    import catalog as catalog_api
    from catalog.maps import policy_map
    from flows.daily import run_daily
    from flows.tables import print_summary

    _start_flows()
    result = run_daily(**params)
    print_summary(result, f"driftnav demo: daily policies, Walnut Grove, {DEMO_DATE}")
    _print_locations(result)
    first = result["ids"]["policies"][0]
    html = policy_map(catalog_api.Catalog(result["catalog"]).open(first["policy"]),
                      Path(result["workspace"]) / "policy-map.html",
                      title=f"Walnut Grove {DEMO_DATE} {first['variant']} {first['phase']}")
    print(f"offline map        : {Path(html).resolve()}  (open in a browser; no network needed)")
    print(f"first policy id    : {first['policy']}  (driftnav catalog show {first['policy']})")
    print(f"more maps          : driftnav catalog map ID -o FILE.html --catalog {result['catalog']}")


_RST_LITERAL = re.compile(r"``(.+?)``", re.S)


def plain_help(command) -> None:
    """Help texts without RST markup: ``x`` (the docstrings' literal) shows as x. Walks the
    whole command tree, mounted groups included."""
    for attr in ("help", "short_help", "epilog"):
        text = getattr(command, attr, None)
        if isinstance(text, str):
            setattr(command, attr, _RST_LITERAL.sub(r"\1", text))
    for p in getattr(command, "params", []):
        if isinstance(getattr(p, "help", None), str):
            p.help = _RST_LITERAL.sub(r"\1", p.help)
    for sub in getattr(command, "commands", {}).values():
        plain_help(sub)


def build_command(argv: list[str] | None = None):
    """The click command of the whole CLI: driftnav's commands, the catalog and COMMAND_MODULES
    (only the drifter's group when ``argv`` runs one of DRIFTER_COMMANDS)."""
    words = [a for a in (argv or []) if not a.startswith("-")]
    _mount_catalog(DRIFTER_COMMANDS.get(words[0]) if words else None)
    command = typer.main.get_command(app)
    plain_help(command)
    return command


def main(argv: list[str] | None = None) -> int:
    """Entry point: ``driftnav [--debug] COMMAND ...``; returns the exit code (flows.failures)."""
    import os

    from flows.failures import run
    from tasks.numba_target import prefer_wide_vectors  # os only: a drifter's install has it too

    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")  # this process and its children only
    # Without PREFECT_API_URL a run starts a temporary server; 20 s (Prefect's default) is too
    # short on a busy 2-core machine, where its database migrations alone took longer.
    os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "120")
    argv = sys.argv[1:] if argv is None else argv
    words = [a for a in argv if not a.startswith("-")]
    if not (words and words[0] in DRIFTER_COMMANDS):  # a drifter's commands compile nothing
        prefer_wide_vectors()  # this process only, before anything defines a numba function
    code = run(build_command(argv), argv, "driftnav", debug=debug_requested(argv))
    sys.stdout.flush()
    return code


if __name__ == "__main__":
    sys.exit(main())
