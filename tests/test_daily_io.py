"""The daily run around the solver at fine cells: one-phase chunks of the inputs file, the policy
picture's raster stride and colours, and what a job hands on from memory for the checks and the
report (the same as the files read back)."""

from __future__ import annotations

import json
import threading

import netCDF4
import numpy as np
import xarray as xr
from matplotlib import colormaps
from matplotlib.colors import Normalize
from matplotlib.image import imread

from tasks.ingest.deviation import water_flow, window_deviation
from tasks.ingest.inputs import PHASE_CHUNK_CELLS, phase_chunks, write_inputs
from tasks.report import policy_rows
from tasks.solve.checks import check_jobs, check_run, policy_facts
from tasks.solve.plot import LAND_GREY, panel_rgb, plot_policy, raster_step
from tasks.solve.policy import write_policy
from tasks.solve.summary import policy_summary
from tests.test_solve_policy import _build, _inputs


def test_per_phase_fields_are_written_one_phase_a_chunk(tmp_path):
    rng = np.random.default_rng(0)
    u = rng.normal(size=(3, 7, 5))
    ds = xr.Dataset({"u": (("phase", "y", "x"), u), "water": (("y", "x"), np.ones((7, 5), np.uint8))},
                    coords={"phase": ["a", "b", "c"]})
    path = write_inputs(ds, tmp_path / "inputs.nc")
    with netCDF4.Dataset(path) as nc:
        assert nc["u"].chunking() == [1, 7, 5]
        assert np.array_equal(nc["u"][1], u[1])
    # a wide grid: whole rows, never more cells a chunk than the cap
    c = phase_chunks((12, 10_000, 3_000))
    assert c[0] == 1 and c[2] == 3_000 and c[1] * c[2] <= PHASE_CHUNK_CELLS and c[1] >= 1


def test_raster_step_keeps_a_cell_per_pixel():
    assert raster_step((1650, 900), (605.0, 420.0)) == 2     # the 2 m junction's panels
    assert raster_step((100, 80), (600.0, 400.0)) == 1       # coarser than the panel: every cell
    for shape, box in (((1650, 900), (605, 420)), ((5000, 300), (600, 400)), ((7, 9000), (10, 50))):
        k = raster_step(shape, box)
        assert -(-shape[0] // k) >= box[0] or k == 1
        assert -(-shape[1] // k) >= box[1] or k == 1


def test_panel_colours_and_stride():
    V = np.array([[0.0, 1.0, np.inf], [2.0, np.nan, 4.0], [np.inf, 3.0, 0.5]])
    land = np.array([[0, 0, 1], [0, 0, 0], [1, 0, 0]], bool)
    cmap, norm = colormaps["viridis"], Normalize(0.0, 4.0)
    rgb = panel_rgb(V, land, norm, cmap, 1)
    assert rgb.dtype == np.uint8 and rgb.shape == (3, 3, 3)
    assert (rgb[1, 1] == 255).all()                                   # NaN off land: white
    assert np.array_equal(rgb[0, 1], np.asarray(cmap(norm(1.0), bytes=True))[:3])
    grey = np.round(0.4 * 255 + 0.6 * 255 * LAND_GREY).astype(int)    # inf on land: white under grey
    assert np.abs(rgb[0, 2].astype(int) - grey).max() <= 1
    assert np.array_equal(panel_rgb(V, land, norm, cmap, 2), rgb[::2, ::2])


def test_job_facts_give_the_checks_and_rows_of_the_files(tmp_path):
    """What a job hands on from memory (``checks``, ``summary``) gives the same warnings and report
    row as the policy file read back (check_run, policy_rows), and a cached job is read."""
    grid, _, _, t_shore, t_center, land, phase, _ = _inputs()
    ds = _build()
    path = str(write_policy(ds, tmp_path / "policy.nc"))
    dims = ("y", "x")
    masks = xr.Dataset({"water": (dims, (~land).astype(np.uint8)), "t_shore_west": (dims, t_shore.astype(np.uint8)),
                        "t_center_west": (dims, t_center.astype(np.uint8)), "avoid_west": (dims, land.astype(np.uint8))},
                       coords=grid.coords())
    masks.to_netcdf(tmp_path / "inputs.nc")
    job = json.loads(json.dumps({"path": path, "phase": "flood", "variant": "west", "cached": False, "seconds": 1.0,
                                 "checks": policy_facts(ds), "summary": policy_summary(ds)}))   # as Prefect hands it on
    kw = dict(max_unreachable_share=0.0, max_danger_share=0.0)   # every doubt is a line
    want = check_run(tmp_path / "inputs.nc", [path], ["west"], **kw)
    assert want and check_jobs(tmp_path / "inputs.nc", [job], ["west"], **kw) == want
    cached = {k: job[k] for k in ("path", "phase", "variant", "cached", "seconds")}
    assert check_jobs(tmp_path / "inputs.nc", [cached], ["west"], **kw) == want
    phases = [{"name": "flood", "valid_from": phase.valid_from.isoformat(), "valid_to": phase.valid_to.isoformat()}]
    (row,) = policy_rows([job], phases)
    assert row == policy_rows([cached], phases)[0] and "checks" not in row and "summary" not in row


def _awkward_floats(rng, shape):
    """Mostly zeros and inf (as land and unreached cells), NaN, -0.0, a subnormal and noise."""
    a = rng.normal(size=shape) * 300.0
    a[rng.random(shape) < 0.6] = 0.0
    a.flat[:5] = [np.inf, np.nan, -0.0, 5e-324, -np.inf]
    return a


def test_policy_and_inputs_files_hold_the_values_bit_for_bit(tmp_path):
    """The writers' compression (zlib level 1) stores every float and mask value as it was
    computed: the file's raw values, read by netCDF4 itself, have the same bytes."""
    rng = np.random.default_rng(3)
    dims = ("y", "x")
    maps = {n: _awkward_floats(rng, (9, 7)) for n in ("v_shore", "v_center", "bearing")}
    masks = {n: (rng.random((9, 7)) < 0.3).astype(np.uint8) for n in ("t_shore", "t_center", "avoid")}
    pol = xr.Dataset({n: (dims, a) for n, a in {**maps, **masks}.items()},
                     coords={"y": np.arange(9.0), "x": np.arange(7.0)}, attrs={"solver_version": "test"})
    flow = _awkward_floats(rng, (3, 9, 7))
    inp = xr.Dataset({"u": (("phase", "y", "x"), flow), "water": (dims, masks["avoid"])},
                     coords={"phase": ["a", "b", "c"], "y": np.arange(9.0), "x": np.arange(7.0)})
    for path, want in ((write_policy(pol, tmp_path / "p.nc"), {**maps, **masks}),
                       (write_inputs(inp, tmp_path / "i.nc"), {"u": flow, "water": masks["avoid"]})):
        with netCDF4.Dataset(path) as nc:
            nc.set_auto_maskandscale(False)
            for name, a in want.items():
                got = np.asarray(nc[name][...])
                assert got.dtype == a.dtype and got.tobytes() == a.tobytes(), name
                assert nc[name].filters()["zlib"], name


def _picture_policy(shift: float, ny: int = 12, nx: int = 30) -> xr.Dataset:
    """A small policy to draw (wider than tall: a low figure): V maps rising from a bank,
    unreached (inf) and land cells, bearings."""
    yy, xx = np.mgrid[0:ny, 0:nx].astype(float)
    land = xx < 3 + shift
    v_shore = np.where(land, 0.0, 40.0 * (xx - 3) + 5.0 * yy * shift)
    v_center = np.where(yy > ny - 6 - shift, np.inf, 2.0 * np.abs(xx - nx / 2) + yy * (1 + shift))
    bearing = np.where(np.isfinite(v_center) & ~land, (45.0 * shift + 10.0 * yy) % 360.0, np.nan)
    dims = ("y", "x")
    return xr.Dataset({"v_shore": (dims, v_shore), "v_center": (dims, v_center), "bearing": (dims, bearing),
                       "avoid": (dims, land.astype(np.uint8))},
                      coords={"y": 4_232_301.0 + 2.0 * np.arange(ny), "x": 628_901.0 + 2.0 * np.arange(nx)},
                      attrs={"title": f"policy {shift}", "grid_crs": "EPSG:32610",
                             "v_shore_threshold_s": 300.0 if shift else 1e9, "v_center_threshold_s": 8.0 + shift})


def test_policy_plot_on_a_thread_s_last_figure_has_the_pixels_of_a_new_one(tmp_path):
    """plot_policy draws a thread's next policy on the same grid on its last figure: the same
    pixels as that policy drawn on a new figure (another thread's first), whatever the policy
    before it drew (a contour the next has not, other colour scales, arrows and titles)."""
    a, b = _picture_policy(0.0), _picture_policy(2.0)

    def in_new_thread(ds, path):
        t = threading.Thread(target=plot_policy, args=(ds, path))
        t.start()
        t.join()

    plot_policy(b, tmp_path / "first.png")          # b has a V_shore contour, a has none
    plot_policy(a, tmp_path / "reused.png")
    in_new_thread(a, tmp_path / "new.png")
    assert np.array_equal(imread(tmp_path / "reused.png"), imread(tmp_path / "new.png"))
    other = _picture_policy(1.0, ny=10, nx=30)          # another grid: a figure of its own
    plot_policy(other, tmp_path / "other.png")
    in_new_thread(other, tmp_path / "other_new.png")
    assert np.array_equal(imread(tmp_path / "other.png"), imread(tmp_path / "other_new.png"))


def _panel_rgb_cell_by_cell(V, avoid, norm, cmap, step):
    """The panel's colours as drawn before the table (the oracle): each finite cell coloured by
    the colormap, white elsewhere, land blended in float."""
    V = V[::step, ::step]
    land = avoid[::step, ::step]
    fin = np.isfinite(V)
    rgb = np.full(V.shape + (3,), 255, dtype=np.uint8)
    rgb[fin] = cmap(norm(V[fin]), bytes=True)[:, :3]
    rgb[land] = (0.4 * rgb[land] + 0.6 * 255 * LAND_GREY + 0.5).astype(np.uint8)
    return rgb


def test_panel_table_colours_every_cell_as_the_colormap():
    """panel_rgb's table gives the bytes of colouring cell by cell: the map's own scale, a flat
    map (vmin = vmax) and values past vmax (the colormap's last colour, its default "over")."""
    rng = np.random.default_rng(5)
    V = _awkward_floats(rng, (61, 47))
    V[rng.random(V.shape) < 0.2] = np.inf
    land = rng.random(V.shape) < 0.5
    fin = V[np.isfinite(V)]
    lo, hi = fin.min(), fin.max()
    for name in ("viridis", "magma"):
        cmap = colormaps[name]
        for norm in (Normalize(lo, hi), Normalize(0.0, 0.0), Normalize(lo, lo + (hi - lo) / 256)):
            for step in (1, 3):
                got = panel_rgb(V, land, norm, cmap, step)
                want = _panel_rgb_cell_by_cell(V, land, norm, cmap, step)
                assert got.dtype == np.uint8 and np.array_equal(got, want), (name, norm.vmin, norm.vmax, step)


def test_window_deviation_from_the_gathered_water_flow_is_the_same():
    """The tide rule gathers the water's flow once (water_flow) for all its candidates: δ of a
    window is the same bit for bit as from the whole grid's flow."""
    rng = np.random.default_rng(7)
    t = np.arange(9) * 3600.0
    u, v = rng.normal(size=(2, 9, 13, 11))
    water = rng.random((13, 11)) < 0.4
    at = water_flow(u, v, water)
    for rep, wins in ((5000.0, [(3600.0, 3 * 3600.0)]), (7200.0, [(0.0, 1800.0), (5 * 3600.0, 8 * 3600.0)])):
        a = window_deviation(t, u, v, water, rep, wins)
        b = window_deviation(t, u, v, water, rep, wins, at_water=at)
        assert a.field.tobytes() == b.field.tobytes() and (a.max_m_s, a.p95_m_s) == (b.max_m_s, b.p95_m_s)
