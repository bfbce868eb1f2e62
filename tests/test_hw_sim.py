"""The drifter simulator (tasks/simulate/sim.py): physics against closed-form drift, thrust and
grounding times on hand-made fields; the step-by-step API equals the run-all function; the logs
are valid fix-log lines; and the must-show cross-wind run on the embedded scenario (real
pipeline policies, 20 m): controlled drifters do not ground in 2 h, passive ones do."""

from __future__ import annotations

from datetime import datetime, timedelta, timezone

import numpy as np
import pytest

from hardware.fixlog import parse_line
from tasks.simulate.sim import (Flow, Simulation, SimConfig, default_release, flow_bearing, load_flow, simulate,
                          summary_line)
from tests import hw_support as S

X0, Y0, DX, N = 629000.0, 4232000.0, 10.0, 40
START = datetime(2026, 6, 3, 13, 0, tzinfo=timezone.utc)
QUIET = dict(disturbance_m_s=0.0, gps_noise_m=0.0, dropout=0.0, outlier=0.0)


def _flow(u=0.0, v=0.0, land_from_ix=None) -> Flow:
    water = np.ones((N, N), dtype=bool)
    if land_from_ix is not None:
        water[:, land_from_ix:] = False
    times = np.array([START.timestamp() - 3600.0, START.timestamp() + 4 * 3600.0])
    uu = np.where(water, u, 0.0)[None].repeat(2, 0)
    vv = np.where(water, v, 0.0)[None].repeat(2, 0)
    return Flow(X0, Y0, DX, DX, times, uu, vv, water, 32610)


def _run(flow, files, tmp_path, hours, **kw):
    cfg = SimConfig(start=START, hours=hours, drifters=kw.pop("drifters", 2), release=kw.pop("release", (X0 + 100, Y0 + 100)),
                    release_radius_m=kw.pop("release_radius_m", 0.0), **{**QUIET, **kw})
    return simulate(flow, files, cfg, trusted_keys=[S.signing_key()], log_dir=tmp_path)


def test_passive_drift_is_flow_plus_leeway(tmp_path):
    # uniform 0.3 m/s east, 0.1 m/s north + 5 m/s wind from the north at 3 % leeway (0.15 m/s south)
    r = _run(_flow(0.3, 0.1), [], tmp_path, 0.05, wind_speed_m_s=5.0, wind_from_deg=0.0)
    last = r.tracks[r.tracks.t_s == r.tracks.t_s.max()]
    T = 0.05 * 3600
    assert np.allclose(last.x, X0 + 100 + 0.3 * T, atol=1e-6)
    assert np.allclose(last.y, Y0 + 100 + (0.1 - 0.15) * T, atol=1e-6)
    assert set(r.tracks["mode"]) == {"failsafe"} and r.summary["motor_on"] == 0.0   # no policy: motors off


def _all_danger(bearing):
    shape = (N, N)
    return dict(v_shore=np.full(shape, 100.0), v_center=np.full(shape, 100.0), bearing=np.full(shape, bearing),
                t_shore=np.zeros(shape, bool), t_center=np.zeros(shape, bool), avoid=np.zeros(shape, bool))


def test_thrust_along_the_commanded_heading(tmp_path):
    """Everywhere in D, never in L, bearing 90°: from the first fix (t = 2 s) on, the drifter
    moves east at ā = 0.6 m/s in still water."""
    files = [S.pack_maps(_all_danger(90.0), x0=X0, y0=Y0, dx=DX, windows=[(START, START + timedelta(hours=2))])]
    r = _run(_flow(), files, tmp_path, 0.05)
    T = 0.05 * 3600
    last = r.tracks[r.tracks.t_s == T]
    assert np.allclose(last.x, X0 + 100 + 0.6 * (T - 2.0), atol=1e-6) and np.allclose(last.y, Y0 + 100, atol=1e-6)
    assert r.summary["motor_on"] == 1.0 and r.summary["cycles"] == 0
    # the real thrust may differ from the commanded one (a weak motor): --thrust
    r = _run(_flow(), files, tmp_path / "weak", 0.05, thrust_m_s=0.3)
    assert np.allclose(r.tracks[r.tracks.t_s == T].x, X0 + 100 + 0.3 * (T - 2.0), atol=1e-6)


def test_grounding_time(tmp_path):
    """0.5 m/s toward land whose first cell (centre x = 205 m, u = 0) begins 95 m east of the
    release: the flow is bilinear between cell centres, so it is 0.5 m/s up to x = 195 m and
    then falls linearly, u = 0.5 - 0.05 (x - 195); the face at x = 200 m is reached at
    t = 180 + 20 ln 2 = 193.86 s, so the first fix that sees the drifter stranded is at 194 s."""
    r = _run(_flow(0.5, 0.0, land_from_ix=20), [], tmp_path, 0.1, release=(X0 + 105.0, Y0 + 100.0))
    tr = r.tracks[r.tracks.drifter == "fsn-01"]
    first = tr[tr.grounded].t_s.min()
    assert first == 194.0
    assert tr.x.max() == pytest.approx(X0 + 200.0, abs=0.5)
    assert r.summary["grounded"] == 2


def test_step_api_equals_simulate_and_logs_are_valid(tmp_path):
    files = [S.pack_maps(_all_danger(45.0), x0=X0, y0=Y0, dx=DX, windows=[(START, START + timedelta(hours=2))])]
    kw = dict(disturbance_m_s=0.05, gps_noise_m=3.0, dropout=0.05, outlier=0.01)
    r = _run(_flow(0.1, 0.0), files, tmp_path / "a", 0.05, seed=7, **kw)
    cfg = SimConfig(start=START, hours=0.05, drifters=2, release=(X0 + 100, Y0 + 100), release_radius_m=0.0,
                    seed=7, **kw)
    sim = Simulation(_flow(0.1, 0.0), files, cfg, trusted_keys=[S.signing_key()], log_dir=tmp_path / "b")
    for _ in range(45):
        sim.step(4.0)                     # two GPS periods per call
    sim.close()
    assert sim.tracks().equals(r.tracks) and sim.summary() == r.summary
    total = 0
    for i, path in r.log_paths.items():
        recs = [parse_line(s) for s in path.read_text().splitlines()]
        assert [x["seq"] for x in recs] == list(range(len(recs))) and all(x["drifter"] == i for x in recs)
        total += len(recs)
        assert {x["mode"] for x in recs} <= {"actuate", "failsafe"}
    assert total == r.summary["fixes"] and total < 2 * 90     # a dropped fix writes no line (not stale yet)
    # an agent installing a new set mid-run: swap to a bearing of 180°, the next fix follows it
    sim2 = Simulation(_flow(), files, cfg, trusted_keys=[S.signing_key()], log_dir=tmp_path / "c")
    sim2.install("fsn-01", [S.pack_maps(_all_danger(180.0), x0=X0, y0=Y0, dx=DX, version=2,
                                        windows=[(START, START + timedelta(hours=2))])])
    sim2.step(10.0)
    assert sim2.units["fsn-01"].controller.last.command.heading_deg == pytest.approx(180.0)
    assert sim2.units["fsn-02"].controller.last.command.heading_deg == pytest.approx(45.0)
    sim2.close()


@pytest.fixture(scope="module")
def embedded_flow():
    return load_flow(S.forecast_path(), region=S.region())


def test_cross_wind_controlled_vs_passive(embedded_flow, tmp_path):
    """The must-show run (docs/benchmarks-history.md): 4 drifters released at the default point (mid-channel
    upstream of the lanes) at 13:00 UTC, 3 m/s wind across the channel there (0.09 m/s toward the
    left bank), seed 1, west policies at 20 m: controlled for 2 h, passive for 1 h."""
    from tasks.grid import Grid
    from tasks.solve.policy import read_policy

    grid = Grid.from_attrs(read_policy(S.policy_paths("west")[0]).attrs)
    release = default_release(S.region(), grid)
    wind_from = (flow_bearing(embedded_flow, *release, START) + 90.0) % 360.0
    cfg = dict(start=START, hours=2.0, drifters=4, release=release, wind_speed_m_s=3.0,
               wind_from_deg=wind_from, seed=1)
    ctl = simulate(embedded_flow, S.packed("west"), SimConfig(**cfg), trusted_keys=[S.signing_key()],
                   log_dir=tmp_path / "ctl", region_id="walnut_grove")
    cfg["hours"] = 1.0  # passive drifters: the same set-up, they are all ashore within the first hour
    pas = simulate(embedded_flow, S.packed("west"), SimConfig(**cfg, passive=True), trusted_keys=[S.signing_key()],
                   log_dir=tmp_path / "pas", region_id="walnut_grove")
    print(summary_line(ctl.summary), "|", summary_line(pas.summary))
    assert ctl.summary["grounded"] == 0
    assert pas.summary["grounded"] == 4
    assert 0.05 < ctl.summary["motor_on"] < 0.5 and pas.summary["motor_on"] == 0.0
    assert ctl.summary["cycles"] >= 4   # each drifter went drift -> actuate -> drift at least once
