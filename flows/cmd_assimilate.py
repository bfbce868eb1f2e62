"""``driftnav assimilate --date D``: collect (with a gateway), then steps 1-5 of the assimilation
for one day (the ``assimilate`` flow), with a one-screen summary and a last line

``assimilated date=D fixes=N quarantined=Q velocities=V superobs=S analysis=ID``.
"""

from __future__ import annotations

import json
from typing import List, Optional

import typer

from flows import arguments as args
from flows.failures import quiet_prefect_console
from tasks.assimilate.pipeline import log_files

# The CLI imports every command module when it starts (a drifter's install has none of the
# shore's libraries, and `driftnav --help` should not wait for them): what a command needs from
# the stages, Prefect or the gateway is imported inside the command that runs.


def _fail(msg: str, code: int = 1) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code)


def assimilate_cmd(
    date: Optional[str] = typer.Option(None, "--date", help="Operational day YYYY-MM-DD (the region's local day; default today)."),
    region: Optional[str] = typer.Option(None, "--region", help="Region config YAML (default: the embedded Walnut Grove)."),
    logs: Optional[List[str]] = typer.Option(None, "--logs", help="Log file or folder of *.jsonl (repeatable); default: the catalog's collected log chunks."),
    forecast: Optional[str] = typer.Option(None, "--forecast", help="Background forecast file (default: the day's, as the daily run gets it)."),
    forecast_url: Optional[str] = typer.Option(None, "--forecast-url", help="Forecast URL (default from the config)."),
    drifter: Optional[List[str]] = typer.Option(None, "--drifter", help="Known drifter id (repeatable): lines of any other drifter are quarantined."),
    collect: Optional[bool] = typer.Option(None, "--collect/--no-collect", help="Collect the gateway's new log chunks first (default: when DRIFTNAV_GATEWAY_URL is set)."),
    workspace: Optional[str] = typer.Option(None, "--workspace", "--out", help="Workspace (default $DRIFTNAV_HOME or ./driftnav-data); --out is its old name."),
    output_format: str = typer.Option("text", "--format", help="Summary as lines (text) or one JSON object (json)."),
) -> None:
    """Collect, then parse, QC, passive velocities and the analysis of one day; the next
    ``daily --assimilate`` uses it when the gate lets it through. A day without fixes: exit 1,
    nothing registered."""
    date = args.iso_date(date)
    args.workspace_root(workspace)
    if output_format not in ("text", "json"):
        raise typer.BadParameter(f"{output_format!r}: use text or json", param_hint="--format")
    try:
        if logs and not log_files(logs):
            _fail(f"no *.jsonl log files under {list(logs)} (--logs)", 2)
    except ValueError as exc:
        _fail(str(exc), 2)
    from flows.assimilate import assimilate  # imports Prefect's flow machinery: only when run

    quiet_prefect_console(all_records=True)
    try:
        r = assimilate(region=region, date=date, workspace=workspace, logs=logs or None, forecast=forecast,
                       forecast_url=forecast_url, known_drifters=drifter or None, collect=collect)
    except ValueError as exc:
        _fail(" ".join(str(exc).split()))
    if output_format == "json":
        typer.echo(json.dumps(r, indent=2, sort_keys=True, default=str))
        return
    date = r["date"]
    q = ", ".join(f"{k} {v}" for k, v in sorted(r["quarantine_reasons"].items())) or "none"
    flags = ", ".join(f"{k}: {v}" for k, v in r["qc"]["flags"].items())
    p = r["passive"]
    a = r["analysis"]
    typer.echo(f"collected          : {r['collect']['line']}")
    typer.echo(f"logs               : {r['log_chunks']} chunk(s), {r['lines']} lines, {r['fixes']} fixes ({r['fixes_of_day']} on {date})")
    typer.echo(f"quarantined        : {r['quarantined']} ({q})")
    for c in r.get("repeated_chunks", []):
        typer.echo(f"repeated chunk     : {c['file']} = {c['same_as']} (same bytes, {c['lines']} lines parsed once)")
    typer.echo(f"QC flags ({date}): {flags}")
    typer.echo(f"left out of passive: actuated {p['actuated']}, failsafe {p['failsafe']}, guard {p['guard']}, "
               f"qc {p['qc']}, short segments {p['short_segments']} ({p['fixes_in_short_segments']} fixes)")
    banks = ", ".join(f"bank {k}: {a['bank_values_background'][k]:.2f} -> {v:.2f} m2/s"
                      for k, v in (a.get("bank_values_analysis") or {}).items())
    typer.echo(f"analysis           : {a.get('n_obs_used', 0)} observations, {banks or 'no bank values'}")
    typer.echo(f"gate               : {r['gate']['reason']}")
    typer.echo(f"tomorrow uses      : {r['tomorrow']['line']}")
    typer.echo(f"files              : {r['analysis_path']}, {r['trajectories_path']}")
    typer.echo(f"assimilated date={date} fixes={r['fixes_of_day']} quarantined={r['quarantined']} "
               f"velocities={r['velocities']} superobs={r['superobs']} analysis={r['ids']['analysis']}")


def register(app: typer.Typer) -> None:
    app.command("assimilate")(assimilate_cmd)
