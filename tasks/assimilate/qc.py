"""QARTOD quality flags per GPS fix (1 pass, 2 not evaluated, 3 suspect, 4 fail, 9 missing).

A flag never deletes a row: :func:`qc_fixes` returns the same rows with ``qc_flag`` (the worst
flag over the tests, QARTOD's aggregate) and ``qc_reason`` (the tests that raised it, e.g.
``"spike:4,speed:3"``). The tests, each on one fix series (a drifter's boot, in seq order):

- ``position``: no lat/lon -> 9; ioos_qc ``location_test`` (lon/lat on the globe) -> 4;
- ``region``: outside the region grid's bounds (x/y metres, region CRS) -> 4 (a plain bbox
  compare: ioos_qc's ``location_bounds_test`` works in degrees, the region in metres);
- ``fix``: GPS fix quality 0 (no lock) -> 4; HDOP above ``hdop_suspect`` -> 3, above
  ``hdop_fail`` -> 4; fewer than 4 satellites -> 3;
- ``time``: a time not after the previous fix of the series (out of order or a repeated time
  stamp: a duplicate fix) -> 4; a time more than ``future_s`` after ``now`` -> 4;
- ``speed``: ioos_qc ``gross_range_test`` on the smaller of the speeds into and out of the fix
  (an outlier has both large; its good neighbours one);
- ``spike``: QARTOD's spike test (``average`` method) on x and on y (a GPS jump);
- ``flat``: QARTOD's flat-line test on x and y together (a stuck GPS repeating a position
  while the river moves it).

ioos_qc's ``location_test`` and ``gross_range_test`` are called as they are. Its ``spike_test``
(a Python loop over the points) and ``flat_line_test`` (masked-array rolling windows) measured
0.9 s and 2.3 s per coordinate for 10^6 fixes, the whole budget of parse -> QC -> velocities;
:func:`spike_flags` and :func:`flat_line_flags` compute the same definitions vectorised (O(n),
scipy's running min/max) and ``tests/test_assim_qc.py`` checks that both give the same flags.

Units: metres, m/s, seconds, UTC.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd
from ioos_qc import qartod
from scipy.ndimage import maximum_filter1d, minimum_filter1d

from tasks.assimilate.parse import series_codes

PASS, NOT_EVALUATED, SUSPECT, FAIL, MISSING = 1, 2, 3, 4, 9


@dataclass(frozen=True)
class QcSettings:
    """Thresholds (units in the names). Defaults for a river drifter with 2 s fixes, ~3 m GPS
    noise and currents up to ~2 m/s."""

    speed_suspect_ms: float = 5.0  # fix-to-fix speeds carry the GPS noise: ~2 m/s rms at 3 m / 2 s
    speed_fail_ms: float = 10.0
    spike_suspect_m: float = 20.0
    spike_fail_m: float = 50.0
    flat_suspect_s: float = 20.0
    flat_fail_s: float = 60.0
    flat_tolerance_m: float = 0.01
    hdop_suspect: float = 5.0
    hdop_fail: float = 20.0
    min_sats: int = 4
    future_s: float = 300.0


def _series_bounds(codes: np.ndarray):
    """first[i]: fix i starts a series; last[i]: it ends one."""
    n = len(codes)
    first = np.ones(n, dtype=bool)
    last = np.ones(n, dtype=bool)
    if n > 1:
        same = codes[1:] == codes[:-1]
        first[1:] = ~same
        last[:-1] = ~same
    return first, last


def spike_flags(inp: np.ndarray, suspect: float, fail: float) -> np.ndarray:
    """ioos_qc ``spike_test(inp, suspect, fail, method="average")``, vectorised: the flag of
    point n from |x[n] - (x[n-1] + x[n+1]) / 2|; 2 at the ends and next to a missing value, 9
    where the value is missing."""
    x = np.asarray(inp, dtype=np.float64)
    n = x.size
    flag = np.ones(n, dtype=np.uint8)
    diff = np.full(n, np.nan)
    if n > 2:
        diff[1:-1] = np.abs(x[1:-1] - (x[:-2] + x[2:]) / 2.0)
    with np.errstate(invalid="ignore"):
        flag[diff > suspect] = SUSPECT
        flag[diff > fail] = FAIL
    flag[~np.isfinite(diff)] = NOT_EVALUATED
    if n:
        flag[[0, -1]] = NOT_EVALUATED
    flag[~np.isfinite(x)] = MISSING
    return flag


def flat_line_flags(inp: np.ndarray, times_s: np.ndarray, suspect_s: float, fail_s: float,
                    tolerance: float) -> np.ndarray:
    """ioos_qc ``flat_line_test``, vectorised: point n is flagged when the range of the
    ``k + 1`` values ending at n is below ``tolerance``, k = threshold / median time step
    (seconds); the first k points pass; 9 where the value is missing."""
    x = np.asarray(inp, dtype=np.float64)
    n = x.size
    flag = np.ones(n, dtype=np.uint8)
    if n < 3:
        return flag
    step = float(np.median(np.diff(times_s)))
    for thr, value in ((suspect_s, SUSPECT), (fail_s, FAIL)):
        k = int(int(thr) / step)
        w = k + 1
        if k < 1 or n <= k:
            continue
        bad = ~np.isfinite(x)
        hi = maximum_filter1d(np.where(bad, -np.inf, x), size=w, mode="nearest")  # missing values
        lo = minimum_filter1d(np.where(bad, np.inf, x), size=w, mode="nearest")  # are ignored
        shift = w // 2
        hi_t = np.full(n, np.inf)
        lo_t = np.full(n, -np.inf)
        # centred window at c covers [c - w//2, c - w//2 + w - 1]; the trailing window ending at
        # m starts at m - k = c - w//2, so c = m - k + w//2
        m = np.arange(k, n)
        c = m - k + shift
        hi_t[m] = hi[c]
        lo_t[m] = lo[c]
        with np.errstate(invalid="ignore"):
            flat = np.abs(hi_t - lo_t) < tolerance
        flag[flat] = value
    flag[~np.isfinite(x)] = MISSING
    return flag


def qc_fixes(fixes: pd.DataFrame, *, region_bounds, now=None, settings: QcSettings | None = None) -> pd.DataFrame:
    """The fixes with ``qc_flag`` and ``qc_reason`` set (rows unchanged otherwise, same order
    as given, which must be by drifter, boot, seq as :func:`tasks.assimilate.parse.parse_logs`
    returns). ``region_bounds`` = (xmin, ymin, xmax, ymax) metres; ``now``: UTC time for the
    future-time test (default: the wall clock)."""
    s = settings or QcSettings()
    n = len(fixes)
    out = fixes.copy()
    if n == 0:
        out["qc_flag"] = out["qc_flag"].astype(np.uint8)
        return out
    codes = series_codes(fixes)
    if np.count_nonzero(codes[1:] != codes[:-1]) != len(np.unique(codes)) - 1:
        raise ValueError("qc_fixes: rows must be grouped by (drifter, boot_id) in seq order, as parse_logs returns them")
    first, last = _series_bounds(codes)
    x = fixes["x"].to_numpy(dtype=float)
    y = fixes["y"].to_numpy(dtype=float)
    lon = fixes["lon"].to_numpy(dtype=float)
    lat = fixes["lat"].to_numpy(dtype=float)
    t = fixes["time"].dt.tz_convert("UTC").dt.tz_localize(None).to_numpy().astype("datetime64[us]").astype(np.int64) / 1e6
    tests: dict[str, np.ndarray] = {}

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        missing = ~(np.isfinite(lon) & np.isfinite(lat) & np.isfinite(x) & np.isfinite(y))
        loc = np.asarray(qartod.location_test(lon=lon, lat=lat), dtype=np.uint8)
        loc[missing] = MISSING
        tests["position"] = loc
        xmin, ymin, xmax, ymax = region_bounds
        with np.errstate(invalid="ignore"):
            outside = ~missing & ~((x >= xmin) & (x <= xmax) & (y >= ymin) & (y <= ymax))
        tests["region"] = np.where(outside, FAIL, PASS).astype(np.uint8)

        fq = fixes["fix_quality"].to_numpy(dtype=float, na_value=np.nan) if "fix_quality" in fixes else np.full(n, np.nan)
        hd = fixes["hdop"].to_numpy(dtype=float)
        sats = fixes["sats"].to_numpy(dtype=float, na_value=np.nan) if "sats" in fixes else np.full(n, np.nan)
        f = np.full(n, PASS, dtype=np.uint8)
        with np.errstate(invalid="ignore"):
            f[(hd > s.hdop_suspect) | (sats < s.min_sats)] = SUSPECT
            f[(hd > s.hdop_fail) | (fq == 0)] = FAIL
        tests["fix"] = f

        now_s = (pd.Timestamp.now(tz="UTC") if now is None else pd.Timestamp(now)).timestamp()
        tf = np.full(n, PASS, dtype=np.uint8)
        back = np.zeros(n, dtype=bool)
        back[1:] = (t[1:] <= t[:-1]) & ~first[1:]
        tf[back | (t > now_s + s.future_s)] = FAIL
        tests["time"] = tf

        # speeds between consecutive fixes of a series (NaN across series and missing fixes)
        dt = np.diff(t)
        with np.errstate(invalid="ignore", divide="ignore"):
            sp = np.hypot(np.diff(x), np.diff(y)) / np.where(dt > 0, dt, np.nan)
        sp[~(~first[1:])] = np.nan
        s_in = np.concatenate([[np.nan], sp])
        s_out = np.concatenate([sp, [np.nan]])
        speed = np.fmin(s_in, s_out)
        gr = np.asarray(qartod.gross_range_test(speed, fail_span=(0.0, s.speed_fail_ms),
                                                suspect_span=(0.0, s.speed_suspect_ms)), dtype=np.uint8)
        gr[np.isnan(speed)] = NOT_EVALUATED
        tests["speed"] = gr

        sk = np.maximum(spike_flags(x, s.spike_suspect_m, s.spike_fail_m),
                        spike_flags(y, s.spike_suspect_m, s.spike_fail_m))
        sk[first | last] = NOT_EVALUATED  # the test needs both neighbours in the same series
        sk[missing] = NOT_EVALUATED
        tests["spike"] = sk

        fx = flat_line_flags(x, t, s.flat_suspect_s, s.flat_fail_s, s.flat_tolerance_m)
        fy = flat_line_flags(y, t, s.flat_suspect_s, s.flat_fail_s, s.flat_tolerance_m)
        fl = np.minimum(fx, fy)  # flat only when both coordinates are stuck
        fl[(fx == MISSING) | (fy == MISSING)] = NOT_EVALUATED
        # a window reaching back into the previous series does not count
        step = float(np.median(np.diff(t))) if n > 1 else 1.0
        k = int(s.flat_suspect_s / max(step, 1e-3))
        start_pos = np.maximum.accumulate(np.where(first, np.arange(n), 0))
        early = (np.arange(n) - start_pos) < k
        fl[early] = np.minimum(fl[early], PASS)
        tests["flat"] = fl

    names = list(tests)
    stack = np.stack([tests[k] for k in names])
    judged = np.where((stack == MISSING) | (stack == NOT_EVALUATED), 0, stack)
    flag = judged.max(axis=0).astype(np.uint8)
    flag[flag == 0] = NOT_EVALUATED
    flag[missing] = MISSING
    out["qc_flag"] = flag
    reason = np.full(n, None, dtype=object)
    bad = np.flatnonzero((flag >= SUSPECT) & (flag != MISSING))
    for i in bad:
        reason[i] = ",".join(f"{k}:{judged[j, i]}" for j, k in enumerate(names) if judged[j, i] >= SUSPECT)
    reason[missing] = "position:9"
    out["qc_reason"] = reason
    return out


def summary(fixes: pd.DataFrame) -> dict:
    """Counts per flag and per failing test (for logs and the flow's summary)."""
    flags = fixes["qc_flag"].value_counts().sort_index()
    by_test: dict[str, int] = {}
    for r in fixes["qc_reason"].dropna():
        for part in r.split(","):
            name = part.split(":")[0]
            by_test[name] = by_test.get(name, 0) + 1
    return {"flags": {int(k): int(v) for k, v in flags.items()}, "tests": dict(sorted(by_test.items()))}
