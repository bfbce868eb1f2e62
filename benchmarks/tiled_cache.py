"""The content cache of tiled policies (tasks/solve/tiled_cache.py): ``driftnav tiles solve`` of
one day, then the same command again in the same workspace, and the cost of the cache's own
check (hashing the tile files and every policy's tile files) on that day.

    PYTHONPATH=. .venv/bin/python benchmarks/tiled_cache.py [--region YAML] [--resolution M]
        [--phases N] [--variant V ...] [--workers N]

Default: the Rio Vista piece of the Delta (delta_north.yaml, policy.tiles 128/72) at 40 m, one
clock window, every path variant, 1 worker process. The synthetic forecast is made by the first
run (cached by the workspace for the second). Last line:
``policies=P first_s=S rerun_s=S rerun/first=R cached=C new_assets=N check_s=S warn_s=S``
(``check_s``: the cache's check of every policy; ``warn_s``: the run checks' warnings,
tasks.solve.tiled_checks.tiled_run_warnings, on the day's policies).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import re
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:] = [str(ROOT)] + [p for p in sys.path if Path(p or ".").resolve() != ROOT / "benchmarks"]

from flows.cli import main as cli  # noqa: E402
from tasks.ingest.region import RegionConfig  # noqa: E402
from tasks.solve.tiled_cache import policy_problem, tiles_digest  # noqa: E402
from tasks.solve.tiled_checks import tiled_run_warnings  # noqa: E402
from tasks.solve.tiles import TileIndex  # noqa: E402


def run(argv: list[str]) -> tuple[float, str]:
    out = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(out):
        code = cli(argv)
    if code != 0:
        raise SystemExit(f"tiles solve exited {code}: {out.getvalue()[-2000:]}")
    return time.perf_counter() - t0, out.getvalue()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--region", default=str(ROOT / "tasks/ingest/data/delta_north.yaml"))
    ap.add_argument("--resolution", type=float, default=40.0)
    ap.add_argument("--phases", type=int, default=1)
    ap.add_argument("--variant", action="append")
    ap.add_argument("--workers", type=int, default=1)
    a = ap.parse_args()
    cfg = RegionConfig.load(a.region)
    with tempfile.TemporaryDirectory(prefix="tiled_cache_") as tmp:
        argv = ["tiles", "solve", "--region", a.region, "--resolution", str(a.resolution), "--phases", str(a.phases),
                "--workers", str(a.workers), "--workspace", tmp]
        for v in a.variant or []:
            argv += ["--variant", v]
        first_s, _ = run(argv)
        rerun_s, out = run(argv)
        cached = out.count(": cached (key ")
        new = int(re.search(r"catalog .*?, (\d+) new asset", out).group(1))
        policies = int(re.search(r"tiled policies=(\d+)", out).group(1))
        base = next(Path(tmp, "work", cfg.region_id).glob("*/tiled"))
        t0 = time.perf_counter()
        index = TileIndex.read(base / "tiles")
        tiles_digest(base / "tiles", index)
        for parent in base.glob("policies/*/*/policy.json"):
            policy_problem(parent.parent, "x" * 64)    # another key: the parent alone is read
        key_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        for parent in base.glob("policies/*/*/policy.json"):  # its own key: every tile file hashed, as a rerun
            policy_problem(parent.parent, json.loads(parent.read_text())["cache_key"])
        check_s = key_s + time.perf_counter() - t0
        t0 = time.perf_counter()
        folders = sorted(p.parent for p in base.glob("policies/*/*/policy.json"))
        tiled_run_warnings(base / "tiles", folders, sorted({f.parent.name for f in folders}), **cfg.checks.to_dict())
        warn_s = time.perf_counter() - t0
    print(f"region={cfg.region_id} resolution_m={a.resolution:g} tiles={len(index.tiles)}")
    print(f"policies={policies} first_s={first_s:.1f} rerun_s={rerun_s:.1f} rerun/first={rerun_s / first_s:.2f} "
          f"cached={cached} new_assets={new} check_s={check_s:.2f} warn_s={warn_s:.2f}")


if __name__ == "__main__":
    main()
