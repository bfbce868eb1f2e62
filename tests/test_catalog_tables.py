"""Fixes/velocities Parquet tables: schema validation, partitions, views = brute-force pandas."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from catalog import Catalog, InvalidRowsError
from catalog.tables import FIXES, VELOCITIES

CRS = "EPSG:32610"


def make_fixes(n=3000, seed=0, days=3) -> pd.DataFrame:
    """Fixes every 2 s from 4 drifters over ``days`` days, random walk in UTM metres, lon/lat
    from pyproj, ~20 % actuated."""
    from pyproj import Transformer

    rng = np.random.default_rng(seed)
    drifter = rng.choice(["15", "16", "17", "18"], n)
    time = pd.Timestamp("2026-06-02T20:00:00Z") + pd.to_timedelta(np.sort(rng.uniform(0, days * 86400, n)), unit="s")
    time = time.floor("us")  # the table stores microseconds
    x = 620000 + rng.uniform(0, 8000, n)
    y = 4230000 + rng.uniform(0, 8000, n)
    lon, lat = Transformer.from_crs(CRS, "EPSG:4326", always_xy=True).transform(x, y)
    return pd.DataFrame({
        "drifter": drifter, "boot_id": "boot-1", "seq": np.arange(n, dtype="int64"), "time": time,
        "x": x, "y": y, "lon": lon, "lat": lat,
        "mode": np.where(rng.random(n) < 0.2, "actuate", "drift"), "hdop": rng.uniform(0.6, 3, n).astype("float32"),
        "region": "walnut_grove", "mission": "m-0603", "qc_flag": rng.choice(np.array([1, 1, 1, 3], dtype="uint8"), n),
    })


def make_velocities(fixes: pd.DataFrame) -> pd.DataFrame:
    d = fixes[fixes["mode"] == "drift"].reset_index(drop=True)
    rng = np.random.default_rng(1)
    return pd.DataFrame({
        "drifter": d["drifter"], "time": d["time"], "x": d["x"], "y": d["y"], "lon": d["lon"], "lat": d["lat"],
        "u": rng.normal(0.3, 0.1, len(d)), "v": rng.normal(-0.1, 0.1, len(d)),
        "u_err": np.full(len(d), 0.05), "v_err": np.full(len(d), 0.05),
        "tide_phase": np.where(d["time"].dt.hour < 12, "ebb", "flood"), "region": d["region"],
        "mission": d["mission"], "qc_flag": d["qc_flag"],
    })


@pytest.fixture()
def cat(tmp_path):
    return Catalog(tmp_path / "store").create()  # an empty catalog: reads of a missing one fail


def test_views_exist_and_are_typed_before_any_data(cat):
    for name, schema in (("fixes", FIXES), ("velocities", VELOCITIES)):
        df = cat.sql(f"SELECT * FROM {name}")
        assert len(df) == 0
        assert list(df.columns) == [f.name for f in schema] + ["date"]
        types = dict(cat.sql(f"DESCRIBE {name}")[["column_name", "column_type"]].values)
        assert types["time"] == "TIMESTAMP WITH TIME ZONE" and types["x"] == "DOUBLE" and types["date"] == "DATE"
        assert types["qc_flag"] == "UTINYINT"


def test_bbox_time_window_query_equals_pandas_filter(cat, tmp_path):
    fixes = make_fixes()
    ids = cat.append_fixes(fixes, crs=CRS, flow_run_id="collect-1")
    day_of = fixes["time"].dt.strftime("%Y-%m-%d")
    pairs = sorted(set(zip(day_of, fixes["drifter"])))  # the truth: one file per (UTC date, drifter)
    assert len(ids) == len(pairs) == 4 * 4
    files = sorted(p.relative_to(tmp_path / "store").as_posix() for p in (tmp_path / "store" / "tables" / "fixes").rglob("*.parquet"))
    assert sorted(f.split("/")[2] for f in files) == [f"date={d}" for d, _ in pairs]
    # each partition: one drifter's day, sorted by time, registered with the right range and bbox
    assets = cat.search(kind="fixes").set_index("id")
    seen = []
    for aid in ids:
        part = cat.open(aid)
        assert part["time"].is_monotonic_increasing
        assert part["time"].dt.strftime("%Y-%m-%d").nunique() == 1 and part["drifter"].nunique() == 1
        a = assets.loc[aid]
        seen.append((part["time"].dt.strftime("%Y-%m-%d").iloc[0], part["drifter"].iloc[0]))
        assert a["drifter"] == part["drifter"].iloc[0] and a["properties"]["date"] == seen[-1][0]
        want = fixes[(day_of == seen[-1][0]) & (fixes["drifter"] == seen[-1][1])]
        assert sorted(part["seq"]) == sorted(want["seq"])
        assert a["time_start"] == part["time"].min() and a["time_end"] == part["time"].max()
        assert a["xmin"] == part["x"].min() and a["ymax"] == part["y"].max()
        assert a["lon_min"] == part["lon"].min() and a["lat_max"] == part["lat"].max()
        assert a["properties"]["rows"] == len(part) and a["mission"] == "m-0603"
    assert seen == pairs  # ids in (date, drifter) order
    assert len(cat.search(kind="fixes", drifter="17")) == 4  # a drifter's days
    total = cat.sql("SELECT count(*) AS n FROM fixes")["n"].iloc[0]
    assert total == len(fixes)

    rng = np.random.default_rng(7)
    for _ in range(12):
        x0, y0 = 620000 + rng.uniform(0, 6000, 2)
        box = (x0, y0, x0 + rng.uniform(200, 3000), y0 + rng.uniform(200, 3000))
        t0 = (pd.Timestamp("2026-06-02T20:00:00Z") + pd.Timedelta(hours=float(rng.uniform(0, 70)))).floor("us")
        t1 = (t0 + pd.Timedelta(hours=float(rng.uniform(0.5, 12)))).floor("us")
        got = cat.sql(
            "SELECT seq FROM fixes WHERE mode = 'drift' AND x BETWEEN ? AND ? AND y BETWEEN ? AND ? "
            "AND time >= ? AND time < ? ORDER BY seq",
            [box[0], box[2], box[1], box[3], t0.to_pydatetime(), t1.to_pydatetime()])
        m = ((fixes["mode"] == "drift") & fixes["x"].between(box[0], box[2]) & fixes["y"].between(box[1], box[3])
             & (fixes["time"] >= t0) & (fixes["time"] < t1))
        assert got["seq"].tolist() == sorted(fixes.loc[m, "seq"].tolist())
        assert len(got) > 0 or m.sum() == 0


def test_velocities_ebb_in_a_box_equals_pandas_filter(cat):
    vel = make_velocities(make_fixes(seed=3))
    ids = cat.append_velocities(vel, crs=CRS)
    assert len(ids) == len(set(zip(vel["time"].dt.date, vel["drifter"])))  # one per (date, drifter)
    box = (621000, 4231000, 625000, 4236000)
    got = cat.sql("SELECT drifter, time, u, v FROM velocities WHERE tide_phase = 'ebb' AND x BETWEEN ? AND ? "
                  "AND y BETWEEN ? AND ? AND \"date\" BETWEEN DATE '2026-06-03' AND DATE '2026-06-04' ORDER BY time, drifter",
                  [box[0], box[2], box[1], box[3]])
    m = ((vel["tide_phase"] == "ebb") & vel["x"].between(box[0], box[2]) & vel["y"].between(box[1], box[3])
         & vel["time"].dt.strftime("%Y-%m-%d").isin(["2026-06-03", "2026-06-04"]))
    want = vel.loc[m].sort_values(["time", "drifter"])
    assert len(got) == len(want) > 0
    np.testing.assert_array_equal(got["u"].to_numpy(), want["u"].to_numpy())
    np.testing.assert_array_equal(got["time"].to_numpy(), want["time"].to_numpy())
    found = cat.search(kind="velocities", time=("2026-06-03", "2026-06-03"), bbox=box, bbox_crs="native")
    assert set(found["id"]) <= set(ids) and len(found) >= 1


def test_append_is_idempotent(cat):
    fixes = make_fixes(500)
    a = cat.append_fixes(fixes, crs=CRS)
    b = cat.append_fixes(fixes.sample(frac=1.0, random_state=2), crs=CRS)  # same rows, other order
    assert a == b
    assert cat.sql("SELECT count(*) AS n FROM fixes")["n"].iloc[0] == 500
    assert len(cat.search(kind="fixes")) == len(a)


def test_schema_errors_name_the_problem(cat):
    good = make_fixes(20)
    with pytest.raises(ValueError, match=r"missing column\(s\) \['hdop'\]"):
        cat.append_fixes(good.drop(columns="hdop"))
    with pytest.raises(ValueError, match="unexpected column"):
        cat.append_fixes(good.assign(extra=1))
    with pytest.raises(ValueError, match="naive timestamps"):
        cat.append_fixes(good.assign(time=good["time"].dt.tz_localize(None)))
    with pytest.raises(ValueError, match="'seq' must be an integer"):
        cat.append_fixes(good.assign(seq=good["seq"].astype(float)))
    with pytest.raises(ValueError, match="'drifter' must hold strings"):
        cat.append_fixes(good.assign(drifter=17))
    assert cat.sql("SELECT count(*) AS n FROM fixes")["n"].iloc[0] == 0


def test_bad_rows_reject_the_whole_append_and_are_named(cat, tmp_path):
    fixes = make_fixes(50)
    fixes.loc[7, "mode"] = "sail"
    fixes.loc[11, "qc_flag"] = 5
    fixes.loc[13, "x"] = np.nan
    fixes.loc[14, ["x", "y", "lon", "lat"]] = np.nan
    fixes.loc[14, "qc_flag"] = 9  # a missing position flagged as missing is fine
    with pytest.raises(InvalidRowsError) as err:
        cat.append_fixes(fixes)
    assert err.value.rows == {7: "mode not one of ('drift', 'actuate', 'failsafe')",
                              11: "qc_flag not a QARTOD flag (1, 2, 3, 4, 9)",
                              13: "x not finite (only qc_flag 9 may lack a position)"}
    assert "row 7" in str(err.value) and "nothing appended" in str(err.value)
    assert not list((tmp_path / "store").rglob("*.parquet"))
    assert cat.sql("SELECT count(*) AS n FROM fixes")["n"].iloc[0] == 0
    # the caller's explicit split: drop the named rows, append the rest — none of them vanish
    ok = fixes.drop(index=list(err.value.rows))
    cat.append_fixes(ok)
    assert cat.sql("SELECT count(*) AS n FROM fixes")["n"].iloc[0] == 47
    assert cat.sql("SELECT count(*) AS n FROM fixes WHERE qc_flag = 9 AND x IS NULL")["n"].iloc[0] == 1


def test_parquet_files_carry_the_schema_and_small_row_groups(cat, tmp_path):
    cat.append_fixes(make_fixes(100_000, days=1).assign(drifter="17"))  # ~83k rows on 3 June, one file
    f = max((tmp_path / "store" / "tables" / "fixes").rglob("*.parquet"), key=lambda p: p.stat().st_size)
    pf = pq.ParquetFile(f)
    assert pf.schema_arrow.equals(FIXES, check_metadata=False)
    assert pf.metadata.num_row_groups >= 2
    st = [pf.metadata.row_group(i).column(3).statistics for i in range(pf.metadata.num_row_groups)]
    assert all(a.max <= b.min for a, b in zip(st, st[1:]))  # time-sorted: row groups do not overlap


def test_passive_rows_in_a_box_over_several_windows_equal_pandas_filter(cat):
    fixes = make_fixes(4000, seed=5)
    cat.append_fixes(fixes, crs=CRS)
    vel = make_velocities(fixes)
    cat.append_velocities(vel, crs=CRS)
    box = (620500.0, 4230500.0, 626000.0, 4236500.0)
    day0 = pd.Timestamp("2026-06-02T00:00:00Z")
    ebbs = [(day0 + pd.Timedelta(days=d, hours=6), day0 + pd.Timedelta(days=d, hours=12)) for d in range(4)]

    def in_windows(t):
        return np.logical_or.reduce([(t >= a) & (t <= b) for a, b in ebbs])

    got = cat.passive(box, ebbs, table="fixes")
    m = ((fixes["mode"] == "drift") & fixes["x"].between(box[0], box[2]) & fixes["y"].between(box[1], box[3])
         & in_windows(fixes["time"]))
    assert sorted(got["seq"]) == sorted(fixes.loc[m, "seq"]) and len(got) > 0
    assert set(got["mode"]) == {"drift"}

    got = cat.passive(box, ebbs, table="velocities", tide_phase="ebb", columns=["time", "u", "v"])
    m = (vel["x"].between(box[0], box[2]) & vel["y"].between(box[1], box[3]) & in_windows(vel["time"])
         & (vel["tide_phase"] == "ebb"))
    want = vel.loc[m].sort_values(["time", "drifter"])
    assert list(got.columns) == ["time", "u", "v"] and len(got) == len(want) > 0
    np.testing.assert_array_equal(np.sort(got["u"].to_numpy()), np.sort(want["u"].to_numpy()))

    lon = (float(fixes["lon"].quantile(0.2)), float(fixes["lat"].quantile(0.2)),
           float(fixes["lon"].quantile(0.8)), float(fixes["lat"].quantile(0.8)))
    got = cat.passive(lon, "2026-06-03", table="fixes", bbox_crs="lonlat")
    day = fixes["time"].dt.strftime("%Y-%m-%d") == "2026-06-03"
    m = (fixes["mode"] == "drift") & fixes["lon"].between(lon[0], lon[2]) & fixes["lat"].between(lon[1], lon[3]) & day
    assert sorted(got["seq"]) == sorted(fixes.loc[m, "seq"])
    with pytest.raises(ValueError, match="table must be one of"):
        cat.passive(box, ebbs, table="tracks")
    with pytest.raises(ValueError, match="no column tide_phase"):
        cat.passive(box, ebbs, table="fixes", tide_phase="ebb")
