"""1 million GPS fixes through parse -> QC -> passive velocities (goal: < 10 s on 2 cores).

Input: 100 drifters x 10 000 fixes (2 s, 5.6 h each) as fix-log JSON Lines (``hardware.fixlog``
layout), drifting at ~0.5 m/s with 3 m GPS noise, every tenth minute actuated, 1 % dropouts,
0.1 % malformed lines. Generated once (not timed), then the three steps are timed ``--repeat``
times; the table gives the median wall time and CPU time per step (the machine is shared: CPU
time shows the work, wall time what a user waits). Last line:
``fixes=N seconds=T`` (median wall time of the three steps together).

    .venv/bin/python benchmarks/assimilate.py [--fixes 1000000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def make_log(n_fixes: int, drifters: int = 100, seed: int = 0) -> bytes:
    """Fix-log bytes of ``drifters`` drifters (see the module docstring); metres -> lon/lat with pyproj."""
    from pyproj import Transformer

    rng = np.random.default_rng(seed)
    per = n_fixes // drifters
    inv = Transformer.from_crs("EPSG:32610", "EPSG:4326", always_xy=True)
    t0 = 1780506000  # 2026-06-03T17:00:00Z
    out = []
    for d in range(drifters):
        k = np.arange(per)
        x = 629600 + 20 * np.sin(k / 500) + rng.normal(0, 3, per)
        y = 4232400 + 0.5 * 2 * k % 3000 + rng.normal(0, 3, per)
        lon, lat = inv.transform(x, y)
        act = (k // 30) % 10 == 9
        drop = rng.random(per) < 0.01
        boot = f"{rng.integers(0, 2**63):016x}{rng.integers(0, 2**63):016x}"
        for i in range(per):
            t = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t0 + 2 * i)) + ".000Z"
            mode = "actuate" if act[i] else "drift"
            pos = "" if drop[i] else f'"lat":{float(lat[i])!r},"lon":{float(lon[i])!r},'
            extra = ',"heading":90.0,"thrust":0.6' if act[i] else ',"thrust":0.0'
            out.append(f'{{"drifter":"fsn-{d:03d}","boot":"{boot}","seq":{i},"t":"{t}",{pos}"fix":{0 if drop[i] else 1},'
                       f'"sats":9,"hdop":0.9,"mode":"{mode}"{extra},"policy":"p"}}')
    bad = rng.choice(len(out), size=max(1, len(out) // 1000), replace=False)
    for j in bad:
        out[j] = out[j][: len(out[j]) // 2]  # truncated line
    return ("\n".join(out) + "\n").encode()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fixes", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)

    from tasks.assimilate.parse import parse_logs
    from tasks.assimilate.passive import passive_velocities
    from tasks.assimilate.qc import qc_fixes
    from tasks.ingest.region import RegionConfig, default_region_path, region_grid

    region = RegionConfig.load(default_region_path())
    bounds = region_grid(region).bounds
    t = time.perf_counter()
    data = make_log(args.fixes)
    print(f"generated {args.fixes} fix lines ({len(data) / 1e6:.0f} MB) in {time.perf_counter() - t:.1f} s (not timed)")
    rows = {"parse": [], "qc": [], "passive": [], "total": []}
    cpu = {k: [] for k in rows}
    for _ in range(args.repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        parsed = parse_logs([("bench", data)], region=region)
        w1, c1 = time.perf_counter(), time.process_time()
        q = qc_fixes(parsed.fixes, region_bounds=bounds, now="2026-06-05T00:00:00Z")
        w2, c2 = time.perf_counter(), time.process_time()
        pv = passive_velocities(q)
        w3, c3 = time.perf_counter(), time.process_time()
        for k, (a, b, ca, cb) in {"parse": (w0, w1, c0, c1), "qc": (w1, w2, c1, c2), "passive": (w2, w3, c2, c3),
                                  "total": (w0, w3, c0, c3)}.items():
            rows[k].append(b - a)
            cpu[k].append(cb - ca)
    print(f"lines {len(parsed.fixes) + len(parsed.quarantined)}, fixes {len(parsed.fixes)}, quarantined {len(parsed.quarantined)}, "
          f"velocities {len(pv.velocities)}, actuated {pv.report['actuated']}, guard {pv.report['guard']}")
    print(f"{'step':10s} {'wall median s':>14s} {'wall min s':>11s} {'cpu median s':>13s}")
    for k in rows:
        print(f"{k:10s} {statistics.median(rows[k]):14.2f} {min(rows[k]):11.2f} {statistics.median(cpu[k]):13.2f}")
    print(f"fixes={len(parsed.fixes)} seconds={statistics.median(rows['total']):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
