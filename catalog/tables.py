"""Parquet schemas and writers for the two row tables: GPS fixes and passive velocities.

Units and conventions (every column):
- ``time``: timestamp, microseconds, UTC (naive timestamps are rejected, not guessed);
- ``x``, ``y``: metres in the region's projected CRS (e.g. EPSG:32610); ``lon``, ``lat``: degrees
  EPSG:4326;
- ``u``, ``v``: m/s towards east / north; ``u_err``, ``v_err``: 1-sigma errors, m/s;
- ``mode``: controller mode when the fix was taken, ``"drift"`` (motors off: a water
  measurement), ``"actuate"`` (motors on: not a measurement; SPEC §6-7) or ``"failsafe"``
  (motors off for a fault; ``hardware.fixlog.MODES``);
- optional columns (``OPTIONAL``; filled with nulls when a frame lacks them, so older writers
  keep working): fixes ``fix_quality`` (GGA 0-9), ``sats``, ``policy_id`` (content hash),
  ``thrust`` (m/s), ``mode_reason``, ``qc_reason`` (the QC tests that raised the flag);
  velocities ``boot_id``, ``segment`` (passive segment number within the boot);
- ``hdop``: GPS horizontal dilution of precision (dimensionless);
- ``qc_flag``: QARTOD flag, 1 pass, 2 not evaluated, 3 suspect, 4 fail, 9 missing.

Storage: hive partitions ``tables/<name>/date=YYYY-MM-DD/part-<sha16>.parquet`` (the UTC date of
``time``), one file per UTC date and drifter (so each file, and the catalog asset that stands for
it, is one drifter's day: ``catalog ls --drifter`` finds it), rows sorted by ``time`` and written in small row groups so the Parquet min/max
statistics of ``time``/``x``/``y`` let DuckDB skip most of a day for a time-window query. The file
name is the hash of its bytes: appending the same rows twice writes the same file once.

Bad input policy: a frame with any invalid row is rejected *as a whole* with an
:class:`InvalidRowsError` naming the rows and the rule they break, so valid rows never vanish
silently and a partial append never happens. Callers that want to keep the good rows split the
frame themselves with :func:`invalid_rows` (it returns the per-row reasons). The checks are plain
numpy/pandas (no pandera or similar in the dependencies) and vectorised: 10^6 rows in well under
a second.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

QC_FLAGS = (1, 2, 3, 4, 9)  # QARTOD: pass, not evaluated, suspect, fail, missing
QC_MISSING = 9
MODES = ("drift", "actuate", "failsafe")  # = hardware.fixlog.MODES
ROW_GROUP_SIZE = 65_536  # rows per row group: fine enough for min/max pruning, big enough to scan fast

_TIME = pa.timestamp("us", tz="UTC")

FIXES = pa.schema(
    [
        pa.field("drifter", pa.string(), nullable=False),
        pa.field("boot_id", pa.string()),
        pa.field("seq", pa.int64(), nullable=False),
        pa.field("time", _TIME, nullable=False),
        pa.field("x", pa.float64()),
        pa.field("y", pa.float64()),
        pa.field("lon", pa.float64()),
        pa.field("lat", pa.float64()),
        pa.field("mode", pa.string(), nullable=False),
        pa.field("hdop", pa.float32()),
        pa.field("region", pa.string(), nullable=False),
        pa.field("mission", pa.string()),
        pa.field("qc_flag", pa.uint8(), nullable=False),
        pa.field("fix_quality", pa.uint8()),
        pa.field("sats", pa.uint8()),
        pa.field("policy_id", pa.string()),
        pa.field("thrust", pa.float32()),
        pa.field("mode_reason", pa.string()),
        pa.field("qc_reason", pa.string()),
    ],
    metadata={"units": "time UTC us; x,y m (region CRS); lon,lat deg; hdop 1; qc_flag QARTOD; thrust m/s"},
)

VELOCITIES = pa.schema(
    [
        pa.field("drifter", pa.string(), nullable=False),
        pa.field("time", _TIME, nullable=False),
        pa.field("x", pa.float64()),
        pa.field("y", pa.float64()),
        pa.field("lon", pa.float64()),
        pa.field("lat", pa.float64()),
        pa.field("u", pa.float64()),
        pa.field("v", pa.float64()),
        pa.field("u_err", pa.float64()),
        pa.field("v_err", pa.float64()),
        pa.field("tide_phase", pa.string()),
        pa.field("region", pa.string(), nullable=False),
        pa.field("mission", pa.string()),
        pa.field("qc_flag", pa.uint8(), nullable=False),
        pa.field("boot_id", pa.string()),
        pa.field("segment", pa.int64()),
    ],
    metadata={"units": "time UTC us; x,y m (region CRS); lon,lat deg; u,v,u_err,v_err m/s east/north"},
)

SCHEMAS = {"fixes": FIXES, "velocities": VELOCITIES}
OPTIONAL = {"fixes": ("fix_quality", "sats", "policy_id", "thrust", "mode_reason", "qc_reason"),
            "velocities": ("boot_id", "segment")}

_DUCKDB_TYPES = {
    pa.string(): "VARCHAR",
    pa.int64(): "BIGINT",
    pa.float64(): "DOUBLE",
    pa.float32(): "FLOAT",
    pa.uint8(): "UTINYINT",
    _TIME: "TIMESTAMPTZ",
}


class InvalidRowsError(ValueError):
    """Some rows break the table's rules; ``rows`` maps row label -> reason. Nothing was written."""

    def __init__(self, table: str, rows: dict):
        self.table = table
        self.rows = rows
        shown = "; ".join(f"row {k!r}: {v}" for k, v in list(rows.items())[:10])
        more = f" (and {len(rows) - 10} more)" if len(rows) > 10 else ""
        super().__init__(f"{table}: {len(rows)} invalid row(s), nothing appended: {shown}{more}")


def duckdb_columns(name: str) -> list[tuple[str, str]]:
    """(column, DuckDB type) of a table, in schema order, for typed views."""
    return [(f.name, _DUCKDB_TYPES[f.type]) for f in SCHEMAS[name]]


def _schema(name: str) -> pa.Schema:
    if name not in SCHEMAS:
        raise ValueError(f"unknown table {name!r}; known tables: {sorted(SCHEMAS)}")
    return SCHEMAS[name]


def _check_column_types(name: str, df: pd.DataFrame) -> None:
    """Column-level checks: presence, no extras, dtype family, aware timestamps."""
    schema = _schema(name)
    if not isinstance(df, pd.DataFrame):
        raise ValueError(f"{name}: expected a pandas DataFrame, got {type(df).__name__}")
    want = [f.name for f in schema]
    missing = [c for c in want if c not in df.columns and c not in OPTIONAL.get(name, ())]
    if missing:
        raise ValueError(f"{name}: missing column(s) {missing}; required columns are {want}")
    extra = [c for c in df.columns if c not in want]
    if extra:
        raise ValueError(f"{name}: unexpected column(s) {extra}; the schema has exactly {want}")
    for f in schema:
        if f.name not in df.columns:
            continue  # an optional column left out: nulls
        s = df[f.name]
        if f.name in OPTIONAL.get(name, ()) and s.isna().all():
            continue  # an optional column of nulls has no dtype to check
        if f.type == _TIME:
            if not pd.api.types.is_datetime64_any_dtype(s.dtype):
                raise ValueError(f"{name}: column 'time' must be a datetime64 column, got dtype {s.dtype}")
            if getattr(s.dtype, "tz", None) is None:
                raise ValueError(
                    f"{name}: column 'time' holds naive timestamps; driftnav stores UTC — "
                    "localise them (e.g. .dt.tz_localize('UTC')) before appending"
                )
        elif f.type == pa.string():
            if not (pd.api.types.is_string_dtype(s.dtype) or s.dtype == object):
                raise ValueError(f"{name}: column {f.name!r} must hold strings, got dtype {s.dtype}")
            if s.dtype == object:
                ok = s.map(lambda v: v is None or isinstance(v, str) or (isinstance(v, float) and np.isnan(v)))
                bad = s[~ok.to_numpy(dtype=bool)]
            else:
                bad = s.iloc[:0]
            if len(bad):
                raise ValueError(
                    f"{name}: column {f.name!r} must hold strings, row {bad.index[0]!r} holds "
                    f"{type(bad.iloc[0]).__name__} {bad.iloc[0]!r}"
                )
        elif pa.types.is_integer(f.type):
            if not pd.api.types.is_integer_dtype(s.dtype) or pd.api.types.is_bool_dtype(s.dtype):
                raise ValueError(f"{name}: column {f.name!r} must be an integer column, got dtype {s.dtype}")
        else:
            if not pd.api.types.is_numeric_dtype(s.dtype) or pd.api.types.is_bool_dtype(s.dtype):
                raise ValueError(f"{name}: column {f.name!r} must be numeric, got dtype {s.dtype}")


def invalid_rows(name: str, df: pd.DataFrame) -> dict:
    """Row label -> reason for every row of ``df`` that breaks the rules of table ``name``
    (after the column-level checks pass). Empty dict = all rows valid."""
    _check_column_types(name, df)
    n = len(df)
    reasons = np.full(n, None, dtype=object)  # positional: first rule a row breaks

    def flag(mask, why):
        mask = np.asarray(mask, dtype=bool) & (reasons == None)  # noqa: E711 (element-wise)
        reasons[mask] = why

    def blank(col):
        s = df[col]
        txt = s.astype("string")
        return (txt.isna() | txt.str.strip().eq("")).to_numpy(dtype=bool, na_value=True)

    flag(df["time"].isna().to_numpy(), "time is missing")
    flag(blank("drifter"), "drifter is empty")
    flag(blank("region"), "region is empty")
    qc = df["qc_flag"].to_numpy()
    flag(~np.isin(qc, QC_FLAGS), f"qc_flag not a QARTOD flag {QC_FLAGS}")
    present = qc != QC_MISSING
    for col in ("x", "y", "lon", "lat"):
        flag(present & ~np.isfinite(df[col].to_numpy(dtype=float)), f"{col} not finite (only qc_flag 9 may lack a position)")
    lon = df["lon"].to_numpy(dtype=float)
    lat = df["lat"].to_numpy(dtype=float)
    with np.errstate(invalid="ignore"):
        flag(np.abs(lon) > 180, "lon outside [-180, 180] degrees")
        flag(np.abs(lat) > 90, "lat outside [-90, 90] degrees")
    if name == "fixes":
        flag(~df["mode"].isin(MODES).to_numpy(dtype=bool), f"mode not one of {MODES}")
        flag(df["seq"].to_numpy() < 0, "seq negative")
        with np.errstate(invalid="ignore"):
            flag(df["hdop"].to_numpy(dtype=float) < 0, "hdop negative")
    else:
        for col in ("u", "v"):
            flag(present & ~np.isfinite(df[col].to_numpy(dtype=float)), f"{col} not finite (only qc_flag 9 may lack a value)")
        for col in ("u_err", "v_err"):
            with np.errstate(invalid="ignore"):
                flag(df[col].to_numpy(dtype=float) < 0, f"{col} negative (a 1-sigma error, m/s)")
    bad = np.flatnonzero(reasons != None)  # noqa: E711
    return {df.index[i]: reasons[i] for i in bad}


def to_arrow(name: str, df: pd.DataFrame) -> pa.Table:
    """Validate ``df`` for table ``name`` and convert it to a pyarrow Table with the exact schema
    (time converted to UTC microseconds). Raises ValueError / :class:`InvalidRowsError`."""
    bad = invalid_rows(name, df)
    if bad:
        raise InvalidRowsError(name, bad)
    schema = _schema(name)
    out = {}
    for f in schema:
        if f.name not in df.columns or (f.name in OPTIONAL.get(name, ()) and df[f.name].isna().all()):
            out[f.name] = pa.nulls(len(df), type=f.type)
            continue
        s = df[f.name]
        if f.type == _TIME:
            out[f.name] = pa.array(s.dt.tz_convert("UTC").astype("datetime64[us, UTC]"), type=_TIME)
        elif f.type == pa.string():
            out[f.name] = pa.array(s, type=pa.string(), from_pandas=True)
        else:
            out[f.name] = pa.array(s.to_numpy(), type=f.type, from_pandas=True)
    return pa.Table.from_pydict(out, schema=schema)


@dataclass(frozen=True)
class Partition:
    """One Parquet file ready to store: its key under the store root, bytes, and summary."""

    key: str
    data: bytes
    date: str
    n_rows: int
    time_start: pd.Timestamp
    time_end: pd.Timestamp
    bbox: tuple | None  # (xmin, ymin, xmax, ymax) metres, region CRS
    bbox_lonlat: tuple | None  # (lon_min, lat_min, lon_max, lat_max) degrees
    common: dict  # columns (region, drifter, mission, tide_phase) with one value on this day


def partitions(name: str, table: pa.Table) -> list[Partition]:
    """Split a validated table by UTC date and drifter, sort each part by time (then seq), and
    serialise each to Parquet bytes (zstd, row groups of ``ROW_GROUP_SIZE`` with statistics).
    Parts come in (date, drifter) order."""
    from .store import sha256_bytes

    df = table.to_pandas()
    if df.empty:
        return []
    us = table.column("time").cast(pa.int64()).to_numpy()
    days = us // 86_400_000_000  # UTC day number (partition key)
    drifters = df["drifter"].to_numpy().astype(str)
    parts = []
    for dnum, drifter in sorted({(int(d), s) for d, s in zip(days, drifters)}):
        date = str(np.datetime64(dnum, "D"))
        day = df[(days == dnum) & (drifters == drifter)]
        order = np.lexsort((day["seq"].to_numpy() if "seq" in day else np.zeros(len(day)), day["time"].to_numpy()))
        t = table.take(pa.array(day.index.to_numpy()[order]))
        buf = io.BytesIO()
        pq.write_table(t, buf, compression="zstd", row_group_size=ROW_GROUP_SIZE, write_statistics=True)
        data = buf.getvalue()
        key = f"tables/{name}/date={date}/part-{sha256_bytes(data)[:16]}.parquet"
        parts.append(Partition(key, data, date, t.num_rows, day["time"].min(), day["time"].max(),
                               _box(day["x"], day["y"]), _box(day["lon"], day["lat"]), _common(day)))
    return parts


def _common(day: pd.DataFrame) -> dict:
    out = {}
    for c in ("region", "drifter", "mission", "tide_phase"):
        if c in day:
            u = day[c].dropna().unique()
            out[c] = str(u[0]) if len(u) == 1 else None
    return out


def _box(a: pd.Series, b: pd.Series):
    a = a.to_numpy(dtype=float)
    b = b.to_numpy(dtype=float)
    ok = np.isfinite(a) & np.isfinite(b)
    if not ok.any():
        return None
    return (float(a[ok].min()), float(b[ok].min()), float(a[ok].max()), float(b[ok].max()))
