"""The one forecast interface: ``open_forecast`` (format dispatch), ``validate_forecast``,
``ForecastError``, and the helpers every reader shares (CRS discovery, vector rotation,
masked application of sparse interpolation weights).

Output convention of every reader: a Dataset with ``u``, ``v`` float64 (units as in the source,
normally m/s; :func:`validate_forecast` converts) on ``(time, y, x)`` of the solve grid (metres,
y ascending = row index), ``time`` datetime64[ns] UTC, NaN where the source has no water, and
attrs ``source_format``, ``source_crs`` (WKT), ``source_sha256``, plus the ``grid_*`` attributes
and a ``crs`` grid-mapping variable of the solve grid. u is the component along grid +x (east
on a UTM grid up to the meridian convergence, which readers rotate away), v along grid +y.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import xarray as xr

from tasks.grid import Grid
from tasks.ncio import NETCDF_LOCK


class ForecastError(ValueError):
    """A forecast file or dataset is unusable; the message names the file and the problem."""


READERS: dict[str, Callable[..., xr.Dataset]] = {}


def reader(name: str):
    """Register ``fn(ds, grid, *, path, assume_crs) -> Dataset`` as the reader of ``name``."""

    def register(fn):
        READERS[name] = fn
        return fn

    return register


def detect_format(ds: xr.Dataset) -> str:
    """'ugrid' when a variable has ``cf_role = "mesh_topology"`` (UGRID conventions), else
    'cf_grid'."""
    for var in ds.variables.values():
        if var.attrs.get("cf_role") == "mesh_topology":
            return "ugrid"
    return "cf_grid"


def open_forecast(path: str | os.PathLike | xr.Dataset, *, grid: Grid,
                  format: str = "auto", assume_crs: str | None = None) -> xr.Dataset:
    """Read a forecast file of any supported model format onto the solve ``grid``.

    ``path``: a netCDF file (or an already open Dataset); ``format``: "auto" (detected, see
    :func:`detect_format`) or a key of :data:`READERS`. The file is loaded into memory and
    closed before regridding (no lingering handle). Corrupt or truncated netCDF raises
    :class:`ForecastError` naming the file. ``assume_crs`` (e.g. "EPSG:32610", from the region
    config): the CRS of a file that carries none (SCHISM out2d often does not); a file whose
    own CRS differs is an error, never silently overridden. Output: see the module docstring.
    """
    if not isinstance(grid, Grid):
        raise ValueError(f"grid must be a tasks.grid.Grid, got {type(grid).__name__}")
    if isinstance(path, xr.Dataset):
        ds, where, digest = path, "<in-memory dataset>", ""
    else:
        where = str(path)
        ds = load_netcdf(path)
        from tasks.ingest.sources import sha256_file

        digest = sha256_file(path)
    fmt = detect_format(ds) if format == "auto" else format
    if fmt not in READERS:
        raise ValueError(f"format must be 'auto' or one of {sorted(READERS)}, got {format!r}")
    out = READERS[fmt](ds, grid, path=where, assume_crs=assume_crs)
    out.attrs.update(source_format=fmt, source_sha256=digest, source_path=where)
    out.attrs.update(grid.to_attrs())
    out["crs"] = grid.crs_variable()
    for name in ("u", "v"):
        out[name].attrs["grid_mapping"] = "crs"
    return out


def load_netcdf(path: str | os.PathLike) -> xr.Dataset:
    """Open, fully load and close a netCDF file; ForecastError naming the file if it is
    missing, corrupt or truncated (netCDF4/HDF5 raise OSError/RuntimeError for those; classic
    files that are cut short read as zeros, so their header-implied size is checked too)."""
    from tasks.ingest.sources import netcdf_problem

    p = Path(path)
    if not p.is_file():
        raise ForecastError(f"forecast file not found: {p}")
    try:
        problem = netcdf_problem(p)
    except OSError as exc:
        problem = str(exc)
    if problem is not None:
        raise ForecastError(f"forecast file {p} is corrupt or truncated: {problem}")
    try:
        with NETCDF_LOCK, xr.open_dataset(p, engine="netcdf4", decode_timedelta=False) as ds:
            return ds.load()
    except (OSError, RuntimeError, ValueError, KeyError) as exc:
        raise ForecastError(f"forecast file {p} could not be read: {exc}") from None


# --- CRS -------------------------------------------------------------------------------

def crs_from_attrs(attrs: dict):
    """pyproj CRS from CF grid-mapping attributes (crs_wkt, spatial_ref, epsg_code, EPSG_code,
    epsg, or the CF parameters), or None when they name none."""
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    for key in ("crs_wkt", "spatial_ref", "epsg_code", "EPSG_code", "epsg"):
        value = attrs.get(key)
        if value is None or (isinstance(value, str) and not value.strip()):
            continue
        try:
            if isinstance(value, (int, np.integer)) or str(value).isdigit():
                return CRS.from_epsg(int(value))
            return CRS.from_user_input(str(value))
        except CRSError as exc:
            raise ForecastError(f"unknown CRS in attribute {key}={value!r}: {exc}") from None
    if "grid_mapping_name" in attrs:
        try:
            return CRS.from_cf(dict(attrs))
        except CRSError as exc:
            raise ForecastError(f"unknown CF grid mapping {attrs['grid_mapping_name']!r}: "
                                f"{exc}") from None
    return None


def reconcile_crs(found, assume_crs, what: str):
    """The CRS to use: the file's (``found``), else ``assume_crs``; ForecastError if neither,
    or if both are given and differ."""
    from pyproj import CRS

    assumed = CRS.from_user_input(assume_crs) if assume_crs is not None else None
    if found is None:
        if assumed is None:
            raise ForecastError(f"{what} has no CRS (no grid_mapping with crs_wkt/epsg_code, "
                                "coordinates not CF lon/lat) and none was configured")
        return assumed
    if assumed is not None and not found.equals(assumed, ignore_axis_order=True):
        raise ForecastError(f"{what}: the file's CRS ({found.to_string()}) differs from the "
                            f"configured {assume_crs!r}")
    return found


def is_lonlat(var: xr.DataArray) -> str | None:
    """'lon'/'lat' for a CF longitude/latitude coordinate, else None."""
    sn = str(var.attrs.get("standard_name", "")).lower()
    units = str(var.attrs.get("units", "")).lower().replace(" ", "")
    if sn == "longitude" or units in ("degrees_east", "degree_east", "degreeseast", "degree_e"):
        return "lon"
    if sn == "latitude" or units in ("degrees_north", "degree_north", "degreesnorth", "degree_n"):
        return "lat"
    return None


# --- vectors ---------------------------------------------------------------------------

def component_angle(grid: Grid, source_crs, basis: str, qx: np.ndarray, qy: np.ndarray,
                    valid: np.ndarray) -> np.ndarray | None:
    """Counter-clockwise angle (radians) from grid +x to the source's first velocity axis, at
    every target cell (flattened, cartesian order); None when no rotation is needed.

    ``basis``: "geographic" (components eastward/northward) or "source_grid" (components along
    the source CRS axes). ``qx``/``qy``: target cell centres in the source CRS. Computed by
    mapping a short step along the source axis into the grid CRS with pyproj (finite
    difference of the projection), which handles any CRS pair without per-projection formulas;
    the second axis is taken perpendicular (exact for conformal projections such as UTM).
    """
    from pyproj import CRS, Transformer

    src = CRS.from_user_input(source_crs)
    dst = CRS.from_user_input(grid.crs)
    if basis == "source_grid" and src.equals(dst, ignore_axis_order=True):
        return None
    angle = np.zeros(qx.shape)
    if not valid.any():
        return angle
    if basis == "geographic":
        to_geo = Transformer.from_crs(src, "EPSG:4326", always_xy=True)
        lon, lat = to_geo.transform(qx[valid], qy[valid])
        fwd = Transformer.from_crs("EPSG:4326", dst, always_xy=True)
        d = 1e-5  # degrees (~1 m)
        x0, y0 = fwd.transform(lon - d, lat)
        x1, y1 = fwd.transform(lon + d, lat)
    elif basis == "source_grid":
        fwd = Transformer.from_crs(src, dst, always_xy=True)
        d = 1e-5 if src.is_geographic else 1.0
        x0, y0 = fwd.transform(qx[valid] - d, qy[valid])
        x1, y1 = fwd.transform(qx[valid] + d, qy[valid])
    else:
        raise ValueError(f"basis must be 'geographic' or 'source_grid', got {basis!r}")
    angle[valid] = np.arctan2(np.asarray(y1) - y0, np.asarray(x1) - x0)
    return angle


def rotate(u: np.ndarray, v: np.ndarray, angle: np.ndarray | None):
    """Components (u, v) (..., n) along axes at ``angle`` (n,) (ccw from grid +x) -> along
    grid x/y. In place, one time step at a time (no 24 x 10^6 temporaries)."""
    if angle is None:
        return u, v
    c, s = np.cos(angle), np.sin(angle)
    u2 = u.reshape(-1, u.shape[-1])
    v2 = v.reshape(-1, v.shape[-1])
    for k in range(u2.shape[0]):
        uk, vk = u2[k].copy(), v2[k]
        u2[k] = uk * c - vk * s
        v2[k] = uk * s + vk * c
    return u2.reshape(u.shape), v2.reshape(v.shape)


# --- masked sparse application ---------------------------------------------------------

def apply_masked(weights: sp.csr_matrix, values: np.ndarray) -> np.ndarray:
    """Interpolate with weights renormalised over the valid (finite) source points.

    ``weights``: (n_target, n_source) CSR, each row summing to 1 over its stencil (empty row =
    outside the source); ``values``: (..., n_source). Returns (..., n_target) with NaN where a
    row has no valid source point. Renormalising makes a dry/land neighbour drop out of the
    stencil instead of turning the result NaN (bank cells keep a value) and never lets a land
    value bleed in.
    """
    values = np.asarray(values, dtype=np.float64)
    lead = values.shape[:-1]
    flat = values.reshape(-1, values.shape[-1])  # (k, n_source)
    rows = np.nonzero(np.diff(weights.indptr) > 0)[0]  # targets inside the source: often few
    full = rows.size == weights.shape[0]
    w, sel = (weights, slice(None)) if full else (weights[rows], rows)
    rowsum = np.asarray(w.sum(axis=1)).ravel()
    out = np.full((flat.shape[0], weights.shape[0]), np.nan)
    # one mat-vec per time step writes straight into the (k, n_target) result: no transposed
    # (n_target, k) temporaries, which dominate at 1e6 cells x 24 steps
    prev_ok, prev_den = None, None
    for k, vals in enumerate(flat):
        ok = np.isfinite(vals)
        if ok.all():
            num, den = w @ vals, rowsum
        else:
            num = w @ np.where(ok, vals, 0.0)
            if prev_ok is None or not np.array_equal(ok, prev_ok):  # land mask is usually static
                prev_ok, prev_den = ok, w @ ok.astype(np.float64)
            den = prev_den
        with np.errstate(invalid="ignore", divide="ignore"):
            out[k, sel] = np.where(den > 1e-12, num / den, np.nan)
    return out.reshape(*lead, weights.shape[0])


def to_utc_datetime64(times) -> np.ndarray:
    """Decoded time coordinate -> datetime64[ns] (UTC, naive numpy)."""
    import pandas as pd

    idx = pd.DatetimeIndex(pd.to_datetime(np.asarray(times)))
    if idx.tz is not None:
        idx = idx.tz_convert("UTC").tz_localize(None)
    return idx.values.astype("datetime64[ns]")


def wrap_output(u: np.ndarray, v: np.ndarray, times: np.ndarray, grid: Grid, *,
                units: str | None, source_crs, extra_attrs: dict | None = None) -> xr.Dataset:
    """Assemble a reader's result (u, v as (time, ny, nx) arrays) with the common attrs."""
    from pyproj import CRS

    coords = {"time": ("time", to_utc_datetime64(times)), **grid.coords()}
    attrs = {"units": units} if units is not None else {}
    ds = xr.Dataset(
        {
            "u": (("time", "y", "x"), np.asarray(u, dtype=np.float64),
                  {**attrs, "long_name": "current along grid +x (east)"}),
            "v": (("time", "y", "x"), np.asarray(v, dtype=np.float64),
                  {**attrs, "long_name": "current along grid +y (north)"}),
        },
        coords=coords,
        attrs={"source_crs": CRS.from_user_input(source_crs).to_wkt(), **(extra_attrs or {})},
    )
    if units is None:
        for name in ("u", "v"):
            ds[name].attrs.pop("units", None)
    return ds


# --- validation ------------------------------------------------------------------------

_UNIT_FACTORS = {
    "m s-1": 1.0, "m/s": 1.0, "m s^-1": 1.0, "m.s-1": 1.0, "ms-1": 1.0, "m s**-1": 1.0,
    "meter second-1": 1.0, "meters second-1": 1.0, "metre second-1": 1.0,
    "metres second-1": 1.0, "meter/second": 1.0, "meters/second": 1.0,
    "meters per second": 1.0, "metres per second": 1.0, "m sec-1": 1.0, "mps": 1.0,
    "cm s-1": 0.01, "cm/s": 0.01, "cm s^-1": 0.01, "cm.s-1": 0.01, "cms-1": 0.01,
    "centimeter second-1": 0.01, "centimeters per second": 0.01,
    "mm s-1": 0.001, "mm/s": 0.001,
    "knot": 1852.0 / 3600.0, "knots": 1852.0 / 3600.0, "kt": 1852.0 / 3600.0,
    "kn": 1852.0 / 3600.0,
}


def speed_unit_factor(units) -> float:
    """Factor to m/s for a speed unit string. A closed table instead of udunits (cf_units is
    not a dependency, and forecasts use a handful of spellings); ForecastError otherwise."""
    if units is None:
        raise ForecastError("velocity has no 'units' attribute; expected a speed such as 'm s-1'")
    key = " ".join(str(units).strip().lower().split())
    if key not in _UNIT_FACTORS:
        raise ForecastError(f"velocity units {units!r} are not a speed convertible to m/s "
                            f"(accepted e.g. 'm s-1', 'm/s', 'cm/s', 'knots')")
    return _UNIT_FACTORS[key]


def _utc64(t, what: str) -> np.datetime64:
    if isinstance(t, str):
        t = datetime.fromisoformat(t.replace("Z", "+00:00"))
    if isinstance(t, datetime):
        if t.tzinfo is None:
            raise ValueError(f"{what} {t!r} has no timezone; pass a UTC-aware datetime")
        return np.datetime64(t.astimezone(timezone.utc).replace(tzinfo=None), "ns")
    if isinstance(t, np.datetime64):
        return t.astype("datetime64[ns]")
    raise ValueError(f"{what} must be a timezone-aware datetime, got {t!r}")


def _bbox(mask: np.ndarray, x: np.ndarray, y: np.ndarray) -> dict:
    iy, ix = np.nonzero(mask)
    return {"iy": [int(iy.min()), int(iy.max())], "ix": [int(ix.min()), int(ix.max())],
            "x_m": [float(x[ix.min()]), float(x[ix.max()])],
            "y_m": [float(y[iy.min()]), float(y[iy.max()])]}


def validate_forecast(ds: xr.Dataset, *, water: np.ndarray, start, end,
                      allow_nan_repair: bool = False,
                      max_repair_fraction: float = 0.01) -> tuple[xr.Dataset, dict]:
    """Check a regridded forecast before it feeds the solver; return (dataset, report).

    ``ds``: the output of :func:`open_forecast`; ``water``: bool ``[iy, ix]`` mask of the
    region's water on the same grid (y up); ``start``/``end``: UTC-aware datetimes the forecast
    must cover. Raises :class:`ForecastError` for missing u/v, units not convertible to m/s
    (cm/s and knots are converted), a missing/unknown CRS, a shape that is not the grid's,
    non-finite (inf) values, no overlap with the water (all NaN there), a time range not
    covering [start, end], or NaN inside water (count and bbox in the message).
    With ``allow_nan_repair``, up to ``max_repair_fraction`` (1 %) of the water cells may be
    NaN; they are filled from the nearest finite cell of the same time step and listed in
    ``report["repair"]``. Returns a copy with u, v float64 in m/s.
    """
    from pyproj import CRS
    from pyproj.exceptions import CRSError
    from scipy import ndimage

    water = np.asarray(water, dtype=bool)
    missing = [n for n in ("u", "v") if n not in ds.variables]
    if missing:
        raise ForecastError(f"forecast has no velocity variable(s) {missing} "
                            f"(has {sorted(map(str, ds.data_vars))})")
    crs_text = ds.attrs.get("source_crs")
    if not crs_text:
        raise ForecastError("forecast has no CRS (attribute source_crs missing); refusing to "
                            "guess the georeference")
    try:
        CRS.from_user_input(crs_text)
    except CRSError as exc:
        raise ForecastError(f"forecast CRS is unknown: {exc}") from None
    factors = {n: speed_unit_factor(ds[n].attrs.get("units")) for n in ("u", "v")}
    if ds["u"].dims != ("time", "y", "x") or ds["v"].dims != ("time", "y", "x"):
        raise ForecastError(f"u/v must have dims (time, y, x), got {ds['u'].dims}/{ds['v'].dims}")
    if ds["u"].shape[1:] != water.shape:
        raise ForecastError(f"forecast grid shape {ds['u'].shape[1:]} differs from the water "
                            f"mask shape {water.shape}")
    if not water.any():
        raise ValueError("water mask has no water cell")
    u = ds["u"].values.astype(np.float64) * factors["u"]
    v = ds["v"].values.astype(np.float64) * factors["v"]
    if np.isinf(u).any() or np.isinf(v).any():
        n = int((np.isinf(u) | np.isinf(v)).any(axis=0).sum())
        raise ForecastError(f"forecast has non-finite (inf) velocities in {n} cells")
    x = ds["x"].values if "x" in ds.coords else np.arange(water.shape[1], dtype=float)
    y = ds["y"].values if "y" in ds.coords else np.arange(water.shape[0], dtype=float)
    t0, t1 = _utc64(start, "start"), _utc64(end, "end")
    if t1 < t0:
        raise ValueError(f"end {end} is before start {start}")
    times = ds["time"].values.astype("datetime64[ns]")
    if times.size == 0 or times.min() > t0 or times.max() < t1:
        span = f"{times.min()} .. {times.max()}" if times.size else "no time steps"
        raise ForecastError(f"forecast time range {span} does not cover the requested "
                            f"[{t0}, {t1}] (UTC)")
    bad = ~(np.isfinite(u) & np.isfinite(v))
    bad_water = bad.any(axis=0) & water
    n_water = int(water.sum())
    if bad_water.sum() == n_water:
        raise ForecastError("forecast does not overlap the region: every water cell is NaN "
                            "(wrong grid, CRS or area?)")
    report = {"units_from": {n: ds[n].attrs.get("units") for n in ("u", "v")},
              "time_range": [str(times.min()), str(times.max())], "n_time": int(times.size),
              "n_water_cells": n_water, "nan_water_cells": int(bad_water.sum()), "repair": None}
    if bad_water.any():
        n_bad = int(bad_water.sum())
        where = _bbox(bad_water, x, y)
        if not allow_nan_repair or n_bad > max_repair_fraction * n_water:
            why = ("repair not allowed by the configuration" if not allow_nan_repair else
                   f"more than {max_repair_fraction:.0%} of the {n_water} water cells")
            raise ForecastError(f"forecast has NaN inside water in {n_bad} cells ({why}); "
                                f"bbox iy {where['iy']}, ix {where['ix']}, x {where['x_m']} m, "
                                f"y {where['y_m']} m")
        for k in range(u.shape[0]):
            holes = bad[k] & water
            if holes.any():
                _, (iy, ix) = ndimage.distance_transform_edt(bad[k], return_indices=True)
                u[k][holes] = u[k][iy[holes], ix[holes]]
                v[k][holes] = v[k][iy[holes], ix[holes]]
        cy, cx = np.nonzero(bad_water)
        report["repair"] = {"method": "nearest finite cell of the same time step",
                            "cells": n_bad, "bbox": where,
                            "locations_iy_ix": [[int(a), int(b)] for a, b in zip(cy, cx)][:1000]}
    out = ds.copy()
    out["u"] = (ds["u"].dims, u, {**ds["u"].attrs, "units": "m s-1"})
    out["v"] = (ds["v"].dims, v, {**ds["v"].attrs, "units": "m s-1"})
    speed = np.hypot(u, v)[:, water]
    report["max_speed_m_s"] = float(np.nanmax(speed)) if np.isfinite(speed).any() else None
    return out, report
