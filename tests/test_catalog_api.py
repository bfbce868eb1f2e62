"""Catalog API: every kind, queries against a brute-force oracle, lineage, idempotence, corruption."""

from __future__ import annotations

import datetime as dt
import json
import random

import numpy as np
import pandas as pd
import pytest
import xarray as xr

import catalog
from catalog import KINDS, Catalog, CorruptArtifactError, UnknownAssetError
from tasks.grid import Grid

UTC = dt.timezone.utc
CRS = "EPSG:32610"
BOX = (620000.0, 4230000.0, 630000.0, 4240000.0)  # metres, UTM 10N, Walnut Grove


def t(day, hour=0, minute=0):
    return dt.datetime(2026, 6, day, hour, minute, tzinfo=UTC)


def write_nc(path, value: float, name="u") -> str:
    g = Grid(CRS, BOX[0], BOX[1], 1000.0, 1000.0, 4, 3)
    ds = xr.Dataset({name: (("y", "x"), np.full(g.shape, value))}, coords=g.coords(), attrs=g.to_attrs())
    ds.to_netcdf(path)
    return str(path)


@pytest.fixture()
def cat(tmp_path):
    return Catalog(tmp_path / "store")


def test_register_and_find_every_kind(cat, tmp_path):
    """All kinds registered in one batch (one transaction), then found one by one."""
    ids = {}
    with cat.batch() as batch:
        _register_every_kind(batch, tmp_path, ids)
    _check_every_kind(cat, ids)
    p = tmp_path / "deployment.json"
    with pytest.raises(ValueError, match="unknown asset kind 'tracks'.*forecast.*figure"):
        cat.register(p, "tracks")
    with pytest.raises(ValueError, match="unknown asset kind"):
        cat.search(kind="tracks")


def _register_every_kind(cat, tmp_path, ids):
    for i, kind in enumerate(KINDS):
        if kind in ("forecast", "regrid", "mask", "policy", "analysis"):
            p = write_nc(tmp_path / f"{kind}.nc", float(i))
        elif kind in ("fixes", "velocities", "log_chunk"):
            p = tmp_path / f"{kind}.parquet"
            pd.DataFrame({"a": [i, i + 1]}).to_parquet(p)
        elif kind == "figure":
            p = tmp_path / "fig.svg"
            p.write_text(f"<svg xmlns='http://www.w3.org/2000/svg'><text>{i}</text></svg>")
        elif kind == "policy_file":
            p = tmp_path / "policy.dnp"
            p.write_bytes(bytes([i]) * 64)
        else:
            p = tmp_path / f"{kind}.json"
            p.write_text(json.dumps({"kind": kind, "i": i}))
        ids[kind] = cat.register(p, kind, region="walnut_grove", crs=CRS, bbox=BOX, time_start=t(3, i))


def _check_every_kind(cat, ids):
    assert len(set(ids.values())) == len(KINDS)
    for kind, aid in ids.items():
        found = cat.search(kind=kind)
        assert found["id"].tolist() == [aid]
        assert aid.startswith(kind + ":")
        assert found["time_start"].iloc[0] == pd.Timestamp(t(3, KINDS.index(kind)))
    assert len(cat.search()) == len(KINDS)
    assert isinstance(cat.open(ids["forecast"]), xr.Dataset)
    assert float(cat.open(ids["regrid"])["u"].mean()) == KINDS.index("regrid")
    assert cat.open(ids["deployment"]) == {"kind": "deployment", "i": KINDS.index("deployment")}
    assert cat.open(ids["fixes"])["a"].tolist() == [8, 9]
    assert cat.open(ids["policy_file"]) == bytes([KINDS.index("policy_file")]) * 64


def test_lonlat_bbox_is_computed_with_pyproj(cat, tmp_path):
    from pyproj import Transformer

    aid = cat.register(write_nc(tmp_path / "f.nc", 1.0), "forecast", crs="epsg:32610", bbox=BOX)
    row = cat.get(aid)
    tr = Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
    xs = np.linspace(BOX[0], BOX[2], 50)
    ys = np.linspace(BOX[1], BOX[3], 50)
    X, Y = np.meshgrid(xs, ys)
    lon, lat = tr.transform(X.ravel(), Y.ravel())
    assert row["crs"] == "EPSG:32610"
    assert row["lon_min"] == pytest.approx(lon.min(), abs=1e-6) and row["lon_max"] == pytest.approx(lon.max(), abs=1e-6)
    assert row["lat_min"] == pytest.approx(lat.min(), abs=1e-6) and row["lat_max"] == pytest.approx(lat.max(), abs=1e-6)
    assert 38.1 < row["lat_min"] < row["lat_max"] < 38.4 and -121.7 < row["lon_min"] < row["lon_max"] < -121.4


def test_queries_match_a_brute_force_filter(cat):
    rng = random.Random(4)
    truth = []
    with cat.batch() as b:
        for i in range(120):
            x0, y0 = BOX[0] + rng.uniform(0, 9000), BOX[1] + rng.uniform(0, 9000)
            w, h = rng.uniform(10, 1500), rng.uniform(10, 1500)
            start = t(1) + dt.timedelta(minutes=rng.randrange(0, 10 * 24 * 60))
            end = start + dt.timedelta(minutes=rng.choice([0, 30, 600, 3000]))
            kind = rng.choice(["deployment", "log_chunk", "policy"])
            drifter = str(rng.randrange(10, 20))
            aid = b.register_bytes({"i": i}, kind, crs=CRS, bbox=(x0, y0, x0 + w, y0 + h),
                                   time_start=start, time_end=end, drifter=drifter, region="walnut_grove")
            truth.append(dict(id=aid, kind=kind, x0=x0, y0=y0, x1=x0 + w, y1=y0 + h, s=start, e=end, drifter=drifter))
    truth = pd.DataFrame(truth)
    for _ in range(25):
        qx, qy = BOX[0] + rng.uniform(0, 8000), BOX[1] + rng.uniform(0, 8000)
        q = (qx, qy, qx + rng.uniform(100, 3000), qy + rng.uniform(100, 3000))
        qs = t(1) + dt.timedelta(hours=rng.randrange(0, 240))
        qe = qs + dt.timedelta(hours=rng.choice([0, 6, 48]))
        kind = rng.choice([None, "deployment", "policy"])
        drifter = rng.choice([None, "12", 15])
        got = cat.search(kind=kind, time=(qs, qe), bbox=q, bbox_crs="native", drifter=drifter)
        m = (truth.x0 <= q[2]) & (truth.x1 >= q[0]) & (truth.y0 <= q[3]) & (truth.y1 >= q[1])
        m &= (truth.s <= qe) & (truth.e >= qs)
        if kind:
            m &= truth.kind == kind
        if drifter is not None:
            m &= truth.drifter == str(drifter)
        assert sorted(got["id"]) == sorted(truth.loc[m, "id"])
    # one day, one instant, lon/lat box
    day = cat.search(time=dt.date(2026, 6, 3))
    lo, hi = pd.Timestamp(t(3)), pd.Timestamp(t(4)) - pd.Timedelta(microseconds=1)
    assert sorted(day["id"]) == sorted(truth.loc[(truth.s <= hi) & (truth.e >= lo), "id"])
    inst = pd.Timestamp(t(5, 12))
    assert sorted(cat.search(time=t(5, 12))["id"]) == sorted(truth.loc[(truth.s <= inst) & (truth.e >= inst), "id"])
    allbox = cat.search(bbox=(-122, 38, -121, 39), bbox_crs="lonlat")
    assert len(allbox) == len(truth)
    assert len(cat.search(bbox=(-100, 10, -99, 11), bbox_crs="lonlat")) == 0
    assert len(cat.search(limit=7)) == 7


def test_bad_arguments_raise_clear_errors(cat, tmp_path):
    p = write_nc(tmp_path / "f.nc", 1.0)
    with pytest.raises(ValueError, match="naive"):
        cat.register(p, "forecast", time_start=dt.datetime(2026, 6, 3))
    with pytest.raises(ValueError, match="crs"):
        cat.register(p, "forecast", bbox=BOX)
    with pytest.raises(ValueError, match="xmin <= xmax"):
        cat.register(p, "forecast", crs=CRS, bbox=(1, 0, 0, 1))
    with pytest.raises(ValueError, match="before"):
        cat.register(p, "forecast", time_start=t(4), time_end=t(3))
    with pytest.raises(ValueError, match="unregistered"):
        cat.register(p, "forecast", derived_from=["mask:0000000000000000"])
    with pytest.raises(ValueError, match="not an existing file"):
        cat.register(tmp_path / "nope.nc", "forecast")
    with pytest.raises(ValueError, match="bbox_crs"):
        cat.search(bbox=BOX, bbox_crs="utm")
    with pytest.raises(ValueError, match="naive"):
        cat.search(time=dt.datetime(2026, 6, 3))
    with pytest.raises(UnknownAssetError):
        cat.open("forecast:ffffffffffffffff")
    assert len(cat.search()) == 0  # failed registrations left nothing behind


def build_chain(cat, tmp_path):
    """forecast -> regrid; GIS layers -> mask; (regrid, mask) -> policy -> policy_file ->
    deployment of drifter 17 (3 June) plus decoys; returns the ids."""
    run = "daily-2026-06-02"
    ids = {}
    ids["forecast"] = cat.register(write_nc(tmp_path / "fc.nc", 0.3), "forecast", region="walnut_grove", crs=CRS,
                                   bbox=BOX, time_start=t(3), time_end=t(4), flow_run_id=run)
    ids["regrid"] = cat.register(write_nc(tmp_path / "rg.nc", 0.31), "regrid", region="walnut_grove", crs=CRS, bbox=BOX,
                                 time_start=t(3), time_end=t(4), flow_run_id=run, code_version="0.1.0",
                                 derived_from=[(ids["forecast"], "regridded")])
    layers = tmp_path / "layers.geojson"
    layers.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "R1"},
         "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 0]]]}}]}))
    ids["layers"] = cat.register(layers, "mask", region="walnut_grove", properties={"role": "gis_layers"})
    ids["mask"] = cat.register(write_nc(tmp_path / "mask.nc", 1.0, "mask_R1"), "mask", region="walnut_grove", crs=CRS,
                               bbox=BOX, flow_run_id=run, derived_from={ids["layers"]: "rasterized"})
    ids["policy"] = cat.register(write_nc(tmp_path / "pol.nc", 7.0, "v_shore"), "policy", region="walnut_grove",
                                 crs=CRS, bbox=BOX, time_start=t(3, 10), time_end=t(3, 16), tide_phase="ebb-1",
                                 path_variant="west", flow_run_id=run,
                                 derived_from=[(ids["regrid"], "flow"), (ids["mask"], "masks")])
    pf = tmp_path / "pol.dnp"
    pf.write_bytes(b"DNP1" + bytes(range(64)))
    ids["policy_file"] = cat.register(pf, "policy_file", region="walnut_grove", tide_phase="ebb-1",
                                      time_start=t(3, 10), time_end=t(3, 16), derived_from=[(ids["policy"], "encoded")])
    ids["deployment"] = cat.register_bytes({"drifter": "17", "policy": ids["policy_file"]}, "deployment",
                                           drifter=17, time_start=t(3, 9), time_end=t(3, 18),
                                           derived_from=[(ids["policy_file"], "loaded")])
    ids["decoy_18"] = cat.register_bytes({"drifter": "18"}, "deployment", drifter=18, time_start=t(3, 9), time_end=t(3, 18),
                                         derived_from=[(ids["policy_file"], "loaded")])
    ids["decoy_day"] = cat.register_bytes({"drifter": "17", "day": 4}, "deployment", drifter="17",
                                          time_start=t(4, 9), time_end=t(4, 18))
    return ids


def test_which_policies_were_on_drifter_17_on_3_june_and_what_built_them(cat, tmp_path):
    ids = build_chain(cat, tmp_path)
    deps = cat.search(kind="deployment", drifter=17, time=dt.date(2026, 6, 3))
    assert deps["id"].tolist() == [ids["deployment"]]
    lin = cat.lineage(ids["deployment"])
    by_id = lin.set_index("id")
    assert set(lin["id"]) == {ids[k] for k in ("policy_file", "policy", "regrid", "mask", "forecast", "layers")}
    assert by_id.loc[ids["policy_file"], "depth"] == 1
    assert by_id.loc[ids["policy"], "depth"] == 2
    assert by_id.loc[ids["regrid"], "depth"] == 3 and by_id.loc[ids["mask"], "depth"] == 3
    assert by_id.loc[ids["forecast"], "depth"] == 4 and by_id.loc[ids["layers"], "depth"] == 4
    assert by_id.loc[ids["forecast"], "relation"] == "regridded"
    assert by_id.loc[ids["layers"], "relation"] == "rasterized"
    assert by_id.loc[ids["regrid"], "flow_run_id"] == "daily-2026-06-02"
    policies = lin[lin["kind"] == "policy"]
    assert policies["tide_phase"].tolist() == ["ebb-1"] and policies["path_variant"].tolist() == ["west"]
    # descendants: the forecast fed both deployments of 3 June
    down = cat.lineage(ids["forecast"], descendants=True)
    assert set(down.loc[down["direction"] == "descendant", "id"]) == {
        ids[k] for k in ("regrid", "policy", "policy_file", "deployment", "decoy_18")}
    assert (down["direction"] == "ancestor").sum() == 0


def test_reregistration_is_idempotent(cat, tmp_path):
    ids = build_chain(cat, tmp_path)
    n_assets = len(cat.search())
    n_edges = len(cat.sql("SELECT * FROM lineage"))
    again = cat.register(tmp_path / "pol.nc", "policy", derived_from=[(ids["regrid"], "flow"), (ids["mask"], "masks")])
    assert again == ids["policy"]
    assert catalog.index.asset_id("policy", catalog.store.sha256_file(tmp_path / "pol.nc")) == again
    again = cat.register_bytes({"policy": ids["policy_file"], "drifter": "17"}, "deployment", drifter=17,
                               derived_from=[(ids["policy_file"], "loaded"), (ids["policy_file"], "loaded")])
    assert again == ids["deployment"]  # canonical JSON: key order does not matter
    assert len(cat.search()) == n_assets
    assert len(cat.sql("SELECT * FROM lineage")) == n_edges
    # first registration wins; a new edge is still recorded
    cat.register(tmp_path / "pol.nc", "policy", derived_from=[(ids["forecast"], "reference")])
    assert len(cat.sql("SELECT * FROM lineage")) == n_edges + 1
    assert cat.get(ids["policy"])["tide_phase"] == "ebb-1"
    assert len(cat.store.glob("objects/*/*")) == n_assets  # one object per artifact


def test_corrupted_artifact_is_reported_not_returned(cat, tmp_path):
    aid = cat.register(write_nc(tmp_path / "f.nc", 2.5), "forecast")
    assert float(cat.open(aid)["u"].mean()) == 2.5
    path = cat.store.resolve(cat.get(aid)["uri"])
    data = bytearray(open(path, "rb").read())
    data[len(data) // 2] ^= 0x01
    open(path, "wb").write(bytes(data))
    assert cat.verify(aid) is False
    with pytest.raises(CorruptArtifactError, match=aid):
        cat.open(aid)
    import os

    os.unlink(path)
    with pytest.raises(CorruptArtifactError, match="missing"):
        cat.open(aid)


def test_module_level_functions_use_the_env_catalog(tmp_path, monkeypatch):
    root = tmp_path / "envcat"
    monkeypatch.setenv("DRIFTNAV_CATALOG", str(root))
    aid = catalog.get_catalog().register_bytes({"m": 1}, "mission", mission="m1", time_start=t(3))
    assert catalog.search(kind="mission")["id"].tolist() == [aid]
    assert catalog.open(aid) == {"m": 1}
    assert catalog.lineage(aid).empty
    assert catalog.sql("SELECT count(*) AS n FROM assets")["n"].iloc[0] == 1
    assert (root / "catalog.duckdb").exists()


def test_remote_fsspec_store(tmp_path, monkeypatch):
    """An fsspec memory:// root stands in for s3://: objects, Parquet and the index file all live
    on the object store (index downloaded, changed in one transaction, uploaded in one put)."""
    import fsspec

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    root = f"memory://driftnav-test-{tmp_path.name}"
    cat = Catalog(root)
    aid = cat.register(write_nc(tmp_path / "f.nc", 4.0), "forecast", crs=CRS, bbox=BOX, time_start=t(3))
    assert cat.get(aid)["uri"].startswith("memory://")
    fs = fsspec.filesystem("memory")
    assert fs.exists(cat.store.resolve(cat.get(aid)["uri"])) and fs.exists(f"/driftnav-test-{tmp_path.name}/catalog.duckdb")
    assert float(cat.open(aid)["u"].mean()) == 4.0
    fixes = pd.DataFrame({"drifter": ["17"] * 3, "boot_id": ["b"] * 3, "seq": np.arange(3, dtype="int64"),
                          "time": pd.to_datetime(["2026-06-03T10:00:00Z"] * 3) + pd.to_timedelta([0, 2, 4], unit="s"),
                          "x": [621000.0, 621001.0, 621002.0], "y": [4231000.0] * 3, "lon": [-121.6] * 3,
                          "lat": [38.2] * 3, "mode": ["drift", "actuate", "drift"], "hdop": np.ones(3, "float32"),
                          "region": ["walnut_grove"] * 3, "mission": ["m1"] * 3, "qc_flag": np.ones(3, "uint8")})
    cat.append_fixes(fixes, crs=CRS)
    other = Catalog(root)  # a second reader sees the writer's upload
    assert other.sql("SELECT count(*) AS n FROM fixes WHERE mode = 'drift'")["n"].iloc[0] == 2
    assert set(other.search()["kind"]) == {"forecast", "fixes"}


def test_register_dataset_reads_policy_attributes(cat, tmp_path):
    from test_catalog_maps import analytic_policy  # tests/ is on sys.path under pytest

    p = tmp_path / "policy.nc"
    analytic_policy().to_netcdf(p)
    aid = cat.register_dataset(p, "policy", flow_run_id="daily-1")
    row = cat.get(aid)
    assert (row["region"], row["tide_phase"], row["path_variant"], row["crs"]) == ("walnut_grove", "ebb-1", "west", CRS)
    assert (row["xmin"], row["ymin"], row["xmax"], row["ymax"]) == (620000.0, 4230000.0, 622000.0, 4231000.0)
    assert row["time_start"] == pd.Timestamp("2026-06-03T10:00:00Z") and row["time_end"] == pd.Timestamp("2026-06-03T16:00:00Z")
    assert row["flow_run_id"] == "daily-1" and row["mission"] is None
    assert cat.search(kind="policy", time=t(3, 12), tide_phase="ebb-1")["id"].tolist() == [aid]
    assert cat.search(kind="policy", time=t(3, 17)).empty


def test_a_failed_write_leaves_no_visible_object(cat, tmp_path, monkeypatch):
    import catalog.store as store_mod

    p = write_nc(tmp_path / "f.nc", 3.0)

    def crash(src, dst):
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(store_mod.os, "replace", crash)
    with pytest.raises(OSError, match="simulated"):
        cat.register(p, "forecast")
    monkeypatch.undo()
    leftovers = [f for f in (tmp_path / "store" / "objects").rglob("*") if f.is_file()]
    assert leftovers == []  # neither the object nor its temporary file
    assert not cat.exists()  # the index was never reached: still no catalog
    aid = cat.register(p, "forecast")
    assert float(cat.open(aid)["u"].mean()) == 3.0


def test_a_moved_store_still_opens_its_artifacts(cat, tmp_path):
    import shutil

    aid = cat.register(write_nc(tmp_path / "f.nc", 5.0), "forecast")
    fixes_ids = cat.append_fixes(pd.DataFrame({
        "drifter": ["17"], "boot_id": ["b"], "seq": np.array([1], "int64"),
        "time": pd.to_datetime(["2026-06-03T10:00:00Z"]), "x": [621000.0], "y": [4231000.0], "lon": [-121.6],
        "lat": [38.2], "mode": ["drift"], "hdop": np.ones(1, "float32"), "region": ["walnut_grove"],
        "mission": ["m1"], "qc_flag": np.ones(1, "uint8")}))
    shutil.copytree(tmp_path / "store", tmp_path / "moved")
    shutil.rmtree(tmp_path / "store")
    moved = Catalog(tmp_path / "moved")
    assert float(moved.open(aid)["u"].mean()) == 5.0
    assert moved.open(fixes_ids[0])["seq"].tolist() == [1]
    assert moved.sql("SELECT count(*) AS n FROM fixes")["n"].iloc[0] == 1
    row = moved.get(aid)
    assert moved.store.verify(row["uri"], row["sha256"]) and not moved.store.verify(row["uri"], "0" * 64)


def test_a_batch_that_fails_registers_nothing(cat):
    first = cat.register_bytes({"m": 0}, "mission")
    with pytest.raises(RuntimeError, match="flow failed"):
        with cat.batch() as b:
            b.register_bytes({"m": 1}, "mission", derived_from=[first])
            b.register_bytes({"m": 2}, "mission")
            raise RuntimeError("flow failed half-way")
    assert cat.search()["id"].tolist() == [first]
    assert cat.sql("SELECT count(*) AS n FROM lineage")["n"].iloc[0] == 0
    with pytest.raises(ValueError, match="unregistered"):  # a bad edge rolls back the whole batch
        with cat.batch() as b:
            b.register_bytes({"m": 3}, "mission")
            b.register_bytes({"m": 4}, "mission", derived_from=["mission:ffffffffffffffff"])
    assert cat.search()["id"].tolist() == [first]


def test_a_lonlat_box_around_the_embedded_junction_finds_its_policies(cat, tmp_path, monkeypatch):
    """The embedded region's policies are registered as the daily flow does (the grid's box in
    metres of its UTM CRS); a lon/lat box drawn around Walnut Grove from its published
    coordinates (38°14′33″N 121°30′42″W, the town at the Sacramento / Georgiana Slough fork),
    the default units of search, finds them, and nothing else; the same numbers are never
    taken for metres."""
    from typer.testing import CliRunner

    from catalog.cli import app
    from tasks.ingest.region import RegionConfig, default_region_path, region_grid

    region = RegionConfig.load(default_region_path())
    grid = region_grid(region, 100.0)
    ids = {}
    for variant in ("west", "east"):
        ds = xr.Dataset({"v_shore": (("y", "x"), np.zeros(grid.shape))}, coords=grid.coords(),
                        attrs={**grid.to_attrs(), "region_id": region.region_id, "path_variant": variant,
                               "tide_phase": "ebb-1", "valid_from": "2026-06-03T10:00:00+00:00",
                               "valid_to": "2026-06-03T16:00:00+00:00"})
        ds.to_netcdf(tmp_path / f"{variant}.nc")
        ids[variant] = cat.register_dataset(tmp_path / f"{variant}.nc", "policy")
    far = Grid(CRS, 551000.0, 4180000.0, 100.0, 100.0, 10, 10)  # San Francisco, 80 km west-south-west
    write = xr.Dataset({"v_shore": (("y", "x"), np.zeros(far.shape))}, coords=far.coords(), attrs=far.to_attrs())
    write.to_netcdf(tmp_path / "far.nc")
    ids["far"] = cat.register_dataset(tmp_path / "far.nc", "policy", region="elsewhere")

    lon, lat = -(121 + 30 / 60 + 42 / 3600), 38 + 14 / 60 + 33 / 3600
    box = (lon - 0.01, lat - 0.01, lon + 0.01, lat + 0.01)  # about 1.7 km x 2.2 km around the town
    assert set(cat.search(kind="policy", bbox=box)["id"]) == {ids["west"], ids["east"]}
    assert set(cat.search(kind="policy", bbox=(-122.5, 37.7, -122.3, 37.8))["id"]) == {ids["far"]}
    assert set(cat.search(kind="policy", bbox=(0.0, 0.0, 1.0, 1.0))["id"]) == set()
    # native metres: the grid's own box, only with bbox_crs="native"; the degree numbers as metres find nothing
    assert set(cat.search(kind="policy", bbox=grid.bounds, bbox_crs="native")["id"]) == {ids["west"], ids["east"]}
    assert cat.search(kind="policy", bbox=box, bbox_crs="native").empty
    with pytest.raises(ValueError, match="bbox_crs='native'"):
        cat.search(kind="policy", bbox=grid.bounds)  # metres where degrees are expected: refused, not 0 rows
    monkeypatch.setenv("DRIFTNAV_CATALOG", cat.root)
    assert set(catalog.search(kind="policy", bbox=box)["id"]) == {ids["west"], ids["east"]}

    runner = CliRunner()
    r = runner.invoke(app, ["ls", "--kind", "policy", "--bbox", ",".join(map(str, box)), "--catalog", cat.root])
    assert r.exit_code == 0 and "2 asset(s)" in r.output and ids["west"] in r.output and ids["far"] not in r.output
    r = runner.invoke(app, ["ls", "--kind", "policy", "--bbox", ",".join(map(str, grid.bounds)), "--bbox-crs", "native",
                            "--catalog", cat.root])
    assert r.exit_code == 0 and "2 asset(s)" in r.output
    r = runner.invoke(app, ["ls", "--bbox", ",".join(map(str, grid.bounds)), "--catalog", cat.root])
    assert r.exit_code == 2 and "--bbox-crs native" in r.output and len(r.output.strip().splitlines()) == 1
    r = runner.invoke(app, ["ls", "--bbox", "1,2,3", "--catalog", cat.root])
    assert r.exit_code == 2 and "XMIN,YMIN,XMAX,YMAX" in r.output
