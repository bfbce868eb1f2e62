"""Read-only queries on the index: asset search, one asset's row, lineage walks, free SQL and the
passive-row filter on the Parquet tables. Each function takes the catalog's index connection
provider (:mod:`catalog.connection`) and opens one read-only connection.

Units: times UTC; ``bbox`` of :func:`search` in degrees lon/lat (``bbox_crs="lonlat"``, the
default, as STAC tools) or metres of the assets' region CRS (``"native"``); ``bbox`` of
:func:`passive_sql` metres (``"native"``, its default: the x/y columns) or degrees (``"lonlat"``);
u/v of the velocities table m/s east/north.
"""

from __future__ import annotations

import difflib

import pandas as pd

from . import index as ix
from . import tables
from .args import check_bbox, check_lonlat, name_of, time_window


class UnknownAssetError(LookupError):
    """No asset with this id is registered."""


class UnknownRegionError(ValueError):
    """A search names a region no asset of the catalog has (e.g. ``walnut-grove`` for
    ``walnut_grove``); the message lists the regions that exist."""


def regions(index) -> list[str]:
    """The region ids the catalog's assets carry, sorted."""
    with index.reader() as con:
        rows = con.execute("SELECT DISTINCT region FROM assets WHERE region IS NOT NULL ORDER BY 1").fetchall()
    return [r[0] for r in rows]


def check_region(index, region) -> None:
    """:class:`UnknownRegionError` when no asset has ``region``, naming those that exist and
    the closest match. Called only when a region-filtered search came back empty, so a search
    that finds something costs nothing extra."""
    known = regions(index)
    if str(region) in known:
        return
    close = difflib.get_close_matches(str(region), known, n=1, cutoff=0.6)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    listed = ", ".join(known) if known else "none (no asset has a region yet)"
    raise UnknownRegionError(f"unknown region {str(region)!r} in catalog {index.root}{hint} "
                             f"(regions there: {listed}; pass one of them as region= / --region)")


def search(index, *, kind=None, time=None, bbox=None, region=None, drifter=None, tide_phase=None,
           path_variant=None, mission=None, bbox_crs: str = "lonlat", limit=None,
           flow_run_id=None) -> pd.DataFrame:
    """See :meth:`catalog.Catalog.search`."""
    if bbox_crs not in ("native", "lonlat"):
        raise ValueError(f"bbox_crs must be 'lonlat' (degrees, the default) or 'native' (metres of the "
                         f"region CRS), got {bbox_crs!r}")
    box = check_bbox(bbox)
    if box is not None and bbox_crs == "lonlat":
        check_lonlat(box)
    sql, params = ix.search_sql(
        kind=kind, time=time_window(time), bbox=box, bbox_crs=bbox_crs, limit=limit,
        region=region, drifter=drifter, tide_phase=name_of(tide_phase),
        path_variant=name_of(path_variant), mission=mission, flow_run_id=flow_run_id)
    with index.reader() as con:
        df = con.execute(sql, params).fetchdf()
    if df.empty and region is not None:
        check_region(index, region)
    return ix.decode_properties(df)


def get(index, asset_id: str) -> dict:
    """The asset's row as a dict (``properties`` decoded, NULLs as None); :class:`UnknownAssetError`."""
    with index.reader() as con:
        df = con.execute("SELECT * FROM assets WHERE id = ?", [str(asset_id)]).fetchdf()
    if df.empty:
        raise UnknownAssetError(f"no asset {asset_id!r} in catalog {index.root} "
                                "(list them with: driftnav catalog ls --catalog ROOT)")
    row = ix.decode_properties(df).iloc[0].to_dict()
    return {k: (None if not isinstance(v, (dict, list)) and pd.isna(v) else v) for k, v in row.items()}


def all_assets(index) -> pd.DataFrame:
    """Every asset's id, kind, uri, sha256 and size, ordered by id."""
    with index.reader() as con:
        return con.execute("SELECT id, kind, uri, sha256, size_bytes FROM assets ORDER BY id").fetchdf()


def lineage(index, asset_id: str, *, descendants: bool = False, max_depth: int = 64) -> pd.DataFrame:
    """See :meth:`catalog.Catalog.lineage`."""
    get(index, asset_id)
    with index.reader() as con:
        parts = [con.execute(ix.lineage_sql("up", max_depth), [asset_id]).fetchdf()]
        if descendants:
            parts.append(con.execute(ix.lineage_sql("down", max_depth), [asset_id]).fetchdf())
    parts = [p for p in parts if len(p)] or parts[:1]
    return pd.concat(parts, ignore_index=True)


def sql(index, query: str, params=None) -> pd.DataFrame:
    """See :meth:`catalog.Catalog.sql`."""
    return sql_typed(index, query, params)[0]


def sql_typed(index, query: str, params=None) -> tuple[pd.DataFrame, list[str]]:
    """The result of :func:`sql` and each column's DuckDB type name (``"DATE"``,
    ``"TIMESTAMP WITH TIME ZONE"``, ...): pandas gives a DATE and a naive TIMESTAMP the same
    dtype, so whoever prints values needs the type (:mod:`catalog.sqlout`)."""
    if not isinstance(query, str) or not query.strip():
        raise ValueError("sql: query must be a non-empty SQL string")
    with index.reader(views=True) as con:
        cur = con.execute(query, params or [])
        types = [str(d[1]) for d in (cur.description or [])]
        return cur.fetchdf(), types


def passive_sql(bbox=None, time=None, *, table: str = "velocities", bbox_crs: str = "native",
                tide_phase=None, drifter=None, region=None, mission=None, columns=None) -> tuple[str, list]:
    """SQL and parameters of :meth:`catalog.Catalog.passive` (see there). The time windows
    become OR-ed range filters and a ``date IN (…)`` partition filter, which DuckDB pushes into
    the Parquet scan (row-group min/max pruning); a join with a window table would scan
    everything."""
    if table not in tables.SCHEMAS:
        raise ValueError(f"table must be one of {sorted(tables.SCHEMAS)}, got {table!r}")
    if bbox_crs not in ("native", "lonlat"):
        raise ValueError(f"bbox_crs must be 'native' or 'lonlat', got {bbox_crs!r}")
    names = [f.name for f in tables.SCHEMAS[table]] + ["date"]
    cols = names if columns is None else list(columns)
    unknown = [c for c in cols if c not in names]
    if unknown:
        raise ValueError(f"columns {unknown} are not in table {table} ({names})")
    where, params = [], []
    if table == "fixes":
        where.append("mode = 'drift'")
    box = check_bbox(bbox)
    if box is not None:
        cx, cy = ("x", "y") if bbox_crs == "native" else ("lon", "lat")
        where.append(f"{cx} BETWEEN ? AND ? AND {cy} BETWEEN ? AND ?")
        params += [box[0], box[2], box[1], box[3]]
    if time is not None:
        windows = ([time_window(w) for w in time]
                   if isinstance(time, list) and time and isinstance(time[0], (tuple, list)) else [time_window(time)])
        days = sorted({str(d.date()) for a, b in windows for d in pd.date_range(a.floor("D"), b.floor("D"), freq="D")})
        where.append('"date" IN (' + ", ".join("?::DATE" for _ in days) + ")")
        params += days
        where.append("(" + " OR ".join("(time >= ? AND time <= ?)" for _ in windows) + ")")
        for a, b in windows:
            params += [a.floor("us").to_pydatetime(), b.floor("us").to_pydatetime()]
    for col, val in (("tide_phase", name_of(tide_phase)), ("drifter", drifter), ("region", region), ("mission", mission)):
        if val is not None:
            if col not in names:
                raise ValueError(f"table {table} has no column {col}")
            where.append(f"{col} = ?")
            params.append(str(val))
    query = f"SELECT {', '.join(chr(34) + c + chr(34) for c in cols)} FROM {table}"
    if where:
        query += " WHERE " + " AND ".join(where)
    return query + " ORDER BY time, drifter", params
