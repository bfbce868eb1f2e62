"""Forecast quality control: is a regridded forecast fit to feed the solver, on the steps it uses?

Four concerns, in the order the ingest stage meets them:

1. :func:`standardize` -- structure and units: u/v present on (time, y, x) of the grid, a known
   CRS, velocities converted to m/s (a closed unit table, ``forecast.units`` for a file that has
   none), no inf.
2. :func:`covered_phases` -- partial coverage: which tide phases the forecast covers (every
   window of the phase inside its time range); the uncovered windows are named, and the caller
   refuses (strict, the default) or builds the covered phases (``forecast.allow_partial_day``,
   ``driftnav daily --allow-partial``).
3. :func:`screen_source` -- plausibility on the model's own points (mesh nodes/faces, raster
   points) before regridding: speeds above ``forecast.max_speed_m_s`` (QARTOD gross-range test,
   ``ioos_qc.qartod.gross_range_test``) and isolated spikes (the QARTOD spike statistic taken over
   a point's spatial neighbours, see :func:`spike_flags`). Screening there, not on the solve grid,
   matters: a 650 m/s node spreads over every cell of its faces, so repairing cells would leave
   the contaminated ring; dropping the node lets the masked interpolation rebuild those cells from
   the neighbouring nodes, exactly as it does for dry nodes.
4. :func:`validate_forecast` -- on the steps the chosen phases interpolate from
   (:func:`steps_needed`): coverage of the needed times, NaN/dry inside water (refused, or
   repaired from the nearest wet cell with ``forecast.allow_nan_repair``), and the screening's
   findings (refused with count and location, or repaired with ``forecast.allow_speed_repair``);
   all of it in the report dict the ingest stage stores and returns.

Repair keys: ``allow_nan_repair`` fills cells the model left empty; ``allow_speed_repair`` discards
values the model did write. They are separate decisions (an operator may accept the first and
not the second), so they are separate keys.

Units: m/s; times UTC (numpy datetime64[ns] naive = UTC); arrays ``[iy, ix]``, y up.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import datetime, timedelta, timezone
from zoneinfo import ZoneInfo

import numpy as np
import scipy.sparse as sp
import xarray as xr
from pyproj import CRS
from pyproj.exceptions import CRSError
from scipy import ndimage

from tasks.ingest.errors import ForecastError
from tasks.ingest.units import speed_unit_factor

DEFAULT_MAX_SPEED_M_S = 5.0  # above river currents (Sacramento floods ~2-3 m/s), far below glitches
DEFAULT_SPIKE_M_S = 2.0  # a point this much faster than its neighbours' mean (synthetic max: 0.7)
MAX_LISTED = 50  # flagged points listed by location in a report (the counts are always complete)


# --- settings handed to the readers ----------------------------------------------------

@dataclass(frozen=True)
class Screen:
    """Plausibility screening of the source values (see :func:`screen_source`): speeds above
    ``max_speed_m_s`` (QARTOD gross range: *fail*) and spikes more than ``spike_m_s`` above the
    neighbours' mean (QARTOD: *suspect*) are flagged; with ``repair`` both are set to NaN before
    regridding (re-interpolated from neighbours). Unrepaired, a fail refuses the forecast and a
    suspect spike is kept and warned about, unless ``refuse_spikes``."""

    max_speed_m_s: float = DEFAULT_MAX_SPEED_M_S
    spike_m_s: float | None = DEFAULT_SPIKE_M_S
    repair: bool = False
    refuse_spikes: bool = False

    def __post_init__(self) -> None:
        if not self.max_speed_m_s > 0:
            raise ValueError(f"max_speed_m_s must be > 0 m/s, got {self.max_speed_m_s}")
        if self.spike_m_s is not None and not self.spike_m_s > 0:
            raise ValueError(f"spike_m_s must be > 0 m/s or None, got {self.spike_m_s}")


def open_options(settings) -> dict:
    """Keyword arguments of ``adapters.open_forecast`` from a region's ``forecast`` settings
    (``tasks.ingest.region.ForecastSettings``): format, crs, units, variables, screening."""
    return {"format": settings.format, "assume_crs": settings.crs,
            "assume_units": settings.units, "variables": settings.variables,
            "screen": Screen(settings.max_speed_m_s, settings.spike_m_s,
                             settings.allow_speed_repair, settings.refuse_spikes)}


def validate_options(settings) -> dict:
    """Keyword arguments of :func:`validate_forecast` from a region's ``forecast`` settings."""
    return {"allow_nan_repair": settings.allow_nan_repair,
            "max_repair_fraction": settings.max_repair_fraction,
            "max_speed_m_s": settings.max_speed_m_s}


# --- neighbours and screening ----------------------------------------------------------

def raster_neighbours(ny: int, nx: int) -> sp.csr_matrix:
    """4-neighbour adjacency (n, n) of a raster's points flattened row-major ``[j, i]``."""
    idx = np.arange(ny * nx).reshape(ny, nx)
    a = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    b = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    return _symmetric(a, b, ny * nx)


def mesh_neighbours(faces: np.ndarray, n_node: int, location: str) -> sp.csr_matrix:
    """Adjacency of a mesh's nodes (nodes sharing a face) or faces (faces sharing a node);
    ``faces`` (n_face, max_nodes) 0-based, -1 fill."""
    f = np.asarray(faces)
    rows = np.repeat(np.arange(f.shape[0]), f.shape[1])
    cols = f.ravel()
    ok = cols >= 0
    inc = sp.csr_matrix((np.ones(int(ok.sum())), (rows[ok], cols[ok])), shape=(f.shape[0], n_node))
    adj = (inc.T @ inc) if location == "node" else (inc @ inc.T)
    adj = sp.csr_matrix(adj, dtype=bool)
    adj.setdiag(False)
    adj.eliminate_zeros()
    return adj.astype(np.float64).tocsr()


def _symmetric(a, b, n) -> sp.csr_matrix:
    m = sp.csr_matrix((np.ones(2 * a.size), (np.concatenate([a, b]), np.concatenate([b, a]))),
                      shape=(n, n))
    m.data[:] = 1.0
    return m


def spike_flags(speed: np.ndarray, neighbours: sp.csr_matrix, threshold: float) -> np.ndarray:
    """Bool (time, n): points whose speed exceeds the mean of their finite neighbours by more
    than ``threshold`` m/s.

    This is the QARTOD spike statistic (|x_n - mean of its neighbours|, flagged above a
    threshold) taken over a point's *spatial* neighbours. ``ioos_qc.qartod.spike_test`` computes
    it along a 1-D sequence (a time series) with a Python loop per point; a model glitch is
    isolated in space (8 nodes of a HEC-RAS mesh), and a mesh has no 1-D order, so the same
    statistic is evaluated here with one sparse product per step. Only points faster than their
    neighbours are spikes: a slow point beside fast ones is a bank, not a glitch.
    """
    s = np.asarray(speed, dtype=np.float64)
    out = np.zeros(s.shape, dtype=bool)
    for k in range(s.shape[0]):
        ok = np.isfinite(s[k])
        num = neighbours @ np.where(ok, s[k], 0.0)
        den = neighbours @ ok.astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(den > 0, num / np.maximum(den, 1), np.nan)
            out[k] = ok & (den > 0) & (s[k] - mean > threshold)
    return out


def screen_source(u: np.ndarray, v: np.ndarray, screen: Screen | None, *, units,
                  neighbours: sp.csr_matrix, x: np.ndarray, y: np.ndarray, times,
                  what: str, used: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Flag implausible source values before regridding; return (u, v, findings).

    ``u``, ``v``: (time, n) source values in ``units``; ``x``, ``y``: (n,) point coordinates in
    the source CRS; ``what``: "node", "face" or "raster point"; ``used``: indices of the points
    the regridding reads (a glitch elsewhere in a Delta-wide mesh does not concern the region),
    default all (only those holding water at some step, and their neighbours, are computed). Gross range:
    ``ioos_qc.qartod.gross_range_test`` with fail span [0, max_speed_m_s] on the speed; spikes:
    :func:`spike_flags`. With ``screen.repair`` the flagged values become NaN (the masked
    regridding then rebuilds those cells from the neighbours). ``findings`` (JSON-ready):
    per step counts, the locations of the worst ``MAX_LISTED`` points, and whether they were
    repaired; :func:`validate_forecast` decides on the steps it needs.
    """
    from ioos_qc.qartod import QartodFlags, gross_range_test  # heavy (pandas, numba paths): only when screening

    if screen is None:
        return u, v, {"screened": False}
    factor = speed_unit_factor(units)
    n = u.shape[1]
    # a point NaN at every step is never flagged (gross range: missing; spike: not finite), so
    # only the used points finite at some step and their neighbours (what their flags read) are
    # screened: the same flags, on ~6 % of the Delta's 20 m raster (the rest is land)
    wet = (np.isfinite(u) | np.isfinite(v)).any(axis=0)
    if used is not None:
        used = np.asarray(used, dtype=np.int64)
        inside = np.zeros(n, dtype=bool)
        inside[used] = True
        wet &= inside
    cand = np.flatnonzero(wet)
    near = cand if neighbours is None else np.concatenate([cand, neighbours[cand].indices])
    cols = np.flatnonzero(np.bincount(near, minlength=n))
    if cols.size == n:
        cols = None
    us, vs = (u, v) if cols is None else (u[:, cols], v[:, cols])
    nb = neighbours if cols is None or neighbours is None else neighbours[cols][:, cols]
    speed = np.hypot(us, vs) * factor
    gross = np.asarray(gross_range_test(speed, fail_span=(0.0, screen.max_speed_m_s))
                       ) == QartodFlags.FAIL
    # out-of-range points leave the neighbours' mean, so a spike beside a glitch is still seen
    spikes = (spike_flags(np.where(gross, np.nan, speed), nb, screen.spike_m_s)
              if screen.spike_m_s is not None else np.zeros(speed.shape, dtype=bool))
    flagged = gross | spikes
    point = np.arange(speed.shape[1]) if cols is None else cols  # screened column -> point index
    if used is not None:
        keep = inside[point]
        flagged &= keep
        gross &= keep
        spikes &= keep
    t = np.asarray(times).astype("datetime64[ns]")
    findings = {"screened": True, "max_speed_m_s": screen.max_speed_m_s,
                "spike_m_s": screen.spike_m_s, "location": what, "repaired": bool(screen.repair),
                "refuse_spikes": bool(screen.refuse_spikes), "steps": {}}
    for k in np.nonzero(flagged.any(axis=1))[0]:
        idx = np.nonzero(flagged[k])[0]
        worst = idx[np.argsort(-speed[k, idx], kind="stable")][:MAX_LISTED]
        findings["steps"][_iso(t[k])] = {
            "gross_range": int(gross[k].sum()), "spike": int(spikes[k].sum()),
            "points": [{"index": int(point[i]), "x": float(x[point[i]]), "y": float(y[point[i]]),
                        "speed_m_s": round(float(speed[k, i]), 3),
                        "test": "gross_range" if gross[k, i] else "spike"} for i in worst]}
    if screen.repair and flagged.any():
        if cols is not None:
            whole = np.zeros(u.shape, dtype=bool)
            whole[:, cols] = flagged
            flagged = whole
        u = np.where(flagged, np.nan, u)
        v = np.where(flagged, np.nan, v)
    return u, v, findings


# --- times -----------------------------------------------------------------------------

def _utc64(t, what: str) -> np.datetime64:
    if isinstance(t, str):
        t = datetime.fromisoformat(t.replace("Z", "+00:00"))
    if isinstance(t, datetime):
        if t.tzinfo is None:
            raise ValueError(f"{what} {t!r} has no timezone; pass a UTC-aware datetime")
        return np.datetime64(t.astimezone(timezone.utc).replace(tzinfo=None), "ns")
    if isinstance(t, np.datetime64):
        return t.astype("datetime64[ns]")
    raise ValueError(f"{what} must be a timezone-aware datetime, got {t!r}")


def _windows(phase) -> list:
    """A phase's windows: ``phase.windows`` when it has several, else its one window."""
    return list(getattr(phase, "windows", None) or [(phase.valid_from, phase.valid_to)])


def times_needed(phases, forecast_times=None) -> np.ndarray:
    """The UTC instants (datetime64[ns], sorted) the inputs take from the forecast: every
    phase's representative time, and, when ``forecast_times`` are given, the knots of the
    window deviation δ (both ends of each window and every forecast step inside it)."""
    pts = [_utc64(p.time, "phase time") for p in phases]
    if forecast_times is not None:
        t = np.asarray(forecast_times).astype("datetime64[ns]")
        for p in phases:
            for a, b in _windows(p):
                a, b = _utc64(a, "valid_from"), _utc64(b, "valid_to")
                pts += [a, b, *t[(t > a) & (t < b)]]
    return np.unique(np.array(pts, dtype="datetime64[ns]"))


def covers_window(times, start, end) -> bool:
    """True when the forecast steps ``times`` span [start, end] (UTC-aware or datetime64)."""
    t = np.asarray(times).astype("datetime64[ns]")
    return bool(t.size) and t[0] <= _utc64(start, "start") and t[-1] >= _utc64(end, "end")


def times_needed_window(times, start, end) -> np.ndarray:
    """The instants a set of phases whose windows tile [start, end] reads: both ends and every
    forecast step inside (the δ knots of all windows; the representative times lie inside,
    so their bracketing steps are among them)."""
    t = np.asarray(times).astype("datetime64[ns]")
    a, b = _utc64(start, "start"), _utc64(end, "end")
    return np.unique(np.concatenate([[a, b], t[(t > a) & (t < b)]]).astype("datetime64[ns]"))


def steps_needed(times, needed) -> np.ndarray:
    """Indices of the forecast steps that linear interpolation at ``needed`` reads: the step
    itself on an exact hit, else the two bracketing steps. ForecastError when a needed time
    lies outside the forecast."""
    t = np.asarray(times).astype("datetime64[ns]")
    q = np.asarray(needed).astype("datetime64[ns]")
    if t.size == 0:
        raise ForecastError("forecast has no time steps")
    outside = q[(q < t[0]) | (q > t[-1])]
    if outside.size:
        raise ForecastError(f"forecast time range {t[0]} .. {t[-1]} (UTC) does not cover "
                            f"{outside.size} needed time(s), first {outside[0]}")
    j = np.searchsorted(t, q, side="right") - 1
    exact = t[j] == q
    idx = np.concatenate([j, j[~exact] + 1])
    return np.unique(idx)


def covered_days(times, tz: str) -> list[str]:
    """The local days (YYYY-MM-DD in time zone ``tz``) whose whole span [00:00, 24:00) lies
    inside the forecast's time range."""
    t = np.asarray(times).astype("datetime64[s]")
    zone = ZoneInfo(tz)
    first = datetime.fromtimestamp(int(t[0].astype(np.int64)), timezone.utc).astimezone(zone).date()
    last = datetime.fromtimestamp(int(t[-1].astype(np.int64)), timezone.utc).astimezone(zone).date()
    out = []
    d = first
    while d <= last:
        a = datetime.combine(d, datetime.min.time(), zone)
        b = datetime.combine(d + timedelta(days=1), datetime.min.time(), zone)
        if _utc64(a, "day") >= t[0] and _utc64(b, "day") <= t[-1]:
            out.append(d.isoformat())
        d += timedelta(days=1)
    return out


def covered_phases(phases, times, *, allow_partial: bool, source: str = "forecast", tz: str | None = None):
    """Split ``phases`` into those the forecast covers (every window inside its time range, so
    the flow and the window's deviation are known) and the rest; return (covered, uncovered),
    ``uncovered`` a list of {"phase", "windows": [[from, to] ISO UTC]}.

    Strict (``allow_partial`` False): any uncovered phase is a ForecastError naming the forecast
    range, the uncovered windows and the flag/key that builds the covered part. With no phase
    covered, an error in both modes naming the local days (time zone ``tz``) the forecast does
    cover, and ``--date`` to build one of them."""
    t = np.asarray(times).astype("datetime64[ns]")
    if t.size == 0:
        raise ForecastError(f"{source} has no time steps")
    covered, uncovered = [], []
    for p in phases:
        wins = [(_utc64(a, "valid_from"), _utc64(b, "valid_to")) for a, b in _windows(p)]
        rep = _utc64(p.time, "phase time")
        if t[0] <= rep <= t[-1] and all(t[0] <= a and b <= t[-1] for a, b in wins):
            covered.append(p)
        else:
            uncovered.append({"phase": p.name,
                              "windows": [[_iso(a), _iso(b)] for a, b in wins]})
    span = f"{_iso(t[0])} .. {_iso(t[-1])} UTC"
    if uncovered and (not allow_partial or not covered):
        names = "; ".join(f"{u['phase']} " + ", ".join(f"[{_short(a)}, {_short(b)})"
                                                      for a, b in u["windows"])
                          for u in uncovered[:6])
        more = f"; and {len(uncovered) - 6} more" if len(uncovered) > 6 else ""
        if not covered:
            days = covered_days(t, tz) if tz else []
            hint = (f"it covers the whole local day(s) {', '.join(days)}: run with --date {days[0]}"
                    if days else "it covers no whole local day: a longer forecast, or --allow-partial "
                    "for the phases it does cover on the day it overlaps")
            raise ForecastError(f"{source} covers {span}: none of the {len(phases)} tide phases "
                                f"of the requested day lies inside it (uncovered UTC windows: "
                                f"{names}{more}); {hint}")
        raise ForecastError(
            f"{source} covers {span}, {len(uncovered)} of {len(phases)} tide phases lie outside "
            f"it (UTC windows: {names}{more}); pass --allow-partial to driftnav daily (or set "
            f"forecast.allow_partial_day: true in the region config) to build the "
            f"{len(covered)} covered phases")
    return covered, uncovered


def _short(iso: str) -> str:
    return iso[5:16].replace("T", " ")  # "06-15 19:00"


def _iso(t64) -> str:
    return str(np.datetime64(t64, "s")) + "Z"


# --- structure, then the needed steps --------------------------------------------------

def _bbox(mask: np.ndarray, x: np.ndarray, y: np.ndarray) -> dict:
    iy, ix = np.nonzero(mask)
    return {"iy": [int(iy.min()), int(iy.max())], "ix": [int(ix.min()), int(ix.max())],
            "x_m": [float(x[ix.min()]), float(x[ix.max()])],
            "y_m": [float(y[iy.min()]), float(y[iy.max()])]}


def standardize(ds: xr.Dataset, *, water_shape: tuple[int, int] | None = None) -> xr.Dataset:
    """Structure and units of a regridded forecast; a copy with u, v float64 in m/s.

    ForecastError for missing u/v, a missing/unknown CRS, units not convertible to m/s (cm/s
    and knots are converted), dims other than (time, y, x), a shape other than
    ``water_shape``, or inf values. Idempotent."""
    missing = [n for n in ("u", "v") if n not in ds.variables]
    if missing:
        raise ForecastError(f"forecast has no velocity variable(s) {missing} "
                            f"(has {sorted(map(str, ds.data_vars))}; forecast.variables)")
    crs_text = ds.attrs.get("source_crs")
    if not crs_text:
        raise ForecastError("forecast has no CRS (attribute source_crs missing); refusing to "
                            "guess the georeference (forecast.crs)")
    try:
        CRS.from_user_input(crs_text)
    except CRSError as exc:
        raise ForecastError(f"forecast CRS is unknown: {exc}") from None
    factors = {n: speed_unit_factor(ds[n].attrs.get("units")) for n in ("u", "v")}
    if ds["u"].dims != ("time", "y", "x") or ds["v"].dims != ("time", "y", "x"):
        raise ForecastError(f"u/v must have dims (time, y, x), got {ds['u'].dims}/{ds['v'].dims}")
    if water_shape is not None and ds["u"].shape[1:] != tuple(water_shape):
        raise ForecastError(f"forecast grid shape {ds['u'].shape[1:]} differs from the water "
                            f"mask shape {tuple(water_shape)}")
    u = ds["u"].values.astype(np.float64) * factors["u"]
    v = ds["v"].values.astype(np.float64) * factors["v"]
    if np.isinf(u).any() or np.isinf(v).any():
        n = int((np.isinf(u) | np.isinf(v)).any(axis=0).sum())
        raise ForecastError(f"forecast has non-finite (inf) velocities in {n} cells")
    out = ds.copy()
    out["u"] = (ds["u"].dims, u, {**ds["u"].attrs, "units": "m s-1"})
    out["v"] = (ds["v"].dims, v, {**ds["v"].attrs, "units": "m s-1"})
    if "units_from" not in out.attrs:
        out.attrs["units_from"] = json.dumps({n: ds[n].attrs.get("units") for n in ("u", "v")})
    return out


def validate_forecast(ds: xr.Dataset, *, water: np.ndarray, times_needed=None, start=None,
                      end=None, allow_nan_repair: bool = False, max_repair_fraction: float = 0.01,
                      max_speed_m_s: float = DEFAULT_MAX_SPEED_M_S) -> tuple[xr.Dataset, dict]:
    """Check a regridded forecast on the steps the inputs use; return (dataset, report).

    ``ds``: the output of ``adapters.open_forecast``; ``water``: bool ``[iy, ix]`` mask of the
    region's water on the same grid (y up); ``times_needed``: the UTC instants the chosen phases
    take from the forecast (:func:`times_needed`); only the steps interpolation reads for them
    (:func:`steps_needed`) are checked, so a wet/dry run whose first hours are dry where no phase
    looks is usable. Without ``times_needed``, ``start``/``end`` (UTC-aware) must be covered and
    every step is checked (the former behaviour).

    Raises ForecastError for everything :func:`standardize` refuses, needed times outside the
    forecast, no overlap with the water (all NaN there), NaN inside water on a needed step
    (count and bbox; with ``allow_nan_repair`` up to ``max_repair_fraction`` of the water cells
    are filled from the nearest finite cell of the same step and listed in
    ``report["repair"]``), speeds above ``max_speed_m_s`` inside water on a needed step, and the
    source screening's flagged points on a needed step (count and locations) unless the reader
    repaired them (``Screen.repair``, from ``forecast.allow_speed_repair``; then they are listed
    in ``report["implausible"]``). Returns a copy with
    u, v float64 in m/s (steps not needed are returned unchecked and unrepaired).
    """
    water = np.asarray(water, dtype=bool)
    if not water.any():
        raise ValueError("water mask has no water cell")
    units_from = {n: ds[n].attrs.get("units") for n in ("u", "v") if n in ds.variables}
    out = standardize(ds, water_shape=water.shape)
    u, v = out["u"].values, out["v"].values
    x = out["x"].values if "x" in out.coords else np.arange(water.shape[1], dtype=float)
    y = out["y"].values if "y" in out.coords else np.arange(water.shape[0], dtype=float)
    times = out["time"].values.astype("datetime64[ns]")
    if times_needed is None:
        if start is None or end is None:
            raise ValueError("validate_forecast needs times_needed=, or start= and end=")
        t0, t1 = _utc64(start, "start"), _utc64(end, "end")
        if t1 < t0:
            raise ValueError(f"end {end} is before start {start}")
        if times.size == 0 or times.min() > t0 or times.max() < t1:
            span = f"{times.min()} .. {times.max()}" if times.size else "no time steps"
            raise ForecastError(f"forecast time range {span} does not cover the requested "
                                f"[{t0}, {t1}] (UTC)")
        steps = np.arange(times.size)
    else:
        steps = steps_needed(times, times_needed)
    bad = ~(np.isfinite(u[steps]) & np.isfinite(v[steps]))  # (needed step, y, x)
    bad_water = bad.any(axis=0) & water
    n_water = int(water.sum())
    if bad_water.sum() == n_water:
        raise ForecastError("forecast does not overlap the region: every water cell is NaN "
                            "(wrong grid, CRS or area?)")
    report = {"units_from": json.loads(ds.attrs["units_from"]) if "units_from" in ds.attrs
              else units_from,
              "time_range": [_iso(times.min()), _iso(times.max())], "n_time": int(times.size),
              "steps_checked": [_iso(times[k]) for k in steps],
              "n_water_cells": n_water, "nan_water_cells": int(bad_water.sum()), "repair": None,
              "implausible": None}
    report["implausible"] = _implausible(ds, times[steps])
    speed = np.hypot(u[steps], v[steps])
    with np.errstate(invalid="ignore"):
        fast = (speed > max_speed_m_s).any(axis=0) & water
    if fast.any():  # a dataset that bypassed the source screening (or a regridding artefact)
        where = _bbox(fast, x, y)
        raise ForecastError(
            f"forecast has speeds above forecast.max_speed_m_s = {max_speed_m_s:g} m/s inside "
            f"water in {int(fast.sum())} cells (max {float(np.nanmax(speed[:, fast])):.3g} m/s); "
            f"bbox x {where['x_m']} m, y {where['y_m']} m")
    if bad_water.any():
        n_bad = int(bad_water.sum())
        where = _bbox(bad_water, x, y)
        if not allow_nan_repair or n_bad > max_repair_fraction * n_water:
            why = ("repair not allowed: forecast.allow_nan_repair" if not allow_nan_repair else
                   f"more than {max_repair_fraction:.0%} of the {n_water} water cells: "
                   "forecast.max_repair_fraction")
            raise ForecastError(f"forecast has NaN inside water in {n_bad} cells ({why}); "
                                f"bbox iy {where['iy']}, ix {where['ix']}, x {where['x_m']} m, "
                                f"y {where['y_m']} m")
        u, v = u.copy(), v.copy()
        for k in steps:
            holes = ~(np.isfinite(u[k]) & np.isfinite(v[k]))
            fill = holes & water
            if fill.any():
                sy, sx = nearest_finite(holes, fill)
                u[k][fill] = u[k][sy, sx]
                v[k][fill] = v[k][sy, sx]
        cy, cx = np.nonzero(bad_water)
        report["repair"] = {"method": "nearest finite cell of the same time step",
                            "cells": n_bad, "bbox": where,
                            "locations_iy_ix": [[int(a), int(b)] for a, b in zip(cy, cx)][:1000]}
        out["u"] = (out["u"].dims, u, out["u"].attrs)
        out["v"] = (out["v"].dims, v, out["v"].attrs)
    sw = speed[:, water]
    report["max_speed_m_s"] = float(np.nanmax(sw)) if np.isfinite(sw).any() else None
    return out, report


def nearest_finite(holes: np.ndarray, fill: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(iy, ix) of the nearest cell outside ``holes`` (bool ``[iy, ix]``, the step's NaN cells;
    scipy's EDT, ties as it breaks them) for each cell of ``fill`` (⊆ holes), in
    ``np.nonzero(fill)`` order: the repair ``allow_nan_repair`` makes, the whole grid's here and
    a tile window's in tasks.solve.tiles_files."""
    _, (iy, ix) = ndimage.distance_transform_edt(holes, return_indices=True)
    return iy[fill], ix[fill]


def _implausible(ds: xr.Dataset, needed_times) -> dict | None:
    """The source screening's findings on the needed steps: None when nothing was flagged there;
    ForecastError when something was and it was not repaired."""
    raw = ds.attrs.get("source_qc")
    if not raw:
        return None
    findings = json.loads(raw)
    wanted = {_iso(t) for t in needed_times}
    steps = {t: s for t, s in findings.get("steps", {}).items() if t in wanted}
    if not steps:
        return None
    n_gross = sum(s["gross_range"] for s in steps.values())
    n_spike = sum(s["spike"] for s in steps.values())
    points = {}
    for s in steps.values():
        for p in s["points"]:
            if p["speed_m_s"] > points.get(p["index"], {}).get("speed_m_s", -1):
                points[p["index"]] = p
    worst = sorted(points.values(), key=lambda p: -p["speed_m_s"])
    summary = {"location": findings["location"], "max_speed_m_s": findings["max_speed_m_s"],
               "spike_m_s": findings["spike_m_s"], "steps": len(steps),
               "gross_range_values": n_gross, "spike_values": n_spike,
               "points": worst[:MAX_LISTED], "repaired": bool(findings.get("repaired"))}
    summary["suspect"] = False
    if not findings.get("repaired") and n_gross == 0 and not findings.get("refuse_spikes", False):
        summary["suspect"] = True           # QARTOD: a spike is suspect, not fail: kept, warned
        return summary
    if not findings.get("repaired"):
        top = ", ".join(f"{p['speed_m_s']:g} m/s at x={p['x']:.1f} y={p['y']:.1f}"
                        for p in worst[:3])
        source = ds.attrs.get("source_path", "forecast")
        raise ForecastError(
            f"{source}: {n_gross + n_spike} implausible velocity values on {len(points)} "
            f"{findings['location']}s in {len(steps)} needed step(s): {n_gross} above "
            f"forecast.max_speed_m_s = {findings['max_speed_m_s']:g} m/s, {n_spike} spikes more "
            f"than forecast.spike_m_s = {findings['spike_m_s']} m/s above their neighbours "
            f"(worst: {top}); set forecast.allow_speed_repair: true to drop them (they are "
            "re-interpolated from the neighbouring points)")
    return summary


def report_warnings(report: dict) -> list[str]:
    """The ``warning:`` lines of an ingest report (:func:`validate_forecast` plus ``uncovered``):
    suspect spikes kept (count, worst place), and the phases a part-day forecast dropped."""
    out = []
    imp = report.get("implausible") or {}
    if imp.get("suspect"):
        p = imp["points"][0]
        out.append(f"forecast: {imp['spike_values']} values on {len(imp['points'])} {imp['location']}s in "
                   f"{imp['steps']} step(s) are spikes more than forecast.spike_m_s = {imp['spike_m_s']} m/s "
                   f"above their neighbours (QARTOD suspect; worst {p['speed_m_s']:g} m/s at x={p['x']:.1f} "
                   f"y={p['y']:.1f}); kept — set forecast.refuse_spikes: true to refuse them or "
                   f"forecast.allow_speed_repair: true to drop them")
    dropped = report.get("uncovered") or []
    if dropped:
        names = ", ".join(f"{u['phase']} [{_short(u['windows'][0][0])}, {_short(u['windows'][0][1])})"
                          for u in dropped)
        out.append(f"forecast covers part of the day: {len(dropped)} tide phase(s) not built (UTC): {names} "
                   f"(forecast.allow_partial_day / --allow-partial)")
    return out
