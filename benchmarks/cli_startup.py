"""Start-up time of the ``driftnav`` command: what every CLI call, and every test that runs the
CLI as a subprocess, pays before the command does anything.

Each command line runs ``python -m flows.cli ARGS`` in a fresh process ``--repeat`` times
(after one untimed run that writes the bytecode caches) with the tree(s) given by ``--tree`` first
on the path, and the table gives the median and the fastest wall time per tree, so that two
trees (e.g. before and after a change: ``git archive COMMIT | tar -x -C DIR``) are compared on
the same machine at the same time, interleaved::

    python benchmarks/cli_startup.py --tree /tmp/before --tree . --repeat 7

The error lines (``daily --date 2026-13-01``, a bad date) exit 2 before anything starts: they
time the start-up plus argument checking, as the bad-input tests see it.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

COMMANDS = (
    ("--help",),
    ("catalog", "--help"),
    ("tides", "--help"),
    ("daily", "--date", "2026-13-01"),
    ("catalog", "ls", "--catalog", "/nonexistent/catalog"),
    ("simulate", "--help"),
)


def time_once(tree: Path, args: tuple[str, ...]) -> tuple[float, int]:
    """Wall seconds of one ``python -m flows.cli ARGS`` with ``tree`` first on the path, and its exit code."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("DRIFTNAV_", "PREFECT_"))}
    env["PYTHONPATH"] = str(tree)
    env["COLUMNS"] = "100"
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "flows.cli", *args], cwd=tree, env=env,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0, p.returncode


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tree", action="append", type=Path, help="source tree to time (repeatable; default this one)")
    ap.add_argument("--repeat", type=int, default=5, help="timed runs per command line and tree")
    a = ap.parse_args()
    trees = [t.resolve() for t in (a.tree or [ROOT])]
    for tree in trees:  # untimed: bytecode caches
        for cmd in COMMANDS:
            time_once(tree, cmd)
    times: dict[tuple[Path, tuple[str, ...]], list[float]] = {}
    codes: dict[tuple[Path, tuple[str, ...]], int] = {}
    for _ in range(a.repeat):
        for cmd in COMMANDS:
            for tree in trees:  # interleaved: a busy spell of the machine hits every tree alike
                t, code = time_once(tree, cmd)
                times.setdefault((tree, cmd), []).append(t)
                codes[(tree, cmd)] = code
    head = " | ".join(f"{t.name or t} median / min (exit)" for t in trees)
    print(f"| `driftnav ...` | {head} |")
    print("|---|" + "---|" * len(trees))
    for cmd in COMMANDS:
        cells = []
        for tree in trees:
            ts = times[(tree, cmd)]
            cells.append(f"{statistics.median(ts):.2f} / {min(ts):.2f} s ({codes[(tree, cmd)]})")
        print(f"| `{' '.join(cmd)}` | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
