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
from datetime import datetime

from prefect import flow
from prefect.artifacts import create_markdown_artifact
from prefect.runtime import flow_run

from flows.policies import build_policies
from flows.register import register_policies
from flows.workspace import Workspace


def default_region_path() -> str:
    from tasks.ingest.region import default_region_path as _default

    return str(_default())


def today_in(tz: str) -> str:
    from zoneinfo import ZoneInfo

    return datetime.now(ZoneInfo(tz)).date().isoformat()


def make_task_runner(dask_address: str | None = None, workers: int | None = None):
    """DaskTaskRunner: a local cluster of *threads* by default (numba kernels release the GIL,
    and thread workers share the flow's Prefect server instead of starting one each), or an
    existing dask.distributed scheduler at ``dask_address`` (its workers need PREFECT_API_URL
    set and the same filesystem paths)."""
    from prefect_dask import DaskTaskRunner

    for name in ("distributed", "distributed.scheduler", "distributed.worker", "distributed.core"):
        logging.getLogger(name).setLevel(logging.WARNING)
    address = dask_address or os.environ.get("DRIFTNAV_DASK_ADDRESS")
    if address:
        return DaskTaskRunner(address=address)
    # A worker in this process samples every thread's stack (profiler, 10 ms) and the GIL
    # (1 ms); both take the GIL from the solver threads between kernel calls and cost ~35 % of
    # the solve time here (benchmarks/daily.py). An operator's thread cluster does not need them.
    import dask

    dask.config.set({"distributed.worker.profile.enabled": False,
                     "distributed.admin.system-monitor.gil.enabled": False,
                     "distributed.admin.tick.interval": "500ms",
                     "distributed.worker.memory.monitor-interval": "1s"})
    n = workers or int(os.environ.get("DRIFTNAV_WORKERS", 0)) or os.cpu_count() or 1
    return DaskTaskRunner(cluster_kwargs={"n_workers": 1, "threads_per_worker": n, "processes": False,
                                          "dashboard_address": None})


def summary_markdown(title: str, built: dict, rows: list[dict]) -> str:
    t = built["timings"]
    lines = [f"# {title}", "",
             f"Region **{built['region_id']}**, day **{built['date']}**, forecast `{built['forecast']['source']}` "
             f"(sha256 `{built['forecast']['sha256'][:12]}`).", "",
             "| variant | phase | valid from (UTC) | cached | solve s | danger % | target % | reach centre % |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['variant']} | {r['phase']} | {r['valid_from'][:16]} | {'yes' if r['cached'] else 'no'} | "
                     f"{r['seconds']:.1f} | {100 * r['danger_frac']:.1f} | {100 * r['target_frac']:.1f} | "
                     f"{100 * r['reach_center_frac']:.1f} |")
    lines += ["", "Stage wall times (s): " + ", ".join(f"{k} {v:.1f}" for k, v in t.items()), "",
              "Plots: " + ", ".join(f"`{r['figure']}`" for r in rows[:4]) + (" ..." if len(rows) > 4 else "")]
    return "\n".join(lines)


def summary_rows(built: dict) -> list[dict]:
    from tasks.solve.policy import read_policy
    from tasks.solve.summary import policy_summary

    by_phase = {p["name"]: p for p in built["inputs"]["phases"]}
    rows = []
    for r in built["policies"]:
        s = policy_summary(read_policy(r["path"]))
        rows.append({**r, **s, "valid_from": by_phase[r["phase"]]["valid_from"],
                     "valid_to": by_phase[r["phase"]]["valid_to"]})
    return rows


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
) -> dict:
    """Daily policies for ``region`` (config path; default the embedded Walnut Grove) on ``date``
    (YYYY-MM-DD, the region's local day; default today). ``resolution`` metres, ``thresholds``
    overrides of PolicyParams (seconds, m/s). Returns ids and paths of what it registered."""
    from catalog import Catalog
    from tasks.ingest.region import RegionConfig

    t_start = time.perf_counter()
    region_path = region or default_region_path()
    cfg = RegionConfig.load(region_path)
    date = date or today_in(cfg.timezone)
    ws = Workspace.at(out)
    built = build_policies(region_path=region_path, date=date, ws=ws, variants=variants, n_phases=n_phases,
                           resolution=resolution, thresholds=thresholds, forecast_url=forecast_url,
                           progress=progress)
    t0 = time.perf_counter()
    ids = register_policies(Catalog(ws.catalog_root), built, flow_run_id=str(flow_run.id or ""))
    built["timings"]["register"] = time.perf_counter() - t0
    rows = summary_rows(built)
    built["timings"]["total"] = time.perf_counter() - t_start
    create_markdown_artifact(markdown=summary_markdown(f"daily policies {date}", built, rows),
                             key="daily-summary", description=f"daily policies {built['region_id']} {date}")
    return {"region_id": built["region_id"], "date": date, "workspace": str(ws.root),
            "catalog": ws.catalog_root, "ids": ids, "rows": rows, "timings": built["timings"],
            "inputs": built["inputs"]["inputs_path"], "forecast": built["forecast"]}


def run_daily(*, dask_address: str | None = None, workers: int | None = None, **params) -> dict:
    """Run ``daily`` on a local thread cluster or an existing dask scheduler."""
    return daily.with_options(task_runner=make_task_runner(dask_address, workers))(**params)
