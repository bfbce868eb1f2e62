"""Tide phases of an operational day.

The operational day is the *local* calendar day in the region's time zone (DST days last 23 h
or 25 h); every returned time is UTC-aware. A phase's representative time is when its flow
field is taken from the forecast; its windows (the first is [valid_from, valid_to)) are when
drifters use it. Three rules make them: ``tide`` (:func:`forecast_phases`: the stages of the
forecast's along-channel flow, ``tasks.ingest.tidal_signal``), ``clock`` (equal windows) and
explicit ``times`` (:func:`select_phases`).
"""

from __future__ import annotations

import re
from typing import NamedTuple
from datetime import date as Date, datetime, time as Time, timedelta, timezone
from zoneinfo import ZoneInfo

import numpy as np

from tasks.ingest import tidal_signal as ts
from tasks.ingest.deviation import water_flow, window_deviation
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


# --- phases that follow the tide (SPEC §2) ------------------------------------------------------
#
# Recurrence: a stage recurs within a day (two floods with a semidiurnal tide). Each phase label
# (e.g. ``flood2``: the second part of a flood by phase angle) gets ONE policy serving every
# window of that label in the day (typically two, one per cycle). Its representative time is the
# centre (by phase angle) of whichever of its windows gives the smallest water-wide max δ, and δ
# covers all of its windows, so the diurnal inequality between the two floods is inside δ and
# therefore inside the bounds of the policy. This halves the solves against one policy per
# occurrence and keeps every window at 1/count of a tidal cycle (δ ∝ window length).

FIT_MARGIN_S = 6 * 3600.0       # forecast steps used around the day for the fit and crossings
MIN_TIDE_AMPLITUDE_M_S = 0.02   # below this semidiurnal amplitude (or R² < 0.5): no tide


class PhaseSet(NamedTuple):
    """The day's tide phases, each phase's window deviation, and how they were made."""

    phases: list
    deviations: list            # tasks.ingest.deviation.Deviation per phase
    rule: str                   # "tide", "clock" or "times"
    note: str                   # "" or why the rule fell back / what was subdivided
    signal: object              # tidal_signal.SectionSignal (rule tide) or None
    splits: dict                # {label: times halved} (rule tide; config clock/times: pieces)
    forced: bool = False        # n_phases forced equal clock windows: solved with the fixed bounds


def resolve_section(region) -> tuple[str, object]:
    """(name, where) of the section whose along-channel flow drives the tide rule: the
    configured ``tide_phases.section`` (a ``synthetic.sections`` name, a point (x, y) or a line
    ((x1, y1), (x2, y2)) in the region CRS, metres), else the synthetic config's main inflow
    section (most negative share). ``where`` is a point (x, y) or a line (two points)."""
    tp = region.tide_phases
    sec = getattr(tp, "section", None)
    named = {s.name: s.at for s in region.synthetic.sections} if region.synthetic else {}
    if sec is None:
        if not named:
            raise ValueError("region config key 'tide_phases.section' is needed for rule: tide "
                             "(a point [x, y] in the region CRS on the main channel), or use rule: clock")
        s = min(region.synthetic.sections, key=lambda s: s.outflow_share)
        return s.name, s.at
    if isinstance(sec, str):
        if sec not in named:
            raise ValueError(f"region config key 'tide_phases.section': no section {sec!r} in synthetic.sections "
                             f"(have {sorted(named)}); give a point [x, y] in the region CRS instead")
        return sec, named[sec]
    if isinstance(sec[0], (tuple, list)):
        (x1, y1), (x2, y2) = sec
        return f"line {x1:.0f},{y1:.0f}-{x2:.0f},{y2:.0f}", ((float(x1), float(y1)), (float(x2), float(y2)))
    return f"point {sec[0]:.0f},{sec[1]:.0f}", (float(sec[0]), float(sec[1]))


def _phases_from_bins(bins, start_s: float, end_s: float):
    """{label: [(from_s, to_s, centre_s), ...]} of the bins clipped to the day, edges rounded to
    whole seconds (shared edges round alike, so the windows stay contiguous)."""
    out: dict[str, list] = {}
    for b in bins:
        lo, hi = max(round(b.t0), start_s), min(round(b.t1), end_s)
        if hi <= lo:
            continue
        c = round(0.5 * (b.t0 + b.t1))          # whole seconds: the time the flow is taken at
        out.setdefault(b.label, []).append((lo, hi, c if lo <= c < hi else (lo + hi) // 2))
    return out


def _tide_rule(region, count, times_s, u, v, water, grid, start, end):
    """((phases, deviations, splits) or None when the signal has no tide, signal, note): the
    tide rule of :func:`forecast_phases`, halving phases without headway (``min_headway_m_s``)."""
    tp = region.tide_phases
    name, at = resolve_section(region)
    s0, s1 = start.timestamp(), end.timestamp()
    axis = None
    if isinstance(at[0], tuple):                       # a line across the channel: its normal
        (x1, y1), (x2, y2) = at
        cells = ts.line_cells(grid, water, at[0], at[1])
        axis = (y2 - y1, -(x2 - x1))
        at = (0.5 * (x1 + x2), 0.5 * (y1 + y2))
    else:
        cells = ts.section_cells(grid, water, at)
    keep = (times_s >= s0 - FIT_MARGIN_S) & (times_s <= s1 + FIT_MARGIN_S)
    keep &= np.isfinite(u[:, cells]).all(axis=1) & np.isfinite(v[:, cells]).all(axis=1)
    t = times_s[keep]
    sig = ts.along_channel(t, u[keep], v[keep], cells, name=name, at=at,
                           flood_bearing_deg=getattr(tp, "flood_bearing_deg", None), axis=axis)
    fit = ts.harmonic_fit(sig.times_s, sig.flow)
    day = np.linspace(s0, s1, 25)
    amp = float(fit.amplitude(day).mean())
    if fit.r2 < 0.5 or amp < MIN_TIDE_AMPLITUDE_M_S:
        return None, sig, (f"no tide in the signal at {name} (semidiurnal amplitude {amp:.3f} m/s, "
                           f"fit R² {fit.r2:.2f}): {count} equal clock windows")
    note = ""
    level = 0.0
    if not ts.zero_crossings(sig.times_s, sig.flow):
        level = float(fit.coef[0])
        note = (f"the tide does not reverse the flow at {name}: stages from the tidal part "
                f"(crossings of the signal through its tidal mean {level:.3f} m/s)")
    p = region.policy
    mode = p.window_bounds
    min_s = float(getattr(tp, "min_headway_m_s", 0.05))
    max_splits = int(getattr(tp, "max_splits", 3))
    splits: dict[str, int] = {}
    at_water = water_flow(u, v, water)      # once for every candidate's δ below
    while True:
        bins = ts.stage_bins(sig, fit, count, level=level, splits=splits)
        groups = _phases_from_bins(bins, s0, s1)
        chosen = []
        for label, wins in groups.items():
            spans = [(a, b) for a, b, _ in wins]
            best = None
            for a, b, c in wins:
                dev = window_deviation(times_s, u, v, water, c, spans, at_water=at_water)
                score = dev.p95_m_s if mode == "p95" else dev.max_m_s
                if best is None or score < best[0] - 1e-12:
                    best = (score, c, dev)
            chosen.append((spans[0][0], label, spans, best))
        chosen.sort()
        if mode == "off":
            break
        bad = {lab.split("-")[0] for _, lab, _, (score, _, _) in chosen
               if p.a_center - p.b_center - score <= min_s and splits.get(lab.split("-")[0], 0) < max_splits}
        if not bad:
            break
        for lab in bad:
            splits[lab] = splits.get(lab, 0) + 1
    spans_all = sorted(w for _, _, spans, _ in chosen for w in spans)
    if spans_all[0][0] != s0 or spans_all[-1][1] != s1 or any(a[1] != b[0] for a, b in zip(spans_all, spans_all[1:])):
        raise ValueError(f"tide phases of the day from {start.isoformat()} do not tile it (irregular signal at {name}); "
                         "use tide_phases.rule: clock")
    utc = lambda x: datetime.fromtimestamp(x, timezone.utc)  # noqa: E731
    phases, devs = [], []
    for _, label, spans, (_, c, dev) in chosen:
        wins = tuple((utc(a), utc(b)) for a, b in spans)
        phases.append(TidePhase(label, utc(c), wins[0][0], wins[0][1], wins))
        devs.append(dev)
    if splits:
        sub = ", ".join(f"{k} x{2 ** n}" for k, n in sorted(splits.items()))
        note = "; ".join(x for x in (note, f"subdivided where a_center - b_center - delta <= {min_s:g} m/s: {sub}") if x)
    return (phases, devs, splits), sig, note


def forecast_phases(region, date, *, grid, water, times_s, u, v, n_phases: int | None = None) -> PhaseSet:
    """The tide phases of local day ``date`` from the forecast itself, with each phase's δ.

    ``times_s``: forecast step times (s since 1970 UTC, increasing); ``u``, ``v``: flow on the
    solve grid (time, iy, ix), m/s, east/north, y up; ``water``: bool ``[iy, ix]``. The rule is
    the config's ``tide_phases.rule`` (``tide``: stages of the along-channel signal, see
    ``tasks.ingest.tidal_signal``; ``clock``: ``count`` equal windows) or explicit ``times``;
    ``n_phases`` forces that many equal clock windows (quick runs, the paper's behaviour: they
    are solved with its fixed bounds, ``forced``). Configured clock or explicit-time windows
    without headway are cut into pieces (:func:`_split_without_headway`). A signal without tide
    falls back to equal windows with a note, not an error."""
    times_s = np.asarray(times_s, dtype=np.float64)
    tp = region.tide_phases
    start, end = day_window(date, region.timezone)
    rule = "times" if (n_phases is None and tp.count is None) else "clock"
    note, signal, splits = "", None, {}
    if n_phases is None and tp.count is not None and getattr(tp, "rule", "clock") == "tide":
        res, signal, note = _tide_rule(region, tp.count, times_s, u, v, water, grid, start, end)
        if res is not None:
            phases, devs, splits = res
            return PhaseSet(phases, devs, "tide", note, signal, splits)
    phases = region_phases(region, date, n_phases)
    devs = [window_deviation(times_s, u, v, water, p.time.timestamp(),
                             [(a.timestamp(), b.timestamp()) for a, b in p.windows]) for p in phases]
    if n_phases is not None:     # quick runs, the paper's behaviour: its fixed bounds (window.py)
        return PhaseSet(phases, devs, rule, note, signal, splits, forced=True)
    phases, devs, splits = _split_without_headway(region, phases, devs, times_s, u, v, water)
    if splits:
        sub = ", ".join(f"{k} x{2 ** n}" for k, n in sorted(splits.items()))
        note = "; ".join(x for x in (note, f"subdivided where a_center - b_center - delta <= "
                                     f"{float(getattr(tp, 'min_headway_m_s', 0.05)):g} m/s: {sub}") if x)
    return PhaseSet(phases, devs, rule, note, signal, splits)


def _split_without_headway(region, phases, devs, times_s, u, v, water):
    """Clock and explicit-time phases whose window leaves the drifter no headway
    (a_center - b_center - δ <= ``tide_phases.min_headway_m_s``) cut into 2, 4, ... equal
    windows (at most 2 ** ``tide_phases.max_splits``), named ``NAME-a``, ``NAME-b``, ... as the
    tide rule names its halves; each
    piece's flow is taken at its centre. δ shrinks with the window, so this is the same remedy
    as the tide rule's halving; a piece that still has no headway is refused at the solve
    (tasks/solve/window.py), never solved with δ dropped. Returns (phases, devs, splits)."""
    p, tp = region.policy, region.tide_phases
    if p.window_bounds == "off":
        return phases, devs, {}
    min_s = float(getattr(tp, "min_headway_m_s", 0.05))
    max_splits = int(getattr(tp, "max_splits", 3))

    def score(dev):
        return dev.p95_m_s if p.window_bounds == "p95" else dev.max_m_s

    out_p, out_d, splits = [], [], {}
    for ph, dev in zip(phases, devs):
        n, pieces = 0, [(ph, dev)]
        while n < max_splits and any(p.a_center - p.b_center - score(d) <= min_s for _, d in pieces):
            n += 1
            k = 2 ** n
            pieces = []
            for i in range(k):
                spans = []
                for a, b in ph.windows:
                    a_s, b_s = a.timestamp(), b.timestamp()
                    lo = round(a_s + (b_s - a_s) * i / k)
                    hi = round(a_s + (b_s - a_s) * (i + 1) / k)
                    spans.append((lo, hi))
                c = (spans[0][0] + spans[0][1]) // 2
                utc = lambda x: datetime.fromtimestamp(x, timezone.utc)  # noqa: E731
                wins = tuple((utc(lo), utc(hi)) for lo, hi in spans)
                piece = TidePhase(f"{ph.name}-{_piece_letters(i, k)}", utc(c), wins[0][0], wins[0][1], wins)
                pieces.append((piece, window_deviation(times_s, u, v, water, float(c), spans)))
        if n:
            splits[ph.name] = n
        for piece, d in pieces:
            out_p.append(piece)
            out_d.append(d)
    return out_p, out_d, splits


def _piece_letters(i: int, k: int) -> str:
    """a, b, ... for piece ``i`` of ``k`` (aa, ab, ... beyond 26 pieces)."""
    return chr(ord("a") + i) if k <= 26 else chr(ord("a") + i // 26) + chr(ord("a") + i % 26)
