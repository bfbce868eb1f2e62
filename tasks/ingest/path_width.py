"""How wide, in solve cells, a path variant's water is where it is narrowest.

A policy is only as good as the cells its lanes get: where the path's water C (SPEC §6: water
outside T_shore and the avoid set) is one or two cells across, a GPS fix decides between "in
the danger region" and "back at the centre" by which cell it falls in, and the bearings come
from a front one cell wide. The robustness sweep (driftnav experiment sweep) measured it: 20 m policies of the
embedded Walnut Grove junction (the Georgiana's path water 1 cell across at its narrowest) put
6 of 10 drifters into their branch and ground 4 with any thresholds; at 10 m (3.6 cells) 10 of
10, none grounded. The width is measured along the path: the widest route through C between the
places where the path's centre strip T_center leaves the grid (its open sections), and that
route's narrowest point (a bottleneck: the largest width w such that the points at least w/2
cells from anything outside C still connect those ends). Written here because no GIS library
measures a raster corridor's bottleneck; scipy's distance transform and labelling do the work.

Masks are bool ``[iy, ix]`` on the solve grid; widths are in cells (times the cell size for
metres).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from hardware.regions import path_water

MIN_CELLS = 3  # below this many cells across, the sweep's drifters grounded (module docstring)


def _edge_ends(t_center: np.ndarray) -> list[np.ndarray]:
    """The pieces of T_center on the grid's edge (8-connected along the edge's cells)."""
    edge = np.zeros_like(t_center, dtype=bool)
    edge[0, :] = edge[-1, :] = edge[:, 0] = edge[:, -1] = True
    lab, n = ndimage.label(t_center & edge, structure=np.ones((3, 3)))
    return [lab == k for k in range(1, n + 1)]


def narrowest_cells(path_water: np.ndarray, t_center: np.ndarray, *, enough: float | None = None) -> float | None:
    """Cells across the path's water at its narrowest between the ends of its centre strip on
    the grid's edge: the largest d such that a route of points at least d/2 cells from anything
    outside C (land, T_shore, the avoid set; the grid's edge counts as open water) joins those
    ends — on the mask refined 2 x 2, where a strip n cells wide has central sub-cells n
    sub-cells from its sides, so d = n exactly for strips along the axes. 0 if the ends are not
    joined through C at all; None if T_center meets the grid's edge fewer than twice (no through
    path to measure). ``enough``: stop at this width (the caller only needs to know "at least")."""
    from scipy import ndimage

    c = np.asarray(path_water, dtype=bool)
    ends = [e & c for e in _edge_ends(np.asarray(t_center, dtype=bool))]
    ends = [e for e in ends if e.any()]
    if len(ends) < 2:
        return None
    fine = np.kron(c, np.ones((2, 2), dtype=bool))
    depth = ndimage.distance_transform_edt(np.pad(fine, 1, constant_values=True))[1:-1, 1:-1]
    fine_ends = [np.kron(e, np.ones((2, 2), dtype=bool)) for e in ends]

    def joined(d: float) -> bool:
        lab, _ = ndimage.label(depth >= d, structure=np.ones((3, 3)))
        shared = None
        for e in fine_ends:
            ids = set(np.unique(lab[e])) - {0}
            shared = ids if shared is None else shared & ids
            if not shared:
                return False
        return True

    if enough is not None and joined(float(enough)):
        return float(enough)
    levels = np.unique(depth[fine])
    if enough is not None:
        levels = levels[levels < float(enough)]
    if not len(levels) or not joined(levels[0]):
        return 0.0
    lo, hi = 0, len(levels) - 1          # joined(levels[lo]) holds; find the last level that does
    while lo < hi:
        mid = (lo + hi + 1) // 2
        lo, hi = (mid, hi) if joined(levels[mid]) else (lo, mid - 1)
    return float(levels[lo])


def variant_width(masks, v: str, *, min_cells: int = MIN_CELLS) -> float | None:
    """:func:`narrowest_cells` of path variant ``v`` in ``masks`` (see :func:`path_width_warnings`)."""
    water = np.asarray(masks["water"], dtype=bool)
    c = path_water(np.asarray(masks[f"t_shore_{v}"]), np.asarray(masks[f"avoid_{v}"]), water)
    return narrowest_cells(c, np.asarray(masks[f"t_center_{v}"], dtype=bool), enough=min_cells)


def nice_below(x: float) -> float:
    """The largest of 1, 2, 2.5, 5 x 10^k not above ``x`` (a resolution a user would type)."""
    k = 10.0 ** np.floor(np.log10(x))
    return float(max(m * k for m in (1.0, 2.0, 2.5, 5.0) if m * k <= x + 1e-9))


def suggested_cells(n: float, cell_m: float, min_cells: int = MIN_CELLS) -> float:
    """A first cell size (m) for water measured ``n`` cells across at ``cell_m``: its width is
    at least about (n + 1) cells (a cell-centre raster loses up to one cell), wanted as
    ``min_cells`` + 1 cells, at most half the current size."""
    return nice_below(min(cell_m / 2.0, (n + 1.0) * cell_m / (min_cells + 1.0)))


def path_width_warnings(masks, variants, cell_m: float, *, min_cells: int = MIN_CELLS,
                        remask=None, finest_m: float | None = None) -> list[str]:
    """One line per path variant whose water narrows below ``min_cells`` solve cells of
    ``cell_m`` metres (``masks``: mapping or Dataset with ``water``, ``t_shore_<v>``,
    ``t_center_<v>``, ``avoid_<v>`` as an inputs file has them), naming the fix.

    ``remask(cell_m) -> masks``: the same masks rasterised at another cell size; with it the
    advice is checked before it is given: the suggested cell size is halved until the path is
    wide enough there (down to ``finest_m``, default ``cell_m / 8``), and where no cell size
    down to that helps, the line says the lanes close the path instead of naming a resolution
    that would warn again. Without it the suggestion is :func:`suggested_cells`, unchecked."""
    out = []
    finest = cell_m / 8.0 if finest_m is None else finest_m
    for v in variants:
        n = variant_width(masks, v, min_cells=min_cells)
        if n is None or n >= min_cells:
            continue
        head = (f"path variant {v!r}: its water narrows to {n:.1f} cells ({n * cell_m:.0f} m) at "
                f"{cell_m:g} m cells; paths under {min_cells} cells wide ground drifters in simulation "
                f"(driftnav experiment sweep)")
        fine = suggested_cells(n, cell_m, min_cells)
        if remask is None:
            out.append(f"{head} — solve finer (--resolution / resolution_m, e.g. {fine:g})")
            continue
        passes = False
        while fine >= finest - 1e-9:
            m = variant_width(remask(fine), v, min_cells=min_cells)
            if m is not None and m >= min_cells:
                passes = True
                break
            fine = nice_below(fine / 2.0)
        if passes:
            out.append(f"{head} — solve finer (--resolution / resolution_m {fine:g}: there it is at least "
                       f"{min_cells} cells wide)")
        else:
            out.append(f"{head}, and still at {nice_below(finest):g} m cells: the lanes (T_shore, the avoid "
                       f"set) close the path — widen path_variants.{v}'s water between its centre strips")
    return out
