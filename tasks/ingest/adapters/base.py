"""The one forecast interface: ``open_forecast`` (format dispatch), ``ForecastError``, and the
helpers every reader shares (CRS discovery, units check, vector rotation, masked application of sparse
interpolation weights). Quality control lives in ``tasks.ingest.qc``.

Output convention of every reader: a Dataset with ``u``, ``v`` float64 (units as in the source,
normally m/s; ``tasks.ingest.qc.standardize`` converts) on ``(time, y, x)`` of the solve grid
(metres, y ascending = row index), ``time`` datetime64[ns] UTC, NaN where the source has no
water, and attrs ``source_format``, ``source_crs`` (WKT), ``source_sha256``, ``source_qc`` (JSON:
the plausibility screening's findings, see ``tasks.ingest.qc.screen_source``), plus the
``grid_*`` attributes and a ``crs`` grid-mapping variable of the solve grid. u is the component
along grid +x (east on a UTM grid up to the meridian convergence, which readers rotate away), v
along grid +y.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import scipy.sparse as sp
import xarray as xr
from pyproj import CRS, Transformer
from pyproj.exceptions import CRSError

from tasks.grid import Grid
from catalog.hashing import sha256_file
from catalog.ncio import NETCDF_LOCK
from tasks.ingest.adapters.selafin import is_selafin, selafin_as_ugrid
from tasks.ingest.errors import ForecastError
from tasks.ingest.sources import netcdf_problem
from tasks.ingest.units import speed_unit_factor


READERS: dict[str, Callable[..., xr.Dataset]] = {}


def reader(name: str):
    """Register ``fn(ds, grid, *, path, assume_crs, assume_units, variables, screen) -> Dataset``
    as the reader of ``name`` (``variables``: (u name, v name) or None; ``screen``: a
    ``tasks.ingest.qc.Screen`` or None)."""

    def register(fn):
        READERS[name] = fn
        return fn

    return register


def detect_format(ds: xr.Dataset) -> str:
    """'ugrid' when a variable has ``cf_role = "mesh_topology"`` (UGRID conventions), 'anuga'
    for an ANUGA ``.sww`` (triangle ``volumes`` with ``xmomentum``), else 'cf_grid'."""
    if "volumes" in ds.variables and "xmomentum" in ds.variables:
        return "anuga"
    for var in ds.variables.values():
        if var.attrs.get("cf_role") == "mesh_topology":
            return "ugrid"
    return "cf_grid"


def open_forecast(path: str | os.PathLike | xr.Dataset, *, grid: Grid,
                  format: str = "auto", assume_crs: str | None = None,
                  assume_units: str | None = None, variables=None, screen=None,
                  sha256: str | None = None, source: str | None = None) -> xr.Dataset:
    """Read a forecast file of any supported model format onto the solve ``grid``.

    ``path``: a netCDF file (or an already open Dataset); ``format``: "auto" (detected, see
    :func:`detect_format`) or a key of :data:`READERS`. The file is loaded into memory and
    closed before regridding (no lingering handle). Corrupt or truncated netCDF raises
    :class:`ForecastError` naming the file. What a file may omit comes from the region config:
    ``assume_crs`` (``forecast.crs``, e.g. "EPSG:32610"; SCHISM out2d carries none),
    ``assume_units`` (``forecast.units``, for u/v without a ``units`` attribute) and
    ``variables`` ((u, v) names, ``forecast.variables``); a file that states a different CRS or
    units is an error, never silently overridden. ``screen``: plausibility screening of the
    source values (``tasks.ingest.qc.Screen``; None = none). ``sha256``: the file's digest when
    the caller already has it (it is not hashed again). ``source``: how messages name the file
    (its URL when it came through the cache; default the path). Output: see the module docstring.
    """
    if not isinstance(grid, Grid):
        raise ValueError(f"grid must be a tasks.grid.Grid, got {type(grid).__name__}")
    if isinstance(path, xr.Dataset):
        ds, where, digest = path, "<in-memory dataset>", sha256 or ""
    else:
        where = source or str(path)
        ds = selafin_as_ugrid(path, source=where) if is_selafin(path) else load_netcdf(path, source=where)
        if sha256 is None:
            sha256 = sha256_file(path)
        digest = sha256
    found = detect_format(ds)
    fmt = found if format == "auto" else format
    if fmt not in READERS:
        raise ValueError(f"format must be 'auto' or one of {sorted(READERS)}, got {format!r} "
                         "(forecast.format)")
    if fmt != found:
        raise ForecastError(f"{where}: forecast.format is {fmt!r} but the file holds "
                            f"{describe_layout(ds)}; set forecast.format: {found} (or auto)")
    if variables is not None:
        variables = tuple(variables)
    out = READERS[fmt](ds, grid, path=where, assume_crs=assume_crs, assume_units=assume_units,
                       variables=variables, screen=screen)
    label = "selafin" if ds.attrs.get("source_file_format") == "selafin" else fmt
    out.attrs.update(source_format=label, source_sha256=digest, source_path=where)
    out.attrs.update(grid.to_attrs())
    out["crs"] = grid.crs_variable()
    for name in ("u", "v"):
        out[name].attrs["grid_mapping"] = "crs"
    return out


def describe_layout(ds: xr.Dataset) -> str:
    """What a file holds, in words, for a wrong-format message: its mesh topology (UGRID) or
    its raster velocity dims (CF grid)."""
    if "volumes" in ds.variables and "xmomentum" in ds.variables:
        return "an ANUGA .sww (triangle 'volumes', momentum 'xmomentum'/'ymomentum')"
    for name, var in ds.variables.items():
        if var.attrs.get("cf_role") == "mesh_topology":
            vel = [f"{n}{tuple(ds[n].dims)}" for n in ds.data_vars
                   if (ds[n].attrs.get("mesh") or ds[n].attrs.get("location"))
                   and "cf_role" not in ds[n].attrs][:2]
            return (f"a UGRID mesh (topology variable {name!r}, data such as "
                    f"{', '.join(vel) or 'none'}), not a CF raster")
    vel = [f"{n}{tuple(ds[n].dims)}" for n in ds.data_vars if ds[n].ndim >= 3][:2]
    return (f"a CF raster (no cf_role = 'mesh_topology' variable; data such as "
            f"{', '.join(vel) or 'none'}), not a UGRID mesh")


def velocity_units(ds: xr.Dataset, uname: str, vname: str, assume_units: str | None,
                   path: str) -> str | None:
    """The units of the velocity pair: the file's (u and v must agree), else ``assume_units``
    (``forecast.units``); a file stating units whose factor to m/s differs from the configured
    one is an error. None when neither says (``qc.standardize`` then names the key to set)."""
    units = ds[uname].attrs.get("units")
    if ds[vname].attrs.get("units") != units:
        raise ForecastError(f"{path}: {uname} units {units!r} differ from {vname} units "
                            f"{ds[vname].attrs.get('units')!r}")
    if units is None:
        return assume_units
    if assume_units is not None:
        try:
            same = speed_unit_factor(units) == speed_unit_factor(assume_units)
        except ForecastError:
            same = str(units).strip() == str(assume_units).strip()
        if not same:
            raise ForecastError(f"{path}: velocity units {units!r} in the file differ from "
                                f"forecast.units = {assume_units!r} in the region config")
    return units


def pick_velocity(ds: xr.Dataset, variables, path: str):
    """The configured (u, v) names (``forecast.variables``) after checking they exist; None
    when none are configured (the reader searches by standard and common names)."""
    if variables is None:
        return None
    if len(variables) != 2:
        raise ValueError(f"variables must be (u name, v name), got {variables!r}")
    for key, name in zip(("u", "v"), variables):
        if name not in ds.data_vars:
            raise ForecastError(f"{path}: forecast.variables.{key} = {name!r} is not in the file "
                                f"(has {sorted(map(str, ds.data_vars))})")
    return tuple(variables)


NETCDF_MAGIC = (b"CDF\x01", b"CDF\x02", b"CDF\x05", b"\x89HDF\r\n\x1a\n")


def supported_formats() -> str:
    """The formats :func:`open_forecast` reads, in words (for an "unsupported" message)."""
    return ("netCDF (classic or netCDF-4) holding a CF raster (cf_grid) or a UGRID mesh (ugrid: "
            "SCHISM out2d, HEC-RAS exported to UGRID), and Telemac Selafin 2-D results (.slf, "
            "read as ugrid; forecast.crs names their CRS)")


def load_netcdf(path: str | os.PathLike, *, source: str | None = None) -> xr.Dataset:
    """Open, fully load and close a netCDF file; ForecastError naming the file (``source``,
    e.g. its URL, else the path) if it is missing, not netCDF at all ("unsupported", with the
    supported formats), corrupt or truncated (netCDF4/HDF5 raise OSError/RuntimeError for
    those; classic files that are cut short read as zeros, so their header-implied size is
    checked too)."""
    p = Path(path)
    where = source or str(p)
    if not p.is_file():
        raise ForecastError(f"forecast file not found: {where}")
    with open(p, "rb") as f:
        head = f.read(8)
    if len(head) >= 4 and not any(head.startswith(m) for m in NETCDF_MAGIC):
        raise ForecastError(f"forecast {where}: unsupported format (not netCDF: it starts with bytes "
                            f"{head!r}); supported: {supported_formats()}; convert it, or point "
                            f"forecast.url at a netCDF export")
    try:
        problem = netcdf_problem(p)
    except OSError as exc:
        problem = str(exc)
    if problem is not None:
        raise ForecastError(f"forecast file {where} is corrupt or truncated: {problem}")
    try:
        with NETCDF_LOCK, xr.open_dataset(p, engine="netcdf4", decode_timedelta=False) as ds:
            return ds.load()
    except (OSError, RuntimeError, ValueError, KeyError) as exc:
        raise ForecastError(f"forecast file {where} could not be read: {exc}") from None


# --- CRS -------------------------------------------------------------------------------

def crs_from_attrs(attrs: dict):
    """pyproj CRS from CF grid-mapping attributes (crs_wkt, spatial_ref, epsg_code, EPSG_code,
    epsg, or the CF parameters), or None when they name none."""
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
    assumed = CRS.from_user_input(assume_crs) if assume_crs is not None else None
    if found is None:
        if assumed is None:
            raise ForecastError(f"{what} has no CRS (no grid_mapping with crs_wkt/epsg_code, "
                                "coordinates not CF lon/lat) and none is configured: set "
                                "forecast.crs in the region config (e.g. EPSG:32610)")
        return assumed
    if assumed is not None and not found.equals(assumed, ignore_axis_order=True):
        raise ForecastError(f"{what}: the file's CRS ({found.to_string()}) differs from "
                            f"forecast.crs = {assume_crs!r} in the region config")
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
    idx = pd.DatetimeIndex(pd.to_datetime(np.asarray(times)))
    if idx.tz is not None:
        idx = idx.tz_convert("UTC").tz_localize(None)
    return idx.values.astype("datetime64[ns]")


def wrap_output(u: np.ndarray, v: np.ndarray, times: np.ndarray, grid: Grid, *,
                units: str | None, source_crs, extra_attrs: dict | None = None) -> xr.Dataset:
    """Assemble a reader's result (u, v as (time, ny, nx) arrays) with the common attrs."""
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
