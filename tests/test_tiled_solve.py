"""The tiled solve over dask.distributed equals one solve of the same grid (tasks/solve/tiled.py).

A constructed river on a grid small enough to solve whole: a winding channel with a current
along it, land elsewhere, cut into 64-cell tiles from an inputs file (real netCDF tile files),
solved on a LocalCluster of 2 workers (threads of this process, which share the compiled
solver; tests/test_tiles_cli.py solves on the default cluster, worker processes). Truth:
tasks.solve.mttr.mttr on the whole grid with the serial kernel.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from tasks.grid import Grid
from tasks.solve.mttr import mttr
from tasks.solve.tiled import TiledMap, assemble, first_stop, tiled_client, tiled_mttr
from tasks.solve.tiles_files import tiles_from_inputs

NY, NX, H = 200, 160, 4.0


def river():
    """water, target (a patch of channel), avoid (= land), u, v (m/s) ``[iy, ix]``: a channel
    13 cells wide along y = 75 + 40 sin(x / 35 cells), current 0.4 m/s along it; the
    tiles of the northern rows hold no water."""
    iy, ix = np.mgrid[0:NY, 0:NX].astype(float)
    centre = 75 + 40 * np.sin(ix / 35.0)
    water = np.abs(iy - centre) <= 6
    slope = 40 / 35.0 * np.cos(ix / 35.0)
    norm = np.hypot(1.0, slope)
    u = np.where(water, 0.4 / norm, 0.0)
    v = np.where(water, 0.4 * slope / norm, 0.0)
    target = water & (np.abs(ix - 120) <= 3)
    return water, target, ~water, u, v


def write_inputs(path):
    water, target, avoid, u, v = river()
    grid = Grid("EPSG:32610", 600000.0, 4200000.0, H, H, NX, NY)
    m = lambda a: (("y", "x"), a.astype(np.uint8))  # noqa: E731
    ds = xr.Dataset({"water": m(water), "t_shore_x": m(target), "t_center_x": m(target),
                     "avoid_x": m(avoid), "u": (("phase", "y", "x"), u[None]),
                     "v": (("phase", "y", "x"), v[None])},
                    coords={**grid.coords(), "phase": ("phase", np.array(["p0"], dtype=object))},
                    attrs={**grid.to_attrs(), "region_id": "test-river"})
    ds.to_netcdf(path, engine="netcdf4")
    return water, target, avoid, u, v


@pytest.fixture(scope="module")
def client():
    with tiled_client(workers=2, processes=False) as c:
        yield c


@pytest.mark.parametrize("with_avoid", [True, False])
def test_tiled_equals_whole(tmp_path, client, with_avoid):
    water, target, avoid, u, v = write_inputs(tmp_path / "inputs.nc")
    # with the avoid set (land) the empty corners drop out; without, every tile is kept (the
    # front crosses land there, which water-only tiles do not model)
    index = tiles_from_inputs(tmp_path / "inputs.nc", tmp_path / "tiles", tile=64, halo=54,
                              keep=54 if with_avoid else 10_000)
    n_all = 4 * 3
    assert (len(index.tiles) < n_all) if with_avoid else (len(index.tiles) == n_all)
    horizon = 300.0
    whole = mttr(target, (u, v), spacing=H, control=0.6, disturbance=0.1, horizon=horizon,
                 avoid=avoid if with_avoid else None, parallel=False)
    m = TiledMap(str(tmp_path / "tiles"), "t_center_x", "p0", control=0.6, disturbance=0.1,
                 horizon=horizon, avoid="avoid_x" if with_avoid else None)
    out = tiled_mttr(index, m, client)
    tiled = assemble(index, out["V"])
    covered = np.isfinite(assemble(index, {i: np.zeros(1) for i in index.tiles}, fill=np.inf))
    assert out["rounds"] > 3  # halos really were exchanged, many times
    assert np.array_equal(np.isinf(tiled[covered]), np.isinf(whole[covered]))
    fin = covered & np.isfinite(whole)
    assert fin.sum() > 600
    assert np.max(np.abs(tiled[fin] - whole[fin])) <= 1e-6
    # the tiles left out hold nothing the whole solve reached
    assert np.isinf(whole[~covered]).all()


def test_stop_inside_a_round_is_found(tmp_path, client):
    """All water, a current (0.8 m/s, east) that beats the control (0.5 m/s): east of the
    target nothing is reached, the front stalls and the whole solve stops long before the
    horizon (315 of 900 steps). The tiled solve finds that step inside its round and stops
    there too, with the same V (on the module's threads: the stop is found by the driver,
    whatever the workers; worker processes cost 15 CPU-s more here and are test_tiles_cli's)."""
    grid = Grid("EPSG:32610", 600000.0, 4200000.0, H, H, 120, 30)
    iy, ix = np.mgrid[0:30, 0:120]
    water = np.ones((30, 120), dtype=bool)
    target = (ix >= 40) & (ix < 44)
    u = np.full((30, 120), 0.8)
    v = np.zeros_like(u)
    m_ = lambda a: (("y", "x"), a.astype(np.uint8))  # noqa: E731
    xr.Dataset({"water": m_(water), "t_center_x": m_(target),
                "u": (("phase", "y", "x"), u[None]), "v": (("phase", "y", "x"), v[None])},
               coords={**grid.coords(), "phase": ("phase", np.array(["p0"], dtype=object))},
               attrs=grid.to_attrs()).to_netcdf(tmp_path / "inputs.nc", engine="netcdf4")
    index = tiles_from_inputs(tmp_path / "inputs.nc", tmp_path / "tiles", tile=30, halo=90)
    assert len(index.tiles) == 4
    whole = mttr(target, (u, v), spacing=H, control=0.5, horizon=1500.0, parallel=False)
    m = TiledMap(str(tmp_path / "tiles"), "t_center_x", "p0", control=0.5, horizon=1500.0)
    out = tiled_mttr(index, m, client)
    tiled = assemble(index, out["V"])
    assert out["steps"] * out["dt"] < 1500.0 - out["dt"]  # stopped before the horizon
    assert out["steps"] % out["steps_per_round"] != 0 and out["redone"] == 1  # inside a round
    assert np.array_equal(np.isinf(tiled), np.isinf(whole))
    assert np.isinf(whole[ix > 50]).all() and np.isfinite(whole[ix < 40]).all()
    fin = np.isfinite(whole)
    assert np.max(np.abs(tiled[fin] - whole[fin])) <= 1e-6


def test_first_stop():
    assert first_stop(10, [(8, 3), (8, 1), (8, 0), (7, 0)]) == 3
    assert first_stop(10, [(8, 3), (0, 5)]) == 2
    assert first_stop(10, [(9, 0), (8, 0)]) is None


def test_small_halo_is_refused(tmp_path, client):
    write_inputs(tmp_path / "inputs.nc")
    index = tiles_from_inputs(tmp_path / "inputs.nc", tmp_path / "tiles", tile=64, halo=20)
    m = TiledMap(str(tmp_path / "tiles"), "t_center_x", "p0", control=0.6, horizon=400.0, avoid="avoid_x")
    with pytest.raises(ValueError, match="halo of 20 cells is too small"):
        tiled_mttr(index, m, client)


def test_one_tile_over_the_grid_is_one_task(tmp_path, client):
    """A grid one tile covers (a junction-sized region) is solved as one task, equal to the
    whole solve."""
    water, target, avoid, u, v = write_inputs(tmp_path / "inputs.nc")
    index = tiles_from_inputs(tmp_path / "inputs.nc", tmp_path / "tiles", tile=256, halo=54)
    assert len(index.tiles) == 1
    whole = mttr(target, (u, v), spacing=H, control=0.6, disturbance=0.1, horizon=300.0, avoid=avoid,
                 parallel=False)
    m = TiledMap(str(tmp_path / "tiles"), "t_center_x", "p0", control=0.6, disturbance=0.1,
                 horizon=300.0, avoid="avoid_x")
    out = tiled_mttr(index, m, client)
    assert out["tasks"] == 1
    tiled = assemble(index, out["V"])
    assert np.array_equal(np.isinf(tiled), np.isinf(whole))
    fin = np.isfinite(whole)
    assert np.max(np.abs(tiled[fin] - whole[fin])) <= 1e-6
