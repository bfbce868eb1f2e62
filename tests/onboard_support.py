"""What the on-board tests share: a hand-made channel policy signed around the real present
(the on-board program checks expiry against its clocks), a state folder installed by the real
agent code, pseudo-terminal pairs, and the far ends of the links — a GPS receiver writing NMEA
and a ``$MOT`` motor controller that acknowledges (or, when told, stays silent).

The channel (UTM 10N, 10 m cells, 20 columns x 10 rows): columns 0 and 19 are land; V_shore =
100 s x the distance in columns to the nearer bank, so D (V_shore <= 300 s) is columns 1..3 and
16..18; T_center = columns 9..11, V_center = 4 s per column beyond it (L = columns 7..13);
bearing 90 (east) west of the centre, 270 east of it. A fix at column 2 enters D: actuate east
at ā = 0.6 m/s; at column 10 it reaches L: drift."""

from __future__ import annotations

import json
import threading
import time
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np

from hardware.geodesy import from_utm, utm_zone
from hardware.gps import GpsFix, nmea_sentences
from hardware.motor import line_checksum, parse_line_sentence
from tasks.simulate.hil import Pty, install_set  # noqa: F401 — the tests' ptys are the simulator's
from tests import hw_support as S

X0, Y0, DX, NX, NY = 629000.0, 4232000.0, 10.0, 20, 10
ZONE = utm_zone(32610)
REGION = "test"


def now_s() -> datetime:
    return datetime.now(timezone.utc).replace(microsecond=0)


def channel_maps() -> dict:
    ix = np.broadcast_to(np.arange(NX), (NY, NX)).astype(float)
    avoid = (ix == 0) | (ix == NX - 1)
    v_shore = np.where(avoid, 0.0, 100.0 * np.minimum(ix, NX - 1 - ix))
    t_center = (ix >= 9) & (ix <= 11)
    v_center = np.where(t_center, 0.0, 4.0 * np.maximum(0, np.abs(ix - 10) - 1))
    v_center = np.where(avoid, np.inf, v_center)
    bearing = np.where(ix < 10, 90.0, 270.0)
    bearing = np.where(t_center | avoid, np.nan, bearing)
    return dict(v_shore=v_shore, v_center=v_center, bearing=bearing, t_shore=avoid.copy(), t_center=t_center,
                avoid=avoid)


def pack(windows, *, created: datetime, expires: datetime, version: int = 1, phase: str = "p0") -> bytes:
    """A signed policy file of the channel serving ``windows`` [(from, to), ...] (UTC)."""
    from hardware.policy_file import encode
    from tasks.grid import Grid
    from tasks.solve.policy import assemble_policy
    from tasks.vocab import PolicyParams, TidePhase

    m = channel_maps()
    a, b = windows[0]
    ds = assemble_policy(grid=Grid("EPSG:32610", X0, Y0, DX, DX, NX, NY), v_shore=m["v_shore"],
                         v_center=m["v_center"], bearing_deg=m["bearing"], t_shore=m["t_shore"],
                         t_center=m["t_center"], avoid=m["avoid"], params=PolicyParams(),
                         tide_phase=TidePhase(phase, a, a, b), path_variant="west", region_id=REGION)
    ds.attrs["windows"] = json.dumps([[u.isoformat(), v.isoformat()] for u, v in windows])
    return encode(ds, signing_key=S.signing_key(), policy_version=version, expires=expires, created=created)


def install_state(state: Path, files: list[bytes], *, drifter: str = "fsn-01", crs: str | None = "EPSG:32610") -> Path:
    """An enrolled drifter's state folder with ``files`` installed by the real agent code
    (tasks.simulate.hil.install_set: ``Agent.install``'s inactive slot, set.json, atomic pointer
    switch), trusting the test signing key. Returns the public key's path."""
    install_set(state, files, drifter=drifter, region_id=REGION, crs=crs, trusted_keys=[S.signing_key().public_key()])
    return state / "trusted" / "key0.pub"


def fix_at(t: datetime, ix: float, iy: float = 5.0, *, fix: int = 1, sats: int = 9, hdop: float = 0.9) -> GpsFix:
    """A fix at column ``ix``, row ``iy`` of the channel (cell units; 2.5 = the middle of column 2)."""
    lat, lon = from_utm(X0 + ix * DX, Y0 + iy * DX, ZONE)
    return GpsFix(t, float(lat), float(lon), fix, sats, hdop)


def send_fix(pty: Pty, fix: GpsFix) -> None:
    pty.write(("\r\n".join(nmea_sentences(fix)) + "\r\n").encode())


class LineMotorController(threading.Thread):
    """The far end of the ``line`` protocol on a pty: parses every ``$MOT`` sentence (checksum
    checked), records (monotonic time, throttle, bearing), and answers ``$MOTACK`` while
    ``ack`` is set."""

    def __init__(self, pty: Pty):
        super().__init__(daemon=True)
        self.pty, self.ack, self.running = pty, threading.Event(), True
        self.ack.set()
        self.received: list[tuple[float, float, float]] = []
        self.bad = 0
        self._buf = b""

    def run(self) -> None:
        while self.running:
            self._buf += self.pty.read(0.05)
            while b"\n" in self._buf:
                line, self._buf = self._buf.split(b"\n", 1)
                msg = parse_line_sentence(line)
                if msg is None or msg[0] != "MOT":
                    self.bad += 1
                    continue
                thr, brg = msg[1]
                self.received.append((time.monotonic(), float(thr), float(brg)))
                if self.ack.is_set():
                    body = f"MOTACK,{thr},{brg}"
                    self.pty.write(f"${body}*{line_checksum(body)}\r\n".encode())

    def stop(self) -> None:
        self.running = False
        self.join(2.0)

    def wait_for(self, pred, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred(self.received):
                return True
            time.sleep(0.02)
        return False


def expire_window(t0: datetime, hours: float = 2.0):
    return [(t0 - timedelta(minutes=5), t0 + timedelta(hours=hours))]
