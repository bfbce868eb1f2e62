"""The docs/figures figures read as maps and time lines: Fig. 1 and Fig. 3 (tasks/solve/figures.py)
and the policy plot label their axes easting / northing in whole metres (no ``1e6`` offset, no
scientific form) with tick labels that do not overlap; the tide plot's time ticks are level,
apart and unambiguous; the sweep names each factor with its unit. Each figure is drawn from a
small dataset built here and inspected as matplotlib drew it (the figure is caught just before it
is saved), and the PNG is written too."""

from __future__ import annotations

import datetime
import json
import re
from types import SimpleNamespace

import numpy as np
import pytest
import xarray as xr

from tasks.grid import Grid

WHOLE_METRES = re.compile(r"^\d{1,3}(,\d{3})*$")  # 629,500 or 4,233,000
GRID = Grid("EPSG:32610", 628900.0, 4232300.0, 20.0, 20.0, 90, 165)  # the embedded region's bounds at 20 m


@pytest.fixture()
def caught(monkeypatch):
    """Every figure saved through tasks.solve.plot.save_png, drawn and kept for inspection."""
    import tasks.ingest.tide_plot as tide_plot
    import tasks.simulate.figures as sim_figures
    import tasks.solve.figures as figures
    import tasks.solve.plot as plot

    real = plot.save_png
    figs = []

    def keep(fig, path, **kw):
        fig.canvas.draw()
        figs.append(SimpleNamespace(axes=[_axis_state(ax) for ax in fig.axes]))
        return real(fig, path, **kw)

    for mod in (plot, figures, sim_figures, tide_plot):   # where each looks the name up
        monkeypatch.setattr(mod, "save_png", keep)
    return figs


def _axis_state(ax):
    r = ax.figure.canvas.get_renderer()
    xt = [t for t in ax.get_xticklabels() if t.get_text() and t.get_visible()]
    lo, hi = ax.get_xlim()
    xt = [t for t in xt if min(lo, hi) <= t.get_position()[0] <= max(lo, hi)]
    return SimpleNamespace(
        xlabel=ax.get_xlabel(), ylabel=ax.get_ylabel(),
        xticks=[t.get_text() for t in xt], yticks=[t.get_text() for t in ax.get_yticklabels() if t.get_text()],
        xboxes=[t.get_window_extent(r) for t in xt], rotation=[t.get_rotation() for t in xt],
        offsets=(ax.xaxis.get_offset_text().get_text(), ax.yaxis.get_offset_text().get_text()),
        tight=ax.get_tightbbox(r))


def _no_overlap(axes):
    """No panel's labels run into another panel (colour bars included)."""
    for i, a in enumerate(axes):
        for b in axes[i + 1:]:
            p, q = a.tight, b.tight
            assert p.x1 <= q.x0 or q.x1 <= p.x0 or p.y1 <= q.y0 or q.y1 <= p.y0, (a.xlabel or a.ylabel, b.xlabel or b.ylabel)


def _assert_metre_axes(a):
    assert a.xlabel.startswith("easting (m") and a.ylabel.startswith("northing (m"), (a.xlabel, a.ylabel)
    assert "EPSG:32610" in a.xlabel
    assert a.offsets == ("", ""), a.offsets  # no 1e6 / +4.233e6 offset
    assert a.xticks and all(WHOLE_METRES.match(s) for s in a.xticks + a.yticks), (a.xticks, a.yticks)
    _apart(a.xboxes)


def _apart(boxes):
    """Neighbouring tick labels do not touch (at least 2 px between them)."""
    boxes = sorted(boxes, key=lambda b: b.x0)
    for p, q in zip(boxes, boxes[1:]):
        assert q.x0 - p.x1 >= 2.0, (p, q)


def _inputs(tmp_path):
    g = GRID
    yy, xx = np.meshgrid(g.y, g.x, indexing="ij")
    water = np.abs(xx - 629700.0 - 0.2 * (yy - 4233900.0)) < 120.0  # a slanted straight channel
    u = np.where(water, 0.2, np.nan)[None].repeat(2, 0)
    v = np.where(water, -0.6, np.nan)[None].repeat(2, 0)
    ds = xr.Dataset({"u": (("phase", "y", "x"), u), "v": (("phase", "y", "x"), v), "water": (("y", "x"), water.astype("u1")),
                     "phase_time": (("phase",), np.array(["2026-06-03T10:00", "2026-06-03T16:00"], "datetime64[ns]"))},
                    coords={**g.coords(), "phase": ["ebb1", "flood1"]}, attrs=g.to_attrs())
    path = tmp_path / "inputs.nc"
    ds.to_netcdf(path)
    return path, water


def test_fig1_flow_axes_are_whole_metres(tmp_path, caught):
    from tasks.solve.figures import flow_figure

    path, _ = _inputs(tmp_path)
    out = flow_figure(path, "ebb1", tmp_path / "fig1.png")
    assert out.stat().st_size > 0
    (fig,) = caught
    _assert_metre_axes(fig.axes[0])
    _no_overlap(fig.axes)


def test_fig3_bearing_panels_are_whole_metres(tmp_path, caught):
    from tasks.solve.figures import bearing_figure

    _, water = _inputs(tmp_path)
    g = GRID
    yy, xx = np.meshgrid(g.y, g.x, indexing="ij")
    centre = water & (np.abs(xx - 629700.0 - 0.2 * (yy - 4233900.0)) < 20.0)
    ds = xr.Dataset({"bearing": (("y", "x"), np.where(water & ~centre, 170.0, np.nan)),
                     "t_center": (("y", "x"), centre.astype("u1"))},
                    coords=g.coords(), attrs={**g.to_attrs(), "path_variant": "east", "tide_phase": "ebb1"})
    bearing_figure(ds, tmp_path / "fig3.png", zoom_center=(629700.0, 4233900.0))
    (fig,) = caught
    panels = [a for a in fig.axes if a.xlabel]  # the whole map and the zoom (not the colour bar)
    assert len(panels) == 2
    for a in panels:
        _assert_metre_axes(a)  # the zoom had "+4.233e6" over 200, 300, …
    _no_overlap(fig.axes)


def test_fig2_targets_panels_share_one_northing_axis(tmp_path, caught):
    from tasks.solve.figures import targets_figure

    _, water = _inputs(tmp_path)
    g = GRID
    pols = {}
    for k, name in enumerate(("east", "west")):
        ds = xr.Dataset({"avoid": (("y", "x"), (~water).astype("u1")), "t_shore": (("y", "x"), (~water).astype("u1")),
                         "t_center": (("y", "x"), (water & (np.arange(g.nx)[None, :] % 2 == k)).astype("u1"))},
                        coords=g.coords(), attrs=g.to_attrs())
        pols[name] = ds
    targets_figure(pols, tmp_path / "fig2.png")
    (fig,) = caught
    left, right = fig.axes
    _assert_metre_axes(left)
    assert right.xlabel.startswith("easting (m") and right.ylabel == "" and right.yticks == []  # shared on the left
    _apart(right.xboxes)
    _no_overlap(fig.axes)


def test_policy_plot_axes_are_whole_metres(tmp_path):
    """plot_policy (the per-policy PNG) draws on its own canvas: inspect it through matplotlib's
    object API the same way, by patching Figure.savefig."""
    from matplotlib.figure import Figure

    from tasks.solve.plot import plot_policy

    _, water = _inputs(tmp_path)
    g = GRID
    v = np.where(water, 50.0, np.inf)
    ds = xr.Dataset({"v_shore": (("y", "x"), np.where(water, 20.0, 0.0)), "v_center": (("y", "x"), v),
                     "bearing": (("y", "x"), np.where(water, 90.0, np.nan)), "avoid": (("y", "x"), (~water).astype("u1"))},
                    coords=g.coords(), attrs={**g.to_attrs(), "v_shore_threshold_s": 10.0, "v_center_threshold_s": 8.0})
    seen = []
    real = Figure.savefig

    def keep(self, *a, **kw):
        self.canvas.draw()
        seen.extend(_axis_state(ax) for ax in self.axes if ax.get_xlabel())
        return real(self, *a, **kw)

    mp = pytest.MonkeyPatch()
    mp.setattr(Figure, "savefig", keep)
    try:
        plot_policy(ds, tmp_path / "policy.png")
    finally:
        mp.undo()
    panels = [a for a in seen if a.xlabel.startswith("easting")]
    assert len(panels) == 2
    for a in panels:
        _assert_metre_axes(a)


def test_tide_plot_time_ticks_are_level_and_apart(tmp_path, caught):
    from tasks.ingest.tide_plot import plot_tide_phases

    t0 = np.datetime64("2026-06-03T07:00")  # 00:00 in Walnut Grove (PDT)
    names, phases = [], []
    for k in range(8):  # 8 phases of 6 h over two days
        a, b = t0 + np.timedelta64(6 * k, "h"), t0 + np.timedelta64(6 * (k + 1), "h")
        name = ("flood", "ebb")[k % 2] + str(k)
        names.append(name)
        phases.append({"name": name, "valid_from": f"{a}:00+00:00", "valid_to": f"{b}:00+00:00",
                       "time": f"{a + np.timedelta64(3, 'h')}:00+00:00"})
    st = t0 + np.arange(0, 48 * 60 + 1, 30).astype("timedelta64[m]")
    ds = xr.Dataset({"delta_max": (("phase",), np.full(8, 0.05)),
                     "tide_signal": (("signal_time",), np.sin(np.arange(len(st)) / 12.0))},
                    coords={"phase": names, "signal_time": st},
                    attrs={"timezone": "America/Los_Angeles", "tide_phases": json.dumps(phases), "phase_rule": "tide",
                           "tide_section": json.dumps({"name": "sacramento_upstream"})})
    out = plot_tide_phases([ds], tmp_path / "tides.png", a_center=0.6, b_center=0.1)
    assert out.stat().st_size > 0
    (fig,) = caught
    bottom = next(a for a in fig.axes if a.xlabel.startswith("local time"))
    assert bottom.xlabel == "local time (America/Los_Angeles)"
    assert len(bottom.xticks) >= 4 and set(bottom.rotation) == {0.0}
    _apart(bottom.xboxes)
    # hours as HH:MM, a day by name where it starts ("Thu 04 Jun"); nothing like "06-03 06"
    assert all(re.match(r"^(\d\d:\d\d|[A-Z][a-z]{2} \d\d [A-Z][a-z]{2})$", s) for s in bottom.xticks), bottom.xticks
    assert datetime.date(2026, 6, 4).strftime("%a %d %b") in bottom.xticks and "06:00" in bottom.xticks


def test_sweep_factors_carry_their_units(tmp_path, caught):
    from tasks.simulate.experiments import SWEEP
    from tasks.simulate.figures import sweep_figure

    pts = [SimpleNamespace(thresholds="paper", factor="baseline", value=None, success=1.0, motor_on=0.3,
                           bound_r_motor=np.nan, bound_c_motor=np.nan, bound_motor=np.nan)]
    for f, values in SWEEP.items():
        pts += [SimpleNamespace(thresholds="paper", factor=f, value=v, success=0.9, motor_on=0.35, bound_r_motor=np.nan,
                                bound_c_motor=np.nan, bound_motor=np.nan) for v in values[1:]]
    sweep_figure(pts, tmp_path / "sweep.png", title="sweep")
    (fig,) = caught
    labels = [a.xlabel for a in fig.axes if a.xlabel]
    assert "forecast error e (truth: friction flow, discharge × (1 + e))" in labels
    assert {"wind (m/s)", "GPS noise (m, 1σ)", "thrust (m/s)", "solve resolution (m)"} <= set(labels)
