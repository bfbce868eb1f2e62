"""Tile files: one netCDF per tile (its window's masks and the flow of every tide phase) beside
a tile index (tasks/solve/tiles.py, ``tiles.json``).

``tile_<id>.nc`` holds, on the window's ``y``/``x`` (cell centres, metres, ascending): the masks
of the inputs (``water``, ``t_shore_<variant>``, ``t_center_<variant>``, ``avoid_<variant>``,
uint8) and ``u``/``v`` (m/s, east/north) on ``phase, y, x``, with the window's ``grid_*``
attributes and the tile's core offsets. Written atomically; read by a worker for one tile.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import xarray as xr
from pyproj import Transformer
from scipy import ndimage

from catalog.atomic import atomic_output
from catalog.ncio import NETCDF_LOCK  # re-entrant: tiles_from_inputs writes while it reads
from tasks.grid import Grid
from tasks.ingest import adapters, qc
from tasks.ingest.adapters.base import detect_format, pick_velocity
from tasks.ingest.adapters.cf_grid import find_velocity, source_crs
from tasks.ingest.expressions import variant_masks
from tasks.ingest.inputs import interpolate_in_time
from tasks.ingest.lanes import derive_lanes
from tasks.ingest.layers import read_layer
from tasks.ingest.rasterize import rasterize_gdf
from tasks.ingest.region import region_grid
from tasks.solve.tiles import DEFAULT_HALO, DEFAULT_TILE, Tile, TileIndex, plan_tiles


def tile_path(folder: str | Path, tile_id: str) -> Path:
    return Path(folder) / f"tile_{tile_id}.nc"


def write_tile(index: TileIndex, t: Tile, data: dict, phases, folder: str | Path, attrs=None) -> Path:
    """``tile_<id>.nc`` from window arrays: ``data`` name -> bool/uint8 ``[iy, ix]`` mask or
    float ``[phase, iy, ix]`` flow (m/s); ``phases``: the phase names."""
    g = index.window_grid(t)
    vars_ = {}
    for name, a in data.items():
        a = np.asarray(a)
        if a.shape[-2:] != t.window_shape:
            raise ValueError(f"{name} has shape {a.shape}, expected the window {t.window_shape} of tile {t.id}")
        if a.ndim == 3:
            vars_[name] = (("phase", "y", "x"), a.astype(np.float64), {"units": "m s-1"})
        else:
            vars_[name] = (("y", "x"), a.astype(np.uint8))
    coords = g.coords()
    coords["phase"] = ("phase", np.asarray(list(phases), dtype=object))
    ds = xr.Dataset(vars_, coords=coords, attrs={
        **g.to_attrs(), **(attrs or {}), "tile_id": t.id, "tile_core": json.dumps(list(t.core)),
        "tile_window": json.dumps(list(t.window))})
    path = tile_path(folder, t.id)
    with NETCDF_LOCK, atomic_output(path, ".nc.part") as tmp:
        ds.to_netcdf(tmp, engine="netcdf4")
    return path


def read_tile(folder: str | Path, tile_id: str, names, phase: str | None = None) -> dict:
    """The window arrays ``names`` of one tile (masks as bool, flow of ``phase`` as float64)."""
    path = tile_path(folder, tile_id)
    out = {}
    with NETCDF_LOCK, xr.open_dataset(path, engine="netcdf4") as ds:
        for n in names:
            if n not in ds:
                raise ValueError(f"tile file {path} has no variable {n!r} (have {sorted(ds.data_vars)})")
            da = ds[n]
            if "phase" in da.dims:
                if phase not in list(ds["phase"].values):
                    raise ValueError(f"tide phase {phase!r} is not in tile file {path}")
                out[n] = np.ascontiguousarray(da.sel(phase=phase).values, dtype=np.float64)
            else:
                out[n] = np.ascontiguousarray(da.values.astype(bool))
    return out


def tiles_from_inputs(inputs_path: str | Path, folder: str | Path, *, tile: int = DEFAULT_TILE,
                      halo: int = DEFAULT_HALO, keep: int | None = None) -> TileIndex:
    """Cut an inputs file (tasks/ingest/inputs.py) into water-only tiles under ``folder``: the
    index ``tiles.json`` and one ``tile_<id>.nc`` per tile. Reads one window at a time from the
    file (netCDF slabs), never the whole grid."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with NETCDF_LOCK, xr.open_dataset(inputs_path, engine="netcdf4") as ds:
        grid = Grid.from_attrs(ds.attrs)
        names = [n for n in ds.data_vars if n == "water" or n.startswith(("t_shore_", "t_center_", "avoid_"))]
        water = ds["water"]

        def holds_water(block: Grid) -> bool:
            iy0 = round((block.y0 - grid.y0) / grid.dy)
            ix0 = round((block.x0 - grid.x0) / grid.dx)
            return bool(water.isel(y=slice(iy0, iy0 + block.ny), x=slice(ix0, ix0 + block.nx)).values.any())

        index = plan_tiles(grid, holds_water, tile=tile, halo=halo, keep=keep)
        phases = [str(p) for p in ds["phase"].values]
        for t in index.tiles.values():
            wy0, wy1, wx0, wx1 = t.window
            win = ds.isel(y=slice(wy0, wy1), x=slice(wx0, wx1))
            data = {n: win[n].values for n in names}
            data["u"] = win["u"].transpose("phase", "y", "x").values
            data["v"] = win["v"].transpose("phase", "y", "x").values
            write_tile(index, t, data, phases, folder, {"region_id": str(ds.attrs.get("region_id", ""))})
    index.write(folder)
    return index



SOURCE_MARGIN = 3  # source cells kept around a window: bilinear weights + the spike test's neighbours


def source_window(fc: xr.Dataset, g: Grid, settings) -> xr.Dataset:
    """The part of a CF-raster forecast ``fc`` that regridding onto window grid ``g`` reads:
    the source rows and columns whose centres fall in the window's box (in the source CRS, from
    points along its edges) plus SOURCE_MARGIN cells, so bilinear weights and the screening's
    4-neighbour spike test see the same values as on the whole source; the whole of ``fc`` for
    other formats or when the window falls outside it. Why: the reader converts and screens
    every source point it is given, so a whole 20 m model day per window is O(box) per tile
    (3.3 GB and minutes at the Delta's 20 m). ``settings``: the region's ``forecast``."""
    if detect_format(fc) != "cf_grid":
        return fc
    picked = pick_velocity(fc, settings.variables, "forecast")
    uname = picked[0] if picked else find_velocity(fc)[0]
    ydim, xdim = fc[uname].dims[-2], fc[uname].dims[-1]
    if xdim not in fc.coords or ydim not in fc.coords:
        return fc
    crs = source_crs(fc, fc[uname], fc[xdim], fc[ydim], settings.crs)
    ex = np.linspace(g.x0, g.x0 + g.nx * g.dx, 33)
    ey = np.linspace(g.y0, g.y0 + g.ny * g.dy, 33)
    bx = np.concatenate([ex, ex, np.full(33, ex[0]), np.full(33, ex[-1])])
    by = np.concatenate([np.full(33, ey[0]), np.full(33, ey[-1]), ey, ey])
    qx, qy = Transformer.from_crs(g.crs, crs, always_xy=True).transform(bx, by)
    if crs.is_geographic and float(np.max(fc[xdim].values)) > 180.0:
        qx = np.mod(qx, 360.0)
    sel = {}
    for dim, q in ((xdim, qx), (ydim, qy)):
        c = fc[dim].values.astype(np.float64)
        inside = np.nonzero((c >= np.min(q)) & (c <= np.max(q)))[0]
        if inside.size == 0:
            return fc
        sel[dim] = slice(max(0, int(inside.min()) - SOURCE_MARGIN), int(inside.max()) + SOURCE_MARGIN + 1)
    return fc.isel(sel)


LANE_GRID_MAX_CELLS = 16_000_000  # the lane grid's cap: ~50 bytes a cell while the lanes are derived


def coarsening(grid: Grid, max_cells: int) -> int:
    """The least integer k for which ``grid`` coarsened k × k to one cell (ceil(nx/k) ×
    ceil(ny/k) cells) has at most ``max_cells`` cells (1: the grid itself fits)."""
    k = 1
    while math.ceil(grid.nx / k) * math.ceil(grid.ny / k) > max_cells:
        k += 1
    return k


def lane_grid(grid: Grid) -> tuple[Grid, int]:
    """(the grid derived lanes are computed on, its coarsening factor k): ``grid`` itself (k = 1)
    while it has at most LANE_GRID_MAX_CELLS cells, else ``grid`` coarsened by the least integer
    k that keeps it under the cap (cells k·dx × k·dy, same origin, covering the grid). The
    medial axis and the path along it need the water as a whole (a skeleton and a shortest path
    are not local), so this one raster of the box stays; at ≤ 16 M cells it is ≤ 0.8 GB while
    :func:`tasks.ingest.lanes.derive_lanes` runs, and the solve grid's own layers never exist."""
    k = coarsening(grid, LANE_GRID_MAX_CELLS)
    if k == 1:
        return grid, 1
    return Grid(grid.crs, grid.x0, grid.y0, grid.dx * k, grid.dy * k, math.ceil(grid.nx / k),
                math.ceil(grid.ny / k)), k


def _window_lanes(lanes_cfg, lanes: dict, k: int, t: Tile, water: np.ndarray, spacing) -> dict:
    """The derived layers (tasks/ingest/lanes.py) on tile ``t``'s window: with k = 1 the window
    of the lane grid's masks, exactly the whole-grid ingest's; with k > 1 ``land`` and ``bank``
    from the window's own water (the distance to land is local: exact where the halo is at
    least the bank width plus a cell), the corridors and centre strips sampled from the lane
    grid at the cells' centres and cut to the window's water (centre strips also kept off the
    bank as derive_lanes does)."""
    wy0, wy1, wx0, wx1 = t.window
    if k == 1:
        return {n: m[wy0:wy1, wx0:wx1] for n, m in lanes.items()}
    dy, dx = spacing
    to_land = ndimage.distance_transform_edt(water, sampling=(dy, dx)) - 0.5 * min(dx, dy)
    out = {"land": ~water, "bank": water & (to_land <= lanes_cfg.bank_width_m)}
    iy = np.arange(wy0, wy1) // k
    ix = np.arange(wx0, wx1) // k
    keep_off = lanes_cfg.bank_width_m + max(dx, dy)
    for n, m in lanes.items():
        if n.startswith("corridor_"):
            out[n] = water & m[np.ix_(iy, ix)]
        elif n.startswith("centre_"):
            out[n] = water & m[np.ix_(iy, ix)] & (to_land > keep_off)
    return out


def tiles_from_region(region, forecast_path: str | Path, folder: str | Path, phase_times: dict, *,
                      resolution: float | None = None, tile: int = DEFAULT_TILE, halo: int = DEFAULT_HALO,
                      keep: int | None = None, only=None) -> TileIndex:
    """Cut ``region`` (tasks.ingest.region.RegionConfig) into water-only tiles under ``folder``
    straight from its GIS layers and a forecast file, window by window: each window's layers
    are rasterised on that window's grid (obstacles all-touched, the rest by cell centre, as
    tasks.ingest.rasterize), its path variants' masks evaluated there, and the forecast
    regridded onto it (tasks.ingest.adapters.open_forecast, from :func:`source_window`) and interpolated to
    ``phase_times`` (phase name -> UTC time), flow 0 off the water. Nothing holds the solve
    grid's bounding raster of a layer or of the flow. Derived lanes (``lanes:`` in the region)
    come from the water rasterised once on :func:`lane_grid` (the solve grid up to 16 M cells:
    then every mask equals the whole-grid ingest's), see :func:`_window_lanes`. Not here: the
    forecast's quality control of tasks.ingest.qc, which judges the whole day's field.
    ``only``: cut just these tile ids and write no ``tiles.json`` (a sample, for
    benchmarks/delta_ingest.py); the index returned still plans every tile."""

    if not phase_times:
        raise ValueError("phase_times is empty: name at least one tide phase and its UTC time")
    folder = Path(folder)
    grid = region_grid(region, resolution)
    gdfs = {n: read_layer(region.layers_path, n, grid.crs) for n in region.layer_names}
    water_gdf = gdfs[region.water_layer]
    index = plan_tiles(grid, lambda g: bool(rasterize_gdf(water_gdf, g, all_touched=False).any()),
                       tile=tile, halo=halo, keep=keep)
    lanes_cfg = getattr(region, "lanes", None)
    lanes, k = {}, 1
    if lanes_cfg is not None:
        lgrid, k = lane_grid(grid)
        if k > 1 and halo * min(grid.dx, grid.dy) < lanes_cfg.bank_width_m + 2 * max(grid.dx, grid.dy):
            raise ValueError(f"halo {halo} cells is narrower than lanes.bank_width_m + 2 cells: the bank band "
                             "of a window would miss land beyond it (--halo)")
        lanes = derive_lanes(rasterize_gdf(water_gdf, lgrid, all_touched=False), lgrid, lanes_cfg.sections,
                             lanes_cfg.branches, centre_width_m=lanes_cfg.centre_width_m,
                             bank_width_m=lanes_cfg.bank_width_m)
        lanes = {n: m for n, m in lanes.items() if k == 1 or n.startswith(("corridor_", "centre_"))}
    fc_all = adapters.base.load_netcdf(forecast_path)
    names = list(phase_times)
    at = np.array([np.datetime64(str(phase_times[n]).replace("+00:00", ""), "ns") for n in names])
    for t in index.tiles.values():
        if only is not None and t.id not in only:
            continue
        g = index.window_grid(t)
        layers = {n: rasterize_gdf(gdf, g, all_touched=n in region.obstacle_layers) for n, gdf in gdfs.items()}
        water = layers[region.water_layer]
        if lanes_cfg is not None:
            layers.update(_window_lanes(lanes_cfg, lanes, k, t, water, (grid.dy, grid.dx)))
        data = {"water": water}
        for vname, variant in region.path_variants.items():
            data[f"t_shore_{vname}"], data[f"t_center_{vname}"], data[f"avoid_{vname}"] = variant_masks(variant, layers)
        fc = adapters.open_forecast(source_window(fc_all, g, region.forecast), grid=g,
                                    **qc.open_options(region.forecast))
        fc = qc.standardize(fc, water_shape=water.shape)
        times = fc["time"].values.astype("datetime64[ns]")
        for name in ("u", "v"):
            f = interpolate_in_time(times, np.asarray(fc[name].transpose("time", "y", "x").values, dtype=np.float64), at)
            if not np.isfinite(f[:, water]).all():
                raise ValueError(f"forecast {forecast_path} is not finite on the water of tile {t.id} "
                                 f"at the phase times; check that it covers them (phase_times)")
            f[:, ~water] = 0.0
            data[name] = f
        write_tile(index, t, data, names, folder, {"region_id": region.region_id})
    if only is None:
        index.write(folder)
    return index
