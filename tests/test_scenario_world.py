"""The scenario layer's world (tasks/simulate/scenario.py): read from YAML with one-line refusals,
the wind the shore knows kept apart from the wind the drifters meet, and the experiments' threshold
rules fed the forecast side only (SPEC §9)."""

from __future__ import annotations

import pytest

from tasks.simulate.experiments import shore_push
from tasks.simulate.scenario import World, world_fields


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
