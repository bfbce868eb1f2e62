"""The Delta network's size and the cost of its synthetic forecast (docs/delta.md).

    PYTHONPATH=. .venv/bin/python benchmarks/delta_forecast.py [--region tasks/ingest/data/delta.yaml]
        [--cells 2 5 10 20] [--forecast 50 20]

Table 1: water cells (cell-centre semantics, as the forecast and the solver rasterise) and the
bounding raster of the region box at each resolution, counted in row strips so that no dense
raster of the box is ever held (at 2 m it would be 257 M cells). Table 2: per model resolution,
the model grid's water cells (the potential-flow system's unknowns are those joined to a
section) and, each in a fresh process (its own peak memory),
the wall time of the solve alone and of the whole forecast file (``write_forecast``: 29 hourly
fields of the day, netCDF), with the process's peak resident memory.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rasterio.features
from affine import Affine

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tasks.grid import Grid  # noqa: E402
from tasks.ingest.layers import read_layer  # noqa: E402
from tasks.ingest.region import RegionConfig  # noqa: E402

CHILD = """
import json, resource, sys, time
from pathlib import Path
import numpy as np
from tasks.ingest.region import RegionConfig
from tasks.ingest import synthetic as S
region = RegionConfig.load(sys.argv[1]); res = float(sys.argv[2]); out = Path(sys.argv[3])
t0 = time.perf_counter()
g = S.model_grid(region, res); w = S.model_water(region, g)
Fx, Fy = S.potential_faces(w, g, region.synthetic.sections)
t1 = time.perf_counter()
div = Fx[:, 1:] - Fx[:, :-1] + Fy[1:, :] - Fy[:-1, :]
del Fx, Fy
t2 = time.perf_counter()
S.write_forecast(region, "2026-06-03", out, resolution=res)
t3 = time.perf_counter()
print(json.dumps({"unknowns": int(w.sum()), "solve_s": t1 - t0, "forecast_s": t3 - t2,
                  "max_div": float(np.abs(div[w]).max()), "mib": out.stat().st_size / 2**20,
                  "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def water_cells(region, res: float, strip_cells: int = 2_000_000) -> tuple[int, int]:
    """(water cells, bounding raster cells) of the region box at ``res`` m, rasterised in row
    strips of at most ``strip_cells`` cells (cell-centre semantics, north-up strips)."""
    g = Grid.from_bounds(region.bounds, res, region.crs)
    gdf = read_layer(region.layers_path, region.water_layer, g.crs)
    shapes = list(gdf.geometry)
    rows = max(1, strip_cells // g.nx)
    y_top = g.y0 + g.ny * g.dy
    n = 0
    for r0 in range(0, g.ny, rows):
        h = min(rows, g.ny - r0)
        t = Affine(g.dx, 0, g.x0, 0, -g.dy, y_top - r0 * g.dy)
        n += int(rasterio.features.rasterize(shapes, out_shape=(h, g.nx), transform=t, all_touched=False,
                                             dtype=np.uint8).sum())
    return n, g.nx * g.ny


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--region", default=str(ROOT / "tasks/ingest/data/delta.yaml"))
    ap.add_argument("--cells", type=float, nargs="*", default=[2.0, 5.0, 10.0, 20.0])
    ap.add_argument("--forecast", type=float, nargs="*", default=[50.0, 20.0])
    a = ap.parse_args(argv)
    region = RegionConfig.load(a.region)
    print(f"region {region.region_id}: box {region.bounds} m")
    print(f"{'res_m':>6} {'water_cells':>12} {'box_cells':>12} {'water_km2':>10} {'count_s':>8}")
    for res in a.cells:
        t = time.perf_counter()
        n, total = water_cells(region, res)
        print(f"{res:6g} {n:12,d} {total:12,d} {n * res * res / 1e6:10.2f} {time.perf_counter() - t:8.1f}")
    print()
    print(f"{'res_m':>6} {'water':>10} {'solve_s':>8} {'forecast_s':>10} {'file_mib':>9} {'peak_mib':>9} {'max_div':>9}")
    with tempfile.TemporaryDirectory() as tmp:
        for res in a.forecast:
            out = Path(tmp) / f"f{res:g}.nc"
            p = subprocess.run([sys.executable, "-c", CHILD, a.region, str(res), str(out)], cwd=ROOT,
                               capture_output=True, text=True, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
            if p.returncode:
                raise SystemExit(p.stderr.strip().splitlines()[-1])
            r = json.loads(p.stdout.strip().splitlines()[-1])
            print(f"{res:6g} {r['unknowns']:10,d} {r['solve_s']:8.1f} {r['forecast_s']:10.1f} {r['mib']:9.1f} "
                  f"{r['peak_mib']:9.0f} {r['max_div']:9.1e}")


if __name__ == "__main__":
    main()
