"""Where a daily run's time goes: the ``driftnav daily`` command run in this process, with every
policy job's stages timed in the thread that ran it, and each worker's busy time.

    PYTHONPATH=. .venv/bin/python benchmarks/daily_profile.py --workspace W -- --resolution 2 \\
        --method sweep --no-deploy --workers 2
    .venv/bin/python benchmarks/daily_profile.py --code /path/to/other/checkout --workspace W2 -- ...

Everything after ``--`` goes to ``driftnav daily`` as typed (``--workspace`` is added; give a
fresh one, so nothing is served from the policy cache). ``--code``: the checkout whose code runs
(default: this one), so another branch is profiled by the same script. The stages are the
functions the job module (tasks.solve.jobs) calls, wrapped here by name where that checkout has
them (read the phase, solve both maps and the bearing, write, plot, the report and check facts),
plus the run's checks (flows.policies' check_run or check_jobs) and the ingest's parts (build the
inputs, write the inputs and masks files, the path-width check: tasks.ingest.stage); a checkout that plots in
flows.steps after the job (main before jday) has no plot stage here — a wrapper placed in
flows.steps records nothing (the task runner runs a copy of it, log and all). Prints the command's own output,
then one line per job (worker, start/end s from the first job's start, stage walls), each
worker's busy time and span, the sums per stage, the ingest's parts, and the stage walls the flow
itself reports.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
JOB_STAGES = ("read_phase_inputs", "policy_cache_key", "build_policy", "write_policy", "plot_policy",
              "policy_summary", "policy_facts")
RUN_STAGES = ("check_run", "check_jobs")
INGEST_STAGES = ("build_inputs", "read_inputs", "write_inputs", "path_width_warnings")  # in tasks.ingest.stage
SHORT = {"read_phase_inputs": "read", "policy_cache_key": "key", "build_policy": "solve", "write_policy": "write",
         "plot_policy": "plot", "policy_summary": "summary", "policy_facts": "facts"}


def timed(module, name: str, log: list, job_arg: bool) -> None:
    """Replace ``module.name`` by a wrapper that appends (name, start, end, thread[, job]) to ``log``."""
    real = getattr(module, name)

    def wrapper(*a, **k):
        t = time.perf_counter()
        try:
            return real(*a, **k)
        finally:
            log.append({"what": name, "start": t, "end": time.perf_counter(), "thread": threading.get_ident(),
                        "job": f"{a[2]}/{a[1]}" if job_arg else None})

    setattr(module, name, wrapper)


def per_job(log: list) -> list[dict]:
    """The log's entries grouped into jobs: a job starts at its thread's read_phase_inputs."""
    jobs, current = [], {}
    for e in sorted(log, key=lambda e: e["start"]):
        th = e["thread"]
        if e["what"] == "read_phase_inputs":
            current[th] = {"job": e["job"], "thread": th, "start": e["start"], "end": e["end"], "stages": {}}
            jobs.append(current[th])
        if e["what"] in JOB_STAGES and th in current:
            j = current[th]
            j["stages"][e["what"]] = j["stages"].get(e["what"], 0.0) + e["end"] - e["start"]
            j["end"] = max(j["end"], e["end"])
    return jobs


def main() -> None:
    argv = sys.argv[1:]
    rest = argv[argv.index("--") + 1:] if "--" in argv else []
    ap = argparse.ArgumentParser()
    ap.add_argument("--workspace", required=True, help="a fresh workspace folder for the run")
    ap.add_argument("--code", default=str(ROOT), help="the checkout whose code runs (default: this one)")
    ap.add_argument("--json", default=None, help="also write the raw log here")
    a = ap.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    code = str(Path(a.code).resolve())
    # Run as a script, sys.path[0] is benchmarks/, whose catalog.py would shadow the catalog package.
    sys.path[:] = [code] + [p for p in sys.path if Path(p or ".").resolve() not in (ROOT / "benchmarks", ROOT)]
    os.chdir(code)
    jobs_mod = importlib.import_module("tasks.solve.jobs")
    runs_mod = importlib.import_module("flows.policies")
    stage_mod = importlib.import_module("tasks.ingest.stage")
    log: list = []
    for name in JOB_STAGES:
        if hasattr(jobs_mod, name):
            timed(jobs_mod, name, log, job_arg=name == "read_phase_inputs")
    for name in RUN_STAGES:
        if hasattr(runs_mod, name):
            timed(runs_mod, name, log, job_arg=False)
    for name in INGEST_STAGES:
        if hasattr(stage_mod, name):
            timed(stage_mod, name, log, job_arg=False)
    cli = importlib.import_module("flows.cli")
    print(f"code {code} ({importlib.import_module('tasks').__file__}); driftnav daily {' '.join(rest)}", flush=True)
    t0 = time.perf_counter()
    cli.app(["daily", *rest, "--workspace", a.workspace], standalone_mode=False)
    wall = time.perf_counter() - t0

    jobs = per_job(log)
    first = min(j["start"] for j in jobs) if jobs else t0
    print(f"\n## {len(jobs)} jobs; times from the first job's start (s); command wall {wall:.1f} s")
    names = {th: k for k, th in enumerate(dict.fromkeys(j["thread"] for j in jobs))}
    for j in jobs:
        print(f"  w{names[j['thread']]} {j['job']:<16}{j['start'] - first:7.1f}{j['end'] - first:7.1f}  "
              + " ".join(f"{SHORT[k]}={v:.2f}" for k, v in j["stages"].items()))
    for th, k in names.items():
        mine = [j for j in jobs if j["thread"] == th]
        busy = sum(j["end"] - j["start"] for j in mine)
        print(f"  worker w{k}: {len(mine)} jobs, busy {busy:.1f} s from {mine[0]['start'] - first:.1f} "
              f"to {mine[-1]['end'] - first:.1f} s")
    sums: dict = {}
    for j in jobs:
        for k, v in j["stages"].items():
            sums[k] = sums.get(k, 0.0) + v
    print("  sums over the jobs (s): " + ", ".join(f"{SHORT[k]} {v:.1f}" for k, v in sums.items())
          + f"; jobs' walls {sum(j['end'] - j['start'] for j in jobs):.1f}")
    after = [e for e in log if e["what"] in RUN_STAGES]
    print("  run stages (s): " + ", ".join(f"{e['what']} {e['end'] - e['start']:.1f}" for e in after))
    ingest = [e for e in log if e["what"] in INGEST_STAGES]
    if ingest:
        span = max(e["end"] for e in ingest) - min(e["start"] for e in ingest)
        print("  ingest stages (s, in tasks.ingest.stage; a stage in a thread of its own overlaps the others): "
              + ", ".join(f"{e['what']} {e['end'] - e['start']:.1f}" for e in sorted(ingest, key=lambda e: e["start"]))
              + f"; first start to last end {span:.1f}")
    if a.json:
        Path(a.json).write_text(json.dumps({"wall": wall, "jobs": jobs, "log": log}, indent=1))


if __name__ == "__main__":
    main()
