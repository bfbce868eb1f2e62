"""Tile files: one netCDF per tile (its window's masks and the flow of every tide phase) beside
a tile index (tasks/solve/tiles.py, ``tiles.json``).

``tile_<id>.nc`` holds, on the window's ``y``/``x`` (cell centres, metres, ascending): the masks
of the inputs (``water``, ``t_shore_<variant>``, ``t_center_<variant>``, ``avoid_<variant>``,
uint8) and ``u``/``v`` (m/s, east/north) on ``phase, y, x``, with the window's ``grid_*``
attributes and the tile's core offsets. Written atomically; read by a worker for one tile.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import xarray as xr

from catalog.atomic import atomic_output
from catalog.ncio import NETCDF_LOCK  # re-entrant: tiles_from_inputs writes while it reads
from tasks.grid import Grid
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

