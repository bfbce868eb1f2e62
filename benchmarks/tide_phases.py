"""Tide-following phases with window bounds vs the paper's clock phases, on the embedded scenario.

    .venv/bin/python benchmarks/tide_phases.py --date 2026-06-03 --resolution 10 --workers 2

Builds the day's inputs and solves every (phase x variant) policy twice, with plain stage
functions (no Prefect): (A) the paper's behaviour: 12 equal clock windows, fixed a_shore and b̄
(``window_bounds: off``), (B) the tide rule with δ-covering bounds (``max``) and (C) the same
with the water-wide 95th percentile of δ (``p95``, not strictly conservative). Prints one
table per run: each phase's windows (local time), δ (max, p95), the bounds, the headway
s = ā − b̄ − δmax, and the danger / target / reach-centre percentages with the SPEC §6 regions
(``hardware.regions``); run A also shows them with the old target rule {V_center <= 8 s} ∩ T_center.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from datetime import datetime
from pathlib import Path
from zoneinfo import ZoneInfo

import numpy as np


def old_regions(ds):
    """The rule before tide-following phases: L = {V_center <= 8 s} ∩ T_center (so L = T_center)."""
    vc, vs = ds["v_center"].values, ds["v_shore"].values
    target = (vc <= float(ds.attrs["v_center_threshold_s"])) & ds["t_center"].values.astype(bool)
    danger = (vs <= float(ds.attrs["v_shore_threshold_s"])) & ~target
    return target, danger


def run(region, forecast, date, resolution, workers, work: Path, label: str, old: bool) -> list[dict]:
    from tasks.ingest.inputs import build_inputs, write_inputs
    from tasks.solve.jobs import solve_policy_job
    from tasks.solve.policy import read_policy
    from tasks.solve.summary import policy_summary

    t0 = time.perf_counter()
    ds = build_inputs(region, forecast, date, resolution=resolution)
    inputs = write_inputs(ds, work / f"inputs_{label}.nc")
    t_ingest = time.perf_counter() - t0
    jobs = [(str(p), v) for v in region.path_variants for p in ds["phase"].values]
    t0 = time.perf_counter()
    with ThreadPoolExecutor(workers) as ex:
        res = list(ex.map(lambda j: solve_policy_job(inputs, j[0], j[1], region.policy, work / label, parallel=False), jobs))
    t_solve = time.perf_counter() - t0
    tz = ZoneInfo(region.timezone)
    loc = lambda s: datetime.fromisoformat(s).astimezone(tz).strftime("%H:%M")  # noqa: E731
    rows = []
    for r in res:
        pol = read_policy(r["path"])
        s = policy_summary(pol)
        row = {"variant": r["variant"], "phase": r["phase"], "seconds": r["seconds"], **s,
               "windows_local": " ".join(f"{loc(a)}-{loc(b)}" for a, b in s["windows"])}
        if old:
            water = ~pol["avoid"].values.astype(bool)
            tgt, dng = old_regions(pol)
            row["old_danger_frac"] = float((dng & water).sum() / water.sum())
            row["old_target_frac"] = float((tgt & water).sum() / water.sum())
        rows.append(row)
    print(f"\n## {label}: phase rule {ds.attrs['phase_rule']}, window_bounds {region.policy.window_bounds}; "
          f"{len(jobs)} policies, ingest {t_ingest:.1f} s, solve {t_solve:.1f} s ({workers} threads)")
    if ds.attrs.get("phase_note"):
        print(f"note: {ds.attrs['phase_note']}")
    head = (f"{'variant':<7} {'phase':<10} {'windows (local)':<24} {'dmax':>6} {'dp95':>6} {'a_sh':>5} {'b_c':>5} "
            f"{'s':>6} {'danger%':>8} {'target%':>8} {'reach%':>7}")
    if old:
        head += f" {'old danger%':>11} {'old target%':>11}"
    print(head)
    for r in rows:
        line = (f"{r['variant']:<7} {r['phase']:<10} {r['windows_local']:<24} {r['delta_max_m_s']:6.3f} "
                f"{r['delta_p95_m_s']:6.3f} {r['a_shore_bound_m_s']:5.2f} {r['b_center_bound_m_s']:5.2f} "
                f"{r['s_worst_m_s']:6.3f} {100 * r['danger_frac']:8.1f} {100 * r['target_frac']:8.1f} "
                f"{100 * r['reach_center_frac']:7.1f}")
        if old:
            line += f" {100 * r['old_danger_frac']:11.1f} {100 * r['old_target_frac']:11.1f}"
        print(line)
    for v in region.path_variants:
        vr = [r for r in rows if r["variant"] == v]
        w = np.array([sum((datetime.fromisoformat(b) - datetime.fromisoformat(a)).total_seconds()
                          for a, b in r["windows"]) for r in vr])
        avg = lambda k: float(np.sum(w * np.array([r[k] for r in vr])) / w.sum())  # noqa: E731
        extra = (f", old danger {100 * avg('old_danger_frac'):.1f} %, old target {100 * avg('old_target_frac'):.1f} %"
                 if old else "")
        print(f"{v}: time-weighted danger {100 * avg('danger_frac'):.1f} %, target {100 * avg('target_frac'):.1f} %, "
              f"reach {100 * avg('reach_center_frac'):.1f} %; worst s {min(r['s_worst_m_s'] for r in vr):.3f} m/s{extra}")
    return rows


def main() -> None:
    from tasks.ingest.region import RegionConfig, default_region_path
    from tasks.ingest.stage import obtain_forecast

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--date", default="2026-06-03")
    ap.add_argument("--resolution", type=float, default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=None, help="work folder (default: a temporary one)")
    a = ap.parse_args()
    region = RegionConfig.load(default_region_path())
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(a.out or tmp)
        work.mkdir(parents=True, exist_ok=True)
        fc = obtain_forecast(str(default_region_path()), a.date, None, str(work / "cache"))["path"]
        paper = replace(region, tide_phases=replace(region.tide_phases, rule="clock"),
                        policy=replace(region.policy, window_bounds="off"))
        run(paper, fc, a.date, a.resolution, a.workers, work, "A-clock-fixed", old=True)
        run(region, fc, a.date, a.resolution, a.workers, work, "B-tide-delta-max", old=False)
        p95 = replace(region, policy=replace(region.policy, window_bounds="p95"))
        run(p95, fc, a.date, a.resolution, a.workers, work, "C-tide-delta-p95", old=False)
        print(json.dumps({"date": a.date, "resolution_m": a.resolution or region.resolution_m}))


if __name__ == "__main__":
    main()
