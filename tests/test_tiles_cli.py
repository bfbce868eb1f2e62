"""``driftnav tiles solve``: a region's policies in water-only tiles on a LocalCluster of worker
processes, stored per tile × map under a parent per policy (tasks/solve/tiled_policy.py) and
registered in the catalog (one ``policy_tile`` per tile × map, one ``tiled_policy`` parent), then
read back on a box (``catalog open --bbox``, the offline map).

One solve of the fork test region (60 × 50 cells of 10 m in 9 tiles of 24) for the module.
Truths: the whole-grid policy the daily flow solves (tasks.solve.policy.build_policy, serial
kernel) on the inputs file the command wrote, with the same window bounds; a box's window is the
same cells cut from the tiles assembled whole (tasks.solve.tiled.assemble), picked by their
centres from the grid's coordinates; the bearing is tasks.solve.bearing.bearing of that whole; a
reach's tiles are those whose core box meets the route's shapely buffer and holds water.
"""

from __future__ import annotations

import contextlib
import io
import json
from datetime import datetime, timezone

import numpy as np
import pytest
import xarray as xr
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from pyproj import Transformer
from shapely.geometry import LineString, box

from catalog import Catalog, CorruptArtifactError
from flows.cli import main
from hardware.policy_file import decode, encode
from tasks.deploy.reach import tiled_reach_policy
from tasks.grid import Grid
from tasks.ingest.region import RegionConfig
from tasks.solve.bearing import bearing
from tasks.solve.jobs import tide_phase_of, phase_bounds
from tasks.solve.policy import build_policy
from tasks.solve.register import register_tiled
from tasks.solve.tiled import assemble
from tasks.solve.tiled_policy import read_tiled_map
from tasks.solve.tiles import TileIndex
from tests import rivers
from tests.test_cli import cli

MAPS = ("v_shore", "v_center")
KEY = Ed25519PrivateKey.from_private_bytes(bytes(range(32)))


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """The command run once: (workspace, its tiled folder, stdout, the tile index, the inputs)."""
    tmp = tmp_path_factory.mktemp("tiles_cli")
    region_path = rivers.fork(tmp / "region")
    ws = tmp / "ws"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["tiles", "solve", "--region", str(region_path), "--date", rivers.DATE, "--phases", "1",
                     "--variant", "west", "--tile", "24", "--halo", "45", "--workers", "1", "--workspace", str(ws)])
    assert code == 0, out.getvalue()
    base = ws / "work" / "fork" / rivers.DATE / "tiled"
    (inputs,) = base.glob("inputs_*.nc")  # the phase grid's inputs: the solve grid here (tasks/solve/tiled_run.py)
    with xr.open_dataset(inputs, engine="netcdf4") as ds:
        ds.load()
    return {"ws": ws, "base": base, "inputs_path": inputs, "out": out.getvalue(), "index": TileIndex.read(base / "tiles"), "inputs": ds,
            "region": RegionConfig.load(region_path), "phase": str(ds["phase"].values[0])}


def whole_of_tiles(solved) -> dict:
    """Every stored map assembled on the whole grid (the module's grid is small enough)."""
    return {m: assemble(solved["index"], read_tiled_map(solved["base"] / "policies", "west", solved["phase"], m))
            for m in MAPS}


def test_tiles_solve_equals_the_whole_policy(solved):
    last = solved["out"].strip().splitlines()[-1]
    assert last.startswith("tiled policies=1 tiles=") and " wall_s=" in last
    index, ds, phase = solved["index"], solved["inputs"], solved["phase"]
    assert len(index.tiles) > 4  # really tiled: windows smaller than the grid, halos exchanged
    sel = ds.sel(phase=phase)
    region = solved["region"]
    whole = build_policy(grid=Grid.from_attrs(ds.attrs), u=sel["u"].values, v=sel["v"].values,
                         t_shore=sel["t_shore_west"].values, t_center=sel["t_center_west"].values,
                         avoid=sel["avoid_west"].values, params=region.policy, tide_phase=tide_phase_of(ds, phase),
                         path_variant="west", region_id="fork", parallel=False,
                         bounds=phase_bounds(ds, phase, region.policy))
    covered = np.isfinite(assemble(index, {i: np.zeros(1) for i in index.tiles}))
    assert covered.all()  # a small region: every tile is near water, the whole grid is covered
    tiled = whole_of_tiles(solved)
    for name in MAPS:
        ref = whole[name].values
        assert np.array_equal(np.isinf(tiled[name]), np.isinf(ref)), name
        fin = np.isfinite(ref)
        assert fin.sum() > 300, name
        assert np.max(np.abs(tiled[name][fin] - ref[fin])) <= 1e-6, name
    parent = json.loads((solved["base"] / "policies" / "west" / phase / "policy.json").read_text())
    assert parent["tiles"] == sorted(index.tiles) and parent["maps"] == ["v_shore", "v_center"]
    assert parent["attrs"]["v_center_threshold_s"] == region.policy.v_center_threshold_s


def test_tiles_are_registered_once_with_their_lineage(solved):
    cat = Catalog(solved["ws"] / "catalog")
    index, phase = solved["index"], solved["phase"]
    n = len(index.tiles)
    assets = cat.search()
    counts = assets["kind"].value_counts().to_dict()
    assert counts == {"policy_tile": 2 * n, "tiled_policy": 1, "tile_index": 1, "regrid": 1}
    assert f"{len(assets)} new asset(s)" in solved["out"]
    (pid,) = cat.search(kind="tiled_policy")["id"]
    tiles = cat.search(kind="policy_tile", region="fork", tide_phase=phase, path_variant="west")
    g = index.grid
    for r in tiles.itertuples():
        p = r.properties
        cy0, cy1, cx0, cx1 = index.tiles[p["tile_id"]].core
        # the core's outer cell edges, from the grid's own coordinates
        assert (r.xmin, r.ymin, r.xmax, r.ymax) == pytest.approx(
            (g.x[cx0] - g.dx / 2, g.y[cy0] - g.dy / 2, g.x[cx1 - 1] + g.dx / 2, g.y[cy1 - 1] + g.dy / 2), abs=1e-6)
        assert -180 < r.lon_min < r.lon_max < 180 and p["map"] in MAPS
    parent = json.loads((solved["base"] / "policies" / "west" / phase / "policy.json").read_text())
    for r in tiles.itertuples():  # the parent names its tiles by content
        assert r.sha256 == parent["sha256"][r.properties["map"]][r.properties["tile_id"]]
    assert sorted(zip(tiles["properties"].map(lambda p: p["map"]), tiles["properties"].map(lambda p: p["tile_id"]))) \
        == sorted((m, t) for m in MAPS for t in index.tiles)
    lin = cat.lineage(pid)
    direct = lin[lin["depth"] == 1]
    assert set(direct["id"]) == set(tiles["id"]) and set(direct["relation"]) == {"tile"}
    assert {"tile_index", "regrid"} <= set(lin["kind"])
    # registering the same files again (what a rerun writes: content hashes) adds nothing
    with cat.batch() as b:
        again = register_tiled(b, inputs_path=solved["inputs_path"], tiles_dir=solved["base"] / "tiles",
                               policies_dir=solved["base"] / "policies", parents=[parent],
                               common={"region": "fork", "crs": str(g.crs)})
    assert again["policies"][0]["policy"] == pid and len(cat.search()) == len(assets)


def native_box(g, ix0, ix1, iy0, iy1):
    """A box (metres) whose cell centres are columns ix0..ix1-1 and rows iy0..iy1-1, edges off the centres."""
    return (g.x[ix0] - 0.3 * g.dx, g.y[iy0] - 0.4 * g.dy, g.x[ix1 - 1] + 0.2 * g.dx, g.y[iy1 - 1] + 0.1 * g.dy)


def test_open_on_a_bbox_reads_only_the_tiles_it_meets(solved, tmp_path, capfd):
    cat = Catalog(solved["ws"] / "catalog")
    (pid,) = cat.search(kind="tiled_policy")["id"]
    index, ds = solved["index"], solved["inputs"]
    g = index.grid
    # columns 10..40, rows 30..49 (the north edge): tile columns 0..1, tile rows 1..2
    box = native_box(g, 10, 41, 30, 50)
    win = cat.open(pid, bbox=box, bbox_crs="native")
    ys, xs = np.flatnonzero((g.y >= box[1]) & (g.y <= box[3])), np.flatnonzero((g.x >= box[0]) & (g.x <= box[2]))
    assert (list(ys), list(xs)) == (list(range(30, 50)), list(range(10, 41)))
    np.testing.assert_array_equal(win["x"].values, g.x[xs])
    np.testing.assert_array_equal(win["y"].values, g.y[ys])
    cut = np.ix_(ys, xs)
    whole = whole_of_tiles(solved)
    for m in MAPS:
        assert np.array_equal(win[m].values, whole[m][cut]), m  # exactly, inf in the same cells
    np.testing.assert_array_equal(win["bearing"].values, bearing(whole["v_center"], g.spacing)[cut])
    for name, var in (("t_shore", "t_shore_west"), ("t_center", "t_center_west"), ("avoid", "avoid_west"),
                      ("water", "water")):
        np.testing.assert_array_equal(win[name].values.astype(bool), ds[var].values.astype(bool)[cut], name)
    meets = sorted(t for t, tile in index.tiles.items()
                   if tile.core[0] < 50 and tile.core[1] > 30 and tile.core[2] < 41 and tile.core[3] > 10)
    assert win.attrs["tiled_tiles"].split(",") == meets and len(meets) < len(index.tiles)
    assert win.attrs["v_center_threshold_s"] == solved["region"].policy.v_center_threshold_s

    # the CLI on the same box in lon/lat: the cells whose centre lies in its projected envelope
    to_ll = Transformer.from_crs(str(g.crs), "EPSG:4326", always_xy=True)
    lon0, lat0 = to_ll.transform(box[0] + 15.0, box[1] + 15.0)
    lon1, lat1 = to_ll.transform(box[2] - 15.0, box[3] - 15.0)
    out = tmp_path / "window.nc"
    code, text, err = cli(capfd, "catalog", "open", pid, f"--bbox={lon0},{lat0},{lon1},{lat1}", "-o", str(out),
                          "--catalog", str(solved["ws"] / "catalog"))
    assert code == 0, err
    assert "tiled_policy window" in text and "tile(s) x 2 maps" in text
    with xr.open_dataset(out, engine="netcdf4") as got:
        env = Transformer.from_crs("EPSG:4326", str(g.crs), always_xy=True).transform_bounds(lon0, lat0, lon1, lat1)
        assert got["x"].values.min() >= env[0] and got["x"].values.max() <= env[2]
        assert got["x"].values.min() - g.dx < env[0] and got["y"].values.max() + g.dy > env[3]
        gx = np.searchsorted(g.x, got["x"].values)
        gy = np.searchsorted(g.y, got["y"].values)
        assert np.array_equal(got["v_center"].values, whole["v_center"][np.ix_(gy, gx)])

    # only the tiles the box meets are read: a lost tile elsewhere does not matter, one inside does
    far = sorted(set(index.tiles) - set(meets))[0]
    lost = cat.search(kind="policy_tile")
    lost = lost[lost["properties"].map(lambda p: p["tile_id"] == far and p["map"] == "v_center")]["id"].iloc[0]
    path = cat.location(lost)
    saved = open(path, "rb").read()
    try:
        open(path, "wb").write(b"not a tile")
        assert np.array_equal(cat.open(pid, bbox=box, bbox_crs="native")["v_center"].values, whole["v_center"][cut])
        c = index.tiles[far].core
        with pytest.raises(CorruptArtifactError):
            cat.open(pid, bbox=native_box(g, c[2], c[3], c[0], c[1]), bbox_crs="native")
    finally:
        open(path, "wb").write(saved)


def test_map_of_a_tiled_policy_on_a_bbox(solved, tmp_path, capfd):
    root = str(solved["ws"] / "catalog")
    (pid,) = Catalog(root).search(kind="tiled_policy")["id"]
    g = solved["index"].grid
    box = ",".join(f"{v:.3f}" for v in native_box(g, 5, 55, 20, 50))
    out = tmp_path / "map.html"
    code, _, err = cli(capfd, "catalog", "map", pid, "--bbox", box, "--bbox-crs", "native", "-o", str(out),
                       "--catalog", root)
    assert code == 0, err
    page = out.read_text()
    for layer in ('id="water"', 'id="danger"', 'id="target"', 'id="bearing"', 'id="mask-avoid"'):
        assert layer in page, layer
    # an arrow is drawn: the window's bearing is there
    assert 'class="bearing-arrow"' in page
    code, _, err = cli(capfd, "catalog", "map", pid, "-o", str(tmp_path / "no.html"), "--catalog", root)
    assert code == 2 and "--bbox" in err and not (tmp_path / "no.html").exists()


def test_bad_bbox_exit_2(solved, tmp_path, capfd):
    root = str(solved["ws"] / "catalog")
    (pid,) = Catalog(root).search(kind="tiled_policy")["id"]
    (tid,) = Catalog(root).search(kind="tile_index")["id"]
    for text, crs, word in (("600000,4200000,600100,4200100", "lonlat", "--bbox"), ("1,2,3", "native", "--bbox"),
                           ("0,0,10,10", "native", "holds no cell centre")):
        code, _, err = cli(capfd, "catalog", "open", pid, "--bbox", text, "--bbox-crs", crs, "-o",
                           str(tmp_path / "w.nc"), "--catalog", root)
        assert code == 2 and word in err and len(err.strip().splitlines()) == 1, err
    code, _, err = cli(capfd, "catalog", "open", tid, "--bbox=-121.5,38.2,-121.4,38.3", "-o",
                       str(tmp_path / "w.nc"), "--catalog", root)
    assert code == 2 and "tiled_policy" in err


def test_reach_file_of_a_tiled_policy_holds_its_tiles_only(solved):
    """A drifter's reach (the trunk, then the west arm; 30 m each side) cut from the catalog's
    tiled policy: the tiles whose core meets the route's buffer and hold water, V and bearing the
    stored ones bit for bit, nothing beyond; signed and verified as any policy file."""
    cat = Catalog(solved["ws"] / "catalog")
    (pid,) = cat.search(kind="tiled_policy")["id"]
    index, ds = solved["index"], solved["inputs"]
    g = index.grid
    X0, Y0 = g.x0, g.y0
    route = [[X0 + 300.0, Y0 + 20.0], [X0 + 300.0, Y0 + 250.0], [X0 + 150.0, Y0 + 440.0]]
    cut = tiled_reach_policy(cat, pid, route, 30.0, drifter="fsn-07")
    zone = LineString(route).buffer(30.0)
    water = ~ds["avoid_west"].values.astype(bool)
    want = sorted(t for t, tile in index.tiles.items()
                  if zone.intersects(box(g.x[tile.core[2]] - 5.0, g.y[tile.core[0]] - 5.0,
                                         g.x[tile.core[3] - 1] + 5.0, g.y[tile.core[1] - 1] + 5.0))
                  and water[tile.core[0]:tile.core[1], tile.core[2]:tile.core[3]].any())
    assert json.loads(cut.attrs["reach_tiles"]) == want and len(want) < len(index.tiles)
    kept = np.zeros(g.shape, bool)
    for t in want:
        cy0, cy1, cx0, cx1 = index.tiles[t].core
        kept[cy0:cy1, cx0:cx1] = True
    gy, gx = np.searchsorted(g.y, cut["y"].values), np.searchsorted(g.x, cut["x"].values)
    cell = np.ix_(gy, gx)
    inside = (kept & water)[cell]
    assert np.array_equal(~cut["avoid"].values.astype(bool), inside)
    whole = whole_of_tiles(solved)
    brg = bearing(whole["v_center"], g.spacing)
    for name, ref in (("v_shore", whole["v_shore"]), ("v_center", whole["v_center"]), ("bearing", brg)):
        got = cut[name].values
        assert np.array_equal(got[inside], ref[cell][inside], equal_nan=True), name  # bit for bit
        assert np.isnan(got[~inside]).all(), name
    assert cut.attrs["reach_of_asset"] == pid and cut.attrs["reach_of_policy_id"] == cat.get(pid)["sha256"]
    data = encode(cut, signing_key=KEY, policy_version=3, expires=datetime(2026, 6, 10, tzinfo=timezone.utc),
                  created=datetime(2026, 6, 1, tzinfo=timezone.utc))
    p = decode(data, trusted_keys=[KEY.public_key()], region_id="fork", now=datetime(2026, 6, 3, 12, tzinfo=timezone.utc))
    assert int((~p.avoid).sum()) == int(inside.sum())
    with pytest.raises(ValueError, match="reach.route"):
        tiled_reach_policy(cat, pid, [[X0 - 5e3, Y0], [X0 - 4e3, Y0]], 30.0)


def test_tiles_solve_bad_flags_exit_2(tmp_path, capfd):
    code, out, err = cli(capfd, "tiles", "solve", "--halo", "4", "--workspace", str(tmp_path))
    assert code == 2 and "--halo" in err
    code, out, err = cli(capfd, "tiles", "solve", "--dask-address", "nowhere", "--workspace", str(tmp_path))
    assert code == 2 and "--dask-address" in err
