"""The tiled path's products on one small day: the run checks on tiled policies
(tasks/solve/tiled_checks.py), counted tile by tile, give the same lines as tasks.solve.checks
gives a whole run of the same grid; a reach's ``route: lane`` on a tiled policy
(tasks.deploy.reach.tiled_lane_route) is the route lane_route gives on the tiles assembled
whole, read from the tiles the lane passes only.

delta_north at 40 m (150 x 175 cells, tiles of 64: the lane crosses their edges), one clock window, path variant
sacramento: one tiled solve on a threaded dask client, and one whole solve of the same inputs
(tasks.solve.jobs.solve_policy_job, the daily flow's job). Truths: tasks.solve.checks on the whole
inputs and the whole policy file (check_run, lane_refusals); for pieces and places across tile
edges, masks edited on the whole grid and cut into 9 tiles (tiles_from_inputs); for the lane,
lane_route on the assembled t_center, and tile files overwritten (a tile the lane does not reach
is never read).
"""

from __future__ import annotations

import json
import shutil
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from tasks.deploy.reach import LaneParts, folder_reach_policy, lane_route, pack_reaches, tiled_lane_route
from tasks.grid import Grid
from tasks.ingest.region import RegionConfig, default_region_path
from tasks.ingest.stage import obtain_forecast, prepare_inputs
from tasks.solve.checks import PolicyRefused, check_run, lane_refusals, lane_warnings, navigability
from tasks.solve.jobs import solve_policy_job
from tasks.solve.tiled import assemble, tiled_client
from tasks.solve.tiled_checks import refuse_tiled_lanes, tiled_lane_warnings, tiled_navigability, tiled_run_warnings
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
                              client=client, resolution=40.0, tile=64, halo=72)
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
    assert run["tiles"] >= 6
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
    assert refuse_tiled_lanes(index, folder, [V]) == want     # the same read: no refusal, the warning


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


def assembled_lane(folder: Path):
    """The policy's t_center on the whole grid from every v_center tile (cells of no tile: no lane)."""
    parent = json.loads((folder / "policy.json").read_text())
    index = TileIndex.read(Path(folder).parents[2] / "tiles")
    cores = {}
    for tid in parent["tiles"]:
        with xr.open_dataset(folder / "v_center" / f"tile_{tid}.nc", engine="netcdf4") as ds:
            cores[tid] = ds["t_center"].values.astype(float)
    return assemble(index, cores) == 1.0, Grid.from_attrs(parent["grid"])


START = (615020.0, 4222100.0)  # the Sacramento's lane at the south edge (Rio Vista), metres


MID = (616100.0, 4225000.0)  # mid-lane: the lane runs north and south from here


@pytest.mark.parametrize("start, length, toward", [(START, 800.0, None), (START, 3000.0, None), (START, 1e6, None),
                                                   ((619900.0, 4225500.0), 2500.0, None),
                                                   (MID, 1500.0, (616100.0, 4230000.0)),
                                                   (MID, 1500.0, (616100.0, 4220000.0))])
def test_a_tiled_lane_is_the_whole_lane_route(day, start, length, toward):
    folder = Path(day["run"]["policies"][0]["path"])
    lane, grid = assembled_lane(folder)
    want = lane_route(lane, grid, length, start, toward)
    assert tiled_lane_route(folder, start, length, toward) == want
    assert len(want) >= 2
    if toward is not None:  # one way: the route leaves the start that way and goes on (a channel's bends
        # aside: over half its length as the crow flies), never back past the start
        p = np.array(want) - np.array(want[0])
        way = np.array(toward) - np.array(want[0])
        assert np.hypot(*p[-1]) > 0.5 * length and (p[1:] @ way).min() > 0


def test_a_lane_from_mid_lane_needs_a_way(day, tmp_path):
    folder = Path(day["run"]["policies"][0]["path"])
    with pytest.raises(LaneParts, match="give toward"):
        tiled_lane_route(folder, MID, 1500.0)
    key = Ed25519PrivateKey.from_private_bytes(bytes(range(32)))
    created = datetime(2026, 1, 1, tzinfo=timezone.utc)
    with pytest.raises(ValueError, match=r"^reaches.fsn-01.toward: the centre lane parts"):
        pack_reaches([str(folder)], {"fsn-01": {"route": "lane", "half_width_m": 40.0, "start": list(MID), "length_m": 1500.0}},
                     {"fsn-01": V}, signing_key=key, version=1, out_dir=tmp_path, expires=created + timedelta(days=2),
                     created=created)
    assert not any(tmp_path.rglob("*.dnp"))


def test_a_tiled_lane_reads_only_the_tiles_it_passes(day, tmp_path):
    """From the south edge for 800 m the lane stays in tile t0000_0000: every other tile's
    v_center file overwritten, it still follows; the whole lane goes on north into the next
    tile row and refuses the bytes it finds there."""
    src = Path(day["run"]["policies"][0]["path"])
    folder = tmp_path / "policies" / V / src.name
    shutil.copytree(src, folder)
    short = tiled_lane_route(src, START, 800.0)
    for tid in set(json.loads((src / "policy.json").read_text())["tiles"]) - {"t0000_0000"}:
        (folder / "v_center" / f"tile_{tid}.nc").write_bytes(b"not a tile")
    assert tiled_lane_route(folder, START, 800.0) == short
    with pytest.raises(ValueError, match="does not match the SHA-256"):
        tiled_lane_route(folder, START, 1e6)


def test_a_lane_reach_of_a_tiled_policy_is_cut_along_it(day, tmp_path):
    folder = Path(day["run"]["policies"][0]["path"])
    key = Ed25519PrivateKey.from_private_bytes(bytes(range(32)))
    attrs = json.loads((folder / "policy.json").read_text())["attrs"]
    created = datetime.fromisoformat(attrs["valid_from"]).astimezone(timezone.utc)
    reach = {"fsn-01": {"route": "lane", "half_width_m": 40.0, "start": list(START), "length_m": 1500.0}}
    files = pack_reaches([str(folder)], reach, {"fsn-01": V}, signing_key=key, version=1, out_dir=tmp_path,
                         expires=created + timedelta(days=2), created=created)
    (f,) = files["fsn-01"]
    cut = folder_reach_policy(folder, tiled_lane_route(folder, START, 1500.0), 40.0, drifter="fsn-01")
    assert json.loads(cut.attrs["reach_tiles"]) == ["t0000_0000"]
    assert Path(f.path).is_file()
    with pytest.raises(ValueError, match=r"^reaches.fsn-01.start: "):
        pack_reaches([str(folder)], {"fsn-01": {"route": "lane", "half_width_m": 40.0}}, {"fsn-01": V},
                     signing_key=key, version=1, out_dir=tmp_path, expires=created + timedelta(days=2), created=created)


def test_target_beside_land_is_counted_across_tile_edges(day, tmp_path):
    """A copy of the policy with a strip of land drawn into the avoid set along column 64 (the
    edge between tile columns 0 and 1) and every finite V_center in L: the tiled count of L
    beside land and the shares equal checks.navigability of the tiles assembled whole."""
    src = Path(day["run"]["policies"][0]["path"])
    folder = tmp_path / "policies" / V / src.name
    shutil.copytree(src, folder)
    parent = json.loads((folder / "policy.json").read_text())
    parent["attrs"]["v_center_threshold_s"] = 1e9
    (folder / "policy.json").write_text(json.dumps(parent))
    index = TileIndex.read(Path(day["run"]["tiles_dir"]))
    for tid in parent["tiles"]:
        cy0, cy1, cx0, cx1 = index.tiles[tid].core
        if cx0 <= 64 < cx1:
            path = folder / "v_center" / f"tile_{tid}.nc"
            with xr.open_dataset(path, engine="netcdf4") as ds:
                ds = ds.load()
            avoid = ds["avoid"].values.copy()
            avoid[:, 64 - cx0] = 1
            ds["avoid"].values[:] = avoid
            ds.to_netcdf(path, engine="netcdf4")
    whole = {}
    for m, names in (("v_shore", ("v_shore", "t_shore")), ("v_center", ("v_center", "avoid"))):
        for name in names:
            cores = {}
            for tid in parent["tiles"]:
                with xr.open_dataset(folder / m / f"tile_{tid}.nc", engine="netcdf4") as ds:
                    cores[tid] = ds[name].values.astype(float)
            whole[name] = assemble(index, cores)
    avoid = ~(whole["avoid"] == 0.0)                # inf (no tile) -> avoid
    ds = xr.Dataset({"v_shore": (("y", "x"), whole["v_shore"]), "v_center": (("y", "x"), whole["v_center"]),
                     "t_shore": (("y", "x"), whole["t_shore"] == 1.0), "avoid": (("y", "x"), avoid)},
                    attrs=parent["attrs"])
    want = navigability(ds)
    got, _ = tiled_navigability(index, folder)
    assert got["target_next_to_land"] == want["target_next_to_land"] > 0
    assert got["unreachable"] == want["unreachable"] and got["danger"] == want["danger"]
