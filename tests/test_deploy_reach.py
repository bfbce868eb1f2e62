"""Per-drifter reach files (tasks/deploy/reach.py): only the tiles of the drifter's reach, signed.

Truths: on an L-shaped channel of 10 m cells cut into 8-cell tiles, the tiles a route's buffer
meets are worked out by hand from the route's coordinates; the decoded file's values are the
source maps' (within the file's documented quantisation) at the same world coordinates, and
nothing is stored beyond the kept tiles."""

from __future__ import annotations

import json
from datetime import datetime, timezone

import numpy as np
import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from hardware.policy_file import decode, encode, policy_id
from tasks.deploy.reach import LaneParts, lane_route, pack_reaches, reach_policy, reach_tiles
from tasks.grid import Grid
from tasks.solve.policy import assemble_policy, write_policy
from tasks.vocab import PolicyParams, TidePhase

X0, Y0, D = 600_000.0, 4_200_000.0, 10.0
NY, NX, TILE = 48, 40, 8
KEY = Ed25519PrivateKey.from_private_bytes(bytes(range(32)))
CREATED = datetime(2026, 6, 1, tzinfo=timezone.utc)
EXPIRES = datetime(2026, 6, 10, tzinfo=timezone.utc)
NOW = datetime(2026, 6, 3, 12, tzinfo=timezone.utc)
# along the east-west arm (rows 10..17) at y = 140 m, then up the north-south arm (columns 30..37)
# at x = 335 m; 12 m each side: y in [128, 152] m (rows 12..15: tile row 1), x in [323, 347] m
# (columns 32..34: tile column 4), so no buffer edge falls on a tile edge
L_ROUTE = [[X0 + 5.0, Y0 + 140.0], [X0 + 335.0, Y0 + 140.0], [X0 + 335.0, Y0 + 475.0]]
HALF_WIDTH = 12.0


@pytest.fixture(scope="module")
def policy():
    iy, ix = np.mgrid[0:NY, 0:NX]
    water = ((iy >= 10) & (iy <= 17)) | ((ix >= 30) & (ix <= 37) & (iy >= 10))
    x, y = (ix + 0.5) * D, (iy + 0.5) * D
    v_center = np.where(water, x + y, np.nan)  # seconds; any smooth map will do
    v_shore = np.where(water, 100.0 + x / 10.0, np.nan)
    bearing = np.where(water, np.mod(3.0 * ix + 7.0 * iy, 360.0), np.nan)
    t_shore = water & ((iy == 10) | (iy == 17))
    t_center = water & (iy == NY - 1)
    w0 = datetime(2026, 6, 3, tzinfo=timezone.utc)
    w1 = datetime(2026, 6, 4, tzinfo=timezone.utc)
    return assemble_policy(grid=Grid("EPSG:32610", X0, Y0, D, D, NX, NY), v_shore=v_shore, v_center=v_center,
                           bearing_deg=bearing, t_shore=t_shore, t_center=t_center, avoid=~water,
                           params=PolicyParams(), tide_phase=TidePhase("p0", w0, w0, w1),
                           path_variant="north", region_id="test")


def test_the_tiles_the_route_meets(policy):
    straight = [[X0 + 5.0, Y0 + 140.0], [X0 + 195.0, Y0 + 140.0]]  # x in [-7, 207] m: tile columns 0..2
    assert reach_tiles(policy, straight, HALF_WIDTH, tile=TILE) == [(1, 0), (1, 1), (1, 2)]
    # the L: tile row 1 along the east-west arm, tile column 4 up to the grid's north edge
    want = sorted({(1, tx) for tx in range(5)} | {(ty, 4) for ty in range(1, 6)})
    assert reach_tiles(policy, L_ROUTE, HALF_WIDTH, tile=TILE) == want


def test_reach_file_holds_the_reach_tiles_only(policy, tmp_path):
    whole = encode(policy, signing_key=KEY, policy_version=3, expires=EXPIRES, created=CREATED)
    src = tmp_path / "policies" / "north-p0.nc"
    write_policy(policy, src)
    packed = pack_reaches([src], {"fsn-07": {"route": L_ROUTE, "half_width_m": HALF_WIDTH}}, {"fsn-07": "north"},
                          signing_key=KEY, version=3, out_dir=tmp_path / "reach", expires=EXPIRES,
                          created=CREATED, tile=TILE)
    (f,) = packed["fsn-07"]
    assert f.path.endswith("fsn-07/north-p0.dnp") and f.policy_version == 3
    data = open(f.path, "rb").read()
    assert len(data) == f.size
    p = decode(data, trusted_keys=[KEY.public_key()], region_id="test", crs="EPSG:32610", now=NOW)
    full = decode(whole, trusted_keys=[KEY.public_key()], now=NOW)
    count = {a["name"]: a["count"] for a in p.header["arrays"]}
    assert count["v_center"] == int((~p.avoid).sum()) < int((~full.avoid).sum())  # fewer stored values
    # the bounding window of the kept tiles: rows 8..47 (the grid's north edge), columns 0..39
    assert (p.grid.x0, p.grid.y0, p.grid.nx, p.grid.ny) == (X0, Y0 + 80.0, 40, 40)
    kept = np.zeros((NY, NX), bool)
    kept[8:16, 0:40] = True   # tile row 1, columns 0..4
    kept[8:48, 32:40] = True  # tile column 4, rows 1..5
    src_water = ~policy["avoid"].values.astype(bool)
    for iy in range(8, NY):
        for ix in range(NX):
            gy, gx = p.grid.cell(X0 + (ix + 0.5) * D, Y0 + (iy + 0.5) * D)
            stored = not p.avoid[gy, gx]
            assert stored == bool(kept[iy, ix] and src_water[iy, ix]), (iy, ix)
            for name in ("v_center", "v_shore"):
                got, want = getattr(p, name)[gy, gx], policy[name].values[iy, ix]
                if stored:
                    assert abs(got - want) <= p.v_step_s / 2 + 1e-9, (name, iy, ix)
                else:
                    assert np.isnan(got), (name, iy, ix)
            if stored:
                d = abs((p.bearing[gy, gx] - policy["bearing"].values[iy, ix] + 180.0) % 360.0 - 180.0)
                assert d <= p.bearing_step_deg / 2 + 1e-9
                assert p.t_shore[gy, gx] == bool(policy["t_shore"].values[iy, ix])
    # water the route does not reach (the north-south arm's columns 30, 31 in tile column 3) is gone
    assert src_water[20, 30] and p.avoid[p.grid.cell(X0 + 305.0, Y0 + 205.0)]


def test_reach_records_its_source(policy):
    cut = reach_policy(policy, L_ROUTE, HALF_WIDTH, tile=TILE, drifter="fsn-07")
    assert cut.attrs["reach_of_policy_id"] == policy_id(policy)
    assert json.loads(cut.attrs["reach_tiles"])[0] == "t0001_0000"
    assert cut.attrs["reach_drifter"] == "fsn-07" and cut.attrs["reach_half_width_m"] == HALF_WIDTH


@pytest.mark.parametrize("route, hw, match", [
    ([[X0, Y0]], HALF_WIDTH, "reach.route"),
    ([[X0, Y0], [X0, Y0]], HALF_WIDTH, "reach.route"),
    ("somewhere", HALF_WIDTH, "reach.route"),
    (L_ROUTE, -1.0, "reach.half_width_m"),
    ([[X0 - 5e4, Y0], [X0 - 4e4, Y0]], HALF_WIDTH, "reach.route"),      # outside the grid
    ([[X0 + 5.0, Y0 + 30.0], [X0 + 100.0, Y0 + 30.0]], 5.0, "reach.route"),  # land only
])
def test_bad_reach_names_the_key(policy, route, hw, match):
    with pytest.raises(ValueError, match=match):
        reach_policy(policy, route, hw, tile=TILE)


def test_a_drifter_outside_the_assignment_is_refused(policy, tmp_path):
    src = write_policy(policy, tmp_path / "north-p0.nc")
    with pytest.raises(ValueError, match="fsn-99"):
        pack_reaches([src], {"fsn-99": {"route": L_ROUTE, "half_width_m": HALF_WIDTH}}, {"fsn-07": "north"},
                     signing_key=KEY, version=1, out_dir=tmp_path, expires=EXPIRES, created=CREATED, tile=TILE)


def write_tiled_folder(policy, folder, tile: int):
    """The policy stored as a tiled policy's folder (tasks/solve/tiled_policy.py's layout: one
    file per tile core x map holding catalog.tiled.MAP_VARIABLES, a parent policy.json with the
    grid, cores, tile, attrs and each file's SHA-256), cut by hand from the whole arrays."""
    import hashlib

    import xarray as xr

    from catalog.tiled import MAP_VARIABLES

    ny, nx = policy["avoid"].shape
    water = (~policy["avoid"].values.astype(bool)).astype(np.uint8)
    arrays = {n: policy[n].values for n in ("v_shore", "v_center", "bearing", "t_shore", "t_center", "avoid")}
    arrays["water"] = water
    cores, sums = {}, {}
    for ty in range(-(-ny // tile)):
        for tx in range(-(-nx // tile)):
            iy0, iy1, ix0, ix1 = ty * tile, min(ny, (ty + 1) * tile), tx * tile, min(nx, (tx + 1) * tile)
            tid = f"t{ty:04d}_{tx:04d}"
            cores[tid] = [iy0, iy1, ix0, ix1]
            for m, names in MAP_VARIABLES.items():
                path = folder / m / f"tile_{tid}.nc"
                path.parent.mkdir(parents=True, exist_ok=True)
                xr.Dataset({n: (("y", "x"), arrays[n][iy0:iy1, ix0:ix1]) for n in names}).to_netcdf(path)
                sums.setdefault(m, {})[tid] = hashlib.sha256(path.read_bytes()).hexdigest()
    grid = {k: policy.attrs[k] for k in policy.attrs if k.startswith("grid_")}
    attrs = {k: v for k, v in policy.attrs.items() if not k.startswith("grid_")}
    parent = {"grid": {k: (v.item() if hasattr(v, "item") else v) for k, v in grid.items()}, "cores": cores,
              "tile": tile, "tiles": sorted(cores), "path_variant": policy.attrs["path_variant"],
              "attrs": {k: (v.item() if hasattr(v, "item") else v) for k, v in attrs.items()}, "sha256": sums}
    (folder / "policy.json").write_text(json.dumps(parent, sort_keys=True))
    return folder


def test_a_tiled_policy_folder_is_cut_as_the_whole_policy_is(policy, tmp_path):
    """pack_reaches on a tiled policy's folder: the same reach as the whole policy's (every
    variable bit for bit), read from the reach window's tiles only (a garbled tile elsewhere is
    never opened; one inside is refused by its recorded hash)."""
    from tasks.deploy.reach import folder_reach_policy

    folder = write_tiled_folder(policy, tmp_path / "policies" / "north" / "p0", TILE)
    want = reach_policy(policy, L_ROUTE, HALF_WIDTH, tile=TILE, drifter="fsn-07")
    far = folder / "v_center" / "tile_t0000_0003.nc"  # row 0: below the route's buffer (rows 12..15 and up)
    far.write_bytes(b"not a tile")
    got = folder_reach_policy(folder, L_ROUTE, HALF_WIDTH, drifter="fsn-07")
    assert (got.attrs["grid_x0"], got.attrs["grid_y0"], got.attrs["grid_nx"], got.attrs["grid_ny"]) == \
        (want.attrs["grid_x0"], want.attrs["grid_y0"], want.attrs["grid_nx"], want.attrs["grid_ny"])
    assert (got.attrs["reach_tiles"], got.attrs["reach_window"]) == (want.attrs["reach_tiles"], want.attrs["reach_window"])
    for name in ("v_shore", "v_center", "bearing", "avoid", "t_shore", "t_center"):
        assert np.array_equal(got[name].values, want[name].values, equal_nan=True), name
    packed = pack_reaches([folder], {"fsn-07": {"route": L_ROUTE, "half_width_m": HALF_WIDTH}}, {"fsn-07": "north"},
                          signing_key=KEY, version=3, out_dir=tmp_path / "reach", expires=EXPIRES, created=CREATED)
    p = decode(open(packed["fsn-07"][0].path, "rb").read(), trusted_keys=[KEY.public_key()], now=NOW)
    assert p.header["reach"]["drifter"] == "fsn-07" and int((~p.avoid).sum()) == int((~want["avoid"].values.astype(bool)).sum())
    (folder / "v_shore" / "tile_t0001_0002.nc").write_bytes(b"garbled")  # on the route
    with pytest.raises(ValueError, match="SHA-256"):
        folder_reach_policy(folder, L_ROUTE, HALF_WIDTH)


@pytest.mark.parametrize("reaches, match", [
    ({"fsn-99": {"route": L_ROUTE, "half_width_m": 5}}, r"^reaches\.fsn-99: drifter 'fsn-99' is not in"),
    ({"fsn-01": {"route": [[1, 2]], "half_width_m": 5}}, r"^reaches\.fsn-01\.route needs at least two"),
    ({"fsn-01": {"route": "a lane", "half_width_m": 5}}, r"^reaches\.fsn-01\.route must be a list"),
    ({"fsn-01": {"route": L_ROUTE}}, r"^reaches\.fsn-01\.half_width_m is missing"),
    ({"fsn-01": {"route": L_ROUTE, "half_width_m": 0}}, r"^reaches\.fsn-01\.half_width_m must be a positive"),
    ({"fsn-01": {"route": L_ROUTE, "half_width_m": 5, "tile": 0}}, r"^reaches\.fsn-01\.tile must be"),
    ({"fsn-01": {"route": L_ROUTE, "half_width_m": 5, "width": 3}}, r"^reaches\.fsn-01: unknown key"),
    ([1, 2], r"^reaches must map drifter ids"),
])
def test_a_missions_bad_reach_names_its_key(tmp_path, reaches, match):
    import yaml

    from tasks.mission import load_mission

    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump({"name": "r", "assignments": {"north": ["fsn-01", "fsn-02"]}, "reaches": reaches}))
    with pytest.raises(ValueError, match=match) as e:
        load_mission(str(path))
    assert "\n" not in str(e.value)


def test_a_missions_reaches_are_read_and_recorded(tmp_path):
    import yaml

    from tasks.mission import load_mission

    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump({"name": "r", "assignments": {"north": ["fsn-01", "fsn-02"]},
                                    "reaches": {"fsn-01": {"route": [[1, 2], [3, 4]], "half_width_m": 40}}}))
    m = load_mission(str(path))
    assert m.reaches == {"fsn-01": {"route": [[1.0, 2.0], [3.0, 4.0]], "half_width_m": 40.0}}
    assert json.loads(m.to_json({}))["reaches"] == m.reaches
    plain = load_mission("walnut-grove-split")
    assert plain.reaches == {} and "reaches" not in json.loads(plain.to_json({}))


def test_a_reach_along_the_lane(policy, tmp_path):
    """``route: lane``: the drifter's variant's centre lane (the policy's t_center: row 47,
    columns 30..37, x from 305 to 375 m), 12 m each side -> tile row 5 (rows 40..47), tile
    columns 3 and 4 (x in [293, 387] m meets columns 24..39)."""
    from tasks.mission import parse_reaches

    r = parse_reaches({"fsn-07": {"route": "lane", "half_width_m": 12}}, {"fsn-07": "north"})
    assert r == {"fsn-07": {"route": "lane", "half_width_m": 12.0}}
    src = write_policy(policy, tmp_path / "north-p0.nc")
    (f,) = pack_reaches([src], r, {"fsn-07": "north"}, signing_key=KEY, version=1, out_dir=tmp_path / "reach",
                        expires=EXPIRES, created=CREATED, tile=TILE)["fsn-07"]
    p = decode(open(f.path, "rb").read(), trusted_keys=[KEY.public_key()], now=NOW)
    assert (p.grid.x0, p.grid.y0, p.grid.nx, p.grid.ny) == (X0 + 240.0, Y0 + 400.0, 16, 8)
    water = ~policy["avoid"].values.astype(bool)
    assert np.array_equal(~p.avoid, water[40:48, 24:40])


def test_a_lane_from_mid_lane_is_followed_one_way():
    """A straight lane (row 20, columns 0..99, 10 m cells): from its middle (x = 505 m) the lane
    runs both ways, so the route needs ``toward``; with it, the route runs from the start that
    way for length_m, x monotone and y on the row (the exact line); from an end no way is
    needed. A fork (a branch leaving the row at column 70 north-east): toward picks the branch."""
    lane = np.zeros((60, 100), dtype=bool)
    lane[20, :] = True
    grid = Grid(x0=0.0, y0=0.0, dx=10.0, dy=10.0, nx=100, ny=60, crs="EPSG:32610")
    with pytest.raises(LaneParts, match="parts 1 step"):
        lane_route(lane, grid, 300.0, (505.0, 205.0))
    for way, sign in (((990.0, 205.0), 1), ((0.0, 205.0), -1)):
        pts = np.array(lane_route(lane, grid, 300.0, (505.0, 205.0), way))
        assert np.allclose(pts[:, 1], 205.0)
        assert sign * np.diff(pts[:, 0]).min() > 0
        assert pts[0, 0] == pytest.approx(505.0) and pts[-1, 0] == pytest.approx(505.0 + sign * 300.0)
    assert lane_route(lane, grid, 300.0, (5.0, 205.0)) == lane_route(lane, grid, 300.0, (5.0, 205.0), (990.0, 205.0))
    for k in range(1, 30):                                 # the branch: (20 + k, 70 + k)
        lane[20 + k, 70 + k] = True
    east = np.array(lane_route(lane, grid, 250.0, (505.0, 205.0), (990.0, 205.0)))
    north = np.array(lane_route(lane, grid, 250.0, (505.0, 205.0), (990.0, 500.0)))
    assert east[-1] == pytest.approx((755.0, 205.0), abs=1.5)  # on the row: 250 m east (the fork's step: +0.8 m)
    assert north[-1, 1] > 205.0 + 20.0 and north[-1, 0] < 755.0  # up the branch
