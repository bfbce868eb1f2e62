"""The stages that build a set of policies, shared by the ``daily`` and ``mission`` flows:
pull -> ingest -> solve + plot (fan-out over tide phase x path variant), or, on the tiled path
(a network region's ``policy.tiles``, ``--tiled``), pull -> the phase grid's ingest -> the tiled
ingest and solve of every policy over dask.distributed (tasks/solve/tiled_run.py, the sequence
``driftnav tiles solve`` runs; docs/tiles.md).

Runs inside a flow (tasks are submitted to the flow's task runner). Returns only paths and small
dicts. The deploy stage (signed policy files to the gateway) will follow ``solve`` here.
"""

from __future__ import annotations

import time
from dataclasses import replace

from prefect.context import FlowRunContext
from prefect.futures import as_completed

from flows import steps as T
from flows.progress import stage_progress
from flows.workspace import Workspace
from tasks.ingest.region import RegionConfig, TileSettings
from tasks.solve.checks import check_jobs
from tasks.solve.drift import DRIFT_MAP_MIN_SPACING_M
from tasks.solve.jobs import region_drift_settings
from tasks.solve.threads import pool_workers
from tasks.solve.tiled_checks import tiled_run_warnings
from tasks.solve.tiled_run import NO_DRIFT_NOTE, phase_resolution


def policy_params(region: RegionConfig, thresholds: dict | None) -> dict:
    """The region's PolicyParams with CLI/flow overrides (e.g. v_shore_threshold_s) applied."""
    params = region.policy
    if thresholds:
        unknown = set(thresholds) - set(params.to_dict())
        if unknown:
            raise ValueError(f"unknown policy parameter(s) {sorted(unknown)}; known: {sorted(params.to_dict())}")
        params = replace(params, **thresholds)
    return params.to_dict()


def tile_settings(region: RegionConfig, tiled: bool | None) -> TileSettings | None:
    """The tiles the flow solves ``region`` in, or None for whole grids: ``tiled`` (``--tiled``:
    the config's ``policy.tiles``, else the default tiles; ``--no-tiled``: whole) or, when None,
    the config's choice (``policy.tiles`` set: tiled)."""
    if tiled is None:
        return region.tiles
    return (region.tiles or TileSettings()) if tiled else None


def flow_dask() -> tuple[str | None, int]:
    """Where the tiled solve runs: (the scheduler address of the running flow's task runner —
    ``--dask-address`` / ``$DRIFTNAV_DASK_ADDRESS`` — or None, the number of single-threaded
    worker processes of a LocalCluster otherwise: the flow's worker count, ``--workers``)."""
    ctx = FlowRunContext.get()
    runner = getattr(ctx, "task_runner", None)
    threads = (getattr(runner, "cluster_kwargs", None) or {}).get("threads_per_worker")
    return getattr(runner, "address", None), int(threads or pool_workers())


def build_policies(
    *,
    region: RegionConfig | None = None,
    region_path: str,
    date: str,
    ws: Workspace,
    variants: list[str] | None,
    n_phases: int | None,
    resolution: float | None,
    thresholds: dict | None,
    forecast_url: str | None,
    progress: bool | None = None,
    allow_partial: bool | None = None,
    assimilate: bool | None = None,
    phase_count: int | None = None,
    tiled: bool | None = None,
) -> dict:
    """Pull, ingest and solve every (tide phase x path variant) of ``variants`` for one day.
    ``region``: the flow's loaded config (None: loaded from ``region_path``), handed to every
    stage; ``phase_count``: that many tide phases by the config's rule (``--phases``);
    ``n_phases``: that many equal clock windows; ``allow_partial``: build the phases a part-day
    forecast covers (None: the region config's ``forecast.allow_partial_day``). Every policy
    carries the passive drift time ``v_drift`` the drifters' default automaton ("dwell") uses:
    under the forecast flow plus leeway x the region config's ``policy.wind_forecast`` (calm
    when it names none), with the drift margin (:func:`tasks.solve.jobs.region_drift_settings`).
    ``tiled`` (:func:`tile_settings`; None: the region config's ``policy.tiles``): the tiled path
    (:func:`build_tiled`), whose policies carry no ``v_drift``."""
    timings: dict[str, float] = {}
    region = region or RegionConfig.load(region_path)  # fails early, before anything is written
    chosen = list(region.path_variants) if not variants else list(variants)
    unknown = [v for v in chosen if v not in region.path_variants]
    if unknown:
        raise ValueError(f"unknown path variant(s) {unknown} for region {region.region_id!r}; "
                         f"configured: {list(region.path_variants)}")
    params = policy_params(region, thresholds)

    t0 = time.perf_counter()
    forecast = T.pull_forecast.submit(region, date, forecast_url, str(ws.cache_dir), assimilate,
                                      ws.catalog_root).result()
    timings["pull"] = time.perf_counter() - t0

    run_dir = ws.run_dir(region.region_id, date)
    tiles = tile_settings(region, tiled)
    if tiles is not None:
        return build_tiled(region=region, region_path=region_path, date=date, run_dir=run_dir, variants=chosen,
                           params=params, forecast=forecast, tiles=tiles, n_phases=n_phases, resolution=resolution,
                           allow_partial=allow_partial, phase_count=phase_count, timings=timings)
    t0 = time.perf_counter()
    inputs = T.ingest.submit(region, forecast["path"], date, resolution, n_phases, str(run_dir),
                             allow_partial, forecast["sha256"], forecast["source"], phase_count).result()
    timings["ingest"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    jobs = [(p["name"], v) for v in chosen for p in inputs["phases"]]
    spacing = float(region.resolution_m if resolution is None else resolution)
    drift = region_drift_settings(region, spacing)
    if drift is None:
        inputs["warnings"] = list(inputs.get("warnings", [])) + [
            f"policies without the passive drift-time map v_drift: {spacing:g} m cells are finer than "
            f"{DRIFT_MAP_MIN_SPACING_M:g} m, where the map costs more than the solve; the drifters fly "
            "SPEC §6 on them (--resolution 5 or coarser gives them the map)"]
    futures = [T.solve_policy.submit(inputs["inputs_path"], ph, v, params, str(run_dir / "policies"), drift)
               for ph, v in jobs]
    results, errors = [], []
    with stage_progress(f"solve {len(jobs)} policies", len(jobs), enabled=progress) as advance:
        for fut in as_completed(futures):
            try:
                results.append(fut.result())
            except Exception as exc:  # keep the others running; report the first cause below
                errors.append(exc)
            advance()
    if errors:
        raise errors[0]
    timings["solve+plot"] = time.perf_counter() - t0

    order = {job: i for i, job in enumerate(jobs)}
    results.sort(key=lambda r: order[(r["phase"], r["variant"])])
    inputs["warnings"] = list(inputs.get("warnings", [])) + check_jobs(
        inputs["inputs_path"], results, chosen, **region.checks.to_dict())
    return {"region_id": region.region_id, "region_path": region_path, "date": date,
            "forecast": forecast, "inputs": inputs, "policies": results, "params": params,
            "variants": chosen, "timings": timings}


def build_tiled(*, region: RegionConfig, region_path: str, date: str, run_dir, variants: list[str], params: dict,
                forecast: dict, tiles: TileSettings, n_phases, resolution, allow_partial, phase_count,
                timings: dict) -> dict:
    """build_policies' tiled path, after the pull: the tide phases from the whole-grid ingest on
    the phase grid (tasks.solve.tiled_run.phase_resolution: the solve grid up to 1 M cells),
    then the tiles and every policy (``steps.solve_tiled``) over the flow's dask
    (:func:`flow_dask`), under ``<run_dir>/tiled/`` as ``driftnav tiles solve`` writes them.
    ``policies``: one row per policy whose ``path`` is its folder
    ``<...>/policies/<variant>/<phase>/`` (``policy.json`` + tiles); not plotted (a network is
    not one picture: ``driftnav catalog map ID --bbox`` draws a box); ``tiled``: what the
    catalog registration needs (tasks.lineage.register_policies). The run checks are those of
    the whole path (tasks.solve.checks), counted tile by tile (tasks.solve.tiled_checks): the
    lane refusals before the solves, the warnings here."""
    base = run_dir / "tiled"
    t0 = time.perf_counter()
    inputs = T.ingest.submit(region, forecast["path"], date, phase_resolution(region, resolution), n_phases,
                             str(base), allow_partial, forecast["sha256"], forecast["source"], phase_count).result()
    timings["ingest"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    address, workers = flow_dask()
    run = T.solve_tiled(region, forecast["path"], inputs["inputs_path"], str(base), variants, params, resolution,
                        tiles.tile, tiles.halo, address, workers)
    timings["tiles"] = run["tiles_s"]
    timings["solve"] = time.perf_counter() - t0 - run["tiles_s"]
    inputs["warnings"] = list(inputs.get("warnings", [])) + [NO_DRIFT_NOTE] + list(run.get("warnings", [])) \
        + tiled_run_warnings(run["tiles_dir"], [r["path"] for r in run["policies"]], variants, lanes=False,
                             **region.checks.to_dict())
    tiled = {k: v for k, v in run.items() if k != "policies"}
    return {"region_id": region.region_id, "region_path": region_path, "date": date, "forecast": forecast,
            "inputs": inputs, "policies": run["policies"], "params": params, "variants": variants,
            "timings": timings, "tiled": tiled}
