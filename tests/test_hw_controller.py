"""The on-board controller on hand-made V maps (hardware/controller.py): the transitions of the
paper's Fig. 5, hysteresis, each failsafe cause, the phase switch at a window boundary, the
0/360° bearing interpolation, and the fix log it writes.

The test channel (UTM 10N, 10 m cells, 20 columns x 10 rows): column 0 and 19 are land (avoid,
in T_shore); V_shore = 100 s x column (D = columns 1..3 at the 300 s threshold); T_center =
columns 9..11, V_center = 4 s per column beyond it (L = columns 7..13 at the 8 s threshold);
bearing 90° (east) west of the centre, 270° east of it. All policies go through the real
encode -> decode path."""

from __future__ import annotations

from datetime import datetime, timedelta, timezone

import numpy as np
import pytest

from hardware import policy_file as pf
from hardware.controller import FAILSAFE_REASONS, Command, Controller, ControllerConfig, nearest_water
from hardware.fixlog import parse_line
from hardware.geodesy import from_utm, utm_zone
from hardware.gps import GpsFix
from hardware.interfaces import ManualClock, RecordingMotors
from hardware.onboard import FixLogWriter, OnboardUnit
from tests import hw_support as S

X0, Y0, DX, NX, NY = 629000.0, 4232000.0, 10.0, 20, 10
ZONE = utm_zone(32610)
T0 = datetime(2026, 6, 3, 7, 0, tzinfo=timezone.utc)


def _maps():
    ix = np.broadcast_to(np.arange(NX), (NY, NX)).astype(float)
    avoid = (ix == 0) | (ix == NX - 1)
    v_shore = np.where(avoid, 0.0, 100.0 * ix)
    v_shore = np.where(ix >= 10, 100.0 * (NX - 1 - ix), v_shore)
    t_center = (ix >= 9) & (ix <= 11)
    v_center = np.where(t_center, 0.0, 4.0 * np.maximum(0, np.abs(ix - 10) - 1))
    v_center = np.where(avoid, np.inf, v_center)
    bearing = np.where(ix < 10, 90.0, 270.0)
    bearing = np.where(t_center | avoid, np.nan, bearing)
    return dict(v_shore=v_shore, v_center=v_center, bearing=bearing, t_shore=avoid.copy(),
                t_center=t_center, avoid=avoid)


def _policy(windows, *, edit=None, version=1, phase="p0"):
    from tasks.grid import Grid
    from tasks.solve.policy import assemble_policy
    from tasks.vocab import PolicyParams, TidePhase

    m = _maps()
    if edit:
        edit(m)
    grid = Grid("EPSG:32610", X0, Y0, DX, DX, NX, NY)
    (a, b) = windows[0]
    ds = assemble_policy(grid=grid, v_shore=m["v_shore"], v_center=m["v_center"], bearing_deg=m["bearing"],
                         t_shore=m["t_shore"], t_center=m["t_center"], avoid=m["avoid"],
                         params=PolicyParams(), tide_phase=TidePhase(phase, a, a, b), path_variant="west",
                         region_id="test")
    ds.attrs["windows"] = __import__("json").dumps([[u.isoformat(), v.isoformat()] for u, v in windows])
    data = pf.encode(ds, signing_key=S.signing_key(), policy_version=version, expires=S.EXPIRES, created=S.CREATED)
    return pf.decode(data, trusted_keys=[S.signing_key()], now=T0)


@pytest.fixture(scope="module")
def policy():
    return _policy([(T0, T0 + timedelta(hours=2))])


class Walk:
    """Feeds fixes at 2 s steps with a consistent monotonic clock."""

    def __init__(self, ctl: Controller, t=T0):
        self.ctl, self.t, self.mono = ctl, t, 100.0

    def fix(self, ix: float, iy: float = 5.0, *, dt=2.0, dmono=None, **kw) -> Command:
        self.t += timedelta(seconds=dt)
        self.mono += dt if dmono is None else dmono
        x, y = X0 + ix * DX, Y0 + iy * DX
        lat, lon = from_utm(x, y, ZONE)
        args = dict(t=self.t, lat=lat, lon=lon, fix=1, sats=9, hdop=0.9)
        args.update(kw)
        return self.ctl.step(GpsFix(**args), self.mono)


def test_fig5_transitions(policy):
    w = Walk(Controller([policy]))
    seq = [(6.5, "drift", None), (4.5, "drift", None), (3.5, "actuate", "enter_danger"),
           (4.5, "actuate", None), (6.5, "actuate", None), (7.5, "drift", "reached_target"),
           (5.5, "drift", None), (2.5, "actuate", "enter_danger"), (12.5, "drift", "reached_target"),
           (16.5, "actuate", "enter_danger"), (15.5, "actuate", None), (13.5, "drift", "reached_target")]
    for ix, mode, reason in seq:
        c = w.fix(ix)
        assert (c.mode, c.reason) == (mode, reason), ix
        if mode == "actuate":
            assert c.thrust == pytest.approx(0.6)            # ā from the policy file
            assert c.heading_deg == pytest.approx(90.0 if ix < 10 else 270.0)
        else:
            assert c.thrust == 0.0 and c.heading_deg is None


def test_hysteresis_no_chattering(policy):
    """A fix dithering ±1.5 m about the edge of D (column 3/4 face) for 200 fixes: one switch on,
    no switch off (L is 30 m away); dithering at the L edge while drifting changes nothing."""
    rng = np.random.default_rng(3)
    w = Walk(Controller([policy]))
    modes = [w.fix(4.0 + rng.uniform(-0.15, 0.15)).mode for _ in range(200)]
    changes = sum(a != b for a, b in zip(modes, modes[1:]))
    assert modes[-1] == "actuate" and changes <= 1
    w.fix(8.0)  # into L: drift
    modes = [w.fix(7.0 + rng.uniform(-0.15, 0.15)).mode for _ in range(200)]
    assert set(modes) == {"drift"}


def _clears(w: Walk, mode="drift"):
    c = w.fix(6.5)
    assert c.mode == mode and c.reason == "failsafe_cleared"


def test_failsafe_fix_quality(policy):
    w = Walk(Controller([policy]))
    w.fix(6.5)
    for kw, reason in ((dict(lat=None, lon=None, fix=0), "no_fix"), (dict(fix=0), "no_fix"),
                       (dict(sats=2), "no_fix"), (dict(hdop=9.0), "bad_hdop"), (dict(hdop=None), "bad_hdop")):
        c = w.fix(6.5, **kw)
        assert c == Command("failsafe", None, 0.0, reason)
        _clears(w)


def test_failsafe_clock_jump_and_stale(policy):
    ctl = Controller([policy])
    w = Walk(ctl)
    w.fix(6.5)
    assert w.fix(6.5, dt=3600.0, dmono=2.0).reason == "clock_jump"     # GPS time jumps an hour
    _clears(w)
    assert w.fix(6.5, dt=-2.0, dmono=2.0).reason == "clock_jump"       # and back
    _clears(w)
    # stale: 2 periods missed is tolerated, more is not
    assert ctl.idle(w.mono + 2 * 2.0 + 1.0) is None
    c = ctl.idle(w.mono + 3 * 2.0 + 1.0)
    assert c == Command("failsafe", None, 0.0, "stale_fix")
    c = w.fix(6.5, dt=8.0)                                              # the GPS comes back
    assert c.mode == "drift" and c.reason == "failsafe_cleared"
    assert Controller([policy]).idle(0.0).reason == "stale_fix"        # never had a fix


def test_failsafe_policy_grid_land(policy):
    w = Walk(Controller([policy]))
    w.fix(6.5)
    assert w.fix(6.5, iy=25.0).reason == "outside_grid"
    _clears(w)
    inland = Walk(Controller([policy], config=ControllerConfig(bank_cells=0)))   # no bank band: all land
    inland.fix(6.5)
    assert inland.fix(0.5).reason == "on_land"
    _clears(inland)
    late = Walk(Controller([policy]), t=T0 + timedelta(hours=2))        # window is over
    assert late.fix(6.5).reason == "no_policy"
    assert Walk(Controller([])).fix(6.5).reason == "no_policy"          # nothing installed
    expired = Walk(Controller([policy]), t=S.EXPIRES)
    assert expired.fix(6.5).reason == "no_policy"


def test_failsafe_nan_and_no_bearing_keep_motors_off():
    def edit(m):
        m["v_shore"][5, 5] = np.nan
        m["bearing"][:, 2] = np.nan
    pol = _policy([(T0, T0 + timedelta(hours=2))], edit=edit)
    w = Walk(Controller([pol]))
    w.fix(6.5)
    assert w.fix(5.5).reason == "nan_at_cell"
    _clears(w)
    assert w.fix(3.5).reason == "enter_danger"
    c = w.fix(2.5)                                      # actuating, but the bearing is NaN here
    assert c == Command("failsafe", None, 0.0, "no_bearing")
    c = w.fix(3.5)                                      # back on a good bearing: still actuating
    assert c.mode == "actuate" and c.reason == "failsafe_cleared" and c.heading_deg == pytest.approx(90.0)
    assert set(FAILSAFE_REASONS) >= {"no_fix", "bad_hdop", "clock_jump", "stale_fix", "no_policy",
                                     "outside_grid", "on_land", "nan_at_cell", "no_bearing"}


def test_phase_switch_at_window_boundary():
    b = T0 + timedelta(hours=1)
    first = _policy([(T0, b)], phase="p0")
    second = _policy([(b, T0 + timedelta(hours=2))], phase="p1",
                     edit=lambda m: m["bearing"].__setitem__((slice(None), slice(1, 9)), 45.0))
    w = Walk(Controller([second, first]), t=b - timedelta(seconds=6))
    assert w.fix(3.5).reason == "enter_danger"
    c = w.fix(3.5)                                              # b - 2 s
    assert c.heading_deg == pytest.approx(90.0) and w.ctl.last.policy_id == first.policy_id
    c = w.fix(3.5)                                              # exactly b: the next window
    assert c.heading_deg == pytest.approx(45.0) and c.reason == "policy_switch"
    assert w.ctl.last.policy_id == second.policy_id and c.mode == "actuate"
    # a newer version of the same window wins over the older one
    newer = _policy([(b, T0 + timedelta(hours=2))], version=2, phase="p1",
                    edit=lambda m: m["bearing"].__setitem__((slice(None), slice(1, 9)), 60.0))
    w.ctl.install([first, second, newer])
    assert w.fix(3.5).heading_deg == pytest.approx(60.0)


def test_bearing_interpolated_as_unit_vectors():
    def edit(m):
        m["bearing"][:, 1:9] = np.where(np.arange(1, 9) % 2 == 0, 350.0, 10.0)
    pol = _policy([(T0, T0 + timedelta(hours=2))], edit=edit)
    w = Walk(Controller([pol]))
    w.fix(3.5)
    # cell centres of columns 2 (350°) and 3 (10°) are at ix 2.5 and 3.5: halfway -> 0° (north)
    h = w.fix(3.0).heading_deg
    assert min(h, 360 - h) < 1e-6
    # a quarter of the way from 350° to 10°: the unit-vector mean lies at 355.0° ± 0.1°
    # (the numeric mean 0.75*350 + 0.25*10 = 265° would send the drifter west)
    h = w.fix(2.75).heading_deg
    expect = np.degrees(np.arctan2(0.5 * np.sin(np.radians(-10)), np.cos(np.radians(10)))) % 360
    assert h == pytest.approx(expect, abs=1e-6) and abs(h - 355.0) < 0.1


def test_fix_log_lines(tmp_path, policy):
    clock = ManualClock(T0)
    unit = OnboardUnit(Controller([policy]), RecordingMotors(), clock, FixLogWriter(tmp_path, "fsn-01", fsync_every=4))
    t = T0
    for ix in (6.5, 3.5, 3.5, 7.5):
        t += timedelta(seconds=2)
        clock.advance(2.0)
        lat, lon = from_utm(X0 + ix * DX, Y0 + 5 * DX, ZONE)
        unit.on_fix(GpsFix(t, lat, lon, 1, 9, 0.8))
    clock.advance(10.0)
    assert unit.on_idle().reason == "stale_fix"
    unit.log.close()
    lines = unit.log.path.read_text().splitlines()
    recs = [parse_line(s) for s in lines]
    assert [r["seq"] for r in recs] == [0, 1, 2, 3, 4]
    assert [r["mode"] for r in recs] == ["drift", "actuate", "actuate", "drift", "failsafe"]
    assert [r["reason"] for r in recs] == [None, "enter_danger", None, "reached_target", "stale_fix"]
    assert recs[1]["heading"] == 90.0 and recs[1]["thrust"] == 0.6 and recs[1]["policy"] == policy.policy_id
    assert recs[1]["x"] == pytest.approx(X0 + 35.0, abs=1e-6) and recs[4]["lat"] is None
    assert all(r["drifter"] == "fsn-01" and r["boot"] == unit.log.boot for r in recs)
    assert unit.motors.last.mode == "failsafe"


def test_onboard_code_imports_no_shore_libraries():
    """What runs on the drifter loads numpy, cryptography, zstandard, pynmea2, pyserial and the
    standard library only: no xarray, pandas, prefect, dask, pyproj, scipy, numba."""
    import subprocess
    import sys

    code = ("import sys; import hardware.policy_file, hardware.controller, hardware.gps, hardware.onboard, "
            "hardware.interfaces, hardware.geodesy; "
            "print(sorted(m for m in ('xarray', 'pandas', 'prefect', 'dask', 'pyproj', 'scipy', 'numba', 'tasks') "
            "if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


# --- near the bank: drive back to the water, not motors off (SPEC §6) ----------------------------

BANK = 6             # land (avoid, in T_shore) is columns 0..5 of the bank channel, water from 6


def _bank_maps(m):
    """A wide west bank: land columns 0..5; V_shore 250 s at column 6, 550 s at 7 (D is one column,
    a current pushing to the bank), T_center columns 13..15, L columns 11..17, bearing east
    west of the centre."""
    ix = np.broadcast_to(np.arange(NX), (NY, NX)).astype(float)
    land = ix < BANK
    m["avoid"], m["t_shore"] = land.copy(), land.copy()
    m["v_shore"] = np.where(land, 0.0, 250.0 + 300.0 * (ix - BANK))
    m["t_center"] = (ix >= 13) & (ix <= 15)
    m["v_center"] = np.where(land, np.inf, np.where(m["t_center"], 0.0, 4.0 * np.maximum(0, np.abs(ix - 14) - 1)))
    m["bearing"] = np.where(land | m["t_center"], np.nan, np.where(ix < 14, 90.0, 270.0))


@pytest.fixture(scope="module")
def bank_policy():
    return _policy([(T0, T0 + timedelta(hours=2))], edit=_bank_maps)


def test_nearest_water_is_the_nearest_cell_centre_within_the_band():
    rng = np.random.default_rng(3)
    avoid = rng.random((12, 15)) < 0.6
    row, col = nearest_water(avoid, 3)
    jj, ii = np.indices(avoid.shape)
    wj, wi = np.nonzero(~avoid)
    for j, i in zip(*np.nonzero(avoid)):                       # brute force over every water cell
        d2 = (wj - j) ** 2 + (wi - i) ** 2
        if d2.min() <= 9:
            assert (row[j, i] - j) ** 2 + (col[j, i] - i) ** 2 == d2.min()
            assert not avoid[row[j, i], col[j, i]]
        else:
            assert row[j, i] == -1 and col[j, i] == -1
    assert (row[~avoid] == -1).all()


def test_noisy_fixes_along_a_bank_drive_back_to_the_water(bank_policy):
    """Fixes scattered along the bank (GPS noise of a drifter in the water beside it): those on
    land within 3 cells of the water give full thrust toward the water (east), those deeper
    inland the motors-off failsafe; a passive drifter never actuates."""
    rng = np.random.default_rng(7)
    w = Walk(Controller([bank_policy]))
    w.fix(8.5)
    for _ in range(200):
        ix, iy = BANK + rng.normal(0.0, 1.5), rng.uniform(0.5, NY - 0.5)
        c = w.fix(ix, iy)
        if ix < BANK - 3:                                   # more than 3 cells inland
            assert c == Command("failsafe", None, 0.0, "on_land")
        elif ix < BANK:                                     # the land band next to the water
            assert (c.mode, c.reason, c.thrust) == ("actuate", "leave_bank", pytest.approx(0.6))
            assert c.heading_deg == pytest.approx(90.0, abs=45.0 / (BANK - ix + 0.5) + 1e-9)
        elif ix < BANK + 1:                                  # D: actuate toward the centre
            assert c.mode == "actuate" and c.heading_deg == pytest.approx(90.0)
        else:                                               # between D and L: as before
            assert c.mode in ("drift", "actuate") and c.thrust in (0.0, pytest.approx(0.6))
    passive = Walk(Controller([bank_policy], config=ControllerConfig(motors_enabled=False)))
    assert passive.fix(BANK - 0.5).reason == "on_land"


def _fast_river(policy, config, seed: int, steps: int = 900) -> bool:
    """A drifter beside the bank of a fast river: the current along the bank (irrelevant to the
    cross-bank motion) and a 0.5 m/s cross push toward the bank, which the 0.6 m/s thrust beats
    by 0.1 m/s only; GPS noise 10 m (one cell). Integrated across the bank (x only: the maps do
    not vary along it), 2 s per fix. True when the drifter grounds (reaches the land face)."""
    rng = np.random.default_rng(seed)
    w = Walk(Controller([policy], config=config))
    x = BANK + 1.5                                          # cells, true position
    for _ in range(steps):
        c = w.fix(x + rng.normal(0.0, 1.0))
        vx = -0.5 + (c.thrust * np.sin(np.radians(c.heading_deg)) if c.thrust else 0.0)
        x += vx * 2.0 / DX
        if x < BANK:
            return True
    return False


def test_a_fast_river_grounds_with_motors_off_on_land_and_not_with_leave_bank(bank_policy):
    seeds = range(10)
    new = [_fast_river(bank_policy, ControllerConfig(), s) for s in seeds]
    old = [_fast_river(bank_policy, ControllerConfig(bank_cells=0), s) for s in seeds]
    assert sum(new) == 0
    assert sum(old) >= 5


def test_a_deeper_return_level_ends_the_actuation_inside_the_centre_strip(policy):
    """return_v_center_s = 0: the actuation that D started goes on through L (columns 7-8) and
    ends in T_center (column 9, V_center = 0); the danger edge and the drift after it are
    SPEC §6's. With the default (None) the same walk stops at L's edge (column 7)."""
    from hardware.controller import ControllerConfig

    deep = Walk(Controller([policy], config=ControllerConfig(return_v_center_s=0.0)))
    seq = [(3.5, "actuate", "enter_danger"), (6.5, "actuate", None), (7.5, "actuate", None),
           (8.5, "actuate", None), (9.5, "drift", "reached_target"), (7.5, "drift", None),
           (5.5, "drift", None), (3.5, "actuate", "enter_danger")]
    for ix, mode, reason in seq:
        c = deep.fix(ix)
        assert (c.mode, c.reason) == (mode, reason), ix
    paper = Walk(Controller([policy]))
    assert [paper.fix(ix).mode for ix in (3.5, 6.5, 7.5)] == ["actuate", "actuate", "drift"]
