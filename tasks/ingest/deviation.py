"""δ: how far the flow inside a tide phase's windows strays from its representative flow (SPEC §2).

    δ(x) = max over t in the windows of |w(x, t) − w(x, t_phase)|      (m/s)

The flow between forecast steps is the linear interpolation the solver inputs use, and
|w(t) − w_rep| is convex along each linear piece, so its maximum over a window is attained at a
knot: the forecast steps inside the window or the window's two ends. Evaluating exactly those
times gives the exact max over the interpolated flow, not a sample of it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Deviation(NamedTuple):
    """δ of one phase: the field (``[iy, ix]``, m/s, 0 off water) and its water-wide summary."""

    field: np.ndarray
    max_m_s: float
    p95_m_s: float


def interpolate_steps(times_s: np.ndarray, field: np.ndarray, at_s) -> np.ndarray:
    """Linear interpolation in time of ``field`` (time, n) at ``at_s`` (s since 1970 UTC);
    ValueError outside the forecast. An exact step time returns that step."""
    t = np.asarray(times_s, dtype=np.float64)
    q = np.atleast_1d(np.asarray(at_s, dtype=np.float64))
    if np.any(q < t[0]) or np.any(q > t[-1]):
        raise ValueError(f"time outside the forecast steps {t[0]:.0f} .. {t[-1]:.0f} s")
    j = np.clip(np.searchsorted(t, q, side="right") - 1, 0, t.size - 2)
    a = (q - t[j]) / (t[j + 1] - t[j])
    out = (1.0 - a)[:, None] * field[j] + a[:, None] * field[j + 1]
    exact = q == t[j]
    out[exact] = field[j[exact]]
    last = q == t[-1]
    out[last] = field[-1]
    return out


def window_times(times_s, windows_s) -> np.ndarray:
    """The knots of the interpolated flow inside ``windows_s`` [(from, to), ...] (s): both ends
    of every window and every forecast step strictly inside one, sorted."""
    t = np.asarray(times_s, dtype=np.float64)
    pts = []
    for a, b in windows_s:
        pts += [a, b]
        pts += t[(t > a) & (t < b)].tolist()
    return np.unique(np.asarray(pts, dtype=np.float64))


def water_flow(u, v, water) -> tuple[np.ndarray, np.ndarray]:
    """The forecast flow (time, iy, ix; m/s) at the ``water`` cells (bool ``[iy, ix]``): two
    (time, n) arrays, the cells in C order — what :func:`window_deviation` reads."""
    water = np.asarray(water, dtype=bool)
    return np.asarray(u)[:, water], np.asarray(v)[:, water]


def window_deviation(times_s, u, v, water, rep_s: float, windows_s, *, at_water=None) -> Deviation:
    """δ of a phase with representative time ``rep_s`` serving ``windows_s`` (s since 1970
    UTC). ``u``, ``v``: forecast flow (time, iy, ix), m/s; ``water``: bool ``[iy, ix]``.
    ``at_water``: :func:`water_flow` of the same (u, v, water), when the caller evaluates many
    windows of one forecast (the tide rule's candidates: the whole grid's gather was ~60 % of a
    call at the 2 m junction); the same δ bit for bit."""
    water = np.asarray(water, dtype=bool)
    uw, vw = water_flow(u, v, water) if at_water is None else at_water
    ur = interpolate_steps(times_s, uw, [rep_s])[0]
    vr = interpolate_steps(times_s, vw, [rep_s])[0]
    ks = window_times(times_s, windows_s)
    uk = interpolate_steps(times_s, uw, ks)
    vk = interpolate_steps(times_s, vw, ks)
    d = np.hypot(uk - ur, vk - vr).max(axis=0)
    field = np.zeros(water.shape, dtype=np.float64)
    field[water] = d
    if d.size == 0:
        return Deviation(field, 0.0, 0.0)
    return Deviation(field, float(d.max()), float(np.percentile(d, 95)))
