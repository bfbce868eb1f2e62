"""Hardware in the loop: the simulator drives N real ``driftnav onboard`` processes through
pseudo-terminals, one pair for each drifter's GPS and one for its motor link.

Per drifter: a state folder as a deployed drifter has it (``enrolment.json``, the trusted key,
the policy set installed in a slot by the agent's own code), a process
``python -m flows.cli onboard --gps PTY --motor PTY --motor-protocol line ...`` on a
:class:`hardware.interfaces.ScaledClock` that starts at the simulated start and runs ``rate``
times faster than real time, and a :class:`HilDrifter` standing in the simulator for the
in-process :class:`hardware.onboard.OnboardUnit`. At every GPS period the simulator (the same
:class:`tasks.simulate.sim.Simulation`: the same physics, noise, dropouts and random draws) writes
each fix as NMEA GGA + RMC to the drifter's GPS pty, at the real time the fix is due, reads the
``$MOT`` command back from the motor pty, acknowledges it, applies it with the drifter's dynamics
(thrust = throttle x ``full_thrust_m_s`` along the bearing), and takes the mode from the line the
drifter wrote to its own fix log for that fix. A dropped fix is simply not sent; the program's
own idle path runs.

Why a line-protocol link and not MAVLink here: the simulator plays the motor controller, and
``$MOT`` carries exactly the heading and throttle the physics needs; the MAVLink driver is tested
against pymavlink on its own (tests/test_onboard_motor.py).
"""

from __future__ import annotations

import hashlib
import os
import select
import shutil
import signal
import subprocess
import sys
import time
import tty
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

from cryptography.hazmat.primitives import serialization

from hardware.agent import Agent, AgentConfig, enrol
from hardware.controller import Command
from hardware.fixlog import parse_line, parse_time
from hardware.gps import nmea_sentences
from hardware.motor import line_checksum, parse_line_sentence
from hardware.policy_file import decode, read_header
from tasks.simulate.sim import SimResult, Simulation

DEFAULT_RATE = 10.0  # simulated seconds per real second


class Pty:
    """A pseudo-terminal pair in raw mode: a program opens ``name`` (the slave) as its serial
    port, this side reads and writes the master. The slave stays open here too, so the master
    sees no hang-up while the program starts or restarts."""

    def __init__(self):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        tty.setraw(self.master)
        self.name = os.ttyname(self.slave)

    def write(self, data: bytes) -> None:
        os.write(self.master, data)

    def read(self, timeout: float) -> bytes:
        """What is there within ``timeout`` seconds (b"" when nothing came)."""
        r, _, _ = select.select([self.master], [], [], max(0.0, timeout))
        return os.read(self.master, 65536) if r else b""

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


@dataclass
class Exchange:
    """One fix as the drifter saw it: simulated time (s), the NMEA lines sent, the ``$MOT``
    fields received (throttle, bearing), and the drifter's own fix-log record of it."""

    t_s: float
    nmea: list
    motor: tuple
    record: dict


class _Log:
    """What the simulator's summary reads of a unit's log: the lines counted, the file."""

    def __init__(self, path: Path | None = None):
        self.path, self.seq = path, 0

    def close(self) -> None:
        pass


class HilDrifter:
    """The simulator's side of one real on-board process (see the module docstring); has what
    :class:`tasks.simulate.sim.Simulation` uses of an ``OnboardUnit``: ``on_fix``, ``on_idle``,
    ``controller.mode``, ``log``."""

    def __init__(self, drifter: str, state: Path, *, full_thrust_m_s: float, timeout_s: float = 10.0,
                 automaton: str | None = None):
        self.drifter, self.state, self.full_thrust_m_s, self.timeout_s = drifter, state, full_thrust_m_s, timeout_s
        self.automaton = automaton   # the process's --controller (None: its default)
        self.gps, self.motor = Pty(), Pty()
        self.mode = "drift"
        self.controller = self  # the summary asks unit.controller.mode
        self.log = _Log()
        self.exchanges: list[Exchange] = []
        self.proc: subprocess.Popen | None = None
        self._mbuf = b""
        self._log_f = None
        self._lbuf = ""
        self.sim_t = 0.0
        self.ready, self._first_mot, self.start_line = False, False, None

    # -- the process --------------------------------------------------------------------------
    def start(self, *, start_utc, rate: float, period_s: float) -> None:
        cmd = [sys.executable, "-m", "flows.cli", "onboard", "--gps", self.gps.name, "--motor", self.motor.name,
               "--motor-protocol", "line", "--state", str(self.state), "--drifter", self.drifter,
               "--period", f"{period_s:g}",
               "--full-thrust", repr(self.full_thrust_m_s), "--clock-start", start_utc.isoformat(),
               "--clock-rate", f"{rate:g}", "--fsync-every", "1000",
               # the link's latency and the fixes' arrival jitter are the host's, in real seconds:
               # 2 s and 1 s of them in the drifter's faster seconds, so a busy host's scheduling
               # stall is neither a motor controller that stopped answering nor a clock jump (the
               # simulator's GPS time never jumps)
               "--motor-ack-timeout", f"{2.0 * rate:g}", "--max-clock-jump", f"{1.0 * rate:g}"]
        if self.automaton:
            cmd += ["--controller", self.automaton]
        self._err = open(self.state / "onboard.stderr", "w+", encoding="utf-8")  # a file: a pipe could fill and block it
        self.proc = subprocess.Popen(cmd, stderr=self._err, stdin=subprocess.DEVNULL, env=dict(os.environ))

    def _stderr(self) -> str:
        return (self.state / "onboard.stderr").read_text(encoding="utf-8")

    def poll_ready(self, deadline: float) -> bool:
        """One look (up to ~20 ms) at a starting program: its start line, then its motors-off
        command, acknowledged at once; True when both came. Every starting drifter is polled in
        turn (:meth:`HilSimulation.__enter__`), so a slow start of one never leaves another's
        start-up command unacknowledged past its link timeout (a host stall read as a
        ``motor_link`` failsafe)."""
        if self.ready:  # its idle commands (stale_fix, motors off) are answered while others start
            self._pump_motor(0.0)
            return True
        got = self._pump_motor(0.02)
        if got and float(got[0][0]) != 0.0:
            self.proc.kill()
            raise RuntimeError(f"{self.drifter}: the first motor command was {got[0]}, not motors off")
        self._first_mot = self._first_mot or bool(got)
        err = self._stderr()
        if self.log.path is None and "\n" in err:
            line = err.split("\n", 1)[0]
            if not line.startswith(f"onboard {self.drifter}"):
                self.proc.kill()
                raise RuntimeError(f"driftnav onboard for {self.drifter} did not start: {err[-2000:]}")
            (path,) = [w.split("=", 1)[1] for w in line.split() if w.startswith("log=")]
            self.log.path = Path(path)
            self.start_line = line
        self.ready = self.log.path is not None and self._first_mot
        if not self.ready and (self.proc.poll() is not None or time.monotonic() > deadline):
            self.proc.kill()
            raise RuntimeError(f"driftnav onboard for {self.drifter} did not start "
                               f"({'start line' if self.log.path is None else 'motors-off command'} missing): "
                               f"{err[-2000:]}")
        return self.ready

    def terminate(self) -> None:
        """SIGTERM: the program commands motors off (acknowledged by :meth:`pump`) and exits."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def pump(self, timeout: float) -> None:
        """Acknowledge whatever the motor link sends (while the simulator waits on others)."""
        self._pump_motor(timeout)

    def finish(self) -> tuple[int, str]:
        """Kill it if it is still running; close the ptys; (exit code, its stderr)."""
        if self.proc is None:
            return 0, ""
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        err = self._stderr()
        self._err.close()
        if self._log_f:
            self._log_f.close()
        self.gps.close()
        self.motor.close()
        return self.proc.returncode, err

    # -- the links ----------------------------------------------------------------------------
    def _pump_motor(self, timeout: float) -> list[tuple]:
        """Read the motor pty for up to ``timeout`` s; acknowledge every ``$MOT``; return them."""
        self._mbuf += self.motor.read(timeout)
        out = []
        while b"\n" in self._mbuf:
            line, self._mbuf = self._mbuf.split(b"\n", 1)
            msg = parse_line_sentence(line)
            if msg is None or msg[0] != "MOT" or len(msg[1]) != 2:
                continue
            body = "MOTACK," + ",".join(msg[1])
            self.motor.write(f"${body}*{line_checksum(body)}\r\n".encode())
            out.append(tuple(msg[1]))
        return out

    def _read_mot(self) -> tuple:
        end = time.monotonic() + self.timeout_s
        while time.monotonic() < end:
            got = self._pump_motor(0.05)
            if got:
                return got[-1]
            if self.proc.poll() is not None:
                break
        raise RuntimeError(f"{self.drifter}: no motor command within {self.timeout_s} s "
                           f"(process {'exited ' + str(self.proc.returncode) if self.proc.poll() is not None else 'alive'})")

    def _read_record(self, t) -> dict:
        """The drifter's fix-log line for the fix at UTC ``t`` (the lines before it — idle
        periods — are counted too)."""
        end = time.monotonic() + self.timeout_s
        while time.monotonic() < end:
            if self._log_f is None and self.log.path.exists():
                self._log_f = open(self.log.path, encoding="utf-8")
            if self._log_f is not None:
                self._lbuf += self._log_f.read()
                while "\n" in self._lbuf:
                    line, self._lbuf = self._lbuf.split("\n", 1)
                    rec = parse_line(line)
                    self.log.seq += 1
                    self.mode = rec["mode"]
                    if parse_time(rec["t"]) == t:
                        return rec
            time.sleep(0.001)
        raise RuntimeError(f"{self.drifter}: no fix-log line for the fix of {t.isoformat()} within {self.timeout_s} s")

    # -- what the simulator calls ------------------------------------------------------------
    def on_fix(self, fix) -> Command:
        lines = nmea_sentences(fix)
        self.gps.write(("\r\n".join(lines) + "\r\n").encode())
        mot = self._read_mot()
        rec = self._read_record(fix.t.replace(microsecond=fix.t.microsecond // 10000 * 10000))
        self.exchanges.append(Exchange(self.sim_t, lines, mot, rec))
        throttle, bearing = float(mot[0]), float(mot[1])
        if throttle > 0:
            return Command("actuate", bearing, throttle * self.full_thrust_m_s, rec["reason"])
        return Command(rec["mode"] if rec["mode"] != "actuate" else "drift", None, 0.0, rec["reason"])

    def on_idle(self) -> Command | None:
        """A dropped fix: nothing is sent; the program's own idle path decides (it logs and
        commands only once the fix is stale, which the next exchange picks up)."""
        self._pump_motor(0.0)
        return None


class HilSimulation(Simulation):
    """:class:`tasks.simulate.sim.Simulation` with every drifter a real on-board process (module
    docstring); ``rate``: simulated seconds per real second. Use as a context manager (the
    processes are stopped on exit)."""

    def __init__(self, flow, policies, config, *, trusted_keys, state_dir, region_id: str, ids=None,
                 rate: float = DEFAULT_RATE):
        if config.passive:
            raise ValueError("a hardware-in-the-loop run drives the motors; --passive needs no on-board program")
        if not rate > 0:
            raise ValueError(f"the hardware-in-the-loop clock rate must be > 0, got {rate}")
        scratch = Path(state_dir) / ".inproc"
        super().__init__(flow, policies, config, trusted_keys=trusted_keys, log_dir=scratch, ids=ids,
                         region_id=region_id)
        for u in self.units.values():  # the in-process units are replaced: no logs of theirs
            u.log.close()
        shutil.rmtree(scratch, ignore_errors=True)
        self.rate = float(rate)
        self.hil: dict[str, HilDrifter] = {}
        for i in self.ids:
            files = policies[i] if isinstance(policies, Mapping) else policies
            decoded = [decode(f, trusted_keys=trusted_keys, now=self.t0) for f in files]
            state = Path(state_dir) / i
            install_set(state, files, drifter=i, region_id=region_id, crs=decoded[0].crs, trusted_keys=trusted_keys)
            # throttle 1 = the policies' ā: a command of ā m/s comes back exactly
            self.hil[i] = HilDrifter(i, state, full_thrust_m_s=max(p.a_center for p in decoded),
                                     automaton=config.controller)
        self.units = dict(self.hil)
        self.exit: dict[str, tuple[int, str]] = {}
        self._r0 = None

    def __enter__(self):
        for d in self.hil.values():
            d.start(start_utc=self.t0, rate=self.rate, period_s=self.config.period_s)
        deadline = time.monotonic() + 60.0
        while not all([d.poll_ready(deadline) for d in self.hil.values()]):
            pass
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def _fixes(self) -> None:
        # pace: a fix is due at its simulated time / rate after the start, in real time
        if self._r0 is None:
            self._r0 = time.monotonic() - self.t / self.rate
        wait = self._r0 + self.t / self.rate - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        for k, d in enumerate(self.hil.values()):
            d.sim_t = self.t
            if self.exited[k]:  # out of the simulation, still running: its motors-off is answered
                d.pump(0.0)
        super()._fixes()

    def close(self) -> None:
        """Stop every process together (SIGTERM), acknowledging their motors-off commands."""
        if not self._closed:
            for d in self.hil.values():
                d.terminate()
            end = time.monotonic() + 15.0
            while any(d.running() for d in self.hil.values()) and time.monotonic() < end:
                for d in self.hil.values():
                    d.pump(0.01)
            for i, d in self.hil.items():
                self.exit[i] = d.finish()
            self._closed = True


def install_set(state: Path, files, *, drifter: str, region_id: str, crs: str | None, trusted_keys) -> None:
    """A deployed drifter's state folder: enrolment, trusted keys (``state/trusted/key<k>.pub``),
    the signed ``files`` installed by the agent's own code (inactive slot, set.json, atomic
    switch), as if a sync had fetched them."""
    enrol(state, region_id, crs)
    (state / "trusted").mkdir(parents=True, exist_ok=True)
    for k, key in enumerate(trusted_keys):
        pem = key.public_bytes(serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo)
        (state / "trusted" / f"key{k}.pub").write_bytes(pem)
    agent = Agent(AgentConfig(gateway="http://127.0.0.1:9", drifter=drifter, token="none", state_dir=state,
                              trusted_keys=list(trusted_keys), durable=False))
    try:
        meta, blobs = {}, {}
        for data in files:
            sha, h = hashlib.sha256(data).hexdigest(), read_header(data)
            meta[sha] = {"sha256": sha, "size": len(data), "phase": h["tide_phase"], "policy_id": h["policy_id"],
                         "policy_version": h["policy_version"], "valid_from": None, "valid_to": None,
                         "expires": h["expires"]}
            blobs[sha] = bytes(data)
        agent.install(blobs, meta, set_id=1, name="hil")
    finally:
        agent.close()


@dataclass
class HilResult(SimResult):
    exchanges: dict = field(default_factory=dict)  # drifter -> [Exchange]
    exit: dict = field(default_factory=dict)       # drifter -> (exit code, stderr tail)


def simulate_hil(flow, policies, config, *, trusted_keys, state_dir, region_id: str, ids=None,
                 rate: float = DEFAULT_RATE) -> HilResult:
    """Run a :class:`HilSimulation` for ``config.hours`` (real time: hours x 3600 / rate s) and
    stop the processes; the summary gains ``hil`` (the number of on-board processes)."""
    steps = int(round(config.hours * 3600.0 / config.period_s))
    with HilSimulation(flow, policies, config, trusted_keys=trusted_keys, state_dir=state_dir, region_id=region_id,
                       ids=ids, rate=rate) as sim:
        for _ in range(steps):
            sim.step()
    bad = {i: e for i, e in sim.exit.items() if e[0] != 0}
    if bad:
        raise RuntimeError(f"on-board process(es) failed: {bad}")
    summary = {**sim.summary(), "hil": len(sim.hil)}
    return HilResult(sim.tracks(), summary, {i: d.log.path for i, d in sim.hil.items()},
                     exchanges={i: d.exchanges for i, d in sim.hil.items()}, exit=sim.exit)


def fly_hil(flow, signed, assignment: Mapping[str, str], config, *, out, region_id: str,
            rate: float = DEFAULT_RATE) -> HilResult:
    """:func:`tasks.simulate.scenario.fly` with real on-board processes: every drifter of
    ``assignment`` (id -> path variant) gets its variant's signed files in a state folder
    ``out/hil/<drifter>/`` (its fix log in ``log/`` there)."""
    ids = list(assignment)
    if config.drifters != len(ids):
        raise ValueError(f"SimConfig.drifters ({config.drifters}) differs from the assignment's {len(ids)} drifters")
    return simulate_hil(flow, {i: signed.files[assignment[i]] for i in ids}, config,
                        trusted_keys=[signed.public_key], state_dir=Path(out) / "hil", region_id=region_id, ids=ids,
                        rate=rate)
