"""Collected fixes become one ``fixes`` asset per UTC date and drifter (docs/assimilation.md),
each with its ``drifter`` set and derived from that drifter's log chunks only: two drifters
through a real gateway, one of them across a UTC midnight."""

from __future__ import annotations

from datetime import datetime, timezone

from fleet_support import Gateway, fix_lines


def test_fixes_assets_per_drifter_and_day(tmp_path):
    from catalog import Catalog
    from tasks.assimilate.collect import chunks_with_fixes, collect
    from tasks.deploy.target import GatewayTarget
    from tasks.ingest.region import RegionConfig, default_region_path

    region = RegionConfig.load(default_region_path())
    gw = Gateway("sqlite", tmp_path / "gw")
    boot = "b" * 32
    # fsn-01: 60 fixes every 2 s from 23:59:00 UTC on 2 June: 30 on the 2nd, 30 on the 3rd
    one = fix_lines("fsn-01", boot, 60, start=datetime(2026, 6, 2, 23, 59, 0, tzinfo=timezone.utc))
    two = fix_lines("fsn-02", boot, 20, start=datetime(2026, 6, 3, 9, 0, 0, tzinfo=timezone.utc))
    try:
        for name, lines, cuts in (("fsn-01", one, [(0, 19), (20, 59)]), ("fsn-02", two, [(0, 19)])):
            gw.add(name)
            with gw.client(gw.tokens[name]) as c:
                for a, b in cuts:
                    r = c.put(f"/v1/drifters/{name}/chunks/{boot}/{a}/{b}", content="\n".join(lines[a:b + 1]).encode())
                    assert r.status_code == 200, r.text
        res = collect(GatewayTarget(gw.url, gw.operator), tmp_path / "catalog", region=region)
        assert res.chunks == 3 and res.fixes == 80
    finally:
        gw.stop()
    cat = Catalog(tmp_path / "catalog")
    fx = cat.search(kind="fixes").sort_values(["drifter", "time_start"])
    # the truth from the lines written above: (drifter, UTC date, rows)
    got = [(r.drifter, r.properties["date"], r.properties["rows"]) for r in fx.itertuples()]
    assert got == [("fsn-01", "2026-06-02", 30), ("fsn-01", "2026-06-03", 30), ("fsn-02", "2026-06-03", 20)]
    chunk_of = {r.id: r.drifter for r in cat.search(kind="log_chunk").itertuples()}
    assert sorted(chunk_of.values()) == ["fsn-01", "fsn-01", "fsn-02"]
    for r in fx.itertuples():
        parents = cat.lineage(r.id)
        parents = parents[parents["depth"] == 1]
        assert set(parents["kind"]) == {"log_chunk"}
        assert {chunk_of[p] for p in parents["id"]} == {r.drifter}  # only its own drifter's chunks
        part = cat.open(r.id)
        assert set(part["drifter"]) == {r.drifter} and len(part) == r.properties["rows"]
        assert set(part["time"].dt.strftime("%Y-%m-%d")) == {r.properties["date"]}
    # every chunk is linked to a fixes asset: what collect's exactly-once check reads
    assert chunks_with_fixes(cat, list(chunk_of)) == set(chunk_of)
    assert cat.sql("SELECT count(*) AS n FROM fixes")["n"].iloc[0] == 80
