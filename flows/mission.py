"""The manual mission flow: build (or reuse) exactly the policies a mission needs — its path
variants x the day's tide phases — and register the mission and its assignment in the catalog."""

from __future__ import annotations

import time
from pathlib import Path

from prefect import flow
from prefect.artifacts import create_markdown_artifact

from flows.daily import make_task_runner, thread_cluster_settings, today_in
from flows.policies import build_policies
from flows.workspace import Workspace
from flows.zombies import guarded_run
from catalog.atomic import atomic_output
from tasks.lineage import code_version, register_policies
from tasks.mission import Mission, load_mission, parse_assignments
from tasks.report import policy_rows, summary_markdown


def resolve_mission(name: str, region: str | None, date: str | None, assignments: dict | None) -> Mission:
    """A mission from explicit assignments, else from a file / embedded mission called ``name``;
    ``region`` and ``date`` given here override the file's."""
    if assignments:
        return Mission(name=name, region_path=region, date=date, assignment=parse_assignments(assignments))
    m = load_mission(name)
    return Mission(name=m.name, region_path=region or m.region_path, date=date or m.date, assignment=m.assignment)


@flow(name="mission", log_prints=True)
def mission(
    name: str,
    region: str | None = None,
    date: str | None = None,
    assignments: dict | None = None,
    n_phases: int | None = None,
    resolution: float | None = None,
    out: str | None = None,
    forecast_url: str | None = None,
    progress: bool | None = None,
) -> dict:
    """Mission ``name`` (an embedded mission, a YAML path, or a new name with ``assignments``
    such as ``{"east": 10, "west": 20}``) on ``date`` (YYYY-MM-DD, region's local day)."""
    from catalog import Catalog
    from flows.arguments import check_flow_params

    t_start = time.perf_counter()
    m = resolve_mission(name, region, date, assignments)
    day, region_path, cfg = check_flow_params(date=m.date, region=m.region_path, n_phases=n_phases,
                                              resolution=resolution, variants=m.variants, out=out)
    day = day or today_in(cfg.timezone)
    ws = Workspace.at(out)
    with guarded_run(ws, "mission") as run_id:
        built = build_policies(region_path=region_path, date=day, ws=ws, variants=m.variants, n_phases=n_phases,
                               resolution=resolution, thresholds=None, forecast_url=forecast_url,
                               progress=progress)
        cat = Catalog(ws.catalog_root)
        ids = register_policies(cat, built, flow_run_id=run_id)
        policies: dict = {}
        for p in ids["policies"]:
            policies.setdefault(p["variant"], {})[p["phase"]] = p["policy"]
        record = Path(ws.run_dir(cfg.region_id, day)) / "missions" / f"{m.name}.json"
        with atomic_output(record, ".json.part") as tmp:
            Path(tmp).write_text(m.to_json(policies))
        phases = built["inputs"]["phases"]
        mission_id = cat.register(str(record), "mission", region=cfg.region_id, crs=built["inputs"]["crs"],
                                  bbox=tuple(built["inputs"]["bbox"]), time_start=phases[0]["valid_from"],
                                  time_end=phases[-1]["valid_to"], mission=m.name, flow_run_id=run_id,
                                  code_version=code_version(), properties={"counts": m.counts(), "date": day},
                                  derived_from=[p["policy"] for p in ids["policies"]])
        from flows.deploy_steps import deploy_stage  # the fleet link: skipped without a gateway
        built["deploy"] = deploy_stage(day, [p["path"] for p in built["policies"]], region_path, out, m.name, m.assignment)
    rows = policy_rows(built["policies"], built["inputs"]["phases"])
    built["timings"]["total"] = time.perf_counter() - t_start
    counts = ", ".join(f"{n} drifters {v}" for v, n in m.counts().items())
    create_markdown_artifact(markdown=summary_markdown(f"mission {m.name} ({counts})", built, rows),
                             key="mission-summary", description=f"mission {m.name} {day}")
    return {"mission": m.name, "mission_id": mission_id, "date": day, "counts": m.counts(),
            "assignment": m.assignment, "policies": policies, "record": str(record),
            "workspace": str(ws.root), "catalog": ws.catalog_root, "rows": rows, "timings": built["timings"],
            "warnings": built["inputs"].get("warnings", [])}


def run_mission(*, dask_address: str | None = None, workers: int | None = None, **params) -> dict:
    """Run ``mission`` on a local thread cluster or an existing dask scheduler."""
    with thread_cluster_settings():
        return mission.with_options(task_runner=make_task_runner(dask_address, workers))(**params)
