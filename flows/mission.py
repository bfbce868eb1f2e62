"""The manual mission flow: build (or reuse) exactly the policies a mission needs — its path
variants x the day's tide phases — and register the mission and its assignment in the catalog."""

from __future__ import annotations

import time
from pathlib import Path

from prefect import flow
from prefect.artifacts import create_markdown_artifact

from flows import params as P
from flows.arguments import check_flow_params
from flows.daily import DEPLOY_KEYS, make_task_runner, run_markdown, thread_cluster_settings
from flows.deploy_steps import deploy_stage, today_in
from flows.policies import build_policies
from flows.settings import Settings
from flows.workspace import Workspace
from flows.zombies import guarded_run
from tasks.deploy.reach import check_reach_bounds
from tasks.lineage import register_mission, register_policies
from tasks.mission import Mission, load_mission, parse_assignments
from tasks.report import policy_rows


def resolve_mission(name: str, region: str | None, date: str | None, assignments: dict | None) -> Mission:
    """A mission from explicit assignments, else from a file / embedded mission called ``name``;
    ``region`` and ``date`` given here override the file's."""
    if assignments:
        return Mission(name=name, region_path=region, date=date, assignment=parse_assignments(assignments))
    m = load_mission(name)
    return Mission(name=m.name, region_path=region or m.region_path, date=date or m.date, assignment=m.assignment,
                   reaches=m.reaches)


@flow(name="mission", log_prints=True)
def mission(
    name: P.MissionName,
    region: P.Region = None,
    date: P.Date = None,
    assignments: P.Assignments = None,
    n_phases: P.Phases = None,
    resolution: P.Resolution = None,
    workspace: P.Workspace = None,
    forecast_url: P.ForecastUrl = None,
    progress: P.Progress = None,
    deploy: P.Deploy = None,
    clock_windows: P.ClockWindows = None,
    out: P.OutAlias = None,
) -> dict:
    """Mission ``name`` (an embedded mission, a YAML path, or a new name with ``assignments``
    such as ``{"east": 10, "west": 20}``) on ``date`` (YYYY-MM-DD, region's local day; None:
    the mission file's, else today): its policies, its record, the deploy (or why not)."""
    t_start = time.perf_counter()
    workspace = workspace or out
    settings = Settings.from_env()
    m = resolve_mission(name, region, date, assignments)
    day, region_path, cfg = check_flow_params(date=m.date, region=m.region_path, n_phases=n_phases,
                                              resolution=resolution, variants=m.variants, workspace=workspace,
                                              clock_windows=clock_windows)
    check_reach_bounds(m.reaches, cfg)
    day = day or today_in(cfg.timezone)
    ws = Workspace.at(workspace, settings=settings)
    with guarded_run(ws, "mission") as run_id:
        built = build_policies(region=cfg, region_path=region_path, date=day, ws=ws, variants=m.variants,
                               n_phases=clock_windows, phase_count=n_phases, resolution=resolution,
                               thresholds=None, forecast_url=forecast_url, progress=progress)
        from catalog import Catalog  # DuckDB: loaded once the policies exist

        cat = Catalog(ws.catalog_root)
        ids = register_policies(cat, built, flow_run_id=run_id)
        record = Path(ws.run_dir(cfg.region_id, day)) / "missions" / f"{m.name}.json"
        mission_id, policies = register_mission(cat, m, record, built, ids, date=day, flow_run_id=run_id)
        built["deploy"] = deploy_stage(day, [p["path"] for p in built["policies"]], cfg, ws, settings,
                                       mission=m.name, assignment=m.assignment, reaches=m.reaches, deploy=deploy,
                                       policy_ids=[p["policy"] for p in ids["policies"]], flow_run_id=run_id)
    rows = policy_rows(built["policies"], built["inputs"]["phases"])
    built["timings"]["total"] = time.perf_counter() - t_start
    counts = ", ".join(f"{n} drifters {v}" for v, n in m.counts().items())
    create_markdown_artifact(markdown=run_markdown(f"mission {m.name} ({counts})", built, rows, built["deploy"]),
                             key="mission-summary", description=f"mission {m.name} {day}")
    warnings = list(built["inputs"].get("warnings", []))
    if built["deploy"].get("warning"):
        warnings.append(built["deploy"]["warning"])
    return {"mission": m.name, "mission_id": mission_id, "date": day, "counts": m.counts(),
            "assignment": m.assignment, "policies": policies, "record": str(record),
            "workspace": str(ws.root), "catalog": ws.catalog_root, "rows": rows, "timings": built["timings"],
            "deploy": {k: v for k, v in built["deploy"].items() if k in DEPLOY_KEYS},
            "warnings": warnings}


def run_mission(*, dask_address: str | None = None, workers: int | None = None, **params) -> dict:
    """Run ``mission`` on a local thread cluster or an existing dask scheduler."""
    with thread_cluster_settings():
        return mission.with_options(task_runner=make_task_runner(dask_address, workers))(**params)
