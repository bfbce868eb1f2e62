"""Twin experiment of the assimilation: does feeding passive drift back help?

Truth (``tasks.simulate.twin``): the synthetic forecast's flow with another branch split at the
fork (Georgiana Slough 38 % instead of 25 %) and a smooth along-channel perturbation (20 % of the
rms unit flow), both carried by the tidal discharge; on day 2 the truth's river discharge is
5 % higher than the forecast's and the perturbation has moved 150 m (things day 1 cannot know).

Drifters: ``tasks.simulate.sim`` — the real controller on the real signed policy files (solved from
the *forecast* of day 1 with the daily stages), moving in the *truth*, GPS noise 3 m, dropouts,
outliers; batches released through the day so that every tide phase is sampled. ``--standin``
uses the labelled stand-in tracks of ``tasks.simulate.twin.standin_logs`` instead.

Pipeline: ``tasks.assimilate.pipeline.assimilate_day`` (parse -> QC -> passive velocities ->
superobs -> 3D-Var -> analysis file in the catalog), then ``feedback.apply_corrections`` on the
day-2 forecast (the path ``daily --assimilate`` takes).

Scores: vector RMSE over the water cells within 100 m of a passive observation, at the tide-phase
times of the day, analysis / forecast (day 1) and corrected / plain forecast (day 2); the same
with the actuated fixes wrongly kept as passive; the calibration of the velocity error estimate.
Last line: ``analysis_rmse_ratio=R1 next_day_rmse_ratio=R2``.

    .venv/bin/python benchmarks/twin.py [--quick] [--seed 0] [--standin] [--workspace DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from datetime import timedelta
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

DATE1, DATE2 = "2026-06-03", "2026-06-04"


def scores(region, grid, water, times, fc, truth, an_uv, vel, date):
    from tasks.simulate import twin

    m = twin.near_obs_mask(grid, water, vel["x"], vel["y"], 100.0)
    P = lambda uv: twin.phase_fields(uv[0], uv[1], times, region, date)  # noqa: E731
    f, t, a = P(fc), P(truth), P(an_uv)
    rf, ra = twin.rmse(*f, *t, m), twin.rmse(*a, *t, m)
    return {"cells": int(m.sum()), "rmse_forecast_ms": rf, "rmse_analysis_ms": ra, "ratio": ra / rf}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer policies/drifters/hours (under 3 minutes)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--standin", action="store_true", help="stand-in tracks instead of tasks.simulate.sim")
    ap.add_argument("--workspace", default=None, help="work folder (default: a new temporary folder)")
    args = ap.parse_args(argv)
    t_all = time.perf_counter()

    from tasks.simulate import twin
    from tasks.simulate.twin import build_policies, sim_logs
    from tasks.assimilate.analysis import analyse, corrected
    from tasks.assimilate.feedback import apply_corrections, read_correction, read_forecast_arrays, write_cf_grid
    from tasks.assimilate.parse import parse_logs
    from tasks.assimilate.passive import passive_velocities, superobs
    from tasks.assimilate.pipeline import assimilate_day, log_files
    from tasks.assimilate.qc import qc_fixes
    from tasks.ingest.region import RegionConfig, default_region_path, region_grid
    from tasks.ingest.stage import obtain_forecast
    from tasks.ingest.tides import day_window

    ws = Path(args.workspace or tempfile.mkdtemp(prefix="driftnav-twin-"))
    ws.mkdir(parents=True, exist_ok=True)
    region_path = str(default_region_path())
    region = RegionConfig.load(region_path)
    spec = twin.TruthSpec()
    cfg = dict(resolution=20.0 if args.quick else None, n_phases=4 if args.quick else None,
               batches=8 if args.quick else 8, drifters=3 if args.quick else 6, hours=3.0 if args.quick else 3.0)
    timings = {}

    t = time.perf_counter()
    fc1 = obtain_forecast(region_path, DATE1, None, str(ws / "cache"))["path"]
    grid, water, times, fc, truth = twin.flows(region, DATE1, spec, day=0)
    truth_path = write_cf_grid(ws / "truth_day1.nc", grid, times, truth[0], truth[1],
                               attrs={"title": "twin truth day 1", "region_id": region.region_id})
    start, _ = day_window(DATE1, region.timezone)
    timings["truth"] = time.perf_counter() - t

    t = time.perf_counter()
    if args.standin:
        from tasks.simulate.sim import default_release

        logs = twin.standin_logs(grid, water, times, truth[0], truth[1], start=start + timedelta(hours=1),
                                 hours=22.0, drifters=cfg["batches"] * cfg["drifters"],
                                 release=default_release(region, grid), release_every_s=22 * 3600 / (cfg["batches"] * cfg["drifters"]),
                                 seed=args.seed, max_track_s=cfg["hours"] * 3600)
        log_dir = ws / "logs"
        log_dir.mkdir(exist_ok=True)
        for d, b in logs.items():
            (log_dir / f"{d}.jsonl").write_bytes(b)
        sim_summary = [{"drifters": len(logs), "source": "stand-in tracks (tasks.simulate.twin.standin_logs)"}]
        timings["tracks"] = time.perf_counter() - t
    else:
        policies = build_policies(region_path, fc1, ws, DATE1, resolution=cfg["resolution"], n_phases=cfg["n_phases"],
                                  variant=next(iter(region.path_variants)))
        timings["policies"] = time.perf_counter() - t
        t = time.perf_counter()
        log_dir, sim_summary = sim_logs(region, truth_path, policies, ws, batches=cfg["batches"], drifters=cfg["drifters"],
                                        hours=cfg["hours"], seed=args.seed, start=start)
        timings["sim"] = time.perf_counter() - t

    # the pipeline, as `driftnav assimilate` runs it
    t = time.perf_counter()
    res = assimilate_day(region_path=region_path, date=DATE1, catalog_root=str(ws / "catalog"), out_dir=ws / "assim",
                         forecast_path=fc1, logs=[log_dir], now="2026-06-05T00:00:00Z")
    timings["assimilate"] = time.perf_counter() - t
    corr = read_correction(res["analysis_path"])
    g, ftimes, ub, vb = read_forecast_arrays(fc1, region)
    ua, va, _ = corrected(ub, vb, corr["chi"], corr["ref_u"], corr["ref_v"], g)
    import pandas as pd

    from catalog import Catalog

    vel = Catalog(ws / "catalog").sql("SELECT * FROM velocities")
    times_s = ftimes.astype("datetime64[s]").astype(np.int64)
    s1 = scores(region, grid, water, times_s, (ub, vb), truth, (ua, va), vel, DATE1)
    calib = twin.velocity_calibration(vel, truth[0], truth[1], times, grid, water)

    # actuated segments wrongly kept: every fix counted as passive drift
    files = log_files([log_dir])
    parsed = parse_logs(files, region=region)
    q = qc_fixes(parsed.fixes, region_bounds=region_grid(region).bounds, now="2026-06-05T00:00:00Z")
    q_all = q.assign(mode="drift")
    day0, day1 = day_window(DATE1, region.timezone)
    q_all = q_all[(q_all["time"] >= pd.Timestamp(day0)) & (q_all["time"] < pd.Timestamp(day1))].reset_index(drop=True)
    pv_all = passive_velocities(q_all)
    an_all = analyse(ub, vb, ftimes, g, superobs(pv_all.velocities))
    ua_k, va_k, _ = corrected(ub, vb, an_all.chi, an_all.ref_u, an_all.ref_v, g)
    s_kept = scores(region, grid, water, times_s, (ub, vb), truth, (ua_k, va_k), vel, DATE1)
    calib_kept = twin.velocity_calibration(pv_all.velocities, truth[0], truth[1], times, grid, water)

    # day 2: the next daily's forecast corrected by day 1's analysis (feedback.apply_corrections)
    t = time.perf_counter()
    fc2 = obtain_forecast(region_path, DATE2, None, str(ws / "cache"))["path"]
    fb = apply_corrections(fc2, region=region, date=DATE2, catalog_root=str(ws / "catalog"), out_dir=ws / "cache" / "corrected")
    _, times2, ub2, vb2 = read_forecast_arrays(fc2, region)
    _, _, uc2, vc2 = read_forecast_arrays(fb["path"], region)
    _, _, _, _, truth2 = twin.flows(region, DATE2, spec, day=1)
    s2 = scores(region, grid, water, times2.astype("datetime64[s]").astype(np.int64), (ub2, vb2), truth2, (uc2, vc2), vel, DATE2)
    timings["day2"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t_all

    p = res["passive"]
    print(f"twin experiment ({'quick' if args.quick else 'full'}, seed {args.seed}, "
          f"{'stand-in tracks' if args.standin else 'tasks.simulate.sim + real controller'}), region {region.region_id}, "
          f"days {DATE1} / {DATE2}, workspace {ws}")
    print(f"truth: shares {dict(spec.shares)}, perturbation {spec.perturbation:g} x rms unit flow, "
          f"day-2 river x{spec.river_factor[1]:g}, shift {spec.shift_per_day_m:g} m")
    print(f"fixes {res['fixes']} (day {res['fixes_of_day']}), quarantined {res['quarantined']}, actuated {p['actuated']}, "
          f"failsafe {p['failsafe']}, guard {p['guard']}, qc {p['qc']}, velocities {res['velocities']}, superobs {res['superobs']}")
    print(f"sim: {json.dumps(sim_summary)}")
    print(f"{'score':44s} {'cells':>6s} {'forecast':>9s} {'analysis':>9s} {'ratio':>6s}")
    for name, sc in (("day 1 analysis vs truth", s1), ("day 2 corrected forecast vs truth", s2),
                     ("day 1 with actuated fixes kept (wrong)", s_kept)):
        print(f"{name:44s} {sc['cells']:6d} {sc['rmse_forecast_ms']:9.4f} {sc['rmse_analysis_ms']:9.4f} {sc['ratio']:6.3f}")
    print(f"velocity error estimate: n {calib['n']}, rmse {calib['rmse_ms']:.3f} m/s, median sigma {calib['median_sigma_ms']:.3f} m/s, "
          f"within 1 sigma {100 * calib['within_1sigma']:.1f} %, within 2 sigma {100 * calib['within_2sigma']:.1f} %")
    print(f"  (actuated kept: within 1 sigma {100 * calib_kept['within_1sigma']:.1f} %, rmse {calib_kept['rmse_ms']:.3f} m/s)")
    a = res["analysis"]
    print(f"bank values (m2/s per unit flow scale): background {a.get('bank_values_background')} -> analysis {a.get('bank_values_analysis')}")
    print(f"feedback: {fb['note']}")
    print("timings (s): " + ", ".join(f"{k} {v:.1f}" for k, v in timings.items()))
    print(f"analysis_rmse_ratio={s1['ratio']:.3f} next_day_rmse_ratio={s2['ratio']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
