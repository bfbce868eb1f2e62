"""Catalog benchmark: bbox + time-window queries over 10 million GPS fixes in hive-partitioned
Parquet, and asset search over 100k catalog rows. Prints a table (median of several runs).

    .venv/bin/python benchmarks/catalog_queries.py                 # 10 M fixes, 100 k assets
    .venv/bin/python benchmarks/catalog_queries.py --fixes 1000000 --assets 20000 --runs 3   # quick

Also times a full store verification (re-hash of every asset, ``driftnav catalog verify``) and
one registration on a local root and on an fsspec root (writer lock + index round trip).
Data is generated under /tmp (``--data``), never in the repository, and reused when present
with the same sizes. Targets: passive-fix query < 1 s on 2 cores, search < 100 ms.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from catalog import Catalog  # noqa: E402
from catalog.index import KINDS  # noqa: E402

CRS = "EPSG:32610"
X0, Y0, SIDE = 615000.0, 4225000.0, 20000.0  # a 20 km x 20 km box around Walnut Grove (UTM 10N, m)
START = pd.Timestamp("2026-06-01T00:00:00Z")
FIX_EVERY_S = 2.0
DRIFTERS = 40


def fleet_day(day: int, n_rows: int, rng: np.random.Generator) -> pd.DataFrame:
    """One UTC day of fixes: DRIFTERS drifters, a fix every 2 s each, positions a correlated
    random walk (about 0.3 m/s) reflected into the box, ~20 % of fixes in actuated bursts."""
    from pyproj import Transformer

    per = int(np.ceil(n_rows / DRIFTERS))
    t0 = START + pd.Timedelta(days=day)
    steps = rng.normal(0.0, 0.6, size=(DRIFTERS, per, 2)) + np.array([0.25, -0.15]) * FIX_EVERY_S
    start = rng.uniform(0, SIDE, size=(DRIFTERS, 1, 2))
    pos = np.abs((start + np.cumsum(steps, axis=1)) % (2 * SIDE) - SIDE)  # reflect into [0, SIDE]
    burst = rng.random((DRIFTERS, per // 150 + 1)) < 0.2  # 5-minute bursts of actuation
    actuate = np.repeat(burst, 150, axis=1)[:, :per]
    x = (X0 + pos[..., 0]).ravel()[:n_rows]
    y = (Y0 + pos[..., 1]).ravel()[:n_rows]
    lon, lat = Transformer.from_crs(CRS, "EPSG:4326", always_xy=True).transform(x, y)
    seq = np.tile(np.arange(per, dtype="int64"), DRIFTERS)[:n_rows] + day * 100_000
    off = (np.tile(np.arange(per), DRIFTERS)[:n_rows] * FIX_EVERY_S * 1e6).astype("int64")
    time_ = pd.to_datetime(t0.value // 1000 + off, unit="us", utc=True)
    return pd.DataFrame({
        "drifter": pd.array(np.repeat([f"{i:02d}" for i in range(DRIFTERS)], per)[:n_rows], dtype="str"),
        "boot_id": "boot-1", "seq": seq, "time": time_, "x": x, "y": y, "lon": lon, "lat": lat,
        "mode": np.where(actuate.ravel()[:n_rows], "actuate", "drift"),
        "hdop": rng.uniform(0.6, 2.5, n_rows).astype("float32"), "region": "walnut_grove",
        "mission": f"m-{day:02d}", "qc_flag": np.ones(n_rows, dtype="uint8"),
    })


def populate_fixes(cat: Catalog, total: int) -> float:
    per_day = int(DRIFTERS * 86400 / FIX_EVERY_S)  # 1.728 M
    rng = np.random.default_rng(0)
    t = time.perf_counter()
    day, left = 0, total
    while left > 0:
        n = min(per_day, left)
        cat.append_fixes(fleet_day(day, n, rng), crs=CRS, flow_run_id=f"collect-{day}")
        left -= n
        day += 1
    return time.perf_counter() - t


def populate_assets(cat: Catalog, total: int) -> float:
    """``total`` asset rows through the normal batch path (index rows for stored-object URIs; the
    object bytes themselves are not written — the search does not read them)."""
    rng = np.random.default_rng(1)
    t = time.perf_counter()
    chunk = 20_000
    for c0 in range(0, total, chunk):
        with cat.batch() as b:
            for i in range(c0, min(total, c0 + chunk)):
                kind = KINDS[i % len(KINDS)]
                sha = hashlib.sha256(f"bench-asset-{i}".encode()).hexdigest()
                x, y = X0 + rng.uniform(0, SIDE), Y0 + rng.uniform(0, SIDE)
                w = rng.uniform(50, 5000)
                ts = START + pd.Timedelta(minutes=int(rng.integers(0, 60 * 24 * 90)))
                b.register_stored(f"{cat.store.url(cat.store.object_key(sha, '.json'))}", sha, 1000, kind, ".json",
                                  crs=CRS, bbox=(x, y, x + w, y + w), bbox_lonlat=(-121.6, 38.1, -121.5, 38.3),
                                  time_start=ts, time_end=ts + pd.Timedelta(hours=int(rng.integers(0, 30))),
                                  drifter=str(int(rng.integers(0, 40))), region="walnut_grove",
                                  tide_phase=["ebb-1", "flood-1", "ebb-2", "flood-2"][int(rng.integers(0, 4))])
    return time.perf_counter() - t


def timed(fn, runs: int):
    out, ts = None, []
    for _ in range(runs):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts), min(ts), out


PASSIVE = """
SELECT drifter, time, x, y FROM fixes
WHERE mode = 'drift' AND x BETWEEN ? AND ? AND y BETWEEN ? AND ? AND time >= ? AND time < ?
"""

# the ebb of each day of a week (06:00-12:00 UTC), as one query with a window join
EBB_WEEK = """
WITH w(t0, t1) AS (SELECT t + INTERVAL 6 HOUR, t + INTERVAL 12 HOUR FROM range(?::TIMESTAMPTZ, ?::TIMESTAMPTZ, INTERVAL 1 DAY) r(t))
SELECT f.drifter, f.time, f.x, f.y FROM fixes f JOIN w ON f.time >= w.t0 AND f.time < w.t1
WHERE f.mode = 'drift' AND f.x BETWEEN ? AND ? AND f.y BETWEEN ? AND ?
  AND f.time >= ? AND f.time < ?
"""

# passive velocities by central differences of consecutive drift fixes of one drifter
VELOCITY = """
WITH p AS (
  SELECT drifter, time, x, y,
         lag(x) OVER w AS x0, lead(x) OVER w AS x1, lag(y) OVER w AS y0, lead(y) OVER w AS y1,
         lag(time) OVER w AS t0, lead(time) OVER w AS t1
  FROM fixes
  WHERE mode = 'drift' AND x BETWEEN ? AND ? AND y BETWEEN ? AND ? AND time >= ? AND time < ?
  WINDOW w AS (PARTITION BY drifter ORDER BY time))
SELECT drifter, time, x, y, (x1 - x0) / epoch(t1 - t0) AS u, (y1 - y0) / epoch(t1 - t0) AS v
FROM p WHERE epoch(t1 - t0) <= 4.0 * 1.01
"""


def registration_rows(data: Path, n: int) -> list[tuple]:
    """Median and best seconds of one small registration on a local root and on an fsspec
    (``dir://``) root, where each registration takes the writer lock, downloads the index,
    commits and uploads it (catalog.connection.RemoteIndex): the price of a remote writer."""
    out = []
    for label, make in (("local root", lambda r: Catalog(r)),
                        ("fsspec dir:// (lock+download+upload)",
                         lambda r: Catalog("dir://", path=str(r), target_protocol="file",
                                           target_options={"auto_mkdir": True}))):
        root = data / f"writes-{label.split()[0]}"
        shutil.rmtree(root, ignore_errors=True)
        root.mkdir(parents=True)
        cat = make(root)
        cat.register_bytes({"warm-up": True}, "mission")
        times = []
        for i in range(n):
            t0 = time.perf_counter()
            cat.register_bytes({"i": i}, "log_chunk", drifter=str(i % 7))
            times.append(time.perf_counter() - t0)
        out.append((f"register one asset: {label}", statistics.median(times), min(times), n))
        shutil.rmtree(root, ignore_errors=True)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fixes", type=int, default=10_000_000)
    ap.add_argument("--assets", type=int, default=100_000)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--data", default="/tmp/driftnav-bench-catalog")
    ap.add_argument("--fresh", action="store_true", help="regenerate the data")
    ap.add_argument("--writes", type=int, default=20, help="registrations timed per root kind (local, fsspec dir://)")
    args = ap.parse_args(argv)
    data = Path(args.data)
    if str(data.resolve()).startswith(str(Path(__file__).resolve().parents[1])):
        raise SystemExit("benchmark data must live outside the repository (use /tmp)")
    stamp = data / "bench.json"
    want = {"fixes": args.fixes, "assets": args.assets}
    gen = {}
    if args.fresh or not stamp.exists() or json.loads(stamp.read_text()) != want:
        shutil.rmtree(data, ignore_errors=True)
        fixes_cat = Catalog(data / "fixes")
        gen["write fixes"] = populate_fixes(fixes_cat, args.fixes)
        assets_cat = Catalog(data / "assets")
        gen["register assets"] = populate_assets(assets_cat, args.assets)
        stamp.write_text(json.dumps(want))
    fixes_cat = Catalog(data / "fixes")
    assets_cat = Catalog(data / "assets")

    n = int(fixes_cat.sql("SELECT count(*) AS n FROM fixes")["n"].iloc[0])
    files = len(list((data / "fixes" / "tables" / "fixes").rglob("*.parquet")))
    size = sum(p.stat().st_size for p in (data / "fixes" / "tables").rglob("*.parquet"))
    box = [X0 + 8000, X0 + 11000, Y0 + 8000, Y0 + 11000]  # a 3 km x 3 km box
    n_days = -(-args.fixes // int(DRIFTERS * 86400 / FIX_EVERY_S))
    day2 = START + pd.Timedelta(days=min(2, n_days - 1))
    t6 = [(day2 + pd.Timedelta(hours=6)).to_pydatetime(), (day2 + pd.Timedelta(hours=12)).to_pydatetime()]
    week = [START.to_pydatetime(), (START + pd.Timedelta(days=7)).to_pydatetime()]

    rows = []

    def q(label, sql, params, cat=fixes_cat):
        med, best, df = timed(lambda: cat.sql(sql, params), args.runs)
        rows.append((label, med, best, len(df)))
        return df

    passive = q("passive fixes: 3x3 km box, 6 h window", PASSIVE, box + t6)
    # brute-force check of the same query on the day's partition in pandas
    day = pd.read_parquet(data / "fixes" / "tables" / "fixes" / f"date={day2:%Y-%m-%d}")
    m = ((day["mode"] == "drift") & day["x"].between(box[0], box[1]) & day["y"].between(box[2], box[3])
         & (day["time"] >= pd.Timestamp(t6[0])) & (day["time"] < pd.Timestamp(t6[1])))
    assert int(m.sum()) == len(passive), (int(m.sum()), len(passive))
    q("passive fixes: box, ebb of 7 days (SQL join)", EBB_WEEK, week + box + week)
    ebbs = [(START + pd.Timedelta(days=d, hours=6), START + pd.Timedelta(days=d, hours=12) - pd.Timedelta(microseconds=1))
            for d in range(7)]
    med, best, df = timed(lambda: fixes_cat.passive((box[0], box[2], box[1], box[3]), ebbs, table="fixes",
                                                    columns=["drifter", "time", "x", "y"]), args.runs)
    rows.append(("passive fixes: box, ebb of 7 days (Catalog.passive)", med, best, len(df)))
    q("passive velocities (window fn): box, 6 h", VELOCITY, box + t6)
    q("passive fixes: whole area, 1 h window", PASSIVE, [X0, X0 + SIDE, Y0, Y0 + SIDE, t6[0], t6[0] + pd.Timedelta(hours=1)])

    na = len(assets_cat.search(limit=None)) if args.assets <= 200_000 else args.assets

    def s(label, **kw):
        med, best, df = timed(lambda: assets_cat.search(**kw), args.runs)
        rows.append((label, med, best, len(df)))

    s("search: kind + drifter + one day", kind="deployment", drifter=17, time=(day2, day2 + pd.Timedelta(days=1)))
    s("search: bbox (native) + week", bbox=(X0 + 5000, Y0 + 5000, X0 + 6000, Y0 + 6000), bbox_crs="native",
      time=(week[0], week[1]))
    s("search: kind=policy, tide phase", kind="policy", tide_phase="ebb-1", limit=1000)

    med, best, checks = timed(lambda: assets_cat.verify_all(), max(1, args.runs // 2))
    rows.append(("verify: re-hash every asset of the store", med, best, len(checks)))
    rows += registration_rows(data, args.writes)

    import duckdb

    print(f"# catalog benchmark — {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}, duckdb {duckdb.__version__}, "
          f"{os.cpu_count()} CPUs, median of {args.runs} runs (each opens its own read-only connection)")
    print(f"# fixes: {n:,} rows in {files} Parquet files ({size / 1e6:.0f} MB); assets: {na:,} rows")
    for k, v in gen.items():
        print(f"# generation: {k} {v:.1f} s")
    print(f"| {'query':<55} | {'median s':>9} | {'best s':>8} | {'rows':>9} |")
    print(f"|{'-' * 57}|{'-' * 11}|{'-' * 10}|{'-' * 11}|")
    for label, med, best, nrows in rows:
        print(f"| {label:<55} | {med:9.3f} | {best:8.3f} | {nrows:9,d} |")


if __name__ == "__main__":
    main()
