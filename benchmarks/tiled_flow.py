"""The daily flow's tiled path against ``driftnav tiles solve`` on the same day: wall time of
each, the flow's stages, and whether they wrote the same bytes.

    PYTHONPATH=. .venv/bin/python benchmarks/tiled_flow.py [--region YAML] [--resolution M]
        [--clock-windows N] [--variant V ...] [--workers N]

Default: the Rio Vista piece of the Delta (delta_north.yaml, policy.tiles 128/72) at 20 m, the
config's tide phases, every path variant, 2 worker processes. The day's synthetic forecast is
made once, before both, and copied into each run's fresh workspace, so neither run times it;
``tiles solve`` runs first (in this process, its CLI entry point), then the flow inside the
Prefect test harness (whose start is timed apart). Both run the same sequence
(tasks/solve/tiled_run.py); the difference is what the orchestration costs. Last line:
``policies=P tiles=T cli_s=S flow_s=S flow/cli=R same_bytes=yes|no``.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:] = [str(ROOT)] + [p for p in sys.path if Path(p or ".").resolve() != ROOT / "benchmarks"]
os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")

from prefect.testing.utilities import prefect_test_harness  # noqa: E402

from flows.cli import main as cli  # noqa: E402
from flows.daily import run_daily  # noqa: E402
from tasks.ingest.region import RegionConfig  # noqa: E402
from tasks.ingest.stage import obtain_forecast  # noqa: E402

DATE = "2026-06-03"


def digests(base: Path) -> dict:
    """Relative path -> SHA-256 of every file under ``<base>/tiles`` and ``<base>/policies``."""
    return {str(p.relative_to(base)): hashlib.sha256(p.read_bytes()).hexdigest()
            for d in ("tiles", "policies") for p in sorted((base / d).rglob("*")) if p.is_file()}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--region", default=str(ROOT / "tasks/ingest/data/delta_north.yaml"))
    ap.add_argument("--resolution", type=float, default=20.0)
    ap.add_argument("--clock-windows", type=int, default=None, help="N equal clock windows (default: the config's phases)")
    ap.add_argument("--variant", nargs="+", default=None)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    region = RegionConfig.load(a.region)
    tmp = Path(tempfile.mkdtemp(prefix="driftnav-bench-tiledflow-"))
    print(f"# tiled flow benchmark {time.strftime('%Y-%m-%d %H:%M')} on {os.cpu_count()} cores, load "
          f"{os.getloadavg()[0]:.1f}, workspace {tmp}")
    t0 = time.perf_counter()
    obtain_forecast(region, DATE, None, str(tmp / "cache"))
    print(f"forecast (made once, not timed below): {time.perf_counter() - t0:.1f} s")
    for ws in ("cli", "flow"):
        shutil.copytree(tmp / "cache", tmp / ws / "cache")
    args = ["tiles", "solve", "--region", a.region, "--date", DATE, "--resolution", str(a.resolution),
            "--workers", str(a.workers), "--workspace", str(tmp / "cli")]
    args += ["--phases", str(a.clock_windows)] if a.clock_windows else []
    for v in a.variant or []:
        args += ["--variant", v]
    out = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(out):
        code = cli(args)
    cli_s = time.perf_counter() - t0
    if code != 0:
        raise SystemExit(f"tiles solve failed ({code}):\n{out.getvalue()}")
    print(out.getvalue().rstrip())
    t0 = time.perf_counter()
    with prefect_test_harness(server_startup_timeout=180):
        print(f"ephemeral Prefect test server start: {time.perf_counter() - t0:.1f} s (not timed below)")
        t0 = time.perf_counter()
        r = run_daily(region=a.region, date=DATE, resolution=a.resolution, clock_windows=a.clock_windows,
                      variants=a.variant, workspace=str(tmp / "flow"), workers=a.workers, progress=False)
        flow_s = time.perf_counter() - t0
    print("flow stages (s): " + ", ".join(f"{k} {v:.1f}" for k, v in r["timings"].items()))
    print(f"flow per-policy solve s: {sum(x['seconds'] for x in r['rows']):.1f} summed; reach %: "
          + ", ".join(f"{x['variant']}/{x['phase']} {100 * x['reach_center_frac']:.1f}" for x in r["rows"][:4])
          + (" ..." if len(r["rows"]) > 4 else ""))
    print(f"deploy: {r['deploy']['line']}")
    day = Path("work") / region.region_id / DATE / "tiled"
    same = digests(tmp / "cli" / day) == digests(tmp / "flow" / day)
    tiles = sum(1 for _ in (tmp / "flow" / day / "tiles").glob("tile_*.nc"))
    print(f"policies={len(r['rows'])} tiles={tiles} cli_s={cli_s:.1f} flow_s={flow_s:.1f} "
          f"flow/cli={flow_s / cli_s:.2f} same_bytes={'yes' if same else 'no'}")


if __name__ == "__main__":
    main()
