"""Reader for ANUGA's ``.sww`` output (netCDF): the hydro model as one more forecast format.

What an ``.sww`` holds and what this reader makes of it:
- node coordinates ``x``, ``y`` RELATIVE to the global attributes ``xllcorner``/``yllcorner``
  (metres): added back here;
- no CRS (only ``zone``/``projection``, often -1/"UTM"): the CRS comes from ``driftnav_crs``
  (written by ``tasks.ingest.hydro``), else ``forecast.crs`` of the region config, else an
  error naming that key;
- momentum ``xmomentum``/``ymomentum`` (m²/s, depth-integrated), not velocity, with ``stage``
  and ``elevation`` (m) at the nodes (``smoothing``: vertex averages) and at the centroids
  (``*_c``); velocity = momentum / depth at the nodes, NaN where the depth is under
  :data:`DRY_DEPTH_M` (dry nodes drop out of the interpolation stencil, like SCHISM's dry flags);
- ``time`` in seconds after the ``starttime`` attribute (s since 1970-01-01 UTC when
  ``timezone`` is UTC, as the hydro model writes it).
Regridding is the UGRID reader's: each solve-grid cell centre takes the barycentric
interpolation of the triangle holding it (:class:`UgridRegridder`). A cell centre outside every
triangle but within one median triangle edge of a node takes that nearest node's value (NaN if it
is dry); farther out, NaN. Why: the model's domain is the water layer cleaned for meshing (a few
metres of the banks' sub-mesh detail are gone), so without it a handful of the region's water
cells at the banks (4 of 5,981 at 10 m, 20 m triangles) would be NaN and ingest would refuse the
file. Components are along the CRS axes (grid x/y when the CRS is the grid's).
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import xarray as xr
from scipy.spatial import cKDTree

from tasks.grid import Grid
from tasks.ingest.adapters.base import (
    ForecastError,
    component_angle,
    crs_from_attrs,
    reader,
    reconcile_crs,
    rotate,
    wrap_output,
)
from tasks.ingest.adapters.ugrid import Mesh, get_regridder

DRY_DEPTH_M = 0.05  # thinner water has no meaningful velocity (momentum / depth blows up)
SWW_VARIABLES = ("x", "y", "volumes", "stage", "elevation", "xmomentum", "ymomentum", "time")


def sww_mesh(ds: xr.Dataset, assume_crs: str | None, path: str) -> Mesh:
    """The triangle mesh of an ``.sww`` in absolute coordinates (m) with its CRS."""
    missing = [v for v in SWW_VARIABLES if v not in ds.variables]
    if missing:
        raise ForecastError(f"{path}: ANUGA .sww lacks {missing}")
    x = ds["x"].values.astype(np.float64) + float(ds.attrs.get("xllcorner", 0.0))
    y = ds["y"].values.astype(np.float64) + float(ds.attrs.get("yllcorner", 0.0))
    faces = ds["volumes"].values.astype(np.int64)
    found = None
    if ds.attrs.get("driftnav_crs"):
        found = crs_from_attrs({"crs_wkt": ds.attrs["driftnav_crs"]})
    crs = reconcile_crs(found, assume_crs, f"{path} (ANUGA .sww)")
    return Mesh(x, y, faces, crs, node_dim=ds["x"].dims[0], face_dim=ds["volumes"].dims[0], name="sww")


def sww_times(ds: xr.Dataset) -> np.ndarray:
    """Stored times as datetime64[ns] UTC: ``starttime`` + ``time`` (s)."""
    tz = str(ds.attrs.get("timezone", "UTC"))
    t = float(ds.attrs.get("starttime", 0.0)) + ds["time"].values.astype(np.float64)
    idx = pd.to_datetime(np.round(t * 1e3).astype("int64"), unit="ms")
    if tz not in ("UTC", "utc", "GMT"):
        idx = idx.tz_localize(tz).tz_convert("UTC").tz_localize(None)
    return idx.values.astype("datetime64[ns]")


def node_velocity(ds: xr.Dataset) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v, depth) at the nodes, (time, n_node) m/s and m; NaN velocity where dry."""
    stage = ds["stage"].values.astype(np.float64)
    elev = ds["elevation"].values.astype(np.float64)
    depth = stage - (elev if elev.ndim == 2 else elev[None, :])
    wet = depth > DRY_DEPTH_M
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(wet, ds["xmomentum"].values / depth, np.nan)
        v = np.where(wet, ds["ymomentum"].values / depth, np.nan)
    return u, v, depth


def bank_fill(mesh: Mesh, rg) -> tuple[np.ndarray, np.ndarray]:
    """(cells, nodes): the grid cells (flat ``[iy, ix]`` indices) outside every triangle whose
    centre lies within one median triangle edge (m) of a mesh node, and that nearest node."""
    outside = np.nonzero(~rg.located & np.isfinite(rg.qx) & np.isfinite(rg.qy))[0]
    if outside.size == 0:
        return outside, outside
    f = mesh.faces
    ex = mesh.node_x[f] - mesh.node_x[np.roll(f, 1, axis=1)]
    ey = mesh.node_y[f] - mesh.node_y[np.roll(f, 1, axis=1)]
    limit = float(np.median(np.hypot(ex, ey)))
    dist, node = cKDTree(np.column_stack([mesh.node_x, mesh.node_y])).query(
        np.column_stack([rg.qx[outside], rg.qy[outside]]), distance_upper_bound=limit)
    ok = np.isfinite(dist)
    return outside[ok], node[ok]


@reader("anuga")
def read_anuga(ds: xr.Dataset, grid: Grid, *, path: str, assume_crs: str | None = None,
               assume_units: str | None = None, variables=None, screen=None) -> xr.Dataset:
    """ANUGA ``.sww`` ``ds`` -> u, v (m/s) on the solve grid (see the module docstring and
    ``base.open_forecast``). ``variables`` must be None (the pair is computed from momentum);
    ``assume_units`` must be None or a m/s spelling (the velocities are computed here in m/s)."""
    from tasks.ingest.qc import mesh_neighbours, screen_source, speed_unit_factor  # qc imports adapters: at call time

    if variables is not None:
        raise ForecastError(f"{path}: an ANUGA .sww has no velocity variables to pick; its velocity is "
                            "momentum / depth: remove forecast.variables")
    if assume_units is not None and speed_unit_factor(assume_units) != 1.0:
        raise ForecastError(f"{path}: an ANUGA .sww gives m/s; forecast.units = {assume_units!r} "
                            "does not apply: remove it")
    try:
        mesh = sww_mesh(ds, assume_crs, path)
    except ForecastError as exc:
        raise ForecastError(exc if str(exc).startswith(path) else f"{path}: {exc}") from None
    u, v, depth = node_velocity(ds)
    times = sww_times(ds)
    rg = get_regridder(mesh, grid)
    try:
        u, v, findings = screen_source(
            u, v, screen, units="m s-1",
            neighbours=mesh_neighbours(mesh.faces, mesh.n_node, "node") if screen is not None else None,
            x=mesh.node_x, y=mesh.node_y, times=times, what="node",
            used=np.unique(rg.node_weights.indices) if screen is not None else None)
    except ForecastError as exc:
        raise ForecastError(f"{path}: {exc}") from None
    nt = u.shape[0]
    uo = rg.apply(u, "node").reshape(nt, -1)
    vo = rg.apply(v, "node").reshape(nt, -1)
    near, node = bank_fill(mesh, rg)
    uo[:, near] = u[:, node]
    vo[:, near] = v[:, node]
    valid = rg.located.copy()
    valid[near] = True
    angle = component_angle(grid, mesh.crs, "source_grid", rg.qx, rg.qy, valid)
    uo, vo = rotate(uo, vo, angle)
    return wrap_output(uo.reshape(nt, *grid.shape), vo.reshape(nt, *grid.shape), times, grid,
                       units="m s-1", source_crs=mesh.crs,
                       extra_attrs={"source_velocity_basis": "source_grid",
                                    "source_variables": "xmomentum/depth,ymomentum/depth",
                                    "source_location": "node", "source_mesh_sha256": mesh.digest,
                                    "source_qc": json.dumps(findings, sort_keys=True),
                                    "source_dry_depth_m": DRY_DEPTH_M,
                                    "source_model": f"ANUGA {ds.attrs.get('anuga_version', '?')}"})
