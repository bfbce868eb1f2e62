"""The catalog API: register artifacts, search them, open them (verified), walk their lineage.

Everything is in UTC, metres (region CRS bboxes) and degrees (lon/lat bboxes). ``Catalog(root)``
keeps artifacts in a content-addressed :class:`~catalog.store.Store` and their metadata in the
DuckDB index (:mod:`catalog.index`). Module-level ``search/open/lineage/sql`` use the default
catalog: env ``DRIFTNAV_CATALOG`` (a path or an fsspec URL), else ``./driftnav-data/catalog``.

Remote roots (``s3://…``): artifacts and Parquet go to the object store directly; DuckDB cannot
write a database file on an object store, so the index file is downloaded to a local cache,
changed in one transaction and uploaded again with a single PUT (one writer, as everywhere);
readers refresh their cached copy when the remote object changed.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import functools
import hashlib
import io
import json
import os
import tempfile
from pathlib import Path

import pandas as pd

from . import index as ix
from . import tables
from .store import CorruptArtifactError, Store, artifact_suffix, sha256_bytes
from tasks.ncio import NETCDF_LOCK

DEFAULT_ROOT = "./driftnav-data/catalog"  # the workspace default of flows/
ENV_VAR = "DRIFTNAV_CATALOG"
DB_NAME = "catalog.duckdb"

MEDIA_TYPES = {
    ".nc": "application/x-netcdf",
    ".nc4": "application/x-netcdf",
    ".parquet": "application/vnd.apache.parquet",
    ".json": "application/json",
    ".geojson": "application/geo+json",
    ".gpkg": "application/geopackage+sqlite3",
    ".csv": "text/csv",
    ".tif": "image/tiff; application=geotiff",
    ".tiff": "image/tiff; application=geotiff",
    ".png": "image/png",
    ".svg": "image/svg+xml",
    ".html": "text/html",
    ".yaml": "application/yaml",
    ".yml": "application/yaml",
}


class UnknownAssetError(LookupError):
    """No asset with this id is registered."""


def media_type_of(suffix: str) -> str:
    return MEDIA_TYPES.get(suffix.lower(), "application/octet-stream")


# --- argument normalisation ------------------------------------------------------------------
def to_utc(value, name: str = "time") -> pd.Timestamp | None:
    """A UTC ``pd.Timestamp`` from an aware datetime/Timestamp, an ISO string with offset, or a
    ``date`` (its 00:00 UTC). Naive datetimes are rejected: driftnav never guesses a zone."""
    if value is None:
        return None
    if isinstance(value, _dt.date) and not isinstance(value, _dt.datetime):
        return pd.Timestamp(value.year, value.month, value.day, tz="UTC")
    if isinstance(value, str):
        s = value.strip().replace("Z", "+00:00")
        try:
            if len(s) == 10:
                return to_utc(_dt.date.fromisoformat(s), name)
            value = _dt.datetime.fromisoformat(s)
        except ValueError:
            raise ValueError(f"{name}: cannot parse {value!r} as an ISO date/time") from None
    try:
        ts = pd.Timestamp(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a datetime, date or ISO string, got {value!r}") from None
    if ts.tzinfo is None:
        raise ValueError(f"{name}: {value!r} is naive; pass a timezone-aware (UTC) time")
    return ts.tz_convert("UTC")


def time_window(time) -> tuple[pd.Timestamp, pd.Timestamp] | None:
    """Closed UTC interval for a search: a (start, end) pair; a single instant (start = end);
    a ``date`` or ``"YYYY-MM-DD"`` = that whole UTC day."""
    if time is None:
        return None
    if isinstance(time, (tuple, list)):
        if len(time) != 2:
            raise ValueError(f"time: expected a (start, end) pair, got {time!r}")
        start, end = to_utc(time[0], "time start"), to_utc(time[1], "time end")
        if _is_day(time[1]):
            end = end + pd.Timedelta(days=1) - pd.Timedelta(microseconds=1)
        if end < start:
            raise ValueError(f"time: end {end} is before start {start}")
        return start, end
    start = to_utc(time)
    if _is_day(time):
        return start, start + pd.Timedelta(days=1) - pd.Timedelta(microseconds=1)
    return start, start


def _is_day(v) -> bool:
    return (isinstance(v, _dt.date) and not isinstance(v, _dt.datetime)) or (isinstance(v, str) and len(v.strip()) == 10)


def check_bbox(bbox, name: str = "bbox") -> tuple[float, float, float, float] | None:
    if bbox is None:
        return None
    try:
        b = tuple(float(v) for v in bbox)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected (xmin, ymin, xmax, ymax), got {bbox!r}") from None
    if len(b) != 4 or not all(pd.notna(v) and abs(v) != float("inf") for v in b):
        raise ValueError(f"{name}: expected 4 finite numbers (xmin, ymin, xmax, ymax), got {bbox!r}")
    if b[2] < b[0] or b[3] < b[1]:
        raise ValueError(f"{name}: needs xmin <= xmax and ymin <= ymax, got {bbox!r}")
    return b


@functools.lru_cache(maxsize=32)
def normalise_crs(crs: str) -> str:
    """``"EPSG:nnnn"`` when the CRS has an EPSG code, else its string form."""
    from pyproj import CRS

    try:
        c = CRS.from_user_input(crs)
    except Exception as exc:  # pyproj raises CRSError
        raise ValueError(f"crs: {crs!r} is not a coordinate reference system pyproj knows: {exc}") from None
    epsg = c.to_epsg()
    return f"EPSG:{epsg}" if epsg else c.to_string()


@functools.lru_cache(maxsize=32)
def _to_lonlat(crs: str):
    from pyproj import Transformer

    return Transformer.from_crs(crs, "EPSG:4326", always_xy=True)


def bbox_to_lonlat(bbox, crs: str) -> tuple[float, float, float, float]:
    """Lon/lat box (degrees) enclosing a projected box (metres); edges densified (21 points
    each) because straight projected edges are curved in lon/lat."""
    t = _to_lonlat(normalise_crs(crs))
    return tuple(float(v) for v in t.transform_bounds(*bbox, densify_pts=21))


def _name(v):
    """A TidePhase/PathVariant (or anything with ``.name``) -> its name; strings pass."""
    if v is None or isinstance(v, str):
        return v
    return getattr(v, "name", str(v))


def _derived_edges(derived_from) -> list[tuple[str, str]]:
    """``derived_from`` as (parent_id, relation) pairs: ids, (id, relation) pairs or {id: relation}."""
    if derived_from is None:
        return []
    if isinstance(derived_from, str):
        derived_from = [derived_from]
    if isinstance(derived_from, dict):
        return [(str(k), str(v)) for k, v in derived_from.items()]
    out = []
    for d in derived_from:
        if isinstance(d, str):
            out.append((d, "derived_from"))
        elif isinstance(d, (tuple, list)) and len(d) == 2:
            out.append((str(d[0]), str(d[1])))
        else:
            raise ValueError(f"derived_from: expected asset ids or (id, relation) pairs, got {d!r}")
    return out


# --- the catalog -----------------------------------------------------------------------------
class Batch:
    """Registrations collected and committed in one transaction (see :meth:`Catalog.batch`)."""

    def __init__(self, catalog: "Catalog"):
        self.catalog = catalog
        self.rows: list[dict] = []
        self.edges: list[dict] = []
        self.ids: list[str] = []

    def register(self, path, kind: str, **meta) -> str:
        ix.check_kind(kind)
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"register: path {str(path)!r} is not an existing file")
        sha, uri = self.catalog.store.put_file(path)
        return self._add(kind, sha, uri, path.stat().st_size, artifact_suffix(path), meta)

    def register_bytes(self, data, kind: str, *, suffix: str = ".json", **meta) -> str:
        ix.check_kind(kind)
        if isinstance(data, (dict, list)):
            data = canonical_json(data)
            suffix = ".json"
        if not isinstance(data, (bytes, bytearray)):
            raise ValueError(f"register_bytes: data must be bytes or a JSON-able dict/list, got {type(data).__name__}")
        sha, uri = self.catalog.store.put_bytes(bytes(data), suffix=suffix)
        return self._add(kind, sha, uri, len(data), suffix, meta)

    def register_stored(self, uri: str, sha256: str, size: int, kind: str, suffix: str, **meta) -> str:
        """Index an object already written into the store (table partitions)."""
        ix.check_kind(kind)
        return self._add(kind, sha256, uri, size, suffix, meta)

    def _add(self, kind, sha, uri, size, suffix, meta) -> str:
        row, parents = self.catalog._row(kind, sha, uri, size, suffix, **meta)
        self.rows.append(row)
        for parent, relation in parents:
            self.edges.append({"asset_id": row["id"], "parent_id": parent, "relation": relation,
                               "flow_run_id": row["flow_run_id"], "code_version": row["code_version"]})
        self.ids.append(row["id"])
        return row["id"]


def dataset_metadata(ds) -> dict:
    """Catalog metadata found in a driftnav dataset's attributes (docs/interfaces.md): ``grid_*``
    -> crs and bbox (grid edges, metres); ``region_id``; ``tide_phase``/``path_variant``;
    ``valid_from``/``valid_to`` -> time range, else the range of a ``time`` coordinate (CF times
    decode to naive UTC). Missing attributes are simply left out."""
    from tasks.grid import Grid

    attrs = dict(ds.attrs)
    meta: dict = {}
    if "grid_crs" in attrs:
        grid = Grid.from_attrs(attrs)
        meta["crs"], meta["bbox"] = grid.crs, grid.bounds
    for src, dst in (("region_id", "region"), ("tide_phase", "tide_phase"), ("path_variant", "path_variant")):
        if attrs.get(src) not in (None, ""):
            meta[dst] = str(attrs[src])
    if attrs.get("valid_from") and attrs.get("valid_to"):
        meta["time_start"], meta["time_end"] = to_utc(str(attrs["valid_from"])), to_utc(str(attrs["valid_to"]))
    elif "time" in ds.coords and ds["time"].size:
        t = pd.to_datetime(ds["time"].values.ravel())
        t = t.tz_localize("UTC") if t.tz is None else t.tz_convert("UTC")
        meta["time_start"], meta["time_end"] = t.min(), t.max()
    return meta


def canonical_json(obj) -> bytes:
    """Sorted-key compact JSON: equal records give equal bytes, hence equal ids."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str).encode()


class Catalog:
    """A catalog rooted at ``root`` (local folder or fsspec URL). See the module docstring."""

    def __init__(self, root=None, *, timeout: float = 30.0, **storage_options):
        self.root = str(root if root is not None else os.environ.get(ENV_VAR, DEFAULT_ROOT))
        self.store = Store(self.root, **storage_options)
        self.timeout = float(timeout)
        if self.store.is_local:
            self.db_path = os.path.join(self.store.path, DB_NAME)
        else:
            key = hashlib.sha256(self.store.url(DB_NAME).encode()).hexdigest()[:16]
            cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "driftnav" / "catalog" / key
            cache.mkdir(parents=True, exist_ok=True)
            self.db_path = str(cache / DB_NAME)
            self._remote_db = self.store.full_path(DB_NAME)
            self._cached_ukey = None
        if not self._db_exists():
            with self._writer():
                pass

    def __repr__(self) -> str:
        return f"Catalog({self.root!r})"

    # --- connections ---------------------------------------------------------------------
    def _db_exists(self) -> bool:
        if self.store.is_local:
            return os.path.exists(self.db_path)
        return self.store.fs.exists(self._remote_db)

    @contextlib.contextmanager
    def _writer(self):
        """A read-write connection inside one transaction, closed (and, for remote roots,
        uploaded with one PUT) when the block ends."""
        if not self.store.is_local:
            self._download_db(force=True)
        con = ix.connect_with_retry(self.db_path, read_only=False, timeout=self.timeout)
        try:
            ix.create_schema(con)
            with ix.transaction(con):
                yield con
        finally:
            con.close()
        if not self.store.is_local:
            self.store.fs.put_file(self.db_path, self._remote_db)
            self._cached_ukey = self.store.fs.ukey(self._remote_db)

    @contextlib.contextmanager
    def _reader(self, views: bool = False):
        if not self.store.is_local:
            self._download_db()
        con = ix.connect_with_retry(self.db_path, read_only=True, timeout=self.timeout)
        try:
            if views:
                ix.create_table_views(con, self.store)
            yield con
        finally:
            con.close()

    def _download_db(self, force: bool = False) -> None:
        fs = self.store.fs
        if not fs.exists(self._remote_db):
            if os.path.exists(self.db_path):
                os.unlink(self.db_path)  # a stale cache of a catalog that no longer exists
            self._cached_ukey = None
            return
        ukey = fs.ukey(self._remote_db)
        if not force and ukey == self._cached_ukey and os.path.exists(self.db_path):
            return
        fd, tmp = tempfile.mkstemp(dir=os.path.dirname(self.db_path), prefix=".tmp-")
        os.close(fd)
        fs.get_file(self._remote_db, tmp)
        os.replace(tmp, self.db_path)
        self._cached_ukey = ukey

    # --- registration --------------------------------------------------------------------
    @contextlib.contextmanager
    def batch(self):
        """Collect registrations and commit them in **one** transaction on exit (a reader sees
        all or none); an exception inside the block registers nothing. Objects are copied into
        the store as they are added — unreferenced objects are harmless."""
        b = Batch(self)
        yield b
        if b.rows or b.edges:
            with self._writer() as con:
                ix.insert_assets(con, b.rows, b.edges)

    def register(self, path, kind: str, *, region=None, crs=None, bbox=None, time_start=None,
                 time_end=None, tide_phase=None, path_variant=None, drifter=None, mission=None,
                 flow_run_id=None, code_version=None, properties=None, derived_from=()) -> str:
        """Copy the file at ``path`` into the store and index it; returns its asset id
        (``"<kind>:<sha256[:16]>"``). Idempotent: the same bytes and kind give the same id and
        no second row (new lineage edges are still added).

        ``bbox`` = (xmin, ymin, xmax, ymax) in metres of ``crs`` (the region CRS); the lon/lat
        box is computed from it. Times are UTC-aware (a date means 00:00 UTC); one time alone
        is an instant. ``derived_from``: parent ids, (id, relation) pairs or {id: relation}."""
        with self.batch() as b:
            return b.register(path, kind, region=region, crs=crs, bbox=bbox, time_start=time_start,
                              time_end=time_end, tide_phase=tide_phase, path_variant=path_variant,
                              drifter=drifter, mission=mission, flow_run_id=flow_run_id,
                              code_version=code_version, properties=properties, derived_from=derived_from)

    def register_bytes(self, data, kind: str, *, suffix: str = ".json", **meta) -> str:
        """Like :meth:`register` for in-memory content: ``bytes`` (with ``suffix``) or a
        dict/list stored as canonical JSON (deployment and mission records)."""
        with self.batch() as b:
            return b.register_bytes(data, kind, suffix=suffix, **meta)

    def register_dataset(self, path, kind: str, **meta) -> str:
        """:meth:`register` a netCDF file, taking region, CRS, bbox, time range, tide phase and
        path variant from its attributes (:func:`dataset_metadata`); explicit ``meta`` wins."""
        import xarray as xr

        with NETCDF_LOCK, xr.open_dataset(path) as ds:
            derived = dataset_metadata(ds)
        derived.update({k: v for k, v in meta.items() if v is not None})
        return self.register(path, kind, **derived)

    def _row(self, kind, sha, uri, size, suffix, *, region=None, crs=None, bbox=None,
             bbox_lonlat=None, time_start=None, time_end=None, tide_phase=None, path_variant=None,
             drifter=None, mission=None, flow_run_id=None, code_version=None, properties=None,
             derived_from=()):
        bbox = check_bbox(bbox)
        crs = normalise_crs(str(crs)) if crs is not None else None
        if bbox is not None and crs is None:
            raise ValueError("bbox is in the region CRS (metres): pass crs= (e.g. 'EPSG:32610') with it")
        lonlat = check_bbox(bbox_lonlat, "bbox_lonlat") if bbox_lonlat is not None else (
            bbox_to_lonlat(bbox, crs) if bbox is not None else None)
        t0, t1 = to_utc(time_start, "time_start"), to_utc(time_end, "time_end")
        t0, t1 = (t0 if t0 is not None else t1), (t1 if t1 is not None else t0)
        if t0 is not None and t1 < t0:
            raise ValueError(f"time_end {t1} is before time_start {t0}")
        props = dict(properties or {})
        if tide_phase is not None and hasattr(tide_phase, "to_dict"):
            props.setdefault("tide_phase_window", tide_phase.to_dict())
        try:
            props_json = json.dumps(props, sort_keys=True, default=_json_default) if props else None
        except (TypeError, ValueError) as exc:
            raise ValueError(f"properties must be JSON-serialisable: {exc}") from None
        edges = _derived_edges(derived_from)
        row = {
            "id": ix.asset_id(kind, sha), "kind": kind, "uri": uri, "sha256": sha,
            "size_bytes": int(size), "media_type": media_type_of(suffix),
            "time_start": t0, "time_end": t1,
            "xmin": None, "ymin": None, "xmax": None, "ymax": None,
            "lon_min": None, "lat_min": None, "lon_max": None, "lat_max": None,
            "crs": crs, "region": region, "tide_phase": _name(tide_phase),
            "path_variant": _name(path_variant), "drifter": None if drifter is None else str(drifter),
            "mission": None if mission is None else str(mission),
            "flow_run_id": None if flow_run_id is None else str(flow_run_id),
            "code_version": None if code_version is None else str(code_version),
            "created": pd.Timestamp.now(tz="UTC"), "properties": props_json,
        }
        if bbox is not None:
            row.update(zip(("xmin", "ymin", "xmax", "ymax"), bbox))
        if lonlat is not None:
            row.update(zip(("lon_min", "lat_min", "lon_max", "lat_max"), lonlat))
        return row, edges

    # --- queries -------------------------------------------------------------------------
    def search(self, kind=None, time=None, bbox=None, region=None, drifter=None, tide_phase=None,
               path_variant=None, mission=None, bbox_crs: str = "native", limit=None,
               flow_run_id=None) -> pd.DataFrame:
        """Assets matching every given filter, ordered by ``time_start``.

        ``time``: (start, end) pair (an end given as a date includes that whole UTC day), one
        instant, or a date (the whole UTC day) — assets whose [time_start, time_end] overlaps it. ``bbox``: (xmin, ymin, xmax, ymax) — assets whose box
        intersects it, in metres of the assets' region CRS (``bbox_crs="native"``; only compare
        within one CRS, e.g. with ``region=``) or degrees (``bbox_crs="lonlat"``). ``kind`` may be
        a list. ``properties`` comes back as dicts."""
        if bbox_crs not in ("native", "lonlat"):
            raise ValueError(f"bbox_crs must be 'native' or 'lonlat', got {bbox_crs!r}")
        sql, params = ix.search_sql(
            kind=kind, time=time_window(time), bbox=check_bbox(bbox), bbox_crs=bbox_crs, limit=limit,
            region=region, drifter=drifter, tide_phase=_name(tide_phase),
            path_variant=_name(path_variant), mission=mission, flow_run_id=flow_run_id)
        with self._reader() as con:
            df = con.execute(sql, params).fetchdf()
        return ix.decode_properties(df)

    def get(self, asset_id: str) -> dict:
        """The asset's row as a dict (``properties`` decoded); :class:`UnknownAssetError`."""
        with self._reader() as con:
            df = con.execute("SELECT * FROM assets WHERE id = ?", [str(asset_id)]).fetchdf()
        if df.empty:
            raise UnknownAssetError(f"no asset {asset_id!r} in catalog {self.root}")
        row = ix.decode_properties(df).iloc[0].to_dict()
        return {k: (None if not isinstance(v, (dict, list)) and pd.isna(v) else v) for k, v in row.items()}

    def verify(self, asset_id: str) -> bool:
        """True when the stored bytes still hash to the recorded SHA-256."""
        row = self.get(asset_id)
        return self.store.verify(row["uri"], row["sha256"])

    def open(self, asset_id: str):
        """The artifact's content, after checking its SHA-256 on the very bytes decoded:
        netCDF -> ``xarray.Dataset`` (loaded, file closed); Parquet/CSV -> ``pandas.DataFrame``
        (GeoParquet/GeoJSON/GeoPackage -> ``geopandas.GeoDataFrame``); JSON -> dict/list;
        anything else -> bytes. A hash mismatch raises :class:`CorruptArtifactError`."""
        row = self.get(asset_id)
        data = self.store.read_verified(row["uri"], row["sha256"], what=str(asset_id))
        return decode_bytes(data, row["uri"])

    def lineage(self, asset_id: str, *, descendants: bool = False, max_depth: int = 64) -> pd.DataFrame:
        """Ancestors of ``asset_id`` (recursive; ``depth`` 1 = direct parents), with the edge's
        relation, flow run and code version and the related asset's kind/metadata; with
        ``descendants=True`` also everything derived from it (``direction`` tells which)."""
        self.get(asset_id)
        with self._reader() as con:
            parts = [con.execute(ix.lineage_sql("up", max_depth), [asset_id]).fetchdf()]
            if descendants:
                parts.append(con.execute(ix.lineage_sql("down", max_depth), [asset_id]).fetchdf())
        parts = [p for p in parts if len(p)] or parts[:1]
        return pd.concat(parts, ignore_index=True)

    def sql(self, query: str, params=None) -> pd.DataFrame:
        """Run SQL on a read-only connection with tables ``assets``, ``lineage`` and views
        ``fixes``, ``velocities`` (see :mod:`catalog.tables` for their units)."""
        if not isinstance(query, str) or not query.strip():
            raise ValueError("sql: query must be a non-empty SQL string")
        with self._reader(views=True) as con:
            return con.execute(query, params or []).fetchdf()

    # --- row tables ----------------------------------------------------------------------
    def passive(self, bbox=None, time=None, *, table: str = "velocities", bbox_crs: str = "native",
                tide_phase=None, drifter=None, region=None, mission=None, columns=None) -> pd.DataFrame:
        """Passive rows inside a box during one or more time windows — "all passive velocities
        inside this box during the ebb last week". ``table="fixes"`` keeps ``mode = 'drift'``
        fixes only (motors off: water measurements); velocities are passive by construction.

        ``bbox``: (xmin, ymin, xmax, ymax) metres in the region CRS (``bbox_crs="native"``, columns
        x/y) or degrees (``"lonlat"``, columns lon/lat). ``time``: a (start, end) pair, a date,
        or a list of (start, end) windows (e.g. each ebb of a week): rows with start <= time <= end.
        The windows become OR-ed range filters and a ``date IN (…)`` partition filter, which
        DuckDB pushes into the Parquet scan (row-group min/max pruning); a join with a window
        table would scan everything."""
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
        for col, val in (("tide_phase", _name(tide_phase)), ("drifter", drifter), ("region", region), ("mission", mission)):
            if val is not None:
                if col not in names:
                    raise ValueError(f"table {table} has no column {col}")
                where.append(f"{col} = ?")
                params.append(str(val))
        sql = f"SELECT {', '.join(chr(34) + c + chr(34) for c in cols)} FROM {table}"
        if where:
            sql += " WHERE " + " AND ".join(where)
        return self.sql(sql + " ORDER BY time, drifter", params)

    def append_fixes(self, df: pd.DataFrame, *, crs=None, flow_run_id=None, code_version=None,
                     derived_from=(), properties=None) -> list[str]:
        """Validate GPS fixes (schema :data:`catalog.tables.FIXES`), write one Parquet file per
        UTC date atomically and register each as a ``fixes`` asset, all in one transaction.
        Any invalid row rejects the whole frame (:class:`catalog.tables.InvalidRowsError`).
        ``crs``: the region CRS of x/y (metres); without it only the lon/lat box is indexed.
        Returns the asset ids (one per UTC date); the same rows appended again give the same
        files and ids (no duplicates)."""
        return self._append("fixes", df, crs, flow_run_id, code_version, derived_from, properties)

    def append_velocities(self, df: pd.DataFrame, *, crs=None, flow_run_id=None, code_version=None,
                          derived_from=(), properties=None) -> list[str]:
        """As :meth:`append_fixes` for passive velocities (schema :data:`catalog.tables.VELOCITIES`,
        u/v m/s east/north)."""
        return self._append("velocities", df, crs, flow_run_id, code_version, derived_from, properties)

    def _append(self, name, df, crs, flow_run_id, code_version, derived_from, properties):
        table = tables.to_arrow(name, df)
        parts = tables.partitions(name, table)
        crs = normalise_crs(str(crs)) if crs is not None else None
        with self.batch() as b:
            for p in parts:
                uri = self.store.url(p.key)
                if not self.store.fs.exists(self.store.full_path(p.key)):
                    self.store.write_bytes_atomic(p.key, p.data)
                single = p.common.get
                props = {"rows": p.n_rows, "table": name, "date": p.date, **(properties or {})}
                b.register_stored(
                    uri, sha256_bytes(p.data), len(p.data), name, ".parquet",
                    region=single("region"), crs=crs if p.bbox is not None else None,
                    bbox=p.bbox if crs is not None else None, bbox_lonlat=p.bbox_lonlat,
                    time_start=p.time_start, time_end=p.time_end, drifter=single("drifter"),
                    mission=single("mission"), tide_phase=single("tide_phase"),
                    flow_run_id=flow_run_id, code_version=code_version, properties=props,
                    derived_from=derived_from)
        return b.ids


def _json_default(o):
    if isinstance(o, (_dt.datetime, _dt.date, pd.Timestamp)):
        return o.isoformat()
    if hasattr(o, "tolist"):
        return o.tolist()
    if hasattr(o, "to_dict"):
        return o.to_dict()
    raise TypeError(f"{type(o).__name__} is not JSON-serialisable")


def decode_bytes(data: bytes, name: str):
    """Decode verified artifact bytes by the suffix of ``name`` (see :meth:`Catalog.open`)."""
    suffix = artifact_suffix(name)
    if suffix in (".nc", ".nc4", ".cdf"):
        import netCDF4
        import xarray as xr

        with NETCDF_LOCK:
            nc = netCDF4.Dataset("in-memory.nc", mode="r", memory=data)
            try:
                ds = xr.open_dataset(xr.backends.NetCDF4DataStore(nc)).load()
            finally:
                nc.close()
        return ds
    if suffix == ".parquet":
        import pyarrow.parquet as pq

        meta = pq.read_schema(io.BytesIO(data)).metadata or {}
        if b"geo" in meta:
            import geopandas as gpd

            return gpd.read_parquet(io.BytesIO(data))
        return pd.read_parquet(io.BytesIO(data))
    if suffix in (".geojson", ".gpkg"):
        import geopandas as gpd

        return gpd.read_file(io.BytesIO(data))
    if suffix in (".csv", ".csv.gz"):
        return pd.read_csv(io.BytesIO(data), compression="gzip" if suffix.endswith(".gz") else None)
    if suffix == ".json":
        return json.loads(data)
    return data


# --- module-level API (the contract) ---------------------------------------------------------
_CATALOGS: dict[str, Catalog] = {}


def get_catalog(root=None) -> Catalog:
    """The catalog at ``root``, else ``$DRIFTNAV_CATALOG``, else ``./driftnav-data/catalog`` (cached)."""
    root = str(root if root is not None else os.environ.get(ENV_VAR, DEFAULT_ROOT))
    key = root if "://" in root else os.path.abspath(root)
    if key not in _CATALOGS:
        _CATALOGS[key] = Catalog(root)
    return _CATALOGS[key]


def search(kind=None, time=None, bbox=None, region=None, drifter=None, **filters) -> pd.DataFrame:
    """:meth:`Catalog.search` on the default catalog."""
    return get_catalog().search(kind=kind, time=time, bbox=bbox, region=region, drifter=drifter, **filters)


def open(asset_id: str):  # noqa: A001 - the contract's name
    """:meth:`Catalog.open` on the default catalog."""
    return get_catalog().open(asset_id)


def lineage(asset_id: str, **kwargs) -> pd.DataFrame:
    """:meth:`Catalog.lineage` on the default catalog."""
    return get_catalog().lineage(asset_id, **kwargs)


def sql(query: str, params=None) -> pd.DataFrame:
    """:meth:`Catalog.sql` on the default catalog."""
    return get_catalog().sql(query, params)


__all__ = ["Catalog", "Batch", "CorruptArtifactError", "UnknownAssetError", "get_catalog",
           "search", "open", "lineage", "sql", "to_utc", "time_window", "bbox_to_lonlat"]
