"""A picture of a region's lanes per path variant: water, land, T_shore (bank bands and the
branches the variant avoids), T_center, drawn or derived (tasks/ingest/lanes.py) — for a
human checking what the lanes became on the solve grid before any policy is built."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tasks.solve.plot import save_png


def plot_lanes(masks, variants, x, y, path, *, title: str = "") -> Path:
    """One panel per path variant (``masks``: ``water`` and ``t_shore_<v>``, ``t_center_<v>``,
    ``avoid_<v>`` bool ``[iy, ix]``, y up; ``x``/``y`` cell centres, m) to ``path`` (PNG, atomic)."""
    import matplotlib.pyplot as plt  # heavy: only when a picture is drawn

    n = len(variants)
    fig, axes = plt.subplots(1, n, figsize=(4.5 * n, 4.5), squeeze=False)
    extent = (x[0] - 0.5 * (x[1] - x[0]), x[-1] + 0.5 * (x[1] - x[0]),
              y[0] - 0.5 * (y[1] - y[0]), y[-1] + 0.5 * (y[1] - y[0]))
    for ax, v in zip(axes[0], variants):
        water = np.asarray(masks["water"], dtype=bool)
        rgb = np.ones(water.shape + (3,))
        rgb[~water] = (0.59, 0.59, 0.59)                                       # land
        rgb[water] = (0.80, 0.90, 1.00)                                        # path water
        rgb[np.asarray(masks[f"t_shore_{v}"], dtype=bool) & water] = (1.00, 0.75, 0.55)   # T_shore on water
        rgb[np.asarray(masks[f"t_center_{v}"], dtype=bool)] = (0.20, 0.60, 0.25)           # T_center
        rgb[np.asarray(masks[f"avoid_{v}"], dtype=bool)] = (0.45, 0.45, 0.45)              # avoid
        ax.imshow(rgb, origin="lower", extent=extent, interpolation="nearest")
        ax.set_title(f"{v}: T_center green, T_shore orange", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    if title:
        fig.suptitle(title)
    return save_png(fig, path)
