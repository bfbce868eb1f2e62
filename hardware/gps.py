"""The drifter's GPS: NMEA 0183 (GGA + RMC) from a serial port into :class:`GpsFix` records.

pynmea2 parses and checks each sentence (its checksum included); pyserial reads the port. One
epoch of a receiver is a GGA (position, fix quality, satellites, HDOP, time of day) and an RMC
(date, status) with the same time stamp; :class:`NmeaParser` pairs them and emits one fix per
epoch. A GGA without an RMC of the same epoch takes its date from the latest RMC (rolled over
at midnight); before any RMC no date is known and the GGA is counted as ``no_date`` and dropped,
because a fix without a date cannot select a tide phase. Bad checksums and unparsable lines are
counted, never raised: a noisy serial line must not stop the controller. A GGA with an empty
position (quality 0) is a fix with ``lat = lon = None`` — the controller's "no lock" failsafe.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from datetime import date, datetime, timedelta, timezone

import pynmea2
import serial


@dataclass(frozen=True)
class GpsFix:
    """One GPS epoch. t: UTC time of the fix (aware datetime); lat/lon: degrees WGS84, None with
    no position; fix: GGA quality (0 none, 1 GPS, 2 DGPS, ...); sats: satellites in use; hdop:
    horizontal dilution of precision; x/y: metres in a projected CRS when the source already
    knows them (the simulator's truth; the controller always projects lat/lon itself)."""

    t: datetime
    lat: float | None
    lon: float | None
    fix: int
    sats: int | None = None
    hdop: float | None = None


@dataclass
class ParserStats:
    sentences: int = 0
    fixes: int = 0
    bad_checksum: int = 0
    unparsable: int = 0
    no_date: int = 0
    ignored: int = 0


def _float(v) -> float | None:
    try:
        return float(v) if v not in (None, "") else None
    except (TypeError, ValueError):
        return None


def _int(v) -> int | None:
    try:
        return int(v) if v not in (None, "") else None
    except (TypeError, ValueError):
        return None


@dataclass
class NmeaParser:
    """Feed NMEA lines (str or bytes), collect :class:`GpsFix` per epoch; counters in ``stats``."""

    stats: ParserStats = field(default_factory=ParserStats)
    _date: date | None = None
    _last_tod: object = None
    _pending: dict | None = None  # the GGA of the current epoch, awaiting its RMC

    def feed(self, line) -> list[GpsFix]:
        if isinstance(line, bytes):
            line = line.decode("ascii", errors="replace")
        line = line.strip()
        if not line:
            return []
        self.stats.sentences += 1
        try:
            msg = pynmea2.parse(line, check=True)
        except pynmea2.ChecksumError:
            self.stats.bad_checksum += 1
            return []
        except (pynmea2.ParseError, ValueError, TypeError, AttributeError):
            self.stats.unparsable += 1
            return []
        kind = getattr(msg, "sentence_type", "")
        out: list[GpsFix] = []
        try:
            if kind == "GGA":
                out += self._flush(msg.timestamp)
                self._pending = {"tod": msg.timestamp, "lat": msg.latitude if msg.lat else None,
                                 "lon": msg.longitude if msg.lon else None, "fix": _int(msg.gps_qual) or 0,
                                 "sats": _int(msg.num_sats), "hdop": _float(msg.horizontal_dil)}
            elif kind == "RMC":
                if msg.datestamp is not None and msg.timestamp is not None:
                    self._date, self._last_tod = msg.datestamp, msg.timestamp
                if self._pending is not None and self._pending["tod"] == msg.timestamp:
                    out += self._emit(self._pending, msg.datestamp, void=msg.status != "A")
                    self._pending = None
            else:
                self.stats.ignored += 1
        except (ValueError, TypeError, AttributeError):
            self.stats.unparsable += 1
        return out

    def flush(self) -> list[GpsFix]:
        """Emit the pending GGA (end of input)."""
        return self._flush(None)

    def _flush(self, new_tod) -> list[GpsFix]:
        p, self._pending = self._pending, None
        if p is None or p["tod"] is None or p["tod"] == new_tod:
            return []
        if self._date is None:
            self.stats.no_date += 1
            return []
        d = self._date
        if self._last_tod is not None and p["tod"] < self._last_tod:
            d = d + timedelta(days=1)  # GGA after midnight, RMC date still yesterday's
        return self._emit(p, d, void=False)

    def _emit(self, p: dict, d: date | None, *, void: bool) -> list[GpsFix]:
        if d is None or p["tod"] is None:
            self.stats.no_date += 1
            return []
        tod = p["tod"]
        t = datetime.combine(d, tod.replace(tzinfo=None), tzinfo=timezone.utc)
        lat, lon, q = p["lat"], p["lon"], p["fix"]
        if void or q == 0 or lat is None or lon is None:
            lat, lon = None, None
            q = 0 if void else q
        self.stats.fixes += 1
        return [GpsFix(t=t, lat=lat, lon=lon, fix=q, sats=p["sats"], hdop=p["hdop"])]


class SerialGps:
    """GPS source on a serial port (pyserial): ``read(timeout)`` returns the next fix or None.

    ``port`` is a device (``/dev/ttyUSB0``) or any pyserial URL (``loop://`` in the tests)."""

    def __init__(self, port: str, *, baudrate: int = 9600, serial_port=None):
        self.port = serial_port if serial_port is not None else serial.serial_for_url(port, baudrate=baudrate, timeout=0.2)
        self.parser = NmeaParser()
        self._queue: list[GpsFix] = []

    def read(self, timeout: float) -> GpsFix | None:
        """The next complete fix, waiting at most ``timeout`` seconds (None when none came)."""
        deadline = time.monotonic() + timeout
        while not self._queue and time.monotonic() < deadline:  # a stream of garbage must not hold us
            line = self.port.readline()
            if line:
                self._queue += self.parser.feed(line)
        return self._queue.pop(0) if self._queue else None

    def close(self) -> None:
        self.port.close()


def read_nmea(lines) -> tuple[list[GpsFix], ParserStats]:
    """All fixes of recorded NMEA text (an iterable of lines); for logs and tests."""
    p = NmeaParser()
    out: list[GpsFix] = []
    for line in lines:
        out += p.feed(line)
    out += p.flush()
    return out, p.stats


def _checksum(body: str) -> str:
    c = 0
    for ch in body:
        c ^= ord(ch)
    return f"{c:02X}"


def nmea_sentences(fix: GpsFix) -> list[str]:
    """GGA + RMC sentences (with checksums) for a fix — what a receiver would send; used by the
    simulator's serial mode and the tests."""
    tod = fix.t.strftime("%H%M%S") + f".{fix.t.microsecond // 10000:02d}"
    if fix.lat is None or fix.lon is None:
        pos = ",,,"
    else:
        la, lo = abs(fix.lat), abs(fix.lon)
        pos = (f"{int(la):02d}{(la - int(la)) * 60:010.7f},{'N' if fix.lat >= 0 else 'S'},"
               f"{int(lo):03d}{(lo - int(lo)) * 60:010.7f},{'E' if fix.lon >= 0 else 'W'}")
    sats = "" if fix.sats is None else f"{fix.sats:02d}"
    hdop = "" if fix.hdop is None else f"{fix.hdop:.1f}"
    gga = f"GPGGA,{tod},{pos},{fix.fix},{sats},{hdop},1.0,M,-30.0,M,,"
    status = "A" if fix.fix > 0 and fix.lat is not None else "V"
    rmc = f"GPRMC,{tod},{status},{pos},0.0,0.0,{fix.t.strftime('%d%m%y')},,,A"
    return [f"${s}*{_checksum(s)}" for s in (gga, rmc)]
