"""Tide phases follow the synthetic M2/S2 tide: checked against the generator's analytic discharge
(flood = Q_total < 0: northward, up the Sacramento) on a spring day, a neap day and both DST days;
δ against a brute-force maximum; the no-tide and non-reversing fallbacks; subdivision."""

from __future__ import annotations

import math
from dataclasses import replace
from datetime import date as Date, datetime, timedelta, timezone

import numpy as np
import pytest

from tasks.ingest.region import RegionConfig, default_region_path
from tasks.ingest.synthetic import (M2_PERIOD_S, S2_PERIOD_S, discharge, model_water, simulate,
                                    streamfunction, unit_velocity)
from tasks.ingest.tides import day_window, forecast_phases, select_phases

RES = 20.0
TZ = "America/Los_Angeles"


@pytest.fixture(scope="module")
def region():
    r = RegionConfig.load(default_region_path())
    assert r.tide_phases.rule == "tide" and r.tide_phases.section == "sacramento_upstream"
    return replace(r, synthetic=replace(r.synthetic, model_resolution_m=RES))


def envelope(s, t):
    """|M2 + S2| amplitude (m³/s) at t: the spring-neap envelope, independent of the code."""
    w1, w2 = 2 * math.pi / M2_PERIOD_S, 2 * math.pi / S2_PERIOD_S
    rel = (w2 - w1) * t - math.radians(s.s2.phase_deg - s.m2.phase_deg)
    return abs(s.m2.amplitude_m3s + s.s2.amplitude_m3s * complex(math.cos(rel), math.sin(rel)))


def spring_and_neap(region):
    days = [Date(2026, 6, 1) + timedelta(d) for d in range(30)]
    e = [envelope(region.synthetic, day_window(d, TZ)[0].timestamp() + 12 * 3600) for d in days]
    return days[int(np.argmax(e))], days[int(np.argmin(e))], max(e), min(e)


@pytest.fixture(scope="module")
def days(region):
    spring, neap, hi, lo = spring_and_neap(region)
    assert hi > 950 and lo < 650                      # 800 ± 200 m³/s
    out = {}
    for d in (spring, neap, Date(2026, 3, 8), Date(2026, 11, 1)):
        g, w, t, u, v = simulate(region, d.isoformat())
        out[d.isoformat()] = (forecast_phases(region, d.isoformat(), grid=g, water=w, times_s=t, u=u, v=v),
                              (g, w, t, u, v))
    return out


def zeros(s, t0, t1):
    """Zero crossings of the analytic Q in [t0, t1] on a 10 s grid: (time, 'hw'|'lw'); hw is
    flood -> ebb (Q from < 0 to > 0)."""
    t = np.arange(t0, t1, 10.0)
    q = discharge(s, t)
    k = np.nonzero(np.sign(q[:-1]) != np.sign(q[1:]))[0]
    return [(t[i], "hw" if q[i] < 0 else "lw") for i in k]


def test_windows_tile_the_day_and_differ_day_to_day(region, days):
    firsts = {}
    for d, (ps, _) in days.items():
        start, end = day_window(d, TZ)
        assert ps.rule == "tide" and ps.signal.name == "sacramento_upstream"
        assert ps.note == "" or ps.note.startswith("subdivided")        # spring slacks may be halved
        assert math.cos(math.radians(ps.signal.flood_bearing_deg)) > 0.5       # flood runs up-river (north)
        wins = sorted(w for p in ps.phases for w in p.windows)
        assert wins[0][0] == start and wins[-1][1] == end
        assert all(a[1] == b[0] for a, b in zip(wins[:-1], wins[1:]))
        assert sum((b - a for a, b in wins), timedelta()) == end - start   # 23 h / 25 h on DST days
        assert len({p.name for p in ps.phases}) == len(ps.phases) == 12 + sum(2 ** k - 1 for k in ps.splits.values())
        for p in ps.phases:
            assert (p.valid_from, p.valid_to) == p.windows[0]
            assert any(a <= p.time < b for a, b in p.windows)
            # one policy per label serving each occurrence: windows one tidal cycle apart
            for (a, _), (b, _) in zip(p.windows[:-1], p.windows[1:]):
                if a != start:
                    assert abs((b - a).total_seconds() - M2_PERIOD_S) < 1.5 * 3600
        firsts[d] = {p.name: p.valid_from.astimezone(timezone.utc).time() for p in ps.phases}
    spring = min(days)
    nxt = (Date.fromisoformat(spring) + timedelta(1)).isoformat()
    g, w, t, u, v = simulate(region, nxt)
    later = forecast_phases(region, nxt, grid=g, water=w, times_s=t, u=u, v=v)
    a = next(p for p in days[spring][0].phases if p.name == "hwslack")
    b = next(p for p in later.phases if p.name == "hwslack")
    shift = ((b.windows[0][0] - a.windows[0][0]).total_seconds() - 86400.0) % M2_PERIOD_S
    assert 10 * 60 < shift < 90 * 60                 # the tide comes ~50 min later each day


def test_stages_hold_the_right_sign_and_slacks_hold_the_crossings(region, days):
    s = region.synthetic
    for d, (ps, _) in days.items():
        start, end = day_window(d, TZ)
        for p in ps.phases:
            for a, b in p.windows:
                t = np.arange(a.timestamp(), b.timestamp() + 1, 30.0)
                q = discharge(s, t)
                if p.name.startswith("flood"):
                    assert np.all(q < 0), (d, p.name, a)         # flood: only positive along-channel flow
                elif p.name.startswith("ebb"):
                    assert np.all(q > 0), (d, p.name, a)
                elif a != start and b != end:                    # a whole slack window
                    z = zeros(s, a.timestamp(), b.timestamp())
                    kind = "hw" if p.name.startswith("hwslack") else "lw"
                    if "-" in p.name:                            # a halved slack: at most its crossing
                        assert [k for _, k in z] in ([], [kind]), (d, p.name, a, z)
                    else:
                        assert [k for _, k in z] == [kind], (d, p.name, a, z)
        slack = [(a.timestamp(), b.timestamp(), p.name) for p in ps.phases for a, b in p.windows if "slack" in p.name]
        for tz_, kind in zeros(s, start.timestamp(), end.timestamp()):
            assert any(a <= tz_ <= b and n.split("-")[0] == kind + "slack" for a, b, n in slack), (d, tz_)


def test_delta_is_the_max_deviation_over_the_windows(region, days):
    """δ(x) = |w1(x)| max_t |Q(t) − Q(t_rep)| with Q linear between forecast steps: brute force
    on a 1 s grid (every knot included) against the knot evaluation of tasks.ingest.deviation."""
    d = sorted(days)[0]
    ps, (g, w, t, u, v) = days[d]
    water = model_water(region, g)
    u1, v1 = unit_velocity(streamfunction(water, g, region.synthetic.sections), g, region.synthetic.depth_m, water)
    speed = np.hypot(u1, v1)[water]
    q = discharge(region.synthetic, t)
    for p, dev in zip(ps.phases, ps.deviations):
        q_rep = np.interp(p.time.timestamp(), t, q)
        grid = lambda a, b: np.arange(a.timestamp(), b.timestamp() + 0.5, 1.0)  # noqa: E731  (every second)
        worst = max(np.abs(np.interp(grid(a, b), t, q) - q_rep).max() for a, b in p.windows)
        np.testing.assert_allclose(dev.field[water], worst * speed, rtol=1e-6, atol=1e-9)
        assert dev.max_m_s == pytest.approx(worst * speed.max(), rel=1e-6)
        assert dev.p95_m_s == pytest.approx(worst * np.percentile(speed, 95), rel=1e-6)
        assert np.all(dev.field[~water] == 0)


def test_spring_windows_deviate_more_than_neap(region, days):
    spring, neap, _, _ = spring_and_neap(region)
    dmax = {d: max(x.max_m_s for x in days[d.isoformat()][0].deviations) for d in (spring, neap)}
    assert dmax[spring] > 1.3 * dmax[neap]


def run(region, d="2026-06-15", **synth):
    r = replace(region, synthetic=replace(region.synthetic, **synth)) if synth else region
    g, w, t, u, v = simulate(r, d)
    return forecast_phases(r, d, grid=g, water=w, times_s=t, u=u, v=v), t


def test_steady_river_falls_back_to_equal_windows(region):
    flat = replace(region.synthetic.m2, amplitude_m3s=0.0)
    ps, _ = run(region, m2=flat, s2=flat)
    assert ps.rule == "clock" and "no tide" in ps.note
    assert ps.phases == select_phases("2026-06-15", tz=TZ, count=12)
    assert all(x.max_m_s == pytest.approx(0.0, abs=1e-12) for x in ps.deviations)


def test_tide_that_does_not_reverse_the_flow(region):
    s = region.synthetic
    ps, t = run(region, m2=replace(s.m2, amplitude_m3s=150.0), s2=replace(s.s2, amplitude_m3s=0.0))
    assert ps.rule == "tide" and "does not reverse" in ps.note
    r2 = replace(s, m2=replace(s.m2, amplitude_m3s=150.0), s2=replace(s.s2, amplitude_m3s=0.0))
    for p in ps.phases:
        for a, b in p.windows:
            q = discharge(r2, np.arange(a.timestamp(), b.timestamp() + 1, 60.0)) - s.river_discharge_m3s
            if p.name.startswith("flood"):
                assert np.all(q < 0)


def test_coarse_phases_are_subdivided(region):
    """With ā − b̄ = 0.3 m/s the slack windows of a spring day leave no headway: they are halved
    until every phase has a − b − δ > min_headway (or max_splits is reached)."""
    spring, _, _, _ = spring_and_neap(region)
    r = replace(region, policy=replace(region.policy, a_center=0.4, b_center=0.1))
    ps, _ = run(r, spring.isoformat())
    assert ps.rule == "tide" and "subdivided" in ps.note and ps.splits
    assert len(ps.phases) > 12 and any("-a" in p.name for p in ps.phases)
    start, end = day_window(spring, TZ)
    wins = sorted(w for p in ps.phases for w in p.windows)
    assert wins[0][0] == start and wins[-1][1] == end and all(a[1] == b[0] for a, b in zip(wins[:-1], wins[1:]))
    for p, dev in zip(ps.phases, ps.deviations):
        base = p.name.split("-")[0]
        assert 0.4 - 0.1 - dev.max_m_s > 0.05 or ps.splits.get(base, 0) == r.tide_phases.max_splits
    unsplit, _ = run(replace(r, policy=replace(r.policy, window_bounds="off")), spring.isoformat())
    assert len(unsplit.phases) == 12 and not unsplit.splits


def assert_pieces_of(ps, whole, a_minus_b: float, min_headway: float, max_splits: int):
    """Every phase of ``whole`` is in ``ps`` as itself or as its equal pieces NAME-a, NAME-b, ...
    tiling its window, and every piece has headway (a − b − δ > min_headway) unless its
    phase was cut max_splits times."""
    for p in whole:
        pieces = [q for q in ps.phases if q.name == p.name or q.name.startswith(p.name + "-")]
        n = ps.splits.get(p.name, 0)
        assert len(pieces) == 2 ** n
        assert pieces[0].valid_from == p.valid_from and pieces[-1].valid_to == p.valid_to
        assert all(a.valid_to == b.valid_from for a, b in zip(pieces[:-1], pieces[1:]))
        assert len({q.valid_to - q.valid_from for q in pieces}) == 1
        for q in pieces:
            dev = ps.deviations[ps.phases.index(q)]
            assert a_minus_b - dev.max_m_s > min_headway or n == max_splits


def test_clock_rule_and_override_still_work(region):
    """Clock windows stay the configured ones, cut into equal pieces where the flow changes
    more within a window than the drifter can out-run (never solved with δ dropped)."""
    tp = region.tide_phases
    clock = replace(region, tide_phases=replace(tp, rule="clock"))
    ps, _ = run(clock)
    ab = region.policy.a_center - region.policy.b_center
    assert ps.rule == "clock" and ps.splits and "subdivided" in ps.note
    assert_pieces_of(ps, select_phases("2026-06-15", tz=TZ, count=12), ab, tp.min_headway_m_s, tp.max_splits)
    off = replace(clock, policy=replace(region.policy, window_bounds="off"))  # the paper's fixed bounds: no cut
    assert run(off)[0].phases == select_phases("2026-06-15", tz=TZ, count=12)
    ps, _ = run(region)
    g, w, t, u, v = simulate(region, "2026-06-15")
    forced = forecast_phases(region, "2026-06-15", grid=g, water=w, times_s=t, u=u, v=v, n_phases=4)
    assert forced.rule == "clock" and forced.phases == select_phases("2026-06-15", tz=TZ, count=4)
    assert forced.forced and not forced.splits        # --phases N: as asked, solved with the fixed bounds
    times = replace(region, tide_phases=replace(region.tide_phases, count=None, times=("03:00", "15:00"), names=None))
    ps, _ = run(times)
    assert ps.rule == "times" and [p.time.hour for p in run(replace(times, policy=replace(
        region.policy, window_bounds="off")))[0].phases] == [10, 22]
    whole = select_phases("2026-06-15", tz=TZ, times=["03:00", "15:00"])
    assert_pieces_of(ps, whole, ab, tp.min_headway_m_s, tp.max_splits)


@pytest.mark.parametrize("tp, msg", [
    ({"count": 12, "rule": "moon"}, "tide_phases.rule"),
    ({"count": 12, "rule": "tide", "section": [1.0]}, "tide_phases.section"),
    ({"count": 12, "min_headway_m_s": -1}, "tide_phases.min_headway_m_s"),
    ({"times": ["01:00"], "rule": "tide"}, "only with 'count'"),
])
def test_bad_tide_phase_config(tp, msg):
    import yaml

    data = yaml.safe_load(default_region_path().read_text())
    data["tide_phases"] = tp
    with pytest.raises(ValueError, match=msg):
        RegionConfig.from_dict(data, base_dir=default_region_path().parent)


def test_unknown_section_name(region):
    r = replace(region, tide_phases=replace(region.tide_phases, section="nowhere"))
    with pytest.raises(ValueError, match="tide_phases.section.*nowhere"):
        run(r)


@pytest.mark.parametrize("count, names", [(1, {"tide"}), (2, {"flood", "ebb"}), (3, {"flood", "slack", "ebb"}),
                                          (5, {"flood1", "hwslack", "ebb1", "ebb2", "lwslack"})])
def test_small_counts(region, count, names):
    r = replace(region, tide_phases=replace(region.tide_phases, count=count),
                policy=replace(region.policy, window_bounds="off"))
    ps, steps = run(r, "2026-06-03")
    assert {p.name for p in ps.phases} == names
    start, end = day_window("2026-06-03", TZ)
    wins = sorted(w for p in ps.phases for w in p.windows)
    assert wins[0][0] == start and wins[-1][1] == end and all(a[1] == b[0] for a, b in zip(wins[:-1], wins[1:]))
    for p in ps.phases:
        for a, b in p.windows:
            # with count 2 the stages meet at the crossing itself: the forecast's signal (linear
            # between its hourly steps, edges rounded to 1 s) is the truth there
            t = np.arange(a.timestamp(), b.timestamp() + 0.5, 1.0)[1:-1]
            q = np.interp(t, steps, discharge(r.synthetic, steps))
            if p.name.startswith("flood"):
                assert np.all(q < 0), (p.name, a, b)
            elif p.name.startswith("ebb"):
                assert np.all(q > 0), (p.name, a, b)


def test_section_line_across_the_channel(region):
    """A section line (any section: the synthetic field scales with Q_total) gives the same
    stages; its axis is the line's normal, flood pointing north (up-river)."""
    x, y = dict((s.name, s.at) for s in region.synthetic.sections)["sacramento_upstream"]
    line = ((x - 400.0, y - 150.0), (x + 400.0, y - 150.0))
    ps_point, _ = run(region)
    ps_line, _ = run(replace(region, tide_phases=replace(region.tide_phases, section=line)))
    assert ps_line.rule == "tide" and ps_line.signal.name.startswith("line ")
    assert ps_line.signal.flood_bearing_deg == pytest.approx(0.0, abs=1e-9)
    assert [p.name for p in ps_line.phases] == [p.name for p in ps_point.phases]
    for a, b in zip(ps_line.phases, ps_point.phases):
        for (a0, a1), (b0, b1) in zip(a.windows, b.windows):
            assert abs((a0 - b0).total_seconds()) <= 1 and abs((a1 - b1).total_seconds()) <= 1
    import yaml

    data = yaml.safe_load(default_region_path().read_text())
    data["tide_phases"] = {"count": 12, "rule": "tide", "section": [[x - 400.0, y - 150.0], [x + 400.0, y - 150.0]]}
    cfg = RegionConfig.from_dict(data, base_dir=default_region_path().parent)
    assert cfg.tide_phases.section == line
