"""Per-drifter policy files that hold only the tiles of the drifter's mission reach (issue 25, 4).

A network policy is far larger than what one drifter uses: a drifter released at Walnut Grove
drifts a few kilometres of one channel, not the Delta. A *reach* is the drifter's route, a
polyline in the policy's CRS (metres, (x, y) = (east, north)), and a half-width ``half_width_m``:
the water within that distance of the route. Its *tiles* are the ``tile × tile``-cell cores of the
policy grid that meet the reach's buffer and hold water — the same cut as the water-only tiles
(tasks.solve.tiles.tile_cores: core (ty, tx) is rows ``[ty*tile, (ty+1)*tile)`` and columns
``[tx*tile, (tx+1)*tile)`` of ``[iy, ix]``, clipped at the north and east edges; id
``t{ty:04d}_{tx:04d}``), so a reach file is a set of whole tiles.

The reach policy is the policy cropped to the kept tiles' bounding window, with every cell
outside the kept tiles added to the avoid set. The signed file (hardware.policy_file, unchanged)
stores values only outside the avoid set, so it carries the reach's water alone; the drifter
decodes NaN beyond it, which its controller treats as a failsafe cause, never as safety. Inside,
V and the bearing are the whole policy's values, unchanged: the reach is a cut of the network's
solve, not a new solve on a smaller domain (whose boundary would change V).

A route may be ``lane``: the path variant's centre lane (``t_center``) followed breadth-first
(:func:`lane_route`); on a tiled policy from the reach's ``start`` for ``length_m``, reading only
the tiles the lane passes (:func:`tiled_lane_route`), the route lane_route gives on the tiles
assembled whole. From a ``start`` the lane is followed one way: where its breadth-first front
parts (a start mid-lane runs both ways; a fork), the part nearest the reach's ``toward`` point
is kept, and without ``toward`` the route is refused (:class:`LaneParts`) — the mean of two
fronts would lie between the branches, on neither.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import xarray as xr
from shapely.geometry import LineString, box

from catalog.formats import decode_bytes
from catalog.tiled import cell_window, open_window, window_dataset
from hardware.policy_attrs import grid_attrs
from hardware.policy_file import encode, policy_id
from tasks.deploy.packed import PackedFile, write_packed
from tasks.mission import reach_points
from tasks.solve.policy import policy_attrs, read_policy
from tasks.solve.tiles import DEFAULT_TILE, tile_cores, tile_id

REACH_ATTRS = ("reach_drifter", "reach_route", "reach_half_width_m", "reach_tile", "reach_tiles",
               "reach_of_policy_id", "reach_window")  # + reach_of_asset when cut from a tiled policy


def check_route(route, half_width_m, key: str = "reach") -> LineString:
    """The route as a LineString (metres); a bad one raises naming ``<key>.route`` or
    ``<key>.half_width_m`` (tasks.mission.reach_points)."""
    pts, _ = reach_points(route, half_width_m, key)
    return LineString(pts)


def check_reach_bounds(reaches: dict, region) -> None:
    """Refuse, before anything is solved, a reach whose route and half-width (metres of the
    region CRS) miss the region's box (its config's ``bounds``; none set: not checked here, the
    deploy checks the route against the policy grid): one line naming ``reaches.<drifter>.route``."""
    if region.bounds is None:
        return
    area = box(*region.bounds)
    for drifter, r in (reaches or {}).items():
        if r["route"] == "lane":
            continue
        if not LineString(r["route"]).buffer(float(r["half_width_m"])).intersects(area):
            raise ValueError(f"reaches.{drifter}.route lies outside the region's bounds {tuple(region.bounds)} "
                             f"(metres of {region.crs}): give [x, y] points in the region's CRS")


def reach_tiles(ds: xr.Dataset, route, half_width_m: float, *, tile: int = DEFAULT_TILE) -> list[tuple[int, int]]:
    """(ty, tx) of the tiles whose core meets the route's ``half_width_m`` buffer (metres) and
    holds a water cell (outside the policy's avoid set), sorted."""
    if not (isinstance(tile, (int, np.integer)) and tile >= 1):
        raise ValueError(f"reach.tile must be a positive number of cells, got {tile!r}")
    zone = check_route(route, half_width_m).buffer(float(half_width_m))
    g = policy_attrs(ds).grid
    water = ~np.asarray(ds["avoid"].values, dtype=bool)
    if not zone.intersects(box(*g.bounds)):
        raise ValueError(f"reach.route lies outside the policy grid {g.bounds} (metres)")
    kept = []
    for ty, tx, (iy0, iy1, ix0, ix1) in tile_cores(g, tile):
        core = box(g.x0 + ix0 * g.dx, g.y0 + iy0 * g.dy, g.x0 + ix1 * g.dx, g.y0 + iy1 * g.dy)
        if zone.intersects(core) and water[iy0:iy1, ix0:ix1].any():
            kept.append((ty, tx))
    if not kept:
        raise ValueError("reach.route: no water within reach.half_width_m of the route")
    return kept


def reach_policy(ds: xr.Dataset, route, half_width_m: float, *, tile: int = DEFAULT_TILE,
                 drifter: str | None = None) -> xr.Dataset:
    """The policy cut to the tiles of a reach (see the module docstring): cropped to the kept
    tiles' bounding window (grid_* attributes and x/y coordinates follow), cells outside the
    kept tiles in the avoid set; attributes ``reach_*`` record the route (metres), the tiles and
    the source policy's id."""
    g = policy_attrs(ds).grid
    kept = reach_tiles(ds, route, half_width_m, tile=tile)
    iy0 = min(ty for ty, _ in kept) * tile
    ix0 = min(tx for _, tx in kept) * tile
    iy1 = min(g.ny, (max(ty for ty, _ in kept) + 1) * tile)
    ix1 = min(g.nx, (max(tx for _, tx in kept) + 1) * tile)
    inside = np.zeros((iy1 - iy0, ix1 - ix0), dtype=bool)
    for ty, tx in kept:
        inside[ty * tile - iy0:(ty + 1) * tile - iy0, tx * tile - ix0:(tx + 1) * tile - ix0] = True
    out = ds.isel(y=slice(iy0, iy1), x=slice(ix0, ix1)).copy(deep=True)
    avoid = out["avoid"].values.astype(bool) | ~inside
    out["avoid"] = out["avoid"].copy(data=avoid.astype(out["avoid"].dtype))
    for name in ("v_shore", "v_center", "bearing"):  # no value beyond the reach (NaN, as on land)
        out[name] = out[name].copy(data=np.where(avoid, np.nan, out[name].values))
    for name in ("t_shore", "t_center"):
        out[name] = out[name].copy(data=(out[name].values.astype(bool) & inside).astype(out[name].dtype))
    line = check_route(route, half_width_m)
    out.attrs.update({
        "grid_x0": float(g.x0 + ix0 * g.dx), "grid_y0": float(g.y0 + iy0 * g.dy),
        "grid_nx": int(ix1 - ix0), "grid_ny": int(iy1 - iy0),
        "reach_drifter": str(drifter or ""),
        "reach_route": json.dumps([list(c) for c in line.coords]),
        "reach_half_width_m": float(half_width_m), "reach_tile": int(tile),
        "reach_tiles": json.dumps([tile_id(ty, tx) for ty, tx in kept]),
        "reach_of_policy_id": policy_id(ds),
        "reach_window": json.dumps([int(iy0), int(iy1), int(ix0), int(ix1)]),
    })
    return out


class LaneParts(ValueError):
    """The lane's front parts from a ``start`` (a start mid-lane, a fork) and no ``toward``
    point says which way to follow it."""


def lane_route(lane: np.ndarray, grid, length_m: float | None = None, start=None, toward=None) -> list[list[float]]:
    """A route (points, metres) along a lane mask ``[iy, ix]`` (e.g. the policy's ``t_center``,
    the path's centre lane) on ``grid`` (x0, y0, dx, dy): breadth-first steps (8 neighbours) from
    the lane's far end (the cell farthest from an arbitrary lane cell) or, given ``start``
    ((x, y) metres), from the lane cell nearest it, one way (``toward`` (x, y) metres picks the
    part where the front parts, :func:`lane_levels`); the mean cell centre of every step's
    cells, every third kept, cut at ``length_m`` metres when given. One connected part of the lane."""
    lane = np.asarray(lane, dtype=bool)
    cells = np.argwhere(lane)
    if not len(cells):
        raise ValueError("reach.route lane: the policy has no centre lane (t_center) to follow")
    is_lane = lambda iy, ix: bool(lane[iy, ix])  # noqa: E731
    if start is None:
        levels = lane_levels(is_lane, (int(cells[0][0]), int(cells[0][1])), lane.shape)
        far = levels[-1][int(np.argmin([iy * lane.shape[1] + ix for iy, ix in levels[-1]]))]
        first = (int(far[0]), int(far[1]))
    else:
        d = (grid.x0 + (cells[:, 1] + 0.5) * grid.dx - float(start[0])) ** 2 \
            + (grid.y0 + (cells[:, 0] + 0.5) * grid.dy - float(start[1])) ** 2
        # ties: the first in row-major order, as argwhere lists them
        first = tuple(int(c) for c in cells[int(np.argmin(d))])
    one_way = start is not None
    return route_of_levels(lane_levels(is_lane, first, lane.shape, grid=grid, length_m=length_m,
                                       one_way=one_way, toward=toward), grid, length_m)


def _parts(cells: set) -> list[list[tuple]]:
    """The 8-connected parts of a set of cells ``(iy, ix)``, each sorted, in the order of their
    first cell. Written here rather than scipy.ndimage.label: a front is a few cells scattered
    over a grid that may be tiled and never assembled, so there is no array to label."""
    left, out = set(cells), []
    for c in sorted(cells):
        if c not in left:
            continue
        part, todo = [], [c]
        left.discard(c)
        while todo:
            iy, ix = todo.pop()
            part.append((iy, ix))
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    n = (iy + dy, ix + dx)
                    if n in left:
                        left.discard(n)
                        todo.append(n)
        out.append(sorted(part))
    return out


def lane_levels(is_lane, first, shape, *, grid=None, length_m: float | None = None, one_way: bool = False,
                toward=None) -> list[list[tuple]]:
    """The breadth-first levels (8 neighbours) of the lane cells ``is_lane(iy, ix)`` from cell
    ``first``: level k is the cells k steps away, each sorted ``[iy, ix]``. With ``length_m``
    (and ``grid``) it stops at the first level k, a multiple of 3, where the route through the
    levels' mean centres (:func:`route_of_levels`) is longer than ``length_m``: the levels beyond do not
    change the route's first ``length_m`` metres. ``is_lane`` may read tiles as the front
    reaches them (:func:`tiled_lane_route`).

    ``one_way`` (needs ``grid``): where a level's cells fall in several 8-connected parts (the
    front parted: a start mid-lane, a fork), only the part whose mean centre lies nearest
    ``toward`` ((x, y) metres) goes on — the others are dropped, so the route follows one branch;
    without ``toward`` such a parting raises :class:`LaneParts`."""
    seen = {first}
    levels = [[first]]
    pts = [_level_centre(levels[0], grid)] if grid is not None else None
    length = 0.0
    while True:
        nxt = set()
        for iy, ix in levels[-1]:
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    j, i = iy + dy, ix + dx
                    if (j, i) not in seen and 0 <= j < shape[0] and 0 <= i < shape[1] and is_lane(j, i):
                        seen.add((j, i))
                        nxt.add((j, i))
        if not nxt:
            return levels
        if one_way:
            parts = _parts(nxt)
            if len(parts) > 1:
                if toward is None:
                    x, y = _level_centre(levels[-1], grid)
                    raise LaneParts(f"the centre lane parts {len(levels)} step(s) from start, at about "
                                    f"({x:.0f}, {y:.0f}) m, into {len(parts)} branches; give toward: [x, y] "
                                    f"(metres) to say which to follow")
                tx, ty = float(toward[0]), float(toward[1])
                nxt = min(parts, key=lambda c: (lambda p: (p[0] - tx) ** 2 + (p[1] - ty) ** 2)(_level_centre(c, grid)))
        levels.append(sorted(nxt))
        if length_m is None or grid is None:
            continue
        pts.append(_level_centre(levels[-1], grid))
        k = len(levels) - 1
        if k % 3 == 0:
            a, b = pts[k - 3], pts[k]
            length += float(np.hypot(b[0] - a[0], b[1] - a[1]))
            if length > length_m:
                return levels


def _level_centre(cells, grid) -> tuple[float, float]:
    iy = np.array([c[0] for c in cells], dtype=float)
    ix = np.array([c[1] for c in cells], dtype=float)
    return grid.x0 + (ix.mean() + 0.5) * grid.dx, grid.y0 + (iy.mean() + 0.5) * grid.dy


def route_of_levels(levels, grid, length_m: float | None = None) -> list[list[float]]:
    """:func:`lane_route`'s route from its levels: every third level's mean cell centre (and
    the last), cut at ``length_m`` metres (200 points) when longer."""
    pts = [_level_centre(c, grid) for c in levels]
    if len(pts) < 2:
        raise ValueError("reach.route lane: the centre lane is one step long; give the route as [x, y] points")
    line = LineString(pts[::3] + ([pts[-1]] if (len(pts) - 1) % 3 else []))
    if length_m is not None and line.length > length_m:
        line = LineString([line.interpolate(d) for d in np.linspace(0.0, length_m, 200)])
    return [list(c) for c in line.coords]


def tiled_lane_route(folder, start, length_m: float, toward=None) -> list[list[float]]:
    """:func:`lane_route` from ``start`` ((x, y) metres) for ``length_m`` metres (one way:
    ``toward`` (x, y) metres where the lane parts, :func:`lane_levels`) on a tiled
    policy's folder: the centre lane ``t_center`` read from the ``v_center`` tile files the
    search and the front reach (each checked against the SHA-256 its ``policy.json`` records),
    never the whole grid; the route lane_route gives on the tiles assembled whole."""
    folder = Path(folder)
    parent = json.loads((folder / "policy.json").read_text())
    _, g = grid_attrs(parent["grid"])
    cores = {tid: tuple(c) for tid, c in parent["cores"].items()}
    tile = int(parent["tile"])
    loaded: dict = {}

    def lane_of(tid):
        if tid not in loaded:
            loaded[tid] = _verified_tile(folder, parent, "v_center", tid)["t_center"].values.astype(bool)
        return loaded[tid]

    def is_lane(iy, ix):
        tid = tile_id(iy // tile, ix // tile)
        if tid not in cores:
            return False                                   # cells of no tile hold no water
        cy0, _, cx0, _ = cores[tid]
        return bool(lane_of(tid)[iy - cy0, ix - cx0])

    sx, sy = float(start[0]), float(start[1])

    def box_d2(c):  # squared distance from start to the nearest cell centre of core c
        cy0, cy1, cx0, cx1 = c
        px = min(max(sx, g.x0 + (cx0 + 0.5) * g.dx), g.x0 + (cx1 - 0.5) * g.dx)
        py = min(max(sy, g.y0 + (cy0 + 0.5) * g.dy), g.y0 + (cy1 - 0.5) * g.dy)
        return (px - sx) ** 2 + (py - sy) ** 2

    best = None                                            # (d2, row-major index, cell)
    for tid in sorted(cores, key=lambda t: box_d2(cores[t])):
        if best is not None and box_d2(cores[tid]) > best[0]:
            break
        cy0, _, cx0, _ = cores[tid]
        cells = np.argwhere(lane_of(tid))
        if not len(cells):
            continue
        iy, ix = cells[:, 0] + cy0, cells[:, 1] + cx0
        d = (g.x0 + (ix + 0.5) * g.dx - sx) ** 2 + (g.y0 + (iy + 0.5) * g.dy - sy) ** 2
        flat = iy * g.nx + ix
        k = int(np.lexsort((flat, d))[0])
        cand = (float(d[k]), int(flat[k]), (int(iy[k]), int(ix[k])))
        if best is None or cand[:2] < best[:2]:
            best = cand
    if best is None:
        raise ValueError("reach.route lane: the policy has no centre lane (t_center) to follow")
    return route_of_levels(lane_levels(is_lane, best[2], (g.ny, g.nx), grid=g, length_m=length_m,
                                       one_way=True, toward=toward), g, length_m)


def _lane_or_refuse(drifter, route_of, *args):
    """``route_of(*args)`` (a lane route), its :class:`LaneParts` named by the reach key that fixes it."""
    try:
        return route_of(*args)
    except LaneParts as e:
        raise ValueError(f"reaches.{drifter}.toward: {e}") from None


def _verified_tile(folder: Path, parent: dict, m: str, tid: str) -> xr.Dataset:
    """One tile file of a tiled policy's folder, its bytes checked against the SHA-256 its
    ``policy.json`` records."""
    path = folder / m / f"tile_{tid}.nc"
    data = path.read_bytes()
    want = parent.get("sha256", {}).get(m, {}).get(tid)
    if want is not None and hashlib.sha256(data).hexdigest() != want:
        raise ValueError(f"{path}: content does not match the SHA-256 its policy.json records")
    return decode_bytes(data, path.name)


def _window_of_reach(parent: dict, route, half_width_m: float) -> tuple[float, float, float, float]:
    """The bbox (metres) of the cores of a tiled policy's parent (``policy.json``) that the
    route's ``half_width_m`` buffer meets: the cells whose centres lie inside it are those cores'."""
    _, g = grid_attrs(parent["grid"])
    zone = check_route(route, half_width_m).buffer(float(half_width_m))
    met = [c for c in parent["cores"].values()
           if zone.intersects(box(g.x0 + c[2] * g.dx, g.y0 + c[0] * g.dy, g.x0 + c[3] * g.dx, g.y0 + c[1] * g.dy))]
    if not met:
        raise ValueError("reach.route meets no tile of the tiled policy (metres of its CRS, within reach.half_width_m)")
    iy0, iy1 = min(c[0] for c in met), max(c[1] for c in met)
    ix0, ix1 = min(c[2] for c in met), max(c[3] for c in met)
    return g.x0 + ix0 * g.dx, g.y0 + iy0 * g.dy, g.x0 + ix1 * g.dx, g.y0 + iy1 * g.dy


def _cut_window(window: xr.Dataset, parent: dict, route, half_width_m: float, drifter, of_id: str) -> xr.Dataset:
    tile = int(parent["tile"])
    cut = reach_policy(window, route, half_width_m, tile=tile, drifter=drifter)
    # the window starts on a tile edge of the parent's grid: ids and window in the parent's [iy, ix]
    wy, _, wx, _ = (int(v) for v in window.attrs["tiled_window"])
    ids = [(int(t[1:5]) + wy // tile, int(t[6:]) + wx // tile) for t in json.loads(cut.attrs["reach_tiles"])]
    iy0, iy1, ix0, ix1 = json.loads(cut.attrs["reach_window"])
    cut.attrs.update({"reach_of_policy_id": of_id, "reach_tiles": json.dumps([tile_id(ty, tx) for ty, tx in ids]),
                      "reach_window": json.dumps([iy0 + wy, iy1 + wy, ix0 + wx, ix1 + wx])})
    for k in ("tiled_window", "tiled_tiles"):  # the window's bookkeeping, not the reach's
        cut.attrs.pop(k, None)
    return cut


def tiled_reach_policy(cat, asset_id: str, route, half_width_m: float, *, drifter: str | None = None) -> xr.Dataset:
    """The reach policy (:func:`reach_policy`) of a ``tiled_policy`` in the catalog ``cat``, read
    from only the tiles whose core meets the route's ``half_width_m`` buffer (metres of the
    region CRS; catalog/tiled.py): the window of those tiles' cores, aligned on the tiled
    policy's own cut (its ``tile``), so the reach's tiles are the network's tiles and V inside
    is the stored V, unchanged. ``reach_of_policy_id`` is the parent's SHA-256 (its
    ``policy.json`` names every tile file by hash); ``reach_of_asset`` its catalog id."""
    row = cat.get(asset_id)
    if row["kind"] != "tiled_policy":
        raise ValueError(f"{asset_id} is a {row['kind']}; a tiled reach is cut from a tiled_policy")
    parent = cat.open(asset_id)
    window = open_window(cat, asset_id, _window_of_reach(parent, route, half_width_m), "native")
    cut = _cut_window(window, parent, route, half_width_m, drifter, str(row["sha256"]))
    cut.attrs["reach_of_asset"] = str(asset_id)
    return cut


def folder_reach_policy(folder, route, half_width_m: float, *, drifter: str | None = None) -> xr.Dataset:
    """The reach policy of a tiled policy's folder (``<...>/policies/<variant>/<phase>/`` with
    its ``policy.json``, tasks.solve.tiled_policy), as :func:`tiled_reach_policy` cuts one from
    the catalog: only the tile files of the reach's window are read, each checked against the
    SHA-256 the parent records for it. ``reach_of_policy_id``: the SHA-256 of ``policy.json``."""
    folder = Path(folder)
    raw = (folder / "policy.json").read_bytes()
    parent = json.loads(raw)

    def load(m, tid):
        return _verified_tile(folder, parent, m, tid)

    window = window_dataset(parent, cell_window(parent["grid"], _window_of_reach(parent, route, half_width_m)), load)
    return _cut_window(window, parent, route, half_width_m, drifter, hashlib.sha256(raw).hexdigest())


def is_tiled_policy(path) -> bool:
    """True for a tiled policy's folder (it holds ``policy.json``), False for a whole policy file."""
    return Path(path).is_dir() and (Path(path) / "policy.json").is_file()


def source_attrs(path) -> dict:
    """The policy attributes (variant, phase, windows: UTC ISO) of a whole policy file or a tiled
    policy's folder (its ``policy.json``'s ``attrs``), without reading any map."""
    if is_tiled_policy(path):
        attrs = json.loads((Path(path) / "policy.json").read_text()).get("attrs")
        if not attrs:
            raise ValueError(f"{path}/policy.json has no attrs (windows, thresholds): solve it with its tide phase")
        return dict(attrs)
    return dict(read_policy(path).attrs)


def pack_reaches(policy_paths, reaches: dict, assignment: dict, *, signing_key, version: int, out_dir,
                 expires, created=None, tile: int = DEFAULT_TILE) -> dict[str, list[PackedFile]]:
    """Sign, for every drifter of ``reaches`` (``{drifter: {"route": [[x, y], ...] (m) or "lane"
    (its variant's centre lane, :func:`lane_route` of the policy's ``t_center``), "half_width_m":
    m[, "tile": cells][, "start": [x, y] (m), "length_m": m, "toward": [x, y] (m)]}}``: a lane
    followed from ``start`` for ``length_m``, which a tiled policy's lane needs,
    :func:`tiled_lane_route`; ``toward`` the way where it parts), the policies of
    its variant (``assignment``: drifter -> variant) cut to its reach, into
    ``out_dir/<drifter>/<variant>-<phase>.dnp`` (atomic). ``expires``/``created``: UTC datetimes, as :func:`hardware.policy_file.encode` (signed as the whole files are).
    ``policy_paths``: whole policy netCDF files or tiled policies' folders (``policy.json``), of
    which only the reach's window of tiles is read (:func:`folder_reach_policy`)."""
    by_variant: dict[str, list] = {}
    for p in policy_paths:
        if is_tiled_policy(p):  # read per reach, its window's tiles only
            variant = json.loads((Path(p) / "policy.json").read_text())["path_variant"]
            by_variant.setdefault(str(variant), []).append(Path(p))
        else:
            ds = read_policy(p)
            by_variant.setdefault(str(ds.attrs["path_variant"]), []).append(ds)
    out: dict[str, list[PackedFile]] = {}
    for drifter, r in reaches.items():
        if drifter not in assignment:
            raise ValueError(f"reach for drifter {drifter!r}, whom the mission's assignment does not name")
        variant = assignment[drifter]
        if variant not in by_variant:
            raise ValueError(f"drifter {drifter!r} takes variant {variant!r}, but the policies have "
                             f"{sorted(by_variant)}")
        if not isinstance(r, dict) or "route" not in r or "half_width_m" not in r:
            raise ValueError(f"reaches[{drifter!r}] needs reach.route and reach.half_width_m")
        files = []
        for ds in by_variant[variant]:
            if isinstance(ds, Path):  # a tiled policy: cut on its own tiles (r's tile does not apply)
                route = r["route"]
                if route == "lane":  # its centre lane from the reach's start, on the tiles it passes
                    if "start" not in r or "length_m" not in r:
                        raise ValueError(f"reaches.{drifter}.start: 'lane' on a tiled policy is followed from a "
                                         f"start for a length; give start: [x, y] (metres) and length_m")
                    route = _lane_or_refuse(drifter, tiled_lane_route, ds, r["start"], r["length_m"], r.get("toward"))
                cut = folder_reach_policy(ds, route, r["half_width_m"], drifter=drifter)
            else:
                route = r["route"]
                if route == "lane":  # the variant's centre lane (t_center) of this policy
                    route = _lane_or_refuse(drifter, lane_route, ds["t_center"].values, policy_attrs(ds).grid,
                                            r.get("length_m"), r.get("start"), r.get("toward"))
                cut = reach_policy(ds, route, r["half_width_m"], tile=int(r.get("tile", tile)), drifter=drifter)
            data = encode(cut, signing_key=signing_key, policy_version=version, expires=expires, created=created)
            files.append(write_packed(data, Path(out_dir) / drifter, drifter=drifter))
        out[drifter] = files
    return out
