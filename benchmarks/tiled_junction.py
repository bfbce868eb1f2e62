"""The embedded junction on the tiled path against one whole solve: is the tiled path slower?

    PYTHONPATH=. .venv/bin/python benchmarks/tiled_junction.py [--resolution M] [--repeats N]
        [--tile CELLS] [--workers N] [--method levelset|sweep]

One policy's two maps (V_shore, V_center of the first path variant, first of 2 tide phases, the
daily flow's parameters and window bounds) from the synthetic forecast of 2026-06-03. Whole: what
a daily job does, the phase's slice read from the inputs file (tasks.solve.jobs.read_phase_inputs)
and mttr with the serial kernel, in this process. Tiled: tasks.solve.tiled.tiled_mttr over a
LocalCluster of worker processes, with one tile over the grid (``--tile`` default: the grid's
longer side, solved as one task) and, once, with ``--tile`` 256 tiles (rounds and halos). The two
are run in pairs ``--repeats`` times, the order within a pair alternated (whole first, then
tiled first: a burst of the host's load, or whatever the first of two runs pays, falls on both
sides alike); medians, the ratio of the medians and the median of the pairs' ratios, and the
tiled side's overhead: its wall less its tasks' own (the task dispatch, the V sent back and
assembled; the tile file's read is inside the task, as the whole side's read is in its wall).
On this 2-core host one solve's wall moves by ±20 % from run to run (docs/benchmarks.md), so a
5 % question needs ~15 pairs. ``--method sweep``:
both sides the stationary sweep (mttr's method); the one-tile runs solve the policy as the tiled
day does (tasks.solve.tiled_sweep.tiled_sweeps, as tasks.solve.tiled_policy.solve_tiled_policies
calls it: on one tile the two maps in one task, one read of the tile file as the whole side's one
read of the phase), the 256-cell tiles one tiled_sweep a map, one after the other.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:] = [str(ROOT)] + [p for p in sys.path if Path(p or ".").resolve() != ROOT / "benchmarks"]

import xarray as xr  # noqa: E402

from tasks.grid import Grid  # noqa: E402
from tasks.ingest.inputs import build_inputs, write_inputs  # noqa: E402
from tasks.ingest.region import RegionConfig, default_region_path  # noqa: E402
from tasks.ingest.synthetic import write_forecast  # noqa: E402
from tasks.solve.jobs import phase_bounds, read_phase_inputs  # noqa: E402
from tasks.solve.mttr import mttr  # noqa: E402
from tasks.solve.tiled import assemble, tiled_client, tiled_mttr  # noqa: E402
from tasks.solve.tiled_policy import policy_maps  # noqa: E402
from tasks.solve.tiled_sweep import tiled_sweep, tiled_sweeps  # noqa: E402
from tasks.solve.tiles_files import tiles_from_inputs  # noqa: E402
from tasks.warm import compile_family  # noqa: E402

DATE = "2026-06-03"


def whole(inputs, phase, variant, maps, method="levelset") -> tuple[float, dict]:
    t = time.perf_counter()
    sel = read_phase_inputs(inputs, phase, variant).isel(phase=0)
    spacing = Grid.from_attrs(sel.attrs).spacing
    u = np.ascontiguousarray(sel["u"].values, dtype=np.float64)
    v = np.ascontiguousarray(sel["v"].values, dtype=np.float64)
    out = {}
    for name, m in maps.items():
        out[name] = mttr(sel[m.target].values.astype(bool), (u, v), spacing=spacing, control=m.control,
                         disturbance=m.disturbance, horizon=m.horizon, accuracy=m.accuracy, parallel=False,
                         avoid=sel[m.avoid].values.astype(bool) if m.avoid else None, progress=False,
                         method=method)
    return time.perf_counter() - t, out


def tiled(index, maps, client, method="levelset", policy=True) -> tuple[float, dict, int, float]:
    """(wall s, V per map, tasks, the tasks' own wall s). ``policy``: the two maps as the tiled
    day solves a policy (the sweep by tiled_sweeps, whose single tile solves them in one task;
    the level set one map at a time); else one tiled_sweep call a map, one after the other."""
    t = time.perf_counter()
    out, tasks, own = {}, 0, 0.0
    if method == "sweep" and policy:
        names = list(maps)
        solved = ((names[j], r) for j, r in tiled_sweeps(index, [maps[n] for n in names], client))
    else:
        solved = ((name, tiled_sweep(index, m, client) if method == "sweep" else tiled_mttr(index, m, client))
                  for name, m in maps.items())
    for name, r in solved:
        out[name] = assemble(index, r["V"])
        tasks += r["tasks"]
        own += sum(c[1] for c in r["cost"].values())
    return time.perf_counter() - t, out, tasks, own


def max_dv(a: dict, b: dict) -> float:
    worst = 0.0
    for k in a:
        if not np.array_equal(np.isinf(a[k]), np.isinf(b[k])):
            return float("inf")
        fin = np.isfinite(a[k])
        if fin.any():
            worst = max(worst, float(np.max(np.abs(a[k][fin] - b[k][fin]))))
    return worst


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=float, default=2.0, help="cell size (m)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--tile", type=int, default=None, help="tile core cells (default: one tile over the grid)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--method", choices=("levelset", "sweep"), default="levelset")
    a = ap.parse_args(argv)
    region = RegionConfig.load(default_region_path())
    with tempfile.TemporaryDirectory() as tmp, tiled_client(None, a.workers) as client:
        tmp = Path(tmp)
        fc = write_forecast(region, DATE, tmp / "forecast.nc")
        inputs = write_inputs(build_inputs(region, fc, DATE, resolution=a.resolution, n_phases=2), tmp / "inputs.nc")
        with xr.open_dataset(inputs, engine="netcdf4") as ds:
            phase = str(ds["phase"].values[0])
            bounds = phase_bounds(ds, phase, region.policy)
            shape = ds["water"].shape
        variant = next(iter(region.path_variants))
        one = tiles_from_inputs(inputs, tmp / "one", tile=a.tile or max(shape), halo=72)
        many = tiles_from_inputs(inputs, tmp / "many", tile=256, halo=72)
        maps_one = policy_maps(str(tmp / "one"), variant, phase, region.policy, bounds)
        maps_many = policy_maps(str(tmp / "many"), variant, phase, region.policy, bounds)
        client.run(compile_family, "solve-sweep" if a.method == "sweep" else "solve-serial")  # every worker's
        whole(inputs, phase, variant, maps_one, a.method)  # kernels, and this process's, loaded before
        tiled(one, maps_one, client, a.method)             # the timed runs
        w_s, t_s, over = [], [], []
        for k in range(a.repeats):
            for side in ("whole", "tiled") if k % 2 == 0 else ("tiled", "whole"):
                if side == "whole":
                    s, ref = whole(inputs, phase, variant, maps_one, a.method)
                    w_s.append(s)
                else:
                    s, got, tasks, own = tiled(one, maps_one, client, a.method)
                    t_s.append(s)
                    over.append(s - own)
        many_s, got_many, many_tasks, _ = tiled(many, maps_many, client, a.method, policy=False)
    mw, mt = statistics.median(w_s), statistics.median(t_s)
    print(f"method {a.method}: junction {region.region_id} at {a.resolution:g} m, grid {shape[0]} x {shape[1]}, {variant} {phase}, "
          f"V_shore + V_center, {a.repeats} pairs (s): whole {' '.join(f'{x:.2f}' for x in w_s)}; "
          f"tiled ({len(one.tiles)} tile, {tasks} tasks) {' '.join(f'{x:.2f}' for x in t_s)}")
    print(f"median of the pairs' ratios {statistics.median(t / w for t, w in zip(t_s, w_s)):.3f}; the tiled side's "
          f"overhead (wall less its tasks' own) median {statistics.median(over):.3f} s "
          f"({' '.join(f'{x:.2f}' for x in over)})")
    print(f"{len(many.tiles)} tiles of 256 cells, halo 72: {many_s:.1f} s ({many_tasks} tasks, "
          f"{many_s / mw:.2f} x whole), max |dV| {max_dv(ref, got_many):.1e} s")
    print(f"whole_s={mw:.2f} tiled_s={mt:.2f} ratio={mt / mw:.3f} max_dv={max_dv(ref, got):.1e}")


if __name__ == "__main__":
    main()
