"""The ``driftnav`` command: daily and mission runs, serving the deployments, the demo, and the
catalog (``driftnav catalog ...``, from ``catalog.cli``).

Every argument is checked (``flows.arguments``) before Prefect starts or anything is written;
every failure is one line with exit code 1 or 2, the traceback only with ``--debug``
(``flows.failures``, which wraps the whole command tree, mounted groups included).
"""

from __future__ import annotations

import inspect
import re
import sys
from typing import List, Optional

import typer

from flows import arguments as args
from flows.failures import EPILOG, debug_requested, quiet_prefect_console

# The CLI imports every command module when it starts (a drifter's install has none of the
# shore's libraries, and `driftnav --help` should not wait for them): what a command needs from
# the stages, Prefect or the gateway is imported inside the command that runs.

app = typer.Typer(help="driftnav: navigation policies for river drifters, and the data around them.",
                  epilog=EPILOG, no_args_is_help=True, add_completion=False, rich_markup_mode="rich")

DEMO_DATE = "2026-06-03"
_STATE = {"debug": False}


# Command groups that live in their own module (one per area), each with ``register(app)``.
# Imported only when the CLI starts, so `import flows` stays cheap.
COMMAND_MODULES: tuple[str, ...] = ("flows.cmd_fleet", "flows.cmd_tides", "flows.cmd_onboard", "flows.cmd_assimilate",
                                     "flows.cmd_experiment", "flows.cmd_hydro", "flows.cmd_drifter", "flows.cmd_tiles")
# What a drifter runs, mounted alone when it is the command: a drifter that installed only
# driftnav[onboard] has none of the shore's libraries, and its boot should not wait for them.
DRIFTER_COMMANDS = {"onboard": "flows.cmd_drifter", "agent": "flows.cmd_fleet"}


def _version(value: bool) -> None:
    if value:
        from tasks.lineage import code_version  # the catalog and the solver: not on a drifter's install

        typer.echo(code_version())
        raise typer.Exit(0)


@app.callback()
def _root(debug: bool = typer.Option(False, "--debug", help="On an error, print the traceback too (goes before the command)."),
          version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the package and solver versions and exit.")) -> None:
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


def _start_flows(solves: bool = True) -> None:
    """Just before a flow runs: Prefect's console records off unless --debug (the one line of
    ``flows.failures`` and the command's summary replace them; the Prefect UI keeps them; for
    ``serve``, ``solves=False``, only the error records), and the note that the solver compiles
    when its caches are cold."""
    if not _STATE["debug"]:
        quiet_prefect_console(all_records=solves)
    if solves:
        from flows.progress import note_if_compiling

        note_if_compiling()


def _writable(workspace: str | None) -> None:
    """The workspace and catalog write check, here before Prefect starts (the flow repeats it
    for served runs); its one-line message names --workspace/DRIFTNAV_HOME or
    --catalog/DRIFTNAV_CATALOG."""
    from typer._click.exceptions import UsageError

    from flows.workspace import Workspace

    try:
        Workspace.at(workspace).check_writable()
    except PermissionError as exc:
        raise UsageError(str(exc)) from None


def _deploy_flag(deploy: bool | None) -> bool | None:
    """``--deploy`` needs a gateway: refused before anything starts when none is configured."""
    if deploy:
        from flows.settings import Settings
        from tasks.deploy.target import DeployConfigError

        try:
            target = Settings.from_env().gateway()
        except DeployConfigError as exc:
            raise typer.BadParameter(str(exc), param_hint="--deploy") from None
        if target is None:
            raise typer.BadParameter("needs a gateway: set DRIFTNAV_GATEWAY_URL (and DRIFTNAV_GATEWAY_TOKEN_FILE)",
                                     param_hint="--deploy")
    return deploy


def _print_locations(result: dict) -> None:
    ws = result["workspace"]
    if result.get("tiled"):   # the tiled path: a folder per policy, no plots (docs/tiles.md)
        print(f"tiled policies     : {ws}/work/{result.get('region_id', '')}/{result['date']}/tiled/policies/")
        print(f"catalog            : {result['catalog']}  (driftnav catalog ls --kind tiled_policy --catalog "
              f"{result['catalog']})")
        return
    print(f"policies and plots : {ws}/work/{result.get('region_id', '')}/{result['date']}/policies/".replace("//", "/"))
    print(f"catalog            : {result['catalog']}  (driftnav catalog ls --kind policy --catalog {result['catalog']})")


def _json_summary(result: dict, **extra) -> None:
    """``--format json``: the run's summary as one JSON object on stdout (no tables)."""
    import json

    keep = ("region_id", "date", "workspace", "catalog", "ids", "rows", "timings", "inputs", "deploy", "warnings",
            "mission", "mission_id", "counts", "assignment", "policies", "record", "tiled")
    out = {k: result[k] for k in keep if k in result}
    f = result.get("forecast") or {}
    out["forecast"] = {k: f[k] for k in ("path", "sha256", "source", "assimilation") if k in f}
    out.update(extra)
    print(json.dumps(out, indent=2, sort_keys=True, default=str))


WORKSPACE_HELP = "Workspace: catalog, cache and work files (default $DRIFTNAV_HOME or ./driftnav-data); --out is its old name."
PHASES_HELP = ("Number of tide phases that follow the tide, by the region config's rule (a phase without headway "
               "is halved: tide_phases.max_splits); default the config's tide_phases.count.")
CLOCK_HELP = "N equal clock windows instead of tide phases (quick runs, the paper's behaviour)."
DEPLOY_HELP = ("Publish the policies on the gateway (default: when DRIFTNAV_GATEWAY_URL is set). "
               "A past day is never deployed.")
FORMAT_HELP = "Summary as tables (text) or one JSON object (json)."


def _format(value: str) -> str:
    if value not in ("text", "json"):
        raise typer.BadParameter(f"{value!r}: use text or json", param_hint="--format")
    return value


@app.command()
def daily(
    date: Optional[str] = typer.Option(None, help="Operational day YYYY-MM-DD in the region's timezone (default today)."),
    region: Optional[str] = typer.Option(None, help="Region config YAML (default: embedded Walnut Grove)."),
    phases: Optional[int] = typer.Option(None, help=PHASES_HELP),
    clock_windows: Optional[int] = typer.Option(None, help=CLOCK_HELP),
    resolution: Optional[float] = typer.Option(None, help="Grid cell size in metres, > 0 (default from the region config)."),
    variant: Optional[List[str]] = typer.Option(None, help="Path variant(s) to solve (default all)."),
    v_shore_threshold: Optional[float] = typer.Option(None, help="Danger threshold on V_shore, seconds."),
    v_center_threshold: Optional[float] = typer.Option(None, help="Target threshold on V_center, seconds."),
    method: Optional[str] = typer.Option(None, help="MTTR solver of both maps: levelset or sweep (stationary, "
                                                    "faster, not yet as accurate; default the config's policy.method)."),
    workspace: Optional[str] = typer.Option(None, "--workspace", "--out", help=WORKSPACE_HELP),
    forecast_url: Optional[str] = typer.Option(None, help="Forecast URL (file://, http(s)://, s3://) or file; default from the config."),
    dask_address: Optional[str] = typer.Option(None, help="Existing dask scheduler, e.g. tcp://host:8786 (default $DRIFTNAV_DASK_ADDRESS)."),
    workers: Optional[int] = typer.Option(None, help="Local dask worker threads (default $DRIFTNAV_WORKERS, else the CPU count); on the tiled path also the processes that cut the tiles."),
    allow_partial: Optional[bool] = typer.Option(None, "--allow-partial/--strict", help="Build the tide phases a forecast covering part of the day covers (default: the config's forecast.allow_partial_day, strict)."),
    assimilate: bool = typer.Option(False, "--assimilate", help="Use the forecast + the latest corrections from assimilated drifter logs (default: the config's forecast.assimilate)."),
    deploy: Optional[bool] = typer.Option(None, "--deploy/--no-deploy", help=DEPLOY_HELP),
    tiled: Optional[bool] = typer.Option(None, "--tiled/--no-tiled", help="Solve in water-only tiles over dask.distributed (docs/tiles.md; --workers worker processes) or as one whole grid (default: tiled when the region config sets policy.tiles)."),
    output_format: str = typer.Option("text", "--format", help=FORMAT_HELP, callback=_format),
) -> None:
    """Run the daily policy flow once, now; the last line says what happened to the deploy."""
    date = args.iso_date(date)
    region_path, cfg = args.region_config(region)
    if phases is not None and clock_windows is not None:
        raise typer.BadParameter("give --phases or --clock-windows, not both", param_hint="--clock-windows")
    params = dict(date=date, region=region_path, n_phases=args.at_least_one(phases, "--phases"),
                  clock_windows=args.at_least_one(clock_windows, "--clock-windows"),
                  resolution=args.positive(resolution, "--resolution", "m"),
                  variants=args.known_variants(variant, cfg.path_variants, cfg.region_id),
                  thresholds=args.thresholds(v_shore_threshold, v_center_threshold, method),
                  workspace=args.workspace_root(workspace), forecast_url=args.forecast_url(forecast_url),
                  allow_partial=allow_partial, assimilate=True if assimilate else None, deploy=_deploy_flag(deploy),
                  tiled=tiled)
    dask_address, workers = args.dask_address(dask_address), args.at_least_one(workers, "--workers")
    _writable(workspace)
    from flows.daily import run_daily
    from flows.tables import print_summary

    _start_flows()
    result = run_daily(dask_address=dask_address, workers=workers, **params)
    if output_format == "json":
        return _json_summary(result)
    print_summary(result, f"daily policies {result['region_id']} {result['date']}")
    _print_locations(result)
    if result["forecast"].get("assimilation"):
        print(f"forecast           : {result['forecast']['assimilation']}")
    print(result["deploy"]["line"])


@app.command()
def mission(
    name: str = typer.Argument(..., help="Embedded mission name, a mission YAML path, or a new name with --assign."),
    assign: Optional[List[str]] = typer.Option(None, help="VARIANT=COUNT or VARIANT=fsn-11..fsn-30 (repeatable)."),
    date: Optional[str] = typer.Option(None, help="Operational day YYYY-MM-DD (default: the mission file's, else today)."),
    region: Optional[str] = typer.Option(None, help="Region config YAML (default: the mission's, else embedded)."),
    phases: Optional[int] = typer.Option(None, help=PHASES_HELP),
    clock_windows: Optional[int] = typer.Option(None, help=CLOCK_HELP),
    resolution: Optional[float] = typer.Option(None, help="Grid cell size in metres, > 0."),
    workspace: Optional[str] = typer.Option(None, "--workspace", "--out", help=WORKSPACE_HELP),
    forecast_url: Optional[str] = typer.Option(None, help="Forecast URL or file."),
    dask_address: Optional[str] = typer.Option(None, help="Existing dask scheduler address."),
    workers: Optional[int] = typer.Option(None, help="Local dask worker threads."),
    deploy: Optional[bool] = typer.Option(None, "--deploy/--no-deploy", help=DEPLOY_HELP),
    output_format: str = typer.Option("text", "--format", help=FORMAT_HELP, callback=_format),
) -> None:
    """Prepare a mission: build or reuse its policies, register the assignment, deploy."""
    from tasks.deploy.reach import check_reach_bounds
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
        try:
            check_reach_bounds(m.reaches, cfg)
        except ValueError as exc:
            raise typer.BadParameter(str(exc), param_hint=f"the mission {name}") from None
    else:
        region_path, cfg = args.region_config(region)
        args.known_variants(list(assignments), cfg.path_variants, cfg.region_id, flag="--assign")
    if phases is not None and clock_windows is not None:
        raise typer.BadParameter("give --phases or --clock-windows, not both", param_hint="--clock-windows")
    params = dict(name=name, region=region, date=date, assignments=assignments,
                  n_phases=args.at_least_one(phases, "--phases"),
                  clock_windows=args.at_least_one(clock_windows, "--clock-windows"),
                  resolution=args.positive(resolution, "--resolution", "m"),
                  workspace=args.workspace_root(workspace), forecast_url=args.forecast_url(forecast_url),
                  deploy=_deploy_flag(deploy))
    dask_address, workers = args.dask_address(dask_address), args.at_least_one(workers, "--workers")
    _writable(workspace)
    from flows.mission import run_mission
    from flows.tables import print_summary

    _start_flows()
    result = run_mission(dask_address=dask_address, workers=workers, **params)
    if output_format == "json":
        return _json_summary(result)
    counts = ", ".join(f"{n} -> {v}" for v, n in result["counts"].items())
    print_summary(result, f"mission {result['mission']} ({counts})")
    print(f"mission record     : {result['record']}  (catalog id {result['mission_id']})")
    print(f"catalog            : {result['catalog']}")
    print(result["deploy"]["line"])


def prefect_server_reachable() -> tuple[bool, str]:
    """Whether PREFECT_API_URL names a running Prefect server (schedules need one)."""
    import httpx
    from prefect.settings import PREFECT_API_URL

    url = PREFECT_API_URL.value()
    if not url:
        return False, "PREFECT_API_URL is not set"
    try:
        r = httpx.get(url.rstrip("/") + "/health", timeout=3.0)
        return r.status_code == 200, f"{url} answered {r.status_code}"
    except Exception as exc:  # connection refused, DNS, timeout
        return False, f"{url} is not reachable ({type(exc).__name__})"


ASSIMILATE_CRON = "30 21 * * *"  # after the day's missions (local time), before the 04:00 daily


@app.command()
def serve(
    cron: str = typer.Option("0 4 * * *", help="Cron schedule of the daily flow (local time of --timezone)."),
    assimilate_cron: str = typer.Option(ASSIMILATE_CRON, help="Cron schedule of the assimilate flow (collect, then assimilate the day), after the day's missions."),
    timezone: Optional[str] = typer.Option(None, help="Time zone of both schedules (default: the region config's timezone)."),
    region: Optional[str] = typer.Option(None, help="Region config YAML of the scheduled runs (default: embedded Walnut Grove)."),
    workspace: Optional[str] = typer.Option(None, "--workspace", help="Workspace of the scheduled runs (default $DRIFTNAV_HOME of this process, else ./driftnav-data)."),
) -> None:
    """Serve the deployments: daily and assimilate on cron schedules in the region's time zone,
    mission manual (needs a Prefect server)."""
    from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

    region_path, cfg = args.region_config(region)
    timezone = timezone or cfg.timezone
    try:
        ZoneInfo(timezone)
    except (ZoneInfoNotFoundError, ValueError):
        raise typer.BadParameter(f"unknown time zone {timezone!r} (e.g. America/Los_Angeles, UTC)",
                                 param_hint="--timezone") from None
    from prefect.schedules import Cron

    schedules = {}
    for flag, expr in (("--cron", cron), ("--assimilate-cron", assimilate_cron)):
        try:
            schedules[flag] = Cron(expr, timezone=timezone)
        except ValueError as exc:
            raise typer.BadParameter(f"{expr!r} is not a cron expression ({str(exc).splitlines()[0]})",
                                     param_hint=flag) from None
    ok, why = prefect_server_reachable()
    if not ok:
        typer.echo(f"No Prefect server reachable: {why}.\n"
                   "Schedules only fire with a server. Start one and point driftnav at it:\n"
                   "  prefect server start            # in another terminal\n"
                   "  export PREFECT_API_URL=http://127.0.0.1:4200/api && driftnav serve", err=True)
        raise typer.Exit(2)
    from flows.serving import serve_deployments

    _start_flows(solves=False)
    serve_deployments(schedules["--cron"], schedules["--assimilate-cron"],
                      region=region, workspace=args.workspace_root(workspace))


@app.command()
def demo(
    workspace: Optional[str] = typer.Option(None, "--workspace", "--out", help=WORKSPACE_HELP),
    resolution: Optional[float] = typer.Option(None, help="Grid cell size in metres, > 0 (default from the config)."),
    phases: Optional[int] = typer.Option(None, help=PHASES_HELP),
    clock_windows: Optional[int] = typer.Option(None, help=CLOCK_HELP),
) -> None:
    """Run daily on the embedded Walnut Grove scenario for a fixed date and say where the results are."""
    if phases is not None and clock_windows is not None:
        raise typer.BadParameter("give --phases or --clock-windows, not both", param_hint="--clock-windows")
    params = dict(workspace=args.workspace_root(workspace), date=DEMO_DATE,
                  n_phases=args.at_least_one(phases, "--phases"),
                  clock_windows=args.at_least_one(clock_windows, "--clock-windows"),
                  resolution=args.positive(resolution, "--resolution", "m"))
    _writable(workspace)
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
    print(result["deploy"]["line"])


_RST_LITERAL = re.compile(r"``(.+?)``", re.S)


def plain_help(command) -> None:
    """Help texts without RST markup: ``x`` (the docstrings' literal) shows as x; a command's
    line in its group's list is the first paragraph of its docstring as one line (rich markup
    keeps the docstring's hard line breaks, which cut its sentences mid-way). Walks the whole
    command tree, mounted groups included."""
    if not getattr(command, "short_help", None) and isinstance(getattr(command, "help", None), str):
        command.short_help = " ".join(inspect.cleandoc(command.help).split("\n\n")[0].split())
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
