"""The paper's policy figures for a day's inputs and policies (matplotlib PNGs, docs/figures/):
Fig. 1 the flow of a tide phase, Fig. 2 T_shore and T_center of both path variants, Fig. 3 the
bearing map with a zoomed complex region (the fork), Fig. 4 the lane regions R1...R6. Axes in
whole metres of the region's CRS, labelled easting / northing (x east, y north; arrays
``[iy, ix]`` drawn with origin lower; :func:`tasks.solve.plot.metre_axes`); bearings compass
degrees clockwise from grid north."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tasks.solve.plot import metre_axes, save_png


def _ext(g):
    return (g.x0, g.x0 + g.nx * g.dx, g.y0, g.y0 + g.ny * g.dy)


def flow_figure(inputs_path, phase: str, path) -> Path:
    """Fig. 1: speed (colour) and direction (arrows) of tide phase ``phase``'s flow."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import xarray as xr

    from tasks.grid import Grid

    with xr.open_dataset(inputs_path) as ds:
        g = Grid.from_attrs(ds.attrs)
        u = ds["u"].sel(phase=phase).values
        v = ds["v"].sel(phase=phase).values
        water = ds["water"].values.astype(bool)
        when = str(ds["phase_time"].sel(phase=phase).values)[:16]
    sp = np.where(water, np.hypot(u, v), np.nan)
    fig, ax = plt.subplots(figsize=(5.5, 8), layout="constrained")
    im = ax.imshow(sp, origin="lower", extent=_ext(g), cmap="viridis")
    k = max(1, int(round(60.0 / g.dx)))
    X, Y = np.meshgrid(g.x[::k], g.y[::k])
    m = water[::k, ::k]
    ax.quiver(X[m], Y[m], u[::k, ::k][m], v[::k, ::k][m], color="w", scale=25, width=0.003)
    fig.colorbar(im, ax=ax, label="speed (m/s)", shrink=0.6)
    ax.set_title(f"Flow of tide phase {phase} ({when} UTC)", fontsize=9)
    ax.set_aspect("equal")
    metre_axes(ax, g.crs, xticks=3)  # a tall narrow panel: three eastings
    return save_png(fig, path)


def targets_figure(policies: dict, path) -> Path:
    """Fig. 2: T_shore (red) and T_center (green) of each path variant ({variant: policy Dataset})."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tasks.grid import Grid

    fig, axes = plt.subplots(1, len(policies), figsize=(4.5 * len(policies), 7.5), squeeze=False,
                             sharey=True, layout="constrained")  # one northing axis, on the left
    for j, (ax, (name, ds)) in enumerate(zip(axes[0], sorted(policies.items()))):
        g = Grid.from_attrs(ds.attrs)
        img = np.ones(ds["avoid"].shape + (3,))
        img[ds["avoid"].values.astype(bool)] = (0.6, 0.6, 0.6)
        img[ds["t_shore"].values.astype(bool) & ~ds["avoid"].values.astype(bool)] = (0.9, 0.3, 0.3)
        img[ds["t_center"].values.astype(bool)] = (0.2, 0.7, 0.3)
        ax.imshow(img, origin="lower", extent=_ext(g))
        ax.set_title(f"{name}: T_shore red, T_center green, land grey", fontsize=9)
        metre_axes(ax, g.crs, xticks=3)
        if j:
            ax.set_ylabel("")
    return save_png(fig, path)


def fork_point(policies: dict, separation_m: float = 120.0) -> tuple[float, float]:
    """Where two variants' centre targets part (x, y m): among the cells only the first variant's
    T_center holds and whose nearest cell of the other variant's own T_center is at most
    ``separation_m`` away, the one farthest from their common T_center — the lanes run side by side (40-60 m
    apart) down to the fork and diverge after it."""
    from scipy.spatial import cKDTree

    from tasks.grid import Grid

    (a, da), (b, db) = sorted(policies.items())[:2]
    g = Grid.from_attrs(da.attrs)
    ta, tb = da["t_center"].values.astype(bool), db["t_center"].values.astype(bool)
    ia, ja = np.nonzero(ta & ~tb)
    ib, jb = np.nonzero(tb & ~ta)
    pa = np.c_[g.x[ja], g.y[ia]]
    pb = np.c_[g.x[jb], g.y[ib]]
    d, _ = cKDTree(pb).query(pa)
    near = pa[d <= separation_m] if np.any(d <= separation_m) else pa
    ic, jc = np.nonzero(ta & tb)
    if len(ic) == 0:
        x, y = near[len(near) // 2]
        return float(x), float(y)
    far, _ = cKDTree(np.c_[g.x[jc], g.y[ic]]).query(near)
    x, y = near[int(np.argmax(far))]
    return float(x), float(y)


def bearing_figure(ds, path, *, zoom_center=None, zoom_m: float = 250.0) -> Path:
    """Fig. 3: the optimal bearing map (cyclic colours) and a zoom around ``zoom_center`` (x, y m,
    e.g. :func:`fork_point`; default the southernmost T_center cell) with arrows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tasks.grid import Grid

    g = Grid.from_attrs(ds.attrs)
    b = ds["bearing"].values
    fig, axes = plt.subplots(1, 2, figsize=(12, 7), layout="constrained")  # room for 7-digit northings
    im = axes[0].imshow(b, origin="lower", extent=_ext(g), cmap="twilight", vmin=0, vmax=360)
    fig.colorbar(im, ax=axes[0], label="bearing (deg from north)", shrink=0.6)
    if zoom_center is None:
        iy, ix = np.nonzero(ds["t_center"].values.astype(bool))
        k = int(np.argmin(g.y[iy]))
        zoom_center = (float(g.x[ix[k]]), float(g.y[iy[k]]))
    cx, cy = zoom_center
    axes[0].add_patch(plt.Rectangle((cx - zoom_m, cy - zoom_m), 2 * zoom_m, 2 * zoom_m, fill=False, ec="k"))
    axes[1].imshow(b, origin="lower", extent=_ext(g), cmap="twilight", vmin=0, vmax=360)
    X, Y = np.meshgrid(g.x, g.y)
    sel = (np.abs(X - cx) <= zoom_m) & (np.abs(Y - cy) <= zoom_m) & np.isfinite(b)
    r = np.radians(b[sel])
    axes[1].quiver(X[sel], Y[sel], np.sin(r), np.cos(r), scale=40, width=0.003)
    axes[1].set_xlim(cx - zoom_m, cx + zoom_m)
    axes[1].set_ylim(cy - zoom_m, cy + zoom_m)
    axes[0].set_title(f"bearing, variant {ds.attrs.get('path_variant')}, phase {ds.attrs.get('tide_phase')}", fontsize=9)
    axes[1].set_title("zoom (arrows: heading when actuating)", fontsize=9)
    metre_axes(axes[0], g.crs, xticks=3)
    metre_axes(axes[1], g.crs, xticks=3)
    return save_png(fig, path)


def regions_figure(region, grid, path) -> Path:
    """Fig. 4: the lane layers R1...R6 of the region on ``grid`` (R1 land/obstacle)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tasks.ingest.rasterize import rasterize_layers

    layers = rasterize_layers(region, grid)
    names = [n for n in ("R1", "R2", "R3", "R4", "R5", "R6") if n in layers]
    lab = np.zeros(grid.shape if hasattr(grid, "shape") else (grid.ny, grid.nx))
    for k, n in enumerate(names, start=1):
        lab[np.asarray(layers[n], bool) & (lab == 0)] = k
    fig, ax = plt.subplots(figsize=(5.5, 8))
    cmap = matplotlib.colors.ListedColormap(["white", "0.6", "tab:blue", "tab:cyan", "tab:orange", "gold", "tab:green"][:len(names) + 1])
    ax.imshow(lab, origin="lower", extent=_ext(grid), cmap=cmap, vmin=-0.5, vmax=len(names) + 0.5, interpolation="nearest")
    from matplotlib.patches import Patch

    ax.legend(handles=[Patch(color=cmap(k), label=n) for k, n in enumerate(names, start=1)], fontsize=8, loc="best")
    ax.set_title(f"regions R1-R6 ({region.region_id})", fontsize=9)
    ax.set_aspect("equal")
    metre_axes(ax, grid.crs, xticks=3)
    return save_png(fig, path)
