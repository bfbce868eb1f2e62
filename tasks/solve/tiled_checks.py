"""The run checks of tasks/solve/checks.py on tiled policies, counted tile by tile, never on the
whole grid: the same refusals and warning lines a whole run of the same grid gives.

Each check reads one tile at a time: the masks from the tile files (``tiles/tile_<id>.nc``: the
window, core + halo, so a core's 4-neighbours across its edges are in it) and the maps from the
policy's tile files (cores). Counts add over the cores; a place (checks.where) is the centre of
a bounding box, kept as global ``[iy, ix]`` extremes; the pieces of a path's water without a
centre strip (checks.lane_warnings) are labelled per core (scipy.ndimage.label, 4-neighbours, as
there) and joined across core edges (scipy's connected_components), the largest tied as
ndimage.label numbers them (by its first cell in row-major order). Cells of no tile hold no
water (docs/tiles.md).

- :func:`refuse_tiled_lanes`: checks.lane_refusals per path variant before anything is solved
  (PolicyRefused with the first reason, as tasks.solve.policy.build_policy refuses), and from
  the same read of the tiles (:func:`lane_checks`) checks.lane_warnings' lines;
  :func:`before_solving` runs it and then the content cache's filter (tasks/solve/tiled_cache.py).
- :func:`tiled_run_warnings`: checks.run_warnings (pieces cut off, L beside land, fixed bounds,
  unreachable and danger shares) of a day's tiled policies.

On the whole Delta at 5 m (196 tiles of 256, /work/wt/_data/delta5) the lane checks read the
tiles' masks in 5-15 s a path variant (busy machine, ad hoc): no refusal, no warning.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from hardware.regions import controller_masks, path_water
from tasks.solve.checks import (MIN_CUT_OFF_SHARE, PolicyRefused, beside_land_lines, cut_off_line, fixed_bounds_lines,
                                navigability_lines, refusal_lines, touching, where_box)
from tasks.solve.tiled_cache import cached_policies
from tasks.solve.tiled_policy import read_core
from tasks.solve.tiles import TileIndex, tile_id
from tasks.solve.tiles_files import read_tile


class Box:
    """The bounding box of cells counted tile by tile: global ``[iy, ix]`` extremes, inclusive."""

    def __init__(self):
        self.box = None

    def add(self, cells: np.ndarray, oy: int, ox: int) -> None:
        """Cells (bool) of an array whose [0, 0] is global cell (oy, ox)."""
        iy, ix = np.nonzero(cells)
        if not iy.size:
            return
        b = (int(iy.min()) + oy, int(iy.max()) + oy, int(ix.min()) + ox, int(ix.max()) + ox)
        self.box = b if self.box is None else (min(self.box[0], b[0]), max(self.box[1], b[1]),
                                               min(self.box[2], b[2]), max(self.box[3], b[3]))

    def where(self, grid) -> str:
        return "nowhere" if self.box is None else where_box(self.box, grid.x, grid.y)


def _window_masks(tiles_dir, tid: str, variant: str, names=("t_shore", "t_center", "avoid")) -> dict:
    win = read_tile(tiles_dir, tid, ["water"] + [f"{n}_{variant}" for n in names])
    return {"water": win["water"], **{n: win[f"{n}_{variant}"] for n in names}}


def refuse_tiled_lanes(index: TileIndex, tiles_dir: str | Path, variants: list[str]) -> list[str]:
    """checks.lane_refusals of every path variant on the tiles (the masks build_policy is given:
    water = not the avoid set): :class:`PolicyRefused` with the first reason, before any solve.
    Returns the variants' checks.lane_warnings lines, counted in the same read of the tiles."""
    out = []
    for v in variants:
        refusals, warnings = lane_checks(index, tiles_dir, v)
        if refusals:
            raise PolicyRefused(refusals[0])
        out += warnings
    return out


def before_solving(index: TileIndex, tiles_dir: str | Path, policies_dir: str | Path, plan: dict,
                   variants: list[str], *, region_id: str, params, report=None, tile_sha=None) -> dict:
    """The one step of a tiled day between its tiles and its solves (tasks.solve.tiled_run):
    :func:`refuse_tiled_lanes`, then the content cache's filter
    (tasks.solve.tiled_cache.cached_policies), whose result it returns with the lane warnings
    first in its ``warnings`` (the run's checks after the solves then leave them out:
    :func:`tiled_run_warnings` with ``lanes=False``). ``tile_sha``: the tile files' SHA-256 by id
    where the run has them already (tasks.solve.tiled_cache.record_cut)."""
    lanes = refuse_tiled_lanes(index, tiles_dir, variants)
    cache = cached_policies(index, tiles_dir, policies_dir, plan, variants, region_id=region_id, params=params,
                            report=report, tile_sha=tile_sha)
    return {**cache, "warnings": lanes + cache["warnings"]}


def tiled_lane_warnings(index: TileIndex, tiles_dir: str | Path, variant: str) -> list[str]:
    """checks.lane_warnings of one path variant on the tiles (:func:`lane_checks`)."""
    return lane_checks(index, tiles_dir, variant)[1]


def lane_checks(index: TileIndex, tiles_dir: str | Path, variant: str) -> tuple[list[str], list[str]]:
    """(checks.lane_refusals' lines, checks.lane_warnings' lines) of one path variant, from one
    read of every tile's window masks: the refusals' counts and places added over the cores, the
    path water's pieces without a centre strip labelled per core and joined across core edges."""
    g, size = index.grid, index.tile
    labels, first = {}, 0
    sizes, centre, start, boxes = [], [], [], []
    on_land, unseen, at_land, at_unseen = 0, 0, Box(), Box()
    for tid in sorted(index.tiles):
        t = index.tiles[tid]
        m = _window_masks(tiles_dir, tid, variant)
        core = t.core_in_window
        cy0, _, cx0, _ = t.core
        land = m["avoid"]                                       # water = ~avoid, as build_policy checks it
        a = (m["t_center"] & land)[core]
        u = touching(path_water(m["t_shore"], m["avoid"], ~m["avoid"]), land & ~m["t_shore"])[core]  # halo: neighbours
        on_land += int(a.sum())
        unseen += int(u.sum())
        at_land.add(a, cy0, cx0)
        at_unseen.add(u, cy0, cx0)
        c = path_water(m["t_shore"], m["avoid"], m["water"])[core]
        lab, n = ndimage.label(c)
        if n:
            idx = np.arange(1, n + 1)
            iy, ix = np.indices(c.shape)
            flat = (iy + cy0) * g.nx + (ix + cx0)
            sizes.append(np.bincount(lab.ravel(), minlength=n + 1)[1:])
            centre.append(np.bincount(lab[m["t_center"][core] & c], minlength=n + 1)[1:] > 0)
            start.append(ndimage.minimum(flat, lab, idx).astype(np.int64))
            boxes.append(np.stack([ndimage.minimum(iy, lab, idx) + cy0, ndimage.maximum(iy, lab, idx) + cy0,
                                   ndimage.minimum(ix, lab, idx) + cx0, ndimage.maximum(ix, lab, idx) + cx0],
                                  axis=1).astype(np.int64))
        labels[tid] = np.where(lab > 0, lab + first - 1, -1)   # global label ids, -1 outside C
        first += n
    refusals = refusal_lines(variant, on_land, at_land.where(g), unseen, at_unseen.where(g))
    if first == 0:
        return refusals, []
    pairs = []
    for tid, lab in labels.items():
        cy0, _, cx0, _ = index.tiles[tid].core
        ty, tx = cy0 // size, cx0 // size
        for nb, mine, theirs in ((tile_id(ty, tx + 1), lab[:, -1], lambda o: o[:, 0]),
                                 (tile_id(ty + 1, tx), lab[-1, :], lambda o: o[0, :])):
            if nb in labels:
                other = theirs(labels[nb])
                both = (mine >= 0) & (other >= 0)
                pairs.append(np.stack([mine[both], other[both]]))
    pairs = np.concatenate(pairs, axis=1) if pairs else np.zeros((2, 0), np.int64)
    graph = coo_matrix((np.ones(pairs.shape[1]), (pairs[0], pairs[1])), shape=(first, first))
    _, root = connected_components(graph, directed=False)
    sizes, centre, start, boxes = (np.concatenate(a) for a in (sizes, centre, start, boxes))
    k = root.max() + 1
    p_size = np.bincount(root, weights=sizes, minlength=k).astype(np.int64)
    p_centre = np.bincount(root, weights=centre, minlength=k) > 0
    p_start = np.full(k, np.iinfo(np.int64).max)
    np.minimum.at(p_start, root, start)
    p_box = np.stack([np.full(k, np.iinfo(np.int64).max), np.full(k, -1), np.full(k, np.iinfo(np.int64).max),
                      np.full(k, -1)], axis=1)
    for j, f in ((0, np.minimum), (1, np.maximum), (2, np.minimum), (3, np.maximum)):
        f.at(p_box[:, j], root, boxes[:, j])
    orphan = ~p_centre
    cut, water = int(p_size[orphan].sum()), int(p_size.sum())
    if cut <= MIN_CUT_OFF_SHARE * water:
        return refusals, []
    cand = np.nonzero(orphan)[0]
    big = cand[np.lexsort((p_start[cand], -p_size[cand]))[0]]     # the largest; ties: ndimage.label's order
    return refusals, [cut_off_line(variant, cut, water, int(orphan.sum()), int(p_size[big]),
                                   where_box(tuple(int(b) for b in p_box[big]), g.x, g.y))]


def tiled_navigability(index: TileIndex, folder: str | Path) -> tuple[dict, dict]:
    """(checks.navigability of a stored tiled policy — shares of its path water C — counted tile
    by tile over the cores, the parent's ``attrs``). L beside land across a core edge is counted
    from the neighbouring cores' avoid sets (cells of no tile: avoid, as they hold no water),
    so two files a tile are read, each once."""
    base = Path(folder)
    parent = json.loads((base / "policy.json").read_text())
    attrs = parent["attrs"]
    g, size = index.grid, index.tile
    n = unreachable = danger = 0
    targets, avoids = {}, {}
    for tid in parent["tiles"]:
        vs, t_shore = read_core(base / "v_shore" / f"tile_{tid}.nc", ["v_shore", "t_shore"])
        vc, avoid = read_core(base / "v_center" / f"tile_{tid}.nc", ["v_center", "avoid"])
        c = path_water(t_shore.astype(bool), avoid.astype(bool))
        target, dang = controller_masks(vs, vc, c, v_shore_threshold_s=float(attrs["v_shore_threshold_s"]),
                                        v_center_threshold_s=float(attrs["v_center_threshold_s"]))
        n += int(c.sum())
        unreachable += int(np.isinf(vc[c]).sum())
        danger += int((dang & c).sum())
        targets[tid], avoids[tid] = target, avoid.astype(bool)
    beside = 0
    for tid, target in targets.items():
        cy0, cy1, cx0, cx1 = index.tiles[tid].core
        ring = np.ones((cy1 - cy0 + 2, cx1 - cx0 + 2), bool)          # no tile: avoid
        ring[[0, -1], :] &= np.array([cy0 > 0, cy1 < g.ny])[:, None]   # beyond the grid's edge: nothing
        ring[:, [0, -1]] &= np.array([cx0 > 0, cx1 < g.nx])[None, :]
        ty, tx = cy0 // size, cx0 // size
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                nb = tile_id(ty + dy, tx + dx)
                if nb not in avoids:
                    continue
                ny0, ny1, nx0, nx1 = index.tiles[nb].core
                y0, y1, x0, x1 = max(ny0, cy0 - 1), min(ny1, cy1 + 1), max(nx0, cx0 - 1), min(nx1, cx1 + 1)
                if y0 < y1 and x0 < x1:
                    ring[y0 - cy0 + 1:y1 - cy0 + 1, x0 - cx0 + 1:x1 - cx0 + 1] = avoids[nb][y0 - ny0:y1 - ny0,
                                                                                             x0 - nx0:x1 - nx0]
        grown = np.zeros(ring.shape, bool)
        grown[1:-1, 1:-1] = target
        beside += int(touching(grown, ring)[1:-1, 1:-1].sum())
    d = max(n, 1)
    return {"unreachable": unreachable / d, "danger": danger / d, "target_next_to_land": beside}, attrs


def tiled_run_warnings(tiles_dir: str | Path, policy_folders, variants: list[str], *, max_unreachable_share: float,
                       max_danger_share: float, lanes: bool = True) -> list[str]:
    """checks.run_warnings of a tiled day: lane warnings per path variant from the tile files,
    then, over its policies' folders (``<...>/policies/<variant>/<phase>/``, in run order),
    L beside land per variant, fixed bounds, and each policy's unreachable and danger shares.
    ``lanes=False``: without the lane warnings (a tiled day's run has them from
    :func:`before_solving`)."""
    index = TileIndex.read(tiles_dir)
    out = []
    for v in variants if lanes else ():
        out += tiled_lane_warnings(index, tiles_dir, v)
    navs = [tiled_navigability(index, f) for f in policy_folders]
    out += beside_land_lines([(str(a.get("path_variant", "?")), str(a.get("tide_phase", "?")),
                               nav["target_next_to_land"]) for nav, a in navs])
    out += fixed_bounds_lines([a for _, a in navs])
    for nav, a in navs:
        out += navigability_lines(a, nav, max_unreachable_share=max_unreachable_share,
                                  max_danger_share=max_danger_share)
    return out


__all__ = ["before_solving", "lane_checks", "refuse_tiled_lanes", "tiled_lane_warnings", "tiled_navigability",
           "tiled_run_warnings"]
