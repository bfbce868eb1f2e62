"""The motor-time bound: an independent truth for what an ON-OFF setting can save.

Across a channel, a drifter's lateral coordinate obeys a displacement balance with the push it
meets (wind, current, disturbance) and its thrust; a drifter kept off the banks (or inside the
path's water C) moves at most the channel's width across it, so the thrust must take out the rest
of the push. :func:`motor_time_bound` reads that balance off a simulated run's own tracks, in each
drifter's own lateral frame, and gives the least motor time those drifters could have used on the
path they took (docs/benchmarks-history.md; tests/test_thresholds_bound.py checks it on analytic tracks and
tests/test_experiments.py on a real run). Written here because no library states this bound: it is
specific to the SPEC §6 automaton in a channel.

Conventions: metres in the region's CRS, m/s, seconds; tracks as the simulator's DataFrame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


# --- experiment 4: thresholds ---------------------------------------------------------------
# The motor-time bound: an independent truth for what an ON-OFF setting can save. Across a
# channel, the drifter's lateral coordinate s obeys ds/dt = p_perp + thrust_perp (p_perp: all
# that moves it across besides the thrust — wind, current, disturbance — read off its track),
# and a drifter kept off the banks moves at most the channel's width W across it, so the thrust
# must take out the rest of the push:
#     a_bar * T_motor >= |integral of p_perp dt| - W      (lateral displacement balance)
# whatever the controller (thresholds, hysteresis, anything that runs the motors at a_bar) that
# meets the same push; on the run it is read from, a true lower bound of its motor time.
def lateral_bound_s(p_perp_m_s, dt_s: float, width_m: float, thrust_m_s: float) -> float:
    """Least motor time (s) that keeps a drifter inside a channel ``width_m`` metres wide while
    a push ``p_perp_m_s`` (m/s, samples every ``dt_s`` seconds, signed: + toward the right
    bank) acts across it, with the motors' speed ``thrust_m_s`` (m/s):
    max(0, |sum p_perp dt| - W) / a_bar."""
    push = abs(float(np.sum(np.asarray(p_perp_m_s, dtype=float))) * float(dt_s))
    return max(0.0, push - float(width_m)) / float(thrust_m_s)


@dataclass(frozen=True, eq=False)
class ChannelGeometry:
    """Per cell of a truth :class:`tasks.simulate.sim.Flow` grid (``[iy, ix]``): the unit cross-channel
    normal (east, north components; pointing to the right bank looking downstream, i.e. the
    channel axis — the principal axis of the flow over all frames — turned 90 degrees clockwise
    from its downstream sense, that of the mean flow), and along that normal through the cell
    centre the water's extent: ``right_m`` / ``left_m`` metres to the right / left bank (to
    within ``step_m``); ``width_m`` = their sum."""

    normal_e: np.ndarray
    normal_n: np.ndarray
    right_m: np.ndarray
    left_m: np.ndarray
    step_m: float

    @property
    def width_m(self) -> np.ndarray:
        return self.right_m + self.left_m


def _cells(flow):
    iy, ix = np.nonzero(flow.water)
    return iy, ix, flow.x0 + (ix + 0.5) * flow.dx, flow.y0 + (iy + 0.5) * flow.dy


def _lookup(mask, x0, y0, dx, dy, px, py):
    """mask[iy, ix] at points (metres), False outside the grid."""
    ny, nx = mask.shape
    jx = np.floor((px - x0) / dx).astype(int)
    jy = np.floor((py - y0) / dy).astype(int)
    inside = (jx >= 0) & (jx < nx) & (jy >= 0) & (jy < ny)
    out = np.zeros(px.shape, dtype=bool)
    out[inside] = mask[jy[inside], jx[inside]]
    return out


def channel_geometry(flow, *, step_m: float | None = None, max_m: float = 1500.0) -> ChannelGeometry:
    """The cross-channel normal and the water's extent along it for every water cell of
    ``flow`` (see :class:`ChannelGeometry`); from the flow's own frames and water mask, not from
    the policies (the bound must not depend on what the controller is given). ``step_m``
    (default a quarter cell) is the resolution; reaches longer than ``max_m`` are cut there."""
    u, v = np.asarray(flow.u, float), np.asarray(flow.v, float)
    suu, svv, suv = (u * u).sum(0), (v * v).sum(0), (u * v).sum(0)
    th = 0.5 * np.arctan2(2.0 * suv, suu - svv)            # principal axis, angle from east
    ae, an = np.cos(th), np.sin(th)
    sgn = np.where(u.mean(0) * ae + v.mean(0) * an < 0.0, -1.0, 1.0)
    ae, an = ae * sgn, an * sgn                             # downstream
    ne, nn = an, -ae                                        # right of downstream
    step = float(step_m or 0.25 * min(flow.dx, flow.dy))
    iy, ix, cx, cy = _cells(flow)
    ex, ey = ne[iy, ix], nn[iy, ix]
    reach = np.full((2, len(ix)), float(max_m))
    for k, sign in enumerate((1.0, -1.0)):
        alive = np.ones(len(ix), dtype=bool)
        for j in range(1, int(max_m / step) + 1):
            if not alive.any():
                break
            r = j * step
            wet = _lookup(flow.water, flow.x0, flow.y0, flow.dx, flow.dy, cx + sign * r * ex, cy + sign * r * ey)
            stop = alive & ~wet
            reach[k, stop] = r - 0.5 * step                 # the face lies between the two samples
            alive &= wet
    right, left = np.zeros(flow.shape), np.zeros(flow.shape)
    right[iy, ix], left[iy, ix] = reach[0], reach[1]
    return ChannelGeometry(np.where(flow.water, ne, 0.0), np.where(flow.water, nn, 0.0), right, left, step)


def mask_corridor(flow, geometry: ChannelGeometry, mask, grid) -> tuple[np.ndarray, np.ndarray]:
    """Where a mask (bool ``[iy, ix]`` on ``grid``, e.g. a policy's C) lies across the channel:
    per water cell of ``flow``, the offsets (m, + toward the right bank, from the middle of the
    water chord along the normal through the cell) of the first and last point of the chord in
    the mask — the hull of the mask's part of that cross-section. Cells whose chord misses the
    mask get an empty corridor (lo > hi)."""
    g = geometry
    iy, ix, cx, cy = _cells(flow)
    ex, ey = g.normal_e[iy, ix], g.normal_n[iy, ix]
    r_right, r_left = g.right_m[iy, ix], g.left_m[iy, ix]
    mid = 0.5 * (r_right - r_left)                          # the chord's middle, from the cell
    lo = np.full(len(ix), np.inf)
    hi = np.full(len(ix), -np.inf)
    m = np.asarray(mask, dtype=bool)
    top = float(max(r_right.max(), r_left.max())) if len(ix) else 0.0
    for r in np.arange(-top, top + g.step_m, g.step_m):
        on = (r <= r_right) & (-r <= r_left)
        if not on.any():
            continue
        hit = on & _lookup(m, grid.x0, grid.y0, grid.dx, grid.dy, cx + r * ex, cy + r * ey)
        lo[hit] = np.minimum(lo[hit], r - mid[hit])
        hi[hit] = np.maximum(hi[hit], r - mid[hit])
    out_lo, out_hi = np.full(flow.shape, np.inf), np.full(flow.shape, -np.inf)
    out_lo[iy, ix], out_hi[iy, ix] = lo, hi
    return out_lo, out_hi


def corridor_bound_s(p_perp_m_s, lo_m, hi_m, dt_s: float, thrust_m_s: float, *, block: int = 5,
                     smooth: int = 31, ds_m: float = 1.0,
                     start_m: float | None = None, through_m=None) -> float:
    """Least motor time (s) that keeps a drifter inside a corridor across the channel while the
    cross push ``p_perp_m_s`` (m/s, per fix, + toward the right bank) acts, with motors of speed
    ``thrust_m_s`` (m/s): the lateral balance of :func:`lateral_bound_s` for a corridor that
    changes along the way. ``lo_m`` / ``hi_m`` (per fix, m, + toward the right bank): the
    corridor's edges in the drifter's lateral frame (bank to bank on a centre line: -W/2, +W/2).
    There the drifter's offset is s = P(t) - C(t) (P the push integral, C the thrust integral) and the motor time is at least
    the total variation of C over ā. Exact minimum over every C (no rate limit: a relaxation),
    by a value function over z = s - P on a ``ds_m`` grid; free start anywhere in the corridor.
    Edges are running medians over ``smooth`` fixes (the chord through the mouth of a
    side inlet runs up the inlet: no room a drifter can use and come back from), the widest
    extent in each ``block`` of fixes. No free restart where the width jumps (a junction): the
    first form had one, for edges given from the chord's middle, which jumps there; in the
    drifter's own frame (:func:`motor_time_bound`) it would only let the drifter cross the
    channel at the fork for nothing (the sweep's baseline run with 96 s: 6.6 % of its time with
    restarts, 7.6 % without, motor on 8.6 %). Constant corridor of width W and
    constant push: max(0, |p T| - W) / ā. ``start_m``: start at this offset (m, same frame)
    instead of anywhere (e.g. the release point: then W/2 instead of W from the centre line).
    ``through_m`` (per fix, m, same frame): a path the corridor must keep after the smoothing —
    the drifter's own offsets, so that the thrust history it really had stays feasible and the
    result never exceeds its motor time."""
    p = np.asarray(p_perp_m_s, dtype=float)
    series = [np.asarray(a, dtype=float) for a in (lo_m, hi_m)]
    n = len(p)
    if n == 0:
        return 0.0
    if n > smooth:
        h = smooth // 2

        def med(a):
            pad = np.concatenate([np.full(h, a[0]), a, np.full(h, a[-1])])
            return np.median(np.lib.stride_tricks.sliding_window_view(pad, 2 * h + 1), axis=1)

        series = [med(a) for a in series]
    lo_f, hi_f = series
    if through_m is not None:               # where there is a corridor, it holds the path (and the
        path = np.asarray(through_m, dtype=float)   # offset after each fix's step: a block ends there)
        after = np.r_[path[1:], path[-1:]]
        has = np.isfinite(lo_f) & np.isfinite(hi_f) & (hi_f >= lo_f)
        lo_f = np.where(has, np.minimum(lo_f, np.minimum(path, after)), lo_f)
        hi_f = np.where(has, np.maximum(hi_f, np.maximum(path, after)), hi_f)
    edges = list(range(0, n, block)) + [n]
    nb = len(edges) - 1
    bp = np.array([p[edges[k]:edges[k + 1]].sum() * dt_s for k in range(nb)])
    blo = np.array([lo_f[edges[k]:edges[k + 1]].min() for k in range(nb)])
    bhi = np.array([hi_f[edges[k]:edges[k + 1]].max() for k in range(nb)])
    ok = np.isfinite(blo) & np.isfinite(bhi) & (bhi >= blo)
    if not ok.any():
        return 0.0
    blo, bhi = np.where(ok, blo, -np.inf), np.where(ok, bhi, np.inf)   # no corridor there: no constraint
    P = np.cumsum(bp)                       # push integral at the end of each block (m)
    lo, hi = blo - P, bhi - P               # the corridor in z = s - P
    zmin, zmax = lo[ok].min(), hi[ok].max()
    if start_m is not None:
        zmin, zmax = min(zmin, float(start_m)), max(zmax, float(start_m))
    z = np.arange(np.floor(zmin / ds_m) - 1, np.ceil(zmax / ds_m) + 2) * ds_m
    k = np.arange(len(z)) * ds_m
    first = int(np.argmax(ok))
    if start_m is None:                     # free start anywhere in the first corridor
        V = np.where((z >= blo[first] - 0.5 * ds_m) & (z <= bhi[first] + 0.5 * ds_m), 0.0, np.inf)
    else:                                   # from the start offset (z = s before any push)
        V = np.abs(z - float(start_m))
        V = np.where(V <= 0.5 * ds_m, 0.0, np.inf)
        if not np.isfinite(V).any():
            V[int(np.argmin(np.abs(z - float(start_m))))] = 0.0
    for j in range(first, nb):
        V = np.minimum.accumulate(V - k) + k                 # thrust moves z at cost |dz|
        V = (np.minimum.accumulate((V + k)[::-1]) - k[::-1])[::-1]
        V = np.where((z >= lo[j] - 0.5 * ds_m) & (z <= hi[j] + 0.5 * ds_m), V, np.inf)   # in the corridor now
    return float(V.min()) / float(thrust_m_s)


def motor_time_bound(flow, tracks, *, thrust_m_s: float, period_s: float = 2.0,
                     geometry: ChannelGeometry | None = None, corridors: dict | None = None,
                     from_release: bool = False, margin_m: float = 0.0) -> dict:
    """The lateral-balance bound (:func:`corridor_bound_s`) for every drifter of ``tracks`` (a
    Simulation's tracks: true positions every ``period_s`` s, ``thrust`` m/s and ``heading``
    compass degrees as commanded at each fix and held to the next), over its fixes until it
    grounds or leaves the water.

    Everything comes from the drifter's own track, so that on that track the result is a true
    lower bound of its motor time (a certificate: ``tests/test_experiments.py`` checks it on a
    simulated run, ``tests/test_thresholds_bound.py`` on analytic tracks): the lateral
    coordinate σ is the sum of its steps along the local
    cross-channel normal n (:func:`channel_geometry`), the push across is what moved it besides
    the thrust (step·n − thrust·(sin h, cos h)·n·period: wind, current, disturbance alike), and
    the corridor's edges are placed in that same frame (the chord's middle moves across where
    the channel widens on one side, e.g. at the Georgiana's mouth: measured from the chord's
    middle the drifter would seem to move when it does not, which made the first form of this
    bound, built on the wind push alone, exceed 54 of 120 real drifter-runs' motor time, by up
    to 43 %). For another
    controller on the same day it is an estimate: its track meets a slightly different push.

    The corridor: bank to bank (any controller that keeps the drifter off the land), or
    ``corridors[drifter]`` = (lo, hi) per flow cell (:func:`mask_corridor`, e.g. of the drifter's
    policy's C: any ON-OFF thresholds, SPEC §6, switch the motors on in T_shore, outside C),
    always widened to hold the drifter's own positions. ``from_release``: start where the track
    starts, not anywhere across the channel. ``margin_m``: widen each corridor by this much on
    both sides (within the banks). Returns ``bound_s`` (sum over drifters), ``time_s`` (their
    time in the run: rows x period, as motor_on counts), ``fraction`` (bound_s / time_s),
    ``per_drifter`` (drifter -> (bound s, time s, push integral m, motor s)) and ``efficiency``:
    the mean share of the thrust, over the actuated fixes, that worked across the channel
    against the push (1 = straight across; NaN without actuation) — set by the bearing map, not
    by the thresholds."""
    g = geometry or channel_geometry(flow)
    ny, nx = flow.shape
    per, eff = {}, []
    for d, t in tracks.groupby("drifter", sort=True):
        x, y = t["x"].to_numpy(float), t["y"].to_numpy(float)
        thrust = t["thrust"].to_numpy(float) if "thrust" in t else np.zeros(len(t))
        heading = np.radians(np.nan_to_num(t["heading"].to_numpy(float))) if "heading" in t else np.zeros(len(t))
        afloat = ~np.cumsum(t["grounded"].to_numpy(bool)).astype(bool)
        ix = np.floor((x - flow.x0) / flow.dx).astype(int)
        iy = np.floor((y - flow.y0) / flow.dy).astype(int)
        ok = afloat & (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        ok[ok] = flow.water[iy[ok], ix[ok]]
        ok = np.cumprod(ok).astype(bool)        # up to the first fix off the water or the grid
        m = int(ok.sum())
        motor = float(np.sum(thrust[:m] > 0)) * period_s
        if m == 0:
            per[d] = (0.0, len(t) * period_s, 0.0, motor)
            continue
        jy, jx = iy[:m], ix[:m]
        ne, nn = g.normal_e[jy, jx], g.normal_n[jy, jx]
        th_n = thrust[:m] * (np.sin(heading[:m]) * ne + np.cos(heading[:m]) * nn)     # m/s across, + right
        step_n = np.zeros(m)
        step_n[:-1] = np.diff(x[:m]) * ne[:-1] + np.diff(y[:m]) * nn[:-1]
        push_n = step_n / period_s - np.where(np.arange(m) < m - 1, th_n, 0.0)      # all but the thrust
        sigma = np.r_[0.0, np.cumsum(step_n[:-1])]                                  # own lateral frame
        cx, cy = flow.x0 + (jx + 0.5) * flow.dx, flow.y0 + (jy + 0.5) * flow.dy
        off = 0.5 * (g.left_m[jy, jx] - g.right_m[jy, jx]) + (x[:m] - cx) * ne + (y[:m] - cy) * nn
        shift = sigma - off                     # chord-middle frame -> own frame, per fix
        w = g.width_m[jy, jx]
        if corridors is not None and d in corridors:
            clo, chi = corridors[d]
            lo = np.maximum(clo[jy, jx] - margin_m, -0.5 * w)
            hi = np.minimum(chi[jy, jx] + margin_m, 0.5 * w)
        else:
            lo, hi = -0.5 * w, 0.5 * w
        b = corridor_bound_s(push_n, lo + shift, hi + shift, period_s, thrust_m_s,
                             start_m=0.0 if from_release else None, through_m=sigma)
        per[d] = (b, len(t) * period_s, float(np.sum(push_n)) * period_s, motor)
        on = thrust[:m] > 0
        if on.any():
            against = -np.sign(np.sum(push_n)) * th_n[on] / thrust[:m][on]
            eff.append((float(np.sum(against)), int(on.sum())))
    bound = sum(v[0] for v in per.values())
    total = sum(v[1] for v in per.values())
    n_on = sum(e[1] for e in eff)
    return {"bound_s": bound, "time_s": total, "fraction": bound / total if total else 0.0, "per_drifter": per,
            "efficiency": sum(e[0] for e in eff) / n_on if n_on else float("nan")}


