"""The daily flow on the tiled path (flows.policies.build_tiled): a region's policies in water-only
tiles over dask.distributed, in the catalog as tiled policies; the embedded junction keeps its
whole path.

One flow run for the module, on the fork test region (60 x 50 cells of 10 m) with ``policy.tiles``
24/45 (9 tiles), one clock window, one path variant, on two worker processes. Truths: the
whole-grid policy the daily flow solves on the same inputs (tasks.solve.policy.build_policy,
serial kernel, the same window bounds), the catalog's own records, the tiles assembled whole
(tasks.solve.tiled.assemble) for the row's shares. (``tiles solve`` runs the same sequence,
tasks/solve/tiled_run.py; tests/test_tiles_cli.py checks it against the whole policy the same way.)
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr
import yaml

from catalog import Catalog
from flows.daily import TILED_DEPLOY_NOTE, run_daily
from flows.policies import tile_settings
from hardware.regions import controller_masks, path_water
from tasks.grid import Grid
from tasks.ingest.region import RegionConfig, TileSettings, default_region_path
from tasks.solve.jobs import phase_bounds, tide_phase_of
from tasks.solve.policy import build_policy
from tasks.solve.tiled import assemble
from tasks.solve.tiled_policy import read_tiled_map
from tasks.solve.tiles import TileIndex
from tasks.solve.tiles_files import read_tile
from tests import rivers

NETWORK = str(default_region_path().parent / "delta_north.yaml")
VARIANT = "west"
MAPS = ("v_shore", "v_center")


@pytest.fixture(scope="module")
def runs(tmp_path_factory, prefect_harness):
    """(the flow's result, its tiled folder, the region)."""
    tmp = tmp_path_factory.mktemp("tiledflow")
    region_path = rivers.fork(tmp / "region")
    data = yaml.safe_load(region_path.read_text())
    data["policy"]["tiles"] = {"tile": 24, "halo": 45}
    region_path.write_text(yaml.safe_dump(data))
    result = run_daily(region=str(region_path), date=rivers.DATE, clock_windows=1, variants=[VARIANT],
                       workspace=str(tmp / "flow"), workers=2, progress=False)
    return result, tmp / "flow" / "work" / "fork" / rivers.DATE / "tiled", RegionConfig.load(region_path)


def test_the_flow_solves_what_one_whole_solve_gives(runs):
    result, flow, region = runs
    index = TileIndex.read(flow / "tiles")
    assert result["tiled"] and len(index.tiles) > 4   # really tiled: halos exchanged between rounds
    (row,) = result["rows"]
    phase = row["phase"]
    (inputs,) = flow.glob("inputs_*.nc")
    with xr.open_dataset(inputs, engine="netcdf4") as ds:
        ds.load()
    sel = ds.sel(phase=phase)
    whole = build_policy(grid=Grid.from_attrs(ds.attrs), u=sel["u"].values, v=sel["v"].values,
                         t_shore=sel[f"t_shore_{VARIANT}"].values, t_center=sel[f"t_center_{VARIANT}"].values,
                         avoid=sel[f"avoid_{VARIANT}"].values, params=region.policy,
                         tide_phase=tide_phase_of(ds, phase), path_variant=VARIANT, region_id="fork",
                         parallel=False, bounds=phase_bounds(ds, phase, region.policy))
    for name in MAPS:
        tiled = assemble(index, read_tiled_map(flow / "policies", VARIANT, phase, name))
        ref = whole[name].values
        assert np.array_equal(np.isinf(tiled), np.isinf(ref)), name
        fin = np.isfinite(ref)
        assert fin.sum() > 300, name
        assert np.max(np.abs(tiled[fin] - ref[fin])) <= 1e-6, name
    # the policy list carries each policy's parent folder (what a mission's reach files are cut from)
    assert row["path"] == str(flow / "policies" / VARIANT / phase)
    assert (flow / "policies" / VARIANT / phase / "policy.json").is_file()


def test_the_flow_registers_its_tiled_policies(runs):
    result, flow, _ = runs
    cat = Catalog(result["catalog"])
    (pid,) = cat.search(kind="tiled_policy")["id"]
    assert [p["policy"] for p in result["ids"]["policies"]] == [pid]
    (row,) = result["rows"]
    parent = json.loads((flow / "policies" / VARIANT / row["phase"] / "policy.json").read_text())
    tiles = cat.search(kind="policy_tile")
    assert sorted(tiles["sha256"]) == sorted(h for m in parent["sha256"].values() for h in m.values())
    kinds = set(cat.lineage(pid)["kind"])
    assert {"policy_tile", "tile_index", "regrid", "forecast", "layers"} <= kinds
    assert cat.search(kind="policy").empty      # nothing whole
    assert result["deploy"]["line"] == TILED_DEPLOY_NOTE.format(region="fork")
    assert any("v_drift" in w for w in result["warnings"])


def test_the_row_counts_the_tiles_as_one_grid(runs):
    """The row's shares equal those of the tiles assembled whole (cells of no tile: land)."""
    result, flow, _ = runs
    (row,) = result["rows"]
    index = TileIndex.read(flow / "tiles")
    pol = flow / "policies"
    whole = {m: assemble(index, read_tiled_map(pol, VARIANT, row["phase"], m)) for m in ("v_shore", "v_center")}
    masks = {n: assemble(index, {t: read_tile(flow / "tiles", t, [f"{n}_{VARIANT}"])[f"{n}_{VARIANT}"]
                                 [tl.core_in_window].astype(float) for t, tl in index.tiles.items()})
             for n in ("avoid", "t_shore")}
    avoid = ~(masks["avoid"] == 0.0)            # inf (no tile) -> avoid, as land
    t_shore = masks["t_shore"] == 1.0
    water = ~avoid
    parent = json.loads((pol / VARIANT / row["phase"] / "policy.json").read_text())["attrs"]
    r = controller_masks(whole["v_shore"], whole["v_center"], path_water(t_shore, avoid),
                         v_shore_threshold_s=parent["v_shore_threshold_s"],
                         v_center_threshold_s=parent["v_center_threshold_s"])
    n = water.sum()
    assert row["water_cells"] == n > 300
    assert row["reach_center_frac"] == pytest.approx(np.isfinite(whole["v_center"][water]).sum() / n, abs=0)
    assert row["target_frac"] == pytest.approx((r.target & water).sum() / n, abs=0)
    assert row["danger_frac"] == pytest.approx((r.danger & water).sum() / n, abs=0)
    assert 0 < row["reach_center_frac"] <= 1 and row["seconds"] > 0 and row["figure"] is None


def test_the_junction_keeps_its_whole_path():
    junction = RegionConfig.load(default_region_path())
    delta = RegionConfig.load(NETWORK)
    assert tile_settings(junction, None) is None                     # embedded Walnut Grove: whole
    assert tile_settings(delta, None) == TileSettings(128, 72)        # policy.tiles of the network piece
    assert tile_settings(delta, False) is None and tile_settings(junction, True) == TileSettings()


@pytest.mark.parametrize("tiles, key", [({"tile": 8}, "policy.tiles.tile"), ({"halo": 4.5}, "policy.tiles.halo"),
                                        ({"size": 64}, "policy.tiles"), (128, "policy.tiles")])
def test_a_bad_tiles_key_is_refused_naming_it(tiles, key):
    data = yaml.safe_load(open(NETWORK))
    data["policy"]["tiles"] = tiles
    with pytest.raises(ValueError, match=f"'{key}'"):
        RegionConfig.from_dict(data, base_dir=default_region_path().parent)
