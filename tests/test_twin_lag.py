"""A tide timing error without a second model run (tasks/simulate/twin.py ``lagged_copy``): the
region's hydro run with its tide 30 min late, against the run without a lag whose clock is moved
30 min. Independent truth: the lagged run itself (ANUGA, coarse mesh, short day)."""

from __future__ import annotations

import netCDF4
import numpy as np
import pytest

from tasks.ingest.hydro.run import run_region
from tasks.ingest.region import RegionConfig, default_region_path
from tasks.simulate.twin import lagged_copy

LAG_MIN = 30.0


def frames(path):
    with netCDF4.Dataset(path) as ds:
        t = float(ds.getncattr("starttime")) + np.asarray(ds["time"][:], dtype=np.float64)
        return t, np.asarray(ds["xmomentum"][:]), np.asarray(ds["ymomentum"][:]), np.asarray(ds["stage"][:])


def test_a_moved_clock_is_the_lagged_run(tmp_path):
    region = RegionConfig.load(default_region_path())
    # 1.5 h past the 1 h spin-up: the frames compared (1:00-1:30 past the start, every 10 min) are
    # the earliest past the ramp's transient, where the two runs differ most
    kw = dict(mesh_m=80.0, hours=1.5, wind=None)
    plain = run_region(region, "2026-06-03", out_dir=tmp_path, tide_lag_min=0.0, **kw)["path"]
    late = run_region(region, "2026-06-03", out_dir=tmp_path, tide_lag_min=LAG_MIN, **kw)["path"]
    moved = lagged_copy(plain, LAG_MIN, tmp_path / "moved.sww")
    tl, ul, vl, sl = frames(late)
    tm, um, vm, sm = frames(moved)
    tp = frames(plain)[0]
    np.testing.assert_allclose(tm, tp + 60.0 * LAG_MIN)     # the clock moved, nothing else
    compared = 0
    for k, t in enumerate(tl):
        j = np.flatnonzero(np.abs(tm - t) < 1.0)
        if not len(j) or t < tl[0] + 3600.0:                  # past the first hour (the spin-up's transient)
            continue
        j = j[0]
        scale = np.sqrt(np.mean(ul[k] ** 2 + vl[k] ** 2))
        assert scale > 0.1                                     # the river moves (m²/s)
        assert np.sqrt(np.mean((um[j] - ul[k]) ** 2 + (vm[j] - vl[k]) ** 2)) < 0.01 * scale
        assert np.abs(sm[j] - sl[k]).max() < 0.005             # stage, m
        compared += 1
    assert compared >= 3


def test_only_a_hydro_run_is_moved(tmp_path):
    f = tmp_path / "x.nc"
    with netCDF4.Dataset(f, "w") as ds:
        ds.createDimension("t", 1)
        ds.createVariable("u", "f4", ("t",))
    with pytest.raises(ValueError, match="not an ANUGA .sww"):
        lagged_copy(f, 30.0, tmp_path / "y.sww")
    assert not (tmp_path / "y.sww").exists()
