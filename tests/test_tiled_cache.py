"""The content cache of tiled policies (tasks/solve/tiled_cache.py): a rerun of the same day on
the tiled path reuses every sound policy and solves again only what is damaged or stale.

One day of the fork test region (60 x 50 cells of 10 m as one tile of 64: the cache reads
files, not rounds, and one tile solves in a second), one clock window, both path variants, on
a threaded dask client. Truths: the files' own bytes and
modification times (a reused policy is not rewritten; a damaged one solved again is the same
bytes the first solve wrote), the catalog's asset count (content-addressed: a rerun registers
nothing new), the keys' inputs changed one at a time. Beside it, the check that runs in the same
step before the solves (tasks.solve.tiled_checks.before_solving): lanes that cannot be safe
are refused with checks.lane_refusals' line on the whole grid.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path

import pytest
import xarray as xr
import yaml

from catalog import Catalog
from tasks.ingest.region import RegionConfig
from tasks.ingest.stage import obtain_forecast, prepare_inputs
from tasks.solve.checks import PolicyRefused, lane_refusals
from tasks.solve.tiled import tiled_client
from tasks.solve.tiled_cache import policy_problem, tiled_policy_key, tiles_cut_key, tiles_digest
from tasks.solve.tiled_run import phase_plan, register_tiled_day, solve_tiled_day
from tasks.solve.tiles import TileIndex
from tests import rivers

VARIANTS = ["west", "east"]
COMMON = {"region": "fork", "crs": "EPSG:32610", "flow_run_id": None, "code_version": "test"}


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def policy_files(base: Path, under: str = "policies") -> dict:
    """Every file under ``base/under``: relative path -> (sha256, mtime_ns)."""
    return {str(p.relative_to(base)): (sha(p), p.stat().st_mtime_ns)
            for p in sorted((base / under).rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def day(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tiled_cache")
    cfg = RegionConfig.load(rivers.fork(tmp / "region"))
    base = tmp / "tiled"
    fc = obtain_forecast(cfg, rivers.DATE, None, str(tmp / "cache"))
    inputs = prepare_inputs(cfg, fc["path"], rivers.DATE, None, 1, str(base), forecast_sha256=fc.get("sha256"),
                            forecast_source=fc.get("source"))
    client_cm = tiled_client(None, 1, processes=False)
    client = client_cm.__enter__()
    lines: list[str] = []

    def solve(params=None):
        lines.clear()
        return solve_tiled_day(cfg, fc["path"], inputs["inputs_path"], base, variants=VARIANTS,
                               params=params or cfg.policy, client=client, tile=64, halo=45, report=lines.append)

    yield {"cfg": cfg, "base": base, "solve": solve, "lines": lines, "inputs": inputs["inputs_path"], "forecast": fc["path"]}
    client_cm.__exit__(None, None, None)


def test_a_rerun_reuses_every_policy_and_registers_nothing_new(day):
    base, cat = day["base"], Catalog(day["base"] / "catalog")
    first = day["solve"]()
    assert [r["cached"] for r in first["policies"]] == [False, False] and not first["warnings"]
    with cat.batch() as b:
        register_tiled_day(b, first, common=COMMON, date=rivers.DATE)
    n0 = int(cat.sql("SELECT count(*) AS n FROM assets")["n"][0])
    files = policy_files(base)
    for r in first["policies"]:
        parent = json.loads((Path(r["path"]) / "policy.json").read_text())
        assert len(parent["cache_key"]) == 64

    again = day["solve"]()
    assert [r["cached"] for r in again["policies"]] == [True, True]
    assert [r["seconds"] for r in again["policies"]] == [0.0, 0.0]
    assert [(r["variant"], r["phase"]) for r in again["policies"]] == [(r["variant"], r["phase"])
                                                                        for r in first["policies"]]
    assert sum("cached (key" in line for line in day["lines"]) == 2 and not again["warnings"]
    assert policy_files(base) == files          # nothing rewritten: same bytes, same mtimes
    assert again["parents"] == [json.loads((Path(r["path"]) / "policy.json").read_text()) for r in first["policies"]]
    with cat.batch() as b:
        register_tiled_day(b, again, common=COMMON, date=rivers.DATE)
    assert int(cat.sql("SELECT count(*) AS n FROM assets")["n"][0]) == n0


def test_a_damaged_policy_is_solved_again_with_one_warning(day):
    """west loses a tile file, east has one changed: both solved again, one line each, and the
    files are the bytes the first solve wrote (the solve is deterministic)."""
    base = day["base"]
    assert all(r["cached"] for r in day["solve"]()["policies"])   # a sound day to damage
    before = policy_files(base)
    victims = {}
    for variant in VARIANTS:
        folder = next((base / "policies" / variant).iterdir())
        victims[variant] = (folder, sorted((folder / "v_center").glob("tile_*.nc"))[0])
    victims["west"][1].unlink()
    victims["east"][1].write_bytes(victims["east"][1].read_bytes() + b"\0")
    run = day["solve"]()
    assert [r["cached"] for r in run["policies"]] == [False, False]
    assert len(run["warnings"]) == 2
    for line, (variant, why) in zip(run["warnings"], (("west", "is missing"),
                                                      ("east", "is not the bytes its policy.json records"))):
        folder, victim = victims[variant]
        assert line == f"cached tiled policy {folder} is damaged (tile file v_center/{victim.name} {why}); solving it again"
    after = policy_files(base)
    assert {k: h for k, (h, _) in after.items()} == {k: h for k, (h, _) in before.items()}  # the first solve's bytes
    for folder, _ in victims.values():
        key = json.loads((folder / "policy.json").read_text())["cache_key"]
        assert policy_problem(folder, key) == ("sound", None)


def test_a_rerun_cuts_no_tile_and_a_damaged_cut_is_cut_again(day):
    """The tiles of a rerun on the same inputs are the files the first cut wrote (same bytes,
    same mtimes; the report says so); a tile file changed: one warning, the tiles cut again —
    the same bytes (the cut is deterministic) — so every policy is still reused."""
    base = day["base"]
    day["solve"]()
    tiles = policy_files(base, "tiles")
    assert "tiles/cut.json" in tiles
    run = day["solve"]()
    assert run["tiles_cached"] and not run["warnings"] and policy_files(base, "tiles") == tiles
    assert any(line.startswith("tiles ") and line.endswith(", cached: the same inputs)") for line in day["lines"])
    victim = base / "tiles" / f"tile_{sorted(TileIndex.read(base / 'tiles').tiles)[0]}.nc"
    victim.write_bytes(victim.read_bytes() + b"\0")
    run = day["solve"]()
    assert not run["tiles_cached"]
    assert run["warnings"] == [f"cut tiles {base / 'tiles'} are damaged (tile file {victim.name} is not the bytes "
                               "cut.json records); cutting them again"]
    assert {k: h for k, (h, _) in policy_files(base, "tiles").items()} == {k: h for k, (h, _) in tiles.items()}
    assert all(r["cached"] for r in run["policies"])


def test_the_cut_key_changes_with_every_input(day, tmp_path):
    cfg, fc = day["cfg"], day["forecast"]
    times = {"p0": "2026-06-01T12:00:00"}
    key = lambda region=cfg, forecast=fc, phase_times=times, **kw: tiles_cut_key(  # noqa: E731
        region, forecast, phase_times, **{"resolution": None, "tile": 64, "halo": 45, **kw})
    other_fc = tmp_path / "fc.nc"
    other_fc.write_bytes(Path(fc).read_bytes() + b"\0")
    k0 = key()
    others = [key(forecast=other_fc), key(phase_times={"p0": "2026-06-01T12:30:00"}), key(resolution=5.0),
              key(tile=32), key(halo=40), key(region=replace(cfg, region_id="other"))]
    assert k0 == key() and len({k0, *others}) == 1 + len(others)


def test_the_key_changes_with_every_input(day):
    cfg, base = day["cfg"], day["base"]
    index = TileIndex.read(base / "tiles")
    (phase, (tp, bounds)), = phase_plan(day["inputs"], cfg.policy).items()
    digest = tiles_digest(base / "tiles", index)
    key = lambda **kw: tiled_policy_key(kw.pop("digest", digest), **{  # noqa: E731
        "region_id": "fork", "variant": "west", "tide_phase": tp, "params": cfg.policy, "bounds": bounds, **kw})
    k0 = key()
    others = [key(digest="0" * 64), key(variant="east"), key(region_id="other"),
              key(params=replace(cfg.policy, horizon_center_s=500.0)), key(params=replace(cfg.policy, method="sweep")),
              key(tide_phase=replace(tp, name="other")), key(bounds=bounds._replace(a_shore_m_s=bounds.a_shore_m_s + 0.01))]
    assert k0 == key() and len({k0, *others}) == 1 + len(others)
    # a tile file's bytes enter the digest
    tile = base / "tiles" / f"tile_{sorted(index.tiles)[0]}.nc"
    data = tile.read_bytes()
    try:
        tile.write_bytes(data + b"\0")
        assert tiles_digest(base / "tiles", index) != digest
    finally:
        tile.write_bytes(data)
    # another key: solved again silently (stale, not damaged)
    run = day["solve"](replace(cfg.policy, horizon_center_s=500.0))
    assert [r["cached"] for r in run["policies"]] == [False, False] and not run["warnings"]


def test_lanes_that_cannot_be_safe_are_refused_before_any_solve(day, tmp_path):
    """west's centre strip drawn onto land: the tiled day refuses as build_policy refuses (the
    same line as checks.lane_refusals on the whole grid), before any policy is written."""
    path = rivers.fork(tmp_path / "region")
    data = yaml.safe_load(path.read_text())
    data["path_variants"]["west"]["t_center"] = "(centre - east_arm) | R1"
    path.write_text(yaml.safe_dump(data))
    cfg = RegionConfig.load(path)
    base = tmp_path / "tiled"
    fc = obtain_forecast(cfg, rivers.DATE, None, str(tmp_path / "cache"))
    inputs = prepare_inputs(cfg, fc["path"], rivers.DATE, None, 1, str(base), forecast_sha256=fc.get("sha256"),
                            forecast_source=fc.get("source"))
    with xr.open_dataset(inputs["inputs_path"], engine="netcdf4") as ds:
        ds.load()
    avoid = ds["avoid_west"].values.astype(bool)
    (want, *_) = lane_refusals(ds["t_shore_west"].values, ds["t_center_west"].values, avoid, ~avoid, variant="west",
                               x=ds["x"].values, y=ds["y"].values)
    with tiled_client(None, 1, processes=False) as client, pytest.raises(PolicyRefused) as exc:
        solve_tiled_day(cfg, fc["path"], inputs["inputs_path"], base, variants=VARIANTS, params=cfg.policy,
                        client=client, tile=64, halo=45)
    assert str(exc.value) == want and "path_variants.west.t_center" in want
    assert not (base / "policies").exists()
