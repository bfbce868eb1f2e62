"""The flags of ``driftnav hydro run`` reach the model they name (checked on the built model,
against the synthetic discharge and the configured tide, without running it), the cache key
follows every input, and the ``hydro`` config section is validated key by key."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tasks.ingest.hydro import forcing
from tasks.ingest.hydro.run import build_model, cache_key, parse_wind, run_settings, wind_vector
from tasks.ingest.hydro.settings import parse_hydro
from tasks.ingest.region import RegionConfig, default_region_path
from tasks.ingest.synthetic import discharge

T = 1_780_500_000.0


def test_flags_reach_the_boundaries_the_friction_and_the_wind():
    cfg = RegionConfig.load(default_region_path())
    base = run_settings(cfg, mesh_m=120.0)
    moved = run_settings(cfg, mesh_m=120.0, tide_lag_min=30.0, discharge_scale=1.5, friction=0.04,
                         wind=parse_wind("6@270"))
    dom, dp = build_model(cfg, moved, T)
    bmap = dom.boundary_map
    up = bmap["sacramento_upstream"]
    assert isinstance(up, forcing.DischargeBoundary)
    for t in (T, T + 4000.0, T + 9000.0):  # after the spin-up's ramp
        assert up.q_of_t(t) == pytest.approx(1.5 * float(discharge(cfg.synthetic, [t - 1800.0])[0]))
        for name in ("sacramento_downstream", "georgiana_slough"):
            assert bmap[name].stage_of_t(t) == pytest.approx(cfg.hydro.stage(t - 1800.0))
    assert bmap["georgiana_slough"].length == dict(cfg.hydro.continuation_m)["georgiana_slough"]
    assert np.allclose(dom.quantities["friction"].centroid_values, 0.04)
    winds = [op for op in dom.fractional_step_operators if isinstance(op, forcing.WindStress)]
    assert len(winds) == 1
    tau = forcing.RHO_AIR * (0.8 + 0.065 * 6.0) * 1e-3 * 6.0 ** 2  # Wu (1982), from the west: toward +x
    assert winds[0].ax * forcing.RHO_WATER == pytest.approx(tau) and abs(winds[0].ay) < 1e-12
    assert base != moved and cache_key(cfg, "2026-06-03", base) != cache_key(cfg, "2026-06-03", moved)
    assert cache_key(cfg, "2026-06-03", base) == cache_key(cfg, "2026-06-03", dict(base))
    assert cache_key(cfg, "2026-06-03", base) != cache_key(cfg, "2026-06-04", base)


def test_wind_is_a_compass_bearing_it_blows_from():
    e, n = wind_vector(5.0, 0.0)  # from the north: toward the south
    assert e == pytest.approx(0.0, abs=1e-12) and n == pytest.approx(-5.0)
    e, n = wind_vector(5.0, 45.0)
    assert e == pytest.approx(-5 / math.sqrt(2)) and n == pytest.approx(-5 / math.sqrt(2))
    assert parse_wind("3@-90") == (3.0, 270.0) and parse_wind(None) is None
    for bad in ("3", "x@1", "-1@0", "nan@0"):
        with pytest.raises(ValueError, match="--wind"):
            parse_wind(bad)


def test_hydro_section_errors_name_the_key():
    cfg = RegionConfig.load(default_region_path())
    with pytest.raises(ValueError, match="--friction"):
        run_settings(cfg, friction=0.0)
    with pytest.raises(ValueError, match="--discharge-scale"):
        run_settings(cfg, discharge_scale=-1.0)
    with pytest.raises(ValueError, match="has no 'hydro' section"):
        run_settings(dataclasses.replace(cfg, hydro=None))
    good = {"reaches": {"default": {"thalweg_depth_m": 5, "half_width_m": 20}}}
    assert parse_hydro(good).reaches[0].bank_depth_m == 1.0
    for patch, key in (({"mesh_m": 0}, "hydro.mesh_m"), ({"bogus": 1}, "unknown key 'bogus'"),
                       ({"reaches": {}}, "include 'default'"),
                       ({"tide": {"k1": {}}}, "hydro.tide"),
                       ({"reaches": {"default": {"thalweg_depth_m": 5, "half_width_m": 20},
                                     "x": {"thalweg_depth_m": 5, "half_width_m": 20}}}, "hydro.reaches.x.polygon"),
                       ({"continuation_m": {"a": -1}}, "hydro.continuation_m.a")):
        with pytest.raises(ValueError, match=key):
            parse_hydro({**good, **patch})
