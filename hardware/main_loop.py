"""The drifter's own program (``driftnav onboard``): serial GPS in, controller, motors out, fix
log — composed from :mod:`hardware.gps`, :mod:`hardware.controller`, :mod:`hardware.motor` and
:class:`hardware.onboard.OnboardUnit`, on the agent's state folder.

At every fix: the policy serving the fix's UTC time (by window) is picked from the installed
set, the controller steps, the watchdog may override it, the command goes to the motors and the
fix is logged with its mode (``<state>/log/``, the agent's file names, fsync every
``fsync_every`` lines). The policies are the agent's active slot (``<state>/active`` ->
``slots/<a|b>/``, every file checked against ``set.json``'s size and SHA-256, then verified with
the trusted keys, the enrolled region and CRS); the program re-reads the pointer every
``reload_s`` seconds and switches when the agent installed a new set.

Watchdog (:class:`Watchdog`, applied to every command before the motors see it): motors off
and a failsafe line when

- no fix came for ``(missed_periods + 1.25) x period_s`` seconds (``stale_fix``, the controller's);
- the policy set is stale: every installed policy has expired at the fix's GPS time, or the
  newest was signed more than ``max_policy_age_s`` before it (``stale_policy``);
- the motor link stopped acknowledging, or refused a command (``motor_link``).

Each cause clears by itself (the next good fix after it reads ``failsafe_cleared``).

Lifecycle: motors off at start-up, before the first fix; SIGTERM (systemd's stop) ends the loop,
sends motors off and waits for its acknowledgement, writes a ``shutdown`` line and fsyncs the
log. A SIGKILL or power cut skips all that: the next start reads the same active slot (the
agent switches it atomically, so it is the last good set), commands motors off, and the
controller holds them off (``stale_fix``) until its first good fix.
"""

from __future__ import annotations

import hashlib
import json
import logging
import secrets
import signal
import threading
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from pathlib import Path

from hardware.agent import SLOTS, enrol, log_path
from hardware.controller import Command, Controller, ControllerConfig
from hardware.gps import SerialGps
from hardware.interfaces import ScaledClock, SystemClock
from hardware.motor import MotorDriver, open_motor
from hardware.onboard import FixLogWriter, OnboardUnit
from hardware.policy_file import PolicyRejected, decode, load_public_key

log = logging.getLogger("driftnav.onboard")

WATCHDOG_REASONS = ("stale_policy", "motor_link")


@dataclass
class OnboardConfig:
    """state_dir: the agent's state folder (enrolment, slots, log); gps_port / gps_baud: the
    receiver's serial port; motor_port / motor_protocol ("mavlink" | "line") / motor_baud;
    pubkeys: trusted Ed25519 public key files (default ``<state>/trusted/*.pub``); drifter: its
    id (the fix log's ``drifter``); period_s: GPS fix period (s); missed_periods: fixes that may be
    missed before ``stale_fix``; max_policy_age_s: a set whose newest policy was signed longer
    ago is stale; reload_s: seconds between checks of the agent's active slot; fsync_every: log
    lines per fsync; full_thrust_m_s: speed at throttle 1 (line protocol); motor_ack_timeout_s:
    seconds a motor command may stay unacknowledged; motor_min_interval_s: the rate limit;
    max_clock_jump_s: the controller's tolerated disagreement of GPS and monotonic time (s);
    clock_start / clock_rate: a simulated clock (:class:`hardware.interfaces.ScaledClock`) for
    hardware-in-the-loop runs, never on a drifter; automaton: the controller's
    (:data:`hardware.controller.AUTOMATA`; None: :class:`~hardware.controller.ControllerConfig`'s
    default, "dwell")."""

    state_dir: Path
    gps_port: str
    motor_port: str
    motor_protocol: str
    gps_baud: int = 9600
    motor_baud: int = 57600
    pubkeys: list = field(default_factory=list)
    drifter: str | None = None
    period_s: float = 2.0
    missed_periods: int = 2
    max_policy_age_s: float = 48 * 3600.0
    reload_s: float = 5.0
    fsync_every: int = 30
    full_thrust_m_s: float = 0.6
    motor_ack_timeout_s: float = 2.0
    motor_min_interval_s: float = 0.5
    max_clock_jump_s: float = 1.0
    clock_start: datetime | None = None  # hardware-in-the-loop only: UTC the clocks start at
    clock_rate: float = 1.0              # hardware-in-the-loop only: drifter seconds per real second
    automaton: str | None = None         # ControllerConfig.automaton; None: its default

    def __post_init__(self):
        self.state_dir = Path(self.state_dir)


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def installed_set(state_dir) -> tuple[str | None, list[Path]]:
    """The agent's active set in ``state_dir``: (set key, policy files) — the key is the slot
    and the sorted SHA-256s, so a new install changes it; (None, []) when nothing complete is
    installed (a file missing or not matching set.json's size and hash)."""
    state = Path(state_dir)
    try:
        slot = (state / "active").read_text().strip()
    except FileNotFoundError:
        return None, []
    if slot not in SLOTS:
        return None, []
    d = state / "slots" / slot
    try:
        rec = json.loads((d / "set.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None, []
    files = []
    for f in rec.get("files", []):
        p = d / f"{f['sha256']}.dnp"
        if not p.is_file() or p.stat().st_size != f["size"] or _sha(p) != f["sha256"]:
            return None, []
        files.append(p)
    return f"{slot}:" + ",".join(sorted(f["sha256"] for f in rec.get("files", []))), files


class PolicySet:
    """The policies the controller flies on: the agent's active slot, decoded and verified for
    this drifter (trusted keys, enrolled region and CRS). ``refresh(now)`` reinstalls into the
    controller when the agent switched slots; True when it did."""

    def __init__(self, state_dir, controller: Controller, *, trusted_keys, region_id: str, crs: str | None):
        self.state_dir, self.controller = Path(state_dir), controller
        self.trusted_keys, self.region_id, self.crs = trusted_keys, region_id, crs
        self.key: str | None = "unread"
        self.rejected: dict[str, str] = {}

    def refresh(self, now: datetime) -> bool:
        key, files = installed_set(self.state_dir)
        if key == self.key and not self.rejected:
            return False  # (a rejected file is tried again: it may have been judged by a wrong clock at boot)
        if key is None and self.controller.policies:
            # nothing complete to read now (a slot being rewritten, a file gone): keep flying the set
            # in memory, which was verified when it was read; the next reload looks again
            log.warning("no complete policy set in %s; keeping the %d policies in use", self.state_dir,
                        len(self.controller.policies))
            return False
        pols, self.rejected = [], {}
        for p in files:
            try:
                pols.append(decode(p.read_bytes(), trusted_keys=self.trusted_keys, region_id=self.region_id,
                                   crs=self.crs, now=now))
            except PolicyRejected as exc:
                self.rejected[p.name] = exc.reason
                log.warning("installed policy %s not usable: %s", p.name, exc)
        self.controller.install(pols)
        self.key = key
        log.info("policy set %s: %d policies installed, %d rejected", key, len(pols), len(self.rejected))
        return True


class Watchdog:
    """The on-board program's failsafes beyond the controller's (module docstring): a
    ``guard`` for :class:`hardware.onboard.OnboardUnit`. ``gps_time``: the latest fix's UTC
    time (the drifter's clock for expiry: a drifter may boot without a real-time clock)."""

    def __init__(self, controller: Controller, motor: MotorDriver, *, max_policy_age_s: float):
        self.controller, self.motor, self.max_policy_age_s = controller, motor, float(max_policy_age_s)
        self.gps_time: datetime | None = None
        self.holding: str | None = None
        self.trips: dict[str, int] = {}

    def cause(self) -> str | None:
        """The watchdog's failsafe reason now, or None."""
        if not self.motor.healthy():
            return "motor_link"
        pols = self.controller.policies
        t = self.gps_time
        if pols and t is not None:
            if all(t >= p.expires for p in pols):
                return "stale_policy"
            if t - max(p.created for p in pols) > timedelta(seconds=self.max_policy_age_s):
                return "stale_policy"
        return None

    def __call__(self, cmd: Command | None, fix=None) -> Command | None:
        if fix is not None:
            self.gps_time = fix.t
        reason = self.cause()
        if reason is not None:
            if reason != self.holding:
                self.trips[reason] = self.trips.get(reason, 0) + 1
                log.warning("failsafe: %s (motors off)", reason)
            self.holding = reason
            return Command("failsafe", None, 0.0, reason)
        if self.holding is not None and cmd is not None:
            log.info("failsafe %s cleared", self.holding)
            self.holding = None
            if cmd.reason is None:
                cmd = cmd._replace(reason="failsafe_cleared")
        return cmd


class OnboardProgram:
    """One drifter's program: the parts of the module docstring, composed; ``run(stop)`` is
    the loop. ``gps`` / ``motor`` / ``clock`` may be given (tests); by default the serial GPS,
    the protocol's motor driver and the system clock."""

    def __init__(self, config: OnboardConfig, *, gps=None, motor: MotorDriver | None = None, clock=None):
        cfg = self.config = config
        region, crs = enrol(cfg.state_dir)  # what the agent recorded on its first run
        self.drifter = cfg.drifter
        if not self.drifter:
            raise ValueError("no drifter id: pass --drifter ID (the id the agent runs with)")
        keys = [load_public_key(p) for p in cfg.pubkeys] or \
            [load_public_key(p) for p in sorted((cfg.state_dir / "trusted").glob("*.pub"))]
        if not keys:
            raise ValueError(f"no trusted policy key: pass --pubkey signing.pub or put it in {cfg.state_dir / 'trusted'}/")
        if clock is None and (cfg.clock_start is not None or cfg.clock_rate != 1.0):
            clock = ScaledClock(cfg.clock_start or SystemClock().utc(), cfg.clock_rate)
        self.clock = clock or SystemClock()
        self.controller = Controller([], config=ControllerConfig(period_s=cfg.period_s, missed_periods=cfg.missed_periods,
                                                                 max_clock_jump_s=cfg.max_clock_jump_s,
                                                                 **({"automaton": cfg.automaton} if cfg.automaton else {})))
        self.policies = PolicySet(cfg.state_dir, self.controller, trusted_keys=keys, region_id=region, crs=crs)
        self.gps = gps if gps is not None else SerialGps(cfg.gps_port, baudrate=cfg.gps_baud)
        self.motor = motor if motor is not None else open_motor(
            cfg.motor_protocol, cfg.motor_port, baudrate=cfg.motor_baud, full_thrust_m_s=cfg.full_thrust_m_s,
            ack_timeout_s=cfg.motor_ack_timeout_s, min_interval_s=cfg.motor_min_interval_s, clock=self.clock.monotonic)
        self.watchdog = Watchdog(self.controller, self.motor, max_policy_age_s=cfg.max_policy_age_s)
        boot = secrets.token_hex(16)
        writer = FixLogWriter(cfg.state_dir / "log", self.drifter, boot, fsync_every=cfg.fsync_every,
                              path=log_path(cfg.state_dir / "log", boot, self.clock.utc()))
        self.unit = OnboardUnit(self.controller, self.motor, self.clock, writer, guard=self.watchdog)
        self.region, self.crs = region, crs
        self.policies.refresh(self.clock.utc())  # the last good set, before the first fix
        self._next_reload = self.clock.monotonic() + cfg.reload_s

    @property
    def log_path(self) -> Path:
        return self.unit.log.path

    def _tick(self) -> None:
        self.motor.poll()
        now = self.clock.monotonic()
        if now >= self._next_reload:
            self._next_reload = now + self.config.reload_s
            self.policies.refresh(self.watchdog.gps_time or self.clock.utc())

    def run(self, stop=lambda: False) -> None:
        """Motors off, then the loop of :meth:`hardware.onboard.OnboardUnit.run` until ``stop()``;
        motors off (acknowledged if the link allows) on the way out."""
        if not self.motor.stop(wait_s=1.0):
            log.warning("motor link did not acknowledge motors off at start-up")
        try:
            self.unit.run(self.gps, stop=stop, tick=self._tick)
        finally:
            if not self.motor.stop(wait_s=1.0):
                log.warning("motor link did not acknowledge motors off at shutdown")
            self.motor.close()
            close = getattr(self.gps, "close", None)
            if close:
                close()


def run_onboard(config: OnboardConfig, *, ready=None) -> OnboardProgram:
    """The program until SIGTERM or SIGINT (``driftnav onboard``); returns it (counts for the
    exit line). ``ready(program)`` is called once it is set up, before the loop."""
    program = OnboardProgram(config)
    stop = threading.Event()

    def _stop(signum, frame):
        stop.set()

    old = {s: signal.signal(s, _stop) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        if ready:
            ready(program)
        program.run(stop.is_set)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return program
