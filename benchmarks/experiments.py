"""The paper's experiments as a benchmark: runs ``driftnav experiment NAME [--quick] --seed S
--scenario W`` for obstacle, path-selection, sweep and thresholds (each in its own process, as a
user would), and prints a table of wall time and each experiment's machine-readable last line.

The world (``--scenario W``, written into the workspace from the flags): ``--truth hydro`` (the
default, the region's ANUGA day; ``--hydro-mesh-m`` coarser than the region's 20 m to make it
cheaper) or ``--truth forecast`` (the policies' own forecast) or ``--truth-file F`` (any file
ingest reads, e.g. the ``.sww`` of an earlier ``driftnav hydro run``); the wind the drifters meet
``--wind SPEED@FROM_DEG`` and the one the shore knows ``--wind-forecast`` (default: the true wind).

    .venv/bin/python benchmarks/experiments.py --quick            # goal: each under 2 minutes
    .venv/bin/python benchmarks/experiments.py --seed 1            # the numbers in docs/benchmarks.md
    .venv/bin/python benchmarks/experiments.py --only path-selection --truth hydro --wind 3@270 --wind-forecast 2.4@290
    .venv/bin/python benchmarks/experiments.py --only sweep --controller cross   # the automaton, as `experiment --controller`

The figures go to ``--figures`` (default a temporary folder, so a benchmark run does not
rewrite docs/figures; pass ``--figures docs/figures`` to regenerate them).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from hardware.controller import AUTOMATA  # noqa: E402  (this checkout's, after the path above)

NAMES = ("obstacle", "path-selection", "sweep", "thresholds")


def wind_arg(spec: str) -> tuple[float, float]:
    """``SPEED@FROM_DEG`` (m/s @ compass degrees the wind blows from) -> (speed, from_deg)."""
    try:
        speed, frm = (float(q) for q in spec.split("@"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected SPEED@FROM_DEG (m/s @ compass degrees), got {spec!r}") from None
    if not (math.isfinite(speed) and speed >= 0 and math.isfinite(frm)):
        raise argparse.ArgumentTypeError(f"expected SPEED@FROM_DEG with SPEED >= 0, got {spec!r}")
    return speed, frm % 360.0


def scenario(a) -> dict:
    """The world of the flags, as a ``driftnav experiment --scenario`` file's ``scenario:`` section."""
    w: dict = {"truth": str(Path(a.truth_file).resolve()) if a.truth_file else a.truth}
    if a.hydro_mesh_m is not None:
        w["hydro"] = {"mesh_m": float(a.hydro_mesh_m)}
    if a.wind is not None:
        w["wind_m_s"], w["wind_from_deg"] = a.wind
    if a.wind_forecast is not None:
        w["wind_forecast_m_s"], w["wind_forecast_from_deg"] = a.wind_forecast
    return w


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--only", nargs="*", choices=NAMES, default=list(NAMES))
    ap.add_argument("--workspace", default=None, help="default: a temporary folder")
    ap.add_argument("--figures", default=None, help="default: a temporary folder")
    ap.add_argument("--truth", choices=("hydro", "forecast"), default="hydro",
                    help="what the drifters move in (default hydro: the region's ANUGA day, cached in the workspace)")
    ap.add_argument("--truth-file", default=None, help="instead: this flow file (e.g. an earlier run's .sww)")
    ap.add_argument("--hydro-mesh-m", type=float, default=None, help="the hydro truth's triangles, m (default the region's)")
    ap.add_argument("--wind", type=wind_arg, default=None, help="true wind SPEED@FROM_DEG (default: each experiment's own)")
    ap.add_argument("--wind-forecast", type=wind_arg, default=None,
                    help="the wind the shore knows, SPEED@FROM_DEG (default: the true one)")
    ap.add_argument("--controller", choices=AUTOMATA, default=None,
                    help="the simulated drifters' automaton, passed to `driftnav experiment --controller` (default: its default)")
    a = ap.parse_args(argv)
    if a.truth_file and not Path(a.truth_file).is_file():
        ap.error(f"--truth-file {a.truth_file!r} is not a file")
    tmp = tempfile.mkdtemp(prefix="driftnav-exp-bench-")
    ws = a.workspace or tmp
    figs = a.figures or str(Path(tmp) / "figures")
    # `python -m flows.cli` from this checkout's root, not the venv's `driftnav` script: an editable
    # install's script imports the tree it was installed from, which need not be this one
    exe = [sys.executable, "-m", "flows.cli"]
    world = scenario(a)
    Path(ws).mkdir(parents=True, exist_ok=True)
    scen = Path(ws) / f"scenario-{os.getpid()}.yaml"
    scen.write_text(yaml.safe_dump({"scenario": world}, sort_keys=True))
    rows = []
    for name in a.only:
        cmd = [*exe, "experiment", name, "--seed", str(a.seed), "--workspace", ws, "--figures", figs, "--scenario", str(scen)]
        if a.quick:
            cmd.append("--quick")
        if a.controller:
            cmd += ["--controller", a.controller]
        t0 = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=os.environ.copy())
        wall = time.perf_counter() - t0
        last = (p.stdout.strip().splitlines() or [p.stderr.strip()[-200:]])[-1]
        rows.append((name, wall, p.returncode, last))
        log = Path(ws) / f"{name}-{os.getpid()}.log"   # the whole output, to read a failure's reasons
        log.write_text(f"$ {' '.join(cmd)}\n{p.stdout}\n--- stderr ---\n{p.stderr}")
        print(f"  {name} done in {wall:.0f} s (output: {log})", file=sys.stderr, flush=True)
    load = os.getloadavg()[0]
    print(f"## driftnav experiment {'--quick ' if a.quick else ''}--seed {a.seed} (load {load:.1f} on {os.cpu_count()} cores)")
    print(f"scenario: {json.dumps(world, sort_keys=True)} controller: {a.controller or 'default'}")
    print(f"{'experiment':<15} {'wall s':>7} {'rc':>3}  last line")
    for name, wall, rc, last in rows:
        print(f"{name:<15} {wall:7.1f} {rc:3d}  {last}")
    return max(r[2] for r in rows)


if __name__ == "__main__":
    sys.exit(main())
