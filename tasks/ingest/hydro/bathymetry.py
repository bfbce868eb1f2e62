"""Bed elevation from the cross-section assumption of each reach (see ``settings``).

Units: metres; elevation = mean stage − depth (the model's datum is the mean stage). Distance to
bank is measured to the wall lines of the domain (open sections are not banks, so the section
keeps its full depth where the water leaves the region).
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import Polygon


def depth_at(x, y, banks, reaches) -> np.ndarray:
    """Depth (m, > 0) at points ``x``, ``y`` (arrays, region CRS): the first reach whose polygon
    holds a point, else the default reach (the last), parabolic in distance to ``banks``."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    d_bank = shapely.distance(shapely.points(x, y), banks)
    out = np.full(x.shape, np.nan)
    todo = np.ones(x.shape, dtype=bool)
    for r in reaches:
        sel = todo.copy() if r.polygon is None else todo & shapely.contains_xy(Polygon(r.polygon), x, y)
        s = np.minimum(1.0, d_bank[sel] / r.half_width_m)
        out[sel] = r.bank_depth_m + (r.thalweg_depth_m - r.bank_depth_m) * s * (2.0 - s)
        todo &= ~sel
    return out
