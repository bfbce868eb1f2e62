"""The catalog side of a tiled policy (issue 25 item 4): what the tiles cost to store, register and
read back on a box.

    PYTHONPATH=. .venv/bin/python benchmarks/tiled_catalog.py [--tiles 16] [--tile 256] [--cell 5]
        [--phases 2] [--box-tiles 2] [--repeat 3]

A row of ``--tiles`` tiles of ``--tile`` cells (``--cell`` m) along a winding channel 60 m wide (the
Sacramento's order), every tile holding water, as ``driftnav tiles solve`` keeps them. V is a
synthetic field (the distance along the channel at 0.5 m/s; inf on land), not a solve: this
measures the files and the catalog, not the solver. Per phase and map one tile file
(tasks.solve.tiled_policy.write_core, zlib), then the whole run registered in one batch
(tasks.solve.register.register_tiled), then ``Catalog.open(parent, bbox=...)`` on a box spanning
``--box-tiles`` tiles (medians of ``--repeat``). Last line:
``tiles=T assets=A tile_file_bytes=B register_s=S open_bbox_s=O``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from catalog import Catalog  # noqa: E402
from tasks.grid import Grid  # noqa: E402
from tasks.solve.bearing import bearing  # noqa: E402
from tasks.solve.register import register_tiled  # noqa: E402
from tasks.solve.tiled_policy import ringed, write_core  # noqa: E402
from tasks.solve.tiles import plan_tiles  # noqa: E402


def channel(grid: Grid):
    """water ``[iy, ix]`` and V (s): a 60 m channel winding through the row's height."""
    X, Y = np.meshgrid(grid.x - grid.x0, grid.y - grid.y0)
    h = grid.ny * grid.dy
    centre = 0.5 * h + 0.3 * h * np.sin(X / 900.0)
    water = np.abs(Y - centre) <= 30.0
    V = np.where(water, X / 0.5 + np.abs(Y - centre), np.inf)
    return water, V


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tiles", type=int, default=16)
    ap.add_argument("--tile", type=int, default=256)
    ap.add_argument("--cell", type=float, default=5.0)
    ap.add_argument("--phases", type=int, default=2)
    ap.add_argument("--box-tiles", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    grid = Grid("EPSG:32610", 620000.0, 4230000.0, a.cell, a.cell, a.tiles * a.tile, a.tile)
    index = plan_tiles(grid, lambda g: True, tile=a.tile, halo=0, keep=0)
    water, V = channel(grid)
    with tempfile.TemporaryDirectory(prefix="tiled_catalog_") as tmp:
        tmp = Path(tmp)
        index.write(tmp / "tiles")
        (tmp / "inputs.nc").write_bytes(b"inputs stand-in")
        cores = {t: V[c.core[0]:c.core[1], c.core[2]:c.core[3]] for t, c in index.tiles.items()}
        parents, sizes = [], []
        t0 = time.perf_counter()
        for k in range(a.phases):
            phase = f"p{k:02d}"
            base = tmp / "policies" / "main" / phase
            for tid, t in index.tiles.items():
                cy0, cy1, cx0, cx1 = t.core
                w = water[cy0:cy1, cx0:cx1]
                ring, core = ringed(index, tid, cores)
                shore = write_core(index, tid, "v_shore", cores[tid] + k, base / "v_shore" / f"tile_{tid}.nc", {},
                                   {"t_shore": ~w, "water": w})
                center = write_core(index, tid, "v_center", cores[tid] + k, base / "v_center" / f"tile_{tid}.nc", {},
                                    {"bearing": bearing(ring, grid.spacing)[core], "t_center": w & False, "avoid": ~w})
                sizes += [shore.stat().st_size, center.stat().st_size]
            parent = {"region_id": "bench", "path_variant": "main", "tide_phase": phase, "grid": grid.to_attrs(),
                      "tile": a.tile, "halo": 0, "maps": ["v_shore", "v_center"], "tiles": sorted(index.tiles),
                      "cores": {i: list(t.core) for i, t in index.tiles.items()},
                      "attrs": {"v_shore_threshold_s": 300.0, "v_center_threshold_s": 8.0}}
            (base / "policy.json").write_text(json.dumps(parent))
            parents.append(parent)
        write_s = time.perf_counter() - t0
        cat = Catalog(tmp / "catalog")
        t0 = time.perf_counter()
        with cat.batch() as b:
            ids = register_tiled(b, inputs_path=tmp / "inputs.nc", tiles_dir=tmp / "tiles",
                                 policies_dir=tmp / "policies", parents=parents,
                                 common={"region": "bench", "crs": "EPSG:32610"})
        register_s = time.perf_counter() - t0
        assets = int(cat.sql("SELECT count(*) AS n FROM assets")["n"][0])
        pid = ids["policies"][0]["policy"]
        box = (grid.x0 + 0.5 * a.tile * a.cell, grid.y0, grid.x0 + (0.5 + a.box_tiles - 1) * a.tile * a.cell + 1.0,
               grid.y0 + a.tile * a.cell)
        opens = []
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            ds = cat.open(pid, bbox=box, bbox_crs="native")
            opens.append(time.perf_counter() - t0)
        read = len(ds.attrs["tiled_tiles"].split(","))
        raw = 2 * a.tile * a.tile * 8 + 2 * a.tile * a.tile  # V (+ bearing) float64 and two uint8 masks, per file
        print(f"grid {grid.ny} x {grid.nx} cells of {a.cell:g} m, {len(index.tiles)} tiles of {a.tile}, "
              f"water {int(water.sum()):,d} cells ({water.mean():.1%} of the tiles), {a.phases} phase(s) x 2 maps")
        print(f"tile files       : {len(sizes)}, median {statistics.median(sizes):,.0f} bytes "
              f"(uncompressed ~{raw:,d}), total {sum(sizes) / 2**20:.1f} MiB, written in {write_s:.1f} s")
        print(f"register (1 batch): {assets} assets in {register_s:.2f} s "
              f"({1000 * register_s / assets:.1f} ms per asset)")
        print(f"open on a box    : {ds.sizes['y']} x {ds.sizes['x']} cells from {read} of {len(index.tiles)} tiles x 2 maps, "
              f"median {statistics.median(opens):.2f} s of {a.repeat} ({', '.join(f'{o:.2f}' for o in opens)})")
        print(f"tiles={len(index.tiles)} assets={assets} tile_file_bytes={statistics.median(sizes):.0f} "
              f"register_s={register_s:.2f} open_bbox_s={statistics.median(opens):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
