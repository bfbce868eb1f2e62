"""The controller automata side by side in one world, through the experiments' simulator API
(no gateway): path selection or obstacle, the same seed and world for every automaton.

    PYTHONPATH=. python benchmarks/controllers.py path-selection --automata dwell,spec,cross --seed 1 \
        --scenario scenario.yaml --workspace W [--east 10 --west 20 --hours 1.5]
    PYTHONPATH=. python benchmarks/controllers.py obstacle --drifters 10 --hours 2 ...

One line per automaton: assigned, grounded, motor_on, the share of fixes in drift, ``usable``
(the path-selection line's ``passive_fixes`` measure: the passive velocities that
``parse_logs -> qc_fixes -> passive_velocities`` get from the controlled drifters' fix logs, over
their fixes), switches per drifter-hour, wall time, and the world's fields. ``--set K=V``
overrides a ControllerConfig field (e.g. dwell_enter_s=90) for every automaton.
"""

from __future__ import annotations

import argparse
import functools
import glob
import time
from datetime import timedelta
from pathlib import Path

import tasks.simulate.sim as sim
from tasks.assimilate.parse import parse_logs
from tasks.assimilate.passive import passive_velocities
from tasks.assimilate.qc import qc_fixes
from tasks.simulate import experiments as X
from tasks.simulate.scenario import World


def usable(run_dir: Path, region) -> float:
    """Passive velocities over fixes of the controlled drifters' logs under ``run_dir``."""
    files = sorted(glob.glob(str(run_dir / "controlled" / "**" / "*.jsonl"), recursive=True))
    q = qc_fixes(parse_logs(files, region=region).fixes, region_bounds=region.bounds)
    r = passive_velocities(q).report
    return r["velocities"] / max(1, r["fixes"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("experiment", choices=("path-selection", "obstacle"))
    ap.add_argument("--automata", default="dwell,spec,cross")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--scenario", required=True, help="the world (driftnav experiment --scenario)")
    ap.add_argument("--workspace", required=True, help="reused: the hydro truth and the policies are made once")
    ap.add_argument("--east", type=int, default=10)
    ap.add_argument("--west", type=int, default=20)
    ap.add_argument("--drifters", type=int, default=10, help="obstacle")
    ap.add_argument("--hours", type=float, default=None)
    ap.add_argument("--set", action="append", default=[], metavar="K=V", help="a ControllerConfig field")
    a = ap.parse_args()
    over = {}
    for kv in a.set:
        k, _, v = kv.partition("=")
        over[k] = float(v)
    if over:
        sim.ControllerConfig = functools.partial(sim.ControllerConfig, **over)
    hours = a.hours or (1.5 if a.experiment == "path-selection" else 2.0)
    world = World.load(a.scenario)
    work = Path(a.workspace) / "experiments" / "setup"
    bare = X.prepare(work, date=X.DATE, resolution=10.0, variants=[], world=world, echo=print)
    start = (X.obstacle_start if a.experiment == "obstacle" else X.path_start)(bare, hours)[0]
    setup = X.prepare(work, date=X.DATE, resolution=10.0, window=(start, start + timedelta(hours=hours)), world=world,
                      echo=print)
    tag = "".join(f"-{k}{v:g}" for k, v in sorted(over.items()))
    for name in a.automata.split(","):
        setup.controller = name
        t = time.perf_counter()
        out = Path(a.workspace) / "controllers" / f"{a.experiment}-{name}{tag}-seed{a.seed}"
        if a.experiment == "obstacle":
            r = X.obstacle(setup, out, drifters=a.drifters, hours=hours, seed=a.seed)
        else:
            r = X.path_selection(setup, out, east=a.east, west=a.west, hours=hours, seed=a.seed, passive_too=False)
        c = r["controlled"]
        print(f"{a.experiment} automaton={name}{tag} seed={a.seed} assigned={c.get('assigned')}/{c['drifters']} "
              f"grounded={c['grounded']} motor_on={100 * c['motor_on']:.1f}% drift_fixes={100 * c['drift_fixes']:.0f}% "
              f"usable={100 * usable(out, setup.region):.1f}% switches_per_h={c['switches_per_h']:.1f} "
              f"({time.perf_counter() - t:.0f} s) {r['world']}", flush=True)


if __name__ == "__main__":
    main()
