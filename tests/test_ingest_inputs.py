"""build_inputs end to end: masks, flow per tide phase against the generator's analytic field,
deterministic files, validation errors, and a second region."""

import hashlib
import json
from dataclasses import replace

import geopandas as gpd
import numpy as np
import pytest
import xarray as xr
import yaml
from shapely.geometry import box

from tasks.grid import Grid
from tasks.ingest import build_inputs, read_inputs, write_inputs
from tasks.ingest.adapters import ForecastError
from tasks.ingest.rasterize import rasterize_layers
from tasks.ingest.region import RegionConfig, default_region_path, region_grid
from tasks.ingest.synthetic import discharge, model_grid, model_water, streamfunction, unit_velocity, write_forecast
from tasks.ingest.tides import day_window, select_phases

DATE = "2026-06-15"
RES = 20.0


@pytest.fixture(scope="module")
def region():
    r = RegionConfig.load(default_region_path())
    # window_bounds off: the clock phases exactly as configured (with δ in the bounds, windows
    # without headway are cut into pieces: tests/test_tide_phases.py)
    return replace(r, synthetic=replace(r.synthetic, model_resolution_m=RES),
                   policy=replace(r.policy, window_bounds="off"))


@pytest.fixture(scope="module")
def forecast(region, tmp_path_factory):
    return write_forecast(region, DATE, tmp_path_factory.mktemp("fc") / "fc.nc")


@pytest.fixture(scope="module")
def inputs(region, forecast):
    return build_inputs(region, forecast, DATE, resolution=RES, n_phases=4)


def unit_field(region, grid):
    """The generator's unit-discharge field on its own (larger) model grid, cut to ``grid``
    (same cell size: the model domain is the region plus one cell on every side)."""
    mg = model_grid(region)
    assert (mg.dx, mg.dy) == (grid.dx, grid.dy)
    water = model_water(region, mg)
    psi = streamfunction(water, mg, region.synthetic.sections)
    u1, v1 = unit_velocity(psi, mg, region.synthetic.depth_m, water)
    ix0, iy0 = round((grid.x0 - mg.x0) / grid.dx), round((grid.y0 - mg.y0) / grid.dy)
    cut = (slice(iy0, iy0 + grid.ny), slice(ix0, ix0 + grid.nx))
    return (u1[cut], v1[cut]), water[cut]


def test_masks(region, inputs):
    grid = region_grid(region, RES)
    assert Grid.from_attrs(inputs.attrs) == grid
    layers = rasterize_layers(region, grid)
    for name, m in layers.items():
        assert inputs[f"mask_{name}"].dims == ("y", "x") and inputs[f"mask_{name}"].dtype == np.uint8
        np.testing.assert_array_equal(inputs[f"mask_{name}"].values.astype(bool), m)
    np.testing.assert_array_equal(inputs["water"].values.astype(bool), layers["water"])
    L = layers
    expect = {"t_shore_west": L["R1"] | L["R4"] | L["R5"], "t_center_west": L["R6"] | L["R3"],
              "t_shore_east": L["R1"] | L["R2"] | L["R3"], "t_center_east": L["R6"] | L["R5"],
              "avoid_west": L["R1"], "avoid_east": L["R1"]}
    for name, m in expect.items():
        np.testing.assert_array_equal(inputs[name].values.astype(bool), m, err_msg=name)
    # west: the whole slough is shore; the centre targets lie in water and avoid the shore set
    assert not np.any(expect["t_center_west"] & expect["t_shore_west"] & ~L["R1"])


def test_flow_equals_generator_at_phase_times(region, inputs):
    grid = region_grid(region, RES)
    (u1, v1), water = unit_field(region, grid)
    phases = select_phases(DATE, tz=region.timezone, count=4)
    assert list(inputs["phase"].values) == [p.name for p in phases]
    t = np.array([p.time.timestamp() for p in phases])
    q = discharge(region.synthetic, t)                        # phase centres fall on whole hours
    assert inputs["u"].dims == ("phase", "y", "x") and inputs["u"].dtype == np.float64
    for k in range(4):
        np.testing.assert_allclose(inputs["u"].values[k][water], q[k] * u1[water], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(inputs["v"].values[k][water], q[k] * v1[water], rtol=1e-6, atol=1e-6)
    assert np.all(inputs["u"].values[:, ~water] == 0.0) and np.all(inputs["v"].values[:, ~water] == 0.0)
    start, end = day_window(DATE, region.timezone)
    vf = inputs["valid_from"].values
    vt = inputs["valid_to"].values
    assert vf[0] == np.datetime64(start.replace(tzinfo=None)) and vt[-1] == np.datetime64(end.replace(tzinfo=None))
    np.testing.assert_array_equal(vf[1:], vt[:-1])


def test_linear_time_interpolation_between_steps(region, forecast):
    r = replace(region, tide_phases=replace(region.tide_phases, count=None, times=("06:30",), names=("mid",)))
    ds = build_inputs(r, forecast, DATE, resolution=RES)
    grid = region_grid(region, RES)
    (u1, _), water = unit_field(region, grid)
    (p,) = select_phases(DATE, tz=region.timezone, times=["06:30"])
    t = p.time.timestamp()
    qa, qb = discharge(region.synthetic, [t - 1800, t + 1800])
    np.testing.assert_allclose(ds["u"].values[0][water], 0.5 * (qa + qb) * u1[water], rtol=1e-6, atol=1e-6)
    assert ds["phase"].values.tolist() == ["mid"]


def test_attrs_and_crs(region, inputs, forecast):
    assert inputs.attrs["region_id"] == "walnut_grove"
    assert inputs.attrs["forecast_sha256"] == hashlib.sha256(forecast.read_bytes()).hexdigest()
    rep = json.loads(inputs.attrs["forecast_repair"])
    assert rep["nan_water_cells"] == 0 and rep["repair"] is None
    assert inputs["crs"].attrs["epsg_code"] == "EPSG:32610"
    assert json.loads(inputs.attrs["path_variants"])["west"]["t_shore"] == "R1 | R4 | R5"


def test_write_read_round_trip_and_deterministic_bytes(region, forecast, inputs, tmp_path):
    a = write_inputs(inputs, tmp_path / "a.nc")
    again = build_inputs(region, forecast, DATE, resolution=RES, n_phases=4)
    b = write_inputs(again, tmp_path / "b.nc")
    assert a.read_bytes() == b.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.nc", "b.nc"]
    back = read_inputs(a)
    xr.testing.assert_identical(back.drop_vars("crs"), inputs.drop_vars("crs"))
    assert back["phase_time"].dtype == np.dtype("datetime64[ns]")
    with xr.open_dataset(a, decode_times=False) as raw:
        assert raw["phase_time"].attrs["units"] == "seconds since 1970-01-01" and raw["phase_time"].dtype == np.int64


def test_forecast_not_covering_the_day(region, tmp_path):
    short = write_forecast(region, DATE, tmp_path / "short.nc", hours=(0, 12))
    with pytest.raises(ForecastError, match=r"1 of 2 tide phases lie outside it .*--allow-partial"):
        build_inputs(region, short, DATE, resolution=RES, n_phases=2)
    assert issubclass(ForecastError, ValueError)


def test_nan_inside_water_rejected_or_repaired(region, forecast, tmp_path):
    with xr.open_dataset(forecast) as ds:
        ds = ds.load()
    iy = int(np.nonzero(np.isfinite(ds["u"].values[0]).any(axis=1))[0][100])
    ix = int(np.nonzero(np.isfinite(ds["u"].values[0, iy]))[0][3])
    ds["u"].values[:, iy, ix] = np.nan
    holed = tmp_path / "holed.nc"
    ds.to_netcdf(holed)
    with pytest.raises(ForecastError, match="NaN inside water"):
        build_inputs(region, holed, DATE, resolution=RES, n_phases=2)
    lenient = replace(region, forecast=replace(region.forecast, allow_nan_repair=True))
    out = build_inputs(lenient, holed, DATE, resolution=RES, n_phases=2)
    rep = json.loads(out.attrs["forecast_repair"])
    assert rep["repair"]["cells"] >= 1
    assert np.all(np.isfinite(out["u"].values))


def test_read_inputs_rejects_other_files(tmp_path, forecast):
    with pytest.raises(ValueError, match="no grid description"):
        read_inputs(forecast)
    with pytest.raises(ValueError, match="does not exist"):
        read_inputs(tmp_path / "none.nc")


def test_second_region_end_to_end(tmp_path):
    """A straight channel in UTM 33N / Europe/Vienna: uniform eastward flow Q / (W h)."""
    crs, x0, y0 = "EPSG:32633", 500000.0, 5000010.0   # banks on cell edges: exactly 3 rows of 20 m
    river = box(x0 - 100, y0 - 30, x0 + 700, y0 + 30)
    gpd.GeoDataFrame({"name": ["river"]}, geometry=[river], crs=crs).to_file(tmp_path / "tiny.gpkg", layer="river")
    gpd.GeoDataFrame({"name": ["banks"]}, geometry=[box(x0 - 300, y0 - 300, x0 + 900, y0 + 300).difference(river)],
                     crs=crs).to_file(tmp_path / "tiny.gpkg", layer="banks")
    gpd.GeoDataFrame({"name": ["middle"]}, geometry=[box(x0 - 100, y0 - 10, x0 + 700, y0 + 10)],
                     crs=crs).to_file(tmp_path / "tiny.gpkg", layer="middle")
    cfg = {"region_id": "tiny", "crs": crs, "layers_path": "tiny.gpkg", "water_layer": "river",
           "obstacle_layers": ["banks"], "resolution_m": 20.0, "bounds": [x0, y0 - 200, x0 + 600, y0 + 200],
           "timezone": "Europe/Vienna", "tide_phases": {"times": {"morning": "06:00", "evening": "18:00"}},
           "path_variants": {"stay": {"t_shore": "banks", "t_center": "middle"}},
           "synthetic": {"river_discharge_m3s": 60.0, "m2": {"amplitude_m3s": 30.0, "phase_deg": 0.0},
                         "s2": {"amplitude_m3s": 0.0, "phase_deg": 0.0}, "depth_m": 2.0, "model_resolution_m": 20.0,
                         "sections": {"west": {"at": [x0, y0], "outflow_share": -1.0},
                                      "east": {"at": [x0 + 600, y0], "outflow_share": 1.0}}}}
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    r = RegionConfig.load(tmp_path / "tiny.yaml")
    fc = write_forecast(r, "2026-07-01", tmp_path / "fc.nc")
    ds = build_inputs(r, fc, "2026-07-01")
    assert ds["phase"].values.tolist() == ["morning", "evening"]
    assert set(v for v in ds.data_vars if v.startswith(("t_", "avoid_"))) == {"t_shore_stay", "t_center_stay", "avoid_stay"}
    water = ds["water"].values.astype(bool)
    assert water.sum() == 30 * 3                      # 60 m = 3 rows of 20 m cells, full length
    phases = select_phases("2026-07-01", tz="Europe/Vienna", times=["06:00", "18:00"])
    q = discharge(r.synthetic, [p.time.timestamp() for p in phases])
    for k in range(2):
        np.testing.assert_allclose(ds["u"].values[k][water], q[k] / (60.0 * 2.0), rtol=1e-5)
        np.testing.assert_allclose(ds["v"].values[k][water], 0.0, atol=1e-6)
    assert ds.attrs["region_id"] == "tiny" and ds["crs"].attrs["epsg_code"] == "EPSG:32633"


def test_ugrid_forecast_gives_the_same_inputs(region, forecast, inputs, tmp_path):
    """The same synthetic field published as a UGRID quad mesh reads back to the same flow."""
    mesh = write_forecast(region, DATE, tmp_path / "mesh.nc", format="ugrid")
    ds = build_inputs(region, mesh, DATE, resolution=RES, n_phases=4)
    water = inputs["water"].values.astype(bool)
    np.testing.assert_allclose(ds["u"].values[:, water], inputs["u"].values[:, water], atol=1e-6)
    np.testing.assert_allclose(ds["v"].values[:, water], inputs["v"].values[:, water], atol=1e-6)


def test_sub_second_phase_windows_survive_the_file(region, forecast, tmp_path):
    """24 h / 7 windows are not whole seconds: the file keeps them exactly (microseconds)."""
    ds = build_inputs(region, forecast, DATE, resolution=RES, n_phases=7)
    back = read_inputs(write_inputs(ds, tmp_path / "seven.nc"))
    for c in ("phase_time", "valid_from", "valid_to"):
        np.testing.assert_array_equal(back[c].values, ds[c].values)
    np.testing.assert_array_equal(back["valid_from"].values[1:], back["valid_to"].values[:-1])
