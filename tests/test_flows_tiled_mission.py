"""``driftnav mission`` end to end on a tiled region: delta_north (its ``policy.tiles`` 128/72)
at 40 m cells (4 tiles), one clock window, one path variant (sacramento), two drifters each with
a reach in a different tile, today, with a real gateway (loopback HTTP, SQLite).

Truths: the tiles assembled whole (tasks.solve.tiled.assemble) for V; a reach's tiles worked out
here from the route by shapely's distance to each core's box (not the buffer the code
intersects) and the tile files' water; the signed files verified with the public key
(hardware.policy_file.decode); the catalog's own records."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from fleet_support import Gateway, operator_env, public_pem
from shapely.geometry import LineString, box

from catalog import Catalog
from flows.cli import main
from flows.deploy_steps import today_in
from hardware.policy_file import decode
from tasks.ingest.region import RegionConfig, default_region_path
from tasks.solve.tiled import assemble
from tasks.solve.tiled_policy import read_tiled_map
from tasks.solve.tiles import TileIndex
from tasks.solve.tiles_files import read_tile

NETWORK = default_region_path().parent / "delta_north.yaml"
VARIANT = "sacramento"
HALF = 60.0
REACHES = {  # metres, EPSG:32610: up the Sacramento from Rio Vista; its stretch to the east edge
    "fsn-01": [[615020.0, 4222200.0], [615100.0, 4223060.0], [615220.0, 4223700.0]],
    "fsn-02": [[619300.0, 4225700.0], [619940.0, 4225500.0]],
}


def mission_file(folder: Path, reaches: dict, date: str) -> Path:
    path = folder / "m.yaml"
    path.write_text(yaml.safe_dump({"name": "rio_vista", "region": str(NETWORK), "date": date,
                                    "assignments": {VARIANT: list(reaches)},
                                    "reaches": {d: {"route": r, "half_width_m": HALF} for d, r in reaches.items()}}))
    return path


@pytest.mark.usefixtures("prefect_harness")
def test_a_mission_on_a_tiled_region_sends_each_drifter_its_reach(tmp_path, monkeypatch, capfd):
    today = today_in(RegionConfig.load(NETWORK).timezone)
    gw = Gateway("sqlite", tmp_path / "gw")
    try:
        for d in REACHES:
            gw.add(d)
        operator_env(monkeypatch, gw, tmp_path)
        ws = tmp_path / "ws"
        capfd.readouterr()
        code = main(["mission", str(mission_file(tmp_path, REACHES, today)), "--resolution", "40",
                     "--clock-windows", "1", "--workers", "1", "--workspace", str(ws)])
        out, err = capfd.readouterr()
        assert code == 0, err[-3000:]
        with gw.client() as c:
            (s,) = c.get("/v1/policy-sets").json()
        assert s["reaches"] == {"fsn-01": 1, "fsn-02": 1} and s["files"] == 2   # reach files only: no whole network
        assert re.search(rf"^deployed: set={s['id']} files=2 drifters=2 reach_files=2$", out, re.M), out[-2000:]

        base = ws / "work" / "delta_north" / today / "tiled"
        index = TileIndex.read(base / "tiles")
        g = index.grid
        assert g.dx == 40.0 and len(index.tiles) == 4
        (phase,) = [p.name for p in (base / "policies" / VARIANT).iterdir()]
        whole = {m: assemble(index, read_tiled_map(base / "policies", VARIANT, phase, m)) for m in ("v_shore", "v_center")}
        water = assemble(index, {t: read_tile(base / "tiles", t, [f"avoid_{VARIANT}"])[f"avoid_{VARIANT}"]
                                 [tl.core_in_window].astype(float) for t, tl in index.tiles.items()}) == 0.0

        cat = Catalog(str(ws / "catalog"))
        (pid,) = cat.search(kind="tiled_policy")["id"]
        files = cat.search(kind="policy_file")
        assert len(files) == 2
        for fid in files["id"]:                     # each signed file derives from the tiled policy
            parents = cat.lineage(fid)
            assert list(parents[parents["depth"] == 1]["id"]) == [pid]
        (mid,) = cat.search(kind="mission")["id"]
        assert pid in set(cat.lineage(mid)["id"])
        record = json.loads((ws / "work" / "delta_north" / today / "missions" / "rio_vista.json").read_text())
        assert record["assignment"] == {d: VARIANT for d in REACHES} and set(record["reaches"]) == set(REACHES)

        tiles_of = {}
        for d, route in REACHES.items():
            (path,) = (base.parent / "deploy" / d).glob("*.dnp")
            p = decode(path.read_bytes(), trusted_keys=[public_pem()], region_id="delta_north")
            assert p.header["reach"]["drifter"] == d
            line = LineString(route)
            want = sorted(t for t, tl in index.tiles.items()
                          if line.distance(box(g.x0 + tl.core[2] * g.dx, g.y0 + tl.core[0] * g.dy,
                                               g.x0 + tl.core[3] * g.dx, g.y0 + tl.core[1] * g.dy)) < HALF
                          and water[tl.core[0]:tl.core[1], tl.core[2]:tl.core[3]].any())
            kept = np.zeros(g.shape, bool)
            for t in want:
                cy0, cy1, cx0, cx1 = index.tiles[t].core
                kept[cy0:cy1, cx0:cx1] = True
            iy = np.round((p.grid.y0 - g.y0) / g.dy).astype(int)
            ix = np.round((p.grid.x0 - g.x0) / g.dx).astype(int)
            cell = (slice(iy, iy + p.grid.ny), slice(ix, ix + p.grid.nx))
            inside = (kept & water)[cell]
            assert not (kept & water)[~np.pad(np.ones((p.grid.ny, p.grid.nx), bool),
                                               ((iy, g.ny - iy - p.grid.ny), (ix, g.nx - ix - p.grid.nx)))].any()
            assert np.array_equal(~p.avoid, inside) and inside.sum() > 20     # the reach's tiles only
            for name in ("v_shore", "v_center"):
                ref, got = whole[name][cell], getattr(p, name)
                assert np.array_equal(np.isinf(got[inside]), np.isinf(ref[inside])), name
                fin = inside & np.isfinite(ref)
                assert np.max(np.abs(got[fin] - ref[fin])) <= p.v_step_s / 2 + 1e-9, name  # the stored V, quantised
                assert np.isnan(got[~inside]).all(), name
            tiles_of[d] = want
        assert tiles_of["fsn-01"] != tiles_of["fsn-02"] and all(len(t) < len(index.tiles) for t in tiles_of.values())
    finally:
        gw.stop()


def test_a_bad_reach_is_refused_before_anything_is_solved(tmp_path, capfd):
    """A route that leaves the region's box: one line naming the key, exit 2, nothing solved."""
    today = today_in(RegionConfig.load(NETWORK).timezone)
    bad = {"fsn-01": [[600000.0, 4222200.0], [601000.0, 4222200.0]]}
    capfd.readouterr()
    code = main(["mission", str(mission_file(tmp_path, bad, today)), "--resolution", "40", "--clock-windows", "1",
                 "--workspace", str(tmp_path / "ws")])
    out, err = capfd.readouterr()
    assert code == 2
    (line,) = [ln for ln in err.splitlines() if "reaches.fsn-01.route" in ln]
    assert "region" in line and not (tmp_path / "ws" / "work").exists()
