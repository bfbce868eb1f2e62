"""``driftnav tiles solve``: a region's policies in water-only tiles on a LocalCluster of worker
processes, stored per tile × map under a parent per policy (tasks/solve/tiled_policy.py).

Truth: the whole-grid policy the daily flow solves (tasks.solve.policy.build_policy, serial
kernel) on the inputs file the command wrote, with the same window bounds.
"""

from __future__ import annotations

import json

import numpy as np
import xarray as xr

from tasks.grid import Grid
from tasks.ingest.region import RegionConfig
from tasks.solve.jobs import _phase_of, phase_bounds
from tasks.solve.policy import build_policy
from tasks.solve.tiled import assemble
from tasks.solve.tiled_policy import read_tiled_map
from tasks.solve.tiles import TileIndex
from tests import rivers
from tests.test_cli import cli


def test_tiles_solve_equals_the_whole_policy(tmp_path, capfd):
    region_path = rivers.fork(tmp_path / "region")
    ws = tmp_path / "ws"
    code, out, err = cli(capfd, "tiles", "solve", "--region", str(region_path), "--date", rivers.DATE,
                         "--phases", "1", "--variant", "west", "--tile", "24", "--halo", "45",
                         "--workers", "1", "--workspace", str(ws))
    assert code == 0, err
    last = out.strip().splitlines()[-1]
    assert last.startswith("tiled policies=1 tiles=") and " wall_s=" in last
    base = ws / "work" / "fork" / rivers.DATE / "tiled"
    index = TileIndex.read(base / "tiles")
    assert len(index.tiles) > 4  # really tiled: windows smaller than the grid, halos exchanged
    region = RegionConfig.load(region_path)
    with xr.open_dataset(base / "inputs.nc", engine="netcdf4") as ds:
        ds.load()
    phase = str(ds["phase"].values[0])
    sel = ds.sel(phase=phase)
    whole = build_policy(grid=Grid.from_attrs(ds.attrs), u=sel["u"].values, v=sel["v"].values,
                         t_shore=sel["t_shore_west"].values, t_center=sel["t_center_west"].values,
                         avoid=sel["avoid_west"].values, params=region.policy, tide_phase=_phase_of(ds, phase),
                         path_variant="west", region_id="fork", parallel=False,
                         bounds=phase_bounds(ds, phase, region.policy))
    covered = np.isfinite(assemble(index, {i: np.zeros(1) for i in index.tiles}))
    assert covered.all()  # a small region: every tile is near water, the whole grid is covered
    for name in ("v_shore", "v_center"):
        tiled = assemble(index, read_tiled_map(base / "policies", "west", phase, name))
        ref = whole[name].values
        assert np.array_equal(np.isinf(tiled), np.isinf(ref)), name
        fin = np.isfinite(ref)
        assert fin.sum() > 300, name
        assert np.max(np.abs(tiled[fin] - ref[fin])) <= 1e-6, name
    parent = json.loads((base / "policies" / "west" / phase / "policy.json").read_text())
    assert parent["tiles"] == sorted(index.tiles) and parent["maps"] == ["v_shore", "v_center"]


def test_tiles_solve_bad_flags_exit_2(tmp_path, capfd):
    code, out, err = cli(capfd, "tiles", "solve", "--halo", "4", "--workspace", str(tmp_path))
    assert code == 2 and "--halo" in err
    code, out, err = cli(capfd, "tiles", "solve", "--dask-address", "nowhere", "--workspace", str(tmp_path))
    assert code == 2 and "--dask-address" in err
