"""On-board benchmarks: signed policy-file sizes, and the drifter simulator's speed.

    .venv/bin/python benchmarks/onboard.py                         # sizes at 10/5/2 m + sim 30 x 5 h
    .venv/bin/python benchmarks/onboard.py --resolutions 10 5 --max-phases-fine 2 --sim-hours 1

(1) Sizes: the embedded region's policies of one path variant, built by the real pipeline
(synthetic forecast -> build_inputs -> solve_policy_job, the daily flow's stage jobs) at each
resolution, packed by ``hardware.policy_file.encode``: bytes per phase (median, max) and per
drifter-day (one variant, every phase of the day), next to the netCDF policy and what zlib -9
would give on the same byte planes instead of zstandard -19. At resolutions <= 2 m only the first
``--max-phases-fine`` phases are solved (each 2 m solve takes minutes on a busy 2-core machine);
the drifter-day figure then is the measured median x the day's phase count, marked "est.".
(2) Simulator: N drifters x H hours of 2 s fixes on the embedded scenario (the real controller
per drifter, the logs written), wall and CPU seconds; goal 30 x 5 h < 60 s on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
import zlib
from datetime import datetime, timedelta, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:] = [str(ROOT)] + [p for p in sys.path if Path(p or ".").resolve() != ROOT / "benchmarks"]

DATE = "2026-06-03"
CREATED = datetime(2026, 6, 1, tzinfo=timezone.utc)
EXPIRES = datetime(2026, 6, 10, tzinfo=timezone.utc)


def zlib_size(ds) -> int:
    """Bytes the file would have with zlib -9 on the same planes (header length kept)."""
    import numpy as np

    from hardware import policy_file as pf

    avoid = ds["avoid"].values.astype(bool)
    total = 0
    for name in pf.ARRAYS:
        if name in ("avoid", "t_shore"):
            raw = np.packbits(ds[name].values.astype(bool).reshape(-1)).tobytes()
        else:
            vals = ds[name].values.astype(np.float64)[~avoid]
            if name == "bearing":
                vals = np.where(np.isfinite(vals), np.mod(vals, 360.0), np.nan)
                codes = pf._codes(vals, pf.BEARING_STEP_DEG)
                codes[codes == round(360.0 / pf.BEARING_STEP_DEG)] = 0
            else:
                codes = pf._codes(vals, pf._v_step(vals))
            raw = pf._pack16(codes)
        total += len(zlib.compress(raw, 9))
    return total


def sizes(resolutions, variant: str, max_fine: int, work: Path) -> list[dict]:
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    from hardware.policy_file import decode, encode, read_header
    from tasks.ingest import build_inputs
    from tasks.ingest.inputs import write_inputs
    from tasks.ingest.region import RegionConfig, default_region_path
    from tasks.ingest.synthetic import write_forecast
    from tasks.solve.jobs import solve_policy_job
    from tasks.solve.policy import read_policy

    region = RegionConfig.load(default_region_path())
    key = Ed25519PrivateKey.generate()
    fc = write_forecast(region, DATE, work / "forecast.nc")
    rows = []
    for res in resolutions:
        t0 = time.perf_counter()
        ds = build_inputs(region, fc, DATE, resolution=res)
        inputs = write_inputs(ds, work / f"inputs_{res:g}.nc")
        phases = [str(p) for p in ds["phase"].values]
        chosen = phases if res > 2.0 else phases[:max_fine]
        sizes_, nc_sizes, z_sizes, t_enc, t_dec = [], [], [], [], []
        for ph in chosen:
            r = solve_policy_job(inputs, ph, variant, region.policy, work / f"policies_{res:g}")
            pol = read_policy(r["path"])
            a = time.perf_counter()
            data = encode(pol, signing_key=key, policy_version=1, expires=EXPIRES, created=CREATED)
            b = time.perf_counter()
            decode(data, trusted_keys=[key.public_key()], now=CREATED)
            c = time.perf_counter()
            sizes_.append(len(data))
            nc_sizes.append(Path(r["path"]).stat().st_size)
            z_sizes.append(zlib_size(pol) + len(data) - sum(x["length"] for x in read_header(data)["arrays"]))
            t_enc.append(b - a)
            t_dec.append(c - b)
        ny, nx = ds.sizes["y"], ds.sizes["x"]
        water = int(ds["water"].values.sum())
        med = statistics.median(sizes_)
        rows.append({"res": res, "grid": f"{ny}x{nx}", "water": water, "phases": len(phases), "solved": len(chosen),
                     "median": med, "max": max(sizes_), "day": sum(sizes_) if len(chosen) == len(phases) else med * len(phases),
                     "est": len(chosen) < len(phases), "nc": statistics.median(nc_sizes),
                     "zlib": statistics.median(z_sizes), "enc": statistics.median(t_enc),
                     "dec": statistics.median(t_dec), "secs": time.perf_counter() - t0})
        print(f"  {res:g} m done in {rows[-1]['secs']:.0f} s", file=sys.stderr, flush=True)
    return rows


def mid_release(policy) -> tuple[float, float]:
    """The centre-target cell nearest the middle of the grid: the release farthest from the open
    sections, so the drifters stay in the region for the whole run."""
    import numpy as np

    from tasks.grid import Grid

    g = Grid.from_attrs(policy.attrs)
    iy, ix = np.nonzero(policy["t_center"].values.astype(bool) & ~policy["avoid"].values.astype(bool))
    cx, cy = g.x[ix], g.y[iy]
    k = int(np.argmin((cx - 0.5 * (g.bounds[0] + g.bounds[2])) ** 2 + (cy - 0.5 * (g.bounds[1] + g.bounds[3])) ** 2))
    return float(cx[k]), float(cy[k])


def quiet_start(region, hours: float) -> datetime:
    """The start (15 min steps over the day) whose ``hours`` carry the least tidal excursion:
    min over starts of max_t |∫ Q dt| (the synthetic forecast's discharge), so that 5 h of
    drifters stay in the 3 km region and the benchmark times 30 x 5 h of fixes, not exits."""
    import numpy as np

    from tasks.ingest.synthetic import discharge
    from tasks.ingest.tides import day_window

    t0, _ = day_window(DATE, region.timezone)
    best = None
    for k in range(0, 4 * 20):
        s0 = t0.timestamp() + 900.0 * k
        ts = s0 + np.arange(0.0, hours * 3600.0 + 1.0, 60.0)
        excursion = np.max(np.abs(np.cumsum(discharge(region.synthetic, ts)) * 60.0))
        if best is None or excursion < best[0]:
            best = (excursion, s0)
    return datetime.fromtimestamp(best[1], timezone.utc)


def sim_speed(drifters: int, hours: float, work: Path) -> dict:
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    from hardware.policy_file import encode
    from tasks.simulate.sim import SimConfig, flow_bearing, load_flow, simulate, summary_line
    from tasks.ingest import build_inputs
    from tasks.ingest.inputs import write_inputs
    from tasks.ingest.region import RegionConfig, default_region_path
    from tasks.ingest.synthetic import write_forecast
    from tasks.solve.jobs import solve_policy_job
    from tasks.solve.policy import read_policy

    region = RegionConfig.load(default_region_path())
    fc = work / "forecast.nc"
    if not fc.exists():
        write_forecast(region, DATE, fc)
    ds = build_inputs(region, fc, DATE, resolution=10.0)
    inputs = write_inputs(ds, work / "inputs_sim_10.nc")
    key = Ed25519PrivateKey.generate()
    pols = [read_policy(solve_policy_job(inputs, str(ph), "west", region.policy, work / "policies_10")["path"])
            for ph in ds["phase"].values]
    files = [encode(p, signing_key=key, policy_version=1, expires=EXPIRES, created=CREATED) for p in pols]
    flow = load_flow(fc, region=region)
    start = quiet_start(region, hours)
    release = mid_release(pols[0])
    wind_from = (flow_bearing(flow, *release, start) + 90.0) % 360.0
    cfg = SimConfig(start=start, hours=hours, drifters=drifters, release=release, wind_speed_m_s=3.0,
                    wind_from_deg=wind_from, seed=1)
    w0, c0 = time.perf_counter(), time.process_time()
    r = simulate(flow, files, cfg, trusted_keys=[key.public_key()], log_dir=work / "sim_logs", region_id=region.region_id)
    return {"wall": time.perf_counter() - w0, "cpu": time.process_time() - c0, "line": summary_line(r.summary),
            "drifter_fixes": len(r.tracks), "exited": r.summary["exited"], "start": start, "cycles": r.summary["cycles"],
            "release": release}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--resolutions", type=float, nargs="*", default=[10.0, 5.0, 2.0])
    ap.add_argument("--variant", default="west")
    ap.add_argument("--max-phases-fine", type=int, default=2, help="phases solved at <= 2 m")
    ap.add_argument("--sim-drifters", type=int, default=30)
    ap.add_argument("--sim-hours", type=float, default=5.0)
    ap.add_argument("--no-sim", action="store_true")
    a = ap.parse_args(argv)
    from tasks.numba_target import prefer_wide_vectors

    prefer_wide_vectors()
    with tempfile.TemporaryDirectory(prefix="driftnav-bench-onboard-") as tmp:
        work = Path(tmp)
        if a.resolutions:
            rows = sizes(a.resolutions, a.variant, a.max_phases_fine, work)
            print(f"## policy-file sizes, variant {a.variant}, {DATE} (bytes)")
            print(f"{'res m':>5} {'grid':>10} {'water':>8} {'phases':>6} {'per phase med':>13} {'max':>9} "
                  f"{'drifter-day':>12} {'netCDF med':>11} {'zlib-9 med':>11} {'enc s':>6} {'dec s':>6}")
            for r in rows:
                day = f"{r['day'] / 1e6:.2f} MB" + (" est." if r["est"] else "")
                print(f"{r['res']:>5g} {r['grid']:>10} {r['water']:>8} {r['solved']:>2}/{r['phases']:<3} "
                      f"{r['median'] / 1e3:>10.1f} kB {r['max'] / 1e3:>6.1f} kB {day:>12} {r['nc'] / 1e3:>8.1f} kB "
                      f"{r['zlib'] / 1e3:>8.1f} kB {r['enc']:>6.2f} {r['dec']:>6.3f}")
        if not a.no_sim:
            s = sim_speed(a.sim_drifters, a.sim_hours, work)
            print(f"## simulator: {a.sim_drifters} drifters x {a.sim_hours:g} h of 2 s fixes (10 m policies)")
            print(f"release ({s['release'][0]:.0f}, {s['release'][1]:.0f}), start {s['start']:%H:%M}Z, wall {s['wall']:.1f} s, CPU {s['cpu']:.1f} s, {s['drifter_fixes']} "
                  f"drifter-fixes ({1e6 * s['cpu'] / s['drifter_fixes']:.0f} us CPU each), exited {s['exited']}, "
                  f"cycles {s['cycles']}; {s['line']}")


if __name__ == "__main__":
    main()
