"""The ``assimilate`` flow, the feedback loop's scheduled half: collect the day's logs from the
gateway (exactly once), then assimilate the day (fixes -> QC -> passive velocities -> analysis;
``tasks.assimilate.pipeline.assimilate_day``, docs/assimilation.md), and say in its summary
artifact what was collected, what the gate decided and which analysis tomorrow's daily run
will use. ``driftnav serve`` schedules it after the day's missions, in the region's time zone.

The region config is loaded, and its grids and the day's tide phases built, once here; the
stages get the objects. The forecast (background) is the one the daily run of that day used:
pulled or generated the same way (``tasks.ingest.stage.obtain_forecast``) unless a file is given.
"""

from __future__ import annotations

from datetime import date as Date, timedelta

from prefect import flow, task
from prefect.artifacts import create_markdown_artifact
from prefect.cache_policies import NO_CACHE
from prefect.runtime import flow_run

from flows import params as P
from flows.arguments import as_value_error, iso_date, region_config
from flows.deploy_steps import collect_logs, today_in
from flows.settings import Settings
from flows.workspace import Workspace
from tasks.assimilate.feedback import day_gate, latest_analysis, model_grid_of
from tasks.assimilate.pipeline import assimilate_day, day_phases
from tasks.deploy.target import DeployConfigError
from tasks.ingest.region import region_grid
from tasks.ingest.stage import obtain_forecast

COLLECT_SKIP_NOTE = "collect skipped: no gateway configured (set DRIFTNAV_GATEWAY_URL); the catalog's chunks are used"


@task(name="collect", cache_policy=NO_CACHE)
def collect_task(region, ws: Workspace, settings: Settings, collect: bool | None) -> dict:
    """New log chunks from the gateway into the catalog, or why not: ``{"line": ...}`` plus the
    counts (``tasks.assimilate.collect.CollectResult``)."""
    if collect is False:
        return {"line": "collect skipped: collect=false", "skipped": True}
    if settings.gateway() is None:
        if collect:
            raise DeployConfigError("collect=true but no gateway configured: set DRIFTNAV_GATEWAY_URL")
        return {"line": COLLECT_SKIP_NOTE, "skipped": True}
    res = collect_logs(region=region, out=str(ws.root), catalog=ws.catalog_root, settings=settings)
    return {"line": res.line(), "skipped": False, "chunks": res.chunks, "fixes": res.fixes,
            "log_chunk_ids": res.log_chunk_ids}


@task(name="assimilate-day", cache_policy=NO_CACHE)
def assimilate_task(region, date: str, catalog_root: str, out_dir: str, forecast_path: str,
                    logs: list[str] | None, known_drifters: list[str] | None, flow_run_id: str,
                    grid, model_grid, phases: list[dict]) -> dict:
    """Steps 1-5 of the day on the flow's loaded region, grids and phases (a summary dict out)."""
    return assimilate_day(region_path=region, date=date, catalog_root=catalog_root, out_dir=out_dir,
                          forecast_path=forecast_path, logs=logs, known_drifters=known_drifters,
                          flow_run_id=flow_run_id, grid=grid, model_grid=model_grid, phases=phases)


@task(name="pull-forecast-for-analysis", cache_policy=NO_CACHE)
def forecast_task(region, date: str, forecast_url: str | None, cache_dir: str) -> dict:
    return obtain_forecast(region, date, forecast_url, cache_dir)


def summary_markdown(r: dict) -> str:
    """The run's artifact: collected, QC of the day, the gate's decision, tomorrow's analysis."""
    a = r["analysis"]
    flags = ", ".join(f"{k}: {v}" for k, v in r["qc"]["flags"].items()) or "none"
    return "\n".join([
        f"# assimilate {r['region_id']} {r['date']}", "",
        f"**Collected:** `{r['collect']['line']}`", "",
        f"**Fixes of the day:** {r['fixes_of_day']} (QC flags of the day's fixes: {flags}); "
        f"quarantined lines {r['quarantined']}; passive velocities {r['velocities']}, superobservations {r['superobs']}.",
        "", f"**Analysis:** `{r['ids']['analysis']}`, {a.get('n_obs_used', 0)} observations.", "",
        f"**Gate:** {r['gate']['reason']}", "",
        f"**Tomorrow ({r['tomorrow']['date']}) uses:** {r['tomorrow']['line']}", ""])


@flow(name="assimilate", log_prints=True)
def assimilate(region: P.Region = None, date: P.Date = None, workspace: P.Workspace = None,
               logs: P.Logs = None, forecast: P.Forecast = None, forecast_url: P.ForecastUrl = None,
               known_drifters: P.Drifters = None, collect: P.Collect = None, out: P.OutAlias = None) -> dict:
    """Collect (when a gateway is configured), then assimilate the passive drift of local day
    ``date`` (YYYY-MM-DD; None = today in the region's time zone) in ``region``. A day without
    fixes fails in one line with nothing registered. Returns counts, ids, the gate's decision
    and the analysis tomorrow's run will use."""
    settings = Settings.from_env()
    workspace = workspace or out
    with as_value_error():
        date = iso_date(date, "date")
        region_path, cfg = region_config(region, "region")
    date = date or today_in(cfg.timezone)
    ws = Workspace.at(workspace, settings=settings)
    ws.check_writable()
    collected = collect_task(cfg, ws, settings, collect) if logs is None else {
        "line": "collect skipped: logs given", "skipped": True}
    grid, model_grid, phases = region_grid(cfg), model_grid_of(cfg), day_phases(cfg, date)
    fc = forecast or forecast_task(cfg, date, forecast_url, str(ws.cache_dir))["path"]
    out_dir = ws.run_dir(cfg.region_id, date) / "assimilation"
    result = assimilate_task(cfg, date, ws.catalog_root, str(out_dir), str(fc), logs, known_drifters,
                             str(flow_run.id or ""), grid, model_grid, phases)
    result["catalog"] = ws.catalog_root
    result["collect"] = collected
    result["gate"] = day_gate(result["analysis"].get("n_obs_used", 0), result.get("analysis_path"))
    tomorrow = (Date.fromisoformat(date) + timedelta(days=1)).isoformat()
    row = latest_analysis(ws.catalog_root, cfg.region_id, tomorrow)
    if row is not None and str(row["id"]) == str(result["ids"].get("analysis")) and not result["gate"]["applied"]:
        row = None   # today's analysis, refused by the gate: tomorrow runs on the forecast alone
    result["tomorrow"] = {"date": tomorrow, "analysis": None if row is None else str(row["id"]),
                          "line": ("the forecast alone (no applicable analysis)" if row is None else
                                   f"analysis {row['id']} of {row['_day']} (with --assimilate or forecast.assimilate)")}
    create_markdown_artifact(markdown=summary_markdown(result), key="assimilate-summary",
                             description=f"assimilate {cfg.region_id} {date}")
    return result
