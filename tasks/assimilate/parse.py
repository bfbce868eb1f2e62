"""Fix logs (``hardware.fixlog`` JSON Lines) -> a tidy fixes table and a quarantine table.

One definition of a valid line: ``hardware.fixlog.parse_line``. For speed (10^6 lines in about a
second instead of ~10 s of per-line ``json.loads`` + ``validate``) blocks of lines are read by
``pyarrow.json`` with a strict schema and checked column-wise with the same rules; every line
the fast path does not accept (a block pyarrow refuses is split until the bad lines are found,
a row a column rule rejects) goes through ``parse_line``, whose verdict and reason are final.
``tests/test_assim_parse.py`` checks that both paths agree on a corpus of good and bad lines.

Beyond a single line (the reader's job per fixlog): a drifter not in ``known_drifters``, and a
(drifter, boot, seq) seen before — a log chunk collected twice gives ``duplicate`` rows (same
content), a reused key with other content ``conflicting_duplicate``. Those rows are
quarantined, never dropped: every input line ends up in exactly one of the two tables
(``lines = fixes + quarantined``; a final newline is not a line).

Units: ``time`` UTC (tz-aware, microseconds), ``x``/``y`` metres in the region's CRS (from
lon/lat with pyproj; the log's own x/y only where lon/lat are null), ``lon``/``lat`` degrees.
``qc_flag`` is 2 (not evaluated) until :mod:`tasks.assimilate.qc` runs.
"""

from __future__ import annotations

import gzip
import io
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.json as pj
from pyproj import Transformer

from hardware import fixlog
from tasks.ingest.region import RegionConfig

BLOCK_LINES = 65_536  # lines per pyarrow call: big enough to amortise, small enough to bisect
_SMALL = 32  # a failing block this small is read line by line

_STR = ("drifter", "boot", "t", "mode", "policy", "reason")
_INT = ("seq", "fix", "sats")
LOG_SCHEMA = pa.schema([(f, pa.string() if f in _STR else pa.int64() if f in _INT else pa.float64())
                        for f in fixlog.FIELDS])
_RANGES = {"lat": (-90.0, 90.0), "lon": (-180.0, 180.0), "x": (-1e8, 1e8), "y": (-1e8, 1e8),
           "fix": (0, 9), "sats": (0, 255), "hdop": (0.0, 100.0), "heading": (0.0, 360.0),
           "thrust": (0.0, 10.0), "battery": (0.0, 100.0), "seq": (0, 2**62)}
_CANON_TIME = r"^\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}(\.\d{1,6})?Z$"

FIX_COLUMNS = ("drifter", "boot_id", "seq", "time", "x", "y", "lon", "lat", "mode", "hdop", "region",
               "mission", "qc_flag", "fix_quality", "sats", "policy_id", "thrust", "mode_reason", "qc_reason")
QUARANTINE_COLUMNS = ("source", "line", "reason", "detail", "drifter", "boot_id", "seq", "raw")


class Parsed(NamedTuple):
    """``fixes``: one row per accepted fix (columns ``FIX_COLUMNS``, sorted by drifter, boot,
    seq); ``quarantined``: one row per refused line with ``reason`` (a short code) and the raw
    line, ``source`` (name of the input) and ``line`` (1-based)."""

    fixes: pd.DataFrame
    quarantined: pd.DataFrame


def _read_source(src) -> tuple[str, bytes]:
    """(name, bytes) of one source: a path, raw bytes, or a (name, bytes) pair; gzip and
    zstandard payloads are decompressed (chunks may be stored compressed)."""
    if isinstance(src, tuple) and len(src) == 2:
        name, data = str(src[0]), bytes(src[1])
    elif isinstance(src, (bytes, bytearray, memoryview)):
        name, data = "<bytes>", bytes(src)
    elif isinstance(src, (str, os.PathLike)):
        p = Path(src)
        if not p.is_file():
            raise ValueError(f"log source {str(p)!r} does not exist (pass log files, bytes or (name, bytes) pairs)")
        name, data = str(p), p.read_bytes()
    else:
        raise ValueError(f"log source must be a path, bytes or (name, bytes), got {type(src).__name__}")
    if data[:2] == b"\x1f\x8b":
        data = gzip.decompress(data)
    elif data[:4] == b"\x28\xb5\x2f\xfd":
        import zstandard  # only for .zst logs

        data = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data)).read()
    return name, data


def _arrow_block(data: bytes, n_lines: int) -> pa.Table | None:
    """``data`` (whole lines, none blank) as a table with LOG_SCHEMA, or None when pyarrow
    refuses any line of it."""
    try:
        t = pj.read_json(io.BytesIO(data), read_options=pj.ReadOptions(block_size=1 << 20),
                         parse_options=pj.ParseOptions(explicit_schema=LOG_SCHEMA, unexpected_field_behavior="error"))
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError, UnicodeDecodeError):
        return None
    if t.num_rows != n_lines:
        return None
    return t.select(list(fixlog.FIELDS)).cast(LOG_SCHEMA)


def _column_ok(t: pa.Table) -> np.ndarray:
    """Rows whose values pass the fixlog rules, column-wise (False = let parse_line decide)."""
    n = t.num_rows
    ok = np.ones(n, dtype=bool)

    def valid(col):  # not null
        return np.asarray(pc.is_valid(t.column(col)).to_numpy(zero_copy_only=False), dtype=bool)

    for key in fixlog.REQUIRED:
        ok &= valid(key)
    ok &= np.asarray(pc.fill_null(pc.match_substring_regex(t.column("drifter"), r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"), False))
    ok &= np.asarray(pc.fill_null(pc.match_substring_regex(t.column("boot"), r"^[0-9a-f]{32}$"), False))
    ok &= np.asarray(pc.fill_null(pc.match_substring_regex(t.column("t"), _CANON_TIME), False))
    # a real calendar time (2026-02-30 matches the pattern): unparseable -> null -> parse_line
    ok &= _calendar_ok(t.column("t"), ok)
    ok &= np.asarray(pc.fill_null(pc.is_in(t.column("mode"), pa.array(fixlog.MODES)), False))
    ok &= valid("lat") == valid("lon")
    for key, (lo, hi) in _RANGES.items():
        a = t.column(key).to_numpy(zero_copy_only=False)
        a = np.asarray(a, dtype=np.float64)  # nulls -> NaN for float columns, handled below
        present = valid(key)
        with np.errstate(invalid="ignore"):
            inside = np.isfinite(a) & (a >= lo) & (a <= hi)
        ok &= ~present | inside
    return ok


_DAYS = np.array([0, 31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31])


def _calendar_ok(col, ok: np.ndarray) -> np.ndarray:
    """Rows (of those still ``ok``: the canonical pattern) whose date and clock exist: month
    1-12, day within the month (leap years), hour < 24, minute and second < 60 — integer
    slices of the text, cheaper than a strptime/strftime round trip."""
    out = np.zeros(len(ok), dtype=bool)
    if not ok.any():
        return out
    sub = col.filter(pa.array(ok)) if not ok.all() else col
    f = {k: np.asarray(pc.cast(pc.utf8_slice_codeunits(sub, a, b), pa.int64()).to_numpy(zero_copy_only=False))
         for k, (a, b) in {"Y": (0, 4), "M": (5, 7), "D": (8, 10), "h": (11, 13), "m": (14, 16), "s": (17, 19)}.items()}
    Y, M = f["Y"], f["M"]
    good_m = (M >= 1) & (M <= 12)
    leap = ((Y % 4 == 0) & (Y % 100 != 0)) | (Y % 400 == 0)
    dim = _DAYS[np.clip(M, 0, 12)] + ((M == 2) & leap)
    out[ok] = good_m & (f["D"] >= 1) & (f["D"] <= dim) & (f["h"] < 24) & (f["m"] < 60) & (f["s"] < 60)
    return out


def _records_table(recs: list[dict]) -> pa.Table:
    return pa.Table.from_pylist([{k: r.get(k) for k in fixlog.FIELDS} for r in recs], schema=LOG_SCHEMA)


class _Lines(NamedTuple):
    """Non-blank lines of all sources as byte ranges of one buffer (no per-line objects)."""

    buf: bytes
    start: np.ndarray  # int64 offsets into buf
    end: np.ndarray  # exclusive
    source: np.ndarray  # index into the names
    line: np.ndarray  # 1-based line number in its source

    def text(self, i) -> bytes:
        return self.buf[self.start[i]:self.end[i]]


def _split(data: bytes):
    """(start, end, blank) of every line of ``data``, vectorised; a final newline ends the last
    line (it does not start an empty one)."""
    b = np.frombuffer(data, dtype=np.uint8)
    nl = np.flatnonzero(b == 10)
    start = np.concatenate([[0], nl + 1])
    end = np.concatenate([nl, [len(b)]])
    if len(b) and b[-1] == 10 or not len(b):
        start, end = start[:-1], end[:-1]
    blank = end == start
    # only a line that starts with whitespace can be blank: check those few one by one
    first = np.zeros(len(start), dtype=np.uint8)
    first[~blank] = b[start[~blank]]
    for j in np.flatnonzero(~blank & np.isin(first, (9, 11, 12, 13, 32))):
        blank[j] = not data[start[j]:end[j]].strip()
    return start.astype(np.int64), end.astype(np.int64), blank


def _parse_lines(L: _Lines):
    """Fast path with bisection; returns (accepted table, their line indices, bad lines).

    A line that does not even look like one JSON object (first byte ``{``, last ``}``: e.g. a
    truncated line) goes straight to ``parse_line``, so that common damage does not make
    pyarrow refuse (and the bisection re-read) whole blocks."""
    tables, pos, bad = [], [], []
    buf = np.frombuffer(L.buf, dtype=np.uint8)
    n = len(L.start)
    last = L.end - 1
    if n:
        last = np.where(buf[np.maximum(last, 0)] == 13, last - 1, last)  # CRLF
    shaped = (buf[L.start] == 123) & (buf[np.maximum(last, 0)] == 125) if n else np.zeros(0, dtype=bool)

    def slow(idx):
        recs, keep = [], []
        for i in idx:
            try:
                recs.append(fixlog.parse_line(L.text(i)))
                keep.append(i)
            except fixlog.BadLine as exc:
                bad.append((i, exc.reason, exc.detail))
        if recs:
            tables.append(_records_table(recs))
            pos.append(np.asarray(keep, dtype=np.int64))

    def block(idx: np.ndarray):
        if len(idx) == 0:
            return
        lo, hi = int(idx[0]), int(idx[-1])
        # runs of lines adjacent in the buffer (a gap: a blank or bad line, a source boundary)
        brk = np.flatnonzero((L.start[idx[1:]] != L.end[idx[:-1]] + 1) | (L.source[idx[1:]] != L.source[idx[:-1]]))
        a = np.concatenate([[0], brk + 1])
        b = np.concatenate([brk, [len(idx) - 1]])
        if len(a) == 1:
            data = L.buf[L.start[lo]:L.end[hi]]  # one slice, no copy per line
        else:
            data = b"\n".join(L.buf[L.start[idx[i]]:L.end[idx[j]]] for i, j in zip(a, b))
        t = _arrow_block(data, len(idx))
        if t is None:
            if len(idx) <= _SMALL:
                slow(idx)
            else:
                mid = len(idx) // 2
                block(idx[:mid])
                block(idx[mid:])
            return
        ok = _column_ok(t)
        if ok.all():
            tables.append(t)
            pos.append(idx.astype(np.int64))
            return
        k = np.flatnonzero(ok)
        tables.append(t.take(pa.array(k)))
        pos.append(idx[k].astype(np.int64))
        slow(idx[~ok])

    slow(np.flatnonzero(~shaped))
    good = np.flatnonzero(shaped)
    for lo in range(0, len(good), BLOCK_LINES):
        block(good[lo:lo + BLOCK_LINES])
    table = pa.concat_tables(tables) if tables else LOG_SCHEMA.empty_table()
    return table, (np.concatenate(pos) if pos else np.zeros(0, dtype=np.int64)), bad


def _times(col: pa.ChunkedArray) -> pd.DatetimeIndex:
    """UTC times (microseconds) of validated ``t`` strings: the canonical form by Arrow's ISO
    parser, any other ISO form (accepted by parse_line) through ``fixlog.parse_time``."""
    n = len(col)
    canon = np.asarray(pc.fill_null(pc.match_substring_regex(col, _CANON_TIME), False).to_numpy(zero_copy_only=False), dtype=bool)
    us = np.empty(n, dtype=np.int64)
    if canon.any():
        sel = col.filter(pa.array(canon)) if not canon.all() else col
        us[canon] = pc.cast(sel, pa.timestamp("us", tz="UTC")).cast(pa.int64()).to_numpy()
    for i in np.flatnonzero(~canon):
        tm = fixlog.parse_time(col[int(i)].as_py())
        us[i] = int(tm.timestamp()) * 1_000_000 + tm.microsecond
    return pd.DatetimeIndex(pd.to_datetime(us, unit="us", utc=True))


def _region(region):
    if isinstance(region, RegionConfig):
        return region
    if isinstance(region, (str, os.PathLike)):
        return RegionConfig.load(region)
    raise ValueError(f"region must be a RegionConfig or a region config path, got {type(region).__name__}")


def parse_logs(sources, *, region, known_drifters=None, mission: str | None = None) -> Parsed:
    """Parse fix-log sources into (fixes, quarantined) — see the module docstring.

    ``sources``: a path, bytes, a (name, bytes) pair, or a list of them (log files, collected
    ``log_chunk`` assets). ``region``: RegionConfig or config path (its CRS gives x/y in metres,
    its id fills ``region``). ``known_drifters``: ids of the fleet; a line from any other
    drifter is quarantined as ``unknown_drifter`` (None: accept every well-formed id)."""
    reg = _region(region)
    if isinstance(sources, (str, os.PathLike, bytes, bytearray, memoryview, tuple)):
        sources = [sources]
    names, bufs, starts, ends, srcs, nums = [], [], [], [], [], []
    quarantine: list[dict] = []
    offset = 0
    for k, src in enumerate(sources):
        name, data = _read_source(src)
        names.append(name)
        st, en, blank = _split(data)
        for j in np.flatnonzero(blank):
            quarantine.append({"source": name, "line": int(j) + 1, "reason": "empty_line", "detail": "",
                               "raw": data[st[j]:en[j]].decode("utf-8", "replace")})
        keep = ~blank
        starts.append(st[keep] + offset)
        ends.append(en[keep] + offset)
        srcs.append(np.full(int(keep.sum()), k, dtype=np.int64))
        nums.append(np.flatnonzero(keep).astype(np.int64) + 1)
        bufs.append(data)
        offset += len(data) + 1
    cat = lambda a: np.concatenate(a) if a else np.zeros(0, dtype=np.int64)  # noqa: E731
    L = _Lines(b"\n".join(bufs), cat(starts), cat(ends), cat(srcs), cat(nums))
    table, pos, bad = _parse_lines(L)
    for i, reason, detail in bad:
        quarantine.append({"source": names[L.source[i]], "line": int(L.line[i]), "reason": reason, "detail": detail,
                           "raw": L.text(i).decode("utf-8", "replace")})

    df = _to_frame(table, reg, mission)
    # input order, so that the first copy of a key is the one kept
    order = np.argsort(pos, kind="stable")
    pos = pos[order]
    df = df.take(order)
    drop = np.zeros(len(df), dtype=bool)
    reasons = np.full(len(df), None, dtype=object)
    if known_drifters is not None:
        known = {str(d) for d in known_drifters}
        unk = ~df["drifter"].isin(known).to_numpy()
        reasons[unk] = "unknown_drifter"
        drop |= unk
    series = series_codes(df)
    seq = df["seq"].to_numpy()
    key_order = np.lexsort((seq, series))  # stable: input order within equal keys
    ks, kq = series[key_order], seq[key_order]
    again = np.zeros(len(df), dtype=bool)
    again[key_order[1:]] = (ks[1:] == ks[:-1]) & (kq[1:] == kq[:-1])
    again &= ~drop
    if again.any():
        first = key_order.copy()  # position of the first copy of each row's key
        new = np.concatenate([[True], ~((ks[1:] == ks[:-1]) & (kq[1:] == kq[:-1]))])
        first = key_order[np.maximum.accumulate(np.where(new, np.arange(len(ks)), 0))]
        first_of = np.empty(len(df), dtype=np.int64)
        first_of[key_order] = first
        for i in np.flatnonzero(again):
            same = L.text(pos[i]).strip() == L.text(pos[first_of[i]]).strip()
            reasons[i] = "duplicate" if same else "conflicting_duplicate"
        drop |= again
    for i in np.flatnonzero(drop):
        quarantine.append({"source": names[L.source[pos[i]]], "line": int(L.line[pos[i]]), "reason": reasons[i],
                           "detail": "" if reasons[i] != "unknown_drifter" else f"drifter {df['drifter'].iat[i]!r} not in the fleet",
                           "drifter": df["drifter"].iat[i], "boot_id": df["boot_id"].iat[i], "seq": int(df["seq"].iat[i]),
                           "raw": L.text(pos[i]).decode("utf-8", "replace")})
    keep = np.flatnonzero(~drop)
    keep = keep[np.lexsort((seq[keep], series[keep]))]
    fixes = df.take(keep).reset_index(drop=True)
    q = pd.DataFrame(quarantine, columns=list(QUARANTINE_COLUMNS))
    q["line"] = q["line"].astype("int64")
    q["seq"] = q["seq"].astype("Int64")
    return Parsed(fixes, q.sort_values(["source", "line"], kind="stable").reset_index(drop=True))


def series_codes(df: pd.DataFrame) -> np.ndarray:
    """An int64 code per (drifter, boot_id): one code per continuous fix series."""
    d, _ = pd.factorize(df["drifter"])
    b, ub = pd.factorize(df["boot_id"])
    codes, _ = pd.factorize(d.astype(np.int64) * (len(ub) + 1) + b)
    return codes.astype(np.int64)


def _to_frame(t: pa.Table, reg, mission) -> pd.DataFrame:
    """Log columns -> the fixes table's columns (x/y in the region CRS, times UTC)."""
    n = t.num_rows
    col = lambda k: t.column(k).to_numpy(zero_copy_only=False)  # noqa: E731
    f64 = lambda k: np.asarray(pd.array(col(k), dtype="Float64").to_numpy(dtype=float, na_value=np.nan))  # noqa: E731
    lon, lat, lx, ly = f64("lon"), f64("lat"), f64("x"), f64("y")
    x = np.full(n, np.nan)
    y = np.full(n, np.nan)
    have = np.isfinite(lon) & np.isfinite(lat)
    if have.any():
        fwd = Transformer.from_crs("EPSG:4326", reg.crs, always_xy=True)
        x[have], y[have] = fwd.transform(lon[have], lat[have])
    only_xy = ~have & np.isfinite(lx) & np.isfinite(ly)
    if only_xy.any():
        inv = Transformer.from_crs(reg.crs, "EPSG:4326", always_xy=True)
        x[only_xy], y[only_xy] = lx[only_xy], ly[only_xy]
        lon[only_xy], lat[only_xy] = inv.transform(lx[only_xy], ly[only_xy])
    df = pd.DataFrame({
        "drifter": pd.array(col("drifter"), dtype=object),
        "boot_id": pd.array(col("boot"), dtype=object),
        "seq": np.asarray(col("seq"), dtype=np.int64),
        "time": _times(t.column("t")) if n else pd.DatetimeIndex([], tz="UTC"),
        "x": x, "y": y, "lon": lon, "lat": lat,
        "mode": pd.array(col("mode"), dtype=object),
        "hdop": f64("hdop").astype(np.float32),
        "region": reg.region_id,
        "mission": mission,
        "qc_flag": np.full(n, 2, dtype=np.uint8),
        "fix_quality": pd.array(col("fix"), dtype="UInt8"),
        "sats": pd.array(col("sats"), dtype="UInt8"),
        "policy_id": pd.array(col("policy"), dtype=object),
        "thrust": f64("thrust").astype(np.float32),
        "mode_reason": pd.array(col("reason"), dtype=object),
        "qc_reason": None,
    })
    df["mission"] = df["mission"].astype(object)
    df["qc_reason"] = df["qc_reason"].astype(object)
    return df
