"""Rasterise GIS layers onto the solve grid, and export masks as GeoTIFF for GIS users.

Solver arrays are ``[iy, ix]`` with y up; rasterio works north-up, so the one flip happens in
``grid.from_raster``/``grid.to_raster``. Obstacles are burnt with ``all_touched=True`` (a cell
touched by an obstacle counts as obstacle: conservative); water and lanes with cell-centre
semantics (a cell belongs when its centre lies inside).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rasterio
from rasterio import features

from catalog.atomic import atomic_output
from tasks.grid import Grid
from tasks.ingest.lanes import derive_lanes
from tasks.ingest.layers import read_layer


def burnable(gdf) -> list[dict]:
    """``gdf``'s non-empty geometries as the GeoJSON-like mappings rasterio burns (their
    ``__geo_interface__``), for :func:`rasterize_gdf` on many windows: rasterio converts a
    shapely geometry point by point in Python on every call (~18 ms for the Delta's 3 431-point
    water polygon), the mapping once. ``gdf`` must be in the grids' CRS."""
    return [g.__geo_interface__ for g in getattr(gdf, "geometry", gdf) if g is not None and not g.is_empty]


def rasterize_gdf(gdf, grid: Grid, *, all_touched: bool) -> np.ndarray:
    """Boolean mask ``[iy, ix]`` (y up) of the union of ``gdf``'s geometries on ``grid``.
    ``gdf`` must already be in ``grid.crs`` (a GeoDataFrame, a sequence of geometries, or the
    mappings of :func:`burnable`)."""
    crs = getattr(gdf, "crs", None)
    if crs is not None and crs.to_epsg() != grid.epsg:
        raise ValueError(f"layer CRS {crs.to_string()} differs from grid CRS {grid.crs}; reproject first")
    geoms = [g for g in getattr(gdf, "geometry", gdf)
             if g is not None and (isinstance(g, dict) or not g.is_empty)]
    if not geoms:
        return np.zeros(grid.shape, dtype=bool)
    raster = features.rasterize(((g, 1) for g in geoms), out_shape=grid.shape, transform=grid.transform,
                                fill=0, all_touched=all_touched, dtype="uint8")
    return grid.from_raster(raster.astype(bool))


def rasterize_layers(region, grid: Grid) -> dict[str, np.ndarray]:
    """All of ``region``'s layers on ``grid``: name -> bool ``[iy, ix]`` (obstacles all-touched,
    water and lanes by cell centre), plus the derived lanes of a region with ``lanes``."""
    out = {}
    for name in region.layer_names:
        gdf = read_layer(region.layers_path, name, grid.crs)
        out[name] = rasterize_gdf(gdf, grid, all_touched=name in region.obstacle_layers)
    lanes = getattr(region, "lanes", None)
    if lanes is not None:              # centre strips and bank bands from the water (tasks/ingest/lanes.py)
        out.update(derive_lanes(out[region.water_layer], grid, lanes.sections, lanes.branches,
                                centre_width_m=lanes.centre_width_m, bank_width_m=lanes.bank_width_m))
    return out


def write_geotiff(mask: np.ndarray, grid: Grid, path: str | Path) -> Path:
    """Write a mask ``[iy, ix]`` (y up) as a north-up uint8 GeoTIFF (1 = in the set) with the
    grid's CRS and transform; atomic (temp file in the same folder, then rename)."""
    path = Path(path)
    data = grid.to_raster(np.asarray(mask)).astype("uint8")
    with atomic_output(path, ".tif.part") as tmp, rasterio.open(
            tmp, "w", driver="GTiff", width=grid.nx, height=grid.ny, count=1, dtype="uint8", crs=grid.crs,
            transform=grid.transform, nodata=None, compress="deflate") as dst:
        dst.write(data, 1)
    return path
