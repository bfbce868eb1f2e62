"""Argument normalisation for the catalog API: UTC times, search windows, bboxes, CRS names,
lineage edges. Plain functions; every public catalog call runs its arguments through these, so a
bad value fails before anything is read or written, with a message naming the argument.

Units: times UTC (naive datetimes are rejected: driftnav never guesses a zone); projected bboxes
in metres of their CRS, lon/lat bboxes in degrees (EPSG:4326), always (xmin, ymin, xmax, ymax).
"""

from __future__ import annotations

import datetime as _dt
import functools

import pandas as pd
from pyproj import CRS, Transformer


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
            raise ValueError(f"{name}: cannot parse {value!r} as an ISO date/time "
                             "(e.g. 2026-06-03 or 2026-06-03T10:00:00Z)") from None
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


def parse_bbox(text: str, name: str = "--bbox") -> tuple[float, float, float, float]:
    """``"XMIN,YMIN,XMAX,YMAX"`` (commas, spaces allowed) as four numbers, checked by :func:`check_bbox`."""
    parts = [p for p in str(text).replace(" ", ",").split(",") if p]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != 4:
        raise ValueError(f"{name}: expected XMIN,YMIN,XMAX,YMAX (4 numbers, e.g. {name}=-121.53,38.23,-121.50,38.25), "
                         f"got {text!r}")
    return check_bbox(vals, name)


def check_lonlat(bbox, name: str = "bbox") -> tuple[float, float, float, float]:
    """``bbox`` as degrees (lon in [-180, 180], lat in [-90, 90]); a box in metres fails here with
    a message naming ``bbox_crs="native"`` instead of silently finding nothing."""
    x0, y0, x1, y1 = bbox
    if not (-180 <= x0 <= 180 and -180 <= x1 <= 180 and -90 <= y0 <= 90 and -90 <= y1 <= 90):
        raise ValueError(f"{name} {tuple(bbox)!r} is not lon/lat degrees (lon -180..180, lat -90..90); "
                         "for metres of the region CRS pass bbox_crs='native' (CLI: --bbox-crs native)")
    return bbox


@functools.lru_cache(maxsize=32)
def normalise_crs(crs: str) -> str:
    """``"EPSG:nnnn"`` when the CRS has an EPSG code, else its string form."""
    try:
        c = CRS.from_user_input(crs)
    except Exception as exc:  # pyproj raises CRSError
        raise ValueError(f"crs: {crs!r} is not a coordinate reference system pyproj knows: {exc}") from None
    epsg = c.to_epsg()
    return f"EPSG:{epsg}" if epsg else c.to_string()


@functools.lru_cache(maxsize=32)
def _to_lonlat(crs: str):
    return Transformer.from_crs(crs, "EPSG:4326", always_xy=True)


def bbox_to_lonlat(bbox, crs: str) -> tuple[float, float, float, float]:
    """Lon/lat box (degrees) enclosing a projected box (metres); edges densified (21 points
    each) because straight projected edges are curved in lon/lat."""
    t = _to_lonlat(normalise_crs(crs))
    return tuple(float(v) for v in t.transform_bounds(*bbox, densify_pts=21))


@functools.lru_cache(maxsize=32)
def _from_lonlat(crs: str):
    return Transformer.from_crs("EPSG:4326", crs, always_xy=True)


def bbox_from_lonlat(bbox, crs: str) -> tuple[float, float, float, float]:
    """Projected box (metres of ``crs``) enclosing a lon/lat box (degrees): the inverse of
    :func:`bbox_to_lonlat`, edges densified the same way."""
    t = _from_lonlat(normalise_crs(crs))
    return tuple(float(v) for v in t.transform_bounds(*bbox, densify_pts=21))


def name_of(v):
    """A TidePhase/PathVariant (or anything with ``.name``) -> its name; strings pass."""
    if v is None or isinstance(v, str):
        return v
    return getattr(v, "name", str(v))


def derived_edges(derived_from) -> list[tuple[str, str]]:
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
