"""Figures of the simulation experiments, matplotlib PNGs for docs/figures/:
a drifter track over the V_shore / V_center threshold contours with its actuated segments
(paper Fig. 6), path-selection tracks (Fig. 7) and the sweep curves. Shore-side (matplotlib,
pandas). Axes in metres of the region's CRS (x east, y north), times UTC."""

from __future__ import annotations


import numpy as np

from tasks.grid import Grid
from tasks.simulate.experiments import SWEEP, fork_variants
from tasks.solve.plot import save_png
from tasks.solve.policy import policy_attrs, read_policy


def policy_at(setup, variant: str, when):
    """The policy netCDF of ``variant`` whose window holds ``when`` (UTC)."""
    for p in setup.policy_paths[variant]:
        ds = read_policy(p)
        if any(a <= when < b for a, b in policy_attrs(ds).windows):
            return ds
    return read_policy(setup.policy_paths[variant][0])


def _background(ax, ds, *, v_shore_threshold_s=None, v_center_threshold_s=None):
    g = Grid.from_attrs(ds.attrs)
    ext = (g.x0, g.x0 + g.nx * g.dx, g.y0, g.y0 + g.ny * g.dy)
    land = ds["avoid"].values.astype(bool)
    ax.imshow(np.where(land, 1.0, np.nan), origin="lower", extent=ext, cmap="Greys", vmin=0, vmax=2)
    vs = v_shore_threshold_s or float(ds.attrs["v_shore_threshold_s"])
    vc = v_center_threshold_s or float(ds.attrs["v_center_threshold_s"])
    X, Y = g.x, g.y
    with np.errstate(invalid="ignore"):
        ax.contour(X, Y, np.where(land, np.nan, ds["v_shore"].values), levels=[vs], colors="red", linewidths=0.8)
        ax.contour(X, Y, np.where(land, np.nan, ds["v_center"].values), levels=[vc], colors="green", linewidths=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, EPSG:%s)" % g.epsg)
    ax.set_ylabel("y (m)")
    return g


def track_figure(setup, result: dict, path, *, title: str, drifters=None, variant: str = "west", zoom_m: float | None = 500.0):
    """Tracks of ``result`` (an experiments.run dict) over the ``variant`` policy's threshold
    contours at the run's start (red V_shore = threshold: D's edge; green V_center = threshold: L's
    edge); drift segments blue, actuated segments orange; grounded drifters end in a black x."""
    import matplotlib  # heavy (~1 s): only when a figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy: only when a figure is drawn

    tr = result["tracks"]
    t0 = setup.flow.times_s[0]
    start = result.get("start")
    ds = policy_at(setup, variant, start) if start is not None else None
    fig, ax = plt.subplots(figsize=(6.5, 8))
    if ds is not None:
        _background(ax, ds)
    ids = drifters or sorted(tr["drifter"].unique())
    for d in ids:
        t = tr[tr["drifter"] == d]
        x, y = t["x"].to_numpy(), t["y"].to_numpy()
        act = (t["thrust"].to_numpy() > 0)
        ax.plot(x, y, "-", color="tab:blue", lw=0.7)
        ax.scatter(x[act], y[act], s=2, color="tab:orange", zorder=3)
        if bool(t["grounded"].iloc[-1]):
            ax.plot(x[-1], y[-1], "kx", ms=7)
    if zoom_m and len(tr):
        cx, cy = float(np.median(tr["x"])), float(np.median(tr["y"]))
        xs, ys = tr["x"].to_numpy(), tr["y"].to_numpy()
        ax.set_xlim(max(xs.min(), cx - 3 * zoom_m) - 50, min(xs.max(), cx + 3 * zoom_m) + 50)
        ax.set_ylim(max(ys.min(), cy - 3 * zoom_m) - 50, min(ys.max(), cy + 3 * zoom_m) + 50)
    from matplotlib.lines import Line2D

    ax.legend(handles=[Line2D([], [], color="tab:blue", label="drift"), Line2D([], [], color="tab:orange", marker=".",
                              ls="", label="actuate"), Line2D([], [], color="red", label="V_shore threshold"),
                       Line2D([], [], color="green", label="V_center threshold"),
                       Line2D([], [], color="k", marker="x", ls="", label="grounded")], loc="best", fontsize=7)
    ax.set_title(title, fontsize=9)
    del t0
    return save_png(fig, path)


def path_figure(setup, result: dict, path, *, title: str):
    """Path selection (Fig. 7): controlled tracks coloured by assigned variant (the side branch
    orange — the Georgiana at Walnut Grove —, the main branch blue), passive tracks grey, over the
    region's land."""
    import matplotlib  # heavy (~1 s): only when a figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy: only when a figure is drawn

    fig, axes = plt.subplots(1, 2, figsize=(11, 7), sharey=True)

    main, side = fork_variants(setup.region)
    ds = read_policy(setup.policy_paths[main][0])
    for ax, key, lab in ((axes[0], "controlled", "controlled"), (axes[1], "passive", "passive")):
        _background(ax, ds, v_shore_threshold_s=1e9, v_center_threshold_s=1e9)
        r = result.get(key)
        if r is None:
            continue
        tr = r["tracks"]
        assign = {d: (side if k < result.get("east", 0) else main) for k, d in enumerate(sorted(tr["drifter"].unique()))}
        for d, t in tr.groupby("drifter"):
            c = "0.5" if key == "passive" else ("tab:orange" if assign.get(d) == side else "tab:blue")
            ax.plot(t["x"], t["y"], "-", color=c, lw=0.6)
            if bool(t["grounded"].iloc[-1]):
                ax.plot(t["x"].iloc[-1], t["y"].iloc[-1], "kx", ms=6)
        ax.set_title(f"{lab}: assigned {r['assigned']}/{r['drifters']}, grounded {r['grounded']}", fontsize=9)
    fig.suptitle(title, fontsize=10)
    return save_png(fig, path)


FACTOR_LABELS = {  # the sweep's factors as axis labels, with their units
    "wind_m_s": "wind (m/s)",
    "gps_noise_m": "GPS noise (m, 1σ)",
    "forecast_error": "forecast error e (truth: friction flow, discharge × (1 + e))",  # 0.2 = 20 % (experiments.truth_flow)
    "thrust_m_s": "thrust (m/s)",
    "resolution_m": "solve resolution (m)",
}


def sweep_figure(points, path, *, title: str):
    """Success rate and motor-on fraction against each swept factor, one line per threshold
    setting (the baseline point drawn at each factor's first value); under the motor-on curves
    the motor-time bounds on the first setting's tracks (dash-dot: inside C, where ON-OFF
    thresholds keep the drifters, from the release; dashed: the same from anywhere across the
    channel; dotted: bank to bank — experiments.motor_time_bound)."""
    import matplotlib  # heavy (~1 s): only when a figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy: only when a figure is drawn

    factors = list(SWEEP)
    fig, axes = plt.subplots(2, len(factors), figsize=(3.0 * len(factors), 5.5), squeeze=False)
    labels = sorted({p.thresholds for p in points}, key=lambda s: (s != "paper", s))
    bounds = []
    for j, f in enumerate(factors):
        first = None
        for lab in labels:
            mine = [p for p in points if p.thresholds == lab]
            base = [p for p in mine if p.factor == "baseline"]
            pts = [(SWEEP[f][0], base[0])] if base else []
            pts += [(p.value, p) for p in mine if p.factor == f]
            pts.sort(key=lambda q: q[0])
            if not pts:
                continue
            xs = [q[0] for q in pts]
            axes[0, j].plot(xs, [100 * q[1].success for q in pts], "o-", label=lab, ms=3)
            axes[1, j].plot(xs, [100 * q[1].motor_on for q in pts], "o-", label=lab, ms=3)
            if lab == labels[0]:
                first = pts
        bounds = []
        for key, style, name in (("bound_r_motor", "k-.", "bound: in C, from the release"),
                                 ("bound_c_motor", "k--", "bound: in C, any start"),
                                 ("bound_motor", "k:", "bound: bank to bank")):
            if first and all(np.isfinite(getattr(q[1], key)) for q in first):
                bounds += axes[1, j].plot([q[0] for q in first], [100 * getattr(q[1], key) for q in first], style,
                                          lw=1, label=name)
        axes[0, j].set_title(f, fontsize=9)
        axes[1, j].set_xlabel(FACTOR_LABELS.get(f, f), fontsize=8)
        axes[0, j].set_ylim(-5, 105)
    axes[0, 0].set_ylabel("in assigned branch (%)")
    axes[1, 0].set_ylabel("motor on (%)")
    axes[0, -1].legend(fontsize=7)
    if bounds:
        axes[1, -1].legend(handles=bounds, fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_png(fig, path)
