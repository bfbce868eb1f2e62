"""The daily run's writes and pictures at fine cells: one-phase chunks of the inputs file, the
policy picture's raster stride and colours, and the job's PNG drawn from memory."""

from __future__ import annotations

import netCDF4
import numpy as np
import xarray as xr
from matplotlib import colormaps
from matplotlib.colors import Normalize

from tasks.ingest.inputs import PHASE_CHUNK_CELLS, phase_chunks, write_inputs
from tasks.solve.plot import LAND_GREY, panel_rgb, raster_step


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
