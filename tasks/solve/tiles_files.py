"""Tile files: one netCDF per tile (its window's masks and the flow of every tide phase) beside
a tile index (tasks/solve/tiles.py, ``tiles.json``).

``tile_<id>.nc`` holds, on the window's ``y``/``x`` (cell centres, metres, ascending): the masks
of the inputs (``water``, ``t_shore_<variant>``, ``t_center_<variant>``, ``avoid_<variant>``,
uint8) and ``u``/``v`` (m/s, east/north) on ``phase, y, x``, with the window's ``grid_*``
attributes and the tile's core offsets. Written atomically (zlib, lossless); read by a worker
for one tile.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import netCDF4
import numpy as np
import xarray as xr
from pyproj import Transformer
import shapely
from scipy import ndimage

from catalog.atomic import atomic_output
from catalog.ncio import NETCDF_LOCK  # re-entrant: tiles_from_inputs writes while it reads
from tasks.grid import Grid
from tasks.ingest import adapters, qc
from tasks.ingest.adapters.base import detect_format, pick_velocity, to_utc_datetime64
from tasks.ingest.adapters.cf_grid import find_velocity, source_crs
from tasks.ingest.expressions import variant_masks
from tasks.ingest.inputs import interpolate_in_time
from tasks.ingest.lanes import derive_lanes
from tasks.ingest.layers import read_layer
from tasks.ingest.rasterize import burnable, rasterize_gdf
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
    # lossless zlib (level 1, byte shuffle), one chunk per phase: a window is mostly land (flow
    # 0, masks 0), so a Delta 5 m tile is 2.5 MiB instead of 27, and read_tile's one phase one chunk
    encoding = {n: {"zlib": True, "complevel": 1, "shuffle": True,
                    **({"chunksizes": (1, *t.window_shape)} if ds[n].ndim == 3 else {})} for n in ds.data_vars}
    path = tile_path(folder, t.id)
    with NETCDF_LOCK, atomic_output(path, ".nc.part") as tmp:
        ds.to_netcdf(tmp, engine="netcdf4", encoding=encoding)
    return path


def read_tile(folder: str | Path, tile_id: str, names, phase: str | None = None) -> dict:
    """The window arrays ``names`` of one tile (masks as bool, flow of ``phase`` as float64, its
    fill value NaN). Read by netCDF4 itself, not xarray: the solve reads every tile file once a
    phase, and xarray's open (coordinates, indexes, decoding) cost about twice the read itself
    (docs/benchmarks.md, tday)."""
    path = tile_path(folder, tile_id)
    out = {}
    with NETCDF_LOCK, netCDF4.Dataset(path, "r") as ds:
        have = {n: v for n, v in ds.variables.items() if n not in ds.dimensions}
        for n in names:
            if n not in have:
                raise ValueError(f"tile file {path} has no variable {n!r} (have {sorted(have)})")
            var = have[n]
            if "phase" in var.dimensions:
                phases = [str(x) for x in ds.variables["phase"][:]]
                if phase not in phases:
                    raise ValueError(f"tide phase {phase!r} is not in tile file {path}")
                var.set_auto_maskandscale(True)  # the fill value (and any scale) as xarray decodes them
                k = var.dimensions.index("phase")
                a = var[(slice(None),) * k + (phases.index(phase),)]
                out[n] = np.ascontiguousarray(np.ma.filled(np.ma.asarray(a, dtype=np.float64), np.nan))
            else:
                var.set_auto_maskandscale(False)  # uint8 masks, no fill value (write_tile)
                out[n] = np.ascontiguousarray(var[:].astype(bool))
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


def needed_steps(fc: xr.Dataset, settings, at) -> xr.Dataset:
    """A CF-raster forecast ``fc`` cut to the time steps linear interpolation at ``at``
    (datetime64, UTC) reads (tasks.ingest.qc.steps_needed); other formats whole. Exact: the
    reader screens and regrids each step on its own, and interpolating on the kept steps takes
    the same bracketing pair. Why: the phase times of a day read ~20 of the model's 29 steps,
    and every window regrids each step it is given."""
    if detect_format(fc) != "cf_grid":
        return fc
    picked = pick_velocity(fc, settings.variables, "forecast")
    uname = picked[0] if picked else find_velocity(fc)[0]
    tdim = next((d for d in fc[uname].dims if d in fc.coords and np.issubdtype(fc[d].dtype, np.datetime64)), None)
    if tdim is None:
        return fc
    return fc.isel({tdim: qc.steps_needed(to_utc_datetime64(fc[tdim].values), at)})


REPAIR_MARGIN = 16  # cells beyond a window a NaN repair first looks (doubled until the repair is exact)


def _window_flow(fc_all: xr.Dataset, g: Grid, settings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times datetime64[ns], u, v float64 m/s on ``[time, iy, ix]``) of the forecast regridded
    onto window grid ``g`` (:func:`source_window`), unscreened for NaN."""
    fc = adapters.open_forecast(source_window(fc_all, g, settings), grid=g, **qc.open_options(settings))
    fc = qc.standardize(fc, water_shape=g.shape)
    return (fc["time"].values.astype("datetime64[ns]"), fc["u"].transpose("time", "y", "x").values,
            fc["v"].transpose("time", "y", "x").values)


def _repaired_flow(fc_all: xr.Dataset, index: TileIndex, t: Tile, settings, steps, water: np.ndarray):
    """(u, v) of tile ``t``'s window with the NaN water cells of ``steps`` filled as the
    whole-grid ingest fills them (tasks.ingest.qc.validate_forecast, ``allow_nan_repair``: the
    nearest finite cell of the same step, scipy's EDT over the step's NaN cells). Regridded on
    the window grown by a margin of m cells (clipped to the grid): a fill found within m cells
    is the whole grid's (every cell beyond the margin is farther), else m is doubled."""
    grid, margin = index.grid, REPAIR_MARGIN
    wy0, wy1, wx0, wx1 = t.window
    while True:
        ey0, ey1 = max(0, wy0 - margin), min(grid.ny, wy1 + margin)
        ex0, ex1 = max(0, wx0 - margin), min(grid.nx, wx1 + margin)
        ge = Grid(grid.crs, grid.x0 + ex0 * grid.dx, grid.y0 + ey0 * grid.dy, grid.dx, grid.dy, ex1 - ex0, ey1 - ey0)
        _, ue, ve = _window_flow(fc_all, ge, settings)
        oy, ox = wy0 - ey0, wx0 - ex0
        sl = (slice(oy, oy + water.shape[0]), slice(ox, ox + water.shape[1]))
        u, v = ue[:, sl[0], sl[1]].copy(), ve[:, sl[0], sl[1]].copy()
        far = 0.0
        for k in steps:
            holes = ~(np.isfinite(ue[k]) & np.isfinite(ve[k]))
            fill = holes[sl] & water
            if fill.any():
                grown = np.zeros_like(holes)
                grown[sl] = fill
                sy, sx = qc.nearest_finite(holes, grown)
                fy, fx = np.nonzero(fill)
                far = max(far, float(np.max(np.hypot(sy - (fy + oy), sx - (fx + ox)))))
                u[k][fill] = ue[k][sy, sx]
                v[k][fill] = ve[k][sy, sx]
        if far <= margin:
            return u, v
        margin = max(1, 2 * margin)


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


@dataclass
class _Cut:
    """What every window of :func:`tiles_from_region` reads: plain data, sent once to each
    process of its pool (``fc_all``, the forecast cut to the needed steps, is opened by each
    process itself from ``forecast_path``: it is the largest piece, and a file)."""

    region: object
    forecast_path: str
    folder: Path
    index: TileIndex
    shapes: dict
    lanes_cfg: object
    lanes: dict
    k: int
    names: list
    at: np.ndarray
    fc_all: xr.Dataset | None = None

    def opened(self) -> "_Cut":
        """This cut with its forecast loaded (``fc_all``), once."""
        if self.fc_all is None:
            self.fc_all = needed_steps(adapters.base.load_netcdf(self.forecast_path), self.region.forecast, self.at)
        return self


def _cut_window(c: _Cut, tid: str) -> tuple[int, int]:
    """Write tile ``tid``'s file (its window's layers, variant masks and flow at the phase
    times) and return (its core's NaN-repaired water cells, its core's water cells)."""
    region, t = c.region, c.index.tiles[tid]
    g = c.index.window_grid(t)
    layers = {n: rasterize_gdf(c.shapes[n], g, all_touched=n in region.obstacle_layers) for n in c.shapes}
    water = layers[region.water_layer]
    if c.lanes_cfg is not None:
        layers.update(_window_lanes(c.lanes_cfg, c.lanes, c.k, t, water, (c.index.grid.dy, c.index.grid.dx)))
    data = {"water": water}
    for vname, variant in region.path_variants.items():
        data[f"t_shore_{vname}"], data[f"t_center_{vname}"], data[f"avoid_{vname}"] = variant_masks(variant, layers)
    times, u, v = _window_flow(c.fc_all, g, region.forecast)
    steps = qc.steps_needed(times, c.at)
    bad = ~(np.isfinite(u[steps]) & np.isfinite(v[steps])).all(axis=0) & water
    if bad.any():  # model water narrower than the cells' (a coarse model grid): as validate_forecast
        if not region.forecast.allow_nan_repair:
            raise ValueError(f"forecast {c.forecast_path} has NaN inside water in {int(bad.sum())} cells of tile "
                             f"{t.id} at the phase times (repair not allowed: forecast.allow_nan_repair)")
        u, v = _repaired_flow(c.fc_all, c.index, t, region.forecast, steps, water)
    for name, f in (("u", u), ("v", v)):
        f = interpolate_in_time(times, f, c.at)
        if not np.isfinite(f[:, water]).all():
            raise ValueError(f"forecast {c.forecast_path} is not finite on the water of tile {t.id} "
                             f"at the phase times; check that it covers them (phase_times)")
        f[:, ~water] = 0.0
        data[name] = f
    write_tile(c.index, t, data, c.names, c.folder, {"region_id": region.region_id})
    return int(bad[t.core_in_window].sum()), int(water[t.core_in_window].sum())


_PROCESS_CUT: _Cut | None = None  # a pool process's cut (:func:`_start_cutting`)


def _start_cutting(c: _Cut) -> None:
    """A pool process's initializer: keep the cut (its forecast is loaded by the first window,
    so that a bad file raises its own error there, not a broken pool)."""
    global _PROCESS_CUT
    _PROCESS_CUT = c


def _cut_in_process(tid: str) -> tuple[int, int]:
    return _cut_window(_PROCESS_CUT.opened(), tid)


CUT_PROCESSES_MIN = 50_000_000  # window cells × phases below which the windows are cut in this process


def cut_windows(c: _Cut, ids: list, workers: int) -> tuple[int, int]:
    """:func:`_cut_window` of every tile of ``ids``; (repaired, water) summed over them. With
    ``workers`` > 1 the windows are cut by up to that many spawned processes (the windows are
    independent: the lanes and the plan are the only whole-box steps, done before), unless the
    cut is smaller than CUT_PROCESSES_MIN cells × phases (~20 s of one core): a process's start
    (its imports, ~3 s) would cost more than it saves. A window's error is raised here, and the
    tile files already written stay (each written atomically) with no ``tiles.json`` naming
    them. Why a process pool of its own, not the solve's dask workers: each process holds the
    forecast (the Delta's 20 m source, ~1 GB) only while it cuts, and exits with it before the
    solve's states need the memory."""
    work = sum(c.index.tiles[tid].window_shape[0] * c.index.tiles[tid].window_shape[1] for tid in ids) * len(c.names)
    if workers <= 1 or len(ids) <= 1 or work < CUT_PROCESSES_MIN:
        c.opened()
        done = [_cut_window(c, tid) for tid in ids]
    else:
        pool = ProcessPoolExecutor(min(workers, len(ids)), mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_start_cutting, initargs=(c,))
        try:
            done = list(pool.map(_cut_in_process, ids))
        finally:  # after an error the windows not yet started are not cut: the error comes now
            pool.shutdown(wait=True, cancel_futures=True)
    return sum(r for r, _ in done), sum(w for _, w in done)


def tiles_from_region(region, forecast_path: str | Path, folder: str | Path, phase_times: dict, *,
                      resolution: float | None = None, tile: int = DEFAULT_TILE, halo: int = DEFAULT_HALO,
                      keep: int | None = None, only=None, workers: int | None = 1) -> TileIndex:
    """Cut ``region`` (tasks.ingest.region.RegionConfig) into water-only tiles under ``folder``
    straight from its GIS layers and a forecast file, window by window: each window's layers
    are rasterised on that window's grid (obstacles all-touched, the rest by cell centre, as
    tasks.ingest.rasterize), its path variants' masks evaluated there, and the forecast
    regridded onto it (tasks.ingest.adapters.open_forecast, from :func:`source_window`) and interpolated to
    ``phase_times`` (phase name -> UTC time), flow 0 off the water. Nothing holds the solve
    grid's bounding raster of a layer or of the flow. Derived lanes (``lanes:`` in the region)
    come from the water rasterised once on :func:`lane_grid` (the solve grid up to 16 M cells:
    then every mask equals the whole-grid ingest's), see :func:`_window_lanes`. Of the
    forecast's quality control (tasks.ingest.qc, which judges the whole day's field) only the
    NaN repair is done, with the whole grid's values (``forecast.allow_nan_repair``,
    :func:`_repaired_flow`); each window regrids only the steps the phase times read
    (:func:`needed_steps`).
    ``only``: cut just these tile ids and write no ``tiles.json`` (a sample, for
    benchmarks/delta_ingest.py); the index returned still plans every tile. ``workers``: the
    windows cut by that many processes (:func:`cut_windows`; None: the CPU count); the files
    are the same bytes."""

    if not phase_times:
        raise ValueError("phase_times is empty: name at least one tide phase and its UTC time")
    folder = Path(folder)
    grid = region_grid(region, resolution)
    gdfs = {n: read_layer(region.layers_path, n, grid.crs) for n in region.layer_names}
    water_gdf = gdfs[region.water_layer]
    water_geoms = np.asarray(water_gdf.geometry.values)
    shapely.prepare(water_geoms)
    shapes = {n: burnable(gdf) for n, gdf in gdfs.items()}

    def holds_water(g: Grid) -> bool:  # no cell centre is inside water that misses the block's box
        box = shapely.box(g.x0, g.y0, g.x0 + g.nx * g.dx, g.y0 + g.ny * g.dy)
        return bool(shapely.intersects(water_geoms, box).any()) and bool(
            rasterize_gdf(shapes[region.water_layer], g, all_touched=False).any())

    index = plan_tiles(grid, holds_water, tile=tile, halo=halo, keep=keep)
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
    names = list(phase_times)
    at = np.array([np.datetime64(str(phase_times[n]).replace("+00:00", ""), "ns") for n in names])
    cut = _Cut(region, str(forecast_path), folder, index, shapes, lanes_cfg, lanes, k, names, at)
    ids = [tid for tid in index.tiles if only is None or tid in only]
    repaired, core_water = cut_windows(cut, ids, (os.cpu_count() or 1) if workers is None else int(workers))
    if repaired > region.forecast.max_repair_fraction * core_water and only is None:
        raise ValueError(f"forecast {forecast_path} has NaN inside water in {repaired} cells, more than "
                         f"{region.forecast.max_repair_fraction:.0%} of the {core_water} water cells: "
                         "forecast.max_repair_fraction")
    if only is None:
        index.write(folder)
    return index
