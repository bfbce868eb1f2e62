"""Map geometry in map coordinates (metres of the policy's projected CRS, ``[iy, ix]`` with y
increasing with the row index): cell-exact outlines of boolean masks, the controller's regions
L and D of a policy, and bearing arrows that fit the channel they are drawn in.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from rasterio.features import shapes
from rasterio.transform import Affine
from scipy.ndimage import distance_transform_edt

from hardware.regions import ControllerRegions, controller_masks, path_water

MAX_ARROWS_PER_AXIS = 28
ARROW_FILL = 0.8  # an arrow spans at most this share of the spacing between arrows …
CHANNEL_FILL = 0.8  # … and of the water it can lie in (both ends stay on water cells)


def axes(ds) -> tuple[np.ndarray, np.ndarray]:
    """The policy's 1-D cell-centre coordinates x, y (metres, ascending)."""
    x = np.asarray(ds["x"].values, dtype=float)
    y = np.asarray(ds["y"].values, dtype=float)
    if x.ndim != 1 or y.ndim != 1 or len(x) < 2 or len(y) < 2:
        raise ValueError("policy dataset needs 1-D x and y coordinates with at least 2 cells each")
    if not (np.all(np.diff(x) > 0) and np.all(np.diff(y) > 0)):
        raise ValueError("policy dataset x and y must be ascending (cartesian [iy, ix], y up)")
    return x, y


def edges(x, y) -> tuple[float, float, float, float]:
    """Cell-edge bounds (xmin, ymin, xmax, ymax) from centre coordinates, metres."""
    dx, dy = x[1] - x[0], y[1] - y[0]
    return x[0] - dx / 2, y[0] - dy / 2, x[-1] + dx / 2, y[-1] + dy / 2


def mask_rings(mask: np.ndarray, x: np.ndarray, y: np.ndarray) -> list[np.ndarray]:
    """Boundary rings (N×2 arrays of map x, y metres) of the cells where ``mask`` is true,
    along cell faces (a mask cell is a whole square, SPEC §3). rasterio's polygoniser does the
    tracing; the affine maps array index [iy, ix] (y up) to map metres."""
    m = np.asarray(mask).astype(bool)
    if m.shape != (len(y), len(x)):
        raise ValueError(f"mask of shape {m.shape} does not match the grid ({len(y)}, {len(x)})")
    if not m.any():
        return []
    dx, dy = x[1] - x[0], y[1] - y[0]
    transform = Affine(dx, 0.0, x[0] - dx / 2, 0.0, dy, y[0] - dy / 2)
    rings = []
    for geom, value in shapes(m.astype(np.uint8), mask=m, transform=transform):
        if value:
            rings.extend(np.asarray(r, dtype=float) for r in geom["coordinates"])
    return rings


def policy_regions(ds, water: np.ndarray, *, v_shore_threshold_s: float,
                   v_center_threshold_s: float) -> ControllerRegions:
    """L (target) and D (danger) of a policy dataset, by the one definition of SPEC §6
    (:func:`hardware.regions.controller_masks` on C = :func:`hardware.regions.path_water`), so
    the map shows exactly the cells the controller and the summary classify. Thresholds in s."""
    c = path_water(np.asarray(ds["t_shore"].values).astype(bool), np.asarray(ds["avoid"].values).astype(bool), water)
    return controller_masks(np.asarray(ds["v_shore"].values, dtype=float), np.asarray(ds["v_center"].values, dtype=float),
                            c, v_shore_threshold_s=v_shore_threshold_s, v_center_threshold_s=v_center_threshold_s)


def arrow_cells(bearing: np.ndarray, keep: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """(iy, ix, stride) of the subsampled cells that may get a bearing arrow: every ``stride``-th
    cell in both directions (at most ``MAX_ARROWS_PER_AXIS`` per axis), where the bearing is
    finite (and ``keep`` is true)."""
    ny, nx = bearing.shape
    stride = max(1, int(math.ceil(max(ny, nx) / MAX_ARROWS_PER_AXIS)))
    iy, ix = np.meshgrid(np.arange(stride // 2, ny, stride), np.arange(stride // 2, nx, stride), indexing="ij")
    iy, ix = iy.ravel(), ix.ravel()
    ok = np.isfinite(bearing[iy, ix])
    if keep is not None:
        ok &= np.asarray(keep, dtype=bool)[iy, ix]
    return iy[ok], ix[ok], stride


class Arrows(NamedTuple):
    """Arrow segments in map metres, tail (x0, y0) to head (x1, y1), centred on their cells."""

    x0: np.ndarray
    y0: np.ndarray
    x1: np.ndarray
    y1: np.ndarray
    length_m: float  # the common length; arrows near land are shorter


def bearing_arrows(bearing: np.ndarray, water: np.ndarray, x: np.ndarray, y: np.ndarray) -> Arrows:
    """Arrows of the compass ``bearing`` (degrees clockwise from grid north) on the subsampled
    water cells (:func:`arrow_cells`), sized to the channel: every arrow lies in the disc around
    its cell centre that is free of land cells (the Euclidean distance to the nearest non-water
    cell centre from scipy's distance transform, less half a cell diagonal, times
    ``CHANNEL_FILL``), so both ends are on water. The common length is the smaller of
    ``ARROW_FILL`` × the arrow spacing and the median of what the arrow cells allow; cells too
    close to land for an arrow of half a cell get none."""
    w = np.asarray(water, dtype=bool)
    iy, ix, stride = arrow_cells(bearing, keep=w)
    dx, dy = float(x[1] - x[0]), float(y[1] - y[0])
    cell = min(dx, dy)
    if w.all():
        room = np.full(len(iy), np.inf)
    else:
        free = distance_transform_edt(w, sampling=(dy, dx))[iy, ix] - 0.5 * math.hypot(dx, dy)
        room = 2.0 * CHANNEL_FILL * np.maximum(free, 0.0)  # the longest arrow centred there
    nominal = ARROW_FILL * stride * cell
    length = float(min(nominal, np.median(room))) if len(room) else nominal
    each = np.minimum(length, room)
    ok = each >= 0.5 * cell
    iy, ix, each = iy[ok], ix[ok], each[ok]
    th = np.radians(bearing[iy, ix])
    hx, hy = 0.5 * each * np.sin(th), 0.5 * each * np.cos(th)  # compass: x east, y north
    cx, cy = x[ix], y[iy]
    return Arrows(cx - hx, cy - hy, cx + hx, cy + hy, length)
