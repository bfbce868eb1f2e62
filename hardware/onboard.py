"""The drifter's main loop and its fix log: GPS -> controller -> motors -> log, one code path
for the field (``run`` with a serial GPS and the system clock) and the simulator (which calls
:meth:`OnboardUnit.on_fix` / :meth:`OnboardUnit.on_idle` with its own fixes and clock).

The log (the contract is :mod:`hardware.fixlog`) goes to local storage first: one file per boot,
``<log_dir>/<drifter>-<boot>.jsonl``, opened append-only, one line per fix (and one per period
while the fix is stale, with no position), flushed at every line and fsync'd every
``fsync_every`` lines and at close — a power cut loses at most the last batch, never a partial
line that a reader would take for a record (``parse_line`` refuses a torn last line). The
drifter agent uploads these files.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

from hardware.controller import Command, Controller
from hardware.fixlog import format_record


class FixLogWriter:
    """Append-only fix log of one boot (see module docstring). ``seq`` counts from 0."""

    def __init__(self, log_dir, drifter: str, boot: str | None = None, *, fsync_every: int = 30, path=None):
        self.drifter = drifter
        self.boot = boot or secrets.token_hex(16)
        # ``path``: the agent's name for a drifter's log (``hardware.agent.log_path``, boot order)
        self.path = Path(path) if path is not None else Path(log_dir) / f"{drifter}-{self.boot}.jsonl"
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.seq = 0
        self.fsync_every = int(fsync_every)
        self._pending = 0
        self._f = open(self.path, "a", encoding="utf-8")

    def write(self, rec: dict) -> str:
        """Append one record (drifter, boot, seq are filled in); returns the line."""
        line = format_record({**rec, "drifter": self.drifter, "boot": self.boot, "seq": self.seq})
        self._f.write(line + "\n")
        self._f.flush()
        self.seq += 1
        self._pending += 1
        if self._pending >= self.fsync_every:
            self.sync()
        return line

    def sync(self) -> None:
        if self._pending:
            os.fsync(self._f.fileno())
            self._pending = 0

    def close(self) -> None:
        if not self._f.closed:
            self.sync()
            self._f.close()


def fix_record(fix, cmd: Command, controller: Controller, *, battery: float | None = None) -> dict:
    """The fix-log record of one controller decision (fields of :data:`hardware.fixlog.FIELDS`)."""
    d = controller.last
    rec = {
        "t": fix.t if fix is not None else None,
        "lat": None if fix is None else fix.lat, "lon": None if fix is None else fix.lon,
        "x": None if d is None else d.x, "y": None if d is None else d.y,
        "fix": 0 if fix is None else int(fix.fix or 0),
        "sats": None if fix is None else fix.sats, "hdop": None if fix is None else fix.hdop,
        "mode": cmd.mode, "heading": None if cmd.heading_deg is None else round(cmd.heading_deg, 3),
        "thrust": cmd.thrust, "policy": None if d is None else d.policy_id, "reason": cmd.reason,
    }
    if battery is not None:
        rec["battery"] = battery
    return rec


class OnboardUnit:
    """Controller + motors + log of one drifter. ``on_fix`` / ``on_idle`` are what the loop (or
    the simulator) calls; both apply the command to the motors and log it.

    ``guard(command, fix) -> command``: the on-board program's watchdog (motor link, stale
    policy set), which may turn the controller's command into a failsafe before the motors see
    it (``fix`` is None and ``command`` may be None on an idle period)."""

    def __init__(self, controller: Controller, motors, clock, log: FixLogWriter, guard=None):
        self.controller = controller
        self.motors = motors
        self.clock = clock
        self.log = log
        self.guard = guard
        self.fixes = 0

    def on_fix(self, fix) -> Command:
        cmd = self.controller.step(fix, self.clock.monotonic())
        if self.guard is not None:
            cmd = self.guard(cmd, fix)
        self.motors.apply(cmd)
        self.log.write(fix_record(fix, cmd, self.controller))
        self.fixes += 1
        return cmd

    def on_idle(self) -> Command | None:
        cmd = self.controller.idle(self.clock.monotonic())
        if self.guard is not None:
            cmd = self.guard(cmd, None)
        if cmd is None:
            return None
        self.motors.apply(cmd)
        rec = fix_record(None, cmd, self.controller)
        rec["t"] = self.clock.utc()
        self.log.write(rec)
        return cmd

    def run(self, gps, *, stop=lambda: False, tick=lambda: None, poll_s: float = 0.25) -> None:
        """The field loop until ``stop()``: read the GPS (waiting at most ``poll_s`` seconds, so a
        stop request and ``tick`` — motor acknowledgements, policy reloads — are never held up by
        a silent receiver), decide, drive, log; one idle decision per GPS period without a fix.
        On the way out: motors off and a ``shutdown`` failsafe line, then the log is fsync'd."""
        period = self.controller.config.period_s
        last = self.clock.monotonic()
        try:
            while not stop():
                tick()
                fix = gps.read(timeout=min(period, poll_s))
                now = self.clock.monotonic()
                if fix is not None:
                    self.on_fix(fix)
                    last = now
                elif now - last >= period:
                    self.on_idle()
                    last = now
        finally:
            off = Command("failsafe", None, 0.0, "shutdown")
            self.motors.apply(off)
            rec = fix_record(None, off, self.controller)
            rec.update(t=self.clock.utc(), x=None, y=None)
            self.log.write(rec)
            self.log.close()
