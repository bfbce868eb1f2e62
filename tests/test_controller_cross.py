"""The "cross" automaton of hardware/controller.py on a hand-made channel: the return into L as
SPEC §6, then the crossing on the held heading to the far edge of the drift-safe water (the
second hysteresis level), never a drift in D, the overshoot and the time cap, the failsafes
unchanged in the middle of a crossing; and SPEC §6's automaton unchanged when selected.

The channel (UTM 10N, 10 m cells, 30 columns x 10 rows; a fix at column c.5 lies in cell c):
columns 0 and 29 are land (avoid, T_shore); V_shore = 100 s x columns to the nearer land column,
so D = columns 1..3 and 26..28 at the 300 s threshold; T_center = columns 14..15, V_center = 4 s
per column beyond it, so L = columns 12..17 at the 8 s threshold; the drift-safe water (C outside
D) is columns 4..25. Bearing 90° (east) west of the centre, 270° east of it. The policies go
through the real encode -> decode path. Truths: the column sets above, read off the
construction, and the look-ahead rule (the point 16 m ahead of the fix in D: 1.6 columns)."""

from __future__ import annotations

import json
from datetime import datetime, timedelta, timezone

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from flows import cmd_experiment
from hardware import policy_file as pf
from hardware.controller import Controller, ControllerConfig
from hardware.geodesy import from_utm, utm_zone
from hardware.gps import GpsFix
from tasks.grid import Grid
from tasks.solve.policy import assemble_policy
from tasks.vocab import PolicyParams, TidePhase
from tests import hw_support as S

X0, Y0, DX, NX, NY = 629000.0, 4232000.0, 10.0, 30, 10
ZONE = utm_zone(32610)
T0 = datetime(2026, 6, 3, 7, 0, tzinfo=timezone.utc)
D_COLS = set(range(1, 4)) | set(range(26, 29))
L_COLS = set(range(12, 18))
CROSS = ControllerConfig(automaton="cross", cross_lookahead_m=16.0)   # 1.6 columns: clear of cell faces


def _maps():
    ix = np.broadcast_to(np.arange(NX), (NY, NX)).astype(float)
    avoid = (ix == 0) | (ix == NX - 1)
    v_shore = 100.0 * np.minimum(ix, NX - 1 - ix)
    t_center = (ix >= 14) & (ix <= 15)
    v_center = np.where(ix < 14, 4.0 * (14 - ix), 4.0 * (ix - 15))
    v_center = np.where(t_center, 0.0, np.where(avoid, np.inf, v_center))
    bearing = np.where(ix < 14.5, 90.0, 270.0)
    bearing = np.where(t_center | avoid, np.nan, bearing)
    return dict(v_shore=v_shore, v_center=v_center, bearing=bearing, t_shore=avoid.copy(), t_center=t_center,
                avoid=avoid)


def _policy(edit=None):
    m = _maps()
    if edit:
        edit(m)
    grid = Grid("EPSG:32610", X0, Y0, DX, DX, NX, NY)
    a, b = T0, T0 + timedelta(hours=2)
    ds = assemble_policy(grid=grid, v_shore=m["v_shore"], v_center=m["v_center"], bearing_deg=m["bearing"],
                         t_shore=m["t_shore"], t_center=m["t_center"], avoid=m["avoid"], params=PolicyParams(),
                         tide_phase=TidePhase("p0", a, a, b), path_variant="west", region_id="test")
    ds.attrs["windows"] = json.dumps([[a.isoformat(), b.isoformat()]])
    data = pf.encode(ds, signing_key=S.signing_key(), policy_version=1, expires=S.EXPIRES, created=S.CREATED)
    return pf.decode(data, trusted_keys=[S.signing_key()], now=T0)


@pytest.fixture(scope="module")
def policy():
    return _policy()


def test_the_constructed_regions_are_what_the_docstring_says(policy):
    """The truths the other tests use, checked on the controller's own classification."""
    ctl = Controller([policy], config=CROSS)
    reg = ctl._regions[id(policy)]
    assert set(np.flatnonzero(reg.danger[5])) == D_COLS          # land is outside C, in neither
    assert set(np.flatnonzero(reg.target[5])) == L_COLS
    assert policy.v_shore_threshold_s == 300.0 and policy.v_center_threshold_s == 8.0


class Walk:
    """Feeds fixes at 2 s steps with a consistent monotonic clock; positions in columns."""

    def __init__(self, ctl: Controller):
        self.ctl, self.t, self.mono = ctl, T0, 100.0

    def fix(self, col: float, *, row: float = 5.0, dt: float = 2.0, **kw):
        self.t += timedelta(seconds=dt)
        self.mono += dt
        lat, lon = from_utm(X0 + col * DX, Y0 + row * DX, ZONE)
        args = dict(t=self.t, lat=lat, lon=lon, fix=1, sats=9, hdop=0.9)
        args.update(kw)
        return self.ctl.step(GpsFix(**args), self.mono)


def test_cross_returns_into_l_then_crosses_to_the_far_edge_on_the_held_heading(policy):
    w = Walk(Controller([policy], config=CROSS))
    assert w.fix(6.5).mode == "drift"
    c = w.fix(3.5)                                         # D: the return, policy bearing (east)
    assert (c.mode, c.reason, c.heading_deg) == ("actuate", "enter_danger", 90.0)
    for col in (4.5, 7.5, 11.5):
        assert w.fix(col)[:3] == ("actuate", 90.0, pytest.approx(0.6))
    c = w.fix(12.5)                                        # L: SPEC §6 would stop here
    assert (c.mode, c.reason, c.heading_deg) == ("actuate", "crossing", 90.0)
    # across T_center (bearing NaN) and the east half (policy bearing 270°): the held 90° throughout
    for col in (14.5, 15.5, 17.5, 20.5, 23.5):
        c = w.fix(col)
        assert (c.mode, c.reason, c.heading_deg, c.thrust) == ("actuate", None, 90.0, pytest.approx(0.6)), col
    # at 24.5 the point 16 m ahead (column 26.1) is in D: the far edge, motors off outside D
    c = w.fix(24.5)
    assert (c.mode, c.reason, c.heading_deg, c.thrust) == ("drift", "reached_far_side", None, 0.0)
    # the drift back west across the whole safe water: no switch until D
    for col in np.arange(24.5, 3.9, -0.5):
        assert w.fix(float(col)).mode == "drift", col
    assert w.fix(3.5).reason == "enter_danger"


def test_the_crossing_goes_square_to_the_drift_track(policy):
    """A drift carried north-north-west (its drift fixes 10 m west, 30 m north apart) into D: the
    crossing heads square to that track on the side of the return's bearing (east):
    atan2(30, 10) = 71.57° (compass), not the return's 90°; with cross_heading="bearing" (the
    default) the return's 90°; a track square to the return's bearing (slack water: the push
    itself), or one too short, leaves the return's bearing."""
    track = ControllerConfig(automaton="cross", cross_lookahead_m=16.0, cross_heading="track")
    for cfg, want in ((track, 71.565), (CROSS, 90.0)):
        w = Walk(Controller([policy], config=cfg))
        w.fix(6.5, row=1.0)
        w.fix(5.5, row=4.0)
        assert w.fix(3.5, row=6.0).reason == "enter_danger"
        c = w.fix(12.5, row=7.0)
        assert c.reason == "crossing" and c.heading_deg == pytest.approx(want, abs=0.01)
        assert w.fix(16.5, row=8.0).heading_deg == pytest.approx(want, abs=0.01)   # held
    w = Walk(Controller([policy], config=track))
    w.fix(8.5)
    assert w.fix(3.5).reason == "enter_danger"             # 50 m due west: square is north/south
    assert w.fix(12.5).heading_deg == 90.0
    w = Walk(Controller([policy], config=track))
    w.fix(4.5, row=2.0)
    assert w.fix(3.5, row=3.0).reason == "enter_danger"    # 14 m: shorter than cross_track_min_m
    assert w.fix(12.5).heading_deg == 90.0


def test_the_far_edge_follows_the_look_ahead(policy):
    """With a 36 m look-ahead the crossing ends 2 columns earlier: at 22.5 the point ahead is 26.1."""
    w = Walk(Controller([policy], config=ControllerConfig(automaton="cross", cross_lookahead_m=36.0)))
    w.fix(3.5)
    w.fix(11.5)
    assert w.fix(12.5).reason == "crossing"
    assert w.fix(21.5).mode == "actuate"                   # ahead: column 25.1, safe
    assert w.fix(22.5).reason == "reached_far_side"        # ahead: column 26.1, in D


def test_an_overshoot_into_d_returns_by_the_policy_and_stops_in_l(policy):
    w = Walk(Controller([policy], config=CROSS))
    w.fix(3.5)
    w.fix(12.5)
    w.fix(20.5)
    c = w.fix(27.5)                                        # a jump into the far D during the crossing
    assert (c.mode, c.reason, c.heading_deg) == ("actuate", "enter_danger", 270.0)
    assert w.fix(20.5)[:2] == ("actuate", 270.0)
    c = w.fix(17.5)                                        # L again: no second crossing, SPEC §6's stop
    assert (c.mode, c.reason) == ("drift", "reached_target")


def test_the_crossing_ends_after_cross_max_s_outside_d(policy):
    cfg = ControllerConfig(automaton="cross", cross_lookahead_m=16.0, cross_max_s=10.0)
    w = Walk(Controller([policy], config=cfg))
    w.fix(3.5)
    assert w.fix(12.5).reason == "crossing"
    assert [w.fix(13.5).mode for _ in range(4)] == ["actuate"] * 4   # 8 s of 10
    assert w.fix(13.5)[0::3] == ("drift", "reached_far_side")        # 10 s


def test_no_room_to_cross_stops_where_spec_would(policy):
    """L's far side touching D within the look-ahead: the crossing ends at its first fix."""
    def narrow(m):     # D right after L on the east: columns 18..28
        m["v_shore"][:, 18:29] = 100.0
    pol = _policy(narrow)
    w = Walk(Controller([pol], config=CROSS))
    w.fix(3.5)
    c = w.fix(16.5)                                        # ahead: column 18.1, in D
    assert (c.mode, c.reason) == ("drift", "reached_far_side")


def test_never_a_drift_in_d_and_always_an_actuation_there(policy):
    """A random walk (steps of up to 1.2 columns, a push toward the west bank, GPS jumps) under
    the cross automaton: at no fix in D are the motors off, and every drift fix is outside D
    (the cells' V_shore above the threshold: "never drifting where V_shore < a")."""
    rng = np.random.default_rng(7)
    ctl = Controller([policy], config=CROSS)
    w = Walk(ctl)
    col, seen = 8.5, {"drift": 0, "actuate": 0, "reached_far_side": 0}
    for _ in range(3000):
        c = w.fix(col)
        cell = int(np.floor(col))
        if cell in D_COLS:
            assert c.mode == "actuate", col
        if c.mode == "drift":
            assert policy.v_shore[5, cell] > policy.v_shore_threshold_s, col
        seen[c.mode] = seen.get(c.mode, 0) + 1
        if c.reason == "reached_far_side":
            seen["reached_far_side"] += 1
        v_east = (0.6 * np.sin(np.radians(c.heading_deg)) if c.mode == "actuate" else 0.0) - 0.09   # m/s
        col += v_east * 2.0 / DX + rng.normal(0.0, 0.05)
        if rng.random() < 0.01:
            col += rng.choice([-3.0, 3.0])
        col = float(np.clip(col, 1.05, 27.95))
    assert seen["drift"] > 1000 and seen["actuate"] > 100 and seen["reached_far_side"] > 5


def test_failsafes_in_the_middle_of_a_crossing_then_it_goes_on(policy):
    def hole(m):
        m["v_shore"][5, 20] = np.nan
    pol = _policy(hole)
    w = Walk(Controller([pol], config=CROSS))
    w.fix(3.5)
    w.fix(12.5)
    assert w.fix(16.5, hdop=9.0)[:3] == ("failsafe", None, 0.0)
    c = w.fix(17.5)
    assert (c.mode, c.heading_deg, c.reason) == ("actuate", 90.0, "failsafe_cleared")
    assert w.fix(20.5)[0::3] == ("failsafe", "nan_at_cell")
    assert w.fix(21.5)[:2] == ("actuate", 90.0)
    assert w.fix(24.5).reason == "reached_far_side"
    assert Controller([pol], config=CROSS).idle(0.0).reason == "stale_fix"


def test_a_passive_drifter_never_crosses(policy):
    w = Walk(Controller([policy], config=ControllerConfig(automaton="cross", motors_enabled=False)))
    assert {w.fix(c).mode for c in (6.5, 3.5, 12.5, 20.5)} == {"drift"}


def test_spec_automaton_selected_stops_on_entering_l(policy):
    """SPEC §6 as written: drift -> actuate in D, actuate -> drift on entering L."""
    w = Walk(Controller([policy], config=ControllerConfig(automaton="spec")))
    seq = [(6.5, "drift", None), (3.5, "actuate", "enter_danger"), (11.5, "actuate", None),
           (12.5, "drift", "reached_target"), (5.5, "drift", None), (26.5, "actuate", "enter_danger"),
           (18.5, "actuate", None), (17.5, "drift", "reached_target")]
    for col, mode, reason in seq:
        c = w.fix(col)
        assert (c.mode, c.reason) == (mode, reason), col
        if mode == "actuate":
            assert c.heading_deg == (90.0 if col < 14.5 else 270.0)


@pytest.mark.parametrize("kw, key", [(dict(automaton="upwind"), "ControllerConfig.automaton"),
                                     (dict(cross_lookahead_m=-1.0), "ControllerConfig.cross_lookahead_m"),
                                     (dict(cross_max_s=float("nan")), "ControllerConfig.cross_max_s"),
                                     (dict(cross_heading="wind"), "ControllerConfig.cross_heading"),
                                     (dict(cross_track_max_turn_deg=-5.0),
                                      "ControllerConfig.cross_track_max_turn_deg")])
def test_bad_config_names_the_field(kw, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        ControllerConfig(**kw)


def test_experiment_cli_refuses_an_unknown_controller_in_one_line(tmp_path):
    app = typer.Typer()
    cmd_experiment.register(app)
    app.command("noop")(lambda: None)    # two commands: typer keeps the command name
    r = CliRunner().invoke(app, ["experiment", "obstacle", "--workspace", str(tmp_path), "--controller", "upwind"])
    assert r.exit_code == 2 and "--controller" in r.output and len(r.output.strip().splitlines()) == 1, r.output
