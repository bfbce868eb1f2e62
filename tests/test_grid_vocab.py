"""The shared vocabulary: grid georeference and orientation, tide phases, policy parameters."""

from datetime import datetime, timezone

import numpy as np
import pytest
from rasterio.transform import rowcol

from tasks.grid import Grid
from tasks.vocab import PolicyParams, TidePhase


def test_from_bounds_snaps_origin_and_covers_bounds():
    g = Grid.from_bounds((629203.0, 4231507.0, 630299.0, 4235501.0), 10.0, "epsg:32610")
    assert (g.x0, g.y0) == (629200.0, 4231500.0)
    xmin, ymin, xmax, ymax = g.bounds
    assert xmax >= 630299.0 and ymax >= 4235501.0 and xmax - 630299.0 < 10 and ymax - 4235501.0 < 10
    assert g.crs == "EPSG:32610" and g.epsg == 32610 and g.shape == (g.ny, g.nx)


def test_orientation_flip_is_the_north_up_transform():
    g = Grid("EPSG:32610", 1000.0, 2000.0, 10.0, 5.0, nx=4, ny=3)
    a = np.arange(12).reshape(3, 4)  # solver array, row iy = 0 is the south row
    r = g.to_raster(a)
    assert np.array_equal(g.from_raster(r), a)
    # the centre of solver cell (iy=0, ix=2) lies in raster row ny-1 of the transform
    x, y = g.x[2], g.y[0]
    row, col = rowcol(g.transform, x, y)
    assert (row, col) == (2, 2) and r[row, col] == a[0, 2]
    assert g.index_of(x, y) == (0, 2)
    with pytest.raises(ValueError, match="outside"):
        g.index_of(999.0, 2001.0)


def test_attrs_round_trip_and_errors():
    g = Grid("EPSG:32610", 1.0, 2.0, 3.0, 3.0, 5, 6)
    assert Grid.from_attrs(g.to_attrs()) == g
    with pytest.raises(ValueError, match="grid_nx"):
        Grid.from_attrs({k: v for k, v in g.to_attrs().items() if k != "grid_nx"})
    with pytest.raises(ValueError, match="spacing"):
        Grid("EPSG:32610", 0, 0, 0.0, 1.0, 1, 1)
    with pytest.raises(ValueError, match="EPSG"):
        Grid("UTM10", 0, 0, 1.0, 1.0, 1, 1)
    with pytest.raises(ValueError, match="does not match"):
        g.to_raster(np.zeros((2, 2)))


def test_bbox_lonlat_contains_walnut_grove():
    g = Grid.from_bounds((629200.0, 4231500.0, 630300.0, 4235500.0), 10.0, "EPSG:32610")
    lon0, lat0, lon1, lat1 = g.bbox_lonlat()
    assert lon0 < -121.52 < lon1 and lat0 < 38.24 < lat1


def test_tide_phase_is_utc_and_inside_its_window():
    p = TidePhase("p00", "2026-06-03T10:00:00-07:00", "2026-06-03T07:00:00-07:00", "2026-06-03T13:00:00-07:00")
    assert p.time == datetime(2026, 6, 3, 17, tzinfo=timezone.utc)
    assert TidePhase.from_dict(p.to_dict()) == p
    with pytest.raises(ValueError, match="outside its validity window"):
        TidePhase("p", "2026-06-03T14:00:00Z", "2026-06-03T07:00:00Z", "2026-06-03T13:00:00Z")
    with pytest.raises(ValueError, match="timezone"):
        TidePhase("p", "2026-06-03T10:00:00", "2026-06-03T07:00:00Z", "2026-06-03T13:00:00Z")


def test_policy_params_validate():
    assert PolicyParams().v_shore_threshold_s == 300.0 and PolicyParams().v_center_threshold_s == 8.0
    with pytest.raises(ValueError, match="b_center"):
        PolicyParams(a_center=0.5, b_center=0.5)
    with pytest.raises(ValueError, match="horizon_shore_s"):
        PolicyParams(horizon_shore_s=0)


def test_atomic_output_is_all_or_nothing_and_readable_by_others(tmp_path):
    import os
    import stat

    from catalog.atomic import atomic_output, current_umask

    target = tmp_path / "product.txt"
    with pytest.raises(RuntimeError):
        with atomic_output(target) as tmp:
            open(tmp, "w").write("half")
            raise RuntimeError("crash while writing")
    assert not target.exists() and os.listdir(tmp_path) == []
    with atomic_output(target) as tmp:
        open(tmp, "w").write("whole")
        assert not target.exists()
    assert target.read_text() == "whole" and os.listdir(tmp_path) == ["product.txt"]
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~current_umask()
