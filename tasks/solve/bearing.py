"""Optimal heading from a minimum-time map: a* = −∇V/|∇V| as a compass bearing (SPEC §3, §4)."""

from __future__ import annotations

import numpy as np

from tasks.solve.mttr import _spacing


def _partial(V: np.ndarray, axis: int, h: float) -> np.ndarray:
    """∂V along ``axis`` from finite neighbours: central where both are finite, one-sided where
    only one is, NaN where neither is (so inf never leaks into a heading)."""
    n = V.shape[axis]
    out = np.full(V.shape, np.nan)
    if n < 2:
        return out
    Vp = np.moveaxis(V, axis, 0)
    o = np.moveaxis(out, axis, 0)  # a view: writing o fills out
    fwd = np.full(Vp.shape, np.nan)
    bwd = np.full(Vp.shape, np.nan)
    with np.errstate(invalid="ignore"):  # inf - inf: no difference there, NaN below
        diff = (Vp[1:] - Vp[:-1]) / h
    fwd[:-1] = diff
    bwd[1:] = diff
    fwd[~np.isfinite(fwd)] = np.nan
    bwd[~np.isfinite(bwd)] = np.nan
    both = np.isfinite(fwd) & np.isfinite(bwd)
    o[...] = np.where(both, 0.5 * (fwd + bwd), np.where(np.isfinite(fwd), fwd, bwd))
    return out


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
    gx = _partial(V, 1, dx)
    gy = _partial(V, 0, dy)
    mag = np.hypot(gx, gy)
    with np.errstate(invalid="ignore"):
        deg = np.degrees(np.arctan2(-gx, -gy)) % 360.0
    finite = mag[np.isfinite(mag)]
    scale = float(finite.max()) if finite.size else 0.0
    bad = ~np.isfinite(V) | (V == 0) | ~np.isfinite(mag) | (mag <= 1e-12 * scale)
    deg[bad] = np.nan
    return deg
