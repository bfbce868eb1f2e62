"""Lanes derived from the water alone: centre strips and bank bands from the medial axis.

A region may give only its water polygon and its open sections (the points where the channels
leave the grid, ``lanes.sections`` or ``synthetic.sections``) and, per path variant, the
sections it travels between (``lanes.branches``: ``{west: [upstream, downstream]}``). Then:

- **bank band**: the water within ``bank_width_m`` of land (an island's shore included), which
  joins T_shore (SPEC §4: what a worst push puts the drifter onto);
- **corridor** of a variant: the water whose nearest point of the medial axis (the skeleton
  of the water, scikit-image's ``skeletonize``) lies on the axis path joining its sections —
  the shortest path along the skeleton, so a channel split by an island is taken on one
  side; the water outside the corridor (the other branches, the other side of an island) is
  an obstacle for that variant, as the unselected branch is at Walnut Grove (SPEC §5);
- **centre strip** T_center: corridor cells within ``centre_width_m / 2`` of that path and at
  least ``bank_width_m`` + one cell from land, so it never touches a bank.

The derived masks enter the region's layers under fixed names (``land``, ``bank``,
``corridor_<v>``, ``centre_<v>``) and the variants are the expressions
``T_shore = land | bank | (water - corridor_<v>)``, ``T_center = centre_<v>``,
``avoid = land``, so everything downstream (inputs, checks, solve, plots) is unchanged.
Masks bool ``[iy, ix]`` on the solve grid (y up); widths in metres.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy import ndimage
from scipy.sparse.csgraph import dijkstra
from skimage.morphology import skeletonize

from tasks.grid import Grid


def derived_variant_expressions(variants) -> dict[str, dict[str, str]]:
    """The T_shore / T_center / avoid expressions of derived variants (names as above)."""
    return {v: {"t_shore": f"land | bank | (water - corridor_{v})", "t_center": f"centre_{v}", "avoid": "land"}
            for v in variants}


def derived_layer_names(variants) -> tuple[str, ...]:
    """The layer names :func:`derive_lanes` adds."""
    return ("land", "bank", *(f"corridor_{v}" for v in variants), *(f"centre_{v}" for v in variants))


def _axis_graph(skel: np.ndarray, spacing: tuple[float, float]):
    """The skeleton's pixels as a graph (8-neighbours, edge length in metres)."""
    ids = -np.ones(skel.shape, dtype=np.int64)
    iy, ix = np.nonzero(skel)
    ids[iy, ix] = np.arange(iy.size)
    dx, dy = spacing
    rows, cols, w = [], [], []
    ny, nx = skel.shape
    for oy, ox in ((0, 1), (1, 0), (1, 1), (1, -1)):
        jy, jx = iy + oy, ix + ox
        ok = (jy >= 0) & (jy < ny) & (jx >= 0) & (jx < nx)
        ok[ok] = skel[jy[ok], jx[ok]]
        rows.append(ids[iy[ok], ix[ok]])
        cols.append(ids[jy[ok], jx[ok]])
        w.append(np.full(int(ok.sum()), float(np.hypot(ox * dx, oy * dy))))
    r, c, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
    g = sp.coo_matrix((np.concatenate([ww, ww]), (np.concatenate([r, c]), np.concatenate([c, r]))),
                      shape=(iy.size, iy.size)).tocsr()
    return g, iy, ix


def derive_lanes(water: np.ndarray, grid: Grid, sections: dict[str, tuple[float, float]],
                 branches: dict[str, list[str]], *, centre_width_m: float, bank_width_m: float) -> dict[str, np.ndarray]:
    """The derived layers of a region (see the module docstring) from its ``water`` mask.

    ``sections``: name -> (x, y) metres (grid CRS) where a channel leaves the grid;
    ``branches``: variant -> the section names it travels between (at least two). ValueError
    naming the ``lanes`` key when a section is off the water's axis or two are not joined."""
    water = np.asarray(water, dtype=bool)
    land = ~water
    dx, dy = grid.spacing
    # metres from a cell centre to the shore: to the nearest land cell's centre less half a cell
    # (a mask cell is a whole square, so the shore runs along cell faces; SPEC §3)
    to_land = ndimage.distance_transform_edt(water, sampling=(dy, dx)) - 0.5 * min(dx, dy)
    bank = water & (to_land <= bank_width_m)
    skel = skeletonize(water)
    if not skel.any():
        raise ValueError("lanes: the water has no medial axis at this resolution (lanes.centre_width_m, --resolution)")
    g, sy, sx = _axis_graph(skel, (dx, dy))
    # every water cell's nearest axis pixel (EDT over the axis' complement)
    _, (ny_i, nx_i) = ndimage.distance_transform_edt(~skel, sampling=(dy, dx), return_indices=True)
    axis_id = -np.ones(skel.shape, dtype=np.int64)
    axis_id[sy, sx] = np.arange(sy.size)
    nearest = axis_id[ny_i, nx_i]
    ax_x, ax_y = grid.x[sx], grid.y[sy]
    out = {"land": land, "bank": bank}
    for v, names in branches.items():
        ends = []
        for name in names:
            if name not in sections:
                raise ValueError(f"lanes.branches.{v}: unknown section {name!r} (have {sorted(sections)})")
            px, py = sections[name]
            k = int(np.argmin(np.hypot(ax_x - px, ax_y - py)))
            ends.append(k)
        path = set()
        for a, b in zip(ends[:-1], ends[1:]):
            dist, pred = dijkstra(g, indices=a, return_predecessors=True)
            if not np.isfinite(dist[b]):
                raise ValueError(f"lanes.branches.{v}: sections {names} are not joined through the water")
            k = b
            while k != a and k >= 0:
                path.add(int(k))
                k = int(pred[k])
            path.add(a)
        on_path = np.zeros(sy.size, dtype=bool)
        on_path[list(path)] = True
        corridor = water & on_path[nearest]
        line = np.zeros(water.shape, dtype=bool)
        line[sy[on_path], sx[on_path]] = True
        to_line = ndimage.distance_transform_edt(~line, sampling=(dy, dx))
        keep_off = bank_width_m + max(dx, dy)
        out[f"corridor_{v}"] = corridor
        out[f"centre_{v}"] = corridor & (to_line <= centre_width_m / 2) & (to_land > keep_off)
    return out
