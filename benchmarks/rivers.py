"""``driftnav experiment --region`` on the test rivers of tests/rivers (issue 28): for each region
the experiment its geometry allows (obstacle on a reach, a meander, a fast river; path selection
on a fork), run as a user would (``python -m flows.cli experiment``, one process per region), and one table row
per region x policy flown: the checks' navigability warning for that policy (yes / no, from the
command's ``warning:`` lines on stderr), the controlled and the passive drifters grounded (the
run's, from its last line). A region the checks refuse gets one row with the refusal.

    .venv/bin/python benchmarks/rivers.py                    # the table in docs/benchmarks.md
    .venv/bin/python benchmarks/rivers.py --drifters 4 --hours 0.5

The world is truth = forecast unless ``--truth hydro`` (the region's ANUGA day, ``--hydro-mesh-m``
to make it cheaper): the drifters in the very flow their policies were solved for, so these rows
test the checks and the controller on each geometry, not a forecast's error (SPEC §9).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import xarray as xr
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))   # tests/rivers: the test regions are built by the tests' own module

from tests import rivers  # noqa: E402


def regions(folder: Path) -> list[tuple[str, str, Path]]:
    """(label, experiment, region config) of the test rivers, built under ``folder``."""
    return [("straight reach", "obstacle", rivers.straight_reach(folder / "reach")),
            ("meander, lanes derived round the island", "obstacle", rivers.derived(folder / "meander", "meander", q=120.0)),
            ("meander, hand-drawn lane through the island", "obstacle",
             rivers.meander_with_island(folder / "through", lane="through")),
            ("fork (not Walnut Grove), lanes derived", "path-selection", rivers.derived(folder / "fork", "fork", q=100.0)),
            ("fast river, 2 m/s", "obstacle", rivers.fast_river(folder / "fast", u_m_s=2.0))]


def policies_flown(ws: Path) -> list[str]:
    """``VARIANT/PHASE`` of the policies the experiment solved (its setup's policy files)."""
    out = []
    for p in sorted((ws / "experiments" / "setup" / "policies").rglob("*.nc")):
        with xr.open_dataset(p) as ds:
            out.append(f"{ds.attrs.get('path_variant', '?')}/{ds.attrs.get('tide_phase', '?')}")
    return sorted(set(out))


def warned(policy: str, warnings: list[str]) -> list[str]:
    """The warning lines about ``policy`` (``VARIANT/PHASE``): its own and its variant's lanes'."""
    variant = policy.split("/")[0]
    return [w for w in warnings if f"policy {policy}:" in w or f"path variant {variant!r}" in w]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--drifters", type=int, default=6, help="controlled drifters per run (as many passive)")
    ap.add_argument("--hours", type=float, default=1.0, help="simulated hours per run")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--truth", choices=("forecast", "hydro"), default="forecast")
    ap.add_argument("--hydro-mesh-m", type=float, default=None)
    ap.add_argument("--workspace", default=None, help="default: a temporary folder")
    a = ap.parse_args(argv)
    if a.drifters < 2 or not a.hours > 0:
        ap.error("--drifters must be at least 2 and --hours > 0")
    top = Path(a.workspace or tempfile.mkdtemp(prefix="driftnav-rivers-"))
    top.mkdir(parents=True, exist_ok=True)
    world = {"truth": a.truth, **({"hydro": {"mesh_m": a.hydro_mesh_m}} if a.hydro_mesh_m else {})}
    scen = top / "scenario.yaml"
    scen.write_text(yaml.safe_dump({"scenario": world}))
    exe = [sys.executable, "-m", "flows.cli"]   # the CLI of this checkout (cwd first on sys.path)
    rows = []
    for label, name, region in regions(top / "regions"):
        ws = top / "ws" / region.stem
        cmd = [*exe, "experiment", name, "--region", str(region), "--workspace", str(ws), "--scenario", str(scen),
               "--seed", str(a.seed), "--drifters", str(a.drifters), "--hours", f"{a.hours:g}", "--figures",
               str(ws / "figures")]
        t0 = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=os.environ.copy())
        wall = time.perf_counter() - t0
        print(f"  {label}: rc {p.returncode} in {wall:.0f} s", file=sys.stderr, flush=True)
        errs = [ln for ln in p.stderr.splitlines() if ln.startswith("error: ")]
        if p.returncode != 0:
            rows.append((label, name, "-", f"refused (exit {p.returncode}): {errs[0] if errs else p.stderr[-200:]}",
                         "-", "-", wall))
            continue
        warnings = [ln[len("warning: "):] for ln in p.stderr.splitlines() if ln.startswith("warning: ")]
        f = dict(kv.split("=", 1) for kv in p.stdout.strip().splitlines()[-1].split())
        if name == "obstacle":
            ctl, pas = f["grounded"], f["passive_grounded"]
        else:
            n = f["assigned"].split("/")[1]
            ctl, pas = f"{f['grounded']}/{n} (assigned {f['assigned']})", f"{f['passive_grounded']}/{n}"
        for pol in policies_flown(ws):
            w = warned(pol, warnings)
            text = "yes: " + "; ".join(re.sub(r"\s+", " ", x) for x in w) if w else "no"
            rows.append((label, name, pol, text, ctl, pas, wall))
    print(f"## driftnav experiment --region on the test rivers (--drifters {a.drifters} --hours {a.hours:g} "
          f"--seed {a.seed}, truth = {a.truth}; load {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    print("| region | experiment | policy | navigability warning | grounded, controlled | grounded, passive | wall s |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print("| " + " | ".join(str(c) for c in r[:6]) + f" | {r[6]:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
