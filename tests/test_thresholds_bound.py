"""The motor-time bound of experiment 4 (hardware/experiments.py) against the analytic case of
the lateral displacement balance: a straight channel of width W (metres) along the flow, a
constant wind push p (m/s) straight across it, thrust ā (m/s), T seconds in the channel. Any
controller that keeps the drifter in the channel runs the motors at least (p T - W) / ā seconds
(0 if the width absorbs the whole push). Small synthetic grids, well under a second."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from hardware import experiments as X
from hardware.sim import Flow, SimConfig

DX = 10.0          # m, cell size
NX, NY = 15, 220   # cells; water in columns 3..11 (9 cells = 90 m), the channel runs north
W = 90.0           # m
T = 3600.0         # s
PERIOD = 2.0       # s


def straight_channel(v_north: float = 0.5) -> Flow:
    water = np.zeros((NY, NX), dtype=bool)
    water[:, 3:12] = True
    v = np.where(water, v_north, 0.0)[None].repeat(2, axis=0)
    v[1] *= 0.6                                  # the tide changes the speed, not the direction
    u = np.zeros_like(v)
    return Flow(0.0, 0.0, DX, DX, np.array([0.0, 7200.0]), u, v, water, 32610)


def centre_track(*, thrust=None, heading=None) -> pd.DataFrame:
    n = int(T / PERIOD)
    t = np.arange(n) * PERIOD
    return pd.DataFrame({"drifter": "fsn-01", "t_s": t, "x": np.full(n, 75.0), "y": 50.0 + 0.5 * t,
                         "grounded": False, "thrust": 0.0 if thrust is None else thrust,
                         "heading": np.nan if heading is None else heading})


def push_from(wind_from_deg: float, speed: float):
    from datetime import datetime, timezone

    return SimConfig(start=datetime(2026, 6, 3, tzinfo=timezone.utc), hours=1.0, drifters=1, release=(0.0, 0.0),
                     wind_speed_m_s=speed, wind_from_deg=wind_from_deg).wind_push


def test_geometry_of_a_straight_channel():
    flow = straight_channel()
    g = X.channel_geometry(flow)
    water = flow.water
    # downstream is north, so the right bank is the east one: normal (1, 0)
    assert np.allclose(g.normal_e[water], 1.0) and np.allclose(g.normal_n[water], 0.0, atol=1e-12)
    assert np.all(np.abs(g.width_m[water] - W) <= g.step_m)                  # width to within a step
    iy, ix = np.nonzero(water)
    to_east_face = 12 * DX - (ix + 0.5) * DX
    assert np.all(np.abs(g.right_m[iy, ix] - to_east_face) <= g.step_m)


@pytest.mark.parametrize("wind_from, speed", [(270.0, 5.0), (90.0, 5.0), (270.0, 7.0)])
def test_bound_is_push_minus_width_over_thrust(wind_from, speed):
    flow = straight_channel()
    g = X.channel_geometry(flow)
    push = push_from(wind_from, speed)                        # leeway 0.03: 0.15 or 0.21 m/s across
    p = 0.03 * speed
    expect = (p * T - W) / 0.6
    got = X.motor_time_bound(flow, centre_track(), push=push, thrust_m_s=0.6, geometry=g)
    tol = 2 * g.step_m / 0.6                                  # the width is known to a step per bank
    assert got["bound_s"] == pytest.approx(expect, abs=tol)
    assert got["time_s"] == pytest.approx(T)
    assert got["fraction"] == pytest.approx(expect / T, abs=tol / T)
    # the corridor form itself is exact: constant push and width
    n = int(T / PERIOD)
    assert X.corridor_bound_s(np.full(n, p), np.full(n, -W / 2), np.full(n, W / 2), np.full(n, W), PERIOD, 0.6) \
        == pytest.approx(expect, abs=1e-6)
    assert X.lateral_bound_s(np.full(n, p), PERIOD, W, 0.6) == pytest.approx(expect, abs=1e-6)


def test_no_motor_time_when_the_width_absorbs_the_push_and_a_reversal_costs_less():
    n = int(T / PERIOD)
    w = np.full(n, W)
    # 0.02 m/s for an hour: 72 m < 90 m
    assert X.corridor_bound_s(np.full(n, 0.02), -w / 2, w / 2, w, PERIOD, 0.6) == 0.0
    # +0.15 m/s for half an hour, then -0.15: 270 m each way; the drifter ends the first half
    # at the right bank and then has the whole width to drift back: (270 - 90) + (270 - 90)
    q = np.r_[np.full(n // 2, 0.15), np.full(n - n // 2, -0.15)]
    assert X.corridor_bound_s(q, -w / 2, w / 2, w, PERIOD, 0.6) == pytest.approx(2 * (270 - 90) / 0.6, abs=1e-6)


def test_a_narrower_corridor_inside_the_channel_gives_its_own_width():
    flow = straight_channel()
    g = X.channel_geometry(flow)
    from tasks.grid import Grid

    c = np.zeros((NY, NX), dtype=bool)
    c[:, 5:10] = True                                         # 50 m of the 90, centred
    grid = Grid(crs="EPSG:32610", x0=0.0, y0=0.0, dx=DX, dy=DX, nx=NX, ny=NY)
    lo, hi = X.mask_corridor(flow, g, c, grid)
    inside = flow.water
    assert np.all(np.abs((hi - lo)[inside] - 50.0) <= 2 * g.step_m)
    got = X.motor_time_bound(flow, centre_track(), push=push_from(270.0, 5.0), thrust_m_s=0.6, geometry=g,
                             corridors={"fsn-01": (lo, hi)})
    assert got["bound_s"] == pytest.approx((0.15 * T - 50.0) / 0.6, abs=2 * g.step_m / 0.6 + 1e-6)


def test_thrust_efficiency_is_the_share_across_the_channel():
    flow = straight_channel()
    n = int(T / PERIOD)
    on = (np.arange(n) % 4 == 0).astype(float) * 0.6
    # wind pushes east; thrust toward the west (270) works fully, toward 300 cos(30) of it
    for heading, share in ((270.0, 1.0), (300.0, np.cos(np.radians(30.0)))):
        got = X.motor_time_bound(flow, centre_track(thrust=on, heading=np.full(n, heading)),
                                 push=push_from(270.0, 5.0), thrust_m_s=0.6)
        assert got["efficiency"] == pytest.approx(share, abs=1e-9)


def test_from_the_release_the_drifter_has_the_half_width_toward_the_bank():
    flow = straight_channel()
    g = X.channel_geometry(flow)
    push = push_from(270.0, 5.0)                    # toward the east (right) bank
    got = X.motor_time_bound(flow, centre_track(), push=push, thrust_m_s=0.6, geometry=g, from_release=True)
    assert got["bound_s"] == pytest.approx((0.15 * T - W / 2) / 0.6, abs=2 * g.step_m / 0.6)
    n = int(T / PERIOD)
    w = np.full(n, W)
    # released 30 m left of the centre line: 75 m to the right bank
    assert X.corridor_bound_s(np.full(n, 0.15), -w / 2, w / 2, w, PERIOD, 0.6, start_m=-30.0) \
        == pytest.approx((0.15 * T - 75.0) / 0.6, abs=1e-6)
