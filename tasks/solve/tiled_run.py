"""A day's policies of a region in water-only tiles: the one sequence ``driftnav tiles solve``
and the daily and mission flows (their tiled path) run, as plain functions.

1. **The phases** come from an inputs file of the whole-grid ingest on the *phase grid*
   (:func:`phase_resolution`: the solve grid while it has at most PHASE_GRID_MAX_CELLS cells,
   else that grid coarsened by the least integer factor under the cap): the tide rule's phases,
   their windows and their δ (tasks/ingest/tides.py), hence each phase's window bounds. The
   caller builds it (``tasks.ingest.stage.prepare_inputs`` at that resolution).
2. **The tiles** come straight from the GIS layers and the forecast, window by window at the
   solve resolution (:func:`tasks.solve.tiles_files.tiles_from_region`), flow interpolated to
   the phase times of step 1: nothing holds the solve grid's bounding raster. A rerun on the
   same inputs reuses the tiles already cut (tasks.solve.tiled_cache.reusable_tiles).
3. **Every policy** (path variant × tide phase) is solved tile by tile over a dask client
   (:func:`tasks.solve.tiled_policy.solve_tiled_policies`, the sweep's maps side by side) and stored under
   ``<base>/policies/<variant>/<phase>/`` (its parent ``policy.json`` last). Before the solves
   (:func:`tasks.solve.tiled_checks.before_solving`) the lanes are checked as build_policy checks
   them (refused: PolicyRefused) and the content cache keeps every sound policy of the same
   content (tasks/solve/tiled_cache.py); after them each solved parent records its key.
4. :func:`register_tiled_day` registers the run in one catalog batch
   (:func:`tasks.solve.register.register_tiled`).

Where the phase grid is coarser than the solve grid, δ (and so the window bounds) is that of the
forecast regridded onto the coarse cells: an approximation of the solve grid's δ, not measured
against it at the sizes where it applies (the whole day's flow on the solve grid is what the cap
avoids: ~30 steps × 2 components × 8 bytes per cell). Tiled policies carry no passive drift-time
map ``v_drift``: the drifters' default automaton flies SPEC §6 on them (:data:`NO_DRIFT_NOTE`).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import xarray as xr

from catalog.ncio import NETCDF_LOCK
from tasks.ingest.region import region_grid
from tasks.solve.jobs import phase_bounds, tide_phase_of
from tasks.solve.register import register_tiled
from tasks.solve.tiled_cache import record_cut, reusable_tiles, tiles_cut_key, with_cached
from tasks.solve.tiled_checks import before_solving
from tasks.solve.tiled_policy import solve_tiled_policies
from tasks.solve.tiled_sweep import DEFAULT_MAPS_AT_ONCE
from tasks.solve.tiles_files import coarsening, read_tile, tiles_from_region
from tasks.vocab import PolicyParams

log = logging.getLogger(__name__)

PHASE_GRID_MAX_CELLS = 1_000_000  # the phase grid's cap: the day's flow on it is ~0.5 GB (29 hourly steps)

NO_DRIFT_NOTE = ("tiled policies carry no passive drift-time map v_drift: the drifters' default automaton "
                 "flies SPEC §6 on them")


def phase_resolution(region, resolution: float | None = None) -> float:
    """The cell size (m) of the grid the tide phases and their δ are chosen on: the solve
    resolution (``resolution``, default the config's ``resolution_m``) while the solve grid has
    at most PHASE_GRID_MAX_CELLS cells, else k times it for the least integer k that brings the
    solve grid's cells, k × k to one, under the cap (tasks.solve.tiles_files.coarsening, as the lane grid)."""
    res = float(region.resolution_m if resolution is None else resolution)
    return res * coarsening(region_grid(region, res), PHASE_GRID_MAX_CELLS)


def phase_plan(phase_inputs: str | Path, params: PolicyParams) -> dict:
    """Phase name -> (TidePhase, WindowBounds) of an inputs file, in its phase order."""
    with NETCDF_LOCK, xr.open_dataset(phase_inputs, engine="netcdf4") as ds:
        return {str(p): (tide_phase_of(ds, str(p)), phase_bounds(ds, str(p), params)) for p in ds["phase"].values}


def solve_tiled_day(region, forecast_path: str | Path, phase_inputs: str | Path, base: str | Path, *,
                    variants: list[str], params: PolicyParams, client, resolution: float | None = None,
                    tile: int, halo: int, report=None, maps_at_once: int = DEFAULT_MAPS_AT_ONCE,
                    cut_workers: int | None = 1) -> dict:
    """Steps 2 and 3 of the module docstring for ``region`` (a RegionConfig): the tiles under
    ``<base>/tiles/`` at ``resolution`` m (default the config's) of ``tile`` cells with a ``halo``,
    then every (variant, phase) policy over ``client``. ``phase_inputs``: step 1's inputs file;
    ``report``: called with one line per policy solved (in the order they finish);
    ``maps_at_once``: maps solved side by side by the sweep (tasks.solve.tiled_policy.solve_tiled_policies;
    a policy's ``seconds`` then overlap); ``cut_workers``: the processes that cut the tiles
    (tasks.solve.tiles_files.tiles_from_region ``workers``; None: the CPU count). Returns paths
    and small dicts: ``base``,
    ``inputs_path``, ``tiles_dir``, ``policies_dir``, ``tiles``, ``water_cells``, ``tiles_s`` (the
    tiled ingest's seconds), ``tiles_cached`` (True: the tiles of an earlier cut of the same
    inputs reused, tasks.solve.tiled_cache.reusable_tiles), ``parents``
    (what solve_tiled_policy returned, for :func:`register_tiled_day`) and ``policies``: per
    policy ``path`` (its folder), ``phase``, ``variant``, ``seconds``, ``cached`` (True: reused
    by the content cache, tasks/solve/tiled_cache.py, seconds 0), ``figure`` (None: a tiled
    policy is not plotted whole), ``tiled`` (True) and ``runs``; ``warnings``: one line if the
    cut tiles were damaged and cut again, the lanes' warnings (tasks.solve.tiled_checks.lane_checks),
    then one line per damaged cached policy solved again."""
    base = Path(base)
    t0 = time.perf_counter()
    plan = phase_plan(phase_inputs, params)
    tiles_dir, policies_dir = base / "tiles", base / "policies"
    phase_times = {p: tp.time.isoformat() for p, (tp, _) in plan.items()}
    cut_key = tiles_cut_key(region, forecast_path, phase_times, resolution=resolution, tile=tile, halo=halo)
    index, tile_sha, damaged = reusable_tiles(tiles_dir, cut_key)
    tiles_cached = index is not None
    warnings = []
    if not tiles_cached:
        if damaged is not None:
            line = f"cut tiles {tiles_dir} are damaged ({damaged}); cutting them again"
            log.warning(line)
            warnings.append(line)
        index = tiles_from_region(region, forecast_path, tiles_dir, phase_times, resolution=resolution, tile=tile,
                                  halo=halo, workers=cut_workers)
        tile_sha = record_cut(tiles_dir, cut_key, index)
    water_cells = sum(int(read_tile(tiles_dir, tid, ["water"])["water"][t.core_in_window].sum())
                      for tid, t in index.tiles.items())
    tiles_s = time.perf_counter() - t0
    if report is not None:
        with NETCDF_LOCK, xr.open_dataset(phase_inputs, engine="netcdf4") as ds:
            cell = float(ds.attrs["grid_dx"])
        report(f"tide phases        : {len(plan)} ({', '.join(plan)}), chosen on the {cell:g} m phase grid "
               f"({phase_inputs})")
        report(f"tiles              : {len(index.tiles)} of {tile} cells, halo {halo}, {water_cells:,d} water cells "
               f"({tiles_dir}{', cached: the same inputs' if tiles_cached else ''})")
    cache = before_solving(index, tiles_dir, policies_dir, plan, variants, region_id=region.region_id,
                           params=params, report=report, tile_sha=tile_sha)
    todo = [{"variant": v, "phase": p, "bounds": bounds, "tide_phase": tide_phase}
            for v in variants for p, (tide_phase, bounds) in plan.items() if (v, p) not in cache["parents"]]
    done: dict = {}
    for k, r, seconds in solve_tiled_policies(index, tiles_dir, policies_dir, region_id=region.region_id,
                                              policies=todo, params=params, client=client, at_once=maps_at_once):
        v, p = todo[k]["variant"], todo[k]["phase"]
        done[k] = (r, {"path": str(policies_dir / v / p), "phase": p, "variant": v, "seconds": seconds,
                       "cached": False, "figure": None, "tiled": True, "runs": r["runs"]})
        if report is not None:
            runs = r["runs"]
            report(f"policy {v} {p:<11}: " + ", ".join(
                f"{n} {runs[n]['reached_cells']:,d} cells reached ({runs[n]['rounds']} rounds)" for n in runs)
                + f", {seconds:.1f} s")
    parents = [done[k][0] for k in sorted(done)]
    policies = [done[k][1] for k in sorted(done)]
    parents, policies = with_cached(cache, parents, policies, policies_dir, variants, plan)
    return {"base": str(base), "inputs_path": str(phase_inputs), "tiles_dir": str(tiles_dir),
            "policies_dir": str(policies_dir), "tiles": len(index.tiles), "water_cells": water_cells,
            "tile": tile, "halo": halo, "tiles_s": tiles_s, "tiles_cached": tiles_cached, "parents": parents,
            "policies": policies, "warnings": warnings + cache["warnings"]}


def register_tiled_day(batch, run: dict, *, common: dict, date: str) -> dict:
    """Step 4: ``run`` (:func:`solve_tiled_day`'s result) in catalog batch ``batch``; ``common``:
    region, crs, flow_run_id, code_version. Returns register_tiled's ids."""
    return register_tiled(batch, inputs_path=run["inputs_path"], tiles_dir=run["tiles_dir"],
                          policies_dir=run["policies_dir"], parents=run["parents"], common=common, date=date)


__all__ = ["NO_DRIFT_NOTE", "PHASE_GRID_MAX_CELLS", "phase_plan", "phase_resolution", "register_tiled_day",
           "solve_tiled_day"]
