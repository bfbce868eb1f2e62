"""Tide phases of an operational day.

The operational day is the *local* calendar day in the region's time zone (DST days last 23 h
or 25 h); every returned time is UTC-aware. A phase's representative time is when its flow
field is taken from the forecast; its window [valid_from, valid_to) is when drifters use it.
"""

from __future__ import annotations

import re
from datetime import date as Date, datetime, time as Time, timedelta, timezone
from zoneinfo import ZoneInfo

from tasks.vocab import TidePhase

_HHMM = re.compile(r"^(\d{1,2}):(\d{2})(?::(\d{2}))?$")


def _as_date(d) -> Date:
    if isinstance(d, datetime):
        raise ValueError(f"date must be a calendar date (YYYY-MM-DD), got datetime {d!r}")
    if isinstance(d, Date):
        return d
    try:
        return Date.fromisoformat(str(d))
    except ValueError:
        raise ValueError(f"date must be YYYY-MM-DD, got {d!r}") from None


def day_window(date, tz: str) -> tuple[datetime, datetime]:
    """(start_utc, end_utc) of the local day ``date`` in time zone ``tz``: local midnight to
    the next local midnight (23 h / 25 h on DST days)."""
    d = _as_date(date)
    zone = ZoneInfo(tz)
    start = datetime.combine(d, Time(0), tzinfo=zone).astimezone(timezone.utc)
    end = datetime.combine(d + timedelta(days=1), Time(0), tzinfo=zone).astimezone(timezone.utc)
    return start, end


def parse_time_spec(spec) -> tuple[int, int, int] | datetime:
    """A phase time from config: local wall clock ``"HH:MM[:SS]"`` -> (h, m, s), or an ISO
    datetime with a UTC offset -> aware datetime. ValueError otherwise."""
    if isinstance(spec, datetime):
        if spec.tzinfo is None:
            raise ValueError(f"phase time {spec!r} has no time zone")
        return spec
    s = str(spec).strip()
    m = _HHMM.match(s)
    if m:
        h, mi, se = int(m.group(1)), int(m.group(2)), int(m.group(3) or 0)
        if not (h < 24 and mi < 60 and se < 60):
            raise ValueError(f"phase time {spec!r} is not a valid HH:MM[:SS] clock time")
        return (h, mi, se)
    try:
        t = datetime.fromisoformat(s.replace("Z", "+00:00"))
    except ValueError:
        raise ValueError(f"phase time {spec!r} is neither HH:MM[:SS] nor an ISO datetime with offset") from None
    if t.tzinfo is None:
        raise ValueError(f"phase time {spec!r} has no UTC offset; use HH:MM for local time")
    return t


def _resolve(spec, d: Date, zone: ZoneInfo) -> datetime:
    p = parse_time_spec(spec)
    if isinstance(p, datetime):
        return p.astimezone(timezone.utc)
    local = datetime.combine(d, Time(*p), tzinfo=zone)
    utc = local.astimezone(timezone.utc)
    if utc.astimezone(zone).replace(tzinfo=None) != local.replace(tzinfo=None):
        raise ValueError(f"phase time {spec!r} does not exist on {d} in {zone.key} (DST gap)")
    return utc


def select_phases(date, *, tz: str, count: int | None = None, times=None,
                  names: list[str] | None = None) -> list[TidePhase]:
    """The tide phases of local day ``date``.

    ``count``: N equal windows tiling the day, representative time at each window's centre.
    ``times``: explicit representative times (local ``HH:MM`` or ISO with offset, strictly
    increasing, inside the day); windows run between midpoints, the first from the day start,
    the last to the day end. Names default to ``p00``, ``p01``, ...
    """
    d = _as_date(date)
    start, end = day_window(d, tz)
    if (count is None) == (times is None):
        raise ValueError("select_phases needs exactly one of count= or times=")
    if count is not None:
        if not isinstance(count, int) or isinstance(count, bool) or count < 1:
            raise ValueError(f"count must be a positive integer, got {count!r}")
        total = end - start
        edges = [start + total * k // count for k in range(count)] + [end]
        reps = [a + (b - a) / 2 for a, b in zip(edges[:-1], edges[1:])]
    else:
        times = list(times)
        if not times:
            raise ValueError("times must list at least one phase time")
        zone = ZoneInfo(tz)
        reps = [_resolve(t, d, zone) for t in times]
        for t, r in zip(times, reps):
            if not start <= r < end:
                raise ValueError(f"phase time {t!r} ({r.isoformat()}) lies outside the day {start.isoformat()} .. {end.isoformat()}")
        for a, b in zip(reps[:-1], reps[1:]):
            if not b > a:
                raise ValueError(f"phase times must be strictly increasing, got {a.isoformat()} then {b.isoformat()}")
        edges = [start] + [a + (b - a) / 2 for a, b in zip(reps[:-1], reps[1:])] + [end]
    n = len(reps)
    if names is None:
        names = [f"p{k:02d}" for k in range(n)]
    names = [str(x) for x in names]
    if len(names) != n or len(set(names)) != n:
        raise ValueError(f"names must be {n} distinct phase names, got {names!r}")
    return [TidePhase(names[k], reps[k], edges[k], edges[k + 1]) for k in range(n)]


def region_phases(region, date, n_phases: int | None = None) -> list[TidePhase]:
    """The phases of ``region``'s config for ``date`` (``n_phases`` overrides the config)."""
    tp = region.tide_phases
    if n_phases is not None:
        return select_phases(date, tz=region.timezone, count=n_phases)
    if tp.count is not None:
        return select_phases(date, tz=region.timezone, count=tp.count)
    return select_phases(date, tz=region.timezone, times=list(tp.times),
                         names=list(tp.names) if tp.names else None)
