"""Passive velocities: exact on a noiseless track, actuated fixes and the guard time stripped,
segments split at gaps and failed fixes, error estimates calibrated against Monte Carlo truth."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from tasks.assimilate.passive import PassiveSettings, passive_velocities, superobs


def frame(x, y, *, t=None, mode="drift", flag=1, drifter="fsn-01", boot="b" * 32, hdop=0.9):
    n = len(x)
    t = 2.0 * np.arange(n) if t is None else np.asarray(t, float)
    return pd.DataFrame({
        "drifter": drifter, "boot_id": boot, "seq": np.arange(n, dtype=np.int64),
        "time": pd.Timestamp("2026-06-03T17:00:00Z") + pd.to_timedelta(t, unit="s"),
        "x": np.asarray(x, float), "y": np.asarray(y, float), "lon": -121.5, "lat": 38.2,
        "mode": np.broadcast_to(np.asarray(mode, dtype=object), (n,)).copy(), "hdop": np.full(n, hdop, dtype=np.float32),
        "region": "r", "mission": None, "qc_flag": np.broadcast_to(np.asarray(flag, dtype=np.uint8), (n,)).copy(),
    })


def test_constant_velocity_track_gives_exact_velocities_at_mid_times():
    t = 2.0 * np.arange(50)
    f = frame(629000 + 0.3 * t, 4233000 - 0.7 * t)
    pv = passive_velocities(f)
    v = pv.velocities
    assert len(v) == 50 - 3  # m fixes -> m - 1 smoothed points -> m - 3 centred differences
    np.testing.assert_allclose(v["u"], 0.3, atol=1e-9)
    np.testing.assert_allclose(v["v"], -0.7, atol=1e-9)
    t_mid = (v["time"] - pd.Timestamp("2026-06-03T17:00:00Z")).dt.total_seconds().to_numpy()
    np.testing.assert_allclose(t_mid, 2.0 * np.arange(1, 48) + 1.0)  # mid time of fixes j, j+1
    np.testing.assert_allclose(v["x"], 629000 + 0.3 * t_mid, atol=1e-6)


def test_actuated_failsafe_guard_gaps_and_failed_fixes_split_segments():
    n = 120
    t = 2.0 * np.arange(n)
    mode = np.array(["drift"] * n, dtype=object)
    mode[30:40] = "actuate"
    mode[70:72] = "failsafe"
    flag = np.ones(n, dtype=np.uint8)
    flag[100] = 4
    t[90:] += 20.0  # a 22 s gap before fix 90
    f = frame(629000 + 0.5 * t, 4233000 + 0 * t, t=t, mode=mode, flag=flag)
    pv = passive_velocities(f, settings=PassiveSettings(guard_s=10.0))
    r = pv.report
    assert r["actuated"] == 10 and r["failsafe"] == 2 and r["qc"] == 1
    assert r["guard"] == 5 + 5  # 10 s after the motors stop = 5 fixes, after each non-drift run
    seg = pv.segments
    # [0,30) [45,70) [77,90) [90,100) [101,120)
    assert seg["n_fixes"].tolist() == [30, 25, 13, 10, 19]
    assert pv.velocities.groupby("segment").size().tolist() == [27, 22, 10, 7, 16]
    np.testing.assert_allclose(pv.velocities["u"], 0.5, atol=1e-9)


def test_only_actuated_track_and_single_fix_give_no_velocity_with_a_reason():
    only = frame(np.arange(40.0), np.zeros(40), mode="actuate", drifter="fsn-02")
    single = frame([629000.0], [4233000.0], drifter="fsn-03")
    pv = passive_velocities(pd.concat([only, single], ignore_index=True))
    assert len(pv.velocities) == 0
    assert pv.report["per_drifter"]["fsn-02"] == {"fixes": 40, "usable": 0, "not_drift": 40, "velocities": 0}
    assert pv.report["per_drifter"]["fsn-03"]["usable"] == 1 and pv.report["short_segments"] == 1
    assert list(superobs(pv.velocities).columns) == ["drifter", "time", "x", "y", "u", "v", "u_err", "v_err", "n"]


def test_error_estimates_are_calibrated_against_monte_carlo():
    """White GPS noise of 3 m on a curved track: the estimated sigma (from the data, not told)
    covers ~68 % of the velocity errors, and the superobs error the error of block means."""
    rng = np.random.default_rng(7)
    n, sigma = 2000, 3.0
    t = 2.0 * np.arange(n)
    xt = 629000 + 0.5 * t + 20 * np.sin(t / 300)
    yt = 4233000 + 0.2 * t
    frames = []
    for k in range(10):
        frames.append(frame(xt + rng.normal(0, sigma, n), yt + rng.normal(0, sigma, n), drifter=f"fsn-{k:02d}"))
    pv = passive_velocities(pd.concat(frames, ignore_index=True))
    v = pv.velocities
    assert (v["segment"] == 0).all() and len(pv.segments) == 10  # numbered within each drifter's boot
    ts = (v["time"] - pd.Timestamp("2026-06-03T17:00:00Z")).dt.total_seconds().to_numpy()
    ut = 0.5 + 20 * np.cos(ts / 300) / 300
    z = np.abs((v["u"].to_numpy() - ut) / v["u_err"].to_numpy())
    assert 0.64 < np.mean(z < 1) < 0.72
    assert pv.segments["sigma_m"].median() == pytest.approx(sigma, rel=0.08)
    so = superobs(v, block=15)
    tso = (so["time"] - pd.Timestamp("2026-06-03T17:00:00Z")).dt.total_seconds().to_numpy()
    zs = np.abs((so["u"].to_numpy() - (0.5 + 20 * np.cos(tso / 300) / 300)) / so["u_err"].to_numpy())
    assert 0.62 < np.mean(zs < 1) < 0.74 and len(so) > 1000
    assert so["u_err"].median() < v["u_err"].median() / 5


def test_guard_follows_the_hulls_velocity_decay():
    """After the motors stop at 0.8 m/s the hull's speed through the water decays as
    0.8 e^(-t / 3 s) (positions integrated in closed form) over a 0.4 m/s current: with the
    decay model (tau 3 s, tolerance 0.02 m/s) every velocity kept is within the tolerance of the
    current, and the guard is 3 ln(40) = 11.1 s; a model that assumes a quicker hull (tau 1 s)
    keeps fixes that still carry the thrust."""
    n, t_stop, a, tau = 150, 60.0, 0.8, 3.0
    t = 2.0 * np.arange(n)
    mode = np.where((t >= 40.0) & (t < t_stop), "actuate", "drift").astype(object)
    rel = np.where(t >= t_stop, a * tau * (1 - np.exp(-(t - t_stop) / tau)), 0.0) + a * np.clip(t - 40.0, 0, t_stop - 40.0)
    f = frame(629000 + 0.4 * t + rel, 4233000 + 0 * t, t=t, mode=mode).assign(thrust=np.where(mode == "actuate", a, 0.0))
    good = passive_velocities(f, settings=PassiveSettings(inertia_tau_s=tau, guard_tolerance_ms=0.02))
    after = good.velocities[good.velocities["time"] > pd.Timestamp("2026-06-03T17:01:00Z")]
    assert len(after) > 30 and np.abs(after["u"] - 0.4).max() <= 0.02
    guard_s = tau * np.log(a / 0.02)
    # the last motor fix is at 58 s; drift fixes up to 58 + 11.07 s are guarded: 60 .. 68 s
    assert good.report["guard"] == int(np.floor(guard_s / 2.0))
    quick = passive_velocities(f, settings=PassiveSettings(inertia_tau_s=1.0, guard_tolerance_ms=0.02))
    assert np.abs(quick.velocities["u"] - 0.4).max() > 0.05
