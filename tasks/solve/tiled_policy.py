"""A region's policies solved tile by tile (tasks/solve/tiled.py) and stored per tile.

For each path variant and tide phase (one *policy*), V_shore and V_center are solved as
tasks.solve.policy.build_policy solves them (V_shore: ā = the window bound of a_shore, b̄ = 0, no
avoid set; V_center: ā = a_center, b̄ = the window bound of b_center, through water only unless
``paper_mode``), on the tiles of one tile folder. Stored as one file per tile × map under the
policy's folder, beside a parent ``policy.json``::

    <out>/<variant>/<phase>/policy.json            the parent: region, variant, phase, params,
                                                   bounds, tile size and halo, the tiles
    <out>/<variant>/<phase>/<map>/tile_<id>.nc     V (s) on the tile's core ([iy, ix], y up)

``map`` is ``v_shore`` or ``v_center``. No bearing here: it needs V across core edges (left for
the per-reach files, docs/tiles.md). Written atomically; no wall-clock time in a file.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import xarray as xr

from catalog.atomic import atomic_output
from catalog.ncio import NETCDF_LOCK
from tasks.grid import Grid
from tasks.solve.tiled import TiledMap, tiled_mttr
from tasks.solve.tiles import TileIndex
from tasks.solve.window import WindowBounds
from tasks.vocab import PolicyParams

MAPS = ("v_shore", "v_center")


def policy_maps(folder: str, variant: str, phase: str, params: PolicyParams, bounds: WindowBounds) -> dict:
    """The two :class:`TiledMap` of one policy (as build_policy solves them): map name -> map."""
    return {
        "v_shore": TiledMap(str(folder), f"t_shore_{variant}", phase, control=bounds.a_shore_m_s,
                            disturbance=0.0, horizon=params.horizon_shore_s, accuracy=params.accuracy),
        "v_center": TiledMap(str(folder), f"t_center_{variant}", phase, control=params.a_center,
                             disturbance=bounds.b_center_m_s, horizon=params.horizon_center_s,
                             avoid=None if params.paper_mode else f"avoid_{variant}",
                             accuracy=params.accuracy),
    }


def write_core(index: TileIndex, tile_id: str, name: str, V: np.ndarray, path: Path, attrs: dict) -> Path:
    """One tile's core V (s, ``[iy, ix]``) as netCDF on the core's cell centres (metres)."""
    t = index.tiles[tile_id]
    cy0, cy1, cx0, cx1 = t.core
    g = index.grid
    y = g.y0 + (np.arange(cy0, cy1) + 0.5) * g.dy
    x = g.x0 + (np.arange(cx0, cx1) + 0.5) * g.dx
    ds = xr.Dataset({name: (("y", "x"), np.asarray(V, dtype=np.float64),
                            {"units": "s", "comment": "inf: not reached within the horizon"})},
                    coords={"y": ("y", y, {"units": "m"}), "x": ("x", x, {"units": "m"})},
                    attrs={**attrs, "tile_id": tile_id, "tile_core": json.dumps(list(t.core)),
                           "crs": str(g.crs)})
    path.parent.mkdir(parents=True, exist_ok=True)
    with NETCDF_LOCK, atomic_output(path, ".nc.part") as tmp:
        ds.to_netcdf(tmp, engine="netcdf4")
    return path


def solve_tiled_policy(index: TileIndex, folder: str | Path, out: str | Path, *, region_id: str, variant: str,
                       phase: str, params: PolicyParams, bounds: WindowBounds, client) -> dict:
    """Solve one policy's two maps on the tiles of ``folder`` over ``client`` and write them
    under ``out/<variant>/<phase>/`` (the parent ``policy.json`` last, so a policy folder with
    one is complete). Returns the parent's content plus per map the run's steps, rounds and
    tasks and the reachable water cells. The tiled solve is the level set's (``policy.method``
    levelset only)."""
    if params.method != "levelset":
        raise ValueError(f"policy.method {params.method!r}: the tiled solve is the level set's; set policy.method: levelset")
    base = Path(out) / variant / phase
    runs = {}
    attrs = {"region_id": region_id, "path_variant": variant, "tide_phase": phase}
    for name, m in policy_maps(str(folder), variant, phase, params, bounds).items():
        r = tiled_mttr(index, m, client)
        for tid, V in r["V"].items():
            write_core(index, tid, name, V, base / name / f"tile_{tid}.nc", {**attrs, "map": name})
        runs[name] = {"steps": r["steps"], "rounds": r["rounds"], "tasks": r["tasks"],
                      "reached_cells": int(sum(np.count_nonzero(np.isfinite(V)) for V in r["V"].values()))}
    parent = {"region_id": region_id, "path_variant": variant, "tide_phase": phase,
              "params": {k: getattr(params, k) for k in ("a_shore", "a_center", "b_center", "horizon_shore_s",
                                                          "horizon_center_s", "accuracy", "paper_mode")},
              "bounds": bounds.to_dict(), "grid": index.grid.to_attrs(), "tile": index.tile, "halo": index.halo,
              "maps": list(MAPS), "tiles": sorted(index.tiles),
              "cores": {tid: list(index.tiles[tid].core) for tid in sorted(index.tiles)}, "runs": runs}
    with atomic_output(base / "policy.json", ".json.part") as tmp:
        Path(tmp).write_text(json.dumps(parent, indent=1, sort_keys=True))
    return parent


def read_tiled_map(out: str | Path, variant: str, phase: str, name: str) -> dict:
    """``{tile id: core V (s)}`` of one stored map (the parent must exist: a complete policy)."""
    base = Path(out) / variant / phase
    if not (base / "policy.json").exists():
        raise ValueError(f"no tiled policy at {base} (policy.json missing): solve it first")
    parent = json.loads((base / "policy.json").read_text())
    cores = {}
    for tid in parent["tiles"]:
        with NETCDF_LOCK, xr.open_dataset(base / name / f"tile_{tid}.nc", engine="netcdf4") as ds:
            cores[tid] = ds[name].values.astype(np.float64)
    return cores


def read_tiled_bbox(out: str | Path, variant: str, phase: str, name: str, bbox) -> xr.DataArray:
    """One stored map on the cells whose centres lie in ``bbox`` = (xmin, ymin, xmax, ymax),
    metres of the grid's CRS: ``[iy, ix]`` (y up) with ``y``/``x`` cell centres; only the tiles
    whose core meets the box are read, cells of no tile are inf (never reached). What a reach's
    file or a map of one area needs without the whole grid."""
    base = Path(out) / variant / phase
    if not (base / "policy.json").exists():
        raise ValueError(f"no tiled policy at {base} (policy.json missing): solve it first")
    parent = json.loads((base / "policy.json").read_text())
    g = Grid.from_attrs(parent["grid"])
    xmin, ymin, xmax, ymax = map(float, bbox)
    if not (xmin < xmax and ymin < ymax):
        raise ValueError(f"bbox must be (xmin, ymin, xmax, ymax) with min < max, got {tuple(bbox)}")
    # cells whose centre x0 + (i + 0.5) dx lies in [xmin, xmax]
    ix0, ix1 = max(0, math.ceil((xmin - g.x0) / g.dx - 0.5)), min(g.nx, math.floor((xmax - g.x0) / g.dx - 0.5) + 1)
    iy0, iy1 = max(0, math.ceil((ymin - g.y0) / g.dy - 0.5)), min(g.ny, math.floor((ymax - g.y0) / g.dy - 0.5) + 1)
    if ix0 >= ix1 or iy0 >= iy1:
        raise ValueError(f"bbox {tuple(bbox)} holds no cell centre of the grid of {base}")
    V = np.full((iy1 - iy0, ix1 - ix0), np.inf)
    for tid, (cy0, cy1, cx0, cx1) in parent["cores"].items():
        y0, y1, x0, x1 = max(cy0, iy0), min(cy1, iy1), max(cx0, ix0), min(cx1, ix1)
        if y0 >= y1 or x0 >= x1:
            continue
        with NETCDF_LOCK, xr.open_dataset(base / name / f"tile_{tid}.nc", engine="netcdf4") as ds:
            V[y0 - iy0:y1 - iy0, x0 - ix0:x1 - ix0] = ds[name].values[y0 - cy0:y1 - cy0, x0 - cx0:x1 - cx0]
    y = g.y0 + (np.arange(iy0, iy1) + 0.5) * g.dy
    x = g.x0 + (np.arange(ix0, ix1) + 0.5) * g.dx
    return xr.DataArray(V, dims=("y", "x"), coords={"y": y, "x": x}, name=name, attrs={"units": "s"})


__all__ = ["MAPS", "policy_maps", "solve_tiled_policy", "read_tiled_map", "read_tiled_bbox", "write_core"]
