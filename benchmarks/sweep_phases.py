"""Benchmark: where the stationary solver (``mttr(method="sweep")``) spends its time, per tide
phase of a region's day — the signed distance, ψ (the reachable set: Gauss–Seidel sweeps, their
count logged), the first ring and the heap loop — for V_shore and V_center of every phase and
path variant, with the arguments build_policy passes (inputs from prepare_inputs with N equal
clock windows, as ``benchmarks/daily.py --phases N`` builds them). ``--levelset P [P ...]``
also solves the listed phases (indices) by the level set (serial kernel) and prints |ΔV| and
the reachable-set difference beside the walls.

Run:  PYTHONPATH=. .venv/bin/python benchmarks/sweep_phases.py [--region junction|stylised]
      [--resolution 5] [--phases 12] [--only 0 3] [--levelset 0 5] [--workspace DIR]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tasks.ingest.region import RegionConfig, default_region_path, stylised_region_path  # noqa: E402
from tasks.ingest.stage import obtain_forecast, prepare_inputs  # noqa: E402
from tasks.solve import mttr  # noqa: E402
from tasks.solve.jobs import phase_bounds, phase_flow, read_phase_inputs  # noqa: E402
from tasks.solve.policy import map_problems  # noqa: E402
from tasks.solve.mttr import check_inputs  # noqa: E402
from tasks.solve.sweep import solve_stationary  # noqa: E402

DATE = "2026-06-03"


def problems(rp, resolution, phases, ws):
    """Yield (phase index, phase name, variant, map name, grid, u, v, mttr kwargs)."""
    region = RegionConfig.load(rp)
    params = region.policy
    fc = obtain_forecast(rp, DATE, None, str(Path(ws) / "cache"))
    inp = prepare_inputs(rp, fc["path"], DATE, resolution, phases, str(Path(ws) / "run"))
    for i, ph in enumerate(inp["phases"]):
        phase = ph["name"]
        for var in region.path_variants:
            ds = read_phase_inputs(inp["inputs_path"], phase, var)
            grid, u, v, ts, tc, av = phase_flow(ds, phase, var)
            problems = map_problems(t_shore=ts, t_center=tc, avoid=av, params=params,
                                    bounds=phase_bounds(ds, phase, params))
            for name, (target, kw) in problems.items():
                yield i, phase, var, name, grid, u, v, dict(target=target, accuracy=params.accuracy, **kw)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--region", choices=["junction", "stylised"], default="junction")
    ap.add_argument("--resolution", type=float, default=5.0)
    ap.add_argument("--phases", type=int, default=12, help="equal clock windows of the day")
    ap.add_argument("--only", type=int, nargs="*", help="phase indices to run (default all)")
    ap.add_argument("--maps", nargs="*", default=["v_shore", "v_center"])
    ap.add_argument("--levelset", type=int, nargs="*", default=[],
                    help="phase indices also solved by the level set (serial)")
    ap.add_argument("--workspace", help="keep the inputs here (reused by later runs)")
    a = ap.parse_args()
    rp = str(default_region_path() if a.region == "junction" else stylised_region_path())
    ws = a.workspace or tempfile.mkdtemp(prefix="driftnav-sweep-phases-")
    print(f"# {a.region} {a.resolution:g} m, {a.phases} clock phases; load {os.getloadavg()[0]:.2f}",
          flush=True)
    print("phase variant map | cells free | sd_s psi_s sweeps | ring_s heap_s pops | total_s | "
          "levelset_s reached ls/sw only |dV| med/p95/max")
    tot = 0.0
    for i, phase, var, name, grid, u, v, kw in problems(rp, a.resolution, a.phases, ws):
        if a.only is not None and i not in a.only or name not in a.maps:
            continue
        target, u_, v_, spacing, s, horizon, avoid = check_inputs(
            kw["target"], (u, v), grid.spacing, kw["control"], kw["disturbance"], kw["horizon"],
            kw["avoid"], kw["accuracy"])
        st = {}
        t0 = time.perf_counter()
        V, _ = solve_stationary(target, u_, v_, s, spacing, horizon, avoid, stats=st, rays=True)
        wall = time.perf_counter() - t0
        tot += wall
        line = (f"p{i:02d} {var} {name} | {target.size} {st['free_cells']} | {st['sd_s']:.2f} "
                f"{st['psi_s']:.2f} {st['psi_sweeps']} | {st['ring_s']:.2f} {st['heap_s']:.2f} "
                f"{st['pops']} | {wall:.2f}")
        if i in a.levelset:
            t0 = time.perf_counter()
            L = mttr(kw["target"], (u, v), spacing=grid.spacing, control=kw["control"],
                     disturbance=kw["disturbance"], horizon=kw["horizon"], avoid=kw["avoid"],
                     accuracy=kw["accuracy"], parallel=False)
            lw = time.perf_counter() - t0
            fl, fs = np.isfinite(L), np.isfinite(V)
            both = fl & fs & (L > 0)
            d = np.abs(L - V)[both]
            line += (f" | {lw:.2f} {fl.sum()} {(fl & ~fs).sum()}/{(fs & ~fl).sum()} "
                     f"{np.median(d):.2f}/{np.percentile(d, 95):.2f}/{d.max():.1f}")
        print(line, flush=True)
    print(f"# sweep total {tot:.1f} s; load {os.getloadavg()[0]:.2f}", flush=True)


if __name__ == "__main__":
    main()
