"""Reader for CF-gridded netCDF: a regular (rectilinear) raster of u/v in any CRS.

Regridding: the solve grid's cell centres are projected into the source CRS with pyproj and
interpolated **masked bilinearly**: the four surrounding source points get bilinear weights,
and the weights are renormalised over the points that hold water (finite values) at that
time step. Why: model rasters are NaN (or fill) on land, and plain bilinear would turn every
solve cell within one source cell of the bank into NaN (or, with land filled by 0, drag the
current toward zero there); renormalising keeps bank cells wet with the neighbouring water's
current and never lets land bleed in. A target point with no wet neighbour stays NaN.
Weights are one scipy.sparse CSR matrix applied to all time steps at once.

Velocity components: on a lon/lat source they are true east/north and are rotated onto the
solve grid's axes by the meridian convergence; on a projected source they follow that CRS's
x/y axes (whatever the standard name says, see :func:`velocity_basis`) and are rotated by the
angle between the two CRSs' axes, i.e. not at all when it is the grid's CRS
(``base.component_angle``).
"""

from __future__ import annotations

import json

import numpy as np
import scipy.sparse as sp
import xarray as xr
from pyproj import CRS, Transformer

from tasks.grid import Grid
from tasks.ingest.qc import raster_neighbours, screen_source
from tasks.ingest.adapters.base import (
    ForecastError,
    apply_masked,
    component_angle,
    crs_from_attrs,
    is_lonlat,
    pick_velocity,
    reader,
    reconcile_crs,
    rotate,
    velocity_units,
    wrap_output,
)

_GEO_NAMES = [("eastward_sea_water_velocity", "northward_sea_water_velocity"),
              ("surface_eastward_sea_water_velocity", "surface_northward_sea_water_velocity"),
              ("barotropic_eastward_sea_water_velocity",
               "barotropic_northward_sea_water_velocity")]
_GRID_NAMES = [("sea_water_x_velocity", "sea_water_y_velocity"),
               ("barotropic_sea_water_x_velocity", "barotropic_sea_water_y_velocity")]
# source values screened and regridded at a time (float64, per component): the steps are
# independent, so a whole day of a large model raster (the Delta's 20 m source: 2.5 M points x
# 29 steps, 0.58 GB a component in float64, several copies while screening) never exists at once
SOURCE_CHUNK_VALUES = 4_000_000
_COMMON = [("u", "v"), ("uo", "vo"), ("water_u", "water_v"), ("ucx", "ucy"),
           ("u_velocity", "v_velocity"), ("U", "V")]


def find_velocity(ds: xr.Dataset, common=_COMMON, geographic_source: bool | None = None):
    """(u name, v name, basis) by CF standard name, then by common names.

    basis is "geographic" (eastward/northward) or "source_grid" (along the source x/y axes);
    a common name without standard name counts as geographic when the source CRS is.
    """
    by_sn = {}
    for name, var in ds.data_vars.items():
        sn = var.attrs.get("standard_name")
        if sn:
            by_sn.setdefault(str(sn), name)
    for pairs, basis in ((_GEO_NAMES, "geographic"), (_GRID_NAMES, "source_grid")):
        for us, vs in pairs:
            if us in by_sn and vs in by_sn:
                return by_sn[us], by_sn[vs], basis
    for un, vn in common:
        if un in ds.data_vars and vn in ds.data_vars:
            return un, vn, "geographic" if geographic_source else "source_grid"
    raise ForecastError(
        "forecast has no u/v velocity variables (looked for standard names "
        "eastward/northward_sea_water_velocity, sea_water_x/y_velocity and names "
        f"{[p for p in common]}; file has {sorted(map(str, ds.data_vars))}): set "
        "forecast.variables: {u: NAME, v: NAME} in the region config")


def velocity_basis(crs) -> str:
    """Which axes the source's (u, v) follow: "geographic" (true east/north) for a lon/lat
    source, else "source_grid" (the projected CRS's x/y axes). Models run in a projected CRS
    (SCHISM, Delft3D-FM, our synthetic generator in UTM) label their plane x/y components
    "eastward/northward"; taking that label literally would rotate them by the meridian
    convergence (about 1 degree at the Delta) when the source and grid CRS are the same."""
    return "geographic" if crs.is_geographic else "source_grid"


def source_crs(ds: xr.Dataset, var: xr.DataArray, xcoord: xr.DataArray, ycoord: xr.DataArray,
               assume_crs: str | None = None):
    """The raster's CRS: grid_mapping variable (crs_wkt / spatial_ref / epsg_code / CF
    parameters), a conventional ``crs``/``spatial_ref`` variable, or CF lon/lat coordinates
    (taken as WGS 84, EPSG:4326), else ``assume_crs``; ForecastError when none is known."""
    gm = var.attrs.get("grid_mapping")
    candidates = []
    if gm:
        name = str(gm).split(":")[0].split()[0]
        if name not in ds.variables:
            raise ForecastError(f"grid_mapping variable {name!r} named by {var.name!r} is missing")
        candidates.append(ds[name].attrs)
    for name in ("crs", "spatial_ref", "projected_coordinate_system", "transverse_mercator"):
        if name in ds.variables:
            candidates.append(ds[name].attrs)
    for attrs in candidates:
        crs = crs_from_attrs(attrs)
        if crs is not None:
            return reconcile_crs(crs, assume_crs, f"forecast variable {var.name!r}")
    found = None
    if is_lonlat(xcoord) == "lon" and is_lonlat(ycoord) == "lat":
        found = CRS.from_epsg(4326)
    return reconcile_crs(found, assume_crs, f"forecast variable {var.name!r}")


def raster_weights(xs: np.ndarray, ys: np.ndarray, qx: np.ndarray, qy: np.ndarray
                   ) -> sp.csr_matrix:
    """Bilinear weights (n_query, ny*nx) from a rectilinear raster with ASCENDING centre
    coordinates ``xs`` (nx) / ``ys`` (ny) to query points (source CRS units).

    Queries within half a cell beyond the outermost centres take the edge values (the raster's
    cells extend that far); farther out, or non-finite, rows are empty (-> NaN).
    """
    nx, ny = xs.size, ys.size
    if nx < 2 or ny < 2:
        raise ForecastError(f"source raster must have at least 2x2 points, got {ny}x{nx}")
    hx0, hx1 = (xs[1] - xs[0]) / 2, (xs[-1] - xs[-2]) / 2
    hy0, hy1 = (ys[1] - ys[0]) / 2, (ys[-1] - ys[-2]) / 2
    inside = (np.isfinite(qx) & np.isfinite(qy) & (qx >= xs[0] - hx0) & (qx <= xs[-1] + hx1)
              & (qy >= ys[0] - hy0) & (qy <= ys[-1] + hy1))
    rows = np.nonzero(inside)[0]
    px, py = qx[rows], qy[rows]
    i = np.clip(np.searchsorted(xs, px, side="right") - 1, 0, nx - 2)
    j = np.clip(np.searchsorted(ys, py, side="right") - 1, 0, ny - 2)
    tx = np.clip((px - xs[i]) / (xs[i + 1] - xs[i]), 0.0, 1.0)
    ty = np.clip((py - ys[j]) / (ys[j + 1] - ys[j]), 0.0, 1.0)
    cols = np.stack([j * nx + i, j * nx + i + 1, (j + 1) * nx + i, (j + 1) * nx + i + 1], 1)
    w = np.stack([(1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty], 1)
    m = sp.csr_matrix((w.ravel(), (np.repeat(rows, 4), cols.ravel())),
                      shape=(qx.size, nx * ny))
    m.eliminate_zeros()
    return m


@reader("cf_grid")
def read_cf_grid(ds: xr.Dataset, grid: Grid, *, path: str, assume_crs: str | None = None,
                 assume_units: str | None = None, variables=None, screen=None) -> xr.Dataset:
    """CF raster ``ds`` -> u, v on the solve grid (see module docstring and
    ``base.open_forecast`` for the configured fallbacks and ``screen``)."""
    try:
        picked = pick_velocity(ds, variables, path)
        uname, vname, basis = (*picked, None) if picked else find_velocity(ds)
    except ForecastError as exc:
        raise ForecastError(exc if str(exc).startswith(path) else f"{path}: {exc}") from None
    u, v = ds[uname], ds[vname]
    if u.dims != v.dims:
        raise ForecastError(f"{path}: {uname} dims {u.dims} differ from {vname} dims {v.dims}")
    tdim = _time_dim(u, path)
    ydim, xdim = u.dims[-2], u.dims[-1]
    extra = [d for d in u.dims if d not in (tdim, ydim, xdim)]
    for d in extra:
        if u.sizes[d] != 1:
            raise ForecastError(f"{path}: velocity has an extra dimension {d!r} of size "
                                f"{u.sizes[d]} (3-D output?); give a depth-averaged field")
    u = u.squeeze(extra, drop=True).transpose(tdim, ydim, xdim)
    v = v.squeeze(extra, drop=True).transpose(tdim, ydim, xdim)
    if xdim not in ds.coords or ydim not in ds.coords:
        raise ForecastError(f"{path}: raster dims {ydim!r}/{xdim!r} have no 1-D coordinates "
                            "(curvilinear grids are not a CF raster; use UGRID)")
    xc, yc = ds[xdim], ds[ydim]
    try:
        crs = source_crs(ds, ds[uname], xc, yc, assume_crs)
    except ForecastError as exc:
        raise ForecastError(f"{path}: {exc}") from None
    basis = velocity_basis(crs)
    xs, ys = xc.values.astype(np.float64), yc.values.astype(np.float64)
    uvals, vvals = u.values, v.values  # the file's dtype: converted to float64 a chunk of steps at a time below
    for axis, c in ((2, xs), (1, ys)):
        d = np.diff(c)
        if not (np.all(d > 0) or np.all(d < 0)):
            raise ForecastError(f"{path}: raster coordinate along axis {axis} is not monotonic")
    if xs[1] < xs[0]:
        xs, uvals, vvals = xs[::-1], uvals[:, :, ::-1], vvals[:, :, ::-1]
    if ys[1] < ys[0]:  # north-up raster: flip once, here
        ys, uvals, vvals = ys[::-1], uvals[:, ::-1, :], vvals[:, ::-1, :]

    X, Y = np.meshgrid(grid.x, grid.y)  # [iy, ix], y up
    to_src = Transformer.from_crs(grid.crs, crs, always_xy=True)
    qx, qy = (np.asarray(a, dtype=np.float64).ravel() for a in to_src.transform(X, Y))
    if crs.is_geographic and xs.max() > 180.0:
        qx = np.mod(qx, 360.0)  # 0..360 longitudes
    weights = raster_weights(xs, ys, qx, qy)
    nt = uvals.shape[0]
    units = velocity_units(ds, uname, vname, assume_units, path)
    sx, sy = (a.ravel() for a in np.meshgrid(xs, ys))
    neighbours = raster_neighbours(ys.size, xs.size) if screen is not None else None
    used = np.flatnonzero(np.bincount(weights.indices, minlength=weights.shape[1])) if screen is not None else None
    tvals = ds[tdim].values
    uo = np.empty((nt, weights.shape[0]))
    vo = np.empty((nt, weights.shape[0]))
    findings = None
    step = max(1, SOURCE_CHUNK_VALUES // max(1, xs.size * ys.size))
    for k0 in range(0, nt, step):  # screening and regridding are per step: chunks change no value
        k1 = min(nt, k0 + step)
        try:
            uflat, vflat, found = screen_source(
                uvals[k0:k1].astype(np.float64).reshape(k1 - k0, -1),
                vvals[k0:k1].astype(np.float64).reshape(k1 - k0, -1), screen, units=units,
                neighbours=neighbours, x=sx, y=sy, times=tvals[k0:k1], what="raster point", used=used)
        except ForecastError as exc:
            raise ForecastError(f"{path}: {exc}") from None
        if findings is None:
            findings = found
        elif "steps" in found:
            findings["steps"].update(found["steps"])
        uo[k0:k1] = apply_masked(weights, uflat)
        vo[k0:k1] = apply_masked(weights, vflat)
    angle = component_angle(grid, crs, basis, qx, qy, np.diff(weights.indptr) > 0)
    uo, vo = rotate(uo, vo, angle)
    return wrap_output(uo.reshape(nt, *grid.shape), vo.reshape(nt, *grid.shape),
                       ds[tdim].values, grid, units=units, source_crs=crs,
                       extra_attrs={"source_velocity_basis": basis,
                                    "source_variables": f"{uname},{vname}",
                                    "source_qc": json.dumps(findings, sort_keys=True)})


def _time_dim(var: xr.DataArray, path: str) -> str:
    for d in var.dims:
        if d in var.coords and np.issubdtype(var[d].dtype, np.datetime64):
            return d
    for d in var.dims:
        if d.lower() in ("time", "t"):
            raise ForecastError(f"{path}: time coordinate {d!r} is not CF-decodable (units like "
                                "'seconds since 2026-01-01T00:00:00Z' expected)")
    raise ForecastError(f"{path}: velocity {var.name!r} has no time dimension")
