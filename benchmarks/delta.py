"""The tiled solve (tasks/solve/tiled.py) on the Delta network: wall, per-tile cost, halo
traffic, a projection to more workers, and the check against one whole solve.

    PYTHONPATH=. .venv/bin/python benchmarks/delta.py --quick            # Rio Vista piece, 20 m
    PYTHONPATH=. .venv/bin/python benchmarks/delta.py [--region PATH] [--resolution M]
        [--workers N] [--tile CELLS] [--halo CELLS] [--check-region PATH] [--dask-address ADDR]
        [--method levelset|sweep] [--sweep-halo CELLS] [--tiles-dir DIR] [--day [--phases N]
        [--maps-at-once K]]

One map, V_center of the region's first path variant for its first tide phase (ā = a_center,
b̄ = b_center, water only, horizon_center_s), from the synthetic forecast of 2026-06-03, first
clock phase of one. ``--ingest region`` (default): the tiles come straight from the layers and
the forecast window by window (tasks.solve.tiles_files.tiles_from_region; derived lanes on one
lane grid), no bounding raster of the flow; ``--ingest inputs``: the whole-grid ingest
(tasks/ingest/inputs.py) cut into tiles (tiles_from_inputs). The check region's whole solve
always reads its whole-grid inputs. The forecast, the ingest and the solve are timed apart,
with the main process's peak RSS during the ingest (sampled). ``--quick``: the Rio Vista piece
(delta_north.yaml) at 20 m, which is also its own check. Otherwise the check region
(default delta_north.yaml) is solved tiled and whole at the same resolution.

``--method sweep``: the stationary sweep's Schwarz iteration on the tiles
(tasks/solve/tiled_sweep.py; ψ's rounds, then V's; the whole solve of the check is
solve_stationary); ``--sweep-halo``: the cells of its solve windows beyond the core (at most the
tile files' halo). ``--tiles-dir``: solve the tiles already in DIR (``tiles.json`` and tile
files, e.g. a 5 m ingest made before) instead of ingesting; the region's config still gives the
maps. ``--day``: every tide phase of the tile files × both maps (V_shore: ā = a_shore, no avoid,
horizon_shore_s; V_center as above) with the config's fixed a_shore and b_center (no phase's δ
bounds: those need the phase grid's inputs), wall, rounds and the tasks' wall in ψ's rounds and
in V's per map, with a digest of its V (:func:`v_digest`: runs to compare bit for bit), the
projection over all;
with ``--method sweep`` the maps run ``--maps-at-once`` side by side (tasks.solve.tiled_sweep.
tiled_sweeps; a map's wall is then its own, overlapping the others').

Tables: the tiles (core cells, rounds run, cell-steps, task wall), the run (steps, rounds,
tasks, halo cells and MiB a full exchange moves), and the projection of wall time to 8 and 32
workers: each measured round's tasks list-scheduled (longest first) on W workers, plus the
measured coordinator overhead per round; maps side by side: each map so on W // K workers, the
maps on K streams (:func:`projection`). Last line:
``water_cells=N tiles=T wall_s=S peak_worker_mib=M max_dv_vs_whole=E``.
"""

from __future__ import annotations

import argparse
import hashlib
import heapq
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:] = [str(ROOT)] + [p for p in sys.path if Path(p or ".").resolve() != ROOT / "benchmarks"]


from benchmarks.peak_rss import PeakRSS  # noqa: E402
import xarray as xr  # noqa: E402

from tasks.ingest.inputs import build_inputs, write_inputs  # noqa: E402
from tasks.ingest.region import RegionConfig  # noqa: E402
from tasks.ingest.synthetic import write_forecast  # noqa: E402
from tasks.ingest.tides import region_phases  # noqa: E402
from tasks.solve.mttr import mttr  # noqa: E402
from tasks.solve.tiled import TiledMap, assemble, tiled_client, tiled_mttr  # noqa: E402
from tasks.solve.tiled_sweep import DEFAULT_MAPS_AT_ONCE, tiled_sweep, tiled_sweeps  # noqa: E402
from tasks.solve.tiles import TileIndex  # noqa: E402
from tasks.warm import compile_family  # noqa: E402
from tasks.solve.tiles_files import read_tile, tiles_from_inputs, tiles_from_region  # noqa: E402

DATE = "2026-06-03"
DATA = ROOT / "tasks/ingest/data"


def peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def prepare(region_path, res, tile, halo, tmp: Path, ingest="region", need_inputs=False):
    """(region, inputs path or None, tile index, the map, stats) of one region at ``res`` m;
    stats: forecast_s, ingest_s, ingest_peak_mib, water_cells, box_cells."""
    region = RegionConfig.load(region_path)
    name = region.region_id
    t = time.perf_counter()
    fc = write_forecast(region, DATE, tmp / f"{name}_forecast.nc")
    stats = {"forecast_s": time.perf_counter() - t}
    phase = region_phases(region, DATE, 1)[0]
    folder = tmp / f"{name}_tiles"
    inputs = None
    t = time.perf_counter()
    with PeakRSS() as mem:
        if ingest == "inputs":
            inputs = write_inputs(build_inputs(region, fc, DATE, resolution=res, n_phases=1), tmp / f"{name}_inputs.nc")
            index = tiles_from_inputs(inputs, folder, tile=tile, halo=halo)
        else:
            index = tiles_from_region(region, fc, folder, {phase.name: phase.time.isoformat()}, resolution=res,
                                      tile=tile, halo=halo)
    if need_inputs and inputs is None:  # the whole solve's inputs (the check region), outside the measure
        inputs = write_inputs(build_inputs(region, fc, DATE, resolution=res, n_phases=1), tmp / f"{name}_inputs.nc")
    stats.update(ingest_s=time.perf_counter() - t, ingest_peak_mib=mem.peak / 2**20,
                 box_cells=index.grid.nx * index.grid.ny,
                 water_cells=sum(int(read_tile(folder, tid, ["water"])["water"][tl.core_in_window].sum())
                                 for tid, tl in index.tiles.items()))
    variant = next(iter(region.path_variants))
    p = region.policy
    m = TiledMap(str(folder), f"t_center_{variant}", phase.name,
                 control=p.a_center, disturbance=p.b_center, horizon=p.horizon_center_s,
                 avoid=f"avoid_{variant}", accuracy=p.accuracy)
    return region, inputs, index, m, stats


def day_maps(region, folder, phases) -> list:
    """(name, TiledMap) of V_shore and V_center of the first variant for every phase: the
    config's fixed bounds (tasks.solve.policy.map_problems with δ = 0)."""
    variant = next(iter(region.path_variants))
    p = region.policy
    out = []
    for ph in phases:
        out.append((f"{ph} v_shore", TiledMap(str(folder), f"t_shore_{variant}", ph, control=p.a_shore,
                                              horizon=p.horizon_shore_s, accuracy=p.accuracy)))
        out.append((f"{ph} v_center", TiledMap(str(folder), f"t_center_{variant}", ph, control=p.a_center,
                                               disturbance=p.b_center, horizon=p.horizon_center_s,
                                               avoid=f"avoid_{variant}", accuracy=p.accuracy)))
    return out


def v_digest(V: dict) -> str:
    """The first 12 hex digits of the SHA-256 of a map's V (s), its tiles' cores in id order:
    two runs (checkouts, orders) with the same digest have the same V bit for bit."""
    h = hashlib.sha256()
    for tid in sorted(V):
        h.update(tid.encode())
        h.update(np.ascontiguousarray(V[tid], dtype=np.float64).tobytes())
    return h.hexdigest()[:12]


def tile_phases(folder) -> list:
    """The tide phases of a tile folder (those of its first tile file)."""
    first = next(iter(sorted(Path(folder).glob("tile_*.nc"))))
    with xr.open_dataset(first, engine="netcdf4") as ds:
        return [str(x) for x in ds["phase"].values]


def whole_solve(inputs, m: TiledMap, method="levelset"):
    with xr.open_dataset(inputs, engine="netcdf4") as ds:
        sel = ds.sel(phase=m.phase)
        target = sel[m.target].values.astype(bool)
        avoid = sel[m.avoid].values.astype(bool)
        u = np.ascontiguousarray(sel["u"].values, dtype=np.float64)
        v = np.ascontiguousarray(sel["v"].values, dtype=np.float64)
        water = sel["water"].values.astype(bool)
        spacing = (float(ds.attrs["grid_dy"]), float(ds.attrs["grid_dx"]))
    t = time.perf_counter()
    V = mttr(target, (u, v), spacing=spacing, control=m.control, disturbance=m.disturbance,
             horizon=m.horizon, avoid=avoid, accuracy=m.accuracy, parallel=False, method=method)
    return V, water, time.perf_counter() - t


def run_tiled(index, m, client, method="levelset", sweep_halo=None):
    t = time.perf_counter()
    out = tiled_sweep(index, m, client, halo=sweep_halo) if method == "sweep" else tiled_mttr(index, m, client)
    out["wall_s"] = time.perf_counter() - t
    return out


def existing(region_path, folder):
    """(region, None, tile index, V_center's map of the first phase, stats) of a tile folder."""
    region = RegionConfig.load(region_path)
    index = TileIndex.read(folder)
    variant = next(iter(region.path_variants))
    p = region.policy
    m = TiledMap(str(folder), f"t_center_{variant}", tile_phases(folder)[0], control=p.a_center,
                 disturbance=p.b_center, horizon=p.horizon_center_s, avoid=f"avoid_{variant}", accuracy=p.accuracy)
    water = sum(int(read_tile(folder, tid, ["water"])["water"][tl.core_in_window].sum())
                for tid, tl in index.tiles.items())
    return region, None, index, m, {"water_cells": water, "box_cells": index.grid.nx * index.grid.ny}


def merge_runs(outs, wall_s) -> dict:
    """One run's report from several maps' (summed costs, concatenated traces)."""
    cost: dict = {}
    for o in outs:
        for tid, (c, w, r) in o["cost"].items():
            x = cost.setdefault(tid, [0, 0.0, 0])
            x[0] += c
            x[1] += w
            x[2] += r
    return {"steps": None, "rounds": sum(o["rounds"] + o.get("psi_rounds", 0) for o in outs), "steps_per_round": None,
            "tasks": sum(o["tasks"] for o in outs), "cost": cost, "wall_s": wall_s,
            "halo_cells_per_round": outs[0]["halo_cells_per_round"], "trace": [t for o in outs for t in o["trace"]],
            "maps": [(o["wall_s"], o["trace"]) for o in outs]}


def makespan(walls, workers: int) -> float:
    """Longest-first list scheduling of task walls on ``workers``: the round's wall."""
    load = [0.0] * workers
    for w in sorted(walls, reverse=True):
        heapq.heappush(load, heapq.heappop(load) + w)
    return max(load)


def streams(walls, k: int) -> float:
    """The wall of maps of ``walls`` run in order on ``k`` side-by-side streams (each map starts
    when a stream is free, as tiled_sweeps' thread pool starts them)."""
    free = [0.0] * k
    for w in walls:
        heapq.heappush(free, heapq.heappop(free) + w)
    return max(free)


def projection(out, workers_now: int, targets=(8, 32)) -> dict:
    """Projected wall (s) for each worker count W, from the measured rounds. One map at a time
    (``at_once`` 1): the time outside the rounds (setup, the final gather) plus, per round, its
    tasks list-scheduled on W workers and that round's coordinator overhead (its wall minus their
    makespan on the workers now). Maps side by side (``at_once`` k): each map's rounds so on
    W // k workers (at least 1; the overhead: the round's wall minus its tasks' makespan on
    workers_now // k, at least 0), the maps run in order on k streams, plus the day's time
    outside them (its wall minus the measured maps' walls so scheduled); and never below the
    whole task wall spread on W workers. At W = workers now it is the model's own check."""
    k = int(out.get("at_once", 1))
    maps = out.get("maps") or [(out["wall_s"], out["trace"])]
    over_all = []
    res = {}
    for W in (workers_now,) + tuple(targets):
        walls = []
        for wall, trace in maps:
            over = [max(0.0, w - makespan([x for _, x in t], max(1, workers_now // k))) for w, t in trace]
            if W == workers_now:
                over_all += over
            walls.append(wall - sum(w for w, _ in trace) + sum(over)
                         + sum(makespan([x for _, x in t], max(1, W // k)) if t else 0.0 for _, t in trace))
        task_wall = sum(x for _, tr in maps for _, t in tr for _, x in t)
        res[W] = max(streams(walls, k), task_wall / W)
    outside = out["wall_s"] - streams([w for w, _ in maps], k)
    res = {W: outside + x for W, x in res.items()}
    inside = sum(w for _, tr in maps for w, _ in tr)
    return {"overhead_per_round_s": sum(over_all) / max(1, len(over_all)),
            "outside_s": out["wall_s"] - inside if k == 1 else outside, "wall_s": res}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the Rio Vista piece at 20 m (its own check)")
    ap.add_argument("--region", default=str(DATA / "delta.yaml"))
    ap.add_argument("--check-region", default=str(DATA / "delta_north.yaml"))
    ap.add_argument("--resolution", type=float, default=20.0, help="cell size (m)")
    ap.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes")
    ap.add_argument("--tile", type=int, default=128, help="tile core (cells per side)")
    ap.add_argument("--halo", type=int, default=72, help="halo (cells); rounds are halo // 9 steps")
    ap.add_argument("--dask-address", default=None, help="an existing scheduler instead of a LocalCluster")
    ap.add_argument("--ingest", choices=("region", "inputs"), default="region",
                    help="tiles from the layers window by window (region) or cut from the whole-grid inputs")
    ap.add_argument("--method", choices=("levelset", "sweep"), default="levelset",
                    help="the tiled solver: the level set's rounds or the stationary sweep's Schwarz iteration")
    ap.add_argument("--sweep-halo", type=int, default=None,
                    help="sweep: cells of a solve window beyond its core (default tasks.solve.tiled_sweep's)")
    ap.add_argument("--tiles-dir", default=None, help="solve the tiles already in this folder (no ingest)")
    ap.add_argument("--day", action="store_true", help="every phase of the tiles x V_shore and V_center")
    ap.add_argument("--check-resolution", type=float, default=None,
                    help="cell size (m) of the check region (default: --resolution, or the tiles')")
    ap.add_argument("--no-check", action="store_true", help="skip the check region (max_dv_vs_whole=nan)")
    ap.add_argument("--phases", type=int, default=None, help="--day: only the first N phases of the tiles")
    ap.add_argument("--maps-at-once", type=int, default=DEFAULT_MAPS_AT_ONCE,
                    help="--day --method sweep: maps solved side by side (tasks.solve.tiled_sweep.tiled_sweeps)")
    a = ap.parse_args(argv)
    region_path = a.check_region if a.quick else a.region
    res = 20.0 if a.quick else a.resolution
    with tempfile.TemporaryDirectory() as tmp, tiled_client(a.dask_address, a.workers) as client:
        tmp = Path(tmp)
        if a.tiles_dir:
            region, inputs, index, m, st = existing(region_path, a.tiles_dir)
            print(f"region {region.region_id}: tiles of {a.tiles_dir} ({index.grid.dx:g} m): {st['water_cells']:,d} "
                  f"water cells in a {st['box_cells']:,d}-cell box; {len(index.tiles)} tiles of {index.tile} cells, "
                  f"halo {index.halo}; no ingest", flush=True)
            res = float(index.grid.dx)
        else:
            region, inputs, index, m, st = prepare(region_path, res, a.tile, a.halo, tmp, a.ingest,
                                                   need_inputs=a.quick)
            print(f"region {region.region_id} at {res:g} m: {st['water_cells']:,d} water cells in a "
                  f"{st['box_cells']:,d}-cell box; {len(index.tiles)} tiles of {a.tile} cells, halo {a.halo}; "
                  f"forecast {st['forecast_s']:.1f} s, ingest ({a.ingest}) {st['ingest_s']:.1f} s, its peak RSS "
                  f"{st['ingest_peak_mib']:.0f} MiB (main process)", flush=True)  # a run cut short says what it was
        water_cells = st["water_cells"]
        client.run(compile_family, "solve-sweep" if a.method == "sweep" else "solve-serial")  # load the kernels
        if a.day:
            maps = day_maps(region, m.folder, tile_phases(m.folder)[:a.phases])
            outs: list = [None] * len(maps)
            t_day = time.perf_counter()
            if a.method == "sweep":
                done = tiled_sweeps(index, [mm for _, mm in maps], client, at_once=a.maps_at_once, halo=a.sweep_halo)
            else:
                done = ((k, run_tiled(index, mm, client, a.method)) for k, (_, mm) in enumerate(maps))
            for k, o in done:
                reached = sum(int(np.count_nonzero(np.isfinite(x))) for x in o["V"].values())
                npsi = o.get("psi_rounds", 0)
                psi_s = sum(w for _, t in o["trace"][:npsi] for _, w in t)
                v_s = sum(w for _, t in o["trace"][npsi:] for _, w in t)
                print(f"map {maps[k][0]:<16} wall {o['wall_s']:6.1f} s  rounds {o['rounds']:3d} (psi "
                      f"{npsi:3d})  tasks {o['tasks']:5d}  task wall psi {psi_s:6.1f} s V {v_s:6.1f} s  reached "
                      f"{reached:,d} cells  V {v_digest(o['V'])}; tiles a round {[len(t) for _, t in o['trace']]}",
                      flush=True)
                o.pop("V")
                outs[k] = o
            out = merge_runs(outs, time.perf_counter() - t_day)
            out["at_once"] = a.maps_at_once if a.method == "sweep" else 1
            print(f"the day: {len(maps)} maps in {out['wall_s']:.1f} s ({out['at_once']} at once)", flush=True)
        else:
            out = run_tiled(index, m, client, a.method, a.sweep_halo)
        peaks = client.run(peak_mib)
        if a.no_check:
            check = None
        elif a.quick:
            check_inputs, check_index, check_m, check = inputs, index, m, out
        else:
            _, check_inputs, check_index, check_m, _ = prepare(a.check_region, a.check_resolution or res, a.tile,
                                                               a.halo, tmp, a.ingest, need_inputs=True)
            check = run_tiled(check_index, check_m, client, a.method, a.sweep_halo)
        if check is not None:
            V, water, whole_s = whole_solve(check_inputs, check_m, a.method)
            tiled = assemble(check_index, check["V"])
            fin = np.isfinite(V) & np.isfinite(tiled)
            max_dv = float(np.max(np.abs(V[fin] - tiled[fin]))) if fin.any() else 0.0
            inf_diff = int(np.count_nonzero(np.isinf(V[water]) != np.isinf(tiled[water])))
        else:
            max_dv = float("nan")
        workers_now = len(client.scheduler_info()["workers"])

    print(f"{'tile':>12} {'cells':>7} {'rounds':>6} {'cell_steps':>11} {'wall_s':>7} {'us/cell-step':>12}")
    rows = sorted(out["cost"].items(), key=lambda kv: -kv[1][1])
    for tid, (cs, w, r) in rows[:12]:
        print(f"{tid:>12} {index.tiles[tid].cells:7d} {r:6d} {cs:11,d} {w:7.2f} {1e6 * w / max(cs, 1):12.2f}")
    if len(rows) > 12:
        print(f"{'...':>12} ({len(rows) - 12} more tiles)")
    cs = sum(c[0] for c in out["cost"].values())
    tw = sum(c[1] for c in out["cost"].values())
    tr = sum(c[2] for c in out["cost"].values())
    print()
    halo_mib = out["halo_cells_per_round"] * 8 / 2**20
    print(f"{'steps':>6} {'rounds':>6} {'k':>3} {'tasks':>6} {'tile_rounds':>11} {'of':>6} {'cell_steps':>11} "
          f"{'task_wall_s':>11} {'halo_cells':>10} {'halo_mib':>8} {'wall_s':>7}")
    print(f"{out['steps'] or 0:6d} {out['rounds'] + out.get('psi_rounds', 0):6d} {out['steps_per_round'] or 0:3d} {out['tasks']:6d} {tr:11d} "
          f"{out['rounds'] * len(index.tiles):6d} {cs:11,d} {tw:11.1f} {out['halo_cells_per_round']:10,d} "
          f"{halo_mib:8.2f} {out['wall_s']:7.1f}")
    proj = projection(out, workers_now)
    print()
    print(f"projection from the measured rounds ({out.get('at_once', 1)} maps at once; coordinator overhead "
          f"{proj['overhead_per_round_s'] * 1e3:.0f} ms a round, {proj['outside_s']:.1f} s outside the "
          f"{'rounds' if out.get('at_once', 1) == 1 else 'maps'}; measured wall {out['wall_s']:.1f} s):")
    print(f"{'workers':>8} {'wall_s':>8}")
    for w, s in proj["wall_s"].items():
        print(f"{w:8d} {s:8.1f}")
    if check is not None:
        print(f"whole solve of the check grid ({a.check_resolution or res:g} m): {whole_s:.1f} s (serial kernel); tiled {check['wall_s']:.1f} s; "
              f"V = inf differs in {inf_diff} water cells")
    print(f"water_cells={water_cells} tiles={len(index.tiles)} wall_s={out['wall_s']:.1f} "
          f"peak_worker_mib={max(peaks.values()):.0f} max_dv_vs_whole={max_dv:.1e}")


if __name__ == "__main__":
    main()
