"""STAC export read back with pystac, and the typer CLI (ls, show, sql, export-stac, map)."""

from __future__ import annotations

import datetime as dt
import json
import shutil

import numpy as np
import pandas as pd
import pystac
import pytest
from typer.testing import CliRunner

from catalog import Catalog
from catalog.cli import app
from catalog.stac import export_stac, stac_id

from test_catalog_maps import analytic_policy  # noqa: E402  (tests/ is on sys.path under pytest)

UTC = dt.timezone.utc
CRS = "EPSG:32610"


@pytest.fixture(scope="module")
def template(tmp_path_factory):
    """A small catalog, built once: forecast -> policy (a real policy dataset) -> deployment -> mission."""
    tmp_path = tmp_path_factory.mktemp("populated")
    cat = Catalog(tmp_path / "store")
    fc = tmp_path / "fc.nc"
    analytic_policy().drop_vars(["bearing"]).to_netcdf(fc)
    pol = tmp_path / "pol.nc"
    analytic_policy().to_netcdf(pol)
    pol2 = tmp_path / "pol2.nc"
    analytic_policy("east", "flood-1", shift=100.0).to_netcdf(pol2)
    bbox = (620000.0, 4230000.0, 622000.0, 4231000.0)
    ids = {"forecast": cat.register(fc, "forecast", region="walnut_grove", crs=CRS, bbox=bbox,
                                    time_start=dt.datetime(2026, 6, 3, tzinfo=UTC), time_end=dt.datetime(2026, 6, 4, tzinfo=UTC))}
    ids["policy"] = cat.register(pol, "policy", region="walnut_grove", crs=CRS, bbox=bbox, tide_phase="ebb-1",
                                 path_variant="west", time_start="2026-06-03T10:00:00Z", time_end="2026-06-03T16:00:00Z",
                                 derived_from=[(ids["forecast"], "flow")], flow_run_id="daily-1")
    ids["policy2"] = cat.register(pol2, "policy", region="walnut_grove", crs=CRS, bbox=bbox, tide_phase="flood-1",
                                  path_variant="east", time_start="2026-06-03T16:00:00Z", time_end="2026-06-03T22:00:00Z",
                                  derived_from=[(ids["forecast"], "flow")], flow_run_id="daily-1")
    ids["deployment"] = cat.register_bytes({"drifter": "17"}, "deployment", drifter=17,
                                           time_start="2026-06-03T09:00:00Z", time_end="2026-06-03T23:00:00Z",
                                           derived_from=[ids["policy"], ids["policy2"]])
    ids["mission"] = cat.register_bytes({"mission": "m-0603"}, "mission", mission="m-0603",
                                        derived_from=[(ids["deployment"], "includes")])
    n = 30
    cat.append_fixes(pd.DataFrame({
        "drifter": np.repeat(["17", "18"], n), "boot_id": "b1", "seq": np.arange(2 * n, dtype="int64"),
        "time": pd.Timestamp("2026-06-03T10:00:00Z") + pd.to_timedelta(np.tile(np.arange(n) * 2, 2), unit="s"),
        "x": np.r_[np.linspace(620100, 621900, n), np.linspace(620100, 621900, n)],
        "y": np.r_[np.full(n, 4230450.0), np.full(n, 4230550.0)], "lon": -121.6, "lat": 38.2,
        "mode": "drift", "hdop": np.ones(2 * n, "float32"), "region": "walnut_grove", "mission": "m-0603",
        "qc_flag": np.ones(2 * n, "uint8")}), crs=CRS)
    return tmp_path / "store", ids


@pytest.fixture()
def populated(template, tmp_path):
    """A private copy of the template catalog (a copied store must work as well as the original)."""
    src, ids = template
    shutil.copytree(src, tmp_path / "store")
    return Catalog(tmp_path / "store"), ids


def test_stac_export_reads_back(populated, tmp_path):
    cat, ids = populated
    path = export_stac(cat, tmp_path / "stac")
    root = pystac.Catalog.from_file(str(path))
    colls = {c.id: c for c in root.get_children()}
    assert set(colls) == {"forecast", "policy", "deployment", "mission", "fixes"}
    items = {i.id: i for i in root.get_items(recursive=True)}
    assert set(items) - {i for i in items if i.startswith("fixes-")} == {stac_id(v) for v in ids.values()}
    pol = items[stac_id(ids["policy"])]
    row = cat.get(ids["policy"])
    assert pol.bbox == pytest.approx([row["lon_min"], row["lat_min"], row["lon_max"], row["lat_max"]])
    assert pol.geometry["type"] == "Polygon"
    assert pol.datetime is None
    assert pd.Timestamp(pol.properties["start_datetime"]) == row["time_start"]
    assert pol.properties["proj:code"] == "EPSG:32610"
    assert pol.properties["proj:bbox"] == pytest.approx([620000.0, 4230000.0, 622000.0, 4231000.0])
    assert pol.assets["data"].href == "./" + row["sha256"] + ".nc"  # a copy next to the item, relative
    assert pol.assets["data"].get_absolute_href() == str(tmp_path / "stac" / "policy" / pol.id / (row["sha256"] + ".nc"))
    assert pol.assets["data"].extra_fields["file:checksum"] == "1220" + row["sha256"]
    assert pol.properties["driftnav:tide_phase"] == "ebb-1"
    parents = [lk.target.id if hasattr(lk.target, "id") else lk.get_href() for lk in pol.get_links("derived_from")]
    assert len(parents) == 1
    dep = items[stac_id(ids["deployment"])]
    assert len(dep.get_links("derived_from")) == 2
    assert dep.geometry is None and dep.bbox is None
    coll = colls["policy"]
    assert coll.extent.spatial.bboxes[0] == pytest.approx(pol.bbox)
    assert coll.extent.temporal.intervals[0][0] == pd.Timestamp("2026-06-03T10:00:00Z").to_pydatetime()
    assert coll.extent.temporal.intervals[0][1] == pd.Timestamp("2026-06-03T22:00:00Z").to_pydatetime()
    # self-contained: every link between catalog files is relative
    for f in (tmp_path / "stac").rglob("*.json"):
        for link in json.loads(f.read_text()).get("links", []):
            assert not link["href"].startswith(("/", "file:", "http")), (f, link)
    for it in items.values():
        d = it.to_dict()
        assert d["type"] == "Feature" and "assets" in d and d["stac_version"]


def test_cli(populated, tmp_path):
    cat, ids = populated
    runner = CliRunner()
    base = ["--catalog", cat.root]
    r = runner.invoke(app, base + ["ls"])
    assert r.exit_code == 0, r.output
    for v in ids.values():
        assert v in r.output
    r = runner.invoke(app, base + ["ls", "--kind", "policy"])
    assert r.exit_code == 0 and ids["policy"] in r.output and ids["forecast"] not in r.output
    r = runner.invoke(app, base + ["ls", "--since", "2026-06-03T17:00:00Z", "--kind", "policy"])
    assert ids["policy2"] in r.output and ids["policy"] not in r.output
    r = runner.invoke(app, base + ["ls", "--region", "walnut-grove"])  # the README's old typo
    assert r.exit_code == 2, r.output
    assert "unknown region 'walnut-grove'" in r.output and "did you mean 'walnut_grove'" in r.output
    assert len(r.output.strip().splitlines()) == 1
    r = runner.invoke(app, base + ["ls", "--region", "walnut_grove", "--kind", "mission"])
    assert r.exit_code == 0 and "0 asset(s)" in r.output  # a known region with nothing of that kind: no error
    r = runner.invoke(app, base + ["ls", "--kind", "tracks"])
    assert r.exit_code == 2 and "unknown asset kind" in r.output

    r = runner.invoke(app, base + ["show", ids["deployment"]])
    assert r.exit_code == 0, r.output
    assert "derived from" in r.output and ids["policy"] in r.output and ids["forecast"] in r.output
    assert "used by" in r.output and ids["mission"] in r.output
    r = runner.invoke(app, base + ["show", "policy:0000000000000000"])
    assert r.exit_code == 2 and "no asset" in r.output  # an unknown id is bad input (README: 2)

    r = runner.invoke(app, base + ["sql", "SELECT kind, count(*) AS n FROM assets GROUP BY kind ORDER BY kind"])
    assert r.exit_code == 0 and "5 row(s)" in r.output
    r = runner.invoke(app, base + ["sql", "DELETE FROM assets"])
    assert r.exit_code == 2 and "read-only" in r.output
    assert len(cat.search()) == 7  # 5 registered + one fixes file per drifter (17, 18) of 3 June

    r = runner.invoke(app, base + ["export-stac", str(tmp_path / "stac")])
    assert r.exit_code == 0 and (tmp_path / "stac" / "catalog.json").exists()

    r = runner.invoke(app, base + ["map", ids["policy"], "-o", str(tmp_path / "p.html")])
    assert r.exit_code == 0, r.output
    html = (tmp_path / "p.html").read_text()
    assert 'id="danger"' in html and "ebb-1" in html
    r = runner.invoke(app, base + ["map", ids["mission"], "-o", str(tmp_path / "m.html")])
    assert r.exit_code == 0, r.output
    html = (tmp_path / "m.html").read_text()
    assert 'id="p0-danger"' in html and 'id="p1-danger"' in html and "flood-1" in html and "ebb-1" in html
    assert html.count('class="track"') == 2  # the mission's fixes drawn as tracks
    r = runner.invoke(app, base + ["map", ids["forecast"], "-o", str(tmp_path / "f.html")])
    assert r.exit_code == 2 and "is a forecast" in r.output and not (tmp_path / "f.html").exists()
    lonely = cat.register_bytes({"mission": "empty"}, "mission")
    r = runner.invoke(app, base + ["map", lonely, "-o", str(tmp_path / "e.html")])
    assert r.exit_code == 2 and "no policy in its lineage" in r.output
    r = runner.invoke(app, base + ["map", ids["forecast"]])
    assert r.exit_code != 0  # -o is required


def test_catalog_option_on_every_subcommand_and_open(populated, tmp_path, monkeypatch):
    cat, ids = populated
    runner = CliRunner()
    monkeypatch.delenv("DRIFTNAV_CATALOG", raising=False)
    after = ["--catalog", cat.root]
    for args in (["ls"], ["show", ids["policy"]], ["sql", "SELECT 1 AS one"], ["verify"], ["verify", ids["policy"]],
                 ["export-stac", str(tmp_path / "stac2")], ["map", ids["policy"], "-o", str(tmp_path / "p2.html")],
                 ["open", ids["deployment"], "-o", str(tmp_path / "dep.json")]):
        r = runner.invoke(app, args + after)
        assert r.exit_code == 0, (args, r.output)
    # the subcommand's --catalog wins over the group's and over the environment
    monkeypatch.setenv("DRIFTNAV_CATALOG", str(tmp_path / "nowhere"))
    r = runner.invoke(app, ["--catalog", str(tmp_path / "nowhere-either"), "ls", "--catalog", cat.root])
    assert r.exit_code == 0 and ids["policy"] in r.output
    r = runner.invoke(app, ["ls"])
    assert r.exit_code == 2 and "nowhere" in r.output and "--catalog" in r.output

    # open: the verified bytes, byte for byte; no overwrite without --force; corrupt -> exit 1
    assert json.loads((tmp_path / "dep.json").read_text()) == {"drifter": "17"}
    out = tmp_path / "copied-policy.nc"
    r = runner.invoke(app, ["open", ids["policy"], "-o", str(out)] + after)
    assert r.exit_code == 0 and f"sha256 {cat.get(ids['policy'])['sha256']} verified" in r.output
    import hashlib

    assert hashlib.sha256(out.read_bytes()).hexdigest() == cat.get(ids["policy"])["sha256"]
    r = runner.invoke(app, ["open", ids["policy"], "-o", str(out)] + after)
    assert r.exit_code == 2 and "--force" in r.output
    r = runner.invoke(app, ["open", ids["policy"], "-o", "/proc/driftnav-cannot-write.nc"] + after)
    assert r.exit_code == 2 and "choose another -o" in r.output and len(r.output.strip().splitlines()) == 1
    stored = cat.location(ids["policy2"])
    data = bytearray(open(stored, "rb").read())
    data[100] ^= 0xFF
    open(stored, "wb").write(bytes(data))
    r = runner.invoke(app, ["open", ids["policy2"], "-o", str(tmp_path / "p2.nc")] + after)
    assert r.exit_code == 1 and "corrupt" in r.output and stored in r.output
    assert not (tmp_path / "p2.nc").exists() and not list(tmp_path.glob(".p2.nc*"))
    r = runner.invoke(app, ["verify"] + after)
    assert r.exit_code == 1 and "1 corrupt" in r.output


def test_stac_export_is_self_contained_and_valid(populated, tmp_path):
    """``export-stac -o DIR``: pystac validates every object against the STAC and extension
    schemas (bundled with pystac: no network), every asset href is relative and inside DIR, and
    the copied bytes are the artifacts' (their SHA-256 = the item's file:checksum), so the folder
    alone, moved away from the store, is the whole catalog."""
    import hashlib
    from pathlib import Path

    cat, ids = populated
    runner = CliRunner()
    r = runner.invoke(app, ["export-stac", "-o", str(tmp_path / "stac"), "--catalog", cat.root])
    assert r.exit_code == 0, r.output
    shutil.move(str(tmp_path / "stac"), str(tmp_path / "elsewhere"))
    shutil.rmtree(cat.root)  # the store is gone: the export must not need it
    root = pystac.Catalog.from_file(str(tmp_path / "elsewhere" / "catalog.json"))
    assert root.validate_all() == 7  # every item validated (5 registered + 2 fixes files)
    n_assets = 0
    for item in root.get_items(recursive=True):
        raw = json.loads(Path(item.get_self_href()).read_text())["assets"]["data"]["href"]
        assert raw.startswith("./") and ".." not in raw, raw
        target = Path(item.assets["data"].get_absolute_href()).resolve()
        assert target.is_relative_to((tmp_path / "elsewhere").resolve()) and target.is_file()
        sha = hashlib.sha256(target.read_bytes()).hexdigest()
        assert item.assets["data"].extra_fields["file:checksum"] == "1220" + sha
        assert item.assets["data"].extra_fields["file:size"] == target.stat().st_size
        n_assets += 1
    assert n_assets == 7
    pol = root.get_item(stac_id(ids["policy"]), recursive=True)
    import xarray as xr

    with xr.open_dataset(pol.assets["data"].get_absolute_href()) as ds:
        assert ds.attrs["tide_phase"] == "ebb-1"  # the policy itself, readable from the export


def test_export_stac_folder_forms_and_a_corrupt_object(populated, tmp_path):
    cat, ids = populated
    runner = CliRunner()
    base = ["--catalog", cat.root]
    r = runner.invoke(app, ["export-stac", str(tmp_path / "old-form")] + base)  # the positional folder still works
    assert r.exit_code == 0 and (tmp_path / "old-form" / "catalog.json").is_file()
    r = runner.invoke(app, ["export-stac", str(tmp_path / "a"), "-o", str(tmp_path / "b")] + base)
    assert r.exit_code == 2 and "only -o" in r.output and not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    r = runner.invoke(app, ["export-stac"] + base)
    assert r.exit_code == 2 and "-o DIR" in r.output
    # a corrupt object fails the export (exit 1, naming the file); the previous export stays whole
    before = sorted(p.relative_to(tmp_path / "old-form") for p in (tmp_path / "old-form").rglob("*"))
    stored = cat.location(ids["policy2"])
    data = bytearray(open(stored, "rb").read())
    data[200] ^= 0xFF
    open(stored, "wb").write(bytes(data))
    r = runner.invoke(app, ["export-stac", "-o", str(tmp_path / "old-form")] + base)
    assert r.exit_code == 1 and "corrupt" in r.output and stored in r.output
    assert sorted(p.relative_to(tmp_path / "old-form") for p in (tmp_path / "old-form").rglob("*")) == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("_stac-export")] == []


def test_map_and_open_write_to_output(populated, tmp_path):
    """``-o``/``--output`` is the documented name of what map and open write; ``--out`` stays."""
    cat, ids = populated
    runner = CliRunner()
    base = ["--catalog", cat.root]
    for flag in ("-o", "--output", "--out"):
        out = tmp_path / f"map{flag.strip('-')}.html"
        r = runner.invoke(app, ["map", ids["policy"], flag, str(out)] + base)
        assert r.exit_code == 0 and 'id="scale-bar"' in out.read_text(), (flag, r.output)
        copy = tmp_path / f"dep{flag.strip('-')}.json"
        r = runner.invoke(app, ["open", ids["deployment"], flag, str(copy)] + base)
        assert r.exit_code == 0 and json.loads(copy.read_text()) == {"drifter": "17"}, (flag, r.output)
    for cmd in ("map", "open", "export-stac"):
        r = runner.invoke(app, [cmd, "--help"])
        assert "--output" in r.output and "-o" in r.output


def test_stac_export_folder_follows_the_umask(populated, tmp_path):
    import os

    from catalog.atomic import current_umask

    cat, _ = populated
    export_stac(cat, tmp_path / "shared")
    assert (tmp_path / "shared").stat().st_mode & 0o777 == 0o777 & ~current_umask()  # not mkdtemp's 0700
