"""CF-gridded netCDF adapter: analytic fields through reprojection, flips and masked bilinear."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from pyproj import CRS, Proj, Transformer

from tasks.grid import Grid
from tasks.ingest import qc
from tasks.ingest.adapters import ForecastError, cf_grid, open_forecast

GRID = Grid("EPSG:32610", x0=628_000.0, y0=4_233_000.0, dx=10.0, dy=10.0, nx=40, ny=30)
TIMES = pd.date_range("2026-06-01T00:00", periods=3, freq="1h")


def write_cf(path: Path, xs, ys, u, v, *, crs: str | None = "EPSG:32610", units="m s-1",
             names=("eastward_sea_water_velocity", "northward_sea_water_velocity"),
             lonlat=False, dtype="f8", var_names=("u", "v")) -> Path:
    """A CF raster as a model would publish it (coordinates as given: y may descend)."""
    xattrs = ({"standard_name": "longitude", "units": "degrees_east"} if lonlat else
              {"standard_name": "projection_x_coordinate", "units": "m"})
    yattrs = ({"standard_name": "latitude", "units": "degrees_north"} if lonlat else
              {"standard_name": "projection_y_coordinate", "units": "m"})
    va = {"units": units}
    ds = xr.Dataset(
        {var_names[0]: (("time", "y", "x"), u.astype(dtype), {**va, "standard_name": names[0]}),
         var_names[1]: (("time", "y", "x"), v.astype(dtype), {**va, "standard_name": names[1]})},
        coords={"time": TIMES[: u.shape[0]], "x": ("x", xs, xattrs), "y": ("y", ys, yattrs)},
    )
    if crs is not None:
        attrs = CRS.from_user_input(crs).to_cf()
        attrs["epsg_code"] = crs
        ds["crs"] = xr.DataArray(np.int32(0), attrs=attrs)
        for n in var_names:
            ds[n].attrs["grid_mapping"] = "crs"
    ds.to_netcdf(path, encoding={"time": {"units": "seconds since 2026-01-01 00:00:00",
                                          "calendar": "standard"}})
    return path


def linear(x, y, k):
    """u = a + b x, v = c - b y (divergence-free), with a, c varying per time step k."""
    a, b, c = 0.3 + 0.1 * k, 2e-4, -0.2 + 0.05 * k
    return a + b * x, c - b * y


def _source_utm(y_descending: bool, spacing=25.0):
    xs = np.arange(627_900.0, 628_600.0, spacing)
    ys = np.arange(4_232_900.0, 4_233_450.0, spacing)
    if y_descending:
        ys = ys[::-1]
    X, Y = np.meshgrid(xs, ys)
    u, v = zip(*(linear(X - 628_000, Y - 4_233_000, k) for k in range(3)))
    return xs, ys, np.stack(u), np.stack(v)


@pytest.mark.parametrize("y_descending", [True, False])
def test_linear_field_reproduced_exactly_y_up_or_down(tmp_path, y_descending):
    xs, ys, u, v = _source_utm(y_descending)
    path = write_cf(tmp_path / "f.nc", xs, ys, u, v)
    out = open_forecast(path, grid=GRID)
    assert out["u"].dims == ("time", "y", "x") and out["u"].dtype == np.float64
    assert out.attrs["source_format"] == "cf_grid" and len(out.attrs["source_sha256"]) == 64
    assert CRS.from_wkt(out.attrs["source_crs"]).to_epsg() == 32610
    assert out["time"].dtype == np.dtype("datetime64[ns]")
    np.testing.assert_array_equal(out["time"].values, TIMES.values)
    X, Y = np.meshgrid(GRID.x, GRID.y)  # [iy, ix], y up
    for k in range(3):
        ue, ve = linear(X - 628_000, Y - 4_233_000, k)
        np.testing.assert_allclose(out["u"].values[k], ue, rtol=0, atol=1e-9)
        np.testing.assert_allclose(out["v"].values[k], ve, rtol=0, atol=1e-9)
    np.testing.assert_allclose(out["y"].values, GRID.y)


def test_file_handle_is_closed_after_open(tmp_path):
    xs, ys, u, v = _source_utm(True)
    path = write_cf(tmp_path / "f.nc", xs, ys, u, v)
    open_forecast(path, grid=GRID)
    fds = [os.readlink(f"/proc/self/fd/{fd}") for fd in os.listdir("/proc/self/fd")
           if os.path.exists(f"/proc/self/fd/{fd}")]
    assert str(path) not in fds


def test_geographic_source_reprojected_and_rotated(tmp_path):
    """EPSG:4326 raster: a field linear in (lon, lat) is reproduced to interpolation error
    (bilinear in the source coordinates is exact for it), and the vector is rotated by the
    meridian convergence: a purely eastward current stays eastward within that angle."""
    to_ll = Transformer.from_crs(GRID.crs, "EPSG:4326", always_xy=True)
    lon0, lat0, lon1, lat1 = GRID.bbox_lonlat()
    lons = np.arange(lon0 - 0.002, lon1 + 0.002, 0.0004)
    lats = np.arange(lat1 + 0.002, lat0 - 0.002, -0.0004)  # north-up
    LON, LAT = np.meshgrid(lons, lats)
    ue = np.stack([0.5 + 40 * (LON - lon0) + 25 * (LAT - lat0)] * 2)
    vn = np.stack([-0.2 + 30 * (LAT - lat0)] * 2)
    path = write_cf(tmp_path / "ll.nc", lons, lats, ue, vn, crs="EPSG:4326", lonlat=True)
    out = open_forecast(path, grid=GRID)
    X, Y = np.meshgrid(GRID.x, GRID.y)
    lon, lat = to_ll.transform(X, Y)
    e_true = 0.5 + 40 * (lon - lon0) + 25 * (lat - lat0)
    n_true = -0.2 + 30 * (lat - lat0)
    # independent rotation: PROJ's meridian convergence gamma (true north lies gamma
    # anticlockwise of grid north, i.e. to the west east of the central meridian), so the
    # east/north unit vectors are grid x/y rotated anticlockwise by gamma
    gamma = np.deg2rad(Proj(GRID.crs).get_factors(lon, lat).meridian_convergence)
    u_true = e_true * np.cos(gamma) - n_true * np.sin(gamma)
    v_true = e_true * np.sin(gamma) + n_true * np.cos(gamma)
    np.testing.assert_allclose(out["u"].values[0], u_true, atol=1e-6)
    np.testing.assert_allclose(out["v"].values[0], v_true, atol=1e-6)

    # purely eastward current: direction stays east within the convergence angle, which at
    # Walnut Grove (1.5 deg east of UTM 10's central meridian) is about 0.9 deg
    ue1, vn0 = np.ones_like(ue), np.zeros_like(vn)
    out = open_forecast(write_cf(tmp_path / "east.nc", lons, lats, ue1, vn0, crs="EPSG:4326",
                                 lonlat=True), grid=GRID)
    ang = np.arctan2(out["v"].values[0], out["u"].values[0])
    np.testing.assert_allclose(np.hypot(out["u"].values[0], out["v"].values[0]), 1.0, atol=1e-12)
    np.testing.assert_allclose(ang, gamma, atol=1e-7)
    approx = np.deg2rad(lon + 123.0) * np.sin(np.deg2rad(lat))  # textbook gamma = dlon sin(lat)
    np.testing.assert_allclose(ang, approx, atol=2e-4)
    assert np.all(np.abs(np.rad2deg(ang)) < 1.0) and np.all(ang > 0)


def test_masked_bilinear_keeps_bank_cells_and_leaves_land_nan(tmp_path):
    """West part of the source is land (NaN). Oracle from the geometry: a target cell is wet
    iff its bilinear stencil has a wet source column with non-zero weight, i.e. iff it lies
    east of the last land column; its value is then the renormalised average of wet values
    (here the constant 0.7 exactly). Bank cells (stencil half land) must be finite -- plain
    bilinear would make them NaN."""
    xs, ys, u, v = _source_utm(False)
    land_x = 628_150.0  # source columns west of this are land
    last_land = xs[xs < land_x][-1]
    land = np.broadcast_to(xs[None, None, :] < land_x, u.shape).copy()
    land[1] = False  # time step 1: all wet (the wet mask may change with time)
    u = np.where(land, np.nan, 0.7)
    v = np.where(land, np.nan, 0.1)
    out = open_forecast(write_cf(tmp_path / "m.nc", xs, ys, u, v), grid=GRID)
    np.testing.assert_allclose(out["u"].values[1], 0.7, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(out["u"].values[2], out["u"].values[0])
    U, V = out["u"].values[0], out["v"].values[0]
    expect_wet = np.broadcast_to((GRID.x > last_land)[None, :], U.shape)
    np.testing.assert_array_equal(np.isfinite(U), expect_wet)
    np.testing.assert_allclose(U[expect_wet], 0.7, rtol=0, atol=1e-12)
    np.testing.assert_allclose(V[expect_wet], 0.1, rtol=0, atol=1e-12)
    bank = (GRID.x > last_land) & (GRID.x < land_x)
    assert bank.sum() == 2 and np.all(np.isfinite(U[:, bank]))
    assert np.isnan(U[:, GRID.x <= last_land]).all()


def test_outside_the_source_raster_is_nan(tmp_path):
    xs = np.arange(628_000.0, 628_200.0, 25.0)  # covers the western half of GRID only
    ys = np.arange(4_232_900.0, 4_233_450.0, 25.0)
    u = np.ones((1, ys.size, xs.size))
    out = open_forecast(write_cf(tmp_path / "p.nc", xs, ys, u, 0 * u), grid=GRID)
    U = out["u"].values[0]
    edge = xs[-1] + 12.5  # the last source cell's east edge
    np.testing.assert_array_equal(np.isnan(U), np.broadcast_to(GRID.x[None, :] > edge, U.shape))


def test_other_projected_crs_and_x_y_components(tmp_path):
    """Source in UTM 11N with grid-relative x/y components: a field uniform in the source
    CRS comes out rotated by the angle between the two UTM zones' axes."""
    to11 = Transformer.from_crs(GRID.crs, "EPSG:32611", always_xy=True)
    X, Y = np.meshgrid(GRID.x, GRID.y)
    qx, qy = to11.transform(X, Y)
    xs = np.arange(qx.min() - 100, qx.max() + 100, 20.0)
    ys = np.arange(qy.min() - 100, qy.max() + 100, 20.0)
    u = np.full((1, ys.size, xs.size), 0.4)
    v = np.full((1, ys.size, xs.size), 0.3)
    path = write_cf(tmp_path / "z11.nc", xs, ys, u, v, crs="EPSG:32611",
                    names=("sea_water_x_velocity", "sea_water_y_velocity"))
    out = open_forecast(path, grid=GRID)
    # independent angle: difference of the two zones' convergences at each point
    lon, lat = Transformer.from_crs(GRID.crs, "EPSG:4326", always_xy=True).transform(X, Y)
    g10 = np.deg2rad(Proj("EPSG:32610").get_factors(lon, lat).meridian_convergence)
    g11 = np.deg2rad(Proj("EPSG:32611").get_factors(lon, lat).meridian_convergence)
    d = g10 - g11  # source axes are rotated by this (ccw) relative to the grid's
    np.testing.assert_allclose(out["u"].values[0], 0.4 * np.cos(d) - 0.3 * np.sin(d), atol=1e-6)
    np.testing.assert_allclose(out["v"].values[0], 0.4 * np.sin(d) + 0.3 * np.cos(d), atol=1e-6)
    assert np.abs(d).min() > np.deg2rad(3)  # the rotation is not negligible here


def test_missing_crs_and_missing_velocity_are_clear_errors(tmp_path):
    xs, ys, u, v = _source_utm(True)
    with pytest.raises(ForecastError, match="has no CRS .* none is configured: set forecast.crs in the region config"):
        open_forecast(write_cf(tmp_path / "nocrs.nc", xs, ys, u, v, crs=None), grid=GRID)
    with pytest.raises(ForecastError, match=r"no u/v velocity.*set forecast.variables: \{u: NAME, v: NAME\}"):
        open_forecast(write_cf(tmp_path / "names.nc", xs, ys, u, v,
                               names=("sea_surface_height", "sea_water_temperature"),
                               var_names=("zeta", "temp")), grid=GRID)


def test_configured_crs_fills_a_missing_one_but_never_overrides(tmp_path):
    xs, ys, u, v = _source_utm(True)
    out = open_forecast(write_cf(tmp_path / "nocrs.nc", xs, ys, u, v, crs=None), grid=GRID,
                        assume_crs="EPSG:32610")
    X, Y = np.meshgrid(GRID.x, GRID.y)
    np.testing.assert_allclose(out["u"].values[1], linear(X - 628_000, Y - 4_233_000, 1)[0],
                               atol=1e-9)
    with pytest.raises(ForecastError, match=r"differs from forecast.crs = 'EPSG:32611' in the region config"):
        open_forecast(write_cf(tmp_path / "crs.nc", xs, ys, u, v), grid=GRID,
                      assume_crs="EPSG:32611")


@pytest.mark.parametrize("repair", [False, True])
def test_screening_and_regridding_in_chunks_of_steps_change_no_value(tmp_path, monkeypatch, repair):
    """The reader screens and regrids a large source a few steps at a time (memory): one step
    per chunk gives the same bits and the same findings as the whole day at once, with land
    NaN, a 50 m/s glitch (gross range) on step 1 and a 3 m/s spike on step 2."""
    xs, ys, u, v = _source_utm(y_descending=True)
    u[:, :3, :] = np.nan
    v[:, :3, :] = np.nan
    u[1, 10, 12], u[2, 14, 9] = 50.0, 3.0
    path = write_cf(tmp_path / "glitch.nc", xs, ys, u, v, dtype="f4")
    screen = qc.Screen(repair=repair)
    whole = open_forecast(path, grid=GRID, screen=screen)
    monkeypatch.setattr(cf_grid, "SOURCE_CHUNK_VALUES", 1)
    chunked = open_forecast(path, grid=GRID, screen=screen)
    for n in ("u", "v"):
        assert np.array_equal(whole[n].values, chunked[n].values, equal_nan=True)
    assert whole.attrs["source_qc"] == chunked.attrs["source_qc"]
    steps = json.loads(chunked.attrs["source_qc"])["steps"]
    assert [(s["gross_range"], s["spike"]) for s in steps.values()] == [(1, 0), (0, 1)]
