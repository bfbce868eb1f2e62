"""The scheduled daily flow: pull today's forecast, choose tide phases, rasterise the layers,
solve every (tide phase x path variant) policy in parallel, write and register them.

Stages after ``solve`` (deploy to the gateway) and before the next day's pull (assimilation of
returned logs) slot in through ``flows.policies.build_policies`` and the ``forecast_url``
parameter, which accepts an analysis file as the source.
"""

from __future__ import annotations

import logging
import time
from contextlib import contextmanager

from prefect import flow
from prefect.artifacts import create_markdown_artifact

from flows import params as P
from flows.arguments import check_flow_params
from flows.deploy_steps import NO_DEPLOY_NOTE, deploy_line, deploy_stage, today_in
from flows.policies import build_policies
from flows.settings import Settings
from flows.workspace import Workspace
from flows.zombies import guarded_run
from tasks.lineage import register_policies
from tasks.report import experiment_figures_markdown, policy_rows, summary_markdown

__all__ = ["daily", "run_daily", "today_in", "make_task_runner", "thread_cluster_settings", "run_markdown",
           "tiled_deploy", "TILED_DEPLOY_NOTE", "DEPLOY_KEYS"]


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


def make_task_runner(dask_address: str | None = None, workers: int | None = None,
                     settings: Settings | None = None):
    """DaskTaskRunner: a local cluster of *threads* by default (numba kernels release the GIL,
    and thread workers share the flow's Prefect server instead of starting one each), or an
    existing dask.distributed scheduler at ``dask_address`` (default ``$DRIFTNAV_DASK_ADDRESS``;
    its workers need PREFECT_API_URL set and the same filesystem paths). Run the flow inside
    ``thread_cluster_settings``."""
    from prefect_dask import DaskTaskRunner

    s = settings or Settings.from_env()
    address = dask_address or s.dask_address
    if address:
        return DaskTaskRunner(address=address)
    # Threads x workers <= cores: each solve task runs the serial kernel (parallel=False, one
    # thread; the prange kernels of concurrent tasks would oversubscribe the cores and collapse,
    # tasks/solve/threads.py), so the pool gets at most one worker per usable core.
    from tasks.solve.threads import pool_workers

    n = pool_workers(workers or s.workers)
    return DaskTaskRunner(cluster_kwargs={"n_workers": 1, "threads_per_worker": n, "processes": False,
                                          "dashboard_address": None})


TILED_DEPLOY_NOTE = ("deploy skipped: {region} is solved in tiles, whose policies go to the drifters only as "
                     "the reach files of a mission (`driftnav mission` with reaches:); a daily run has none")


def tiled_deploy(cfg, deploy: bool | None) -> dict:
    """The deploy result of a daily run on the tiled path: nothing is published (a network's
    whole policies are no drifter's file; a mission's reaches are), said in one ``deploy
    skipped:`` line whether or not a gateway is configured (``--no-deploy`` says its own)."""
    res = {"skipped": NO_DEPLOY_NOTE if deploy is False else TILED_DEPLOY_NOTE.format(region=cfg.region_id),
           "warning": None}
    res["line"] = deploy_line(res)
    return res


DEPLOY_KEYS = ("line", "skipped", "warning", "deployment", "set", "version", "default_variant", "reaches")


def run_markdown(title: str, built: dict, rows: list[dict], deploy: dict) -> str:
    """The run's summary artifact: the policy summary with the deploy line (and a past day's
    warning) right under the title, where an operator looks first."""
    md = summary_markdown(title, built, rows)
    head, _, rest = md.partition("\n\n")
    note = f"**Deploy:** `{deploy['line']}`"
    if deploy.get("warning"):
        note += f"  \n**Warning:** {deploy['warning']}"
    return f"{head}\n\n{note}\n\n{rest}"


@flow(name="daily", log_prints=True)
def daily(
    region: P.Region = None,
    date: P.Date = None,
    n_phases: P.Phases = None,
    resolution: P.Resolution = None,
    variants: P.Variants = None,
    thresholds: P.Thresholds = None,
    workspace: P.Workspace = None,
    forecast_url: P.ForecastUrl = None,
    progress: P.Progress = None,
    allow_partial: P.AllowPartial = None,
    assimilate: P.Assimilate = None,
    deploy: P.Deploy = None,
    clock_windows: P.ClockWindows = None,
    out: P.OutAlias = None,
    tiled: P.Tiled = None,
) -> dict:
    """Daily policies for ``region`` on ``date`` (the region's local day; None = today):
    pull, ingest, solve every (tide phase x path variant), register, deploy (or say why not).
    ``resolution`` metres, ``thresholds`` overrides of PolicyParams (seconds, m/s). The region
    config is loaded once here and handed to every stage. Returns ids and paths of what it
    registered and the deploy line. ``tiled`` (None: the region config's ``policy.tiles``): the
    policies in water-only tiles over dask.distributed (flows.policies.build_tiled), deployed
    only through a mission's reaches (:func:`tiled_deploy`)."""
    t_start = time.perf_counter()
    workspace = workspace or out
    settings = Settings.from_env()
    date, region_path, cfg = check_flow_params(date=date, region=region, n_phases=n_phases, resolution=resolution,
                                               variants=variants, workspace=workspace, clock_windows=clock_windows)
    date = date or today_in(cfg.timezone)
    ws = Workspace.at(workspace, settings=settings)
    with guarded_run(ws, "daily") as run_id:
        built = build_policies(region=cfg, region_path=region_path, date=date, ws=ws, variants=variants,
                               n_phases=clock_windows, phase_count=n_phases, resolution=resolution,
                               thresholds=thresholds, forecast_url=forecast_url, progress=progress,
                               allow_partial=allow_partial, assimilate=assimilate, tiled=tiled)
        t0 = time.perf_counter()
        from catalog import Catalog  # DuckDB: loaded once the policies exist

        ids = register_policies(Catalog(ws.catalog_root), built, flow_run_id=run_id)
        built["timings"]["register"] = time.perf_counter() - t0
        if built.get("tiled"):
            built["deploy"] = tiled_deploy(cfg, deploy)
        else:
            built["deploy"] = deploy_stage(date, [p["path"] for p in built["policies"]], cfg, ws, settings,
                                           deploy=deploy, policy_ids=[p["policy"] for p in ids["policies"]],
                                           flow_run_id=run_id)
    rows = policy_rows(built["policies"], built["inputs"]["phases"])
    built["timings"]["total"] = time.perf_counter() - t_start
    exp_figs = sorted((ws.experiments_dir() / "figures").glob("*.png"))
    create_markdown_artifact(markdown=run_markdown(f"daily policies {date}", built, rows, built["deploy"])
                             + experiment_figures_markdown(exp_figs),
                             key="daily-summary", description=f"daily policies {built['region_id']} {date}")
    warnings = list(built["inputs"].get("warnings", []))
    if built["deploy"].get("warning"):
        warnings.append(built["deploy"]["warning"])
    return {"region_id": built["region_id"], "date": date, "workspace": str(ws.root),
            "catalog": ws.catalog_root, "ids": ids, "rows": rows, "timings": built["timings"],
            "inputs": built["inputs"]["inputs_path"], "forecast": built["forecast"],
            "deploy": {k: v for k, v in built["deploy"].items() if k in DEPLOY_KEYS},
            "warnings": warnings, "tiled": bool(built.get("tiled"))}


def run_daily(*, dask_address: str | None = None, workers: int | None = None, **params) -> dict:
    """Run ``daily`` on a local thread cluster or an existing dask scheduler."""
    with thread_cluster_settings():
        return daily.with_options(task_runner=make_task_runner(dask_address, workers))(**params)
