"""The simulator's imperfect world (tasks/simulate/sim.py, SimConfig's world fields; the scenario
layer sets them): each against a closed form on a hand-made field — inertia and thrust lag as
first-order responses to the thrust switching on, a constant compass error as a rotated track,
correlated GPS errors as an AR(1) series, gusts as extra leeway drift with the stated rms — and,
all of them off, the same run as before to the bit."""

from __future__ import annotations

import math
from datetime import timedelta

import numpy as np
import pytest

from tasks.simulate.sim import SimConfig, Simulation
from tests import hw_support as S
from tests.test_hw_sim import DX, QUIET, START, X0, Y0, _all_danger, _flow, _run

A = 0.6   # m/s, the policies' thrust


def _east_policy():
    return [S.pack_maps(_all_danger(90.0), x0=X0, y0=Y0, dx=DX, windows=[(START, START + timedelta(hours=2))])]


def _east_track(tmp_path, **world):
    r = _run(_flow(), _east_policy(), tmp_path, 0.05, drifters=1, **world)
    t = r.tracks
    return t["t_s"].to_numpy(), t["x"].to_numpy() - (X0 + 100), t["y"].to_numpy() - (Y0 + 100)


@pytest.mark.parametrize("field, tau", [("inertia_tau_s", 20.0), ("thrust_lag_s", 30.0)])
def test_a_first_order_response_to_the_thrust(tmp_path, field, tau):
    """Thrust east from the first fix (t = 2 s) in still water: with a time constant tau the speed
    is A (1 - exp(-(t - 2)/tau)), so the drifter lags the instant response by A tau (1 - exp(-T/tau))
    after T seconds of thrust."""
    t, x, y = _east_track(tmp_path, **{field: tau})
    _, x0, _ = _east_track(tmp_path / "instant")
    on = t - 2.0
    k = on > 0
    expect = A * (on[k] - tau * (1.0 - np.exp(-on[k] / tau)))
    assert np.max(np.abs(x[k] - expect)) < 0.05 * A * tau      # trapezoid steps of 2 s on tau of 20-30 s
    assert x0[-1] - x[-1] == pytest.approx(A * tau * (1 - math.exp(-on[-1] / tau)), rel=0.05)
    assert np.allclose(y, 0.0, atol=1e-9)


def test_a_constant_compass_error_rotates_the_track(tmp_path):
    t, x, y = _east_track(tmp_path, heading_error_deg=10.0)
    sim = Simulation(_flow(), _east_policy(), SimConfig(start=START, hours=0.05, drifters=1, release=(X0 + 100, Y0 + 100),
                                                        release_radius_m=0.0, heading_error_deg=10.0, **QUIET),
                     trusted_keys=[S.signing_key()], log_dir=tmp_path / "again")
    bias = float(sim.heading_bias[0])
    sim.close()
    assert bias != 0.0
    assert math.degrees(math.atan2(x[-1], y[-1])) == pytest.approx(90.0 + bias, abs=1e-6)
    assert math.hypot(x[-1], y[-1]) == pytest.approx(A * (t[-1] - 2.0), rel=1e-9)


def test_correlated_gps_errors_are_ar1_with_the_stated_rms(tmp_path):
    """Fix errors with time scale tau: lag-1 autocorrelation exp(-period/tau), rms as set."""
    tau, noise = 20.0, 5.0
    r = _run(_flow(), [], tmp_path, 0.5, drifters=20, gps_noise_m=noise, gps_correlation_s=tau,
             **{k: v for k, v in QUIET.items() if k != "gps_noise_m"})
    t = r.tracks.sort_values(["drifter", "t_s"])
    ex = (t["fix_x"] - t["x"]).to_numpy().reshape(20, -1)
    lag1 = np.mean([np.corrcoef(e[:-1], e[1:])[0, 1] for e in ex])
    assert lag1 == pytest.approx(math.exp(-2.0 / tau), abs=0.05)
    assert np.sqrt(np.mean(ex ** 2)) == pytest.approx(noise / math.sqrt(2.0), rel=0.15)


def test_gusts_add_leeway_drift_with_the_stated_rms(tmp_path):
    """Wind 5 m/s from the north with gusts of rms 2 m/s: the mean drift is the steady leeway, the
    spread of the drifters' southward displacement is leeway x the gusts' integral."""
    gust, tau, hours = 2.0, 60.0, 0.1   # 54 m south: inside the 400 m field
    r = _run(_flow(), [], tmp_path, hours, drifters=200, wind_speed_m_s=5.0, wind_from_deg=0.0,
             wind_gust_m_s=gust, wind_gust_tau_s=tau)
    t = r.tracks
    last = t[t.t_s == t.t_s.max()]
    T = hours * 3600
    dy = last["y"].to_numpy() - (Y0 + 100)
    assert np.mean(dy) == pytest.approx(-0.03 * 5.0 * T, rel=0.05)
    # Var of the integral of an OU process of variance g^2 over T: 2 g^2 tau (T - tau (1 - e^{-T/tau}))
    sd = 0.03 * math.sqrt(2 * gust ** 2 * tau * (T - tau * (1 - math.exp(-T / tau))))
    assert np.std(dy) == pytest.approx(sd, rel=0.2)


def test_with_the_world_off_the_run_is_the_same_to_the_bit(tmp_path):
    """The world's fields at their defaults draw nothing from the base run's random stream."""
    kw = dict(drifters=3, gps_noise_m=3.0, dropout=0.01, outlier=0.01, disturbance_m_s=0.02)
    a = _run(_flow(0.2, 0.1), _east_policy(), tmp_path / "a", 0.05, **kw).tracks
    b = _run(_flow(0.2, 0.1), _east_policy(), tmp_path / "b", 0.05, wind_gust_m_s=0.0, gps_correlation_s=0.0,
             thrust_lag_s=0.0, heading_error_deg=0.0, inertia_tau_s=0.0, **kw).tracks
    assert a.equals(b)
