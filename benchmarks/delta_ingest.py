"""The whole network's tiled ingest, as the daily flow's tiled path runs it (steps 1-2 of
tasks/solve/tiled_run.py), timed stage by stage with the main process's peak RSS.

    PYTHONPATH=. .venv/bin/python benchmarks/delta_ingest.py --resolution 5 --tile 256 --halo 72 \\
        --out /work/wt/_data/delta5            # the whole network, 12 tide phases
    PYTHONPATH=. .venv/bin/python benchmarks/delta_ingest.py --resolution 2 --sample 12   # a window sample
        [--region PATH] [--date D] [--profile FILE] [--workers N]

Stages: the synthetic forecast (tasks.ingest.stage.obtain_forecast, cached under
``<out>/cache``), the phase grid's whole-grid ingest (tasks.ingest.stage.prepare_inputs at
tasks.solve.tiled_run.phase_resolution: the tide phases by the region's rule and their δ), then
the tiles at ``--resolution`` straight from the layers and the forecast window by window
(tasks.solve.tiles_files.tiles_from_region, flow at the phase times). ``--sample N``: only N
tiles spread evenly over the index (no tiles.json), and the whole run projected from their
mean window time — a projection, labelled so. ``--profile FILE``: cProfile of the tile stage
(pstats file; the 25 costliest calls by cumulative time printed; this process's windows only:
use it with ``--workers 1``). ``--workers N``: the windows cut by N processes
(tiles_from_region ``workers``, as the daily flow's ``--workers``; default 1). Layout of ``--out`` (the
daily flow's ``tiled/`` folder): ``inputs_<key>.nc`` + ``masks_<key>.nc`` (the phase grid),
``tiles/`` (``tiles.json`` + ``tile_<id>.nc``), ``cache/`` (the forecast). Last line:
``water_cells=N tiles=T ingest_s=S peak_main_mib=M``.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:] = [str(ROOT)] + [p for p in sys.path if Path(p or ".").resolve() != ROOT / "benchmarks"]

from benchmarks.peak_rss import PeakRSS  # noqa: E402
from tasks.ingest.region import RegionConfig  # noqa: E402
from tasks.ingest.stage import obtain_forecast, prepare_inputs  # noqa: E402
from tasks.solve.tiled_run import phase_plan, phase_resolution  # noqa: E402
from tasks.solve.tiles_files import read_tile, tiles_from_region  # noqa: E402

DATA = ROOT / "tasks/ingest/data"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--region", default=str(DATA / "delta.yaml"))
    ap.add_argument("--date", default="2026-06-03")
    ap.add_argument("--resolution", type=float, default=5.0, help="solve cell size (m)")
    ap.add_argument("--tile", type=int, default=256, help="tile core (cells per side)")
    ap.add_argument("--halo", type=int, default=72, help="halo (cells)")
    ap.add_argument("--out", default=None, help="folder for the run (default: a temporary one, removed)")
    ap.add_argument("--sample", type=int, default=0, help="cut only this many tiles, spread over the index")
    ap.add_argument("--profile", default=None, help="write a cProfile of the tile stage here")
    ap.add_argument("--workers", type=int, default=1, help="processes that cut the windows (tiles_from_region)")
    a = ap.parse_args(argv)
    region = RegionConfig.load(a.region)
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(a.out) if a.out else Path(tmp)
        base.mkdir(parents=True, exist_ok=True)
        t = time.perf_counter()
        with PeakRSS() as m_fc:
            fc = obtain_forecast(region, a.date, None, str(base / "cache"))
        fc_s = time.perf_counter() - t
        pres = phase_resolution(region, a.resolution)
        t = time.perf_counter()
        with PeakRSS() as m_ph:
            inputs = prepare_inputs(region, fc["path"], a.date, pres, None, str(base), forecast_sha256=fc["sha256"],
                                    forecast_source=fc["source"])
            plan = phase_plan(inputs["inputs_path"], region.policy)
        ph_s = time.perf_counter() - t
        print(f"forecast {fc_s:.1f} s (peak {m_fc.peak / 2**20:.0f} MiB); phase grid {pres:g} m: {len(plan)} phases "
              f"in {ph_s:.1f} s (peak {m_ph.peak / 2**20:.0f} MiB)", flush=True)
        times = {p: tp.time.isoformat() for p, (tp, _) in plan.items()}
        only, once_s = None, 0.0
        if a.sample:
            t = time.perf_counter()
            index = tiles_from_region(region, fc["path"], base / "tiles", times, resolution=a.resolution,
                                      tile=a.tile, halo=a.halo, only=())
            once_s = time.perf_counter() - t
            print(f"once (plan, lanes, forecast open): {once_s:.1f} s", flush=True)
            ids = sorted(index.tiles)
            only = [ids[i] for i in np.linspace(0, len(ids) - 1, min(a.sample, len(ids))).round().astype(int)]
        prof = cProfile.Profile() if a.profile else None
        t = time.perf_counter()
        with PeakRSS() as m_t:
            if prof:
                prof.enable()
            index = tiles_from_region(region, fc["path"], base / "tiles", times, resolution=a.resolution,
                                      tile=a.tile, halo=a.halo, only=only, workers=a.workers)
            if prof:
                prof.disable()
        tiles_s = time.perf_counter() - t
        cut = list(index.tiles) if only is None else only
        water = sum(int(read_tile(base / "tiles", tid, ["water"])["water"][index.tiles[tid].core_in_window].sum())
                    for tid in cut)
        box = index.grid.nx * index.grid.ny
        print(f"region {region.region_id} at {a.resolution:g} m: {index.grid.ny} x {index.grid.nx} = {box:,d}-cell box, "
              f"{len(index.tiles)} tiles of {a.tile} cells, halo {a.halo}; cut {len(cut)} in {tiles_s:.1f} s "
              f"({tiles_s / max(1, len(cut)):.2f} s a tile), {water:,d} water cells in their cores; "
              f"tile stage peak {m_t.peak / 2**20:.0f} MiB (main process), the largest cutting process's "
              f"{resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024:.0f} MiB", flush=True)
        if prof:
            prof.dump_stats(a.profile)
            pstats.Stats(a.profile).sort_stats("cumulative").print_stats(25)
        peak = max(m_fc.peak, m_ph.peak, m_t.peak) / 2**20
        if only is not None:
            proj = once_s + (tiles_s - once_s) / len(cut) * len(index.tiles)
            print(f"PROJECTION from {len(cut)} of {len(index.tiles)} tiles (not a measurement): tile stage "
                  f"{proj:.0f} s, ingest {fc_s + ph_s + proj:.0f} s; water cells "
                  f"~{water / len(cut) * len(index.tiles):,.0f}")
            return
        print(f"water_cells={water} tiles={len(index.tiles)} ingest_s={fc_s + ph_s + tiles_s:.1f} "
              f"peak_main_mib={peak:.0f}")


if __name__ == "__main__":
    main()
