"""The "dwell" automaton of hardware/controller.py on a hand-made channel (the one of
tests/test_controller_cross.py: 30 columns of 10 m, land at columns 0 and 29, D = columns 1..3
and 26..28, L = columns 12..17, policy bearing 90° west of the centre and 270° east of it) with a
passive drift time pushing east: V_drift = 50 s x (29 - column) (the east bank's face is
29 - column - 0.5 cells away at 0.2 m/s, rounded to the cell), 0 on land.

Hand-worked, with dwell_enter_s = 120 and dwell_exit_s = 800: the danger is D where V_drift <=
120 s, i.e. columns 27 and 28 only (26 is in D but 150 s from the bank: no thrust yet; the west
D, 1,300-1,400 s, never). Entering column 27 the return flies the policy bearing (270°) into L
(column 17, V_drift 600 s), then climbs V_drift westward (its gradient, 270°) to column 13 (800
s) and stops there: the drift that follows crosses 14 columns before it needs the motors again
(SPEC §6 stops at column 17 and meets D at column 26). A policy without V_drift: SPEC §6."""

from __future__ import annotations

import numpy as np
import pytest

from hardware.controller import Controller, ControllerConfig, climb_bearing
from tests import test_controller_cross as CH

DWELL = ControllerConfig(automaton="dwell", dwell_enter_s=120.0, dwell_exit_s=800.0, dwell_lookahead_m=16.0)


def _mr(c):
    return c.mode, c.reason


def _with_drift(p):
    ix = np.broadcast_to(np.arange(CH.NX), (CH.NY, CH.NX)).astype(float)
    vd = np.where(p.avoid, np.nan, 50.0 * (CH.NX - 1 - ix))
    return type(p)(**{**{f: getattr(p, f) for f in p.__dataclass_fields__}, "v_drift": vd})


@pytest.fixture(scope="module")
def policy():
    return _with_drift(CH._policy())


def test_the_narrowed_danger_and_the_climb_bearing_are_the_hand_worked_ones(policy):
    ctl = Controller([policy], config=DWELL)
    danger, climb = ctl._dwell[id(policy)]
    assert set(np.flatnonzero(danger[5])) == {27, 28}
    assert np.all(climb[5, 2:28] == pytest.approx(270.0))      # up V_drift: west
    assert np.all(np.isnan(climb[5, [0, 29]]))                 # land
    assert np.allclose(climb_bearing(policy.v_drift, policy.avoid, (10.0, 10.0), 1600.0)[5, 2:28], 270.0)


def test_dwell_actuates_late_returns_into_l_then_climbs_to_the_exit_level(policy):
    w = CH.Walk(Controller([policy], config=DWELL))
    for col in (20.5, 24.5, 26.5):                  # 26: in D, but 150 s of drift left: no thrust
        assert w.fix(col).mode == "drift", col
    c = w.fix(27.5)
    assert (c.mode, c.reason, c.heading_deg) == ("actuate", "enter_danger", 270.0)
    for col in (24.5, 20.5):
        assert w.fix(col)[:2] == ("actuate", 270.0)
    c = w.fix(17.5)                                 # L, V_drift 600 < 800: climb on
    assert (c.mode, c.reason, c.heading_deg) == ("actuate", "climbing", pytest.approx(270.0))
    c = w.fix(14.5)                                 # across T_center (no policy bearing): the climb's
    assert (c.mode, c.reason, c.heading_deg) == ("actuate", None, pytest.approx(270.0))
    c = w.fix(13.5)                                 # V_drift 800: the exit level
    assert (c.mode, c.reason, c.thrust) == ("drift", "reached_dwell", 0.0)
    for col in np.arange(13.5, 26.6, 0.5):          # the drift back east: no switch until column 27
        assert w.fix(float(col)).mode == "drift", col
    assert w.fix(27.5).reason == "enter_danger"


def test_the_climb_ends_at_the_longest_climb_and_at_the_edge_of_the_water(policy):
    w = CH.Walk(Controller([policy], config=ControllerConfig(automaton="dwell", dwell_enter_s=120.0,
                                                            dwell_exit_s=5000.0, dwell_lookahead_m=16.0,
                                                            dwell_max_s=30.0)))
    w.fix(27.5)
    assert w.fix(17.5).reason == "climbing"
    assert w.fix(15.5, dt=20.0).reason is None
    assert _mr(w.fix(14.5, dt=12.0)) == ("drift", "reached_dwell")   # 32 s of climbing
    w = CH.Walk(Controller([policy], config=ControllerConfig(automaton="dwell", dwell_enter_s=120.0,
                                                            dwell_exit_s=5000.0, dwell_lookahead_m=16.0)))
    w.fix(27.5)
    assert w.fix(17.5).reason == "climbing"
    assert w.fix(3.5).mode == "actuate"             # west D, 1,300 s from the bank: climbing still
    assert _mr(w.fix(2.5)) == ("drift", "reached_dwell")   # 16 m ahead is land (column 0): the edge of C


def test_dwell_without_a_drift_map_is_spec_6(policy):
    plain = CH._policy()
    assert plain.v_drift is None
    w = CH.Walk(Controller([plain], config=DWELL))
    assert w.fix(26.5).reason == "enter_danger"     # SPEC §6's D
    assert _mr(w.fix(17.5)) == ("drift", "reached_target")


def test_a_climb_that_meets_danger_returns_to_l_and_climbs_once_more(policy):
    """A fix in the danger (column 27) in the middle of a climb: the policy's bearing back to L,
    one more climb from there; the second time SPEC §6's stop at L (DWELL_CLIMBS = 2)."""
    w = CH.Walk(Controller([policy], config=DWELL))
    w.fix(27.5)
    assert w.fix(17.5).reason == "climbing"
    c = w.fix(27.5)
    assert (c.mode, c.reason, c.heading_deg) == ("actuate", "enter_danger", 270.0)
    assert w.fix(17.5).reason == "climbing"
    assert w.fix(27.5).reason == "enter_danger"
    assert _mr(w.fix(17.5)) == ("drift", "reached_target")
