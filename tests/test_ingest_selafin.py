"""A Telemac Selafin result read onto the solve grid (tasks/ingest/adapters/selafin.py): the
file is written by xarray-selafin's own writer on a triangulated mesh carrying a linear
velocity field, which linear interpolation on triangles reproduces exactly at every cell
centre; dry nodes (H = 0) leave the interpolation; without forecast.crs the reader says to set it."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

import xarray_selafin.xarray_backend  # noqa: F401  (the writer: Dataset.selafin.write)
from tasks.grid import Grid
from tasks.ingest.adapters import ForecastError, open_forecast
from tasks.ingest.adapters.selafin import is_selafin

X0, Y0 = 600000.0, 4200000.0
GRID = Grid("EPSG:32610", X0 + 20.0, Y0 + 20.0, 10.0, 10.0, 16, 10)   # inside the mesh


def write_slf(path, *, dry=None):
    """A 21 x 15 node mesh at 10 m spacing (two triangles per square), times 00:00 and 01:00
    UTC, U = 0.5 + 0.002 (x - X0), V = -0.1 + 0.001 (y - Y0) (m/s) times 1 and 2."""
    nx, ny = 21, 15
    xs, ys = np.meshgrid(X0 + 10.0 * np.arange(nx), Y0 + 10.0 * np.arange(ny))
    x, y = xs.ravel(), ys.ravel()
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    ikle = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]) + 1   # 1-based, as Telemac
    u1 = 0.5 + 0.002 * (x - X0)
    v1 = -0.1 + 0.001 * (y - Y0)
    h = np.full(x.size, 3.0)
    if dry is not None:
        h[dry(x, y)] = 0.0
    ds = xr.Dataset({"U": (("time", "node"), np.stack([u1, 2 * u1]).astype(np.float32)),
                     "V": (("time", "node"), np.stack([v1, 2 * v1]).astype(np.float32)),
                     "H": (("time", "node"), np.stack([h, h]).astype(np.float32))},
                    coords={"x": ("node", x - 0.0), "y": ("node", y), "time": np.array(
                        ["2026-06-03T00:00", "2026-06-03T01:00"], dtype="datetime64[ns]")})
    ds.attrs.update(ikle2=ikle, float_size=8,
                    variables={"U": ("VELOCITY U", "M/S"), "V": ("VELOCITY V", "M/S"), "H": ("WATER DEPTH", "M")})
    ds.selafin.write(str(path))
    return path


def test_a_selafin_result_lands_on_the_grid_exactly(tmp_path):
    path = write_slf(tmp_path / "r2d.slf")
    assert is_selafin(path)
    fc = open_forecast(path, grid=GRID, assume_crs="EPSG:32610")
    X, Y = np.meshgrid(GRID.x, GRID.y)
    assert fc.attrs["source_format"] == "selafin"
    np.testing.assert_allclose(fc["u"].values[1], 2 * (0.5 + 0.002 * (X - X0)), atol=1e-9)
    np.testing.assert_allclose(fc["v"].values[0], -0.1 + 0.001 * (Y - Y0), atol=1e-9)
    assert str(fc["time"].values[1]) == "2026-06-03T01:00:00.000000000"
    assert fc["u"].attrs["units"] == "M/S"


def test_dry_nodes_are_nan_and_the_crs_must_be_configured(tmp_path):
    """Nodes with H = 0 in the block 50..80 m x 50..80 m are dry: cells whose triangle has only
    dry nodes (centres strictly inside the block) are NaN; the others keep a value (the masked
    interpolation leaves dry nodes out, as for SCHISM's dry flags)."""
    def block(x, y):
        return (x - X0 >= 50) & (x - X0 <= 80) & (y - Y0 >= 50) & (y - Y0 <= 80)

    path = write_slf(tmp_path / "dry.slf", dry=block)
    fc = open_forecast(path, grid=GRID, assume_crs="EPSG:32610")
    X, Y = np.meshgrid(GRID.x, GRID.y)
    inside = (X - X0 > 50) & (X - X0 < 80) & (Y - Y0 > 50) & (Y - Y0 < 80)
    np.testing.assert_array_equal(~np.isfinite(fc["u"].values[0]), inside)
    with pytest.raises(ForecastError, match="forecast.crs"):
        open_forecast(path, grid=GRID)
