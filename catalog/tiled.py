"""Tiled policies in the catalog: a policy of a network region stored as one ``policy_tile`` asset
per tile × map (its core's V and masks) under one ``tiled_policy`` parent (docs/tiles.md), read
back on a bounding box from the tiles the box meets — never the whole grid.

The parent is the solve's ``policy.json`` (grid ``grid_*`` attributes, ``cores`` = tile id ->
(iy0, iy1, ix0, ix1) of ``[iy, ix]``, y up, ``attrs`` = the policy's attributes, ``sha256`` =
each tile file's hash, so new tiles make a new parent); it is registered
*derived from* its tiles with relation ``tile`` (its children:
``SELECT parent_id FROM lineage WHERE asset_id = ? AND relation = 'tile'``). A tile's properties
name its ``tile_id``, ``map`` (``v_shore``/``v_center``) and ``core``.

Units: bboxes (xmin, ymin, xmax, ymax) in metres of the region CRS or lon/lat degrees; V in s;
bearing compass degrees (0 = north, 90 = east).
"""

from __future__ import annotations

import json
import math

import numpy as np
import xarray as xr

from hardware.policy_attrs import grid_attrs

from .args import bbox_from_lonlat, check_lonlat
from .formats import decode_bytes

# what each map's tile file holds beside its V (tasks/solve/tiled_policy.py): one window is the
# whole policy's variables
MAP_VARIABLES = {"v_shore": ("v_shore", "t_shore", "water"), "v_center": ("v_center", "bearing", "t_center", "avoid")}
# the value of a cell no tile holds: never reached, no heading, outside every target, not water
FILL = {"v_shore": np.inf, "v_center": np.inf, "bearing": np.nan, "t_shore": 0, "t_center": 0, "avoid": 1, "water": 0}


def native_bbox(bbox, crs: str, bbox_crs: str = "lonlat") -> tuple[float, float, float, float]:
    """``bbox`` in metres of ``crs``: as given (``bbox_crs="native"``) or the envelope of a lon/lat
    box (degrees; its edges densified, so a curved edge in the projection is inside)."""
    if bbox_crs not in ("lonlat", "native"):
        raise ValueError(f"bbox_crs: expected lonlat or native, got {bbox_crs!r}")
    x0, y0, x1, y1 = (float(v) for v in bbox)
    if not (x0 < x1 and y0 < y1):
        raise ValueError(f"bbox must be (xmin, ymin, xmax, ymax) with min < max, got {tuple(bbox)}")
    if bbox_crs == "native":
        return x0, y0, x1, y1
    return bbox_from_lonlat(check_lonlat((x0, y0, x1, y1), "bbox"), crs)


def cell_window(grid: dict, bbox) -> tuple[int, int, int, int]:
    """(iy0, iy1, ix0, ix1): the cells of the grid (``grid_*`` attributes) whose centre lies in
    ``bbox`` (metres of its CRS); ValueError when none does."""
    _, g = grid_attrs(grid)
    xmin, ymin, xmax, ymax = (float(v) for v in bbox)
    if not (xmin < xmax and ymin < ymax):
        raise ValueError(f"bbox must be (xmin, ymin, xmax, ymax) with min < max, got {tuple(bbox)}")
    # cells whose centre x0 + (i + 0.5) dx lies in [xmin, xmax]
    ix0, ix1 = max(0, math.ceil((xmin - g.x0) / g.dx - 0.5)), min(g.nx, math.floor((xmax - g.x0) / g.dx - 0.5) + 1)
    iy0, iy1 = max(0, math.ceil((ymin - g.y0) / g.dy - 0.5)), min(g.ny, math.floor((ymax - g.y0) / g.dy - 0.5) + 1)
    if ix0 >= ix1 or iy0 >= iy1:
        raise ValueError(f"bbox {tuple(bbox)} holds no cell centre of the tiled grid {g}")
    return iy0, iy1, ix0, ix1


def tiles_meeting(cores: dict, window) -> list[str]:
    """Ids of the tiles whose core meets ``window`` (iy0, iy1, ix0, ix1), sorted."""
    iy0, iy1, ix0, ix1 = window
    return sorted(t for t, (cy0, cy1, cx0, cx1) in cores.items() if cy0 < iy1 and iy0 < cy1 and cx0 < ix1 and ix0 < cx1)


def mosaic(cores: dict, window, load, name: str) -> np.ndarray:
    """Variable ``name`` on ``window`` ``[iy, ix]`` from the tiles whose core meets it:
    ``load(tile id)`` -> that core's array; cells of no tile get :data:`FILL`."""
    iy0, iy1, ix0, ix1 = window
    dtype = np.uint8 if name in ("t_shore", "t_center", "avoid", "water") else np.float64
    out = np.full((iy1 - iy0, ix1 - ix0), FILL.get(name, np.inf), dtype=dtype)
    for tid in tiles_meeting(cores, window):
        cy0, cy1, cx0, cx1 = cores[tid]
        y0, y1, x0, x1 = max(cy0, iy0), min(cy1, iy1), max(cx0, ix0), min(cx1, ix1)
        out[y0 - iy0:y1 - iy0, x0 - ix0:x1 - ix0] = np.asarray(load(tid))[y0 - cy0:y1 - cy0, x0 - cx0:x1 - cx0]
    return out


def window_dataset(parent: dict, window, load_tile) -> xr.Dataset:
    """The policy on ``window`` as a policy dataset (docs/interfaces.md: v_shore, v_center (s),
    bearing (compass deg), t_shore, t_center, avoid, water on ascending ``y``/``x`` cell centres,
    the policy's attributes and the window's ``grid_*``): ``load_tile(map, tile id)`` -> that
    tile file's dataset (read only for the tiles the window meets)."""
    crs, g = grid_attrs(parent["grid"])
    iy0, iy1, ix0, ix1 = window
    cores = {t: tuple(c) for t, c in parent["cores"].items()}
    data = {}
    for m, names in MAP_VARIABLES.items():
        cache: dict = {}

        def tile(tid, m=m, cache=cache):
            if tid not in cache:
                cache[tid] = load_tile(m, tid)
            return cache[tid]

        for n in names:
            data[n] = mosaic(cores, window, lambda tid, n=n: tile(tid)[n].values, n)
    y = g.y0 + (np.arange(iy0, iy1) + 0.5) * g.dy
    x = g.x0 + (np.arange(ix0, ix1) + 0.5) * g.dx
    attrs = {**parent.get("attrs", {}), "grid_crs": crs, "grid_x0": g.x0 + ix0 * g.dx, "grid_y0": g.y0 + iy0 * g.dy,
             "grid_dx": g.dx, "grid_dy": g.dy, "grid_nx": int(ix1 - ix0), "grid_ny": int(iy1 - iy0),
             "tiled_window": [int(iy0), int(iy1), int(ix0), int(ix1)],
             "tiled_tiles": ",".join(tiles_meeting(cores, window))}
    units = {"v_shore": {"units": "s"}, "v_center": {"units": "s"}, "bearing": {"units": "degree"}}
    order = ("v_shore", "v_center", "bearing", "t_shore", "t_center", "avoid", "water")  # a whole policy's
    return xr.Dataset({n: (("y", "x"), data[n], units.get(n, {})) for n in order},
                      coords={"y": ("y", y, {"units": "m"}), "x": ("x", x, {"units": "m"})}, attrs=attrs)


def tile_assets(cat, asset_id: str, parent: dict) -> dict:
    """``{(map, tile id): (asset id, uri, sha256)}`` of the ``policy_tile`` children of a
    ``tiled_policy`` (one query): the ones whose content is the file the parent records (its
    ``sha256``), so a parent is never read with another run's tiles."""
    df = cat.sql("SELECT a.id, a.uri, a.sha256, a.properties FROM lineage l JOIN assets a ON a.id = l.parent_id "
                 "WHERE l.asset_id = ? AND l.relation = 'tile' AND a.kind = 'policy_tile'", [asset_id])
    want = parent.get("sha256", {})
    out = {}
    for aid, uri, sha, props in zip(df["id"], df["uri"], df["sha256"], df["properties"]):
        p = json.loads(props) if isinstance(props, str) else props
        if want.get(p["map"], {}).get(p["tile_id"], sha) == sha:
            out[(p["map"], p["tile_id"])] = (aid, uri, sha)
    return out


def open_window(cat, asset_id: str, bbox, bbox_crs: str = "lonlat") -> xr.Dataset:
    """A ``tiled_policy`` on ``bbox`` (lon/lat degrees, or metres of its CRS with
    ``bbox_crs="native"``) as a policy dataset (:func:`window_dataset`) on the cells whose centre
    lies in the box (in metres: the lon/lat box's projected envelope), read from the verified
    bytes of only the tiles the box meets."""
    row = cat.get(asset_id)
    if row["kind"] != "tiled_policy":
        raise ValueError(f"{asset_id} is a {row['kind']}; a bbox opens a tiled_policy (drop --bbox for the whole file)")
    parent = cat.open(asset_id)
    window = cell_window(parent["grid"], native_bbox(bbox, str(parent["grid"]["grid_crs"]), bbox_crs))
    children = tile_assets(cat, asset_id, parent)

    def load(m, tid):  # the tile's verified bytes, decoded (Catalog.open without a query per tile)
        if (m, tid) not in children:
            raise ValueError(f"{asset_id}: tile {tid} of map {m} is not registered as its policy_tile child")
        aid, uri, sha = children[(m, tid)]
        return decode_bytes(cat.store.read_verified(uri, sha, what=str(aid)), uri)

    return window_dataset(parent, window, load)


__all__ = ["FILL", "MAP_VARIABLES", "cell_window", "mosaic", "native_bbox", "open_window", "tile_assets", "tiles_meeting",
           "window_dataset"]
