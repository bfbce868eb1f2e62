"""The catalog index: an embedded DuckDB database file (``<root>/catalog.duckdb``).

Tables
- ``assets``: one row per artifact. ``id`` = ``"<kind>:<first 16 hex of sha256>"`` — derived from
  the content, so registering the same artifact twice yields the same id and no new row; the
  kind is part of the id because the same bytes may legitimately play two roles. ``time_start``/
  ``time_end`` are TIMESTAMPTZ (UTC); ``xmin..ymax`` is the bbox in the region CRS (metres) and
  ``lon_min..lat_max`` the same box in EPSG:4326 degrees; ``properties`` is JSON.
- ``lineage``: edges child ``asset_id`` derived from ``parent_id`` (``relation``), with the flow
  run and code version that made them; primary key (asset_id, parent_id, relation), so repeated
  edges are dropped. The first registration of an asset wins; re-registering only adds edges.
- Views ``fixes`` and ``velocities`` (temporary, created per connection): the hive-partitioned
  Parquet under ``<root>/tables/<name>/date=…/``; an empty typed SELECT while no file exists.

Concurrency: one writer (the flow process). A connection is opened only for one operation and
closed at once: read-write for exactly one registration transaction, read-only for queries.
DuckDB's file lock makes readers and the writer exclude each other; whoever finds the file locked
retries with jittered exponential back-off (up to ``timeout`` s). Every registration is a single
transaction, so a reader sees the catalog before or after it, never in between.

No DuckDB extension is loaded at run time (autoload/autoinstall are off; there may be no
network): bboxes and distances are plain DOUBLE columns and SQL arithmetic.
"""

from __future__ import annotations

import contextlib
import json
import random
import time
from typing import Iterator

import duckdb
import pandas as pd

from .tables import SCHEMAS, duckdb_columns

SCHEMA_VERSION = "1"

KINDS = (
    "forecast", "regrid", "mask", "policy", "policy_file", "deployment", "mission",
    "log_chunk", "fixes", "trajectory", "velocities", "analysis", "figure",
    "layers", "config",  # the GIS layers and region config a run read: lineage ends there
    "hydro_run",  # an ANUGA shallow-water run (.sww): the truth or a forecast
    # a network region's policy in water-only tiles (catalog/tiled.py): the tile index the solve
    # cut, one policy_tile per tile x map, one tiled_policy parent (its policy.json) per policy
    "tile_index", "policy_tile", "tiled_policy",
)

ASSET_COLUMNS = [
    ("id", "VARCHAR PRIMARY KEY"),
    ("kind", "VARCHAR NOT NULL"),
    ("uri", "VARCHAR NOT NULL"),
    ("sha256", "VARCHAR NOT NULL"),
    ("size_bytes", "BIGINT"),
    ("media_type", "VARCHAR"),
    ("time_start", "TIMESTAMPTZ"),
    ("time_end", "TIMESTAMPTZ"),
    ("xmin", "DOUBLE"), ("ymin", "DOUBLE"), ("xmax", "DOUBLE"), ("ymax", "DOUBLE"),
    ("lon_min", "DOUBLE"), ("lat_min", "DOUBLE"), ("lon_max", "DOUBLE"), ("lat_max", "DOUBLE"),
    ("crs", "VARCHAR"),
    ("region", "VARCHAR"),
    ("tide_phase", "VARCHAR"),
    ("path_variant", "VARCHAR"),
    ("drifter", "VARCHAR"),
    ("mission", "VARCHAR"),
    ("flow_run_id", "VARCHAR"),
    ("code_version", "VARCHAR"),
    ("created", "TIMESTAMPTZ NOT NULL"),
    ("properties", "JSON"),
]
ASSET_NAMES = [c for c, _ in ASSET_COLUMNS]
LINEAGE_NAMES = ["asset_id", "parent_id", "flow_run_id", "code_version", "relation"]

_DDL = [
    "CREATE TABLE IF NOT EXISTS meta (key VARCHAR PRIMARY KEY, value VARCHAR)",
    "CREATE TABLE IF NOT EXISTS assets (" + ", ".join(f"{c} {t}" for c, t in ASSET_COLUMNS) + ")",
    """CREATE TABLE IF NOT EXISTS lineage (
        asset_id VARCHAR NOT NULL, parent_id VARCHAR NOT NULL, flow_run_id VARCHAR,
        code_version VARCHAR, relation VARCHAR NOT NULL, PRIMARY KEY (asset_id, parent_id, relation))""",
    "CREATE INDEX IF NOT EXISTS lineage_parent ON lineage (parent_id)",
]

_CONFIG = {"autoinstall_known_extensions": False, "autoload_known_extensions": False}
_RETRY_MARKERS = ("could not set lock", "conflicting lock", "different configuration")


class CatalogBusyError(RuntimeError):
    """The database stayed locked by another process for longer than the retry timeout."""


def asset_id(kind: str, sha256: str) -> str:
    """The id of an artifact of ``kind`` with content hash ``sha256``."""
    return f"{kind}:{sha256[:16]}"


def check_kind(kind: str) -> str:
    if kind not in KINDS:
        raise ValueError(f"unknown asset kind {kind!r}; known kinds: {', '.join(KINDS)}")
    return kind


def connect_with_retry(path: str, *, read_only: bool, timeout: float = 30.0) -> duckdb.DuckDBPyConnection:
    """Open the DuckDB file, retrying with jittered exponential back-off (5 ms doubling to
    250 ms) while another process holds its lock; :class:`CatalogBusyError` after ``timeout`` s.
    Hand-written because DuckDB fails at once on a held lock and has no wait option."""
    deadline = time.monotonic() + timeout
    delay = 0.005
    while True:
        try:
            con = duckdb.connect(path, read_only=read_only, config=dict(_CONFIG))
            con.execute("SET TimeZone = 'UTC'")
            return con
        except (duckdb.IOException, duckdb.ConnectionException, duckdb.InvalidInputException) as exc:
            msg = str(exc).lower()
            if not any(m in msg for m in _RETRY_MARKERS):
                raise
            if time.monotonic() > deadline:
                raise CatalogBusyError(f"catalog database {path} is locked by another process "
                                       f"for more than {timeout} s: {exc}") from exc
            time.sleep(delay * (0.5 + random.random()))
            delay = min(delay * 2, 0.25)


def create_schema(con: duckdb.DuckDBPyConnection) -> None:
    """Create the tables if missing (idempotent; cheap no-op on an existing catalog)."""
    if con.execute("SELECT count(*) FROM duckdb_tables() WHERE table_name = 'assets'").fetchone()[0]:
        return
    for stmt in _DDL:
        con.execute(stmt)
    con.execute("INSERT INTO meta VALUES ('schema_version', ?) ON CONFLICT DO NOTHING", [SCHEMA_VERSION])


def create_table_views(con: duckdb.DuckDBPyConnection, store) -> None:
    """Temporary views ``fixes``/``velocities`` over the store's Parquet partitions.

    Temporary (per connection) rather than stored in the file because the Parquet location
    depends on where the store is mounted; a read-only connection may create temp views."""
    if not store.is_local:
        con.register_filesystem(store.fs)
    for name in SCHEMAS:
        cols = duckdb_columns(name)
        names = ", ".join(f'"{c}"' for c, _ in cols)
        pattern_key = f"tables/{name}/date=*/*.parquet"
        if store.glob(pattern_key):
            glob = store.full_path(pattern_key) if store.is_local else store.url(pattern_key)
            body = (f"SELECT {names}, \"date\" FROM read_parquet({_sql_str(glob)}, "
                    "hive_partitioning = true, hive_types = {'date': DATE})")
        else:
            typed = ", ".join(f'CAST(NULL AS {t}) AS "{c}"' for c, t in cols)
            body = f'SELECT {typed}, CAST(NULL AS DATE) AS "date" WHERE false'
        con.execute(f"CREATE OR REPLACE TEMP VIEW {name} AS {body}")


def _sql_str(s: str) -> str:
    return "'" + s.replace("'", "''") + "'"


def insert_assets(con, rows: list[dict], edges: list[dict]) -> list[str]:
    """Insert asset rows and lineage edges inside the caller's transaction; rows whose id
    exists are skipped (idempotent), edges are deduplicated. Returns the ids of new rows.

    Raises ValueError when an id exists with a different sha256 (a 64-bit prefix collision)
    or when an edge names a parent that is not registered."""
    new_ids: list[str] = []
    if rows:
        df = pd.DataFrame(rows, columns=ASSET_NAMES).drop_duplicates("id", keep="first")
        con.register("_new_assets", df[["id", "sha256"]])
        clash = con.execute(
            "SELECT n.id, a.sha256, n.sha256 FROM _new_assets n JOIN assets a USING (id) "
            "WHERE a.sha256 <> n.sha256").fetchall()
        if clash:
            raise ValueError(f"asset id collision: {clash[0][0]} is registered with sha256 "
                             f"{clash[0][1]}, not {clash[0][2]}")
        existing = {r[0] for r in con.execute("SELECT id FROM _new_assets n JOIN assets a USING (id)").fetchall()}
        con.unregister("_new_assets")
        df = df[~df["id"].isin(existing)]
        if len(df):
            df = df.copy()
            for c in ("time_start", "time_end", "created"):
                df[c] = pd.to_datetime(df[c], utc=True)
            df["properties"] = df["properties"].astype(object)
            con.register("_ins_assets", df)
            cols = ", ".join(ASSET_NAMES[:-1])
            con.execute(f"INSERT INTO assets ({cols}, properties) "
                        f"SELECT {cols}, CAST(properties AS JSON) FROM _ins_assets")
            con.unregister("_ins_assets")
            new_ids = df["id"].tolist()
    if edges:
        e = pd.DataFrame(edges, columns=LINEAGE_NAMES).drop_duplicates(["asset_id", "parent_id", "relation"])
        e = e.astype(object).where(e.notna(), None)
        con.register("_new_edges", e)
        missing = con.execute(
            "SELECT DISTINCT parent_id FROM _new_edges WHERE parent_id NOT IN (SELECT id FROM assets)"
        ).fetchall()
        if missing:
            con.unregister("_new_edges")
            raise ValueError(f"derived_from names unregistered asset(s): {sorted(m[0] for m in missing)}")
        con.execute(
            "INSERT INTO lineage SELECT asset_id, parent_id, flow_run_id, code_version, relation "
            "FROM _new_edges n WHERE NOT EXISTS (SELECT 1 FROM lineage l WHERE l.asset_id = n.asset_id "
            "AND l.parent_id = n.parent_id AND l.relation = n.relation)")
        con.unregister("_new_edges")
    return new_ids


def search_sql(*, kind=None, time=None, bbox=None, bbox_crs="native", limit=None, **equals) -> tuple[str, list]:
    """SQL + parameters for an asset search. ``time`` is a (start, end) pair of UTC timestamps
    (closed interval), ``bbox`` (xmin, ymin, xmax, ymax) in metres of the assets' CRS
    (``bbox_crs="native"``) or degrees (``"lonlat"``); assets overlapping both are returned."""
    where, params = [], []
    if kind is not None:
        kinds = [kind] if isinstance(kind, str) else list(kind)
        for k in kinds:
            check_kind(k)
        where.append("kind IN (" + ", ".join("?" for _ in kinds) + ")")
        params += kinds
    for col, val in equals.items():
        if val is not None:
            where.append(f"{col} = ?")
            params.append(str(val))
    if time is not None:
        start, end = time
        where.append("time_start <= ? AND time_end >= ?")
        params += [end.floor("us").to_pydatetime(), start.floor("us").to_pydatetime()]
    if bbox is not None:
        cols = ("xmin", "ymin", "xmax", "ymax") if bbox_crs == "native" else ("lon_min", "lat_min", "lon_max", "lat_max")
        x0, y0, x1, y1 = cols
        where.append(f"{x0} <= ? AND {x1} >= ? AND {y0} <= ? AND {y1} >= ?")
        params += [float(bbox[2]), float(bbox[0]), float(bbox[3]), float(bbox[1])]
    sql = "SELECT * FROM assets"
    if where:
        sql += " WHERE " + " AND ".join(where)
    sql += " ORDER BY time_start NULLS LAST, id"
    if limit is not None:
        sql += f" LIMIT {int(limit)}"
    return sql, params


def lineage_sql(direction: str, max_depth: int) -> str:
    """Recursive SQL walking lineage edges from ``?`` towards ancestors (``up``) or descendants
    (``down``), keeping the shortest depth of every edge (diamonds appear once)."""
    if direction == "up":
        start, step, rel_id, via = "asset_id", "l.asset_id = w.parent_id", "parent_id", "asset_id"
    else:
        start, step, rel_id, via = "parent_id", "l.parent_id = w.asset_id", "asset_id", "parent_id"
    label = "ancestor" if direction == "up" else "descendant"
    return f"""
    WITH RECURSIVE w(asset_id, parent_id, relation, flow_run_id, code_version, depth) AS (
        SELECT asset_id, parent_id, relation, flow_run_id, code_version, 1 FROM lineage WHERE {start} = ?
        UNION
        SELECT l.asset_id, l.parent_id, l.relation, l.flow_run_id, l.code_version, w.depth + 1
        FROM lineage l JOIN w ON {step} WHERE w.depth < {int(max_depth)}
    ), e AS (
        SELECT asset_id, parent_id, relation, any_value(flow_run_id) AS flow_run_id,
               any_value(code_version) AS code_version, min(depth) AS depth
        FROM w GROUP BY asset_id, parent_id, relation
    )
    SELECT '{label}' AS direction, e.depth, e.{rel_id} AS id, e.{via} AS via, e.relation,
           e.flow_run_id, e.code_version, a.kind, a.region, a.tide_phase, a.path_variant,
           a.drifter, a.mission, a.time_start, a.time_end, a.uri
    FROM e LEFT JOIN assets a ON a.id = e.{rel_id}
    ORDER BY e.depth, a.kind, id, via
    """


def decode_properties(df: pd.DataFrame) -> pd.DataFrame:
    """``properties`` JSON text -> dicts (None stays None)."""
    if "properties" in df.columns:
        df["properties"] = [json.loads(p) if isinstance(p, str) else p for p in df["properties"]]
    return df


@contextlib.contextmanager
def transaction(con) -> Iterator:
    """BEGIN … COMMIT, ROLLBACK on any error (then re-raise)."""
    con.execute("BEGIN TRANSACTION")
    try:
        yield con
    except BaseException:
        con.execute("ROLLBACK")
        raise
    con.execute("COMMIT")
