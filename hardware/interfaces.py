"""The small hardware interface the controller runs behind: a GPS source, a motor sink, a clock.

The field (serial GPS, thrusters, system clock) and the simulator (simulated fixes, recorded
thrust, simulated time) implement the same three protocols, so the controller and the loop in
:mod:`hardware.onboard` are one code path for both.
"""

from __future__ import annotations

import time
from datetime import datetime, timedelta, timezone
from typing import Protocol


class GpsSource(Protocol):
    def read(self, timeout: float):
        """The next :class:`hardware.gps.GpsFix`, or None when none came within ``timeout`` s."""


class MotorSink(Protocol):
    def apply(self, command) -> None:
        """Drive the thrusters: ``command.thrust`` m/s along ``command.heading_deg`` (compass
        degrees from grid north), or motors off when thrust is 0 / heading None."""


class Clock(Protocol):
    def monotonic(self) -> float:
        """Seconds from an arbitrary origin that never jumps (stale-fix and clock-jump checks)."""

    def utc(self) -> datetime:
        """Wall-clock UTC (aware) — for log files and expiry only; fixes carry GPS time."""


class SystemClock:
    """The drifter's clocks: ``time.monotonic`` and the system UTC time."""

    def monotonic(self) -> float:
        return time.monotonic()

    def utc(self) -> datetime:
        return datetime.now(timezone.utc)


class ScaledClock:
    """The drifter's clocks in a hardware-in-the-loop simulation: UTC starts at ``start_utc``
    (the simulated day) and both clocks run ``rate`` times faster than real time, so a real
    on-board process keeps pace with a simulator that runs faster than the river. On a drifter:
    :class:`SystemClock`."""

    def __init__(self, start_utc: datetime, rate: float = 1.0):
        if start_utc.tzinfo is None:
            raise ValueError("start_utc must be timezone-aware (UTC)")
        if not rate > 0:
            raise ValueError(f"clock rate must be > 0, got {rate}")
        self._t0, self.rate, self._m0 = start_utc.astimezone(timezone.utc), float(rate), time.monotonic()

    def monotonic(self) -> float:
        return (time.monotonic() - self._m0) * self.rate

    def utc(self) -> datetime:
        return self._t0 + timedelta(seconds=self.monotonic())


class ManualClock:
    """A clock that moves only when told (simulator, tests): ``advance(dt)`` seconds."""

    def __init__(self, start_utc: datetime, start_monotonic: float = 0.0):
        if start_utc.tzinfo is None:
            raise ValueError("start_utc must be timezone-aware (UTC)")
        self._t0 = start_utc.astimezone(timezone.utc)
        self._m0 = float(start_monotonic)
        self._m = float(start_monotonic)

    def advance(self, dt: float) -> None:
        if dt < 0:
            raise ValueError("a monotonic clock does not go back")
        self._m += float(dt)

    def monotonic(self) -> float:
        return self._m

    def utc(self) -> datetime:
        return self._t0 + timedelta(seconds=self._m - self._m0)


class RecordingMotors:
    """A motor sink that keeps the last command (simulator, tests, a bench without thrusters)."""

    def __init__(self):
        self.last = None
        self.count = 0

    def apply(self, command) -> None:
        self.last = command
        self.count += 1
