"""The motor drivers (hardware/motor.py) over real pseudo-terminals: the ``$MOT`` line protocol
against a far end that checks every checksum, and MAVLink frames parsed by pymavlink's own
parser on the other end — the commands, their acknowledgement, the rate limit, and a link that
stops acknowledging or refuses."""

from __future__ import annotations

import math
import threading
import time

import pytest
from pymavlink import mavutil

from hardware.controller import Command
from hardware.motor import LineMotor, MavlinkMotor, line_checksum, open_motor, parse_line_sentence
from tests.onboard_support import LineMotorController, Pty

ACT = Command("actuate", 90.0, 0.6, "enter_danger")
OFF = Command("drift", None, 0.0, None)


@pytest.fixture
def line_link():
    pty = Pty()
    far = LineMotorController(pty)
    far.start()
    motor = LineMotor(pty.name, full_thrust_m_s=1.2, min_interval_s=0.3, ack_timeout_s=0.4)
    yield motor, far
    motor.close()
    far.stop()
    pty.close()


def test_checksum_is_nmea_xor():
    # the NMEA reference sentence's checksum, computed by hand in the NMEA 0183 spec examples
    assert line_checksum("GPGLL,5300.97914,N,00259.98174,E,125926,A") == "28"
    assert parse_line_sentence("$MOTACK,0.500,90.0*" + line_checksum("MOTACK,0.500,90.0")) == ("MOTACK", ["0.500", "90.0"])
    assert parse_line_sentence("$MOTACK,0.500,90.0*00") is None


def test_line_commands_acknowledged(line_link):
    motor, far = line_link
    motor.apply(ACT)
    assert far.wait_for(lambda r: len(r) >= 1, 2.0)
    assert far.received[0][1:] == (0.5, 90.0)          # 0.6 m/s of 1.2 m/s full thrust
    end = time.monotonic() + 2.0
    while motor._outstanding and time.monotonic() < end:
        motor.poll()
        time.sleep(0.01)
    assert motor.healthy() and motor.acked == 1
    motor.apply(OFF)                                     # motors off is never held back
    assert far.wait_for(lambda r: len(r) >= 2, 2.0) and far.received[1][1:] == (0.0, 0.0)
    assert far.bad == 0


def test_rate_limit_sends_the_latest(line_link):
    motor, far = line_link
    t0 = time.monotonic()
    for h in (10.0, 20.0, 30.0, 40.0):                  # a burst well inside one interval
        motor.apply(Command("actuate", h, 0.6, None))
    assert far.wait_for(lambda r: len(r) >= 1, 2.0)
    time.sleep(0.1)
    assert [r[2] for r in far.received] == [10.0]       # only the first went out
    while time.monotonic() - t0 < 0.35:
        time.sleep(0.02)
    motor.poll()                                         # the interval is over: the held one goes
    assert far.wait_for(lambda r: len(r) >= 2, 2.0)
    assert [r[2] for r in far.received] == [10.0, 40.0]
    assert far.received[1][0] - far.received[0][0] >= 0.3 - 0.02


def test_line_link_that_stops_acknowledging(line_link):
    motor, far = line_link
    far.ack.clear()
    motor.apply(ACT)
    assert far.wait_for(lambda r: len(r) >= 1, 2.0)
    assert motor.healthy()                               # not overdue yet (0.4 s allowed)
    time.sleep(0.5)
    assert not motor.healthy()
    far.ack.set()
    motor.apply(OFF)                # answered: the link is back, the older command superseded
    end = time.monotonic() + 2.0
    while not motor.healthy() and time.monotonic() < end:
        time.sleep(0.02)
    assert motor.healthy() and motor.acked == 1 and motor.sent == 2


class Autopilot(threading.Thread):
    """An ArduPilot Rover's side of the link, on the master of a pty: pymavlink's parser reads
    the drifter's frames; COMMAND_LONGs are answered with COMMAND_ACK (``result``), a
    DO_SET_MODE changes the mode its HEARTBEAT reports."""

    def __init__(self, pty: Pty):
        super().__init__(daemon=True)
        self.pty = pty
        self.mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.result = mavutil.mavlink.MAV_RESULT_ACCEPTED
        self.answer = True
        self.mode = 0
        self.commands: list[tuple[int, tuple]] = []
        self.targets: list = []          # SET_ATTITUDE_TARGET: (type_mask, q, thrust)
        self.heartbeats: list = []
        self.running = True

    def _send(self, msg) -> None:
        self.pty.write(msg.pack(self.mav))

    def run(self) -> None:
        ml = mavutil.mavlink
        while self.running:
            data = self.pty.read(0.05)
            for msg in (self.mav.parse_buffer(data) or []) if data else []:
                if msg.get_type() == "HEARTBEAT":
                    self.heartbeats.append(msg)
                elif msg.get_type() == "SET_ATTITUDE_TARGET":
                    assert (msg.target_system, msg.target_component) == (1, 1)
                    self.targets.append((msg.type_mask, list(msg.q), msg.thrust))
                elif msg.get_type() == "COMMAND_LONG":
                    assert (msg.target_system, msg.target_component) == (1, 1)
                    self.commands.append((msg.command, (msg.param1, msg.param2, msg.param3)))
                    if msg.command == ml.MAV_CMD_DO_SET_MODE and self.result == ml.MAV_RESULT_ACCEPTED:
                        self.mode = int(msg.param2)
                    if self.answer:
                        self._send(self.mav.command_ack_encode(msg.command, self.result))
                        self._send(self.mav.heartbeat_encode(ml.MAV_TYPE_SURFACE_BOAT, ml.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                             ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, self.mode,
                                                             ml.MAV_STATE_ACTIVE))

    def wait(self, pred, timeout: float = 2.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return True
            time.sleep(0.02)
        return False


def _settle(motor, timeout=2.0):
    end = time.monotonic() + timeout
    while motor._outstanding and time.monotonic() < end:
        motor.poll()
        time.sleep(0.01)


def _heading_deg(q) -> float:
    """Yaw of a quaternion (w, x, y, z) as a compass heading, degrees."""
    w, x, y, z = q
    return math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))) % 360.0


def test_mavlink_frames_parsed_by_pymavlink():
    ml = mavutil.mavlink
    pty = Pty()
    ap = Autopilot(pty)
    ap.start()
    motor = open_motor("mavlink", pty.name, full_thrust_m_s=1.2, min_interval_s=0.0, ack_timeout_s=0.5)
    assert isinstance(motor, MavlinkMotor)
    request_heartbeat = (ml.MAV_CMD_REQUEST_MESSAGE, (float(ml.MAVLINK_MSG_ID_HEARTBEAT), 0.0, 0.0))
    try:
        motor.apply(ACT)
        assert ap.wait(lambda: len(ap.commands) >= 2 and ap.targets)
        # not in GUIDED yet: ask for it (custom mode 15); heading 90 at 0.6 of 1.2 m/s; the acknowledged probe
        assert ap.commands[0] == (ml.MAV_CMD_DO_SET_MODE, (float(ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), 15.0, 0.0))
        assert ap.commands[1] == request_heartbeat
        mask, q, thrust = ap.targets[0]
        assert mask == 39 and _heading_deg(q) == pytest.approx(90.0, abs=1e-4) and thrust == pytest.approx(0.5)
        assert math.hypot(*q) == pytest.approx(1.0, abs=1e-6)       # a unit quaternion
        _settle(motor)
        assert motor.healthy() and motor.autopilot_mode == 15 and motor.acked == 2
        assert ap.heartbeats and ap.heartbeats[0].type == ml.MAV_TYPE_ONBOARD_CONTROLLER
        motor.apply(Command("actuate", 270.0, 1.2, None))   # in GUIDED now: target + probe only
        assert ap.wait(lambda: len(ap.commands) >= 3 and len(ap.targets) >= 2)
        time.sleep(0.1)
        assert ap.commands[2:] == [request_heartbeat]
        assert _heading_deg(ap.targets[1][1]) == pytest.approx(270.0, abs=1e-4) and ap.targets[1][2] == pytest.approx(1.0)
        motor.apply(OFF)                                     # motors off: HOLD (custom mode 4), no target
        assert ap.wait(lambda: len(ap.commands) >= 4)
        assert ap.commands[3] == (ml.MAV_CMD_DO_SET_MODE, (1.0, 4.0, 0.0)) and len(ap.targets) == 2
        _settle(motor)
        assert motor.healthy()
        ap.result = ml.MAV_RESULT_DENIED                     # e.g. disarmed: refused, not healthy
        motor.apply(OFF)
        assert ap.wait(lambda: len(ap.commands) >= 5)
        _settle(motor)
        assert not motor.healthy() and motor.refused is not None
        ap.result, ap.answer = ml.MAV_RESULT_ACCEPTED, False  # then silence: overdue
        motor.apply(ACT)
        assert ap.wait(lambda: len(ap.commands) >= 6)
        time.sleep(0.6)
        assert not motor.healthy()
    finally:
        ap.running = False
        ap.join(2.0)
        motor.close()
        pty.close()


def test_cli_mounts_the_drifter_command_alone_then_the_rest():
    """``driftnav onboard`` mounts only its own group and imports none of the shore's
    libraries (a drifter's boot); a later command in the same process still finds every group."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    script = """
import contextlib, io, json, sys
from flows import cli
with contextlib.redirect_stdout(io.StringIO()):
    a = cli.main(["onboard", "--help"])
mounted = sorted(cli._STATE["mounted"])
shore = sorted(m for m in ("pandas", "xarray", "prefect", "numba", "catalog", "fastapi") if m in sys.modules)
out = io.StringIO()
with contextlib.redirect_stdout(out):
    b = cli.main(["--help"])
print(json.dumps([a, mounted, shore, b, out.getvalue()]))
"""
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    a, mounted, shore, b, out = json.loads(r.stdout.splitlines()[-1])
    assert (a, mounted, shore, b) == (0, ["flows.cmd_drifter"], [], 0)
    assert all(w in out for w in ("catalog", "simulate", "onboard", "agent"))
