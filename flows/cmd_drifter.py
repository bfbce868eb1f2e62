"""CLI of the drifter's own program: ``driftnav onboard`` (the work is in
``hardware.main_loop``). Imports nothing of the shore, so it starts on a drifter that installed
only ``driftnav[onboard]``."""

from __future__ import annotations

import logging
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import List, Optional

import typer

from hardware.controller import AUTOMATA
from hardware.main_loop import OnboardConfig, run_onboard
from hardware.motor import MOTOR_PROTOCOLS

# The CLI imports every command module when it starts (a drifter's install has none of the
# shore's libraries, and `driftnav --help` should not wait for them): what a command needs from
# the stages, Prefect or the gateway is imported inside the command that runs.


def _fail(msg: str, code: int = 2) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code)


def onboard_cmd(
    gps: str = typer.Option(..., "--gps", help="GPS receiver's serial port (NMEA 0183 GGA+RMC), e.g. /dev/ttyUSB0."),
    baud: int = typer.Option(9600, "--baud", help="GPS baud rate."),
    motor: str = typer.Option(..., "--motor", help="Motor link's serial port, e.g. /dev/ttyAMA0 (autopilot or motor controller)."),
    motor_protocol: str = typer.Option(..., "--motor-protocol", help="mavlink (ArduPilot Rover, GUIDED/HOLD) or line ($MOT,<throttle>,<bearing>*CS)."),
    motor_baud: int = typer.Option(57600, "--motor-baud", help="Motor link baud rate."),
    state: Path = typer.Option(..., "--state", help="The agent's state folder: enrolment.json, policy slots, log/."),
    pubkey: Optional[List[Path]] = typer.Option(None, "--pubkey", help="Trusted policy signing key(s) (default STATE/trusted/*.pub)."),
    drifter: str = typer.Option(..., "--drifter", help="This drifter's id (the one its agent runs with)."),
    period: float = typer.Option(2.0, "--period", help="GPS fix period, seconds."),
    missed: int = typer.Option(2, "--missed", help="Fixes that may be missed before the stale-fix failsafe."),
    max_policy_age: float = typer.Option(48.0, "--max-policy-age", help="Hours after signing when a policy set counts as stale (failsafe)."),
    full_thrust: float = typer.Option(0.6, "--full-thrust", help="Speed at full throttle, m/s (line: throttle 1; mavlink: the autopilot's WP_SPEED)."),
    fsync_every: int = typer.Option(30, "--fsync-every", help="Fix-log lines per fsync."),
    motor_ack_timeout: float = typer.Option(2.0, "--motor-ack-timeout", help="Seconds a motor command may stay unacknowledged before the motor_link failsafe."),
    max_clock_jump: float = typer.Option(1.0, "--max-clock-jump", help="Seconds GPS time and the monotonic clock may disagree between two fixes before the clock_jump failsafe."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log policy switches and failsafes to stderr."),
    clock_start: Optional[str] = typer.Option(None, "--clock-start", help="Hardware-in-the-loop only (driftnav simulate --hil): the clocks start at this UTC time (ISO 8601)."),
    clock_rate: float = typer.Option(1.0, "--clock-rate", help="Hardware-in-the-loop only: simulated seconds per real second."),
    controller: Optional[str] = typer.Option(None, "--controller", help="The automaton: dwell (the default: actuate where the policy's forecast drift meets the bank within a minute, then climb its drift-time map; SPEC §6 on a policy without one), spec (SPEC §6 as written) or cross (docs/onboard.md)."),
):
    """The drifter's main loop: GPS fixes in, controller, motor commands out, fix log; until
    SIGTERM (motors off first). Prints one line at start and one at exit."""
    if motor_protocol not in MOTOR_PROTOCOLS:
        _fail(f"--motor-protocol {motor_protocol!r} is not one of {', '.join(MOTOR_PROTOCOLS)}")
    for flag, v in (("--period", period), ("--max-policy-age", max_policy_age), ("--full-thrust", full_thrust),
                    ("--motor-ack-timeout", motor_ack_timeout), ("--max-clock-jump", max_clock_jump)):
        if not v > 0:
            _fail(f"{flag} must be > 0, got {v}")
    if missed < 0 or fsync_every < 1:
        _fail("--missed must be >= 0 and --fsync-every >= 1")
    if not clock_rate > 0:
        _fail(f"--clock-rate must be > 0, got {clock_rate}")
    if controller is not None and controller not in AUTOMATA:
        _fail(f"unknown controller {controller!r}; choose one of {', '.join(AUTOMATA)} (--controller)")
    start = None
    if clock_start is not None:
        try:
            start = datetime.fromisoformat(clock_start.replace("Z", "+00:00"))
        except ValueError:
            _fail(f"--clock-start {clock_start!r} is not an ISO 8601 time (e.g. 2026-06-03T17:00Z)")
        start = (start if start.tzinfo else start.replace(tzinfo=timezone.utc)).astimezone(timezone.utc)
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    cfg = OnboardConfig(state_dir=state, gps_port=gps, gps_baud=baud, motor_port=motor, motor_protocol=motor_protocol,
                        motor_baud=motor_baud, pubkeys=list(pubkey or []), drifter=drifter, period_s=period,
                        missed_periods=missed, max_policy_age_s=max_policy_age * 3600.0,
                        full_thrust_m_s=full_thrust, fsync_every=fsync_every, clock_start=start, clock_rate=clock_rate,
                        motor_ack_timeout_s=motor_ack_timeout, max_clock_jump_s=max_clock_jump, automaton=controller)

    def ready(p) -> None:
        typer.echo(f"onboard {p.drifter} region={p.region} crs={p.crs or 'any'} policies={len(p.controller.policies)} "
                   f"gps={gps} motor={motor_protocol}:{motor} log={p.log_path}", err=True)

    try:
        prog = run_onboard(cfg, ready=ready)
    except (OSError, ValueError) as exc:  # a port that does not open, a missing enrolment or key
        _fail(str(exc))
    trips = ",".join(f"{k}:{v}" for k, v in sorted(prog.watchdog.trips.items())) or "none"
    typer.echo(f"stopped {prog.drifter} fixes={prog.unit.fixes} log_lines={prog.unit.log.seq} "
               f"watchdog={trips} motor_sent={prog.motor.sent} motor_acked={prog.motor.acked}", err=True)


def register(app: typer.Typer) -> None:
    app.command("onboard")(onboard_cmd)
