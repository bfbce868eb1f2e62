"""The run checks on tiled policies (tasks/solve/tiled_checks.py), counted tile by tile: the same
lines as tasks.solve.checks gives a whole run of the same grid.

delta_north at 40 m (150 x 175 cells, 4 tiles of 128), one clock window, path variant
sacramento: one tiled solve on a threaded dask client, and one whole solve of the same inputs
(tasks.solve.jobs.solve_policy_job, the daily flow's job). Truths: tasks.solve.checks on the whole
inputs and the whole policy file (check_run, lane_refusals); for pieces and places across tile
edges, masks edited on the whole grid and cut into 9 tiles (tiles_from_inputs).
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from tasks.ingest.region import RegionConfig, default_region_path
from tasks.ingest.stage import obtain_forecast, prepare_inputs
from tasks.solve.checks import PolicyRefused, check_run, lane_refusals, lane_warnings
from tasks.solve.jobs import solve_policy_job
from tasks.solve.tiled import tiled_client
from tasks.solve.tiled_checks import refuse_tiled_lanes, tiled_lane_warnings, tiled_run_warnings
from tasks.solve.tiled_run import solve_tiled_day
from tasks.solve.tiles import TileIndex
from tasks.solve.tiles_files import tiles_from_inputs

NETWORK = default_region_path().parent / "delta_north.yaml"
DATE = "2026-06-03"
V = "sacramento"


@pytest.fixture(scope="module")
def day(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tiled_checks")
    cfg = RegionConfig.load(NETWORK)
    base = tmp / "tiled"
    fc = obtain_forecast(cfg, DATE, None, str(tmp / "cache"))
    inputs = prepare_inputs(cfg, fc["path"], DATE, 40.0, 1, str(base), forecast_sha256=fc.get("sha256"),
                            forecast_source=fc.get("source"))
    with tiled_client(None, 1, processes=False) as client:
        run = solve_tiled_day(cfg, fc["path"], inputs["inputs_path"], base, variants=[V], params=cfg.policy,
                              client=client, resolution=40.0, tile=128, halo=72)
    (row,) = run["policies"]
    whole = solve_policy_job(inputs["inputs_path"], row["phase"], V, cfg.policy, tmp / "whole")
    with xr.open_dataset(inputs["inputs_path"], engine="netcdf4") as ds:
        ds.load()
    return {"run": run, "whole": whole["path"], "inputs_path": inputs["inputs_path"], "inputs": ds, "tmp": tmp}


@pytest.mark.parametrize("shares", [(0.0, 0.0), (0.3, 0.3), (1.0, 1.0)])
def test_a_tiled_run_warns_as_the_whole_run(day, shares):
    """Shares 0: every policy line shows (both policies' shares are above 0); the defaults of
    the checks; 1: none does."""
    run = day["run"]
    assert run["tiles"] == 4
    kw = {"max_unreachable_share": shares[0], "max_danger_share": shares[1]}
    want = check_run(day["inputs_path"], [day["whole"]], [V], **kw)
    got = tiled_run_warnings(run["tiles_dir"], [r["path"] for r in run["policies"]], [V], **kw)
    assert got == want
    if shares == (0.0, 0.0):
        assert sum(line.startswith(f"policy {V}/") for line in got) == 2


def edited(day, name: str, edit) -> tuple[xr.Dataset, TileIndex, str]:
    """The inputs with ``edit(ds)`` applied on the whole grid, cut into tiles of 64 cells
    (9 tiles: pieces cross their edges)."""
    ds = day["inputs"].copy(deep=True)
    edit(ds)
    path = day["tmp"] / f"{name}.nc"
    ds.to_netcdf(path, engine="netcdf4")
    folder = day["tmp"] / f"{name}_tiles"
    index = tiles_from_inputs(path, folder, tile=64, halo=9)
    assert len(index.tiles) >= 6
    return ds, index, str(folder)


def whole_masks(ds):
    return tuple(ds[f"{k}_{V}"].values.astype(bool) for k in ("t_shore", "t_center", "avoid"))


def test_pieces_cut_off_across_tile_edges_are_counted_as_one_grid(day):
    """A band of T_shore across the river at row 60 and no centre strip north of it: the
    northern piece (crossing the tile edges at rows 64 and 128 and the column edge at 128) is
    cut off."""
    def edit(ds):
        ts = ds[f"t_shore_{V}"].values.astype(bool)
        tc = ds[f"t_center_{V}"].values.astype(bool)
        ts[60, :] = True
        tc[61:, :] = False
        ds[f"t_shore_{V}"].values[:] = ts
        ds[f"t_center_{V}"].values[:] = tc
    ds, index, folder = edited(day, "cut", edit)
    t_shore, t_center, avoid = whole_masks(ds)
    want = lane_warnings(t_shore, t_center, avoid, ds["water"].values.astype(bool), variant=V,
                         x=ds["x"].values, y=ds["y"].values)
    assert len(want) == 1 and "pieces that hold no centre strip" in want[0]
    assert tiled_lane_warnings(index, folder, V) == want


@pytest.mark.parametrize("what", ["centre_on_land", "land_not_in_t_shore"])
def test_lane_refusals_name_the_same_cells_and_place(day, what):
    def edit(ds):
        tc = ds[f"t_center_{V}"].values.astype(bool)
        ts = ds[f"t_shore_{V}"].values.astype(bool)
        av = ds[f"avoid_{V}"].values.astype(bool)
        land = np.argwhere(av & ts)
        if what == "centre_on_land":       # two land cells far apart, in different tiles
            for iy, ix in (land[0], land[-1]):
                tc[iy, ix] = True
        else:                              # islands of one cell drawn into the avoid set only
            c = np.argwhere(~av & ~ts)
            for iy, ix in (c[0], c[len(c) // 2], c[-1]):
                av[iy, ix] = True
        ds[f"avoid_{V}"].values[:] = av
        ds[f"t_center_{V}"].values[:] = tc
        ds[f"t_shore_{V}"].values[:] = ts
    ds, index, folder = edited(day, what, edit)
    t_shore, t_center, avoid = whole_masks(ds)
    want = lane_refusals(t_shore, t_center, avoid, ~avoid, variant=V, x=ds["x"].values, y=ds["y"].values)
    assert want
    with pytest.raises(PolicyRefused) as exc:
        refuse_tiled_lanes(index, folder, [V])
    assert str(exc.value) == want[0]
