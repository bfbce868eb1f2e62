"""A picture of one policy: V_shore and V_center with the controller's threshold contours,
bearing arrows and the masks (PNG, for humans checking a policy; not read by any machine)."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from catalog.atomic import atomic_output


def save_png(fig, path, *, dpi: int = 110, tight: bool = True) -> Path:
    """Write matplotlib figure ``fig`` to ``path`` as PNG atomically (temp file, rename; the
    folder is created) and close it: the one writer of every figure the project draws."""
    import matplotlib.pyplot as plt  # heavy: only when a figure is drawn

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path, ".png") as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight" if tight else None)
    plt.close(fig)
    return path


def metre_axes(ax, crs=None, *, xticks: int = 4) -> None:
    """Label a map panel's axes in whole metres of its projected CRS: easting / northing with
    the unit (and the CRS when given), tick labels like ``4,233,500`` (never matplotlib's
    ``1e6`` offset or scientific form), at most ``xticks`` + 1 eastings so seven-digit labels
    stay apart."""
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    whole = FuncFormatter(lambda v, _pos: f"{v:,.0f}")
    ax.xaxis.set_major_locator(MaxNLocator(xticks))
    ax.xaxis.set_major_formatter(whole)
    ax.yaxis.set_major_formatter(whole)
    where = f", {crs}" if crs else ""
    ax.set_xlabel(f"easting (m{where})")
    ax.set_ylabel(f"northing (m{where})")


LAND_GREY = np.array([0.59, 0.59, 0.59])  # matplotlib's "Greys" at 0.5, the land colour


def raster_step(shape, box_px) -> int:
    """The stride of a map's cells drawn in a panel of ``box_px`` = (height, width) pixels: the
    largest that still leaves at least one cell per pixel both ways (1 when the grid is
    coarser). Why: the renderer's nearest-neighbour resampling keeps one cell per pixel anyway,
    and the 2 m junction's 1650 x 900 cells in a ~600 x 330 px panel cost 1.5 s a plot
    (colours, resampling, the threshold contours) at full resolution (docs/benchmarks.md,
    "jday"). The colour scale is still the whole map's."""
    ny, nx = shape
    h_px, w_px = box_px
    return max(1, min(ny // max(int(h_px), 1), nx // max(int(w_px), 1)))


def panel_rgb(V, avoid, norm, cmap, step: int) -> np.ndarray:
    """uint8 RGB ``[iy, ix]`` of every ``step``-th cell of map ``V`` (s): ``cmap`` of ``norm``,
    white where V is inf or NaN, the land (``avoid``) drawn over it at 60 % opacity in grey.
    By a table of the colormap's colours, white, and both over land, indexed per cell (the
    colormap's own index of ``norm(V)``): the same bytes as colouring the cells one by one
    (tests/test_daily_io.py) in a tenth of the time (~0.1 s a 2 m map before)."""
    V = V[::step, ::step]
    land = avoid[::step, ::step]
    fin = np.isfinite(V)
    n = cmap.N
    table = np.empty((2, n + 1, 3), dtype=np.uint8)
    table[0, :n] = cmap(np.arange(n), bytes=True)[:, :3]
    table[0, n] = 255
    table[1] = (0.4 * table[0] + 0.6 * 255 * LAND_GREY + 0.5).astype(np.uint8)
    idx = np.full(V.shape, n, dtype=np.intp)
    # matplotlib's Colormap: index int(x · N), x = 1 the last colour; norm(V) of a finite V in
    # [vmin, vmax] lies in [0, 1], so no under/over colour is needed
    idx[fin] = np.minimum((np.asarray(norm(V[fin]), dtype=np.float64) * n).astype(np.intp), n - 1)
    return np.take(table.reshape(-1, 3), land * (n + 1) + idx, axis=0)   # (a flat take: 5x fancy indexing)


# The last policy figure each thread drew (see plot_policy); a thread of its own draws its own.
_FIGURES = threading.local()


@dataclass
class _PolicyFigure:
    """A drawn policy figure kept for the next policy on the same grid: the figure, its panels,
    their images, colour bars and raster strides, and the artists that belong to one policy
    (threshold contours, arrows), removed before the next is drawn."""

    key: tuple
    fig: object
    axes: list
    images: list = field(default_factory=list)
    colorbars: list = field(default_factory=list)
    steps: list = field(default_factory=list)
    drawn: list = field(default_factory=list)


def plot_policy(ds, path, *, arrows: int = 25) -> Path:
    """Write a two-panel PNG of policy ``ds`` to ``path`` (atomic); returns the path.

    Left: V_shore (s) with the danger contour V_shore = v_shore_threshold_s. Right: V_center (s)
    with the target contour V_center = v_center_threshold_s and about ``arrows``² heading arrows
    (compass bearings: 0° = +y north, 90° = +x east). Land/avoid cells grey, axes in metres.
    """
    # The object API (Figure + Agg canvas), not pyplot: pyplot's global figure state is not
    # thread-safe, and dask threads plot several policies at once. Drawing holds the GIL, so the
    # daily flow's second worker waits for it: a fixed layout (constrained layout took 40 % of a
    # plot) and one image per panel, the land composited in NumPy (two images per panel before),
    # cut a plot at 5 m from 1.2-1.5 s to ~0.6 s (docs/benchmarks-history.md, "The solver under a busy machine"). A title at a
    # fixed height skips matplotlib's search for a free place (a tight bbox of the axes per
    # draw), and zlib level 1 writes the PNG 13 % larger in less time: 0.42 -> 0.39 s.
    # The figure of a thread's last policy on the same grid (same extent, cells and CRS) is drawn
    # again with the new policy's images, colour scales, contours, arrows and titles: the panels,
    # axes, ticks and colour bars are made once a thread, not once a policy (the same pixels as a
    # new figure, tests/test_daily_io.py; about a third of a plot, docs/benchmarks.md, "jday2").
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    x = ds["x"].values
    y = ds["y"].values
    ext = [x[0] - 0.5 * (x[1] - x[0] if x.size > 1 else 1), x[-1] + 0.5 * (x[1] - x[0] if x.size > 1 else 1),
           y[0] - 0.5 * (y[1] - y[0] if y.size > 1 else 1), y[-1] + 0.5 * (y[1] - y[0] if y.size > 1 else 1)]
    avoid = ds["avoid"].values.astype(bool)
    key = (tuple(float(e) for e in ext), ds["v_shore"].shape, str(ds.attrs.get("grid_crs")))
    pf = getattr(_FIGURES, "last", None)
    _FIGURES.last = None   # kept again only once this policy is drawn and written
    if pf is None or pf.key != key:
        aspect = (ext[3] - ext[2]) / max(ext[1] - ext[0], 1e-9)  # height / width of the domain
        height = 8.0 if aspect >= 1 else max(3.5, 5.5 * aspect + 1.5)
        panel = min(6.0, height / max(aspect, 1e-9))
        fig = Figure(figsize=(2 * panel + 3.2, height))
        fig.subplots_adjust(left=0.07, right=0.97, bottom=0.08, top=0.92, wspace=0.3)
        FigureCanvasAgg(fig)
        pf = _PolicyFigure(key, fig, list(fig.subplots(1, 2)))
    fig, axes = pf.fig, pf.axes
    for artist in pf.drawn:
        artist.remove()
    pf.drawn = []
    cmap = colormaps["viridis"]
    fig_w, fig_h = fig.get_size_inches() * 90  # pixels at the savefig dpi below
    for i, (ax, name, thr_key, color) in enumerate(((axes[0], "v_shore", "v_shore_threshold_s", "red"),
                                                    (axes[1], "v_center", "v_center_threshold_s", "green"))):
        V = ds[name].values.astype(float)
        fin = np.isfinite(V)
        norm = Normalize(*(np.min(V[fin]), np.max(V[fin])) if fin.any() else (0.0, 1.0))
        first = len(pf.images) <= i
        if first:
            box = ax.get_position()  # the panel before its equal aspect shrinks it: an upper bound
            k = raster_step(V.shape, (box.height * fig_h, box.width * fig_w))
            # pixel j covers cells [j·k, (j+1)·k): the last one may reach past the grid's edge, so
            # the limits are set to the grid's own extent afterwards
            sub = [ext[0], ext[0] + (ext[1] - ext[0]) * -(-V.shape[1] // k) * k / V.shape[1],
                   ext[2], ext[2] + (ext[3] - ext[2]) * -(-V.shape[0] // k) * k / V.shape[0]]
            pf.steps.append(k)
            pf.images.append(ax.imshow(panel_rgb(V, avoid, norm, cmap, k), origin="lower", extent=sub,
                                       interpolation="nearest"))
            ax.set_xlim(ext[0], ext[1])
            ax.set_ylim(ext[2], ext[3])
            pf.colorbars.append(fig.colorbar(ScalarMappable(norm, cmap), ax=ax, shrink=0.8,
                                             label=f"{name} (s); blank = inf"))
        else:
            k = pf.steps[i]
            pf.images[i].set_data(panel_rgb(V, avoid, norm, cmap, k))
            pf.colorbars[i].mappable.set_norm(norm)   # the colour bar follows its mappable's scale
        thr = float(ds.attrs.get(thr_key, np.nan))
        finite = np.where(fin[::k, ::k], V[::k, ::k], 1e30)  # the contour on the drawn cells too
        if np.isfinite(thr) and (finite < thr).any() and (finite > thr).any():
            pf.drawn.append(ax.contour(x[::k], y[::k], finite, levels=[thr], colors=color, linewidths=1.2))
        ax.set_title(f"{name}, contour at {thr:g} s", y=1.0, pad=6.0)
        if first:
            metre_axes(ax, ds.attrs.get("grid_crs"))  # UTM eastings: 4 labels fit side by side
    brg = ds["bearing"].values
    sy = max(1, brg.shape[0] // arrows)
    sx = max(1, brg.shape[1] // arrows)
    b = np.radians(brg[::sy, ::sx])
    X, Y = np.meshgrid(x[::sx], y[::sy])
    ok = np.isfinite(b)
    pf.drawn.append(axes[1].quiver(X[ok], Y[ok], np.sin(b[ok]), np.cos(b[ok]), color="white", scale=arrows * 1.5,
                                   width=0.003))
    fig.suptitle(str(ds.attrs.get("title", "policy")))
    path = Path(path)
    with atomic_output(path, ".png") as tmp:
        fig.savefig(tmp, dpi=90, format="png", pil_kwargs={"compress_level": 1})
    _FIGURES.last = pf
    return path
