"""Tide phases: windows tile the local day exactly, DST days, explicit times."""

from datetime import datetime, timedelta, timezone
from zoneinfo import ZoneInfo

import pytest

from tasks.ingest.tides import day_window, select_phases

TZ = "America/Los_Angeles"
H = timedelta(hours=1)


@pytest.mark.parametrize("date, hours", [("2026-06-15", 24), ("2026-03-08", 23), ("2026-11-01", 25)])
def test_day_window_is_the_local_day(date, hours):
    start, end = day_window(date, TZ)
    assert start.tzinfo == timezone.utc and end - start == hours * H
    for t, d in ((start, date), (end, None)):
        local = t.astimezone(ZoneInfo(TZ))
        assert (local.hour, local.minute) == (0, 0)
    assert start.astimezone(ZoneInfo(TZ)).date().isoformat() == date


def test_summer_day_starts_at_07_utc():
    assert day_window("2026-06-15", TZ)[0] == datetime(2026, 6, 15, 7, tzinfo=timezone.utc)   # PDT = UTC-7


@pytest.mark.parametrize("date", ["2026-06-15", "2026-03-08", "2026-11-01"])
@pytest.mark.parametrize("count", [1, 7, 12])
def test_count_windows_tile_the_day(date, count):
    start, end = day_window(date, TZ)
    ph = select_phases(date, tz=TZ, count=count)
    assert [p.name for p in ph] == [f"p{k:02d}" for k in range(count)]
    assert ph[0].valid_from == start and ph[-1].valid_to == end
    for a, b in zip(ph[:-1], ph[1:]):
        assert a.valid_to == b.valid_from
    length = (end - start) / count
    for p in ph:
        assert abs((p.valid_to - p.valid_from) - length) <= timedelta(microseconds=1)
        assert abs((p.time - p.valid_from) - (p.valid_to - p.time)) <= timedelta(microseconds=1)
    assert sum((p.valid_to - p.valid_from for p in ph), timedelta()) == end - start


def test_dst_day_windows_are_23_over_n_hours():
    ph = select_phases("2026-03-08", tz=TZ, count=12)
    assert all(p.valid_to - p.valid_from == timedelta(minutes=115) for p in ph)   # 23 h / 12


def test_explicit_times_windows_between_midpoints():
    ph = select_phases("2026-06-15", tz=TZ, times=["03:00", "09:00", "18:30"], names=["ebb", "slack", "flood"])
    start, end = day_window("2026-06-15", TZ)
    assert [p.name for p in ph] == ["ebb", "slack", "flood"]
    assert [p.time for p in ph] == [start + 3 * H, start + 9 * H, start + 18.5 * H]
    assert ph[0].valid_from == start and ph[0].valid_to == start + 6 * H
    assert ph[1].valid_from == start + 6 * H and ph[1].valid_to == start + 13.75 * H
    assert ph[2].valid_from == start + 13.75 * H and ph[2].valid_to == end


def test_explicit_iso_times_and_local_times_agree():
    a = select_phases("2026-06-15", tz=TZ, times=["10:00"])
    b = select_phases("2026-06-15", tz=TZ, times=["2026-06-15T17:00:00Z"])
    assert a == b


def test_local_times_after_dst_change_are_offset_correctly():
    # 2026-11-01: 01:00-02:00 happens twice; 12:00 local is PST = UTC-8
    (p,) = select_phases("2026-11-01", tz=TZ, times=["12:00"])
    assert p.time == datetime(2026, 11, 1, 20, tzinfo=timezone.utc)


@pytest.mark.parametrize("times, msg", [
    (["2026-06-16T08:00:00Z"], "outside the day"),
    (["2026-06-15T06:59:59Z"], "outside the day"),
    (["09:00", "08:00"], "strictly increasing"),
    (["25:00"], "not a valid"),
    (["noon"], "neither HH:MM"),
    (["2026-06-15T10:00:00"], "no UTC offset"),
    ([], "at least one"),
])
def test_bad_explicit_times(times, msg):
    with pytest.raises(ValueError, match=msg):
        select_phases("2026-06-15", tz=TZ, times=times)


def test_nonexistent_local_time_on_spring_forward_day():
    with pytest.raises(ValueError, match="does not exist"):
        select_phases("2026-03-08", tz=TZ, times=["02:30"])


def test_count_or_times_exactly_one():
    with pytest.raises(ValueError, match="exactly one"):
        select_phases("2026-06-15", tz=TZ)
    with pytest.raises(ValueError, match="exactly one"):
        select_phases("2026-06-15", tz=TZ, count=2, times=["01:00"])
    with pytest.raises(ValueError, match="positive integer"):
        select_phases("2026-06-15", tz=TZ, count=0)
    with pytest.raises(ValueError, match="distinct"):
        select_phases("2026-06-15", tz=TZ, times=["01:00", "02:00"], names=["a", "a"])
    with pytest.raises(ValueError, match="YYYY-MM-DD"):
        select_phases("15/06/2026", tz=TZ, count=2)
