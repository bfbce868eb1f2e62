"""Wall time of the daily flow on the embedded scenario, split into stages, and the cost of the
orchestration (Prefect + dask) measured against the same work run as plain function calls.

    .venv/bin/python benchmarks/daily.py                      # 2 m cells, 12 phases x 2 variants
    .venv/bin/python benchmarks/daily.py --scaling-only --scaling-repeat 5    # 1 vs 2 workers at 5 m
    .venv/bin/python benchmarks/daily.py --method levelset sweep --method-rounds 2   # the solvers
    .venv/bin/python benchmarks/daily.py --drift-rounds 3 --resolution 10 # what v_drift costs the day

Prints tables: (1) stages of the flow run and of the plain run, overhead = flow - plain;
(2) solve throughput with 1 and 2 worker threads (plain runs, ``--scaling-repeat`` rounds of
1 then 2 workers, before the Prefect test server starts; medians and the per-round range)
and the peak resident memory of each.
With two or more ``--method`` values it runs only (3): the plain day once per method per round,
the methods alternating within a round (same process, same load), medians of the rounds and the
per-round ratio to the first method, and |ΔV| between each method's policies and the first's
(cells both reach; round 1).
With ``--drift-rounds N`` it runs only (4): the plain day with and without the passive drift
time map (``v_drift``, which the daily writes into every policy), alternating within a round;
medians, the per-round ratio, and the sum of the jobs' drift-map seconds.
Each run uses a fresh workspace so nothing is served from the policy cache.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

# Run as a script, sys.path[0] is benchmarks/, whose catalog.py would shadow the catalog package.
ROOT = Path(__file__).resolve().parents[1]
sys.path[:] = [str(ROOT)] + [p for p in sys.path if Path(p or ".").resolve() != ROOT / "benchmarks"]
os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")

import numpy as np  # noqa: E402

from benchmarks.peak_rss import PeakRSS  # noqa: E402

DATE = "2026-06-03"


def plain_run(ws: Path, resolution: float, phases: int, workers: int, method: str = "levelset",
              drift: bool = True) -> dict:
    """The daily work without Prefect or dask: same functions, a thread pool for the solves;
    ``method``: the policy solver (PolicyParams.method); ``drift``: each policy with its passive
    drift time map, as the daily writes it (False: without, the day before the map)."""
    from flows.policies import policy_params
    from tasks.ingest.region import RegionConfig, default_region_path
    from tasks.ingest.stage import obtain_forecast, prepare_inputs
    from tasks.solve.jobs import region_drift_settings, solve_policy_job
    from tasks.vocab import PolicyParams

    region_path = str(default_region_path())
    region = RegionConfig.load(region_path)
    t = {}
    t0 = time.perf_counter()
    fc = obtain_forecast(region_path, DATE, None, str(ws / "cache"))
    t["pull"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    inp = prepare_inputs(region_path, fc["path"], DATE, resolution, phases, str(ws / "run"))
    t["ingest"] = time.perf_counter() - t0
    params = PolicyParams(**policy_params(region, {"method": method}))
    jobs = [(p["name"], v) for v in region.path_variants for p in inp["phases"]]
    t0 = time.perf_counter()

    def solve_and_plot(job):   # as flows.steps.solve_policy: the job draws its PNG from memory
        return solve_policy_job(inp["inputs_path"], job[0], job[1], params, ws / "run" / "policies",
                                drift=region_drift_settings(region, resolution) if drift else None, figure=True)

    with ThreadPoolExecutor(workers) as pool:
        results = list(pool.map(solve_and_plot, jobs))
    t["solve+plot"] = time.perf_counter() - t0
    t["total"] = sum(t.values())
    return {"timings": t, "n": len(jobs), "solve_s": sum(r["seconds"] for r in results),
            "drift_s": sum(r["drift_seconds"] for r in results),
            "cells": int(inp["grid"]["grid_nx"]) * int(inp["grid"]["grid_ny"]),
            "policies": {(j[0], j[1]): r["path"] for j, r in zip(jobs, results)}}


def flow_run(ws: Path, resolution: float, phases: int, workers: int, method: str = "levelset") -> dict:
    from flows.daily import run_daily

    t0 = time.perf_counter()
    r = run_daily(workers=workers, workspace=str(ws), date=DATE, resolution=resolution, clock_windows=phases,
                  thresholds={"method": method} if method != "levelset" else None,
                  progress=False)   # the same equal clock windows as the plain calls' prepare_inputs
    r["wall"] = time.perf_counter() - t0
    return r


def warm_up() -> None:
    """Compile (or load from cache) the numba kernels once, outside every measurement."""
    from tasks.solve import mttr

    tgt = np.zeros((16, 16), bool)
    tgt[8, 8] = True
    for acc in ("high", "very_high"):
        mttr(tgt, (np.zeros((16, 16)), np.zeros((16, 16))), spacing=1.0, control=1.0, horizon=5.0,
             accuracy=acc, parallel=False)
    mttr(tgt, (np.full((16, 16), 1.5), np.zeros((16, 16))), spacing=1.0, control=1.0, horizon=5.0,
         avoid=np.eye(16, dtype=bool) & ~tgt, method="sweep")   # the stationary kernels, rim included
    from tasks.solve.drift import drift_time

    drift_time(np.full((16, 16), 0.2), np.zeros((16, 16)), tgt, spacing=(1.0, 1.0), margin_m_s=0.05)   # v_drift


def dv_stats(a: str, b: str) -> dict:
    """|ΔV| (s) between two policy files over the cells both reach, per map: median, p95, max;
    and the cells only one of them reaches."""
    from tasks.solve.policy import read_policy

    pa, pb = read_policy(a), read_policy(b)
    out = {}
    for name in ("v_shore", "v_center"):
        va, vb = pa[name].values, pb[name].values
        fa, fb = np.isfinite(va), np.isfinite(vb)
        both = fa & fb
        d = np.abs(va[both] - vb[both])
        out[name] = (float(np.median(d)), float(np.percentile(d, 95)), float(d.max()),
                     int(np.count_nonzero(fa & ~fb)), int(np.count_nonzero(fb & ~fa)), int(both.sum()))
    return out


def compare_methods(tmp: Path, a) -> None:
    """(3): the plain day per method, alternating within each round; medians and ratios."""
    print(f"\n## daily at {a.resolution:g} m, {a.phases} phases x 2 variants, plain runs, {a.workers} workers, "
          f"methods {' '.join(a.method)} alternating, {a.method_rounds} round(s)")
    print(f"{'round':>6}{'method':>10}{'ingest s':>10}{'solve+plot s':>14}{'total s':>10}{'sum solve s':>13}"
          f"{'peak RSS MiB':>14}")
    runs: dict = {m: [] for m in a.method}
    for k in range(a.method_rounds):
        for m in a.method:
            with PeakRSS() as mem:
                r = plain_run(tmp / f"method-{m}-{k}", a.resolution, a.phases, a.workers, m)
            runs[m].append(r)
            t = r["timings"]
            print(f"{k + 1:>6}{m:>10}{t['ingest']:>10.1f}{t['solve+plot']:>14.1f}{t['total']:>10.1f}"
                  f"{r['solve_s']:>13.1f}{mem.peak_mib:>14.0f}", flush=True)
    first = a.method[0]
    print(f"{'method':>10}{'total median s':>16}{'solve+plot median s':>21}{'total / ' + first:>18}{'per round':>14}")
    for m in a.method:
        tot = [r["timings"]["total"] for r in runs[m]]
        ratio = [x / y["timings"]["total"] for x, y in zip(tot, runs[first])]
        print(f"{m:>10}{statistics.median(tot):>16.1f}{statistics.median(r['timings']['solve+plot'] for r in runs[m]):>21.1f}"
              f"{statistics.median(ratio):>18.3f}{min(ratio):>7.3f}-{max(ratio):.3f}")
    for m in a.method[1:]:
        print(f"\n|dV| {m} vs {first}, round 1, cells both reach (s): map median/p95/max; cells only {first} / only {m}")
        rows = {name: [] for name in ("v_shore", "v_center")}
        for job, path in runs[m][0]["policies"].items():
            st = dv_stats(runs[first][0]["policies"][job], path)
            for name in rows:
                rows[name].append(st[name])
        for name, st in rows.items():
            med = np.array([x[0] for x in st])
            p95 = np.array([x[1] for x in st])
            mx = np.array([x[2] for x in st])
            print(f"  {name}: median of the policies' medians {np.median(med):.2f}, p95 {np.median(p95):.2f} "
                  f"(range {p95.min():.2f}-{p95.max():.2f}), max {mx.max():.1f}; "
                  f"reached only by {first} {sum(x[3] for x in st)}, only by {m} {sum(x[4] for x in st)} "
                  f"of {sum(x[5] for x in st)} both")


def compare_drift(tmp: Path, a) -> None:
    """(4): the plain day with and without v_drift, alternating within each round; medians and
    the per-round ratio with / without."""
    print(f"\n## daily at {a.resolution:g} m, {a.phases} phases x 2 variants, plain runs, {a.workers} workers, "
          f"with and without v_drift alternating, {a.drift_rounds} round(s)")
    print(f"{'round':>6}{'v_drift':>9}{'ingest s':>10}{'solve+plot s':>14}{'total s':>10}{'sum solve s':>13}"
          f"{'sum drift s':>13}")
    runs: dict = {False: [], True: []}
    for k in range(a.drift_rounds):
        for d in (False, True):
            r = plain_run(tmp / f"drift-{int(d)}-{k}", a.resolution, a.phases, a.workers, a.method[0], drift=d)
            runs[d].append(r)
            t = r["timings"]
            print(f"{k + 1:>6}{'yes' if d else 'no':>9}{t['ingest']:>10.1f}{t['solve+plot']:>14.1f}{t['total']:>10.1f}"
                  f"{r['solve_s']:>13.1f}{r['drift_s']:>13.1f}", flush=True)
    tot = {d: [r["timings"]["total"] for r in runs[d]] for d in runs}
    ratio = [x / y for x, y in zip(tot[True], tot[False])]
    print(f"total median: without {statistics.median(tot[False]):.1f} s, with {statistics.median(tot[True]):.1f} s; "
          f"with / without {statistics.median(ratio):.3f} (per round {min(ratio):.3f}-{max(ratio):.3f}); "
          f"drift maps {statistics.median(r['drift_s'] for r in runs[True]):.1f} s summed over the jobs (median)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--resolution", type=float, default=2.0)
    ap.add_argument("--phases", type=int, default=12)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scaling-resolution", type=float, default=5.0)
    ap.add_argument("--scaling-phases", type=int, default=4)
    ap.add_argument("--scaling-only", action="store_true")
    ap.add_argument("--scaling-repeat", type=int, default=3, help="rounds of (1 worker, 2 workers)")
    ap.add_argument("--method", nargs="+", default=["levelset"], choices=("levelset", "sweep"),
                    help="policy solver(s); two or more: only the alternating comparison (3)")
    ap.add_argument("--method-rounds", type=int, default=1, help="rounds of the comparison (3)")
    ap.add_argument("--drift-rounds", type=int, default=0,
                    help="rounds of the day with and without v_drift (4); > 0: only that comparison")
    a = ap.parse_args()
    from prefect.testing.utilities import prefect_test_harness

    from tasks.numba_target import prefer_wide_vectors

    prefer_wide_vectors()  # as the CLI does: before any numba function exists in this process
    warm_up()
    tmp = Path(tempfile.mkdtemp(prefix="driftnav-bench-daily-"))
    from tasks.solve.threads import pool_workers, usable_cores

    print(f"# daily benchmark {time.strftime('%Y-%m-%d %H:%M')} on {os.cpu_count()} cores, workspace {tmp}")
    n = pool_workers(a.workers)
    print(f"threads x workers: 1 kernel thread per solve (serial nogil, parallel=False) x {n} dask worker "
          f"threads = {n} <= {usable_cores()} usable cores (flows/daily.py make_task_runner, "
          f"tasks.solve.threads.pool_workers; --workers {a.workers} asked)")
    if len(a.method) > 1:
        return compare_methods(tmp, a)
    if a.drift_rounds > 0:
        return compare_drift(tmp, a)
    # The scaling runs are plain calls: they run before the Prefect test server starts, whose
    # process and background loops would otherwise share the 2 cores with them (measured
    # 2026-12-21: 2-worker wall 6.7-8.3 s inside the harness against 5.9-6.5 s outside).
    print(f"\n## solve scaling at {a.scaling_resolution:g} m, {a.scaling_phases} phases x 2 variants (plain runs, "
          f"{a.scaling_repeat} rounds of 1 then 2 workers; medians)")
    print(f"{'workers':>8}{'solve+plot s':>13}{'speed-up':>10}{'per round':>18}{'peak RSS MiB':>14}{'growth MiB':>12}")
    walls: dict = {1: [], 2: []}
    mems: dict = {1: [], 2: []}
    for k in range(a.scaling_repeat):
        for w in (1, 2):
            with PeakRSS() as mem:
                s = plain_run(tmp / f"scale{w}-{k}", a.scaling_resolution, a.scaling_phases, w, a.method[0])
            walls[w].append(s["timings"]["solve+plot"])
            mems[w].append((mem.peak_mib, mem.growth_mib))
    per_round = [one / two for one, two in zip(walls[1], walls[2])]
    base = statistics.median(walls[1])
    for w in (1, 2):
        med = statistics.median(walls[w])
        rounds = "" if w == 1 else f"{min(per_round):.2f}-{max(per_round):.2f}"
        print(f"{w:>8}{med:>13.1f}{base / med:>10.2f}{rounds:>18}{max(m[0] for m in mems[w]):>14.0f}"
              f"{max(m[1] for m in mems[w]):>12.0f}")
    if a.scaling_only:
        return
    t0 = time.perf_counter()
    with prefect_test_harness(server_startup_timeout=180):
        print(f"ephemeral Prefect test server start: {time.perf_counter() - t0:.1f} s (one-off per process, "
              "not part of a served run)")
        with PeakRSS() as mem_f:
            f = flow_run(tmp / "flow", a.resolution, a.phases, a.workers, a.method[0])
        with PeakRSS() as mem_p:
            p = plain_run(tmp / "plain", a.resolution, a.phases, a.workers, a.method[0])
        print(f"\n## daily at {a.resolution:g} m, {a.phases} phases x 2 variants = {p['n']} policies, "
              f"{p['cells']} cells, {a.workers} workers, method {a.method[0]}")
        print(f"{'stage':<10}{'flow s':>10}{'plain s':>10}")
        for k in ("pull", "ingest", "solve+plot", "register"):
            print(f"{k:<10}{f['timings'].get(k, 0.0):>10.1f}{p['timings'].get(k, 0.0):>10.1f}")
        print(f"{'total':<10}{f['wall']:>10.1f}{p['timings']['total']:>10.1f}")
        over = f["wall"] - p["timings"]["total"] - f["timings"].get("register", 0.0)
        print(f"orchestration overhead (flow - plain - register): {over:.1f} s = {100 * over / f['wall']:.1f} % "
              f"of the flow; sum of solve times {p['solve_s']:.1f} s; peak RSS flow {mem_f.peak_mib:.0f} MiB, "
              f"plain {mem_p.peak_mib:.0f} MiB")


if __name__ == "__main__":
    main()
