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
also cheap: a water cell is one vectorised Heun step per ``step`` (5,350 water cells x ~300
steps for Walnut Grove at 10 m). Target membership uses the solver's and the controller's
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
from scipy import ndimage

DEFAULT_HORIZON_S = 1800.0
MARGIN_DIRECTIONS = 8   # the steady error pushes tried with a margin (every 45°)


def wind_push(leeway: float, wind_m_s: float, wind_from_deg: float) -> tuple[float, float]:
    """(east, north) m/s the wind adds to a drifter: leeway x speed, blowing toward from + 180°
    (meteorological "from" bearing, compass degrees)."""
    to = math.radians(float(wind_from_deg) + 180.0)
    s = float(leeway) * float(wind_m_s)
    return s * math.sin(to), s * math.cos(to)


def passive_drift_time(u, v, target, *, spacing: tuple[float, float], push: tuple[float, float] = (0.0, 0.0),
                       horizon_s: float = DEFAULT_HORIZON_S, max_step_s: float = 10.0) -> np.ndarray:
    """V_drift (s, float64 ``[iy, ix]``) of every cell outside ``target`` (bool ``[iy, ix]``;
    0 on it): the time of the first target cell met along the streamline of ``(u, v) + push``
    from the cell's centre (module docstring), +inf beyond ``horizon_s`` or off the grid.

    u, v: m/s east/north on the cell centres (NaN counts as still water); spacing: (dy, dx) m,
    as :func:`tasks.solve.mttr.mttr` and :attr:`tasks.grid.Grid.spacing` give it.
    Heun steps of at most ``max_step_s`` and at most half a cell at the fastest speed; the
    velocity between centres is bilinear."""
    u = np.nan_to_num(np.asarray(u, dtype=np.float64)) + float(push[0])
    v = np.nan_to_num(np.asarray(v, dtype=np.float64)) + float(push[1])
    target = np.asarray(target, dtype=bool)
    if u.shape != target.shape or v.shape != target.shape:
        raise ValueError(f"flow {u.shape}/{v.shape} and target {target.shape} must share the grid shape ([iy, ix])")
    if not (horizon_s > 0 and max_step_s > 0):
        raise ValueError(f"horizon_s and max_step_s must be > 0, got {horizon_s}, {max_step_s}")
    dy, dx = (float(spacing[0]), float(spacing[1]))
    ny, nx = target.shape
    out = np.where(target, 0.0, np.inf)
    jj, ii = np.nonzero(~target)
    if jj.size == 0:
        return out
    fastest = float(np.max(np.hypot(u, v)))
    dt = min(float(max_step_s), 0.5 * min(dx, dy) / fastest) if fastest > 0 else float(max_step_s)
    # positions in fractional cell-centre indices: (row, col) = (iy, ix) at the centre
    r, c = jj.astype(np.float64), ii.astype(np.float64)
    alive = np.arange(jj.size)
    t = 0.0

    def vel(rr, cc):
        pts = np.vstack([rr, cc])
        return (ndimage.map_coordinates(u, pts, order=1, mode="nearest") / dx,
                ndimage.map_coordinates(v, pts, order=1, mode="nearest") / dy)

    while alive.size and t < horizon_s:
        h = min(dt, horizon_s - t)
        c1, r1 = vel(r, c)
        c2, r2 = vel(r + h * r1, c + h * c1)
        r, c = r + 0.5 * h * (r1 + r2), c + 0.5 * h * (c1 + c2)
        t += h
        iy, ix = np.floor(r + 0.5).astype(np.int64), np.floor(c + 0.5).astype(np.int64)
        off = (iy < 0) | (iy >= ny) | (ix < 0) | (ix >= nx)
        hit = np.zeros(alive.size, dtype=bool)
        hit[~off] = target[iy[~off], ix[~off]]
        out[jj[alive[hit]], ii[alive[hit]]] = t
        keep = ~(hit | off)
        alive, r, c = alive[keep], r[keep], c[keep]
    return out


def drift_time(u, v, target, *, spacing: tuple[float, float], push: tuple[float, float] = (0.0, 0.0),
               margin_m_s: float = 0.0, horizon_s: float = DEFAULT_HORIZON_S) -> np.ndarray:
    """V_drift (s, ``[iy, ix]``): :func:`passive_drift_time` when ``margin_m_s`` is 0, else the
    least over ``push`` itself and ``push`` plus ``margin_m_s`` m/s from each of
    ``MARGIN_DIRECTIONS`` directions (module docstring). spacing: (dy, dx) m."""
    if not (math.isfinite(margin_m_s) and margin_m_s >= 0):
        raise ValueError(f"margin_m_s must be a finite number >= 0, got {margin_m_s}")
    out = passive_drift_time(u, v, target, spacing=spacing, push=push, horizon_s=horizon_s)
    if margin_m_s == 0:
        return out
    for k in range(MARGIN_DIRECTIONS):
        a = 2.0 * math.pi * k / MARGIN_DIRECTIONS
        p = (float(push[0]) + margin_m_s * math.sin(a), float(push[1]) + margin_m_s * math.cos(a))
        out = np.minimum(out, passive_drift_time(u, v, target, spacing=spacing, push=p, horizon_s=horizon_s))
    return out


def drift_target(t_shore, avoid) -> np.ndarray:
    """The bank a passive drift must not reach: T_shore ∪ the avoid set (bool ``[iy, ix]``)."""
    return np.asarray(t_shore, dtype=bool) | np.asarray(avoid, dtype=bool)
