"""validate_forecast and open_forecast's error paths: every problem is a ForecastError that
names it; the NaN repair is bounded and recorded."""

from __future__ import annotations

from datetime import datetime, timezone

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from pyproj import CRS

from tasks.grid import Grid
from tasks.ingest.adapters import ForecastError, open_forecast, validate_forecast

GRID = Grid("EPSG:32610", x0=628_000.0, y0=4_233_000.0, dx=10.0, dy=10.0, nx=40, ny=30)
TIMES = pd.date_range("2026-06-01T00:00", periods=25, freq="1h")
START = datetime(2026, 6, 1, 0, tzinfo=timezone.utc)
END = datetime(2026, 6, 2, 0, tzinfo=timezone.utc)
WATER = np.zeros(GRID.shape, bool)
WATER[8:22, :] = True  # a river band, 14 rows x 40 columns = 560 cells


def _source(tmp_path, units="m s-1", fmt="NETCDF4"):
    xs = np.arange(627_950.0, 628_450.0, 20.0)
    ys = np.arange(4_233_350.0, 4_232_950.0, -20.0)
    X, Y = np.meshgrid(xs, ys)
    u = np.stack([0.5 + 1e-3 * (X - 628_000) + 0.01 * k for k in range(TIMES.size)])
    v = np.stack([0.1 - 1e-3 * (Y - 4_233_000) + 0 * X for k in range(TIMES.size)])
    crs = CRS.from_epsg(32610).to_cf()
    crs["epsg_code"] = "EPSG:32610"
    ds = xr.Dataset(
        {"u": (("time", "y", "x"), u, {"units": units, "grid_mapping": "crs",
                                       "standard_name": "eastward_sea_water_velocity"}),
         "v": (("time", "y", "x"), v, {"units": units, "grid_mapping": "crs",
                                       "standard_name": "northward_sea_water_velocity"}),
         "crs": ((), np.int32(0), crs)},
        coords={"time": TIMES, "x": ("x", xs, {"units": "m"}), "y": ("y", ys, {"units": "m"})},
    )
    path = tmp_path / "fc.nc"
    ds.to_netcdf(path, format=fmt)
    return path


@pytest.fixture
def forecast(tmp_path):
    return open_forecast(_source(tmp_path), grid=GRID)


def test_valid_forecast_passes_with_report(forecast):
    out, report = validate_forecast(forecast, water=WATER, start=START, end=END)
    assert report["nan_water_cells"] == 0 and report["repair"] is None
    assert report["n_water_cells"] == 560 and report["n_time"] == 25
    np.testing.assert_array_equal(out["u"].values, forecast["u"].values)
    assert out["u"].attrs["units"] == "m s-1"
    assert report["max_speed_m_s"] == pytest.approx(
        float(np.hypot(forecast["u"].values, forecast["v"].values)[:, WATER].max()))


def test_missing_velocity(forecast):
    with pytest.raises(ForecastError, match=r"no velocity variable\(s\) \['v'\]"):
        validate_forecast(forecast.drop_vars("v"), water=WATER, start=START, end=END)


def test_units_cm_per_s_converted_and_bad_units_rejected(tmp_path):
    fc = open_forecast(_source(tmp_path, units="cm/s"), grid=GRID)
    out, report = validate_forecast(fc, water=WATER, start=START, end=END)
    np.testing.assert_allclose(out["u"].values, fc["u"].values * 0.01, rtol=1e-15)
    assert report["units_from"]["u"] == "cm/s" and out["u"].attrs["units"] == "m s-1"
    bad = fc.copy()
    bad["u"].attrs["units"] = "degC"
    with pytest.raises(ForecastError, match="units 'degC' are not a speed"):
        validate_forecast(bad, water=WATER, start=START, end=END)
    bad["u"].attrs.pop("units")
    with pytest.raises(ForecastError, match="no 'units' attribute"):
        validate_forecast(bad, water=WATER, start=START, end=END)


def test_missing_or_unknown_crs(forecast):
    ds = forecast.copy()
    ds.attrs.pop("source_crs")
    with pytest.raises(ForecastError, match="has no CRS"):
        validate_forecast(ds, water=WATER, start=START, end=END)
    ds.attrs["source_crs"] = "EPSG:999999"
    with pytest.raises(ForecastError, match="CRS is unknown"):
        validate_forecast(ds, water=WATER, start=START, end=END)


def test_time_range_must_cover_the_day(forecast):
    with pytest.raises(ForecastError, match="does not cover the requested"):
        validate_forecast(forecast, water=WATER, start=START,
                          end=datetime(2026, 6, 2, 1, tzinfo=timezone.utc))
    with pytest.raises(ValueError, match="no timezone"):
        validate_forecast(forecast, water=WATER, start=datetime(2026, 6, 1), end=END)


def test_grid_not_overlapping_region_and_non_finite(forecast):
    ds = forecast.copy(deep=True)
    ds["u"].values[:, WATER] = np.nan
    with pytest.raises(ForecastError, match="does not overlap the region"):
        validate_forecast(ds, water=WATER, start=START, end=END)
    ds = forecast.copy(deep=True)
    ds["v"].values[3, 10, 10] = np.inf
    with pytest.raises(ForecastError, match=r"non-finite \(inf\) velocities in 1 cells"):
        validate_forecast(ds, water=WATER, start=START, end=END)


def test_nan_inside_water_error_names_count_and_bbox(forecast):
    ds = forecast.copy(deep=True)
    ds["u"].values[2, 10, 5] = np.nan
    ds["v"].values[7, 12, 30] = np.nan
    ds["u"].values[:, 2, 2] = np.nan  # on land: allowed
    with pytest.raises(ForecastError, match=r"NaN inside water in 2 cells .*bbox iy \[10, 12\], "
                                            r"ix \[5, 30\], x \[628055.0, 628305.0\] m"):
        validate_forecast(ds, water=WATER, start=START, end=END)


def test_nan_repair_fills_from_nearest_wet_cell_and_is_recorded(forecast):
    ds = forecast.copy(deep=True)
    holes = [(4, 10, 5), (4, 15, 20), (9, 21, 39)]  # (time, iy, ix), 3 of 560 cells < 1 %
    for k, iy, ix in holes:
        ds["u"].values[k, iy, ix] = np.nan
    ds["u"].values[:, 0:3, :] = np.nan  # land rows stay NaN, untouched
    out, report = validate_forecast(ds, water=WATER, start=START, end=END, allow_nan_repair=True)
    rep = report["repair"]
    assert rep["cells"] == 3 and sorted(rep["locations_iy_ix"]) == [[10, 5], [15, 20], [21, 39]]
    assert rep["bbox"]["iy"] == [10, 21] and rep["bbox"]["ix"] == [5, 39]
    U0 = forecast["u"].values
    for k, iy, ix in holes:
        # oracle: values of the finite cells at minimal distance (ties allowed)
        finite = np.isfinite(ds["u"].values[k])
        jy, jx = np.nonzero(finite)
        d2 = (jy - iy) ** 2 + (jx - ix) ** 2
        candidates = U0[k, jy[d2 == d2.min()], jx[d2 == d2.min()]]
        assert np.any(np.isclose(out["u"].values[k, iy, ix], candidates, rtol=0, atol=1e-15))
    assert np.isnan(out["u"].values[:, 0:3, :]).all()


def test_nan_repair_refused_above_one_percent(forecast):
    ds = forecast.copy(deep=True)
    ds["u"].values[0, 10, 0:6] = np.nan  # 6 of 560 cells > 1 %
    with pytest.raises(ForecastError, match=r"6 cells \(more than 1% of the 560 water cells: "
                                            r"forecast.max_repair_fraction\)"):
        validate_forecast(ds, water=WATER, start=START, end=END, allow_nan_repair=True)
    out, report = validate_forecast(ds, water=WATER, start=START, end=END, allow_nan_repair=True,
                                    max_repair_fraction=0.02)  # the operator's larger share
    assert report["repair"]["cells"] == 6 and np.isfinite(out["u"].values[0][WATER]).all()


@pytest.mark.parametrize("fmt", ["NETCDF4", "NETCDF3_CLASSIC"])
def test_truncated_or_corrupt_netcdf_names_the_file(tmp_path, fmt):
    path = _source(tmp_path, fmt=fmt)
    data = path.read_bytes()
    cut = tmp_path / "cut.nc"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    with pytest.raises(ForecastError, match=rf"{cut}.*(corrupt|truncated)"):
        open_forecast(cut, grid=GRID)
    junk = tmp_path / "junk.nc"
    junk.write_bytes(b"<html>404 Not Found</html>" * 10)
    with pytest.raises(ForecastError, match=rf"forecast {junk}: unsupported format \(not netCDF"):
        open_forecast(junk, grid=GRID)
    # a file of another model format fetched from a URL (a DFS0-like binary): "unsupported", the
    # formats that are, and the URL — not "corrupt", not the cache path
    other = tmp_path / "cache" / "0a1b2c.bin"
    other.parent.mkdir()
    other.write_bytes(b"DHI_DFS_ MIKE Zero" + bytes(300))
    with pytest.raises(ForecastError) as err:
        open_forecast(other, grid=GRID, source="https://models.example/mike/flood.dfs0")
    msg = str(err.value)
    assert msg.startswith("forecast https://models.example/mike/flood.dfs0: unsupported format (not netCDF")
    assert "supported: netCDF" in msg and "ugrid" in msg and "Selafin" in msg and str(other) not in msg
    # a Selafin title record followed by garbage: read as Selafin, and its failure names the URL
    slf = tmp_path / "cache" / "3d4e5f.bin"
    slf.write_bytes(b"\x00\x00\x00\x50" + b"TELEMAC 2D RESULTS".ljust(80) + b"\x00\x00\x00\x50" + bytes(40))
    with pytest.raises(ForecastError, match=r"^forecast https://models.example/r2d.slf: a Selafin file that "
                                            r"cannot be read"):
        open_forecast(slf, grid=GRID, source="https://models.example/r2d.slf")
    with pytest.raises(ForecastError, match="not found"):
        open_forecast(tmp_path / "nope.nc", grid=GRID)
