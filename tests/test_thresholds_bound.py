"""The motor-time bound of experiment 4 (tasks/simulate/bound.py) against the analytic case of
the lateral displacement balance: a straight channel of width W (metres) along the flow, a
constant wind push p (m/s) straight across it, thrust ā (m/s), T seconds in the channel. Any
controller that keeps the drifter in the channel runs the motors at least (p T - W) / ā seconds
(0 if the width absorbs the whole push), (p T - W/2) / ā from a release on the centre line. The
tracks are integrated here with an ON-OFF rule of their own (the bound reads the push off the
track), and the bound must never exceed the motor time of the track it is computed on. Small
synthetic grids, well under a second."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from tasks.simulate import bound as B
from tasks.simulate.sim import Flow

DX = 10.0          # m, cell size
NX, NY = 15, 220   # cells; water in columns 3..11 (9 cells = 90 m), the channel runs north
W = 90.0           # m
T = 3600.0         # s
PERIOD = 2.0       # s
V_NORTH = 0.5      # m/s along the channel


def straight_channel(v_north: float = V_NORTH) -> Flow:
    water = np.zeros((NY, NX), dtype=bool)
    water[:, 3:12] = True
    v = np.where(water, v_north, 0.0)[None].repeat(2, axis=0)
    v[1] *= 0.6                                  # the tide changes the speed, not the direction
    u = np.zeros_like(v)
    return Flow(0.0, 0.0, DX, DX, np.array([0.0, 7200.0]), u, v, water, 32610)


def held_track(push_e: float, *, on_at_m: float = 40.0, off_at_m: float = 0.0, heading: float | None = None,
               thrust: float = 0.6, x0: float = 75.0, drifter: str = "fsn-01") -> pd.DataFrame:
    """A drifter on the centre line x0 (m) at the start, moving north with the current, pushed
    east at ``push_e`` m/s (west if negative), motors on (``thrust`` m/s toward ``heading``,
    default straight against the push) from the fix where the push has carried it ``on_at_m``
    metres off x0 until it is back within ``off_at_m`` of it; integrated exactly per fix, as the
    simulator holds a command until the next fix."""
    n = int(T / PERIOD)
    side = 1.0 if push_e >= 0 else -1.0
    h = np.radians((270.0 if side > 0 else 90.0) if heading is None else heading)
    x, y, th = np.empty(n), np.empty(n), np.zeros(n)
    x[0], y[0], on = x0, 50.0, False
    for k in range(n):
        off = side * (x[k] - x0)
        on = off >= on_at_m if not on else off > off_at_m
        th[k] = thrust if on else 0.0
        if k + 1 < n:
            x[k + 1] = x[k] + PERIOD * (push_e + th[k] * np.sin(h))
            y[k + 1] = y[k] + PERIOD * (V_NORTH + th[k] * np.cos(h))
    return pd.DataFrame({"drifter": drifter, "t_s": np.arange(n) * PERIOD, "x": x, "y": y, "grounded": False,
                         "thrust": th, "heading": np.where(th > 0, np.degrees(h) % 360.0, np.nan)})


def motor_s(track: pd.DataFrame) -> float:
    return float((track["thrust"] > 0).sum()) * PERIOD


def test_geometry_of_a_straight_channel():
    flow = straight_channel()
    g = B.channel_geometry(flow)
    water = flow.water
    # downstream is north, so the right bank is the east one: normal (1, 0)
    assert np.allclose(g.normal_e[water], 1.0) and np.allclose(g.normal_n[water], 0.0, atol=1e-12)
    assert np.all(np.abs(g.width_m[water] - W) <= g.step_m)                  # width to within a step
    iy, ix = np.nonzero(water)
    to_east_face = 12 * DX - (ix + 0.5) * DX
    assert np.all(np.abs(g.right_m[iy, ix] - to_east_face) <= g.step_m)


@pytest.mark.parametrize("push_e", [0.15, -0.15, 0.21])
def test_bound_is_push_minus_width_over_thrust(push_e):
    flow = straight_channel()
    g = B.channel_geometry(flow)
    track = held_track(push_e)            # motors on 40 m off the centre line (5 m from the bank)
    p = abs(push_e)
    expect = (p * T - W) / 0.6
    got = B.motor_time_bound(flow, track, thrust_m_s=0.6, geometry=g)
    tol = 2 * g.step_m / 0.6 + 2 * p * PERIOD / 0.6             # the width to a step per bank, a fix of push
    assert got["bound_s"] == pytest.approx(expect, abs=tol)
    assert got["time_s"] == pytest.approx(T)
    assert got["fraction"] == pytest.approx(expect / T, abs=tol / T)
    assert got["bound_s"] <= motor_s(track) + 1e-6                 # a bound of the track's own motor time
    assert got["per_drifter"]["fsn-01"][2] == pytest.approx(push_e * (T - PERIOD), rel=1e-9)   # the push, read off
    # the corridor form itself is exact: constant push and width
    n = int(T / PERIOD)
    assert B.corridor_bound_s(np.full(n, p), np.full(n, -W / 2), np.full(n, W / 2), PERIOD, 0.6) \
        == pytest.approx(expect, abs=1e-6)
    assert B.lateral_bound_s(np.full(n, p), PERIOD, W, 0.6) == pytest.approx(expect, abs=1e-6)


def test_no_motor_time_when_the_width_absorbs_the_push_and_a_reversal_costs_less():
    n = int(T / PERIOD)
    w = np.full(n, W)
    # 0.02 m/s for an hour: 72 m < 90 m
    assert B.corridor_bound_s(np.full(n, 0.02), -w / 2, w / 2, PERIOD, 0.6) == 0.0
    # +0.15 m/s for half an hour, then -0.15: 270 m each way; the drifter ends the first half
    # at the right bank and then has the whole width to drift back: (270 - 90) + (270 - 90)
    q = np.r_[np.full(n // 2, 0.15), np.full(n - n // 2, -0.15)]
    assert B.corridor_bound_s(q, -w / 2, w / 2, PERIOD, 0.6) == pytest.approx(2 * (270 - 90) / 0.6, abs=1e-6)


def test_a_narrower_corridor_inside_the_channel_gives_its_own_width():
    flow = straight_channel()
    g = B.channel_geometry(flow)
    from tasks.grid import Grid

    c = np.zeros((NY, NX), dtype=bool)
    c[:, 5:10] = True                                         # 50 m of the 90, centred
    grid = Grid(crs="EPSG:32610", x0=0.0, y0=0.0, dx=DX, dy=DX, nx=NX, ny=NY)
    lo, hi = B.mask_corridor(flow, g, c, grid)
    inside = flow.water
    assert np.all(np.abs((hi - lo)[inside] - 50.0) <= 2 * g.step_m)
    track = held_track(0.15, on_at_m=20.0)                   # stays inside the 50 m (x 50..100)
    got = B.motor_time_bound(flow, track, thrust_m_s=0.6, geometry=g, corridors={"fsn-01": (lo, hi)})
    assert got["bound_s"] == pytest.approx((0.15 * T - 50.0) / 0.6, abs=2 * g.step_m / 0.6 + 1.0)
    assert got["bound_s"] <= motor_s(track) + 1e-6


def test_thrust_efficiency_is_the_share_across_the_channel():
    flow = straight_channel()
    # wind pushes east; thrust toward the west (270) works fully, toward 300 cos(30) of it
    for heading, share in ((270.0, 1.0), (300.0, np.cos(np.radians(30.0)))):
        got = B.motor_time_bound(flow, held_track(0.15, heading=heading), thrust_m_s=0.6)
        assert got["efficiency"] == pytest.approx(share, abs=1e-9)


def test_from_the_release_the_drifter_has_the_half_width_toward_the_bank():
    flow = straight_channel()
    g = B.channel_geometry(flow)
    track = held_track(0.15)                        # toward the east (right) bank
    got = B.motor_time_bound(flow, track, thrust_m_s=0.6, geometry=g, from_release=True)
    assert got["bound_s"] == pytest.approx((0.15 * T - W / 2) / 0.6, abs=2 * g.step_m / 0.6 + 1.0)
    assert got["bound_s"] <= motor_s(track) + 1e-6
    n = int(T / PERIOD)
    w = np.full(n, W)
    # released 30 m left of the centre line: 75 m to the right bank
    assert B.corridor_bound_s(np.full(n, 0.15), -w / 2, w / 2, PERIOD, 0.6, start_m=-30.0) \
        == pytest.approx((0.15 * T - 75.0) / 0.6, abs=1e-6)


def test_a_channel_that_widens_on_one_side_moves_the_chord_middle_not_the_drifter():
    """The channel widens by 30 m on the east side halfway up (x 30..120 m, then 30..150 m;
    90 -> 120 m is no junction): with the push east the drifter may use 120 m in all, from the
    west bank at the start to the new east bank, so (p T - 120) / ā. Measured from the chord's
    middle, which moves 15 m east there, the drifter would seem to move 15 m west when it does
    not: the first form of this bound read that as 15 m of push to take out, 25 s too many."""
    water = np.zeros((NY, 18), dtype=bool)
    water[: NY // 2, 3:12] = True
    water[NY // 2:, 3:15] = True
    v = np.where(water, V_NORTH, 0.0)[None].repeat(2, axis=0)
    flow = Flow(0.0, 0.0, DX, DX, np.array([0.0, 7200.0]), np.zeros_like(v), v, water, 32610)
    g = B.channel_geometry(flow)
    track = held_track(0.15)                        # motors on at x = 115 m: inside both widths
    got = B.motor_time_bound(flow, track, thrust_m_s=0.6, geometry=g)
    assert got["bound_s"] == pytest.approx((0.15 * T - 120.0) / 0.6, abs=2 * g.step_m / 0.6 + 1.0)
    assert got["bound_s"] <= motor_s(track) + 1e-6
