"""What the passive drift time map (``v_drift``, tasks/solve/drift.py) costs per policy: one
streamline field and the daily's 9-push map (the forecast push and the margin's 8), on the
embedded Walnut Grove day, for every (tide phase x path variant) of the inputs or the first N.

    PYTHONPATH=. python benchmarks/drift_map.py                         # 10 m, 12 phases x 2 variants
    PYTHONPATH=. python benchmarks/drift_map.py --resolution 2 --policies 1 --rounds 1

The flow and the masks come from the inputs file (the solve is not needed: T_shore and the avoid
set are in it); the push is leeway x ``--wind`` (the shore's forecast wind; default calm, as the
embedded config). Prints one line per policy (cells outside the target, the step, seconds of one
field and of the 9-push map, medians of ``--rounds``) and the day's sum.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

# Run as a script, sys.path[0] is benchmarks/, whose catalog.py would shadow the catalog package.
ROOT = Path(__file__).resolve().parents[1]
sys.path[:] = [str(ROOT)] + [p for p in sys.path if Path(p or ".").resolve() != ROOT / "benchmarks"]

import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

from tasks.assimilate.windage import LeewaySettings, parse_wind  # noqa: E402
from tasks.grid import Grid  # noqa: E402
from tasks.ingest.region import RegionConfig, default_region_path  # noqa: E402
from tasks.ingest.stage import obtain_forecast, prepare_inputs  # noqa: E402
from tasks.solve.drift import (DRIFT_MARGIN_M_S, MAX_STEP_S, drift_target, drift_time,  # noqa: E402
                               expected_push, passive_drift_time)

DATE = "2026-06-03"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--resolution", type=float, default=10.0)
    ap.add_argument("--phases", type=int, default=12, help="equal clock windows, as benchmarks/daily.py")
    ap.add_argument("--policies", type=int, default=0, help="only the first N (phase x variant); 0: all")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--wind", default=None, help="SPEED@FROM_DEG: the shore's forecast wind (default calm)")
    a = ap.parse_args()
    region_path = str(default_region_path())
    region = RegionConfig.load(region_path)
    w = parse_wind(a.wind) if a.wind else None
    push = expected_push((w.speed_m_s, w.from_deg) if w else None, LeewaySettings().alpha0)
    tmp = Path(tempfile.mkdtemp(prefix="driftnav-bench-drift-"))
    print(f"# drift map benchmark {time.strftime('%Y-%m-%d %H:%M')} on {os.cpu_count()} cores, load "
          f"{os.getloadavg()[0]:.1f}; {a.resolution:g} m, push ({push[0]:+.3f}, {push[1]:+.3f}) m/s, "
          f"margin {DRIFT_MARGIN_M_S} m/s; workspace {tmp}")
    fc = obtain_forecast(region_path, DATE, None, str(tmp / "cache"))
    inp = prepare_inputs(region_path, fc["path"], DATE, a.resolution, a.phases, str(tmp / "run"))
    z = np.zeros((8, 8))
    drift_time(z + 0.1, z, np.eye(8, dtype=bool), spacing=(1.0, 1.0), margin_m_s=0.05)   # compile / load the cache
    jobs = [(p["name"], v) for v in region.path_variants for p in inp["phases"]]
    if a.policies:
        jobs = jobs[:a.policies]
    print(f"{'policy':<16}{'cells':>8}{'step s':>8}{'one field s':>13}{'9-push s':>10}")
    ones, nines = [], []
    with xr.open_dataset(inp["inputs_path"]) as ds:
        grid = Grid.from_attrs(ds.attrs)
        for phase, variant in jobs:
            sel = ds.sel(phase=phase)
            u, v = sel["u"].values, sel["v"].values
            target = drift_target(ds[f"t_shore_{variant}"].values, ds[f"avoid_{variant}"].values)
            speed = float(np.max(np.hypot(np.nan_to_num(u) + push[0], np.nan_to_num(v) + push[1])))
            step = min(MAX_STEP_S, 0.5 * min(grid.dx, grid.dy) / speed) if speed > 0 else MAX_STEP_S
            t1, t9 = [], []
            for _ in range(a.rounds):
                t0 = time.perf_counter()
                passive_drift_time(u, v, target, spacing=grid.spacing, push=push)
                t1.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                drift_time(u, v, target, spacing=grid.spacing, push=push, margin_m_s=DRIFT_MARGIN_M_S)
                t9.append(time.perf_counter() - t0)
            ones.append(statistics.median(t1))
            nines.append(statistics.median(t9))
            print(f"{variant + '/' + phase:<16}{int((~target).sum()):>8}{step:>8.2f}{ones[-1]:>13.3f}{nines[-1]:>10.3f}",
                  flush=True)
    print(f"{len(jobs)} policies: one field median {statistics.median(ones):.3f} s, 9-push median "
          f"{statistics.median(nines):.3f} s, 9-push sum {sum(nines):.1f} s (one thread); load {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
