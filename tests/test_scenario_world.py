"""The scenario layer's world (tasks/simulate/scenario.py): read from YAML with one-line refusals,
the wind the shore knows kept apart from the wind the drifters meet, the experiments' threshold
rules fed the forecast side only (SPEC §9), and the hydro model as the default truth (run once
per region, day and settings, cached)."""

from __future__ import annotations

import numpy as np
import pytest

from tasks.ingest.region import RegionConfig, default_region_path
from tasks.ingest.stage import obtain_forecast
from tasks.simulate import experiments as X
from tasks.simulate.experiments import shore_push
from tasks.simulate.scenario import World, hydro_minutes, hydro_settings, world_fields
from tasks.simulate.sim import load_flow

DATE = "2026-06-03"


def test_a_scenario_file_sets_the_world(tmp_path):
    f = tmp_path / "world.yaml"
    f.write_text("scenario:\n  truth: forecast\n  wind_m_s: 3\n  wind_from_deg: 270\n"
                 "  wind_forecast_m_s: 2\n  wind_forecast_from_deg: 250\n  gps_noise_m: 8\n  inertia_tau_s: 20\n")
    w = World.load(f)
    assert (w.wind_m_s, w.wind_from_deg, w.gps_noise_m, w.inertia_tau_s) == (3, 270, 8, 20)
    assert w.sim_fields()["gps_noise_m"] == 8 and w.sim_fields()["inertia_tau_s"] == 20
    assert World.load(tmp_path / "world.yaml") == World.from_mapping(
        {"truth": "forecast", "wind_m_s": 3, "wind_from_deg": 270, "wind_forecast_m_s": 2,
         "wind_forecast_from_deg": 250, "gps_noise_m": 8, "inertia_tau_s": 20})


@pytest.mark.parametrize("text, words", [
    ("scenario:\n  wnd_m_s: 3\n", ["unknown key", "wnd_m_s"]),
    ("scenario:\n  gps_noise_m: -1\n", ["gps_noise_m", ">= 0"]),
    ("- a\n- list\n", ["mapping"]),
    ("scenario:\n  hydro: 3\n", ["hydro", "mapping"]),
    ("scenario:\n  truth: hydro\n  hydro: {mesh: 40}\n", ["unknown hydro setting", "mesh", "mesh_m"]),
])
def test_a_bad_scenario_is_refused_in_one_line(tmp_path, text, words):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ValueError) as e:
        World.load(f)
    msg = str(e.value)
    assert "\n" not in msg and all(w in msg for w in words)


def test_the_wind_error_is_truth_minus_forecast():
    w = World(wind_m_s=3.0, wind_forecast_m_s=2.0, wind_forecast_from_deg=250.0)
    assert w.wind_error(3.0, 270.0) == (1.0, 20.0)
    assert w.wind_error(3.0, 10.0) == (1.0, 120.0)
    assert World(wind_forecast_from_deg=350.0).wind_error(0.0, 10.0) == (0.0, 20.0)   # across north
    assert World().wind_error(5.0, 123.0) == (0.0, 0.0)                                 # a perfect forecast
    assert world_fields(w, truth_name="hydro", forecast_name="synthetic", wind_m_s=3.0, wind_from_deg=270.0) \
        == "truth=hydro forecast=synthetic wind_error=1@20"


def test_threshold_rules_see_the_forecast_wind_not_the_true_one():
    """A calm forecast plans with no push however hard the true wind blows; with a perfect
    forecast the push is leeway x the true wind."""
    assert shore_push(World(wind_forecast_m_s=0.0), 7.0, 270.0) == 0.0
    assert shore_push(World(), 7.0, 270.0) == pytest.approx(0.03 * 7.0)
    assert shore_push(World(leeway=0.05, wind_forecast_m_s=2.0), 7.0, 270.0) == pytest.approx(0.1)


def test_the_truth_is_hydro_by_default(tmp_path):
    """No scenario key names the truth: the drifters meet the hydro model, not the forecast."""
    f = tmp_path / "world.yaml"
    f.write_text("scenario:\n  wind_m_s: 3\n  wind_from_deg: 270\n")
    assert World().truth == "hydro" and World.load(f).truth == "hydro"
    assert World.from_mapping({"truth": "forecast"}).truth == "forecast"


def test_the_hydro_truth_takes_the_true_wind_with_its_direction():
    """The water feels the wind the drifters meet; a speed without a direction is one line."""
    assert hydro_settings(World(wind_m_s=3.0, wind_from_deg=270.0))["wind"] == (3.0, 270.0)
    assert hydro_settings(World(wind_m_s=3.0, hydro={"wind": "1@90"}))["wind"] == (1.0, 90.0)
    assert "wind" not in hydro_settings(World())
    with pytest.raises(ValueError) as e:
        hydro_settings(World(wind_m_s=3.0))
    assert "\n" not in str(e.value) and "wind_from_deg" in str(e.value)


def test_the_hydro_cost_estimate_brackets_the_measured_days():
    """docs/benchmarks.md ("Hydro model", model v2): a 28-hour day run whole costs 839 CPU-s at 20 m
    (two threads, quiet machine; 989 under load) and 42.4 CPU-s at 80 m (one thread)."""
    assert 12.5 <= hydro_minutes({"mesh_m": 20.0, "hours": 28.0}, 3600.0) <= 16.5   # 839 CPU-s = 14.0 min
    assert 0.6 <= hydro_minutes({"mesh_m": 80.0, "hours": 28.0}, 3600.0) <= 0.8     # 42.4 CPU-s = 0.71 min
    assert hydro_minutes({"mesh_m": 20.0, "hours": 13.5}, 3600.0) == pytest.approx(
        hydro_minutes({"mesh_m": 20.0, "hours": 28.0}, 3600.0) / 2)   # model hours 14.5 of 29


def test_the_hydro_truth_runs_once_says_so_and_differs_from_the_forecast(tmp_path):
    """An experiment's truth with the default world settings on a coarse mesh and a short day:
    the first setup runs the model and says so in one line, the second finds it in the cache
    (same file, silent); what the drifters meet is not the forecast the shore plans with."""
    region = RegionConfig.load(default_region_path())
    world = World(hydro={"mesh_m": 80.0, "hours": 0.5})
    said: list[str] = []
    flow, name = X.truth_of(world, region, DATE, tmp_path, echo=said.append)
    assert name == "hydro" and len(said) == 1
    assert said[0].startswith(f"running the hydro truth for walnut_grove {DATE} at 80 m, ~")
    assert said[0].endswith(" min, cached for later runs")
    runs = sorted((tmp_path / "hydro").rglob("*.sww"))
    assert len(runs) == 1
    mtime = runs[0].stat().st_mtime_ns
    again, _ = X.truth_of(world, region, DATE, tmp_path, echo=said.append)
    assert len(said) == 1 and sorted((tmp_path / "hydro").rglob("*.sww")) == runs
    assert runs[0].stat().st_mtime_ns == mtime
    np.testing.assert_array_equal(again.u, flow.u)
    fc = load_flow(obtain_forecast(str(default_region_path()), DATE, None, str(tmp_path / "cache"))["path"], region=region)
    t = float(flow.times_s[-1])   # the run's end, past the spin-up
    xs, ys = np.meshgrid(fc.x0 + fc.dx * (np.arange(fc.shape[1]) + 0.5), fc.y0 + fc.dy * (np.arange(fc.shape[0]) + 0.5))
    both = fc.water & flow.water
    ut, vt = flow.velocity(xs[both], ys[both], t)
    uf, vf = fc.velocity(xs[both], ys[both], t)
    assert np.isfinite(ut).all() and np.hypot(ut, vt).max() > 0.05       # the model's water moves
    assert np.sqrt(np.mean((ut - uf) ** 2 + (vt - vf) ** 2)) > 0.01       # and not as the forecast says
