"""The drifter's motor output: one driver interface, two protocols, every command rate-limited
and acknowledged.

:class:`MotorDriver` holds what both share: ``apply(command)`` takes a
:class:`hardware.controller.Command` (thrust m/s along a compass heading, degrees clockwise
from grid north; motors off unless actuating), sends at most one command per
``min_interval_s`` (a newer set-point waits for the interval and is sent by ``poll``; motors off
is never held back), and re-sends the set-point at every ``apply`` so the far end's own
command timeout never trips while the drifter is alive. Each command sent must be acknowledged
within ``ack_timeout_s``; :meth:`MotorDriver.healthy` is False while one is overdue or the far
end refused the last one — the on-board program's watchdog then holds the motors off
(``motor_link`` failsafe) and keeps sending "off" until an acknowledgement comes back.

Protocols (docs/onboard.md has the wiring and the autopilot set-up):

``line`` (:class:`LineMotor`), for a bare motor controller, ASCII over a serial port, NMEA-style
checksum (XOR of the bytes between ``$`` and ``*``, two upper-case hex digits)::

    drifter -> motor   $MOT,<throttle 0..1, 3 decimals>,<bearing deg 0..360, 1 decimal>*CS\\r\\n
    motor -> drifter   $MOTACK,<throttle>,<bearing>*CS\\r\\n     (the values it applied, echoed)

    throttle = thrust / full_thrust_m_s, clipped to [0, 1]; motors off = throttle 0.000.

``mavlink`` (:class:`MavlinkMotor`), for an ArduPilot Rover autopilot (boat frame), over
pymavlink: actuate = ``SET_ATTITUDE_TARGET`` (type_mask 39: attitude + throttle; the quaternion's
yaw is the heading, ``thrust`` = speed / ``full_thrust_m_s``, Rover's fraction of WP_SPEED), which
Rover flies in GUIDED mode (the driver asks for GUIDED with ``MAV_CMD_DO_SET_MODE`` first while the
autopilot's heartbeat reports another mode); motors off = ``MAV_CMD_DO_SET_MODE`` HOLD (Rover's HOLD
sets throttle and steering to zero: the boat drifts). SET_ATTITUDE_TARGET has no answer in MAVLink,
so each one goes out with a ``COMMAND_LONG(MAV_CMD_REQUEST_MESSAGE, HEARTBEAT)``: its
``COMMAND_ACK`` is the acknowledgement (the autopilot is there and executing this link's commands)
and the heartbeat it brings says the mode. MAV_CMD_NAV_SET_YAW_SPEED would be acknowledged by
itself, but ArduPilot 4.6 builds without it; MANUAL_CONTROL and RC_CHANNELS_OVERRIDE are not
acknowledged and would leave the heading loop to this computer. Rover stops by itself when no
attitude target came for GUID_TIMEOUT (3 s), a second failsafe behind this one.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from typing import Callable

import serial

from hardware.controller import Command

MOTOR_PROTOCOLS = ("mavlink", "line")


def line_checksum(body: str) -> str:
    """XOR of the characters of ``body`` (between ``$`` and ``*``), two upper-case hex digits."""
    c = 0
    for ch in body:
        c ^= ord(ch)
    return f"{c:02X}"


def parse_line_sentence(line: str | bytes) -> tuple[str, list[str]] | None:
    """``$TAG,f1,f2*CS`` -> (TAG, [f1, f2]) when the checksum holds, else None."""
    if isinstance(line, bytes):
        line = line.decode("ascii", errors="replace")
    line = line.strip()
    if not line.startswith("$") or "*" not in line:
        return None
    body, _, cs = line[1:].rpartition("*")
    if cs.upper() != line_checksum(body):
        return None
    tag, *fields = body.split(",")
    return tag, fields


class MotorDriver(ABC):
    """Rate limit, acknowledgement tracking and health shared by the protocol drivers.

    A subclass implements ``_send(setpoint) -> key`` (write one command; the key names what
    acknowledges it), ``_receive() -> list[(key, accepted)]`` (acknowledgements read since the
    last call, without blocking) and ``close``. A set-point is (on, heading_deg, thrust_m_s).
    ``clock``: monotonic seconds (injectable for tests)."""

    def __init__(self, *, min_interval_s: float = 0.5, ack_timeout_s: float = 2.0,
                 clock: Callable[[], float] = time.monotonic):
        if not min_interval_s >= 0 or not ack_timeout_s > 0:
            raise ValueError("min_interval_s must be >= 0 and ack_timeout_s > 0")
        self.min_interval_s, self.ack_timeout_s, self.clock = float(min_interval_s), float(ack_timeout_s), clock
        self._wanted: tuple | None = None
        self._pending = False
        self._last_send = -float("inf")
        # key -> [first, last]: when the oldest unacknowledged send of it went out, and the latest
        self._outstanding: dict[object, list] = {}
        self.refused: object = None  # key of the last refused command, until one is accepted
        self.sent = self.acked = 0

    @staticmethod
    def setpoint(command) -> tuple:
        on = (command.mode == "actuate" and command.heading_deg is not None and command.thrust > 0)
        return (True, float(command.heading_deg) % 360.0, float(command.thrust)) if on else (False, None, 0.0)

    def apply(self, command) -> None:
        """Drive the motors to ``command`` (see the module docstring for the rate limit)."""
        self._wanted = self.setpoint(command)
        self._pending = True
        self.poll()

    def poll(self) -> None:
        """Read acknowledgements; send the held set-point once the rate limit allows."""
        for key, ok in self._receive():
            self.acked += 1
            self.refused = None if ok else key
            sent = self._outstanding.get(key)
            if sent is not None:  # it answers: what went out before it is answered too (superseded)
                for k in [k for k, (first, _) in self._outstanding.items() if first <= sent[1]]:
                    del self._outstanding[k]
        if not self._pending or self._wanted is None:
            return
        now = self.clock()
        if self._wanted[0] and now - self._last_send < self.min_interval_s:
            return
        key = self._send(self._wanted)
        self.sent += 1
        self._last_send = now
        self._sent(key, now)
        self._pending = False

    def _sent(self, key, now: float) -> None:
        self._outstanding.setdefault(key, [now, now])[1] = now

    def healthy(self) -> bool:
        """False while a command is unacknowledged for longer than ``ack_timeout_s`` or the far
        end refused the last one."""
        self.poll()
        now = self.clock()
        late = any(now - first > self.ack_timeout_s for first, _ in self._outstanding.values())
        return not late and self.refused is None

    def stop(self, wait_s: float = 1.0) -> bool:
        """Motors off now, waiting up to ``wait_s`` seconds for the acknowledgement (SIGTERM,
        start-up); True when it came."""
        self.apply(Command("failsafe", None, 0.0, "shutdown"))
        deadline = time.monotonic() + wait_s
        while self._outstanding and time.monotonic() < deadline:
            time.sleep(0.01)
            self.poll()
        return not self._outstanding

    @abstractmethod
    def _send(self, setpoint: tuple):
        """Put ``setpoint`` on the link; return the key its acknowledgement will carry."""

    @abstractmethod
    def _receive(self) -> list:
        """The acknowledgements waiting on the link: ``[(key, accepted: bool), ...]``."""

    @abstractmethod
    def close(self) -> None:
        """Release the port."""


class LineMotor(MotorDriver):
    """The ``$MOT`` ASCII protocol (module docstring) on a serial port (pyserial: a device such
    as ``/dev/ttyAMA0``, or any pyserial URL). ``full_thrust_m_s``: the drifter's speed through
    the water at throttle 1 — the commanded thrust (m/s) is divided by it."""

    def __init__(self, port: str, *, baudrate: int = 57600, full_thrust_m_s: float = 0.6, serial_port=None, **kw):
        super().__init__(**kw)
        if not full_thrust_m_s > 0:
            raise ValueError(f"full_thrust_m_s must be > 0 m/s, got {full_thrust_m_s}")
        self.full_thrust_m_s = float(full_thrust_m_s)
        self.port = serial_port if serial_port is not None else serial.serial_for_url(port, baudrate=baudrate, timeout=0)
        self._buf = b""
        self.bad_lines = 0

    def sentence(self, setpoint: tuple) -> tuple[str, tuple[str, str]]:
        on, heading, thrust = setpoint
        throttle = min(1.0, max(0.0, thrust / self.full_thrust_m_s)) if on else 0.0
        fields = (f"{throttle:.3f}", f"{heading if on else 0.0:.1f}")
        body = "MOT," + ",".join(fields)
        return f"${body}*{line_checksum(body)}\r\n", fields

    def _send(self, setpoint: tuple):
        text, fields = self.sentence(setpoint)
        self.port.write(text.encode("ascii"))
        return fields

    def _receive(self) -> list:
        waiting = self.port.in_waiting
        if waiting:
            self._buf += self.port.read(waiting)
        out = []
        while b"\n" in self._buf:
            line, self._buf = self._buf.split(b"\n", 1)
            if not line.strip():
                continue
            msg = parse_line_sentence(line)
            if msg is None or msg[0] != "MOTACK" or len(msg[1]) != 2:
                self.bad_lines += 1
                continue
            out.append((tuple(msg[1]), True))
        return out

    def close(self) -> None:
        self.port.close()


# ArduPilot Rover's custom modes (ArduPilot/Rover/mode.h)
ROVER_MODES = {"MANUAL": 0, "HOLD": 4, "GUIDED": 15}
ATTITUDE_AND_THROTTLE = 0b00100111  # SET_ATTITUDE_TARGET type_mask 39: ArduPilot Rover's "attitude + throttle"


class MavlinkMotor(MotorDriver):
    """Heading + speed to an ArduPilot Rover autopilot over MAVLink (module docstring).

    ``port``: a serial device or any pymavlink connection string; ``source_system`` /
    ``source_component``: this computer's MAVLink address (default 1 / 191, an onboard
    computer on the autopilot's system); ``full_thrust_m_s``: the autopilot's WP_SPEED (m/s),
    the speed of SET_ATTITUDE_TARGET's thrust 1. The autopilot's address and mode are read from its
    HEARTBEAT; a heartbeat of ours goes out every second (the autopilot's GCS failsafe watches
    it)."""

    def __init__(self, port: str, *, baudrate: int = 57600, full_thrust_m_s: float = 0.6, source_system: int = 1,
                 source_component: int = 191, target_system: int = 1, target_component: int = 1, connection=None,
                 **kw):
        from pymavlink import mavutil  # heavy (loads a dialect, ~0.3 s), and only a MAVLink drifter needs it

        super().__init__(**kw)
        if not full_thrust_m_s > 0:
            raise ValueError(f"full_thrust_m_s must be > 0 m/s (the autopilot's WP_SPEED), got {full_thrust_m_s}")
        self.full_thrust_m_s = float(full_thrust_m_s)
        self.mavutil = mavutil
        self.ml = mavutil.mavlink
        self.conn = connection if connection is not None else mavutil.mavlink_connection(
            port, baud=baudrate, source_system=source_system, source_component=source_component, autoreconnect=False)
        self.target = (int(target_system), int(target_component))
        self.autopilot_mode: int | None = None
        self._last_heartbeat = -float("inf")

    def _heartbeat(self) -> None:
        now = self.clock()
        if now - self._last_heartbeat >= 1.0:
            self.conn.mav.heartbeat_send(self.ml.MAV_TYPE_ONBOARD_CONTROLLER, self.ml.MAV_AUTOPILOT_INVALID, 0, 0,
                                         self.ml.MAV_STATE_ACTIVE)
            self._last_heartbeat = now

    def _command(self, command: int, *params: float) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.target[0], self.target[1], command, 0, *p)
        return command

    def _send(self, setpoint: tuple):
        self._heartbeat()
        on, heading, thrust = setpoint
        custom = self.ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if not on:
            return self._command(self.ml.MAV_CMD_DO_SET_MODE, custom, ROVER_MODES["HOLD"])
        if self.autopilot_mode != ROVER_MODES["GUIDED"]:
            self._sent(self._command(self.ml.MAV_CMD_DO_SET_MODE, custom, ROVER_MODES["GUIDED"]), self.clock())
        yaw = math.radians(heading)  # compass degrees = yaw from north, clockwise (NED)
        q = [math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)]
        self.conn.mav.set_attitude_target_send(int(self.clock() * 1000) & 0xFFFFFFFF, self.target[0], self.target[1],
                                               ATTITUDE_AND_THROTTLE, q, 0.0, 0.0, 0.0,
                                               min(1.0, thrust / self.full_thrust_m_s))
        return self._command(self.ml.MAV_CMD_REQUEST_MESSAGE, float(self.ml.MAVLINK_MSG_ID_HEARTBEAT))

    def _receive(self) -> list:
        self._heartbeat()
        out = []
        while True:
            msg = self.conn.recv_match(type=["COMMAND_ACK", "HEARTBEAT"], blocking=False)
            if msg is None:
                return out
            if msg.get_type() == "HEARTBEAT":
                if msg.type not in (self.ml.MAV_TYPE_GCS, self.ml.MAV_TYPE_ONBOARD_CONTROLLER):
                    self.target = (msg.get_srcSystem(), msg.get_srcComponent())
                    self.autopilot_mode = int(msg.custom_mode)
            else:
                out.append((int(msg.command), msg.result == self.ml.MAV_RESULT_ACCEPTED))

    def close(self) -> None:
        self.conn.close()


def open_motor(protocol: str, port: str, *, baudrate: int = 57600, full_thrust_m_s: float = 0.6, **kw) -> MotorDriver:
    """The driver of ``protocol`` ("mavlink" | "line") on ``port``."""
    if protocol == "line":
        return LineMotor(port, baudrate=baudrate, full_thrust_m_s=full_thrust_m_s, **kw)
    if protocol == "mavlink":
        return MavlinkMotor(port, baudrate=baudrate, full_thrust_m_s=full_thrust_m_s, **kw)
    raise ValueError(f"unknown motor protocol {protocol!r}; choose one of {MOTOR_PROTOCOLS} (--motor-protocol)")
