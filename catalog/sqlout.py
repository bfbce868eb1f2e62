"""SQL results as text for ``driftnav catalog sql``: a table for people, CSV and JSON for scripts.

Each value is written by the column's DuckDB type (from the cursor's description), because the
pandas frame alone cannot tell them apart: DuckDB hands a DATE and a TIMESTAMP both as naive
``datetime64``. The rules, the same in every format:
- ``DATE`` -> ``2026-06-03``; ``TIMESTAMP WITH TIME ZONE`` -> UTC, ``2026-06-03T10:00:00Z`` (table:
  ``2026-06-03 10:00:00Z``), microseconds only when there are any; a naive ``TIMESTAMP`` (only
  from literals in the query: driftnav stores UTC) -> ISO 8601 without a zone; ``TIME`` -> ISO;
  ``INTERVAL`` -> ISO 8601 duration (``P0DT3H0M0S``); ``BLOB`` -> hex; ``UUID`` -> text;
- ``JSON`` columns (``assets.properties``) stay text in the table and CSV, and become objects in
  JSON; lists and structs become JSON arrays/objects (text in the table and CSV);
- NULL -> empty cell (table, CSV) or ``null``; so is a NaN DOUBLE (pandas reads NULL as NaN, the
  two cannot be told apart); ±inf -> ``inf``/``-inf`` in the table and CSV, ``null`` in JSON
  (JSON has no such numbers).
JSON output is one array of objects, one row per line, keys in column order.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import json
import math
import uuid

import numpy as np
import pandas as pd

FORMATS = ("table", "csv", "json")


def _iso_utc(ts: pd.Timestamp, sep: str = "T") -> str:
    ts = ts.tz_convert("UTC") if ts.tzinfo is not None else ts.tz_localize("UTC")
    frac = f".{ts.microsecond:06d}" if ts.microsecond else ""
    return ts.strftime(f"%Y-%m-%d{sep}%H:%M:%S") + frac + "Z"


def _iso_naive(ts: pd.Timestamp, sep: str = "T") -> str:
    frac = f".{ts.microsecond:06d}" if ts.microsecond else ""
    return ts.strftime(f"%Y-%m-%d{sep}%H:%M:%S") + frac


def _plain(v, times: str | None = None):
    """A nested value (list element, struct field) as plain JSON-able Python. ``times``: how
    the elements of a list of DATE (``"date"``) or TIMESTAMPTZ (``"utc"``) print: DuckDB hands
    both as naive ``datetime64`` inside lists."""
    if v is None:
        return None
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_plain(x, times) for x in v]
    if isinstance(v, (pd.Timestamp, _dt.datetime, np.datetime64)):
        ts = pd.Timestamp(v)
        if times == "date":
            return ts.date().isoformat()
        return _iso_utc(ts) if ts.tzinfo is not None or times == "utc" else _iso_naive(ts)
    if isinstance(v, _dt.date):
        return v.isoformat()
    if isinstance(v, _dt.time):
        return v.isoformat()
    if isinstance(v, (pd.Timedelta, _dt.timedelta, np.timedelta64)):
        return pd.Timedelta(v).isoformat()
    if isinstance(v, (bytes, bytearray, memoryview)):
        return bytes(v).hex()
    if isinstance(v, uuid.UUID):
        return str(v)
    if isinstance(v, (np.bool_, bool)):
        return bool(v)
    if isinstance(v, (np.integer, int)):
        return int(v)
    if isinstance(v, (np.floating, float)):
        return float(str(v)) if math.isfinite(v) else None
    return v if isinstance(v, str) else str(v)


def _is_null(v) -> bool:
    """NULL, NaT or NaN (pandas reads a NULL DOUBLE as NaN, so the two cannot be told apart)."""
    if v is None or v is pd.NA or v is pd.NaT:
        return True
    try:
        return bool(pd.isna(v)) if np.ndim(v) == 0 else False
    except (TypeError, ValueError):
        return False


def value(v, dtype: str, fmt: str):
    """One cell: text for ``table``/``csv``, a JSON value for ``json`` (rules: module docstring).
    ``dtype`` is the DuckDB type name of the column (e.g. ``"DATE"``)."""
    if _is_null(v):
        return None if fmt == "json" else ""
    t = dtype.upper()
    sep = " " if fmt == "table" else "T"
    if t in ("FLOAT", "REAL", "FLOAT4") and isinstance(v, (float, np.floating)):
        v = np.float32(v)  # rows arrive as Python floats: back to the column's width before printing
    if t == "DATE":
        out = pd.Timestamp(v).date().isoformat()
    elif t.startswith("TIMESTAMP") and ("TIME ZONE" in t or t == "TIMESTAMPTZ"):
        out = _iso_utc(pd.Timestamp(v), sep)
    elif t.startswith("TIMESTAMP"):
        out = _iso_naive(pd.Timestamp(v), sep)
    elif t == "JSON":
        if fmt == "json":
            return json.loads(v) if isinstance(v, str) else _plain(v)
        out = v if isinstance(v, str) else json.dumps(_plain(v))
    elif isinstance(v, (float, np.floating)):
        # str() of a numpy float is the shortest text that reads back as the same number *of its
        # width*: a FLOAT column's 1.1 prints 1.1, not float64's 1.100000023841858
        text = str(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
        if fmt == "json":
            return float(text) if math.isfinite(v) else None
        out = text
    elif isinstance(v, (dict, list, tuple, np.ndarray)):
        base = t.split("[")[0] if t.endswith("]") else ""  # a list type: DATE[], TIMESTAMP WITH TIME ZONE[]
        p = _plain(v, "date" if base == "DATE" else "utc" if "TIME ZONE" in base else None)
        if fmt == "json":
            return p
        out = json.dumps(p)
    else:
        p = _plain(v)
        if fmt == "json":
            return p
        out = p if isinstance(p, str) else json.dumps(p)
    return out


def render(df: pd.DataFrame, types: list[str], fmt: str) -> str:
    """The whole result as CSV (header line, then rows) or JSON (an array of objects)."""
    if fmt not in ("csv", "json"):
        raise ValueError(f"--format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    cols = [str(c) for c in df.columns]
    rows = [[value(v, t, fmt) for v, t in zip(row, types)] for row in df.itertuples(index=False, name=None)]
    if fmt == "csv":
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(cols)
        w.writerows(rows)
        return buf.getvalue()
    if not rows:
        return "[]\n"
    lines = [json.dumps(dict(zip(cols, r)), ensure_ascii=False, allow_nan=False) for r in rows]
    return "[\n" + ",\n".join(lines) + "\n]\n"
