"""Per-drifter reach files through the real fleet link: deploy (tasks.deploy.publish) of the
embedded region's 20 m policies with a reach for fsn-01 and none for fsn-02 (both on ``west``),
a real gateway on 127.0.0.1 (SQLite and PostgreSQL), a TUF repository, and both drifters' agents.

Truths: the reach's tiles are worked out here from the route by shapely's distance to each
16-cell tile's box (not the buffer the code intersects); the reach file's V and bearing are the
whole file's, bit for bit, at the same world cells, NaN beyond; each agent installs exactly the
files the signed targets list for it (its reach files, or the whole files); a drifter handed
another drifter's reach file (a lying gateway) refuses it from the file's own signed header."""

from __future__ import annotations

import hashlib
import json
from datetime import datetime, timedelta

import httpx
import numpy as np
import pytest
from shapely.geometry import LineString, box

import hw_support
from fleet_support import T0, Gateway, public_pem, signing_key
from hardware.agent import Agent, AgentConfig
from hardware.controller import Controller
from hardware.geodesy import from_utm, utm_zone
from hardware.gps import GpsFix
from hardware.policy_file import decode
from tasks.deploy.publish import deploy
from tasks.deploy.target import GatewayTarget
from tasks.solve.policy import read_policy

TILE = 16
X0, Y0, D = 628900.0, 4232300.0, 20.0  # the embedded region's 20 m grid (asserted below)
# along the east-west channel (rows ~48..58 of [iy, ix]): tile row 3, tile columns 0..2
ROUTE = [[X0 + 2.5 * D, Y0 + 50.5 * D], [X0 + 40.5 * D, Y0 + 56.5 * D]]
HALF_WIDTH = 30.0
ASSIGN = {"fsn-01": "west", "fsn-02": "west"}


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def fleet(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp(f"reach-{request.param}")
    gw = Gateway(request.param, tmp / "gw")
    for d in ASSIGN:
        gw.add(d)
    paths = hw_support.policy_paths("west")
    res = deploy(paths, date=hw_support.DATE, out_dir=tmp / "deploy", target=GatewayTarget(gw.url, gw.operator),
                 signing_key=signing_key(), mission="reach", assignment=ASSIGN, published=T0 - timedelta(hours=1),
                 repo=tmp / "tuf", reaches={"fsn-01": {"route": ROUTE, "half_width_m": HALF_WIDTH, "tile": TILE}})
    yield {"gw": gw, "res": res, "tmp": tmp, "paths": paths}
    gw.stop()


def agent(fleet, drifter, state, *, enrolled=True, link=None) -> Agent:
    gw = fleet["gw"]
    if enrolled:
        (state / "trusted").mkdir(parents=True, exist_ok=True)
        (state / "trusted" / "root.json").write_bytes((fleet["tmp"] / "tuf" / "1.root.json").read_bytes())
    cfg = AgentConfig(gateway=gw.url, drifter=drifter, token=gw.tokens[drifter], state_dir=state,
                      trusted_keys=[public_pem()], region_id="walnut_grove", durable=False)
    return Agent(cfg, transport=link, clock=gw.clock)


def live(files) -> list[str]:
    """The hashes of the files whose window has not ended at T0 (the agents' clock)."""
    return sorted(f["sha256"] for f in files if datetime.fromisoformat(f["valid_to"].replace("Z", "+00:00")) > T0)


def test_the_set_holds_the_reach_files_of_fsn01_only(fleet):
    res, gw = fleet["res"], fleet["gw"]
    whole, cut = res["files"], res["reach_files"]
    assert len(whole) == len(cut) == len(fleet["paths"]) and {f["drifter"] for f in cut} == {"fsn-01"}
    assert res["set"]["files"] == 2 * len(whole) and res["set"]["reaches"] == {"fsn-01": len(cut)}
    with gw.client() as c:  # the operator's view of the set
        (s,) = c.get("/v1/policy-sets").json()
    assert s["reaches"] == {"fsn-01": len(cut)} and s["drifters"] == 2
    with gw.client() as c:  # the fleet page's map draws the whole files (the reach files are cuts of them)
        layers = c.get("/v1/fleet/regions").json()["layers"]
    assert sorted(x["sha256"] for x in layers) == sorted(f["sha256"] for f in whole if f["phase"] == "p00")
    with gw.client(gw.tokens["fsn-01"]) as c:
        m = c.get("/v1/drifters/fsn-01/manifest").json()
    assert sorted(f["sha256"] for f in m["now"]["files"]) == sorted(f["sha256"] for f in cut)
    with gw.client(gw.tokens["fsn-02"]) as c:
        m = c.get("/v1/drifters/fsn-02/manifest").json()
        assert sorted(f["sha256"] for f in m["now"]["files"]) == sorted(f["sha256"] for f in whole)
        assert c.get(f"/v1/blobs/{cut[0]['sha256']}").status_code == 403  # another drifter's reach file
        assert c.get(f"/v1/blobs/{whole[0]['sha256']}").status_code == 200


def test_each_agent_installs_its_own_files_and_the_reach_is_the_whole_policy_cut(fleet, tmp_path):
    res = fleet["res"]
    a1, a2 = agent(fleet, "fsn-01", tmp_path / "a1"), agent(fleet, "fsn-02", tmp_path / "a2")
    r1, r2 = a1.sync_policies(), a2.sync_policies()
    assert r1.status == r2.status == "installed", (r1, r2)
    assert sorted(r1.installed) == live(res["reach_files"]) and sorted(r2.installed) == live(res["files"])

    src = read_policy(fleet["paths"][0])
    assert (float(src.attrs["grid_x0"]), float(src.attrs["grid_y0"]), float(src.attrs["grid_dx"])) == (X0, Y0, D)
    ny, nx = int(src.attrs["grid_ny"]), int(src.attrs["grid_nx"])
    water = ~src["avoid"].values.astype(bool)
    line = LineString(ROUTE)
    kept = np.zeros((ny, nx), bool)
    for ty in range(-(-ny // TILE)):
        for tx in range(-(-nx // TILE)):
            sl = np.s_[ty * TILE:(ty + 1) * TILE, tx * TILE:(tx + 1) * TILE]
            core = box(X0 + tx * TILE * D, Y0 + ty * TILE * D, X0 + min(nx, (tx + 1) * TILE) * D,
                       Y0 + min(ny, (ty + 1) * TILE) * D)
            if line.distance(core) <= HALF_WIDTH and water[sl].any():
                kept[sl] = True
    assert 0 < (kept & water).sum() < water.sum() // 3  # a real cut: a few tiles of the region's water
    mine = {p.tide_phase: p for p in a1.load_policies(T0)}
    theirs = {p.tide_phase: p for p in a2.load_policies(T0)}
    assert mine.keys() == theirs.keys() and mine
    for phase, p in mine.items():
        q = theirs[phase]
        assert p.header["reach"]["drifter"] == "fsn-01" and "reach" not in q.header
        oy, ox = round((p.grid.y0 - Y0) / D), round((p.grid.x0 - X0) / D)
        cell = np.s_[oy:oy + p.grid.ny, ox:ox + p.grid.nx]
        stored = ~p.avoid
        assert np.array_equal(stored, (kept & water)[cell])
        beyond = kept & water
        beyond[cell] = False
        assert not beyond.any()  # the file's window holds the whole reach
        for name in ("v_shore", "v_center", "bearing"):
            got, want = getattr(p, name), getattr(q, name)[cell]
            assert np.array_equal(got[stored], want[stored], equal_nan=True), (phase, name)  # bit for bit
            assert np.isnan(got[~stored]).all(), (phase, name)

    # the reach policy flies: inside the reach the same command as the whole policy, beyond it a failsafe
    def fly(policies, x, y):
        lat, lon = from_utm(x, y, utm_zone(32610))
        return Controller(policies).step(GpsFix(t=T0, lat=lat, lon=lon, fix=1, sats=9, hdop=0.9), 0.0)

    iy, ix = 52, 20  # water, mid-reach
    assert water[iy, ix] and kept[iy, ix]
    x, y = X0 + (ix + 0.5) * D, Y0 + (iy + 0.5) * D
    inside = fly(a1.load_policies(T0), x, y)
    assert inside == fly(a2.load_policies(T0), x, y) and inside.mode != "failsafe"
    jy, jx = 100, int(np.flatnonzero(water[100])[0])  # water far down the channel, beyond the reach
    x, y = X0 + (jx + 0.5) * D, Y0 + (jy + 0.5) * D
    assert fly(a1.load_policies(T0), x, y).mode == "failsafe"
    assert fly(a2.load_policies(T0), x, y).mode != "failsafe"


class Lying(httpx.BaseTransport):
    """A gateway that answers fsn-02's manifest with fsn-01's and serves fsn-01's reach files."""

    def __init__(self, swap: dict):
        self.inner, self.swap = httpx.HTTPTransport(), swap

    def handle_request(self, request):
        fake = self.swap.get(request.url.path)
        if fake is None:
            return self.inner.handle_request(request)
        return httpx.Response(200, content=fake, request=request)


def test_another_drifters_reach_file_is_refused(fleet, tmp_path):
    gw, cut = fleet["gw"], fleet["res"]["reach_files"]
    with gw.client(gw.tokens["fsn-01"]) as c:
        m = c.get("/v1/drifters/fsn-01/manifest").json()
    m["drifter"] = "fsn-02"
    swap = {"/v1/drifters/fsn-02/manifest": json.dumps(m).encode()}
    for f in cut:
        data = open(f["path"], "rb").read()
        assert hashlib.sha256(data).hexdigest() == f["sha256"]
        swap[f"/v1/blobs/{f['sha256']}"] = data
    a = agent(fleet, "fsn-02", tmp_path, enrolled=False, link=Lying(swap))  # trusts the file signatures only
    res = a.sync_policies()
    assert res.status == "rejected" and res.installed == []
    assert set(res.rejected) == {f["sha256"] for f in m["now"]["files"]}
    assert all(r.startswith("reach: the file is drifter fsn-01's reach") for r in res.rejected.values())


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_migration_0003_keeps_the_files_published_before_as_whole_files(backend, tmp_path):
    """A 0002 database with a published file: after ``upgrade head`` the file is a whole file
    (drifter NULL) and the schema is the models'; ``downgrade 0002`` drops the column again."""
    from alembic import command
    from sqlalchemy import inspect, text

    from fleet_support import database_url
    from hardware.gateway.db import alembic_config, make_engine

    engine = make_engine(database_url(backend, tmp_path))
    cfg = alembic_config(engine)
    command.upgrade(cfg, "0002")
    t = "2026-06-03 12:00:00"
    with engine.begin() as c:
        c.execute(text("INSERT INTO blobs (sha256, size, data, created) VALUES (:s, 1, :d, :t)"),
                  {"s": "a" * 64, "d": b"x", "t": t})
        c.execute(text("INSERT INTO policy_sets (name, valid_from, valid_to, created, published_by) "
                       "VALUES ('old', :t, :t, :t, 'ops')"), {"t": t})
        set_id = c.execute(text("SELECT id FROM policy_sets")).scalar_one()
        c.execute(text("INSERT INTO policy_set_files (set_id, variant, phase, sha256, size, policy_id, policy_version, "
                       "valid_from, valid_to, expires) VALUES (:i, 'west', 'p0', :s, 1, 'p', 1, :t, :t, :t)"),
                  {"i": set_id, "s": "a" * 64, "t": t})
    command.upgrade(cfg, "head")
    with engine.connect() as c:
        assert c.execute(text("SELECT variant, drifter FROM policy_set_files")).all() == [("west", None)]
    command.downgrade(cfg, "0002")
    assert "drifter" not in {col["name"] for col in inspect(engine).get_columns("policy_set_files")}
    engine.dispose()


def test_a_tiled_policy_is_deployed_as_reach_files_only(fleet, tmp_path):
    """The same policy (phase p00) as a tiled policy's folder: a drifter of its variant without a
    reach is refused (one line naming its reaches key); with reaches for both, the set holds their
    reach files and no whole file, and fsn-01 installs its own, equal to the reach cut from the
    whole policy file, bit for bit."""
    from tests.test_deploy_reach import write_tiled_folder

    gw = fleet["gw"]
    if "fsn-03" not in gw.tokens:
        gw.add("fsn-03")
    folder = write_tiled_folder(read_policy(fleet["paths"][0]), tmp_path / "policies" / "west" / "p00", TILE)
    kw = dict(date=hw_support.DATE, out_dir=tmp_path / "deploy", target=GatewayTarget(gw.url, gw.operator),
              signing_key=signing_key(), mission="tiled", published=T0 - timedelta(hours=1),
              repo=fleet["tmp"] / "tuf", assignment={"fsn-01": "west", "fsn-03": "west"})
    r1 = {"route": ROUTE, "half_width_m": HALF_WIDTH}
    with pytest.raises(ValueError, match=r"^reaches\.fsn-03: drifter fsn-03 takes the tiled variant 'west'"):
        deploy([folder], reaches={"fsn-01": r1}, **kw)
    r3 = {"route": [[X0 + 45.5 * D, Y0 + 120.5 * D], [X0 + 60.5 * D, Y0 + 140.5 * D]], "half_width_m": HALF_WIDTH}
    res = deploy([folder], reaches={"fsn-01": r1, "fsn-03": r3}, **kw)
    assert res["files"] == [] and res["sources"] == [["west", "p00"]]
    assert res["set"]["reaches"] == {"fsn-01": 1, "fsn-03": 1} and res["set"]["files"] == 2
    a = agent(fleet, "fsn-01", tmp_path / "a1")
    got = a.sync_policies()
    assert got.status == "installed" and got.installed == [f["sha256"] for f in res["reach_files"]
                                                            if f["drifter"] == "fsn-01"]
    (p,) = a.load_policies(T0)
    (want,) = [f for f in fleet["res"]["reach_files"] if f["phase"] == "p00"]  # cut from the whole .nc
    q = decode(open(want["path"], "rb").read(), trusted_keys=[public_pem()], now=T0)
    assert p.grid == q.grid and np.array_equal(p.avoid, q.avoid)
    for name in ("v_shore", "v_center", "bearing"):
        assert np.array_equal(getattr(p, name), getattr(q, name), equal_nan=True), name
