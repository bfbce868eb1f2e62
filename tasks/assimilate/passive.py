"""Passive segments of GPS tracks -> velocity observations of the water, with error estimates.

Only drift-mode fixes measure the water (SPEC §7, the paper's §IV): fixes in ``actuate`` or
``failsafe`` mode are dropped, and so are the fixes of the guard after the motors stop (the hull
still carries the thrust's momentum). The guard follows a model of that decay rather than a
fixed time: the motors run on for ``thrust_lag_s`` after the command, then the hull's speed
through the water relaxes as a e^(-t / tau) (first-order drag, tau = ``inertia_tau_s``, a the
thrust of the last motor fix), so the guard is lag + tau ln(a / tol): the first fix kept moves
at most ``guard_tolerance_ms`` against the water. ``guard_s`` set instead fixes it. A segment is a run of consecutive usable fixes
of one series (drifter, boot): it ends at a gap longer than ``max_gap_s``, at a fix that QC
did not pass, and at any non-drift fix.

Within a segment of m fixes the paper's two-element moving average gives m - 1 points
s_j = (p_j + p_{j+1}) / 2 at the mid times; velocities are centred differences of those,
v_j = (s_{j+1} - s_{j-1}) / (t_{j+1} - t_{j-1}) on projected coordinates (metres, region CRS),
so a segment needs 4 fixes for one velocity. (clouddrift's ``velocity_from_position`` would do
the differences but not the moving average nor the error, and clouddrift is not installed.)

Error per velocity: v_j = (p_{j+2} + p_{j+1} - p_j - p_{j-1}) / (2 T) is linear in four fixes,
so with independent GPS errors sigma_i per axis, var = sum(sigma_i^2) / (4 T^2), exactly. The
GPS sigma is estimated from the data rather than assumed: for a smooth track the second
difference p_{i+1} - 2 p_i + p_{i-1} is noise only, with variance 6 sigma^2; a robust (MAD)
estimate per series, scaled per fix by HDOP / median HDOP. ``sigma_model_ms`` adds what the
fixes cannot see (leeway, turbulence; the drifter is not a perfect tracer).

Consecutive velocities share fixes, so their errors are correlated; :func:`superobs` averages
blocks of them (the sum telescopes to six fixes) into independent observations for the
analysis, with the error of the mean computed from the same algebra (sqrt(3) sigma_v / B).

Units: metres, seconds, m/s east/north, UTC.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pandas as pd

from tasks.assimilate.parse import series_codes

USABLE_FLAGS = (1, 2)  # QARTOD pass, not evaluated


@dataclass(frozen=True)
class PassiveSettings:
    """``guard_s``: seconds dropped after the motors stop (None: the decay model of the module
    docstring with ``inertia_tau_s`` s, ``thrust_lag_s`` s, ``guard_tolerance_ms`` m/s and
    ``default_thrust_ms`` where a fix has no thrust); ``max_gap_s``: a longer gap between fixes
    ends a segment; ``min_fixes``: a segment needs at least 4 fixes for one velocity;
    ``default_sigma_m``: GPS sigma per axis when a series is too short to estimate it;
    ``sigma_model_ms``: velocity error the fixes cannot show (added in quadrature)."""

    guard_s: float | None = None
    inertia_tau_s: float = 2.0
    thrust_lag_s: float = 0.0
    guard_tolerance_ms: float = 0.02
    default_thrust_ms: float = 1.0
    max_gap_s: float = 5.0
    min_fixes: int = 4
    default_sigma_m: float = 3.0
    sigma_model_ms: float = 0.0


class Passive(NamedTuple):
    """``velocities``: catalog velocities table rows (``catalog.tables.VELOCITIES``);
    ``segments``: one row per passive segment (drifter, boot_id, segment, n_fixes, start, end,
    n_velocities, sigma_m); ``report``: counts of what was left out and why (per drifter too)."""

    velocities: pd.DataFrame
    segments: pd.DataFrame
    report: dict


def _gps_sigma(codes, seg_id, x, y, hdop, default):
    """Per-fix GPS sigma (m per axis): robust second-difference estimate per series (see the
    module docstring), times HDOP / median HDOP of the series."""
    n = len(x)
    sigma = np.full(n, np.nan)
    ok = np.zeros(n, dtype=bool)
    if n >= 3:
        ok[1:-1] = (seg_id[2:] == seg_id[1:-1]) & (seg_id[:-2] == seg_id[1:-1]) & (seg_id[1:-1] >= 0)
    d2x = np.full(n, np.nan)
    d2y = np.full(n, np.nan)
    d2x[1:-1] = x[2:] - 2 * x[1:-1] + x[:-2]
    d2y[1:-1] = y[2:] - 2 * y[1:-1] + y[:-2]
    h = np.where(np.isfinite(hdop) & (hdop > 0), hdop, np.nan)
    n_codes = int(codes.max()) + 1 if n else 0
    s_code = np.full(n_codes, float(default))
    hm_code = np.full(n_codes, np.nan)
    order = np.argsort(codes, kind="stable")
    bounds = np.searchsorted(codes[order], np.arange(n_codes + 1))
    for c in range(n_codes):
        rows = order[bounds[c]:bounds[c + 1]]
        k = rows[ok[rows]]
        if 2 * len(k) >= 20:
            mad = [1.4826 * np.median(np.abs(d - np.median(d))) for d in (d2x[k], d2y[k])]
            s_code[c] = max(float(np.sqrt(0.5 * (mad[0] ** 2 + mad[1] ** 2) / 6.0)), 0.05)
        hh = h[rows]
        if np.isfinite(hh).any():
            hm_code[c] = np.nanmedian(hh)
    hm = hm_code[codes] if n else np.zeros(0)
    scale = np.where(np.isfinite(h) & np.isfinite(hm), h / np.where(np.isfinite(hm), hm, 1.0), 1.0)
    sigma[:] = (s_code[codes] if n else np.zeros(0)) * scale
    return sigma


def passive_velocities(fixes: pd.DataFrame, *, settings: PassiveSettings | None = None,
                       phases: list[dict] | None = None) -> Passive:
    """Velocities (m/s) from the drift-mode fixes of a QC'd fixes table (rows grouped by
    drifter, boot in seq order, as parse -> qc give them). ``phases``: tide-phase dicts
    ({name, valid_from, valid_to} ISO UTC) to label each velocity's ``tide_phase``."""
    s = settings or PassiveSettings()
    n = len(fixes)
    report = {"fixes": n, "actuated": 0, "failsafe": 0, "guard": 0, "qc": 0, "short_segments": 0,
              "fixes_in_short_segments": 0, "velocities": 0, "per_drifter": {}}
    codes = series_codes(fixes) if n else np.zeros(0, dtype=np.int64)
    t = (fixes["time"].dt.tz_convert("UTC").dt.tz_localize(None).to_numpy().astype("datetime64[us]")
         .astype(np.int64) / 1e6) if n else np.zeros(0)
    x = fixes["x"].to_numpy(dtype=float)
    y = fixes["y"].to_numpy(dtype=float)
    mode = fixes["mode"].to_numpy()
    flag = fixes["qc_flag"].to_numpy()
    drifter = fixes["drifter"].to_numpy()  # converted once: Arrow-backed strings cost ~0.5 s per 10^6
    boot_id = fixes["boot_id"].to_numpy()
    first = np.ones(n, dtype=bool)
    if n > 1:
        first[1:] = codes[1:] != codes[:-1]
    drift = mode == "drift"
    # time of the last non-drift fix of the same series, carried forward
    idx = np.arange(n)
    last_motor = np.where(~drift, idx, -1)
    series_start = np.maximum.accumulate(np.where(first, idx, 0))
    last_motor = np.maximum.accumulate(last_motor)
    has_motor = last_motor >= series_start
    since = np.where(has_motor, t - t[np.maximum(last_motor, 0)], np.inf)
    guard = drift & (since <= guard_seconds(fixes, np.maximum(last_motor, 0), s))
    good_qc = np.isin(flag, USABLE_FLAGS) & np.isfinite(x) & np.isfinite(y)
    usable = drift & ~guard & good_qc
    report["actuated"] = int(np.count_nonzero(mode == "actuate"))
    report["failsafe"] = int(np.count_nonzero(mode == "failsafe"))
    report["guard"] = int(np.count_nonzero(guard))
    report["qc"] = int(np.count_nonzero(drift & ~guard & ~good_qc))

    # segments: consecutive usable fixes of one series, gaps <= max_gap_s
    cont = np.zeros(n, dtype=bool)
    if n > 1:
        cont[1:] = usable[1:] & usable[:-1] & ~first[1:] & ((t[1:] - t[:-1]) <= s.max_gap_s) & (t[1:] > t[:-1])
    new_seg = usable & ~cont
    seg_id = np.where(usable, np.cumsum(new_seg) - 1, -1)
    n_seg = int(new_seg.sum())
    seg_len = np.bincount(seg_id[usable], minlength=n_seg) if n_seg else np.zeros(0, dtype=np.int64)
    long_enough = seg_len >= max(s.min_fixes, 4)
    report["short_segments"] = int(np.count_nonzero(~long_enough))
    report["fixes_in_short_segments"] = int(seg_len[~long_enough].sum()) if n_seg else 0

    hdop = fixes["hdop"].to_numpy(dtype=float)
    sigma = _gps_sigma(codes, seg_id, x, y, hdop, s.default_sigma_m)

    # velocity j uses fixes j-1, j, j+1, j+2 (all in one segment)
    j = np.arange(1, n - 2) if n >= 4 else np.zeros(0, dtype=np.int64)
    same = (seg_id[j - 1] >= 0) & (seg_id[j - 1] == seg_id[j + 2])  # segments are contiguous runs
    j = j[same]
    sm_t = lambda k: 0.5 * (t[k] + t[k + 1])  # noqa: E731  (mid time of fixes k, k+1)
    T = sm_t(j + 1) - sm_t(j - 1)
    u = (x[j + 2] + x[j + 1] - x[j] - x[j - 1]) / (2.0 * T)
    v = (y[j + 2] + y[j + 1] - y[j] - y[j - 1]) / (2.0 * T)
    var = (sigma[j + 2] ** 2 + sigma[j + 1] ** 2 + sigma[j] ** 2 + sigma[j - 1] ** 2) / (4.0 * T ** 2)
    err = np.sqrt(var + s.sigma_model_ms ** 2)
    times = pd.to_datetime(np.round(sm_t(j) * 1e6).astype(np.int64), unit="us", utc=True)
    lon = fixes["lon"].to_numpy(dtype=float)
    lat = fixes["lat"].to_numpy(dtype=float)
    # segment number within its series (drifter, boot): segments started before the series don't count
    c = np.cumsum(new_seg)
    before = c[series_start] - new_seg[series_start] if n else np.zeros(0, dtype=np.int64)
    seg_in_series = (c - 1 - before)[j]
    vel = pd.DataFrame({
        "drifter": drifter[j], "time": times,
        "x": 0.5 * (x[j] + x[j + 1]), "y": 0.5 * (y[j] + y[j + 1]),
        "lon": 0.5 * (lon[j] + lon[j + 1]), "lat": 0.5 * (lat[j] + lat[j + 1]),
        "u": u, "v": v, "u_err": err, "v_err": err,
        "tide_phase": _phase_of(times, phases),
        "region": fixes["region"].to_numpy()[j], "mission": fixes["mission"].to_numpy()[j],
        "qc_flag": np.ones(len(j), dtype=np.uint8),
        "boot_id": boot_id[j], "segment": seg_in_series.astype(np.int64),
    })
    vel["mission"] = vel["mission"].astype(object)
    vel["tide_phase"] = vel["tide_phase"].astype(object)
    report["velocities"] = len(vel)

    segs = []
    if n_seg:
        starts = np.flatnonzero(new_seg)
        nvel = np.bincount(seg_id[j], minlength=n_seg) if len(j) else np.zeros(n_seg, dtype=np.int64)
        segs = pd.DataFrame({"drifter": drifter[starts], "boot_id": boot_id[starts],
                             "segment": np.arange(n_seg), "n_fixes": seg_len,
                             "start": pd.to_datetime(np.round(t[starts] * 1e6).astype(np.int64), unit="us", utc=True),
                             "end": pd.to_datetime(np.round(t[starts + seg_len - 1] * 1e6).astype(np.int64), unit="us", utc=True),
                             "n_velocities": nvel,
                             "sigma_m": sigma[starts]})
    else:
        segs = pd.DataFrame(columns=["drifter", "boot_id", "segment", "n_fixes", "start", "end", "n_velocities", "sigma_m"])
    if n:
        per = pd.DataFrame({"drifter": drifter, "usable": usable, "actuated": ~drift})
        agg = per.groupby("drifter").agg(fixes=("usable", "size"), usable=("usable", "sum"), not_drift=("actuated", "sum"))
        nv = vel.groupby("drifter").size()
        for d, r in agg.iterrows():
            report["per_drifter"][str(d)] = {"fixes": int(r["fixes"]), "usable": int(r["usable"]),
                                             "not_drift": int(r["not_drift"]), "velocities": int(nv.get(d, 0))}
    return Passive(vel, segs, report)


def guard_seconds(fixes: pd.DataFrame, last_motor: np.ndarray, s: PassiveSettings) -> np.ndarray:
    """Guard (s) after the motor fix ``last_motor[i]`` for every fix i: ``guard_s`` if set, else
    thrust_lag + tau ln(a / tol) with a the thrust (m/s) logged at that motor fix (the hull's
    speed through the water decays from a to tol in that time; 0 beyond the lag if a <= tol)."""
    if s.guard_s is not None:
        return np.full(len(last_motor), float(s.guard_s))
    thrust = fixes["thrust"].to_numpy(dtype=float) if "thrust" in fixes else np.full(len(fixes), np.nan)
    a = thrust[last_motor] if len(last_motor) else np.zeros(0)
    a = np.where(np.isfinite(a) & (a > 0), a, s.default_thrust_ms)
    tol = max(s.guard_tolerance_ms, 1e-6)
    return s.thrust_lag_s + s.inertia_tau_s * np.log(np.maximum(a, tol) / tol)


def _phase_of(times: pd.DatetimeIndex, phases):
    out = np.full(len(times), None, dtype=object)
    if not phases or not len(times):
        return out
    tv = times.tz_convert("UTC").tz_localize(None).to_numpy()
    for p in phases:
        a = np.datetime64(pd.Timestamp(p["valid_from"]).tz_convert("UTC").tz_localize(None))
        b = np.datetime64(pd.Timestamp(p["valid_to"]).tz_convert("UTC").tz_localize(None))
        out[(tv >= a) & (tv < b)] = p["name"]
    return out


def superobs(velocities: pd.DataFrame, *, block: int = 15) -> pd.DataFrame:
    """Block means of ``block`` consecutive velocities of one segment (a partial last block of
    at least 3 kept): independent observations for the analysis. Error of the mean: the sum of
    B >= 3 consecutive centred differences telescopes to p_{B+2} + 2 p_{B+1} + p_B - p_2 - 2 p_1
    - p_0, variance 12 sigma^2 / (2T)^2, so sigma_mean = sqrt(3) sigma_v / B with sigma_v the
    single-velocity error (equal spacing; the block's rms sigma_v is used).
    Returns drifter, time, x, y, u, v, u_err, v_err, n (metres, m/s, UTC)."""
    if block < 3:
        raise ValueError(f"superobs block must be >= 3 velocities, got {block}")
    cols = ["drifter", "time", "x", "y", "u", "v", "u_err", "v_err", "n"]
    if velocities.empty:
        return pd.DataFrame(columns=cols)
    v = velocities.sort_values(["drifter", "boot_id", "segment", "time"], kind="stable")
    grp = v.groupby(["drifter", "boot_id", "segment"], sort=False).cumcount().to_numpy() // block
    key = (pd.factorize(pd.MultiIndex.from_arrays([v["drifter"], v["boot_id"], v["segment"]]))[0] * 100000 + grp)
    t_ns = v["time"].dt.tz_convert("UTC").dt.tz_localize(None).to_numpy().astype("datetime64[ns]").astype(np.int64)
    g = v.assign(_k=key, _t=t_ns, _e2u=v["u_err"] ** 2, _e2v=v["v_err"] ** 2).groupby("_k", sort=False)
    out = g.agg(drifter=("drifter", "first"), _t=("_t", "mean"), x=("x", "mean"), y=("y", "mean"),
                u=("u", "mean"), v=("v", "mean"), _e2u=("_e2u", "mean"), _e2v=("_e2v", "mean"), n=("u", "size"))
    out = out[out["n"] >= 3]
    scale = np.sqrt(3.0) / out["n"].to_numpy()
    res = pd.DataFrame({"drifter": out["drifter"].to_numpy(),
                        "time": pd.to_datetime(np.round(out["_t"].to_numpy()).astype(np.int64), unit="ns", utc=True),
                        "x": out["x"].to_numpy(), "y": out["y"].to_numpy(), "u": out["u"].to_numpy(),
                        "v": out["v"].to_numpy(), "u_err": np.sqrt(out["_e2u"].to_numpy()) * scale,
                        "v_err": np.sqrt(out["_e2v"].to_numpy()) * scale, "n": out["n"].to_numpy()})
    return res.reset_index(drop=True)
