"""Signed distance to a cell mask whose zero set runs along cell faces (SPEC §3).

A mask cell belongs to its set as a whole square, so the distance from a cell centre is the
distance to the nearest *square*, not to the nearest masked centre (that would shift the
boundary by half a cell). scipy's exact Euclidean distance transform finds the nearest masked
centre; the box distance to that cell is then taken. This is exact along straight (axis-aligned)
boundaries and within a few hundredths of a cell near corners, where the nearest centre and the
nearest square can differ (measured in tests/test_solve_signed_distance.py).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage


def _box_distance(mask_from: np.ndarray, dy: float, dx: float) -> np.ndarray:
    """Distance (m) from each cell centre outside ``mask_from`` to the nearest square of it."""
    _, (iy, ix) = ndimage.distance_transform_edt(~mask_from, sampling=(dy, dx), return_indices=True)
    yy, xx = np.indices(mask_from.shape)
    ey = np.maximum(np.abs(yy - iy) * dy - 0.5 * dy, 0.0)
    ex = np.maximum(np.abs(xx - ix) * dx - 0.5 * dx, 0.0)
    return np.hypot(ey, ex)


def signed_distance(mask: np.ndarray, spacing: tuple[float, float]) -> np.ndarray:
    """Signed distance (metres) to the union of the squares of ``mask`` (negative inside).

    ``mask`` is a bool array ``[iy, ix]``; ``spacing`` = (dy, dx) metres. A cell next to the
    boundary gets ±half a cell. An all-True mask gives a large negative constant (−(extent)),
    an all-False one a large positive constant, so the result stays finite.
    """
    mask = np.asarray(mask, dtype=bool)
    dy, dx = float(spacing[0]), float(spacing[1])
    big = mask.shape[0] * dy + mask.shape[1] * dx
    if not mask.any():
        return np.full(mask.shape, big)
    if mask.all():
        return np.full(mask.shape, -big)
    out = _box_distance(mask, dy, dx)
    inside = _box_distance(~mask, dy, dx)
    return np.where(mask, -inside, out)
