"""Water-only tiles (tasks/solve/tiles.py) and tile files cut window by window
(tasks/solve/tiles_files.py), checked against the whole-grid ingest."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import yaml
from dask.base import tokenize

from tasks.grid import Grid
from tasks.ingest.errors import ForecastError
from tasks.ingest.inputs import build_inputs, write_inputs
from tasks.ingest.region import RegionConfig
from tasks.ingest.synthetic import write_forecast
from tasks.solve.tiles import Tile, TileIndex, plan_tiles
from tasks.solve import tiles_files
from tasks.solve.tiles_files import lane_grid, read_tile, tile_path, tiles_from_inputs, tiles_from_region
from tests import rivers

DATA = Path(__file__).resolve().parents[1] / "tasks/ingest/data"


def test_plan_cores_partition_the_kept_tiles():
    grid = Grid("EPSG:32610", 1000.0, 2000.0, 5.0, 5.0, 130, 100)
    # water: a disk around cell (iy 20, ix 20), i.e. metres below
    cx, cy = 1000.0 + 20.5 * 5, 2000.0 + 20.5 * 5

    def holds_water(g):  # any cell centre of block g within 40 m of the disk's centre
        X, Y = np.meshgrid(g.x, g.y)
        return bool((np.hypot(X - cx, Y - cy) <= 40.0).any())

    # the disk spans cells 12..28 in both axes: tile (0, 0) of 32 cells holds it all; with
    # keep = 10 cells the tiles whose core starts at 32 reach it too
    assert set(plan_tiles(grid, holds_water, tile=32, halo=10, keep=0).tiles) == {"t0000_0000"}
    idx = plan_tiles(grid, holds_water, tile=32, halo=10)
    assert set(idx.tiles) == {"t0000_0000", "t0000_0001", "t0001_0000", "t0001_0001"}
    idx = plan_tiles(grid, holds_water, tile=16, halo=10)
    # cores of 16: the disk touches tiles 0 and 1 in each axis; grown by 10 cells, tile 2 too
    assert set(idx.tiles) == {f"t{a:04d}_{b:04d}" for a in range(3) for b in range(3)}
    t = idx.tiles["t0001_0001"]
    assert t.core == (16, 32, 16, 32) and t.window == (6, 42, 6, 42)
    assert set(t.neighbours) == set(idx.tiles) - {t.id}
    assert idx.tiles["t0000_0000"].window == (0, 26, 0, 26)  # clipped at the grid's edge
    # every neighbour relation is mutual here (equal halos), and no two cores overlap
    for a in idx.tiles.values():
        for b in a.neighbours:
            assert a.id in idx.tiles[b].neighbours
    seen = np.zeros(grid.shape, dtype=int)
    for a in idx.tiles.values():
        y0, y1, x0, x1 = a.core
        seen[y0:y1, x0:x1] += 1
    assert seen.max() == 1 and seen.sum() == 48 * 48


def test_index_round_trip_and_affine(tmp_path):
    grid = Grid("EPSG:32610", 1000.0, 2000.0, 5.0, 4.0, 70, 50)
    idx = plan_tiles(grid, lambda g: True, tile=32, halo=8)
    idx.write(tmp_path)
    back = TileIndex.read(tmp_path)
    assert back == idx
    t = back.tiles["t0001_0001"]  # core rows 32..50, cols 32..70; window rows 24..50, cols 24..70
    a = back.transform(t)
    # north-up: (col 0, row 0) is the window's north-west corner
    assert a @ (0, 0) == pytest.approx((1000.0 + 24 * 5.0, 2000.0 + 50 * 4.0))
    assert a @ (t.window_shape[1], t.window_shape[0]) == pytest.approx((1000.0 + 70 * 5.0, 2000.0 + 24 * 4.0))
    stored = json.loads((tmp_path / "tiles.json").read_text())
    assert [r["transform"] for r in stored["tiles"] if r["id"] == t.id][0] == pytest.approx(list(a)[:6])
    with pytest.raises(ValueError, match="no tile index"):
        TileIndex.read(tmp_path / "nothing")


def test_index_dask_token_is_its_content():
    """dask hashes the index by its content (once, not tile by tile): equal indices, equal tokens;
    a tile moved, a different token (a graph must never reuse another index's results)."""
    grid = Grid("EPSG:32610", 1000.0, 2000.0, 5.0, 4.0, 70, 50)
    idx = plan_tiles(grid, lambda g: True, tile=32, halo=8)
    again = TileIndex.from_dict(json.loads(json.dumps(idx.to_dict())))
    assert tokenize(again) == tokenize(idx)
    moved = dict(idx.tiles)
    t = moved["t0001_0001"]
    moved[t.id] = Tile(t.id, t.ty, t.tx, t.core, (t.window[0] + 1,) + t.window[1:], t.neighbours)
    assert tokenize(TileIndex(idx.grid, idx.tile, idx.halo, moved)) != tokenize(idx)
    assert tokenize(plan_tiles(grid, lambda g: True, tile=32, halo=9)) != tokenize(idx)


@pytest.fixture(scope="module")
def fork(tmp_path_factory):
    """The fork test region, its whole-grid inputs (the pipeline's own ingest) and forecast."""
    tmp = tmp_path_factory.mktemp("fork")
    region = RegionConfig.load(rivers.fork(tmp / "region"))
    fc = write_forecast(region, rivers.DATE, tmp / "forecast.nc")
    ds = build_inputs(region, fc, rivers.DATE, n_phases=2)
    return region, fc, write_inputs(ds, tmp / "inputs.nc"), ds


def _check_against_whole(index, folder, ds, flow_rtol):
    names = [n for n in ds.data_vars if n == "water" or n.startswith(("t_shore_", "t_center_", "avoid_"))]
    assert names and len(index.tiles) >= 2
    for t in index.tiles.values():
        wy0, wy1, wx0, wx1 = t.window
        for phase in ds["phase"].values:
            got = read_tile(folder, t.id, names + ["u", "v"], str(phase))
            whole = ds.sel(phase=phase).isel(y=slice(wy0, wy1), x=slice(wx0, wx1))
            for n in names:
                assert np.array_equal(got[n], whole[n].values.astype(bool)), (t.id, n)
            for n in ("u", "v"):
                np.testing.assert_allclose(got[n], whole[n].values, rtol=flow_rtol, atol=1e-9)


def test_tiles_from_inputs_are_windows_of_the_inputs(fork, tmp_path):
    region, fc, inputs, ds = fork
    index = tiles_from_inputs(inputs, tmp_path, tile=40, halo=12)
    assert TileIndex.read(tmp_path) == index
    _check_against_whole(index, tmp_path, ds, 0.0)


def test_tiles_from_region_rasterise_and_regrid_per_window(fork, tmp_path):
    """Straight from the layers and the forecast, one window at a time: the same masks as the
    whole-grid rasterisation, and the same flow (regridded on the window's cell centres)."""
    region, fc, inputs, ds = fork
    times = {str(p): str(t) for p, t in zip(ds["phase"].values, ds["phase_time"].values)}
    index = tiles_from_region(region, fc, tmp_path, times, tile=40, halo=12)
    whole = Grid.from_attrs(ds.attrs)
    assert index.grid == whole
    _check_against_whole(index, tmp_path, ds, 1e-9)


@pytest.mark.parametrize("kind", ["fork", "north40"])
def test_tiles_from_region_derive_lanes_as_the_whole_grid_ingest(kind, tmp_path):
    """A region that derives its lanes from the water (a medial axis and a path along it: not
    local) cut into tiles straight from its layers: the lanes come from one lane grid, so every
    window's masks equal the whole-grid ingest's bit for bit, and the flow to rounding. "north40":
    the Delta's Rio Vista piece (delta_north.yaml) at 40 m; "fork": the derived fork region."""
    if kind == "fork":
        region, res, tile, halo = RegionConfig.load(rivers.derived(tmp_path / "d", "fork")), None, 40, 12
    else:
        region, res, tile, halo = RegionConfig.load(DATA / "delta_north.yaml"), 40.0, 48, 16
    fc = write_forecast(region, rivers.DATE, tmp_path / "forecast.nc")
    ds = build_inputs(region, fc, rivers.DATE, resolution=res, n_phases=1)
    times = {str(p): str(t) for p, t in zip(ds["phase"].values, ds["phase_time"].values)}
    index = tiles_from_region(region, fc, tmp_path / "tiles", times, resolution=res, tile=tile, halo=halo)
    assert index.grid == Grid.from_attrs(ds.attrs)
    _check_against_whole(index, tmp_path / "tiles", ds, 1e-9)
    assert any(ds[f"t_center_{v}"].values.any() for v in region.path_variants)


def test_tiles_from_region_repair_nan_water_as_the_whole_grid_ingest(tmp_path, monkeypatch):
    """A model grid coarser than the cells leaves a few water cells with no wet source point
    (the Delta at 5 m from its 20 m model: 16 cells): with forecast.allow_nan_repair each
    window fills them as the whole-grid ingest does (the nearest finite cell), the same values,
    also when the first repair margin is too small (none: grown until exact); without it
    the tiled ingest refuses, naming the key. The Rio Vista piece at 20 m from a 40 m model."""
    cfg = yaml.safe_load((DATA / "delta_north.yaml").read_text())
    cfg["layers_path"] = str(DATA / "delta.gpkg")
    cfg["synthetic"]["model_resolution_m"] = 40.0
    cfg["forecast"]["allow_nan_repair"] = True
    path = tmp_path / "dn.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    region = RegionConfig.load(path)
    fc = write_forecast(region, rivers.DATE, tmp_path / "forecast.nc")
    ds = build_inputs(region, fc, rivers.DATE, n_phases=1)
    assert json.loads(ds.attrs["forecast_repair"])["nan_water_cells"] > 0
    times = {str(p): str(t) for p, t in zip(ds["phase"].values, ds["phase_time"].values)}
    monkeypatch.setattr(tiles_files, "REPAIR_MARGIN", 0)
    index = tiles_from_region(region, fc, tmp_path / "tiles", times, tile=96, halo=16)
    _check_against_whole(index, tmp_path / "tiles", ds, 1e-9)
    strict = RegionConfig.load(DATA / "delta_north.yaml")
    with pytest.raises(ValueError, match="forecast.allow_nan_repair"):
        tiles_from_region(strict, fc, tmp_path / "strict", times, tile=96, halo=16)


def test_tiles_cut_by_two_processes_are_the_serial_files(fork, tmp_path, monkeypatch):
    """``workers=2``: the windows cut by two spawned processes write the same tile files, byte
    for byte, and the same index as one process; a window's error (here a phase time the
    forecast does not cover, found where each process opens the forecast) comes back as its
    own error, not as a broken pool, and no ``tiles.json`` is written. (The test regions are far
    below the size at which processes pay for their start, CUT_PROCESSES_MIN, so it is lowered
    here.)"""
    monkeypatch.setattr(tiles_files, "CUT_PROCESSES_MIN", 0)
    region, fc, inputs, ds = fork
    times = {str(p): str(t) for p, t in zip(ds["phase"].values, ds["phase_time"].values)}
    one = tiles_from_region(region, fc, tmp_path / "one", times, tile=40, halo=12)
    two = tiles_from_region(region, fc, tmp_path / "two", times, tile=40, halo=12, workers=2)
    assert one == two and len(one.tiles) > 2
    for tid in one.tiles:
        assert tile_path(tmp_path / "one", tid).read_bytes() == tile_path(tmp_path / "two", tid).read_bytes()
    with pytest.raises(ForecastError, match="does not cover 1 needed time"):
        tiles_from_region(region, fc, tmp_path / "late", {"p0": "2030-01-01T00:00:00+00:00"}, tile=40, halo=12,
                          workers=2)
    assert not (tmp_path / "late" / "tiles.json").exists()


def test_lane_grid_is_the_solve_grid_below_the_cap_and_coarsened_above():
    g = Grid("EPSG:32610", 1000.0, 2000.0, 2.0, 2.0, 16000, 16000)   # 256 M cells, the Delta at 2 m
    lg, k = lane_grid(g)
    assert k == 4 and lg.nx * lg.ny <= tiles_files.LANE_GRID_MAX_CELLS and (lg.dx, lg.x0, lg.nx) == (8.0, 1000.0, 4000)
    assert lane_grid(Grid("EPSG:32610", 0.0, 0.0, 20.0, 20.0, 1565, 1605)) == (
        Grid("EPSG:32610", 0.0, 0.0, 20.0, 20.0, 1565, 1605), 1)


def test_tile_file_names_missing_variable(fork, tmp_path):
    region, fc, inputs, ds = fork
    index = tiles_from_inputs(inputs, tmp_path, tile=40, halo=12)
    tid = next(iter(index.tiles))
    with pytest.raises(ValueError, match="no variable 'nope'"):
        read_tile(tmp_path, tid, ["nope"])
    with pytest.raises(ValueError, match="tide phase 'x' is not in tile file"):
        read_tile(tmp_path, tid, ["u"], "x")
    assert xr.open_dataset(tmp_path / f"tile_{tid}.nc").attrs["tile_id"] == tid
