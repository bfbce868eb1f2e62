"""The scheduled daily flow: pull today's forecast, choose tide phases, rasterise the layers,
solve every (tide phase x path variant) policy in parallel, write and register them.

Stages after ``solve`` (deploy to the gateway) and before the next day's pull (assimilation of
returned logs) slot in through ``flows.policies.build_policies`` and the ``forecast_url``
parameter, which accepts an analysis file as the source.
"""

from __future__ import annotations

import logging
import os
import time
from contextlib import contextmanager
from datetime import datetime

from prefect import flow
from prefect.artifacts import create_markdown_artifact

from flows.policies import build_policies
from flows.workspace import Workspace
from flows.zombies import guarded_run
from tasks.lineage import register_policies
from tasks.report import policy_rows, summary_markdown


def default_region_path() -> str:
    from tasks.ingest.region import default_region_path as _default

    return str(_default())


def today_in(tz: str) -> str:
    from zoneinfo import ZoneInfo

    return datetime.now(ZoneInfo(tz)).date().isoformat()


# A worker in this process samples every thread's stack (profiler, 10 ms) and the GIL (1 ms);
# both take the GIL from the solver threads between kernel calls and cost ~35 % of the solve time
# here (benchmarks/daily.py). An operator's thread cluster does not need them. Applied only while
# a run's local cluster exists (``thread_cluster_settings``), never to the host process at large.
THREAD_CLUSTER_CONFIG = {"distributed.worker.profile.enabled": False,
                         "distributed.admin.system-monitor.gil.enabled": False,
                         "distributed.admin.tick.interval": "500ms",
                         "distributed.worker.memory.monitor-interval": "1s"}
QUIET_LOGGERS = ("distributed", "distributed.scheduler", "distributed.worker", "distributed.core")


@contextmanager
def thread_cluster_settings():
    """THREAD_CLUSTER_CONFIG and WARNING level on the distributed loggers for the duration of one
    run, restored afterwards (a host program's own dask settings and logging stay as they were).
    distributed is imported first: it adds its defaults to dask's config on import, and a
    ``dask.config.set`` context entered before that would remove them again on exit."""
    import dask
    import distributed  # noqa: F401

    loggers = [logging.getLogger(name) for name in QUIET_LOGGERS]
    levels = [lg.level for lg in loggers]
    try:
        for lg in loggers:
            lg.setLevel(logging.WARNING)
        with dask.config.set(THREAD_CLUSTER_CONFIG):
            yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def make_task_runner(dask_address: str | None = None, workers: int | None = None):
    """DaskTaskRunner: a local cluster of *threads* by default (numba kernels release the GIL,
    and thread workers share the flow's Prefect server instead of starting one each), or an
    existing dask.distributed scheduler at ``dask_address`` (its workers need PREFECT_API_URL
    set and the same filesystem paths). Run the flow inside ``thread_cluster_settings``."""
    from prefect_dask import DaskTaskRunner

    address = dask_address or os.environ.get("DRIFTNAV_DASK_ADDRESS")
    if address:
        return DaskTaskRunner(address=address)
    # Threads x workers <= cores: each solve task runs the serial kernel (parallel=False, one
    # thread; the prange kernels of concurrent tasks would oversubscribe the cores and collapse,
    # tasks/solve/threads.py), so the pool gets at most one worker per usable core.
    from tasks.solve.threads import pool_workers

    n = pool_workers(workers or int(os.environ.get("DRIFTNAV_WORKERS", 0)) or None)
    return DaskTaskRunner(cluster_kwargs={"n_workers": 1, "threads_per_worker": n, "processes": False,
                                          "dashboard_address": None})


@flow(name="daily", log_prints=True)
def daily(
    region: str | None = None,
    date: str | None = None,
    n_phases: int | None = None,
    resolution: float | None = None,
    variants: list[str] | None = None,
    thresholds: dict | None = None,
    out: str | None = None,
    forecast_url: str | None = None,
    progress: bool | None = None,
    allow_partial: bool | None = None,
    assimilate: bool | None = None,
) -> dict:
    """Daily policies for ``region`` (config path; default the embedded Walnut Grove) on ``date``
    (YYYY-MM-DD, the region's local day; default today). ``resolution`` metres, ``thresholds``
    overrides of PolicyParams (seconds, m/s); ``allow_partial``: a forecast covering part of the
    day builds the phases it covers (default: the config's ``forecast.allow_partial_day``, strict).
    Returns ids and paths of what it registered."""
    from catalog import Catalog
    from flows.arguments import check_flow_params

    t_start = time.perf_counter()
    date, region_path, cfg = check_flow_params(date=date, region=region, n_phases=n_phases, resolution=resolution,
                                               variants=variants, out=out)
    date = date or today_in(cfg.timezone)
    ws = Workspace.at(out)
    with guarded_run(ws, "daily") as run_id:
        built = build_policies(region_path=region_path, date=date, ws=ws, variants=variants, n_phases=n_phases,
                               resolution=resolution, thresholds=thresholds, forecast_url=forecast_url,
                               progress=progress, allow_partial=allow_partial, assimilate=assimilate)
        t0 = time.perf_counter()
        ids = register_policies(Catalog(ws.catalog_root), built, flow_run_id=run_id)
        built["timings"]["register"] = time.perf_counter() - t0
        from flows.deploy_steps import deploy_stage  # the fleet link: skipped without a gateway
        built["deploy"] = deploy_stage(date, [p["path"] for p in built["policies"]], region_path, out)
    rows = policy_rows(built["policies"], built["inputs"]["phases"])
    built["timings"]["total"] = time.perf_counter() - t_start
    from tasks.report import experiment_figures_markdown  # the experiments' figures, if run in this workspace

    from pathlib import Path

    exp_figs = sorted((Path(ws.root) / "experiments" / "figures").glob("*.png"))
    create_markdown_artifact(markdown=summary_markdown(f"daily policies {date}", built, rows)
                             + experiment_figures_markdown(exp_figs),
                             key="daily-summary", description=f"daily policies {built['region_id']} {date}")
    return {"region_id": built["region_id"], "date": date, "workspace": str(ws.root),
            "catalog": ws.catalog_root, "ids": ids, "rows": rows, "timings": built["timings"],
            "inputs": built["inputs"]["inputs_path"], "forecast": built["forecast"],
            "warnings": built["inputs"].get("warnings", [])}


def run_daily(*, dask_address: str | None = None, workers: int | None = None, **params) -> dict:
    """Run ``daily`` on a local thread cluster or an existing dask scheduler."""
    with thread_cluster_settings():
        return daily.with_options(task_runner=make_task_runner(dask_address, workers))(**params)
