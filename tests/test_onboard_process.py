"""``driftnav onboard`` as a real process on two pseudo-terminals — GPS NMEA in at the fix rate,
``$MOT`` commands out to a motor controller that acknowledges — stopped with SIGTERM (motors off
first, the log complete and ending in a ``shutdown`` line) and killed with SIGKILL mid-run (the
restart comes back with the same installed policy set and holds the motors off until its first
good fix)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from datetime import timedelta
from pathlib import Path

import pytest

from hardware.fixlog import parse_line
from hardware.main_loop import installed_set
from tests.onboard_support import LineMotorController, Pty, expire_window, fix_at, install_state, now_s, pack, send_fix

PERIOD = 0.5


def _lines(path: Path) -> list[dict]:
    return [parse_line(line) for line in path.read_text().splitlines()]


class Drifter:
    """``driftnav onboard`` on two ptys, its GPS fed by a thread at PERIOD (GPS time advancing
    with the real clock), its motor link answered by a $MOT controller."""

    def __init__(self, state: Path, gps: Pty, motor: Pty, far: LineMotorController):
        env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
        cmd = [sys.executable, "-c", "import sys; from flows.cli import main; sys.exit(main())", "onboard",
               "--gps", gps.name, "--motor", motor.name, "--motor-protocol", "line", "--state", str(state), "--drifter", "fsn-01",
               "--period", str(PERIOD), "--fsync-every", "5"]
        self.proc = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True)
        self.gps, self.far = gps, far
        self.ready = self.proc.stderr.readline()
        assert self.ready.startswith("onboard fsn-01"), self.ready + self.proc.stderr.read()
        self.column = 2.5
        self._stop = threading.Event()
        self._feeder = None

    def feed(self) -> None:
        def run():
            t0, m0 = now_s(), time.monotonic()
            k = 0
            while not self._stop.is_set():
                send_fix(self.gps, fix_at(t0 + timedelta(seconds=k * PERIOD), self.column))
                k += 1
                self._stop.wait(max(0.0, m0 + k * PERIOD - time.monotonic()))

        self._feeder = threading.Thread(target=run, daemon=True)
        self._feeder.start()

    def stop_feeding(self) -> None:
        self._stop.set()
        if self._feeder:
            self._feeder.join(2.0)

    def wait_exit(self, timeout=15.0) -> tuple[int, str]:
        try:
            rc = self.proc.wait(timeout)
        finally:
            self.stop_feeding()
        return rc, self.proc.stderr.read()


@pytest.fixture
def field(tmp_path):
    t0 = now_s()
    state = tmp_path / "state"
    install_state(state, [pack(expire_window(t0), created=t0 - timedelta(hours=1), expires=t0 + timedelta(days=1))])
    gps, motor = Pty(), Pty()
    far = LineMotorController(motor)
    far.start()
    yield state, gps, motor, far
    far.stop()
    gps.close()
    motor.close()


def test_sigterm_stops_the_motors_first(field):
    state, gps, motor, far = field
    d = Drifter(state, gps, motor, far)
    try:
        assert "policies=1" in d.ready
        assert far.wait_for(lambda r: len(r) >= 1, 5.0) and far.received[0][1] == 0.0   # off at start-up
        d.feed()
        assert far.wait_for(lambda r: any(x[1] == 1.0 for x in r), 10.0)               # actuating east
        n = len(far.received)
        d.proc.send_signal(signal.SIGTERM)
        rc, err = d.wait_exit()
    finally:
        if d.proc.poll() is None:
            d.proc.kill()
    assert rc == 0, err
    assert far.wait_for(lambda r: len(r) > n and r[-1][1] == 0.0, 2.0), far.received[-3:]
    assert "stopped fsn-01" in err and "watchdog=none" in err
    (log,) = (state / "log").glob("*.jsonl")
    recs = _lines(log)
    assert recs[-1]["mode"] == "failsafe" and recs[-1]["reason"] == "shutdown"
    assert "actuate" in {r["mode"] for r in recs}
    assert [r["seq"] for r in recs] == list(range(len(recs)))


def test_sigkill_restart_keeps_the_set_and_motors_off(field):
    state, gps, motor, far = field
    key, _ = installed_set(state)
    d = Drifter(state, gps, motor, far)
    try:
        d.feed()
        assert far.wait_for(lambda r: any(x[1] == 1.0 for x in r), 10.0)
        d.proc.kill()
        d.wait_exit()
        assert far.received[-1][1] == 1.0                     # killed mid-run: nothing sent after
        killed_at = len(far.received)
        d = Drifter(state, gps, motor, far)                    # the restart, no fix yet
        assert "policies=1" in d.ready and installed_set(state)[0] == key
        assert far.wait_for(lambda r: len(r) > killed_at, 5.0)
        assert far.received[killed_at][1] == 0.0               # motors off before any fix
        time.sleep(4 * PERIOD)                                 # no fix: still off (stale_fix)
        assert all(x[1] == 0.0 for x in far.received[killed_at:])
        d.feed()
        assert far.wait_for(lambda r: any(x[1] == 1.0 for x in r[killed_at:]), 10.0)
        d.proc.send_signal(signal.SIGTERM)
        rc, err = d.wait_exit()
        assert rc == 0, err
    finally:
        if d.proc.poll() is None:
            d.proc.kill()
    first, second = sorted((state / "log").glob("*.jsonl"))
    a, b = _lines(first), _lines(second)
    assert a[0]["boot"] != b[0]["boot"] and "actuate" in {r["mode"] for r in a}
    assert b[0]["mode"] == "failsafe" and b[0]["reason"] == "stale_fix"   # the restart's first line
    assert "actuate" in {r["mode"] for r in b} and b[-1]["reason"] == "shutdown"
