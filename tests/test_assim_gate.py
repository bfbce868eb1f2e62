"""Assimilation that does no harm: leeway recovered on a constructed case, a tide timing error
found, k-fold scores never use a drifter's own data, and the gate refuses an analysis that is
worse on held-out drifters (the next day then uses the forecast, and says why)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from catalog import Catalog
from tasks.assimilate import analysis as A
from tasks.assimilate import feedback as F
from tasks.assimilate import gate, windage
from tasks.ingest import synthetic
from tests.assim_support import split_world

DATE = "2026-06-03"
FAST = dict(shift_grid_min=(0.0,), length_grid_m=(600.0,), sigma_u_grid_ms=(0.1, 0.25), sigma_repr_grid_ms=(0.02,))


@pytest.fixture(scope="module")
def setup():
    return split_world(DATE)


def tracks(grid, water, tt, flow, *, drifters=8, per=60, noise=0.01, seed=0, push=None, bias=None):
    """Observations of ``flow`` by ``drifters`` drifters, ``per`` each, at random water points and
    times of the day, plus ``push(t_s) -> (n, 2)`` (a leeway) and per-drifter constant ``bias``."""
    rng = np.random.default_rng(seed)
    iy, ix = np.nonzero(water)
    n = drifters * per
    k = rng.integers(0, len(iy), n)
    x = grid.x[ix[k]] + rng.uniform(-0.3, 0.3, n) * grid.dx
    y = grid.y[iy[k]] + rng.uniform(-0.3, 0.3, n) * grid.dy
    t0, t1 = tt[0].astype(np.int64), tt[-1].astype(np.int64)
    ot = np.sort(rng.uniform(t0 + 3 * 3600e9, t1 - 3 * 3600e9, n)).astype(np.int64).astype("datetime64[ns]")
    Wm, _ = A.point_weights(grid, water, x, y)
    u, v = A.background_at(flow[0], flow[1], tt, Wm, ot)
    ids = np.array([f"d{j % drifters:02d}" for j in range(n)])
    if push is not None:
        p = push(ot.astype(np.int64) / 1e9)
        u, v = u + p[:, 0], v + p[:, 1]
    if bias is not None:
        b = np.array([bias[int(d[1:])] for d in ids])
        u, v = u + b[:, 0], v + b[:, 1]
    return pd.DataFrame({"drifter": ids, "time": pd.to_datetime(ot, utc=True), "x": x, "y": y,
                         "u": u + rng.normal(0, noise, n), "v": v + rng.normal(0, noise, n), "u_err": noise, "v_err": noise})


def field_rmse(u, v, truth, water):
    return float(np.sqrt(np.nanmean((u - truth[0])[:, water] ** 2 + (v - truth[1])[:, water] ** 2)))


def test_leeway_is_recovered_with_a_known_coefficient(setup):
    """Drifters move with the water plus 4 % of a wind that turns through the day (the shore's
    forecast is right): the joint estimate finds alpha = 0.04 (prior 0.03) and still recovers the
    split error; removing no leeway reads the wind as water and is worse."""
    region, grid, water, tt, fc, truth = setup
    t_day = tt.astype(np.int64) / 1e9
    wind = windage.WindForecast(times_s=tuple(t_day[[0, 14, -1]]), speeds=(2.0, 5.0, 3.0), froms=(270.0, 200.0, 120.0))
    alpha = 0.04
    obs = tracks(grid, water, tt, truth, push=lambda t: alpha * wind.at(t), seed=1)
    st = A.AnalysisSettings(wind=wind, folds=0, **FAST)
    an = A.analyse(*fc, tt, grid, obs, settings=st)
    assert an.info["leeway"]["alpha"] == pytest.approx(alpha, abs=0.004)
    ua, va, _ = A.corrected(*fc, an.chi, an.ref_u, an.ref_v, grid)
    ignored = A.analyse(*fc, tt, grid, obs, settings=replace(st, estimate_leeway=False,
                                                             leeway=windage.LeewaySettings(alpha0=0.0)))
    ui, vi, _ = A.corrected(*fc, ignored.chi, ignored.ref_u, ignored.ref_v, grid)
    err_f, err_a, err_i = (field_rmse(*uv, truth, water) for uv in ((fc[0], fc[1]), (ua, va), (ui, vi)))
    assert err_a < 0.4 * err_f and err_i > 1.5 * err_a


def test_leeway_estimate_alone_against_a_known_flow():
    rng = np.random.default_rng(4)
    t = np.linspace(0, 86400, 400)
    wind = windage.WindForecast(times_s=(0.0, 86400.0), speeds=(1.0, 6.0), froms=(0.0, 90.0))
    water_u, water_v = rng.normal(0, 0.3, 400), rng.normal(0, 0.3, 400)
    push = 0.025 * wind.at(t) + np.array([0.01, -0.005])
    est = windage.estimate(t, water_u + push[:, 0] + rng.normal(0, 0.005, 400), water_v + push[:, 1] + rng.normal(0, 0.005, 400),
                           water_u, water_v, 0.005, wind)
    assert est["alpha"] == pytest.approx(0.025, abs=0.002)
    assert est["delta_e"] == pytest.approx(0.01, abs=0.003) and est["delta_n"] == pytest.approx(-0.005, abs=0.003)


def test_a_tide_timing_error_is_found_and_carried_to_the_correction(setup):
    """The truth is the forecast 30 minutes late: the likelihood picks a 30-minute shift and the
    corrected field is the late forecast."""
    region, grid, water, tt, fc, _ = setup
    late = tuple(A.shift_in_time(f, tt, 1800.0) for f in fc)
    obs = tracks(grid, water, tt, late, seed=2)
    st = A.AnalysisSettings(folds=0, **{**FAST, "shift_grid_min": (-30.0, -15.0, 0.0, 15.0, 30.0, 45.0)})
    an = A.analyse(*fc, tt, grid, obs, settings=st)
    assert an.time_shift_s == pytest.approx(1800.0)
    ua, va, _ = A.corrected(*fc, an.chi, an.ref_u, an.ref_v, grid, times=tt, time_shift_s=an.time_shift_s)
    inner = slice(3, -3)  # the ends are held, not extrapolated
    assert field_rmse(ua[inner], va[inner], (late[0][inner], late[1][inner]), water) < \
        0.3 * field_rmse(fc[0][inner], fc[1][inner], (late[0][inner], late[1][inner]), water)


def test_kfold_never_scores_a_drifter_it_fitted(setup):
    """Drifter d03 reports a 0.3 m/s eastward bias nobody else sees. Fitted on itself the
    analysis would absorb much of it; held out, its innovation keeps the bias. And every fold's
    fit is handed only rows of the other folds' drifters."""
    region, grid, water, tt, fc, truth = setup
    bias = np.zeros((8, 2))
    bias[3] = (0.3, 0.0)
    obs = tracks(grid, water, tt, truth, bias=bias, seed=3)
    seen = []

    class Recording(A._Problem):
        def tuned_fit(self, rows):
            seen.append(set(self.drifters[rows]))
            return super().tuned_fit(rows)

    st = A.AnalysisSettings(tune=False, folds=4)
    water_b = np.all(np.isfinite(fc[0]) & np.isfinite(fc[1]), axis=0)
    basis = A.build_basis(water_b, grid)
    ot = obs["time"].dt.tz_convert("UTC").dt.tz_localize(None).to_numpy().astype("datetime64[ns]").astype(np.int64)
    Wm, _ = A.point_weights(grid, water_b, obs["x"].to_numpy(), obs["y"].to_numpy())
    meas2 = np.concatenate([obs["u_err"], obs["v_err"]]).astype(float) ** 2
    prob = Recording(*fc, tt, basis, Wm, ot, obs["u"].to_numpy(), obs["v"].to_numpy(), meas2,
                     obs["drifter"].to_numpy(), st, 100.0)
    ho = A.kfold_scores(prob, 4)
    assert ho["folds"] == 4 and len(seen) == 4
    for f, used in zip(ho["per_fold"], seen):
        assert not used & set(f["drifters"])  # no held-out drifter among the rows fitted
        assert used | set(f["drifters"]) == set(obs["drifter"])
    held = ho["per_drifter"]["d03"]["rms_analysis_ms"]
    assert held > 0.8 * 0.3 / np.sqrt(2)  # the bias (0.3 m/s on u, 0 on v) is not predicted
    inside = A.analyse(*fc, tt, grid, obs[obs["drifter"] == "d03"], settings=replace(st, folds=0))
    assert inside.info["residual_rms_ms"] < 0.5 * held  # what fitting itself would have scored


def test_gate_refuses_an_analysis_worse_on_held_out_drifters_and_the_next_day_keeps_the_forecast(setup, tmp_path):
    """The forecast is the truth; every drifter carries its own 0.08 m/s bias (a fouled hull):
    the analysis fits them as flow, which is harm. Held out, it does not beat the forecast, the
    gate says no, and the next day's run uses the forecast and says why."""
    region, grid, water, tt, fc, _ = setup
    rng = np.random.default_rng(5)
    ang = rng.uniform(0, 2 * np.pi, 8)
    bias = 0.08 * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    obs = tracks(grid, water, tt, fc, bias=bias, seed=5)
    an = A.analyse(*fc, tt, grid, obs, settings=A.AnalysisSettings(**FAST, estimate_leeway=False))
    ua, va, _ = A.corrected(*fc, an.chi, an.ref_u, an.ref_v, grid)
    assert field_rmse(ua, va, fc, water) > 0.005  # it did change a perfect forecast: harm
    assert an.info["heldout"]["ratio"] > 0.95 and not an.info["gate"]["applied"]
    path = F.write_analysis(tmp_path / "analysis.nc", an, *fc, grid, region_id=region.region_id, date=DATE,
                            attrs=gate.gate_attrs(an.info))
    d = gate.decide(path)
    assert not d.applied and d.reason.startswith("not applied") and "\n" not in d.reason
    cat = Catalog(tmp_path / "catalog")
    aid = cat.register(path, "analysis", region=region.region_id,   # as the pipeline registers it
                       properties={"analysis_date": DATE, "n_obs": an.info.get("n_obs_used", 0)})
    fc2 = synthetic.write_forecast(region, "2026-06-04", tmp_path / "fc2.nc")
    out = F.apply_corrections(fc2, region=region, date="2026-06-04", catalog_root=tmp_path / "catalog", out_dir=tmp_path / "c")
    assert out["applied"] == [] and out["path"] == str(fc2)
    assert aid in out["note"] and "not applied" in out["note"]


def test_gate_applies_an_analysis_that_beats_the_forecast_on_held_out_drifters(setup):
    """The truth has another branch split: the analysis is better against the truth (checked
    on the field itself) and the gate, which sees only the held-out innovations, applies it."""
    region, grid, water, tt, fc, truth = setup
    an = A.analyse(*fc, tt, grid, tracks(grid, water, tt, truth, seed=6), settings=A.AnalysisSettings(**FAST))
    ua, va, _ = A.corrected(*fc, an.chi, an.ref_u, an.ref_v, grid)
    assert field_rmse(ua, va, truth, water) < 0.5 * field_rmse(*fc, truth, water)
    assert an.info["gate"]["applied"] and an.info["heldout"]["ratio"] < 0.8


def test_gate_passes_an_analysis_that_is_the_truth(setup):
    """The truth is in the analysis's own basis (the same potential flow with another branch
    split) and the drifters report it with 2 mm/s noise: the analysis is the truth (checked on the
    field), held out by drifter and in space it beats the forecast by far, and the gate applies it."""
    region, grid, water, tt, fc, truth = setup
    an = A.analyse(*fc, tt, grid, tracks(grid, water, tt, truth, noise=0.002, seed=7), settings=A.AnalysisSettings(**FAST))
    ua, va, _ = A.corrected(*fc, an.chi, an.ref_u, an.ref_v, grid)
    assert field_rmse(ua, va, truth, water) < 0.1 * field_rmse(*fc, truth, water)
    ho = an.info["heldout"]
    assert ho["ratio"] < 0.3 and ho["space"]["folds"] >= 2 and ho["space"]["ratio"] < 0.3
    assert an.info["gate"]["applied"] and "held out in space" in an.info["gate"]["reason"]


def test_gate_refuses_an_analysis_of_pure_noise(setup):
    """The forecast is the truth and the drifters report it with white noise only (0.05 m/s, as
    stated): nothing is there to correct, whatever the analysis takes from the data is noise, and
    held out it cannot beat the forecast: refused."""
    region, grid, water, tt, fc, _ = setup
    an = A.analyse(*fc, tt, grid, tracks(grid, water, tt, fc, noise=0.05, seed=8), settings=A.AnalysisSettings(**FAST))
    ho = an.info["heldout"]
    assert ho["ratio"] > 0.95 and ho["space"]["ratio"] > 0.95
    assert not an.info["gate"]["applied"] and an.info["gate"]["reason"].startswith("not applied")


def test_space_score_never_fits_the_tile_it_scores(setup):
    """Every fit of the held-out-in-space score is handed the rows of all tile folds but one, and
    each fold is left out once."""
    region, grid, water, tt, fc, truth = setup
    obs = tracks(grid, water, tt, truth, seed=9)
    seen = []

    class Recording(A._Problem):
        def fit(self, shift_s, hyper, rows):
            seen.append(np.asarray(rows))
            return super().fit(shift_s, hyper, rows)

    st = A.AnalysisSettings(tune=False, folds=0, space_block_m=200.0)
    water_b = np.all(np.isfinite(fc[0]) & np.isfinite(fc[1]), axis=0)
    basis = A.build_basis(water_b, grid)
    ot = obs["time"].dt.tz_convert("UTC").dt.tz_localize(None).to_numpy().astype("datetime64[ns]").astype(np.int64)
    Wm, _ = A.point_weights(grid, water_b, obs["x"].to_numpy(), obs["y"].to_numpy())
    meas2 = np.concatenate([obs["u_err"], obs["v_err"]]).astype(float) ** 2
    xy = obs[["x", "y"]].to_numpy()
    prob = Recording(*fc, tt, basis, Wm, ot, obs["u"].to_numpy(), obs["v"].to_numpy(), meas2,
                     obs["drifter"].to_numpy(), st, 100.0, obs_xy=xy)
    rows = np.arange(len(obs))
    sc = prob.space_score(0.0, (600.0, 0.1, 0.02), rows)
    fold = (np.floor(xy[:, 0] / 200.0).astype(int) % 2) + 2 * (np.floor(xy[:, 1] / 200.0).astype(int) % 2)
    assert sc["folds"] == len(set(fold)) == len(seen) >= 2
    left = [set(fold) - set(fold[r]) for r in seen]
    assert all(len(x) == 1 for x in left) and set().union(*left) == set(fold)
    assert all(len(r) == np.count_nonzero(fold != next(iter(x))) for r, x in zip(seen, left))


def test_gate_rules():
    base = {"folds": 5, "drifters": 10, "rms_analysis_ms": 0.02, "rms_forecast_ms": 0.04, "ratio": 0.5, "drifters_better": 9}
    assert gate.decide_scores(base).applied
    space = {"folds": 4, "block_m": 300.0, "rms_analysis_ms": 0.02, "rms_forecast_ms": 0.04, "ratio": 0.5}
    assert gate.decide_scores({**base, "space": space}).applied
    assert not gate.decide_scores({**base, "space": {**space, "ratio": 0.97}}).applied
    assert not gate.decide_scores({**base, "space": {"folds": 0, "reason": "one tile"}}).applied
    assert not gate.decide_scores({**base, "drifters": 2}).applied
    assert not gate.decide_scores({**base, "ratio": 0.97, "rms_analysis_ms": 0.0388}).applied
    assert not gate.decide_scores({**base, "drifters_better": 4}).applied
    assert "no held-out" in gate.decide_scores({"folds": 0, "reason": "no observation"}).reason


def test_drifters_released_together_are_held_out_together():
    t = np.array([0, 0, 0, 3000, 3100, 7200, 7200, 7300], dtype=np.int64) * 1_000_000_000
    ids = np.array(["a", "b", "c", "d", "e", "f", "g", "h"])
    obs_ns = np.concatenate([t, t + 60_000_000_000])  # each drifter seen twice
    drifters = np.concatenate([ids, ids])
    assert A.release_groups(drifters, obs_ns, 600.0) == [["a", "b", "c"], ["d", "e"], ["f", "g", "h"]]
