"""The daily flow on the tiled path (flows.policies.build_tiled): a network region's policies in
water-only tiles over dask.distributed, the same files as ``driftnav tiles solve`` writes, in
the catalog as tiled policies; the embedded junction keeps its whole path.

One run of each for the module, on the Rio Vista piece of the Delta (delta_north.yaml: policy.tiles
128/72) at 40 m (150 x 175 cells, 4 tiles), one clock window, one path variant: ``tiles solve`` on
one worker process, the flow on two. Truths: the bytes ``tiles solve`` wrote (SHA-256 of every
tile file), the catalog's own records, the tiles assembled whole (tasks.solve.tiled.assemble) for
the row's shares.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import shutil

import numpy as np
import pytest
import yaml

from catalog import Catalog
from flows.cli import main
from flows.daily import TILED_DEPLOY_NOTE
from flows.policies import tile_settings
from hardware.regions import controller_masks, path_water
from tasks.ingest.region import RegionConfig, TileSettings, default_region_path
from tasks.solve.tiled import assemble
from tasks.solve.tiled_policy import read_tiled_map
from tasks.solve.tiles import TileIndex
from tasks.solve.tiles_files import read_tile

pytestmark = pytest.mark.usefixtures("prefect_harness")

REGION = str(default_region_path().parent / "delta_north.yaml")
DATE, RES, VARIANT = "2026-06-03", 40.0, "sacramento"


def digests(base) -> dict:
    """Relative path -> SHA-256 of every file under ``<base>/tiles`` and ``<base>/policies``."""
    return {str(p.relative_to(base)): hashlib.sha256(p.read_bytes()).hexdigest()
            for d in ("tiles", "policies") for p in sorted((base / d).rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """(``tiles solve``'s tiled folder, the flow's result, the flow's tiled folder)."""
    from flows.daily import run_daily

    tmp = tmp_path_factory.mktemp("tiledflow")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["tiles", "solve", "--region", REGION, "--date", DATE, "--resolution", str(RES), "--phases", "1",
                     "--variant", VARIANT, "--workers", "1", "--workspace", str(tmp / "cli")])
    assert code == 0, out.getvalue()
    shutil.copytree(tmp / "cli" / "cache", tmp / "flow" / "cache")   # the day's synthetic forecast, made once
    result = run_daily(region=REGION, date=DATE, resolution=RES, clock_windows=1, variants=[VARIANT],
                       workspace=str(tmp / "flow"), workers=2, progress=False)
    return (tmp / "cli" / "work" / "delta_north" / DATE / "tiled", result,
            tmp / "flow" / "work" / "delta_north" / DATE / "tiled")


def test_the_flow_writes_what_tiles_solve_writes(runs):
    cli, result, flow = runs
    assert result["tiled"] and len(TileIndex.read(flow / "tiles").tiles) > 1   # really tiled
    ref, got = digests(cli), digests(flow)
    assert any(k.endswith("policy.json") for k in ref) and sum("/v_center/" in k for k in ref) > 1
    assert got == ref
    # the policy list carries each policy's parent folder (what a mission's reach files are cut from)
    (row,) = result["rows"]
    assert row["path"] == str(flow / "policies" / VARIANT / row["phase"])
    assert (flow / "policies" / VARIANT / row["phase"] / "policy.json").is_file()


def test_the_flow_registers_its_tiled_policies(runs):
    _, result, flow = runs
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
    assert result["deploy"]["line"] == TILED_DEPLOY_NOTE.format(region="delta_north")
    assert any("v_drift" in w for w in result["warnings"])


def test_the_row_counts_the_tiles_as_one_grid(runs):
    """The row's shares equal those of the tiles assembled whole (cells of no tile: land)."""
    _, result, flow = runs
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
    assert row["water_cells"] == n > 1000
    assert row["reach_center_frac"] == pytest.approx(np.isfinite(whole["v_center"][water]).sum() / n, abs=0)
    assert row["target_frac"] == pytest.approx((r.target & water).sum() / n, abs=0)
    assert row["danger_frac"] == pytest.approx((r.danger & water).sum() / n, abs=0)
    assert 0 < row["reach_center_frac"] <= 1 and row["seconds"] > 0 and row["figure"] is None


def test_the_junction_keeps_its_whole_path():
    junction = RegionConfig.load(default_region_path())
    delta = RegionConfig.load(REGION)
    assert tile_settings(junction, None) is None                     # embedded Walnut Grove: whole
    assert tile_settings(delta, None) == TileSettings(128, 72)        # policy.tiles of the network piece
    assert tile_settings(delta, False) is None and tile_settings(junction, True) == TileSettings()


@pytest.mark.parametrize("tiles, key", [({"tile": 8}, "policy.tiles.tile"), ({"halo": 4.5}, "policy.tiles.halo"),
                                        ({"size": 64}, "policy.tiles"), (128, "policy.tiles")])
def test_a_bad_tiles_key_is_refused_naming_it(tiles, key):
    data = yaml.safe_load(open(REGION))
    data["policy"]["tiles"] = tiles
    with pytest.raises(ValueError, match=f"'{key}'"):
        RegionConfig.from_dict(data, base_dir=default_region_path().parent)
