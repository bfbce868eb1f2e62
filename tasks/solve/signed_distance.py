"""Signed distance to a cell mask whose zero set runs along cell faces (SPEC §3).

A mask cell belongs to its set as a whole square, so the distance from a cell centre is the
distance to the nearest *square*, not to the nearest masked centre (that would shift the
boundary by half a cell). Hand-written (numba) rather than scipy.ndimage's exact EDT: the EDT
measures centre to centre, and taking the box distance to its nearest-centre feature is off by
up to ~0.2 cell where equidistant centres tie (the tie-break is not mirror-symmetric, which
breaks the solver's rotation invariance). The squared face distance is separable —
d² = min over rows r of (row gap to r)² + (column gap within row r)² with gaps
max(k·h − h/2, 0) — so one scan per row and a pruned scan per column give it exactly.

With a ``cap`` the column scan also stops at the cap, and the inside is not scanned at all: ψ
(tasks/solve/sweep.py) clamps the distance to [−h/2, cap] anyway, and the uncapped scan of a
column far from the set runs to the column's end (junction 2 m, V_shore's target of 1.37 M
cells: 2-3 s a map, most of it in cells the clamp then overwrites).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _face_distance(mask, dy, dx, cap):
    """Distance (m) from every cell centre to the nearest square of ``mask`` (0 inside), or
    ``cap`` (m; inf: none) where that is farther: the column scan ends at the cap, since every
    row farther than it adds a gap of at least the cap."""
    ny, nx = mask.shape
    big = np.inf
    gx = np.empty((ny, nx))  # squared x-gap to the nearest masked cell of the same row
    for r in range(ny):
        last = -1
        for i in range(nx):
            if mask[r, i]:
                last = i
            gx[r, i] = big if last < 0 else max((i - last) * dx - 0.5 * dx, 0.0) ** 2
        last = -1
        for i in range(nx - 1, -1, -1):
            if mask[r, i]:
                last = i
            if last >= 0:
                d = max((last - i) * dx - 0.5 * dx, 0.0) ** 2
                if d < gx[r, i]:
                    gx[r, i] = d
    cap2 = cap * cap
    out = np.empty((ny, nx))
    for i in range(nx):
        for r in range(ny):
            best = gx[r, i]
            k = 1
            while True:
                gy = (k * dy - 0.5 * dy) ** 2
                if gy >= best or gy >= cap2 or (r - k < 0 and r + k >= ny):
                    break
                if r - k >= 0:
                    c = gy + gx[r - k, i]
                    if c < best:
                        best = c
                if r + k < ny:
                    c = gy + gx[r + k, i]
                    if c < best:
                        best = c
                k += 1
            out[r, i] = min(np.sqrt(best), cap)
    return out


def signed_distance(mask: np.ndarray, spacing: tuple[float, float], cap: float | None = None) -> np.ndarray:
    """Signed distance (metres) to the union of the squares of ``mask`` (negative inside).

    ``mask`` is a bool array ``[iy, ix]``; ``spacing`` = (dy, dx) metres. A cell next to the
    boundary gets ±half a cell. An all-True mask gives a large negative constant (−(extent)),
    an all-False one a large positive constant, so the result stays finite.

    ``cap`` (m, > 0): the distance clamped to [−min(dy, dx)/2, cap] — every inside cell gets
    −min(dy, dx)/2 (the value of an inside cell beside the boundary, the largest there is) and
    every outside cell farther than ``cap`` gets ``cap`` — bit for bit
    ``np.clip(signed_distance(mask, spacing), -min(dy, dx) / 2, cap)``, at the cost of the band
    within ``cap`` of the set instead of the whole grid (ψ's start, tasks/solve/sweep.py).
    """
    mask = np.ascontiguousarray(mask, dtype=bool)
    dy, dx = float(spacing[0]), float(spacing[1])
    big = mask.shape[0] * dy + mask.shape[1] * dx
    if cap is not None:
        cap = float(cap)
        if not cap > 0:
            raise ValueError(f"cap must be a positive distance in metres, got {cap}")
        if not mask.any():
            return np.full(mask.shape, min(big, cap))
        out = _face_distance(mask, dy, dx, cap)
        out[mask] = -0.5 * min(dy, dx)
        return out
    if not mask.any():
        return np.full(mask.shape, big)
    if mask.all():
        return np.full(mask.shape, -big)
    out = _face_distance(mask, dy, dx, np.inf)
    inside = _face_distance(~mask, dy, dx, np.inf)
    return np.where(mask, -inside, out)
