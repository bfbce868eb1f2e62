"""Water-only tiles: a region's grid cut into square tiles that hold water, each with a halo.

A tile is a *core* of ``tile × tile`` cells (smaller at the grid's north and east edges) that it
owns, and a *window*: the core grown by ``halo`` cells on every side, clipped to the grid. Only
tiles whose core lies within ``keep`` cells of water are made; the cells of the tiles left out
hold no water and are far from it. Indices are ``[iy, ix]`` of the whole grid (y up, as every
solver array); each window has its own :class:`tasks.grid.Grid` and north-up rasterio
``Affine`` (:meth:`TileIndex.transform`), so a window is rasterised or regridded on its own and
nothing builds the bounding raster (tasks/solve/tiles_files.py).

The tiled solve (tasks/solve/tiled.py) advances every window a round of steps and keeps its
core: the halo must cover the domain of dependence of a round (docs/tiles.md).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Callable

from catalog.atomic import atomic_output
from tasks.grid import Grid

DEFAULT_TILE = 256
DEFAULT_HALO = 64
INDEX_NAME = "tiles.json"


@dataclass(frozen=True)
class Tile:
    """One tile: ``core`` and ``window`` as (iy0, iy1, ix0, ix1) half-open cell ranges of the
    whole grid; ``neighbours``: ids of the kept tiles whose core meets this window."""

    id: str
    ty: int
    tx: int
    core: tuple[int, int, int, int]
    window: tuple[int, int, int, int]
    neighbours: tuple[str, ...] = ()

    @property
    def window_shape(self) -> tuple[int, int]:
        wy0, wy1, wx0, wx1 = self.window
        return (wy1 - wy0, wx1 - wx0)

    @property
    def core_in_window(self) -> tuple[slice, slice]:
        """The core as slices of a window array ``[iy, ix]``."""
        (cy0, cy1, cx0, cx1), (wy0, _, wx0, _) = self.core, self.window
        return slice(cy0 - wy0, cy1 - wy0), slice(cx0 - wx0, cx1 - wx0)

    @property
    def cells(self) -> int:
        cy0, cy1, cx0, cx1 = self.core
        return (cy1 - cy0) * (cx1 - cx0)


@dataclass(frozen=True)
class TileIndex:
    """The tiles of one grid: ``tile`` core cells per side, ``halo`` cells, the kept tiles."""

    grid: Grid
    tile: int
    halo: int
    tiles: dict[str, Tile]

    def window_grid(self, t: Tile) -> Grid:
        """The :class:`Grid` of tile ``t``'s window (metres, the whole grid's CRS)."""
        g = self.grid
        wy0, wy1, wx0, wx1 = t.window
        return Grid(g.crs, g.x0 + wx0 * g.dx, g.y0 + wy0 * g.dy, g.dx, g.dy, wx1 - wx0, wy1 - wy0)

    def transform(self, t: Tile):
        """North-up rasterio ``Affine`` of tile ``t``'s window (row 0 = its north edge)."""
        return self.window_grid(t).transform

    @cached_property
    def token(self) -> str:
        """SHA-256 of the index's JSON form (the index is not changed once built)."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()

    def __dask_tokenize__(self):
        """dask hashes every argument of a graph's tasks when it is sent (``tokenize``), on the
        client and again on the scheduler. Walking the tiles takes ~0.07 s for the 2 m Delta's
        649, and the index rides in every tile's task, so a round's graph cost O(tiles²): minutes
        a map on the scheduler (docs/benchmarks.md, the 2 m network). Hashed once instead."""
        return ("TileIndex", self.token)

    def to_dict(self) -> dict:
        return {"grid": self.grid.to_attrs(), "tile": self.tile, "halo": self.halo,
                "tiles": [{"id": t.id, "ty": t.ty, "tx": t.tx, "core": list(t.core),
                           "window": list(t.window), "neighbours": list(t.neighbours),
                           "transform": list(self.transform(t))[:6]}
                          for t in self.tiles.values()]}

    @classmethod
    def from_dict(cls, d: dict) -> "TileIndex":
        tiles = {t["id"]: Tile(t["id"], int(t["ty"]), int(t["tx"]), tuple(map(int, t["core"])),
                               tuple(map(int, t["window"])), tuple(t["neighbours"]))
                 for t in d["tiles"]}
        return cls(Grid.from_attrs(d["grid"]), int(d["tile"]), int(d["halo"]), tiles)

    def write(self, folder: str | Path) -> Path:
        """``folder/tiles.json`` (atomic): grid, tile size, halo, and per tile its core,
        window, neighbours and the window's affine transform (6 numbers, rasterio order)."""
        path = Path(folder) / INDEX_NAME
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(path, ".json.part") as tmp:
            Path(tmp).write_text(json.dumps(self.to_dict(), indent=1))
        return path

    @classmethod
    def read(cls, folder: str | Path) -> "TileIndex":
        path = Path(folder) / INDEX_NAME
        if not path.exists():
            raise ValueError(f"no tile index at {path}: cut the tiles first (tasks.solve.tiles_files)")
        return cls.from_dict(json.loads(path.read_text()))


def tile_id(ty: int, tx: int) -> str:
    return f"t{ty:04d}_{tx:04d}"


def tile_cores(grid: Grid, tile: int):
    """Every ``(ty, tx, core)`` of the cut, ``core`` = (iy0, iy1, ix0, ix1) half-open rows and
    columns of ``[iy, ix]`` clipped at the north and east edges: the one cut the tiled solve and
    the per-drifter reach files (tasks/deploy/reach.py) share."""
    for ty in range(math.ceil(grid.ny / tile)):
        for tx in range(math.ceil(grid.nx / tile)):
            yield ty, tx, (ty * tile, min(grid.ny, (ty + 1) * tile), tx * tile, min(grid.nx, (tx + 1) * tile))


def plan_tiles(grid: Grid, holds_water: Callable[[Grid], bool], *, tile: int = DEFAULT_TILE,
               halo: int = DEFAULT_HALO, keep: int | None = None) -> TileIndex:
    """Cut ``grid`` into ``tile``-cell tiles with ``halo``-cell windows and keep those for which
    ``holds_water(g)`` is true of the core grown by ``keep`` cells (default ``halo``), ``g``
    that block's own :class:`Grid` — the caller rasterises water on that block only.

    ``keep`` ≥ the clamp distance of the solve (tasks.solve.mttr.ahead_cells) makes the tiles
    left out exact for a map that avoids land: their cells stay at the clamp level there
    (docs/tiles.md)."""
    if tile < 16:
        raise ValueError(f"tile must be at least 16 cells, got {tile}")
    if halo < 0:
        raise ValueError(f"halo must be >= 0 cells, got {halo}")
    keep = halo if keep is None else int(keep)
    kept: dict[tuple[int, int], tuple] = {}
    for ty, tx, core in tile_cores(grid, tile):
        gy0, gy1, gx0, gx1 = _grow(core, keep, grid)
        block = Grid(grid.crs, grid.x0 + gx0 * grid.dx, grid.y0 + gy0 * grid.dy, grid.dx, grid.dy,
                     gx1 - gx0, gy1 - gy0)
        if holds_water(block):
            kept[(ty, tx)] = (core, _grow(core, halo, grid))
    reach = math.ceil(halo / tile)
    tiles = {}
    for (ty, tx), (core, window) in kept.items():
        near = tuple(tile_id(a, b) for a in range(ty - reach, ty + reach + 1)
                     for b in range(tx - reach, tx + reach + 1)
                     if (a, b) != (ty, tx) and (a, b) in kept and _meets(kept[(a, b)][0], window))
        tiles[tile_id(ty, tx)] = Tile(tile_id(ty, tx), ty, tx, core, window, near)
    return TileIndex(grid, int(tile), int(halo), tiles)


def _grow(box, n, grid):
    y0, y1, x0, x1 = box
    return (max(0, y0 - n), min(grid.ny, y1 + n), max(0, x0 - n), min(grid.nx, x1 + n))


def _meets(a, b) -> bool:
    return a[0] < b[1] and b[0] < a[1] and a[2] < b[3] and b[2] < a[3]
