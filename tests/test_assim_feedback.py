"""Feedback: the analysis is a forecast ingest reads, the next day's forecast is corrected by the
latest earlier analysis from the catalog (and says so), and the CF trajectory export round-trips."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from catalog import Catalog
from tasks.assimilate import analysis as A
from tasks.assimilate import feedback as F
from tasks.ingest import adapters, synthetic
from tasks.ingest.region import RegionConfig, stylised_region_path


@pytest.fixture(scope="module")
def region():
    r = RegionConfig.load(stylised_region_path())
    return replace(r, synthetic=replace(r.synthetic, model_resolution_m=20.0))


def make_analysis(region, date, tmp, shift=0.1, seed=0):
    grid, water, times, ub, vb = synthetic.simulate(region, date)
    tt = (times * 1_000_000_000).astype("datetime64[ns]")
    rng = np.random.default_rng(seed)
    iy, ix = np.nonzero(water)
    k = rng.integers(0, len(iy), 200)
    obs = pd.DataFrame({"drifter": [f"d{j % 8}" for j in range(200)],  # held-out scores are by drifter
                        "time": pd.to_datetime(tt[4:24][rng.integers(0, 20, 200)], utc=True),
                        "x": grid.x[ix[k]], "y": grid.y[iy[k]]})
    Wm, _ = A.point_weights(grid, water, obs["x"], obs["y"])
    u0, v0 = A.background_at(ub, vb, tt, Wm, obs["time"].dt.tz_localize(None).to_numpy())
    obs = obs.assign(u=u0 * (1 + shift), v=v0 * (1 + shift), u_err=0.02, v_err=0.02)
    # one candidate per hyperparameter: what is tested here is the file and the feedback, not the tuning
    fixed = A.AnalysisSettings(shift_grid_min=(0.0,), length_grid_m=(600.0,), sigma_u_grid_ms=(0.25,), sigma_repr_grid_ms=(0.03,))
    an = A.analyse(ub, vb, tt, grid, obs, settings=fixed)
    path = F.write_analysis(tmp / f"analysis_{date}.nc", an, ub, vb, grid, region_id=region.region_id, date=date)
    return path, an, (grid, water, tt, ub, vb)


def test_analysis_file_is_a_forecast_that_ingest_reads(region, tmp_path):
    path, an, (grid, water, tt, ub, vb) = make_analysis(region, "2026-06-03", tmp_path)
    ds = adapters.open_forecast(path, grid=grid)
    u = ds["u"].transpose("time", "y", "x").values
    ua, va, _ = A.corrected(ub, vb, an.chi, an.ref_u, an.ref_v, grid)
    np.testing.assert_allclose(u[:, water], ua[:, water], atol=1e-5)  # float32 in the file
    corr = F.read_correction(path)
    np.testing.assert_array_equal(corr["chi"], an.chi)
    np.testing.assert_allclose(corr["ref_u"][water], an.ref_u[water])


def test_next_day_uses_the_latest_earlier_analysis_and_says_so(region, tmp_path):
    cat_root = tmp_path / "catalog"
    cat = Catalog(cat_root)
    ids = {}
    for date, shift in (("2026-06-01", 0.3), ("2026-06-02", 0.1), ("2026-06-03", -0.2)):
        p, an, _ = make_analysis(region, date, tmp_path, shift=shift)
        ids[date] = cat.register(p, "analysis", region=region.region_id,
                                 properties={"analysis_date": date, "n_obs": an.info["n_obs_used"]})
    fc = synthetic.write_forecast(region, "2026-06-03", tmp_path / "fc.nc")
    out = F.apply_corrections(fc, region=region, date="2026-06-03", catalog_root=cat_root, out_dir=tmp_path / "c")
    assert [a["analysis_id"] for a in out["applied"]] == [ids["2026-06-02"]]  # not today's, not the older
    assert "corrected by " + ids["2026-06-02"] in out["note"]
    grid, _, u0, v0 = F.read_forecast_arrays(fc, region)
    _, _, u1, v1 = F.read_forecast_arrays(out["path"], region)
    corr = F.read_correction(cat.store.location(cat.get(ids["2026-06-02"])["uri"]))
    want_u, _, _ = A.corrected(u0, v0, corr["chi"], corr["ref_u"], corr["ref_v"], grid)
    m = np.isfinite(u0[0])
    np.testing.assert_allclose(u1[:, m], want_u[:, m], atol=1e-5)
    again = F.apply_corrections(fc, region=region, date="2026-06-03", catalog_root=cat_root, out_dir=tmp_path / "c")
    assert again["path"] == out["path"] and again["sha256"] == out["sha256"]  # same inputs, same file


def test_without_an_analysis_the_forecast_is_used_as_it_is(region, tmp_path):
    fc = synthetic.write_forecast(region, "2026-06-03", tmp_path / "fc.nc")
    out = F.apply_corrections(fc, region=region, date="2026-06-03", catalog_root=tmp_path / "empty", out_dir=tmp_path)
    assert out["applied"] == [] and out["path"] == str(fc) and "no applicable analysis" in out["note"]


def test_a_correction_on_another_grid_is_refused(region, tmp_path):
    path, an, (grid, water, tt, ub, vb) = make_analysis(region, "2026-06-03", tmp_path)
    with pytest.raises(ValueError, match="does not fit the forecast grid"):
        A.corrected(ub[:, :-1], vb[:, :-1], an.chi, an.ref_u, an.ref_v, grid)


def test_cf_trajectory_export_round_trips(tmp_path):
    import xarray as xr

    from tasks.assimilate.trajectory import read_trajectories, write_trajectories

    n = [5, 3]
    f = pd.DataFrame({"drifter": ["a"] * 5 + ["b"] * 3, "boot_id": ["1" * 32] * 5 + ["2" * 32] * 3,
                      "seq": [0, 1, 2, 3, 4, 0, 1, 2],
                      "time": pd.Timestamp("2026-06-03T17:00:00Z") + pd.to_timedelta(np.arange(8) * 2, unit="s"),
                      "x": np.arange(8.0), "y": np.arange(8.0) + 1, "lon": -121.5, "lat": 38.2,
                      "mode": ["drift", "actuate", "drift", "drift", "failsafe", "drift", "drift", "drift"],
                      "qc_flag": np.array([1, 1, 4, 1, 9, 1, 1, 3], dtype=np.uint8)})
    p = write_trajectories(f, tmp_path / "t.nc", crs="EPSG:32610")
    with xr.open_dataset(p) as ds:
        assert ds.attrs["featureType"] == "trajectory"
        assert ds["rowSize"].attrs["sample_dimension"] == "obs" and ds["rowSize"].values.tolist() == n
        assert ds["trajectory"].attrs["cf_role"] == "trajectory_id"
    back = read_trajectories(p)
    pd.testing.assert_frame_equal(back[["drifter", "seq", "time", "x", "mode"]].reset_index(drop=True),
                                  f[["drifter", "seq", "time", "x", "mode"]].reset_index(drop=True), check_dtype=False)


def test_obtain_forecast_with_assimilate_names_the_correction(region, tmp_path):
    """The daily's pull step (tasks.ingest.stage.obtain_forecast) with assimilate=True."""
    from tasks.ingest.stage import obtain_forecast

    cfg = tmp_path / "region.yaml"
    text = stylised_region_path().read_text().replace("model_resolution_m: 10.0", "model_resolution_m: 20.0")
    assert "model_resolution_m: 20.0" in text
    cfg.write_text(text.replace("layers_path: ", f"layers_path: {stylised_region_path().parent}/"))
    reg = RegionConfig.load(cfg)
    cat_root = tmp_path / "ws" / "catalog"
    p, an, _ = make_analysis(reg, "2026-06-02", tmp_path)
    aid = Catalog(cat_root).register(p, "analysis", region=reg.region_id,
                                     properties={"analysis_date": "2026-06-02", "n_obs": an.info["n_obs_used"]})
    plain = obtain_forecast(str(cfg), "2026-06-03", None, str(tmp_path / "ws" / "cache"))
    got = obtain_forecast(str(cfg), "2026-06-03", None, str(tmp_path / "ws" / "cache"), assimilate=True,
                          catalog_root=str(cat_root))
    assert "corrections" not in plain
    assert [c["analysis_id"] for c in got["corrections"]] == [aid] and aid in got["source"]
    assert got["path"] != plain["path"] and got["uncorrected"]["sha256"] == plain["sha256"]
    assert aid in got["assimilation"]


def test_assimilate_without_a_catalog_root_is_refused_not_guessed(region, tmp_path, monkeypatch):
    """The stage reads no environment: no catalog root given is an error, even with
    DRIFTNAV_CATALOG pointing at a catalog that holds an analysis."""
    from tasks.ingest.stage import obtain_forecast

    monkeypatch.setenv("DRIFTNAV_CATALOG", str(tmp_path / "elsewhere"))
    with pytest.raises(ValueError, match="no catalog"):
        obtain_forecast(str(stylised_region_path()), "2026-06-03", None, str(tmp_path / "cache"), assimilate=True)
