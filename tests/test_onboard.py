"""The drifter's program (hardware/main_loop.py): the watchdog cases in process, on a manual
clock — no fix, a motor link that stops acknowledging (a real ``$MOT`` link on a pty), a stale
policy set (signed too long ago, expired). The program as a process: test_onboard_process.py."""

from __future__ import annotations

import time
from datetime import timedelta
from pathlib import Path

import pytest

from hardware.fixlog import parse_line
from hardware.interfaces import ManualClock
from hardware.main_loop import OnboardConfig, OnboardProgram
from hardware.motor import LineMotor
from tests.onboard_support import LineMotorController, Pty, expire_window, fix_at, install_state, now_s, pack


def _lines(path: Path) -> list[dict]:
    return [parse_line(line) for line in path.read_text().splitlines()]


@pytest.fixture
def rig(tmp_path):
    """An in-process program on a ManualClock: a scripted GPS, a LineMotor on a pty whose far
    end is a $MOT controller thread."""
    made = []

    def make(files, t0, **cfg):
        state = tmp_path / "state"
        install_state(state, files)
        pty = Pty()
        far = LineMotorController(pty)
        far.start()
        clock = ManualClock(t0, 100.0)
        motor = LineMotor(pty.name, full_thrust_m_s=0.6, min_interval_s=0.0, ack_timeout_s=1.0, clock=clock.monotonic)
        prog = OnboardProgram(OnboardConfig(state_dir=state, gps_port="unused", motor_port=pty.name,
                                            motor_protocol="line", drifter="fsn-01", period_s=2.0, **cfg),
                              gps=object(), motor=motor, clock=clock)
        made.append((prog, far, pty))
        return prog, far, clock, t0

    yield make
    for prog, far, pty in made:
        prog.unit.log.close()
        prog.motor.close()
        far.stop()
        pty.close()


def _step(prog, clock, t0, k, ix):
    """Fix number k (2 s apart in GPS time and on the monotonic clock) at column ix."""
    clock.advance(2.0)
    return prog.unit.on_fix(fix_at(t0 + timedelta(seconds=2 * k), ix))


def _acked(prog, far, n, timeout=2.0):
    assert far.wait_for(lambda r: len(r) >= n, timeout)
    end = time.monotonic() + timeout
    while prog.motor._outstanding and time.monotonic() < end:
        prog.motor.poll()
        time.sleep(0.01)


def test_watchdog_no_fix(rig):
    t0 = now_s()
    prog, far, clock, t0 = rig(t0=t0, files=[pack(expire_window(t0), created=t0 - timedelta(hours=1), expires=t0 + timedelta(days=1))])
    assert len(prog.controller.policies) == 1
    cmd = _step(prog, clock, t0, 1, 2.5)
    assert (cmd.mode, cmd.heading_deg, cmd.thrust, cmd.reason) == ("actuate", 90.0, 0.6, "enter_danger")
    _acked(prog, far, 1)
    assert far.received[-1][1:] == (1.0, 90.0)         # full throttle east
    # no fix: fine while the last is at most (2 missed + 1.25) x 2 s = 6.5 s old, then stale_fix, motors off
    outs = []
    for _ in range(5):
        clock.advance(2.0)
        outs.append(prog.unit.on_idle())
    assert outs[:3] == [None] * 3 and outs[3].reason == "stale_fix" and outs[3].thrust == 0.0
    _acked(prog, far, 2)
    assert far.received[-1][1] == 0.0
    prog.unit.log.sync()
    recs = _lines(prog.log_path)
    assert [r["mode"] for r in recs] == ["actuate", "failsafe", "failsafe"]
    assert recs[0]["policy"] == prog.controller.policies[0].policy_id and recs[1]["lat"] is None


def test_watchdog_motor_link(rig):
    t0 = now_s()
    prog, far, clock, t0 = rig(t0=t0, files=[pack(expire_window(t0), created=t0 - timedelta(hours=1), expires=t0 + timedelta(days=1))])
    far.ack.clear()                                     # the motor controller goes silent
    assert _step(prog, clock, t0, 1, 2.5).mode == "actuate"
    assert far.wait_for(lambda r: len(r) >= 1, 2.0)
    cmd = _step(prog, clock, t0, 2, 2.5)                # 2 s unanswered, 1 s allowed
    assert (cmd.mode, cmd.thrust, cmd.reason) == ("failsafe", 0.0, "motor_link")
    assert far.wait_for(lambda r: len(r) >= 2 and r[-1][1] == 0.0, 2.0)   # and it commands motors off
    far.ack.set()
    cmd = _step(prog, clock, t0, 3, 2.5)                # still overdue; off again, answered this time
    assert cmd.reason == "motor_link"
    _acked(prog, far, 3)
    cmd = _step(prog, clock, t0, 4, 2.5)
    assert (cmd.mode, cmd.reason) == ("actuate", "failsafe_cleared")
    assert prog.watchdog.trips == {"motor_link": 1}


@pytest.mark.parametrize("case", ["too_old", "expired"])
def test_watchdog_stale_policy(rig, case):
    t0 = now_s()
    if case == "too_old":   # signed 49 h ago, 48 h allowed
        data = pack(expire_window(t0), created=t0 - timedelta(hours=49), expires=t0 + timedelta(days=1))
    else:                   # expires 11 s after the start
        data = pack(expire_window(t0), created=t0 - timedelta(hours=1), expires=t0 + timedelta(seconds=11))
    prog, far, clock, t0 = rig(t0=t0, files=[data])
    assert len(prog.controller.policies) == 1
    k = 1 if case == "too_old" else 6       # the 6th fix is at t0 + 12 s, after the expiry
    for j in range(1, k):
        assert _step(prog, clock, t0, j, 2.5).mode == "actuate"
        _acked(prog, far, j)                # the link answers before the next fix
    cmd = _step(prog, clock, t0, k, 2.5)
    assert (cmd.mode, cmd.thrust, cmd.reason) == ("failsafe", 0.0, "stale_policy")


def test_policy_reload_switches_sets_and_keeps_one_through_a_bad_read(rig, tmp_path):
    """The agent installs a new set (version 2): the next reload flies it. A slot that cannot be
    read completely (a file gone) keeps the set in memory instead of dropping to no policy."""
    from hardware.main_loop import installed_set
    from tests.onboard_support import install_state

    t0 = now_s()
    one = pack(expire_window(t0), created=t0 - timedelta(hours=1), expires=t0 + timedelta(days=1))
    prog, far, clock, t0 = rig(t0=t0, files=[one])
    first = prog.controller.policies[0].policy_id
    two = pack(expire_window(t0), created=t0 - timedelta(hours=1), expires=t0 + timedelta(days=1), version=2,
               phase="p1")
    install_state(prog.config.state_dir, [two])        # the agent's next install: the other slot
    assert prog.policies.refresh(t0)
    (pol,) = prog.controller.policies
    assert pol.policy_version == 2 and pol.policy_id != first
    _, files = installed_set(prog.config.state_dir)
    files[0].unlink()                                  # the active slot is no longer complete
    assert installed_set(prog.config.state_dir) == (None, [])
    assert not prog.policies.refresh(t0)
    assert prog.controller.policies == (pol,)
    assert _step(prog, clock, t0, 1, 2.5).mode == "actuate"
