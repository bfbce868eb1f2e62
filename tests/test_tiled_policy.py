"""Stored tiled maps read back on a bounding box (tasks/solve/tiled_policy.py), no solve: the
cores hold an analytic field, so the box's values are known cell by cell."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tasks.grid import Grid
from tasks.solve.tiled_policy import read_tiled_bbox, write_core
from tasks.solve.tiles import plan_tiles


def field(x, y):
    return (x - 1000.0) + 2.0 * (y - 2000.0)  # s, any function of the cell centre will do


def test_bbox_mosaic_of_the_tiles_it_meets(tmp_path):
    grid = Grid("EPSG:32610", 1000.0, 2000.0, 5.0, 4.0, 70, 50)
    # tiles (ty, tx) of 32 cells: keep (0, 0), (0, 1), (1, 0); (1, 1) and column 2 are left out
    index = plan_tiles(grid, lambda g: g.x0 < 1300.0 and (g.y0 < 2100.0 or g.x0 < 1100.0), tile=32, halo=8,
                       keep=0)
    assert set(index.tiles) == {"t0000_0000", "t0000_0001", "t0001_0000"}
    base = tmp_path / "west" / "p0"
    for tid, t in index.tiles.items():
        cy0, cy1, cx0, cx1 = t.core
        X, Y = np.meshgrid(grid.x[cx0:cx1], grid.y[cy0:cy1])
        write_core(index, tid, "v_center", field(X, Y), base / "v_center" / f"tile_{tid}.nc", {})
    (base / "policy.json").write_text(json.dumps({"grid": grid.to_attrs(), "tiles": sorted(index.tiles),
                                                  "cores": {i: list(t.core) for i, t in index.tiles.items()}}))
    box = (1100.0, 2050.0, 1250.0, 2180.0)  # crosses all four tiles' cores
    V = read_tiled_bbox(tmp_path, "west", "p0", "v_center", box)
    x, y = V["x"].values, V["y"].values
    assert x.min() >= box[0] and x.max() <= box[2] and y.min() >= box[1] and y.max() <= box[3]
    assert x.min() - grid.dx < box[0] and y.max() + grid.dy > box[3]  # no centre inside is missed
    X, Y = np.meshgrid(x, y)
    left_out = (X > grid.x0 + 32 * grid.dx) & (Y > grid.y0 + 32 * grid.dy)
    assert left_out.any() and np.isinf(V.values[left_out]).all()
    np.testing.assert_allclose(V.values[~left_out], field(X, Y)[~left_out], rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="holds no cell centre"):
        read_tiled_bbox(tmp_path, "west", "p0", "v_center", (0.0, 0.0, 10.0, 10.0))
    with pytest.raises(ValueError, match="policy.json missing"):
        read_tiled_bbox(tmp_path, "east", "p0", "v_center", box)
