"""A small twin experiment with the real simulator and controller (the benchmark's recipe on the
stylised fork at 20 m): the analysis beats the forecast against the truth near the drifters,
keeping the actuated fixes is worse, and the velocity errors are calibrated."""

from __future__ import annotations

from datetime import timedelta

import numpy as np
import pytest

from tasks.simulate import twin
from tasks.ingest.region import RegionConfig, stylised_region_path

DATE = "2026-06-03"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from tasks.assimilate.feedback import write_cf_grid
    from tasks.assimilate.pipeline import assimilate_day
    from tasks.ingest import synthetic
    from tasks.ingest.tides import day_window

    tmp = tmp_path_factory.mktemp("twin")
    cfg = tmp / "region.yaml"
    text = stylised_region_path().read_text().replace("model_resolution_m: 10.0", "model_resolution_m: 20.0")
    cfg.write_text(text.replace("layers_path: ", f"layers_path: {stylised_region_path().parent}/"))
    region = RegionConfig.load(cfg)
    spec = twin.TruthSpec(perturbation=0.1)
    fc = synthetic.write_forecast(region, DATE, tmp / "forecast.nc")
    grid, water, times, f, truth = twin.flows(region, DATE, spec)
    truth_path = write_cf_grid(tmp / "truth.nc", grid, times, *truth, attrs={"title": "truth"})
    policies = twin.build_policies(cfg, fc, tmp, DATE, resolution=20.0, n_phases=2, variant="west")
    start, _ = day_window(DATE, region.timezone)
    log_dir, summaries = twin.sim_logs(region, truth_path, policies, tmp, batches=3, drifters=3, hours=1.0,
                                       seed=3, start=start + timedelta(hours=8), span_h=6.0)
    res = assimilate_day(region_path=str(cfg), date=DATE, catalog_root=tmp / "cat", out_dir=tmp / "out",
                         forecast_path=fc, logs=[log_dir], now="2026-06-05T00:00:00Z")
    return {"region": region, "grid": grid, "water": water, "times": times, "fc": f, "truth": truth, "res": res,
            "log_dir": log_dir, "tmp": tmp, "summaries": summaries}


def test_analysis_beats_the_forecast_near_the_drifters(run):
    from catalog import Catalog
    from tasks.assimilate.analysis import corrected
    from tasks.assimilate.feedback import read_correction

    r = run["res"]
    assert r["passive"]["actuated"] > 0  # the real controller did actuate
    vel = Catalog(run["tmp"] / "cat").sql("SELECT * FROM velocities")
    corr = read_correction(r["analysis_path"])
    ua, va, _ = corrected(*run["fc"], corr["chi"], corr["ref_u"], corr["ref_v"], run["grid"])
    m = twin.near_obs_mask(run["grid"], run["water"], vel["x"], vel["y"])
    P = lambda uv: twin.phase_fields(uv[0], uv[1], run["times"], run["region"], DATE)  # noqa: E731
    f, t, a = P(run["fc"]), P(run["truth"]), P((ua, va))
    ratio = twin.rmse(*a, *t, m) / twin.rmse(*f, *t, m)
    assert ratio < 0.75
    calib = twin.velocity_calibration(vel, *run["truth"], run["times"], run["grid"], run["water"])
    assert 0.6 < calib["within_1sigma"] < 0.76


def test_keeping_actuated_fixes_is_worse(run):
    from tasks.assimilate.analysis import analyse, corrected
    from tasks.assimilate.feedback import read_forecast_arrays
    from tasks.assimilate.parse import parse_logs
    from tasks.assimilate.passive import passive_velocities, superobs
    from tasks.assimilate.pipeline import log_files
    from tasks.assimilate.qc import qc_fixes
    from tasks.ingest.region import region_grid

    region = run["region"]
    parsed = parse_logs(log_files([run["log_dir"]]), region=region)
    q = qc_fixes(parsed.fixes, region_bounds=region_grid(region).bounds, now="2026-06-05T00:00:00Z")
    kept = passive_velocities(q.assign(mode="drift")).velocities
    stripped = passive_velocities(q).velocities
    g, ft, ub, vb = read_forecast_arrays(run["tmp"] / "forecast.nc", region)
    m = twin.near_obs_mask(run["grid"], run["water"], stripped["x"], stripped["y"])
    P = lambda uv: twin.phase_fields(uv[0], uv[1], run["times"], region, DATE)  # noqa: E731
    t = P(run["truth"])
    errs = []
    for vel in (stripped, kept):
        an = analyse(ub, vb, ft, g, superobs(vel))
        errs.append(twin.rmse(*P(corrected(ub, vb, an.chi, an.ref_u, an.ref_v, g)[:2]), *t, m))
    assert errs[1] > 1.2 * errs[0]
