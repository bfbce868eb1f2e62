"""Optimal heading from a minimum-time map: a* = −∇V/|∇V| as a compass bearing (SPEC §3, §4).

Computed at the cells where V is finite only (gathered by index): a heading needs a finite V at
the cell, and on a 2 m grid those are the river's ~0.1 M of 1.49 M cells (whole-grid arrays
took 0.3-0.5 s a policy; docs/benchmarks.md, "jday").
"""

from __future__ import annotations

import numpy as np

from tasks.solve.mttr import _spacing


def _partial_at(V: np.ndarray, iy: np.ndarray, ix: np.ndarray, axis: int, h: float) -> np.ndarray:
    """∂V along ``axis`` at the cells (iy, ix) from finite neighbours: central where both are
    finite, one-sided where only one is, NaN where neither is (so inf never leaks into a
    heading)."""
    n = V.shape[axis]
    at = iy if axis == 0 else ix
    here = V[iy, ix]

    def side(step: int) -> np.ndarray:
        ok = (at + step >= 0) & (at + step < n)
        d = np.full(at.shape, np.nan)
        ny_, nx_ = (iy[ok] + step, ix[ok]) if axis == 0 else (iy[ok], ix[ok] + step)
        with np.errstate(invalid="ignore"):  # inf - inf: no difference there, NaN below
            d[ok] = (V[ny_, nx_] - here[ok]) / h if step > 0 else (here[ok] - V[ny_, nx_]) / h
        d[~np.isfinite(d)] = np.nan
        return d

    fwd, bwd = side(1), side(-1)
    both = np.isfinite(fwd) & np.isfinite(bwd)
    return np.where(both, 0.5 * (fwd + bwd), np.where(np.isfinite(fwd), fwd, bwd))


def bearing(V, spacing) -> np.ndarray:
    """Compass bearing (degrees clockwise from grid north, in [0, 360)) of a* = −∇V/|∇V|.

    ``V``: seconds ``[iy, ix]`` with y (north) increasing with the row index; ``spacing``: metres,
    float or (dy, dx). 0° = +y (north), 90° = +x (east). NaN where V is 0 (in the target), not
    finite, or where ∇V vanishes or cannot be formed from finite neighbours.
    """
    V = np.asarray(V, dtype=np.float64)
    if V.ndim != 2:
        raise ValueError(f"V must be a 2-D [iy, ix] array of seconds, got shape {V.shape}")
    dy, dx = _spacing(spacing)
    out = np.full(V.shape, np.nan)
    iy, ix = np.nonzero(np.isfinite(V))
    if iy.size == 0:
        return out
    gx = _partial_at(V, iy, ix, 1, dx)
    gy = _partial_at(V, iy, ix, 0, dy)
    mag = np.hypot(gx, gy)
    with np.errstate(invalid="ignore"):
        deg = np.degrees(np.arctan2(-gx, -gy)) % 360.0
    finite = mag[np.isfinite(mag)]
    scale = float(finite.max()) if finite.size else 0.0
    bad = (V[iy, ix] == 0) | ~np.isfinite(mag) | (mag <= 1e-12 * scale)
    deg[bad] = np.nan
    out[iy, ix] = deg
    return out
