"""The GPS source (hardware/gps.py) on recorded NMEA text — bad checksums, empty fixes, a time
jump, a midnight rollover — through pyserial's real ``loop://`` port, and the on-board UTM
projection (hardware/geodesy.py) against pyproj."""

from __future__ import annotations

import time
from datetime import datetime, timedelta, timezone

import numpy as np
import pytest

from hardware.controller import Controller
from hardware.geodesy import from_utm, to_utm, utm_zone
from hardware.gps import GpsFix, SerialGps, nmea_sentences, read_nmea

# A receiver's output around Walnut Grove (recorded format: u-blox style GGA + RMC per epoch, plus
# a GSV the parser ignores). Epoch 2 has a corrupted checksum, epoch 3 no lock (empty fields),
# epoch 5 jumps an hour ahead.
RECORDED = """\
$GPGGA,170000.00,3814.4740,N,12131.1926,W,1,09,0.9,2.1,M,-30.0,M,,*5A
$GPRMC,170000.00,A,3814.4740,N,12131.1926,W,0.4,178.0,030626,,,A*4F
$GPGSV,3,1,09,02,45,123,38,05,20,045,33,12,60,300,41,15,10,210,22*7B
$GPGGA,170002.00,3814.4730,N,12131.1926,W,1,09,0.9,2.1,M,-30.0,M,,*FF
$GPRMC,170002.00,A,3814.4730,N,12131.1926,W,0.4,178.0,030626,,,A*4E
$GPGGA,170004.00,,,,,0,00,,,M,,M,,*6A
$GPRMC,170004.00,V,,,,,,,030626,,,N*7F
$GPGGA,170006.00,3814.4710,N,12131.1926,W,2,11,0.7,2.0,M,-30.0,M,,*5E
$GPRMC,170006.00,A,3814.4710,N,12131.1926,W,0.4,178.0,030626,,,D*4A
$GPGGA,180008.00,3814.4700,N,12131.1926,W,1,10,0.8,2.0,M,-30.0,M,,*5B
$GPRMC,180008.00,A,3814.4700,N,12131.1926,W,0.4,178.0,030626,,,A*45
"""


def _fix_checksums(text: str) -> list[str]:
    """Recompute the checksums of every line except the deliberately corrupted one (*FF)."""
    out = []
    for line in text.splitlines():
        body, cs = line[1:].split("*")
        if cs != "FF":
            c = 0
            for ch in body:
                c ^= ord(ch)
            cs = f"{c:02X}"
        out.append(f"${body}*{cs}")
    return out


LINES = _fix_checksums(RECORDED)


def test_recorded_nmea():
    fixes, stats = read_nmea(LINES)
    assert stats.bad_checksum == 1 and stats.ignored == 1
    # epoch 2's GGA is lost to its checksum; its RMC alone is not a fix
    assert [f.t.strftime("%H:%M:%S") for f in fixes] == ["17:00:00", "17:00:04", "17:00:06", "18:00:08"]
    first, empty, dgps, jumped = fixes
    assert first.t == datetime(2026, 6, 3, 17, 0, 0, tzinfo=timezone.utc)
    assert first.lat == pytest.approx(38 + 14.4740 / 60) and first.lon == pytest.approx(-(121 + 31.1926 / 60))
    assert (first.fix, first.sats, first.hdop) == (1, 9, 0.9)
    assert empty.lat is None and empty.lon is None and empty.fix == 0
    assert dgps.fix == 2 and dgps.sats == 11
    assert (jumped.t - dgps.t) == timedelta(hours=1, seconds=2)


def test_time_jump_and_empty_fix_reach_the_controller():
    """The recorded fixes fed at their real 2 s spacing: the empty one is no_fix, the hour jump
    is a clock_jump (GPS time moved 3602 s while the monotonic clock moved 2 s)."""
    fixes, _ = read_nmea(LINES)
    ctl = Controller([])
    reasons = [ctl.step(f, 2.0 * k).reason for k, f in enumerate(fixes)]
    assert reasons == ["no_policy", "no_fix", "no_policy", "clock_jump"]


def test_midnight_rollover_and_no_date_before_rmc():
    t = datetime(2026, 6, 3, 23, 59, 58, tzinfo=timezone.utc)
    a = nmea_sentences(GpsFix(t, 38.24, -121.52, 1, 8, 1.0))
    b = nmea_sentences(GpsFix(t + timedelta(seconds=2), 38.24, -121.52, 1, 8, 1.0))
    c = nmea_sentences(GpsFix(t + timedelta(seconds=4), 38.24, -121.52, 1, 8, 1.0))
    # the GGA of 00:00:00 has no RMC of its own (dropped by the link): dated from the previous RMC + 1 day
    fixes, stats = read_nmea([b[0]] + a + [b[0]] + c)
    assert stats.no_date == 1                      # the very first GGA: no date known yet
    assert [f.t for f in fixes] == [t, t + timedelta(seconds=2), t + timedelta(seconds=4)]


def test_serial_loop_port():
    """pyserial's loop:// port: bytes written come back; SerialGps returns fixes, then None."""
    import serial

    port = serial.serial_for_url("loop://", timeout=0.05)
    gps = SerialGps("loop://", serial_port=port)
    port.write(("\r\n".join(LINES[:5]) + "\r\n$GPGGA,garbage\r\nline noise\r\n").encode())
    got = [gps.read(timeout=0.5) for _ in range(2)]
    assert got[0].t.second == 0 and got[1] is None  # epoch 2 lost to its checksum, epoch 3 not sent
    t0 = time.monotonic()
    assert gps.read(timeout=0.2) is None and time.monotonic() - t0 < 1.0
    # the corrupted epoch and the sentence without a checksum; the noise is unparsable
    assert gps.parser.stats.bad_checksum == 2 and gps.parser.stats.unparsable == 1
    gps.close()


def test_babbling_port_does_not_hold_the_loop():
    """A port that never stops sending garbage: read() still returns None at its timeout."""
    class Babbler:
        def readline(self):
            return b"$GPGGA,x*00\r\n"

    gps = SerialGps("unused", serial_port=Babbler())
    t0 = time.monotonic()
    assert gps.read(timeout=0.3) is None
    assert 0.3 <= time.monotonic() - t0 < 1.5 and gps.parser.stats.bad_checksum > 100


def test_sentences_round_trip():
    t = datetime(2026, 6, 3, 17, 0, 2, 500000, tzinfo=timezone.utc)
    f = GpsFix(t, 38.2412345, -121.5198765, 1, 9, 0.9)
    (g,), _ = read_nmea(nmea_sentences(f))
    assert g.t == t and abs(g.lat - f.lat) < 1e-9 and abs(g.lon - f.lon) < 1e-9
    (e,), _ = read_nmea(nmea_sentences(GpsFix(t, None, None, 0, 0, None)))
    assert e.lat is None and e.fix == 0


@pytest.mark.parametrize("epsg,lat,lon", [(32610, (36.0, 42.0), (-126.0, -120.0)),
                                           (32733, (-40.0, -1.0), (12.0, 18.0)),
                                           (32601, (0.5, 80.0), (-180.0, -174.0))])
def test_utm_against_pyproj(epsg, lat, lon):
    from pyproj import Transformer

    rng = np.random.default_rng(epsg)
    la, lo = rng.uniform(*lat, 2000), rng.uniform(*lon, 2000)
    X, Y = Transformer.from_crs("EPSG:4326", f"EPSG:{epsg}", always_xy=True).transform(lo, la)
    zone = utm_zone(epsg)
    x, y = to_utm(la, lo, zone)
    assert np.abs(x - X).max() < 1e-6 and np.abs(y - Y).max() < 1e-6        # metres
    la2, lo2 = from_utm(X, Y, zone)
    assert np.abs(la2 - la).max() < 1e-10 and np.abs(lo2 - lo).max() < 1e-10  # degrees (~10 µm)
    xs, ys = to_utm(float(la[0]), float(lo[0]), zone)                          # the scalar path
    assert isinstance(xs, float) and abs(xs - X[0]) < 1e-6 and abs(ys - Y[0]) < 1e-6


def test_utm_zone_refuses_other_crs():
    with pytest.raises(ValueError, match="UTM"):
        utm_zone("EPSG:3857")


def test_nmea_through_a_real_pty():
    """The recorded receiver output written to the master of a pseudo-terminal, read by
    SerialGps on its slave (a real tty, as a USB receiver is): the good epochs come through, the
    corrupted one is counted and dropped, the no-lock epoch is a fix without a position, the
    hour jump arrives as it was sent — and the controller, fed at the real 2 s spacing, calls
    the empty fix no_fix and the jump a clock_jump."""
    from tests.onboard_support import Pty

    pty = Pty()
    gps = SerialGps(pty.name, baudrate=9600)
    try:
        pty.write(("\r\n".join(LINES) + "\r\n").encode())
        got = []
        while (f := gps.read(timeout=0.5)) is not None:
            got.append(f)
        # the last GGA waits for its RMC, which came: all four epochs, none invented
        assert [f.t.strftime("%H:%M:%S") for f in got] == ["17:00:00", "17:00:04", "17:00:06", "18:00:08"]
        assert got[1].lat is None and got[1].fix == 0
        assert got[2].fix == 2 and got[2].lat == pytest.approx(38 + 14.4710 / 60)
        assert gps.parser.stats.bad_checksum == 1
        ctl = Controller([])
        assert [ctl.step(f, 2.0 * k).reason for k, f in enumerate(got)] == ["no_policy", "no_fix", "no_policy",
                                                                            "clock_jump"]
        # a receiver that goes quiet: read() returns None at its timeout, not later
        t0 = time.monotonic()
        assert gps.read(timeout=0.3) is None and time.monotonic() - t0 < 1.0
    finally:
        gps.close()
        pty.close()
