"""Fleet-link benchmark (issue 15), loopback only.

1. 200 drifters uploading at once: a gateway in its own process (``driftnav gateway``, SQLite
   WAL), 200 client threads each uploading chunks of fix-log lines; prints the upload
   throughput (fixes/s, MB/s) and the request latency (p50, p99, max).
2. End to end: gateway + deploy of real policies (20 m, embedded region) + 20 simulated
   drifters with real agents over links that drop requests and lose replies + collect (one
   crashed half-way and rerun). The last line: ``produced=N collected=N duplicates=0
   quarantined=Q lost=0``.

``--quick`` (< 2 minutes on 2 busy cores): 200 x 3 chunks of 300 fixes, 20 drifters x 10 min.
Full: 200 x 10 chunks of 1000 fixes, 20 drifters x 60 min.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from datetime import datetime, timedelta, timezone
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def upload_storm(work: Path, drifters: int, chunks: int, lines: int, deadline_s: float) -> dict:
    from hardware import fixlog
    from hardware.gateway.admin import add_identities
    from hardware.gateway.server import free_port

    db = f"sqlite:///{work / 'storm.db'}"
    names = [f"fsn-{i:03d}" for i in range(drifters)]
    tokens = add_identities(db, names)
    port = free_port()
    log = open(work / "gateway.log", "wb")  # a file, not a pipe nobody reads (a full pipe stalls the gateway)
    proc = subprocess.Popen([str(ROOT / ".venv" / "bin" / "driftnav"), "gateway", "--db", db, "--port", str(port),
                             "--rate", "1000", "--burst", "1000"], stdout=log, stderr=subprocess.STDOUT,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)))
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(300):
            try:
                if httpx.get(url + "/healthz", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                time.sleep(0.1)
        else:
            raise RuntimeError("gateway did not start: " + (work / "gateway.log").read_text()[-2000:])
        t_fix = datetime.now(timezone.utc) - timedelta(days=1)
        bodies = {}
        for n in names:  # prepared before the clock starts
            boot = os.urandom(16).hex()
            recs = [fixlog.format_record({"drifter": n, "boot": boot, "seq": s, "t": t_fix + timedelta(seconds=2 * s),
                                          "lat": 38.2, "lon": -121.5, "fix": 1, "mode": "drift"})
                     for s in range(chunks * lines)]
            bodies[n] = [(boot, k * lines, (k + 1) * lines - 1, ("\n".join(recs[k * lines:(k + 1) * lines]) + "\n").encode())
                         for k in range(chunks)]
        latencies: list[float] = []
        errors: list[str] = []
        accepted = [0]
        sent = [0]
        lock = threading.Lock()
        start = threading.Barrier(drifters + 1)
        stop_at = [0.0]

        def run(name):
            with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {tokens[name]}"}, timeout=60) as c:
                start.wait()
                for boot, a, b, body in bodies[name]:
                    if time.perf_counter() > stop_at[0]:
                        return
                    t = time.perf_counter()
                    try:
                        r = c.put(f"/v1/drifters/{name}/chunks/{boot}/{a}/{b}", content=body)
                        ok = r.status_code == 200
                        n_acc = r.json()["accepted"] if ok else 0
                    except httpx.TransportError as exc:
                        ok, n_acc = False, 0
                        r = exc
                    dt = time.perf_counter() - t
                    with lock:
                        latencies.append(dt)
                        accepted[0] += n_acc
                        sent[0] += len(body)
                        if not ok:
                            errors.append(str(getattr(r, "status_code", type(r).__name__)))

        threads = [threading.Thread(target=run, args=(n,)) for n in names]
        for th in threads:
            th.start()
        t0 = time.perf_counter()
        stop_at[0] = t0 + deadline_s
        start.wait()
        for th in threads:
            th.join()
        wall = time.perf_counter() - t0
        lat = sorted(latencies)
        return {"drifters": drifters, "requests": len(lat), "errors": len(errors),
                "error_kinds": {e: errors.count(e) for e in sorted(set(errors))}, "fixes": accepted[0],
                "wall_s": wall, "fixes_per_s": accepted[0] / wall, "mb_per_s": sent[0] / wall / 1e6,
                "p50_ms": 1000 * statistics.median(lat), "p99_ms": 1000 * lat[min(len(lat) - 1, int(0.99 * len(lat)))],
                "max_ms": 1000 * lat[-1]}
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()
        errors_logged = (work / "gateway.log").read_text(errors="replace").count("Traceback")
        if errors_logged:
            print(f"  (gateway log: {errors_logged} tracebacks; last: "
                  f"{(work / 'gateway.log').read_text(errors='replace').strip().splitlines()[-1][:160]})")


def build_policies(work: Path):
    from tasks.ingest import build_inputs
    from tasks.ingest.inputs import write_inputs
    from tasks.ingest.region import RegionConfig, default_region_path
    from tasks.ingest.synthetic import write_forecast
    from tasks.solve.jobs import solve_policy_job

    date = "2026-06-03"
    region = RegionConfig.load(default_region_path())
    forecast = write_forecast(region, date, work / "forecast.nc")
    inputs = write_inputs(build_inputs(region, forecast, date, resolution=20.0, n_phases=4), work / "inputs.nc")
    import xarray as xr

    with xr.open_dataset(inputs) as ds:
        phases = [str(p) for p in ds["phase"].values]
    paths = [solve_policy_job(inputs, ph, "west", region.policy, work / "policies")["path"] for ph in phases]
    return region, forecast, date, paths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="reduced sizes, under 2 minutes")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    chunks, lines, minutes = (3, 300, 10.0) if args.quick else (10, 1000, 60.0)
    with tempfile.TemporaryDirectory(prefix="driftnav-bench-fleet-") as tmp:
        work = Path(tmp)
        s = upload_storm(work, 200, chunks, lines, deadline_s=45.0 if args.quick else 240.0)
        print("200 drifters uploading at once (loopback, gateway process on SQLite WAL; 2 shared cores)")
        print(f"  {'requests':>9} {'errors':>6} {'fixes':>8} {'wall s':>7} {'fixes/s':>8} {'MB/s':>6} "
              f"{'p50 ms':>7} {'p99 ms':>7} {'max ms':>7}")
        print(f"  {s['requests']:>9} {s['errors']:>6} {s['fixes']:>8} {s['wall_s']:>7.1f} {s['fixes_per_s']:>8.0f} "
              f"{s['mb_per_s']:>6.2f} {s['p50_ms']:>7.0f} {s['p99_ms']:>7.0f} {s['max_ms']:>7.0f}")
        if s["errors"]:
            print(f"  errors by status: {s['error_kinds']} (the agent retries these with backoff)")
        t = time.perf_counter()
        region, forecast, date, paths = build_policies(work)
        print(f"policies built in {time.perf_counter() - t:.1f} s (20 m, 4 phases, west)")
        from tasks.simulate.loopback import run_loopback

        res = run_loopback(work / "loop", policy_paths=paths, forecast_path=forecast, region=region, date=date,
                           drifters=20, minutes=minutes, upload_every_s=120.0, p_drop=0.25, p_lost_reply=0.15,
                           seed=args.seed)
        print(f"end to end: 20 drifters x {minutes:.0f} min simulated, {res.chunks} chunks, "
              f"{res.dropped_requests} requests dropped by the links, {res.seconds:.1f} s")
        print(res.line())


if __name__ == "__main__":
    main()
