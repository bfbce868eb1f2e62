"""Twin experiment of the assimilation: does feeding passive drift back help, and does the gate
keep it from doing harm?

Truth (``--truth``): ``synthetic`` = ``tasks.simulate.twin.synthetic_truth``, an independently
parameterised model of the channels (friction-dominated flow over a bed shoaling toward the
banks, Georgiana Slough 33 % instead of 25 %, the tide ``--timing-error`` minutes late), not the
forecast plus a perturbation in the analysis's basis; on day 2 its river discharge is 5 % higher
(something day 1 cannot know). ``hydro`` = an ANUGA run of the region (``driftnav hydro run``'s
function) with the tide lag as its ``tide_lag``; or ``--truth-files`` of runs already made (with
``--timing-error``: runs without a lag, their clocks moved by it, ``twin.lagged_copy``, which is the
lagged run once the spin-up has gone).

Drifters: ``tasks.simulate.sim`` — the real controller on the real signed policy files (solved
from the *forecast* of day 1 with the daily stages), moving in the truth and in the true wind
``--wind`` (the simulator's leeway, 3 % of the wind speed), GPS noise, dropouts, outliers;
batches released through the day. The shore side knows only a wind *forecast*
(``--wind-forecast``, default: the true wind 20 % weaker and from 20° further clockwise).
``--standin`` uses the labelled stand-in tracks of ``tasks.simulate.twin.standin_logs``.

Pipeline: ``tasks.assimilate.pipeline.assimilate_day`` (parse -> QC -> passive velocities ->
superobs -> 3D-Var with leeway, time shift and prior by maximum likelihood except the prior's
velocity std, chosen by held-out skill on tiles of channel the fit did not see; k-fold held-out
scores by drifter and in space, the gate), then ``feedback.apply_corrections`` on the day-2 forecast (the path
``daily --assimilate`` takes: the gate decides there).

Scores (vector RMSE, m/s): R1 = analysis / forecast against the truth over water cells within
100 m of a passive observation at the day's tide-phase times; R2 = what the next daily run used
(corrected if the gate applied the analysis, else the forecast) / the forecast, day 2, same
cells; R3 = the held-out innovations (k-fold by drifter) of the analysis / the forecast's (the
gate line also gives the score held out in space). Last
line: ``analysis_rmse_ratio=R1 next_day_rmse_ratio=R2 heldout_rmse_ratio=R3 applied=yes|no``.

    .venv/bin/python benchmarks/twin.py [--quick] [--truth synthetic|hydro] [--wind SPEED@FROM_DEG]
        [--timing-error MIN] [--wind-forecast SPEED@FROM_DEG] [--seed 0] [--standin] [--workspace DIR]
        [--cache DIR] [--logs DIR] [--truth-files DAY1 DAY2]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from datetime import timedelta
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from catalog import Catalog  # noqa: E402
from tasks.assimilate import gate  # noqa: E402
from tasks.assimilate.analysis import AnalysisSettings, analyse, corrected  # noqa: E402
from tasks.assimilate.feedback import apply_corrections, read_correction, read_forecast_arrays, write_cf_grid  # noqa: E402
from tasks.assimilate.parse import parse_logs  # noqa: E402
from tasks.assimilate.passive import passive_velocities, superobs  # noqa: E402
from tasks.assimilate.pipeline import AssimilateSettings, assimilate_day, log_files  # noqa: E402
from tasks.assimilate.qc import qc_fixes  # noqa: E402
from tasks.assimilate.windage import WindForecast, parse_wind  # noqa: E402
from tasks.ingest.region import RegionConfig, default_region_path, region_grid  # noqa: E402
from tasks.ingest.stage import obtain_forecast  # noqa: E402
from tasks.ingest.tides import day_window  # noqa: E402
from tasks.simulate import twin  # noqa: E402
from tasks.simulate.sim import SimConfig, default_release  # noqa: E402

DATE1, DATE2 = "2026-06-03", "2026-06-04"


def scores(region, grid, water, times, fc, truth, an_uv, vel, date):
    m = twin.near_obs_mask(grid, water, vel["x"], vel["y"], 100.0)
    P = lambda uv: twin.phase_fields(uv[0], uv[1], times, region, date)  # noqa: E731
    f, t, a = P(fc), P(truth), P(an_uv)
    rf, ra = twin.rmse(*f, *t, m), twin.rmse(*a, *t, m)
    return {"cells": int(m.sum()), "rmse_forecast_ms": rf, "rmse_analysis_ms": ra, "ratio": ra / rf}


def hydro_truth(region, date, *, tide_lag_min, discharge_scale, out_dir, quick):
    """Path of an ANUGA run of the region for local day ``date`` (``tasks.ingest.hydro.run``,
    cached by its inputs; the tide ``tide_lag_min`` late, discharge x ``discharge_scale``, no wind
    on the water: the wind acts on the drifters). Exits with one line when the hydro model is
    not in this tree."""
    try:
        from tasks.ingest.hydro.run import run_region  # ANUGA: only for --truth hydro
    except ImportError:
        raise SystemExit("--truth hydro: the ANUGA truth (tasks.ingest.hydro, `driftnav hydro run`) is not "
                         "available in this tree; use --truth synthetic") from None
    kw = {"tide_lag_min": tide_lag_min, "discharge_scale": discharge_scale, "wind": None}
    if quick:
        kw["mesh_m"] = 40.0
    return run_region(region, date, out_dir=out_dir, **kw)["path"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer policies/drifters (a few minutes)")
    ap.add_argument("--truth", choices=("synthetic", "hydro"), default="synthetic",
                    help="the world the drifters move in (default synthetic: tasks.simulate.twin.synthetic_truth)")
    ap.add_argument("--wind", default="0@270", help="true wind on the drifters, SPEED@FROM_DEG (m/s @ compass from)")
    ap.add_argument("--wind-forecast", default=None,
                    help="the wind the shore knows, SPEED@FROM_DEG (default: true speed x 0.8, direction + 20 deg)")
    ap.add_argument("--timing-error", type=float, default=0.0,
                    help="minutes the truth's tide is late against the forecast's (negative: early)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--standin", action="store_true", help="stand-in tracks instead of tasks.simulate.sim")
    ap.add_argument("--workspace", default=None, help="work folder (default: a new temporary folder)")
    ap.add_argument("--truth-files", nargs=2, default=None, metavar=("DAY1", "DAY2"),
                    help="with --truth hydro: the two days' runs already made (any file ingest reads, e.g. the .sww "
                         "of `driftnav hydro run`) instead of running them; with --timing-error, .sww runs without "
                         "a tide lag, whose clocks are then moved by it (tasks.simulate.twin.lagged_copy)")
    ap.add_argument("--logs", default=None, help="drifter logs of an earlier run with the same --truth/--wind/"
                                                 "--timing-error/--seed (its workspace's logs/): re-run only the shore side")
    ap.add_argument("--cache", default=None, help="folder for the forecast and the solved policies, reusable "
                                                  "across runs (default: the workspace)")
    args = ap.parse_args(argv)
    try:
        wind_true = parse_wind(args.wind)
        wind_fc = parse_wind(args.wind_forecast) if args.wind_forecast else WindForecast(
            0.8 * wind_true.speed_m_s, (wind_true.from_deg + 20.0) % 360.0)
    except ValueError as exc:
        ap.error(f"{exc} (--wind / --wind-forecast)")
    t_all = time.perf_counter()
    ws = Path(args.workspace or tempfile.mkdtemp(prefix="driftnav-twin-"))
    ws.mkdir(parents=True, exist_ok=True)
    cache = Path(args.cache) if args.cache else ws
    region_path = str(default_region_path())
    region = RegionConfig.load(region_path)
    spec = twin.TruthSpec(tide_lag_min=args.timing_error)
    cfg = dict(resolution=20.0 if args.quick else None, n_phases=4 if args.quick else None,
               batches=8, drifters=3 if args.quick else 6, hours=3.0)
    timings = {}

    t = time.perf_counter()
    fc1 = obtain_forecast(region_path, DATE1, None, str(cache / "cache"))["path"]
    grid, water, times, fc, truth = twin.flows(region, DATE1, spec, day=0)
    if args.truth_files and args.truth != "hydro":
        ap.error("--truth-files goes with --truth hydro")
    truth_files = args.truth_files
    if truth_files and args.timing_error:   # the runs' tide made late by moving their clocks (twin.lagged_copy)
        truth_files = [str(twin.lagged_copy(f, args.timing_error, ws / f"truth_day{k + 1}_lag{args.timing_error:+g}.sww"))
                       for k, f in enumerate(truth_files)]
    if truth_files:
        truth_path = truth_files[0]
        truth = twin.truth_file_flow(truth_path, region, times)
    elif args.truth == "hydro":
        truth_path = hydro_truth(region, DATE1, tide_lag_min=args.timing_error, discharge_scale=spec.river_factor[0],
                                 out_dir=cache, quick=args.quick)
        truth = twin.truth_file_flow(truth_path, region, times)
    else:
        truth_path = write_cf_grid(ws / "truth_day1.nc", grid, times, truth[0], truth[1],
                                   attrs={"title": "twin truth day 1", "region_id": region.region_id})
    start, _ = day_window(DATE1, region.timezone)
    timings["truth"] = time.perf_counter() - t

    t = time.perf_counter()
    if args.logs:
        log_dir = Path(args.logs)
        if not log_dir.is_dir():
            ap.error(f"--logs {args.logs!r} is not a folder of drifter logs")
        sim_summary = [{"source": f"logs of an earlier run: {log_dir}"}]
    elif args.standin:
        logs = twin.standin_logs(grid, water, times, truth[0], truth[1], start=start + timedelta(hours=1),
                                 hours=22.0, drifters=cfg["batches"] * cfg["drifters"],
                                 release=default_release(region, grid), release_every_s=22 * 3600 / (cfg["batches"] * cfg["drifters"]),
                                 seed=args.seed, max_track_s=cfg["hours"] * 3600)
        log_dir = ws / "logs"
        log_dir.mkdir(exist_ok=True)
        for d, b in logs.items():
            (log_dir / f"{d}.jsonl").write_bytes(b)
        sim_summary = [{"drifters": len(logs), "source": "stand-in tracks (tasks.simulate.twin.standin_logs), no wind"}]
        timings["tracks"] = time.perf_counter() - t
    else:
        policies = twin.build_policies(region_path, fc1, cache, DATE1, resolution=cfg["resolution"], n_phases=cfg["n_phases"],
                                       variant=next(iter(region.path_variants)))
        timings["policies"] = time.perf_counter() - t
        t = time.perf_counter()
        log_dir, sim_summary = twin.sim_logs(region, truth_path, policies, ws, batches=cfg["batches"], drifters=cfg["drifters"],
                                             hours=cfg["hours"], seed=args.seed, start=start,
                                             wind_m_s=wind_true.speed_m_s, wind_from_deg=wind_true.from_deg)
        timings["sim"] = time.perf_counter() - t

    # the pipeline, as `driftnav assimilate` runs it, with the shore's wind forecast
    t = time.perf_counter()
    aset = AssimilateSettings(analysis=AnalysisSettings(wind=wind_fc))
    res = assimilate_day(region_path=region_path, date=DATE1, catalog_root=str(ws / "catalog"), out_dir=ws / "assim",
                         forecast_path=fc1, logs=[log_dir], now="2026-06-05T00:00:00Z", settings=aset)
    timings["assimilate"] = time.perf_counter() - t
    corr = read_correction(res["analysis_path"])
    info = json.loads(corr["attrs"]["assimilation"])
    g, ftimes, ub, vb = read_forecast_arrays(fc1, region)
    ua, va, _ = corrected(ub, vb, corr["chi"], corr["ref_u"], corr["ref_v"], g, times=ftimes,
                          time_shift_s=info.get("time_shift_s", 0.0))
    vel = Catalog(ws / "catalog").sql("SELECT * FROM velocities")
    times_s = ftimes.astype("datetime64[s]").astype(np.int64)
    s1 = scores(region, grid, water, times_s, (ub, vb), truth, (ua, va), vel, DATE1)
    calib = twin.velocity_calibration(vel, truth[0], truth[1], times, grid, water)
    decision = gate.decide(res["analysis_path"])

    # the previous estimator (no leeway, no time shift, fixed prior) on the same superobs, for comparison
    t = time.perf_counter()
    files = log_files([log_dir])
    parsed = parse_logs(files, region=region)
    q = qc_fixes(parsed.fixes, region_bounds=region_grid(region).bounds, now="2026-06-05T00:00:00Z")
    day0, day1 = day_window(DATE1, region.timezone)
    q = q[(q["time"] >= pd.Timestamp(day0)) & (q["time"] < pd.Timestamp(day1))].reset_index(drop=True)
    obs = superobs(passive_velocities(q).velocities)
    plain = AnalysisSettings(tune=False, estimate_leeway=False, leeway=replace(aset.analysis.leeway, alpha0=0.0), folds=0)
    an_old = analyse(ub, vb, ftimes, g, obs, settings=plain)
    s_old = scores(region, grid, water, times_s, (ub, vb), truth,
                   corrected(ub, vb, an_old.chi, an_old.ref_u, an_old.ref_v, g)[:2], vel, DATE1)
    timings["previous estimator"] = time.perf_counter() - t

    # day 2: the next daily's forecast, corrected only if the gate lets the analysis through
    t = time.perf_counter()
    fc2 = obtain_forecast(region_path, DATE2, None, str(cache / "cache"))["path"]
    fb = apply_corrections(fc2, region=region, date=DATE2, catalog_root=str(ws / "catalog"), out_dir=ws / "cache" / "corrected")
    _, times2, ub2, vb2 = read_forecast_arrays(fc2, region)
    _, _, uc2, vc2 = read_forecast_arrays(fb["path"], region)
    times2_s = times2.astype("datetime64[s]").astype(np.int64)
    if truth_files:
        truth2 = twin.truth_file_flow(truth_files[1], region, times2_s)
    elif args.truth == "hydro":
        p2 = hydro_truth(region, DATE2, tide_lag_min=args.timing_error, discharge_scale=spec.river_factor[1],
                         out_dir=cache, quick=args.quick)
        truth2 = twin.truth_file_flow(p2, region, times2_s)
    else:
        _, _, _, _, truth2 = twin.flows(region, DATE2, spec, day=1)
    s2 = scores(region, grid, water, times2_s, (ub2, vb2), truth2, (uc2, vc2), vel, DATE2)
    ung = corrected(ub2, vb2, corr["chi"], corr["ref_u"], corr["ref_v"], g, times=times2,
                    time_shift_s=info.get("time_shift_s", 0.0))
    s2_ungated = scores(region, grid, water, times2_s, (ub2, vb2), truth2, ung[:2], vel, DATE2)
    timings["day2"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t_all

    p = res["passive"]
    ho = info.get("heldout", {})
    r3 = ho.get("ratio", float("nan"))
    print(f"twin experiment ({'quick' if args.quick else 'full'}, seed {args.seed}, "
          f"{'stand-in tracks' if args.standin else 'tasks.simulate.sim + real controller'}), region {region.region_id}, "
          f"days {DATE1} / {DATE2}, workspace {ws}")
    print(f"truth: {args.truth} {json.dumps(spec.__dict__)}; wind on the drifters {wind_true.speed_m_s:g} m/s from "
          f"{wind_true.from_deg:g}, shore's wind forecast {wind_fc.speed_m_s:g} m/s from {wind_fc.from_deg:g}")
    print(f"fixes {res['fixes']} (day {res['fixes_of_day']}), quarantined {res['quarantined']}, actuated {p['actuated']}, "
          f"failsafe {p['failsafe']}, guard {p['guard']}, qc {p['qc']}, velocities {res['velocities']}, superobs {res['superobs']}")
    print(f"sim: {json.dumps(sim_summary)}")
    print(f"{'score':52s} {'cells':>6s} {'forecast':>9s} {'analysis':>9s} {'ratio':>6s}")
    for name, sc in (("day 1 analysis vs truth (R1)", s1), ("day 1, previous estimator (no leeway/shift/ML)", s_old),
                     ("day 2 what the next run used vs truth (R2)", s2), ("day 2 corrected, ignoring the gate", s2_ungated)):
        print(f"{name:52s} {sc['cells']:6d} {sc['rmse_forecast_ms']:9.4f} {sc['rmse_analysis_ms']:9.4f} {sc['ratio']:6.3f}")
    if ho.get("folds"):
        print(f"held-out (k-fold by drifter, {ho['folds']} folds, {ho['drifters']} drifters): rms analysis "
              f"{ho['rms_analysis_ms']:.4f} m/s vs forecast {ho['rms_forecast_ms']:.4f} m/s, ratio {r3:.3f}, "
              f"{ho['drifters_better']}/{ho['drifters']} drifters better")
        sp = ho.get("space") or {}
        if sp.get("folds"):
            print(f"held-out in space ({sp['folds']} chequerboard folds of {sp['block_m']:g} m tiles): rms analysis "
                  f"{sp['rms_analysis_ms']:.4f} m/s vs forecast {sp['rms_forecast_ms']:.4f} m/s, ratio {sp['ratio']:.3f}")
    tu = info.get("tuned", {})
    lw = info.get("leeway", {})
    wf = lw.get("wind_forecast", [0.0, 0.0])
    push = (lw.get("alpha", 0) * wf[0] + lw.get("delta_e_ms", 0), lw.get("alpha", 0) * wf[1] + lw.get("delta_n_ms", 0))
    true_push = SimConfig.leeway * wind_true.at([0.0])[0]  # the simulator's leeway (its default)
    print(f"maximum likelihood: time shift {tu.get('time_shift_s', 0) / 60:+.0f} min, length {tu.get('length_m', 0):g} m, "
          f"sigma_u {tu.get('sigma_u_ms', 0):g} m/s, sigma_repr {tu.get('sigma_repr_ms', 0):g} m/s; leeway alpha "
          f"{lw.get('alpha', 0):.4f}, delta ({lw.get('delta_e_ms', 0):+.4f}, {lw.get('delta_n_ms', 0):+.4f}) m/s "
          f"-> push ({push[0]:+.4f}, {push[1]:+.4f}) m/s east/north, true ({true_push[0]:+.4f}, {true_push[1]:+.4f})")
    print(f"velocity error estimate: n {calib['n']}, rmse {calib['rmse_ms']:.3f} m/s, median sigma {calib['median_sigma_ms']:.3f} m/s, "
          f"within 1 sigma {100 * calib['within_1sigma']:.1f} %, within 2 sigma {100 * calib['within_2sigma']:.1f} %")
    print(f"bank values (m2/s per unit flow scale): background {info.get('bank_values_background')} -> "
          f"analysis {info.get('bank_values_analysis')}")
    print(f"gate: {decision.reason}")
    print(f"feedback: {fb['note']}")
    print("timings (s): " + ", ".join(f"{k} {v:.1f}" for k, v in timings.items()))
    print(f"analysis_rmse_ratio={s1['ratio']:.3f} next_day_rmse_ratio={s2['ratio']:.3f} "
          f"heldout_rmse_ratio={r3:.3f} applied={'yes' if decision.applied else 'no'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
