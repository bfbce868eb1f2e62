"""Passive drift time: how long a drifter with its motors off takes to reach the bank (seconds).

    V_drift(x) = least t >= 0 with X(t) in the target,  dX/dt = w(X) + p,  X(0) = x

w: the forecast flow of the tide phase (m/s east, north; steady within the phase, as in the
solver), p: the push the shore expects (leeway x the FORECAST wind, m/s east, north; never the
truth's wind), target: the path's shore target T_shore plus the land (avoid set), so the lane of
the branch a variant does not take is "bank" too. +inf: not reached within ``horizon_s`` or the
trajectory leaves the grid first (no bank of this map ahead).

Why streamlines and not the stationary solver (tasks/solve/sweep.py) with thrust s = 0: with no
control the minimum-time problem is a pure transport equation (w + p)·∇V = -1 whose
characteristics are the streamlines themselves; a semi-Lagrangian scheme interpolates V between
neighbours at every cell and smears the front across cells over a channel's width (numerical
diffusion of first order), while one trajectory per cell is exact up to its time step. It is
also cheap: one compiled (numba) trajectory per water cell, ~300 Heun steps for Walnut Grove at
10 m. Target membership uses the solver's and the controller's
nearest-cell semantics (a target cell belongs to the set as a whole square); the step keeps
every move below half a cell so a trajectory cannot jump over a one-cell-wide target.

With a margin (``drift_time(..., margin_m_s=m)``, m > 0) the time is the least over steady
extra pushes of m m/s from ``MARGIN_DIRECTIONS`` compass directions — the wind's and the flow's
error the shore cannot know, which over a few minutes is mostly a steady push. Why: the exact
passive field has dividing streamlines where one cell's drift leaves the map (inf) and its
neighbour's meets the bank within a minute; a drifter started on the good side by the forecast
is carried to the bad side by an error of a few cm/s. Not the worst case over time-varying
pushes (that is V_shore's problem with a_shore = m, tasks/solve/mttr.py): the stationary solver
gave, with m = 0.03 m/s in Walnut Grove's ebb, MORE cells never reaching the bank than m = 0
(66 % of C against 28 %) — an underactuated cone (|w| >> m) it does not resolve — and took
~190 s for some m against 2.3 s for one streamline field (measured 2026-12-23, busy machine).

Conventions: arrays ``[iy, ix]`` with y up (north), metres, m/s, seconds.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

DEFAULT_HORIZON_S = 1800.0
MAX_STEP_S = 10.0       # the longest Heun step (s); a step also moves at most half a cell
MARGIN_DIRECTIONS = 8   # the steady error pushes tried with a margin (every 45°)
# The margin (m/s) of every shore-made map, the daily's and the experiments': the wind's and the
# flow's error the shore cannot know (docs/benchmarks.md, the "dwell" automaton: how it was chosen).
DRIFT_MARGIN_M_S = 0.05
# The daily adds the map only on cells of at least this size (m). Why: its cost grows as
# spacing^-3 (cells x steps of half a cell), measured 1.26 s a Walnut Grove policy at 10 m against
# 199 s at 2 m (one policy, busy machine; its solve ~13.5 s) and 4.2 s at 5 m: a 2 m daily of 24
# policies would spend ~20-25 min on maps on 2 threads (extrapolated, docs/benchmarks.md). Finer
# policies go out without it, and the default automaton flies SPEC §6 on them (a map on a coarser
# grid for them is the next step, not measured).
DRIFT_MAP_MIN_SPACING_M = 5.0


def wind_push(leeway: float, wind_m_s: float, wind_from_deg: float) -> tuple[float, float]:
    """(east, north) m/s the wind adds to a drifter: leeway x speed, blowing toward from + 180°
    (meteorological "from" bearing, compass degrees)."""
    to = math.radians(float(wind_from_deg) + 180.0)
    s = float(leeway) * float(wind_m_s)
    return s * math.sin(to), s * math.cos(to)


@njit(cache=True, nogil=True, inline="always")
def _velocity(u, v, r, c):
    """(u, v) at fractional cell-centre indices (row r, column c): bilinear between the four
    centres around it, the coordinates clamped to the grid (the edge values extended, as
    ``scipy.ndimage.map_coordinates(order=1, mode="nearest")``)."""
    ny, nx = u.shape
    r = min(max(r, 0.0), ny - 1.0)
    c = min(max(c, 0.0), nx - 1.0)
    r0 = min(int(math.floor(r)), max(ny - 2, 0))
    c0 = min(int(math.floor(c)), max(nx - 2, 0))
    r1, c1 = min(r0 + 1, ny - 1), min(c0 + 1, nx - 1)
    tr, tc = r - r0, c - c0
    a, b, d, e = (1.0 - tr) * (1.0 - tc), (1.0 - tr) * tc, tr * (1.0 - tc), tr * tc
    return (a * u[r0, c0] + b * u[r0, c1] + d * u[r1, c0] + e * u[r1, c1],
            a * v[r0, c0] + b * v[r0, c1] + d * v[r1, c0] + e * v[r1, c1])


@njit(cache=True, nogil=True)
def _trace(cu, cv, target, jj, ii, dt, horizon_s, out):
    """Heun steps of every start cell (jj[k], ii[k]) until it meets ``target``, leaves the grid
    or reaches the horizon; ``out`` (s) takes the hit time where it is smaller. A trajectory is
    followed only while its time is below ``out`` at its start cell: a later hit could not lower
    it, so a field that starts from an earlier field's times gives exactly their least (the
    margin's pushes) for a part of the cost. All trajectories step together (one shared clock,
    the same steps as one at a time): the steps of different cells do not wait on each other.
    Serial and nogil: the daily's solve threads run it side by side."""
    ny, nx = target.shape
    n = jj.size
    r = np.empty(n)
    c = np.empty(n)
    stop = np.empty(n)
    alive = np.empty(n, dtype=np.int64)
    m = 0
    for k in range(n):
        r[k], c[k] = float(jj[k]), float(ii[k])
        stop[k] = min(horizon_s, out[jj[k], ii[k]])
        if stop[k] > 0.0:
            alive[m] = k
            m += 1
    t = 0.0
    while m > 0 and t < horizon_s:
        h = min(dt, horizon_s - t)
        t_new = t + h
        kept = 0
        for q in range(m):
            k = alive[q]
            rk, ck = r[k], c[k]
            c1, r1 = _velocity(cu, cv, rk, ck)
            c2, r2 = _velocity(cu, cv, rk + h * r1, ck + h * c1)
            rk, ck = rk + 0.5 * h * (r1 + r2), ck + 0.5 * h * (c1 + c2)
            iy, ix = int(math.floor(rk + 0.5)), int(math.floor(ck + 0.5))
            if iy < 0 or iy >= ny or ix < 0 or ix >= nx:
                continue
            if target[iy, ix]:
                if t_new < out[jj[k], ii[k]]:
                    out[jj[k], ii[k]] = t_new
                continue
            if t_new >= stop[k]:
                continue
            r[k], c[k] = rk, ck
            alive[kept] = k
            kept += 1
        m = kept
        t = t_new


def _prepared(u, v, target, horizon_s, max_step_s):
    """(u, v, target, start rows, start columns): the flow as contiguous float64 (NaN = still
    water), the target as contiguous bool and the cells outside it; the shapes and limits
    checked. Once per map: the margin's pushes share it."""
    u = np.nan_to_num(np.asarray(u, dtype=np.float64))
    v = np.nan_to_num(np.asarray(v, dtype=np.float64))
    target = np.ascontiguousarray(target, dtype=bool)
    if u.shape != target.shape or v.shape != target.shape:
        raise ValueError(f"flow {u.shape}/{v.shape} and target {target.shape} must share the grid shape ([iy, ix])")
    if not (horizon_s > 0 and max_step_s > 0):
        raise ValueError(f"horizon_s and max_step_s must be > 0, got {horizon_s}, {max_step_s}")
    jj, ii = np.nonzero(~target)
    return u, v, target, jj.astype(np.int64), ii.astype(np.int64)


def _lower(out, prepared, spacing, push, horizon_s, max_step_s) -> None:
    """``out`` (s) lowered in place to the drift time under the :func:`_prepared` flow + ``push``
    where that is smaller."""
    u0, v0, target, jj, ii = prepared
    if jj.size == 0:
        return
    u, v = u0 + float(push[0]), v0 + float(push[1])
    dy, dx = (float(spacing[0]), float(spacing[1]))
    fastest = float(np.max(np.hypot(u, v)))
    dt = min(float(max_step_s), 0.5 * min(dx, dy) / fastest) if fastest > 0 else float(max_step_s)
    # the flow in cells per second (columns east, rows north): no division in the steps
    _trace(u / dx, v / dy, target, jj, ii, dt, float(horizon_s), out)


def passive_drift_time(u, v, target, *, spacing: tuple[float, float], push: tuple[float, float] = (0.0, 0.0),
                       horizon_s: float = DEFAULT_HORIZON_S, max_step_s: float = MAX_STEP_S) -> np.ndarray:
    """V_drift (s, float64 ``[iy, ix]``) of every cell outside ``target`` (bool ``[iy, ix]``;
    0 on it): the time of the first target cell met along the streamline of ``(u, v) + push``
    from the cell's centre (module docstring), +inf beyond ``horizon_s`` or off the grid.

    u, v: m/s east/north on the cell centres (NaN counts as still water); spacing: (dy, dx) m,
    as :func:`tasks.solve.mttr.mttr` and :attr:`tasks.grid.Grid.spacing` give it.
    Heun steps of at most ``max_step_s`` and at most half a cell at the fastest speed; the
    velocity between centres is bilinear. One trajectory per cell, compiled (numba, nogil)."""
    prepared = _prepared(u, v, target, horizon_s, max_step_s)
    out = np.where(prepared[2], 0.0, np.inf)
    _lower(out, prepared, spacing, push, horizon_s, max_step_s)
    return out


def drift_time(u, v, target, *, spacing: tuple[float, float], push: tuple[float, float] = (0.0, 0.0),
               margin_m_s: float = 0.0, horizon_s: float = DEFAULT_HORIZON_S) -> np.ndarray:
    """V_drift (s, ``[iy, ix]``): :func:`passive_drift_time` when ``margin_m_s`` is 0, else the
    least over ``push`` itself and ``push`` plus ``margin_m_s`` m/s from each of
    ``MARGIN_DIRECTIONS`` directions (module docstring). spacing: (dy, dx) m. Each further push
    follows a trajectory only while it is shorter than the least so far (the same least, less
    work)."""
    if not (math.isfinite(margin_m_s) and margin_m_s >= 0):
        raise ValueError(f"margin_m_s must be a finite number >= 0, got {margin_m_s}")
    prepared = _prepared(u, v, target, horizon_s, MAX_STEP_S)
    out = np.where(prepared[2], 0.0, np.inf)
    _lower(out, prepared, spacing, push, horizon_s, MAX_STEP_S)
    if margin_m_s == 0:
        return out
    for k in range(MARGIN_DIRECTIONS):
        a = 2.0 * math.pi * k / MARGIN_DIRECTIONS
        p = (float(push[0]) + margin_m_s * math.sin(a), float(push[1]) + margin_m_s * math.cos(a))
        _lower(out, prepared, spacing, p, horizon_s, MAX_STEP_S)
    return out


def expected_push(wind_forecast: tuple[float, float] | None, leeway: float) -> tuple[float, float]:
    """(east, north) m/s the shore expects the wind to push a drifter: ``leeway`` x the forecast
    wind (speed m/s, "from" compass degrees), calm (0, 0) when the shore names none."""
    if wind_forecast is None:
        return 0.0, 0.0
    e, n = wind_push(leeway, *wind_forecast)
    return e + 0.0, n + 0.0   # no -0.0 in names and cache keys


def drift_target(t_shore, avoid) -> np.ndarray:
    """The bank a passive drift must not reach: T_shore ∪ the avoid set (bool ``[iy, ix]``)."""
    return np.asarray(t_shore, dtype=bool) | np.asarray(avoid, dtype=bool)
