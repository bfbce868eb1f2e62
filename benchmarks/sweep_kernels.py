"""Benchmark: the stationary solver's kernels alone (tasks/solve/sweep.py: the first ring, ψ's
sweeps, the V heap and V's sweeps), on single maps of a daily run's inputs, this checkout
against another (default /work/main), with |ΔV| and the reachable set's difference.

Each map (``variant/phase``, V_shore or V_center) is solved by ``solve_stationary`` with the
arguments ``build_policy`` passes (``mttr(method="sweep")``: the region's policy parameters, the
phase's window bounds, ``rays=True``), in a fresh worker process per (checkout, map), the two
checkouts alternated map by map so that a burst of load hits both alike; ``--repeats N`` solves
each map N times in its worker and reports the median wall and stages (the stats are the
solver's own: ``ring_s``, ``psi_s``, ``heap_s`` = heap + V sweeps, ``pops``, ``v_sweeps``).
V is compared over the cells within the horizon: max |ΔV| (s), max |ΔV| / V and the cells
finite in only one of them.

Inputs: the ``inputs_*.nc`` a daily run writes under ``W/work/<region>/<date>/``, e.g. from
``python -m flows.cli daily --resolution 2 --method sweep --no-deploy --workers 2 --workspace W``.

Run:  PYTHONPATH=. .venv/bin/python benchmarks/sweep_kernels.py --inputs W/.../inputs_X.nc
      [--cases west/ebb6 west/ebb4 east/flood2] [--maps v_shore v_center] [--repeats 1]
      [--baseline /work/main | --baseline none]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# Run as a script, sys.path[0] is benchmarks/ (whose catalog.py would shadow the catalog
# package); the checkout comes from PYTHONPATH (a worker's is the checkout it times), this one last.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != ROOT / "benchmarks"] + [str(ROOT)]

import tasks  # noqa: E402
from tasks.ingest.region import RegionConfig, default_region_path  # noqa: E402
from tasks.solve.jobs import phase_bounds, phase_flow, read_phase_inputs  # noqa: E402
from tasks.solve.mttr import check_inputs  # noqa: E402
from tasks.solve.policy import map_problems  # noqa: E402
from tasks.solve.sweep import solve_stationary  # noqa: E402

CASES = ("west/ebb6", "west/ebb4", "east/flood2")
MAPS = ("v_shore", "v_center")
STAGES = ("sd_s", "psi_s", "ring_s", "heap_s")


def solve_one(inputs: str, case: str, name: str, repeats: int, out: str) -> dict:
    """Solve one map ``repeats`` times with the code first on sys.path; V saved to ``out``."""
    variant, phase = case.split("/")
    params = RegionConfig.load(default_region_path()).policy
    ds = read_phase_inputs(inputs, phase, variant)
    grid, u, v, ts, tc, av = phase_flow(ds, phase, variant)
    target, kw = map_problems(t_shore=ts, t_center=tc, avoid=av, params=params,
                              bounds=phase_bounds(ds, phase, params))[name]
    target, u, v, spacing, s, horizon, avoid = check_inputs(
        target, (u, v), grid.spacing, kw["control"], kw["disturbance"], kw["horizon"], kw["avoid"],
        params.accuracy)
    runs = []
    for _ in range(repeats):
        st = {}
        t0 = time.perf_counter()
        V, _ = solve_stationary(target, u, v, s, spacing, horizon, avoid, stats=st, rays=True)
        st["wall_s"] = time.perf_counter() - t0
        runs.append(st)
    np.save(out, V)
    med = {k: float(np.median([r[k] for r in runs])) for k in runs[0]}
    med.update(cells=int(target.size), s=float(s), load=os.getloadavg()[0], code=str(Path(tasks.__file__).parents[1]))
    return med


def worker(code: str, inputs: str, case: str, name: str, repeats: int, out: str) -> dict:
    """solve_one in a fresh process whose sys.path starts at ``code``."""
    env = dict(os.environ, PYTHONPATH=code)
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--inputs", inputs, "--cases", case,
           "--maps", name, "--repeats", str(repeats), "--out", out]
    r = subprocess.run(cmd, env=env, cwd=code, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"worker for {code} {case} {name} failed:\n{r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def compare(Va: np.ndarray, Vb: np.ndarray) -> tuple[float, float, int, int]:
    """(max |ΔV| s, max |ΔV|/V, cells finite in a only, in b only)."""
    fa, fb = np.isfinite(Va), np.isfinite(Vb)
    both = fa & fb
    d = np.abs(Va[both] - Vb[both])
    rel = d / np.maximum(np.maximum(Va[both], Vb[both]), 1e-300)
    return (float(d.max()) if d.size else 0.0, float(rel.max()) if d.size else 0.0,
            int((fa & ~fb).sum()), int((fb & ~fa).sum()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", required=True, help="a daily run's inputs_*.nc")
    ap.add_argument("--cases", nargs="*", default=list(CASES), help="variant/phase, e.g. west/ebb6")
    ap.add_argument("--maps", nargs="*", default=list(MAPS), choices=MAPS)
    ap.add_argument("--repeats", type=int, default=1, help="solves per map and checkout (median)")
    ap.add_argument("--baseline", default="/work/main", help="the other checkout, or 'none'")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        print(json.dumps(solve_one(a.inputs, a.cases[0], a.maps[0], a.repeats, a.out)))
        return
    codes = [("this", str(ROOT))] + ([] if a.baseline == "none" else [("base", str(Path(a.baseline).resolve()))])
    tmp = tempfile.mkdtemp(prefix="driftnav-sweep-kernels-")
    print(f"# sweep kernels: {', '.join(f'{k}={c}' for k, c in codes)}; inputs {a.inputs}; repeats {a.repeats}; "
          f"load {os.getloadavg()[0]:.2f}; {time.strftime('%H:%M:%S', time.gmtime())} UTC", flush=True)
    print("| map | code | free cells | pops | v_sweeps | psi_sweeps | sd (s) | ψ (s) | ring (s) | heap+sweeps (s) "
          "| wall (s) | µs/pop | max \\|ΔV\\| (s) | max \\|ΔV\\|/V | reach only this / only base |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    ratios = []
    for case in a.cases:
        for name in a.maps:
            res, Vs = {}, {}
            for k, code in (codes if len(ratios) % 2 == 0 else codes[::-1]):  # alternate who goes first
                out = os.path.join(tmp, f"{k}_{case.replace('/', '_')}_{name}.npy")
                res[k] = worker(code, a.inputs, case, name, a.repeats, out)
                if Path(res[k]["code"]).resolve() != Path(code):
                    raise RuntimeError(f"the worker for {code} imported tasks from {res[k]['code']}")
                Vs[k] = np.load(out)
            for k, _ in codes:
                r = res[k]
                line = (f"| {case} {name} | {k} | {r['free_cells']} | {r['pops']:.0f} | {r['v_sweeps']:.0f} | "
                        f"{r['psi_sweeps']:.0f} | {r['sd_s']:.3f} | {r['psi_s']:.3f} | {r['ring_s']:.3f} | "
                        f"{r['heap_s']:.3f} | {r['wall_s']:.3f} | {1e6 * r['heap_s'] / max(r['pops'], 1):.2f} |")
                if k == "this" and "base" in Vs:
                    dv, rel, oa, ob = compare(Vs["this"], Vs["base"])
                    line += f" {dv:.3g} | {rel:.2g} | {oa} / {ob} |"
                else:
                    line += " | | |"
                print(line, flush=True)
            if "base" in res:
                ratios.append((f"{case} {name}", res["this"]["heap_s"] / res["base"]["heap_s"],
                               res["this"]["wall_s"] / res["base"]["wall_s"]))
    for what, rh, rw in ratios:
        print(f"# {what}: heap+sweeps this/base {rh:.3f}, wall this/base {rw:.3f}")
    if ratios:
        print(f"# sum heap this/base over maps: median ratio heap {np.median([r[1] for r in ratios]):.3f}, "
              f"wall {np.median([r[2] for r in ratios]):.3f}; load {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
