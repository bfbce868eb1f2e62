"""Stationary MTTR: V solves s|∇V| − w·∇V = 1 (V = 0 on the target) directly, no time stepping.

Within a tide phase the flow w(x) is steady, so the minimum time to reach (SPEC §3) is the
viscosity solution of the stationary HJB above; the level-set solver (tasks/solve/levelset.py)
reaches the same V through hundreds of time steps of φ(x, t). Here V comes from its discrete
dynamic-programming equation, solved once:

    V(x) = min over the 8 triangles (x, x + e₁, x + e₂) of the grid's 8-neighbourhood and over
           λ ∈ [0, 1] of  τ(x_λ − x) + λ V(x + e₁) + (1 − λ) V(x + e₂),   x_λ = x + λ e₁ + (1 − λ) e₂

with τ(d) the least time to move by d under dx/dt = w(x) + a, |a| ≤ s (least t > 0 with
|d − w t| = s t, +inf where no such t: the underactuated cone). This is the semi-Lagrangian,
first-order, monotone discretisation of the control problem (Falcone; Sethian–Vladimirsky's
ordered upwind methods use the same local update). The minimum over λ is a convex problem
(τ is the gauge of the convex set hull({0} ∪ disk(w, s))), so it is either an end point
(one neighbour, ``_edge_time``) or the stationary point, where the simplex gradient p of V
satisfies s|p| − w·p = 1 and the characteristic velocity w − s p/|p| points into the triangle
(``_triangle``, a quadratic in V(x)).

Why this scheme and not Lax–Friedrichs fast sweeping: the monotone upwind update needs no
artificial dissipation, so it converges in one ordered pass (below) instead of O(1/h) LF
sweeps; +inf is an ordinary value (an unreachable neighbour drops out of the minimum), where
LF sweeping has to cap V and then mixes the cap into reachable cells through its
dissipation; the avoid set is exact (a cell of
the avoid set is never a vertex, and every triangle lies inside its three vertices' squares,
so no characteristic crosses land); and the anisotropy (the characteristic leaves the
gradient direction by up to 90° and beyond) is handled by the causality test of each triangle
rather than by a sweep order.

The solve order: a Dijkstra-like label-correcting loop (an indexed binary heap keyed by V).
The cell of smallest tentative V is taken off the heap and the triangles of its neighbours
that contain it are re-evaluated; a neighbour whose V decreases goes (back) on the heap. With
strong anisotropy the update is not causal in V (a triangle may take a vertex of larger V), so
a cell can come back; every re-evaluation happens with the latest values, so when the heap
is empty every cell satisfies its update with the final values of its neighbours: the fixed
point, the same that Gauss–Seidel sweeping converges to, at about one to two visits a cell.
Where the cone is narrow the update is far from causal and a drop cascades through every
cell downstream of it again and again (junction 2 m, west/ebb4: 145.9 s of the day's 279.7 s),
so a cell goes on the heap at most :data:`MAX_PUSHES` times and later drops are finished by
Gauss–Seidel sweeps in the four diagonal orders (``_v_sweeps``), which carry V along the flow
in one pass: the same fixed point, to the loop's tolerance.

The target's boundary runs along cell faces (SPEC §3): a target cell is never a vertex (its
centre is not the set's boundary). Instead a cell with a target cell among its 8 neighbours
starts from the exact time to reach the target squares near it (within :func:`ring_reach`
cells: a drifter carried along a bank touches it only after drifting some cells) for the flow
at its own centre (``_hit_square``: the first t with dist(x + w t, square) ≤ s t, a convex
function of t), where the straight path to the hit point crosses no square of the avoid set;
the stencil may lower it. So the first ring is exact for a locally uniform flow and no
half-cell shift enters V.

A mask rasterised from a smooth set (a disk's centres) is the SPEC's staircase, not the set:
its corners stick out by up to ~0.7 h, and the exact staircase's V is up to that far off the
set's (the disk of benchmarks/solve.py at 401²: 0.310 s). ``boundary="subcell"``
(:func:`subcell_ring`) reads the mask as samples instead: the first ring from the ½-level of
the mask blurred over SUBCELL_SIGMA_CELLS cells (the staircase's steps averaged along the
boundary, curvature-corrected), at the speed the flow and the push give along its normal,
and no target vertex; an option (SPEC §3 makes the squares the target), off in the tiled path.

The underactuated case |w| > s: V jumps from finite to +inf across the boundary of the
reachable set R, and a triangle with one vertex outside R has nothing to interpolate; dropping
it (as above) makes the computed R shrink by about a cell per cell travelled along its edge.
So R comes first, from ψ (:func:`reachability`, continuous, solved by sweeping), and a
triangle with one vertex outside R uses the part of its far edge inside R (ψ interpolated
≤ 0), V extended linearly past the inside vertex (``_tri_eval``, ``_rim``).

A narrow cone not along a grid direction (V_center at the junction's ebb: ±6°): every triangle
in it interpolates between a vertex nearer the target and one farther out, so the stencil's
domain of dependence spreads sideways like a random walk until it meets the cells beside the
avoid set, which no triangle leaves (a land vertex); ψ > 0 on a band beside the banks, and V,
which needs both vertices of a triangle, stayed inf on whole channels (west/ebb6 at 2 m: 36.9 %
of the water against the level set's 83.1 %). So straight paths of up to :data:`RAY_CELLS`
cells to a lattice point (no interpolation; exact in a uniform flow, clear of the avoid
squares) are candidates of ψ, and — in a second pass, for the cells of R the stencil left
without a value only (``rays``) — of V: west/ebb6 79.3 %.

Accuracy and state (measured, tests/test_solve_sweep.py; docs/benchmarks.md):
- first order in h where V is smooth, like any monotone scheme;
- on mask targets whose squares are the exact set (a square) its error is below the level
  set's; on a disk mask it solves the staircase exactly, whose corners stick out of the circle,
  and its error against the circle is 3× the level set's (which smooths the corners); against
  the staircase (SPEC §3's target; benchmarks/solve.py ``exact_squares``) 0.062 s max at 401²
  where the level set is 0.23 s off it; with ``boundary="subcell"`` 0.125 s max against the
  circle, the level set 0.200 (tests/test_solve_sweep_subcell.py at 101²: 0.22 against 0.75);
- underactuated disk: the reachable set as exact as the level set's, mean V error 6.3× the
  level set's (the rim extension; 4.6× while the extension past a target cell was constant,
  which the straight bank below could not keep);
- straight banks under a flow 5× the push (benchmarks/sweep_accuracy.py ``analytic``, U = 0.5,
  s = 0.1 m/s, h = 10, 5, 2.5 m): exact along the bank, toward it and away from it, like the
  level set (before 2026-12-24 the extension past a target cell was constant, V up to 55 %
  low beside a rim, and the first ring missed a bank with flow away from it); a bank's end:
  exact where finite, but R shrinks along the cone from the corner (14-20 % of the judged
  cells, ψ's interpolation of the signed distance's kink), where the level set reaches
  all but 1-2 %; a bank's start (the corner's fan): first order, 2-2.8× the level set's
  error; a staircase bank at 30°: 0.4× the level set's mean error; a channel at 12° (its
  middle a ridge of V): 1.6 / 0.95 / 0.6× under a uniform flow, 1.6 / 1.5 / 2.6× under a
  sheared one (h = 10 / 5 / 2.5 m);
- the stylised region and the junction: the reachable sets agree to within 0.4 % of the
  cells, all on the level set's own boundary of the set or near the horizon; V differs from
  the level set's by 0.1–3 % (median) and 5–22 % (95th percentile) — not yet within the bar
  tests/test_solve_sweep.py sets for a default (a strict xfail), so it is offered beside the
  level-set solver and is a default nowhere;
- narrow cones (junction 2 m, V_center, 24 policies; benchmarks.md "The sweep's narrow
  cones"): with the straight paths (RAY_CELLS) the reachable set is within 0-3.2 points of the
  level set's (before: west/ebb6 36.9 % against 83.1 %, now 79.3 %), mostly the smaller; a
  lane along a ±6° cone at 20° to the grid (tests/test_solve_sweep.py): 4 of 1066 judged
  cells missed (82 before), the level set none;
- the grid's edge is a wall (a path may not leave the grid), where the level set
  extrapolates past it;
- both loops stop at a tolerance, not at rounding (:data:`V_RTOL`, :data:`PSI_TOL_CELLS`):
  where characteristics circle, a fixed point at rounding is approached without end; and
  where |w| < s everywhere the heap stops a few Lipschitz steps past the horizon
  (:data:`STOP_CELLS`), so a short horizon costs only the cells it reaches;
- junction 5 m, the 12-phase day (2026-12-24): V_center within 1.6–3.1 s (median) of the
  level set, V_shore 6.6–15 s. Who is right (benchmarks/sweep_accuracy.py ``junction``, V_shore
  of p07 west and p01 east, the same masks and flow refined to 2.5 and 1.25 m): both converge
  at first order to the same limit, and at 5 m each is 5–8 s (median) from it: the sweep
  low by 3.5–5 s on average (its worst 5 % on the ridges of V, where interpolation across the
  kink undershoots: p95 28–31 s), the level set high by 6–6.5 s (p95 22–24 s); their 12–13 s
  disagreement is the two errors added. Within the level set's own error by the median, not
  by the p95 (1.3×). V_center (same phases): the sweep 1.05 s median, p95 3.9–4.5 s from the
  limit, the level set 2.2–2.4 s, 4.7–7.1 s: within it by both. A default nowhere yet (one
  ``policy.method`` for both maps; the stylised agreement bar, a strict xfail, not met).
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit
from scipy.ndimage import binary_dilation, gaussian_filter
from scipy.special import ndtri

from tasks.solve.signed_distance import signed_distance

INF = np.inf

# neighbour offsets (row = y, column = x): 4 axis neighbours then 4 diagonals
_DI = np.array([0, 1, 0, -1, 1, 1, -1, -1], dtype=np.int64)
_DJ = np.array([1, 0, -1, 0, 1, -1, 1, -1], dtype=np.int64)


@njit(cache=True, nogil=True, inline="always")
def _edge_time(ex, ey, u, v, s2):
    """Least t > 0 with |d − w t| = s t for the displacement d = (ex, ey) m, w = (u, v) m/s,
    s2 = s² (m²/s²); inf where d lies outside the cone the flow allows (|w| ≥ s). From
    (|w|² − s²) t² − 2 (d·w) t + |d|² = 0, in the cancellation-free form |d|² / (d·w + √D)."""
    dw = ex * u + ey * v
    d2 = ex * ex + ey * ey
    disc = dw * dw - (u * u + v * v - s2) * d2
    if disc < 0.0:
        return INF
    den = dw + np.sqrt(disc)
    if den <= 0.0:
        return INF
    return d2 / den


@njit(cache=True, nogil=True, inline="always")
def _triangle(V1, V2, ua, ub, ha, hb, sa, sb, s, s2):
    """(V(x), λ) from the triangle whose vertex 1 is the axis neighbour x + sa·ha·ê_a (value
    V1, s) and vertex 2 the diagonal one x + sa·ha·ê_a + sb·hb·ê_b (value V2, s), in the frame
    (a, b) of the two grid axes: ua, ub m/s flow along them, ha, hb m spacings, sa, sb = ±1.
    λ is the weight of vertex 1 at the point x_λ the characteristic from x reaches. (inf, −1)
    when the stationary point is not inside the triangle (the edges cover that case).

    With V(x) = V1 + δ the simplex gradient is p = (−sa·δ/ha, sb·(V2 − V1)/hb); s|p| = 1 + w·p
    squared is a quadratic in δ; a root counts when 1 + w·p > 0 and the characteristic
    velocity f = w − s p/|p| lies in the cone of the two edges (f = α e₁ + β e₂, α, β ≥ 0)."""
    c = sa / ha
    P = sb * (V2 - V1) / hb
    K = 1.0 + ub * P
    A = c * c * (s2 - ua * ua)
    B = 2.0 * K * ua * c
    C = s2 * P * P - K * K
    best = INF
    lam = -1.0
    if abs(A) < 1e-14 * (c * c * s2):
        if B == 0.0:
            return INF, -1.0
        r1 = -C / B
        r2 = INF
    else:
        disc = B * B - 4.0 * A * C
        if disc < 0.0:
            return INF, -1.0
        sq = np.sqrt(disc)
        q = -0.5 * (B + sq) if B >= 0.0 else -0.5 * (B - sq)  # the stable pair of roots
        r1 = q / A
        r2 = C / q if q != 0.0 else INF
    for k in range(2):
        d = r1 if k == 0 else r2
        if not np.isfinite(d):
            continue
        rhs = K - ua * c * d  # = s|p|
        if rhs <= 0.0:
            continue
        pa = -c * d
        fa = ua - s2 * pa / rhs
        fb = ub - s2 * P / rhs
        beta = sb * fb / hb
        alpha = sa * fa / ha - beta
        if beta < 0.0 or alpha < 0.0 or alpha + beta <= 0.0:
            continue
        val = V1 + d
        if val < best:
            best = val
            lam = alpha / (alpha + beta)
    return best, lam


@njit(cache=True, nogil=True, inline="always")
def _segment_time(lam, ua, ub, ha, hb, sa, sb, s2):
    """τ (s) of the displacement to λ·e₁ + (1 − λ)·e₂ of the triangle of :func:`_triangle`."""
    return _edge_time(sa * ha, sb * hb * (1.0 - lam), ua, ub, s2)


@njit(cache=True, nogil=True, inline="always")
def _rim(V1, V2, lam_lo, lam_hi, ua, ub, ha, hb, sa, sb, s, s2):
    """min over λ ∈ [lam_lo, lam_hi] of τ(x_λ − x) + λ·V1 + (1 − λ)·V2 (s), the triangle of
    :func:`_triangle` restricted to the part of its far edge inside the reachable set; convex
    in λ, so the stationary point when it lies inside, else an end."""
    best = INF
    for lam in (lam_lo, lam_hi):
        t = _segment_time(lam, ua, ub, ha, hb, sa, sb, s2)
        if t < INF:
            c = t + lam * V1 + (1.0 - lam) * V2
            if c < best:
                best = c
    val, lam = _triangle(V1, V2, ua, ub, ha, hb, sa, sb, s, s2)
    if val < best and lam_lo < lam < lam_hi:
        best = val
    return _cone_ends(best, V1, V2, lam_lo, lam_hi, ua, ub, ha, hb, sa, sb, s2)


@njit(cache=True, nogil=True)  # not inlined: at its 8 call sites that multiplies the compile time
def _cone_ends(best, V1, V2, lam_lo, lam_hi, ua, ub, ha, hb, sa, sb, s2):
    """min(best, the values at the ends of the flow's cone inside λ ∈ [lam_lo, lam_hi]). With
    |w| > s only the directions in the cone are open, so the open part of the far edge may
    be an interior interval; the convex minimum over it is the stationary point or an END of
    it (aim as close to the lower vertex as the flow allows), which no vertex covers (junction
    5 m, V_shore: cells whose flow passes a bank corner at 8° had no finite candidate)."""
    if ua * ua + ub * ub <= s2:
        return best
    lo, hi = _mu_range(ua, ub, ha, hb, sa, sb, s2)
    if lo > hi:
        return best
    eps = 1e-9 * (hi - lo)  # just inside: τ's discriminant is 0 on the cone's edge
    for k in range(2):
        lam = 1.0 - hi + eps if k == 0 else 1.0 - lo - eps
        if lam_lo <= lam <= lam_hi:
            t = _segment_time(lam, ua, ub, ha, hb, sa, sb, s2)
            if t < INF:
                c = t + lam * V1 + (1.0 - lam) * V2
                if c < best:
                    best = c
    return best


@njit(cache=True, nogil=True, inline="always")
def _mu_range(ua, ub, ha, hb, sa, sb, s2):
    """(lo, hi): the weights μ ∈ [0, 1] of the diagonal vertex for which the direction
    d(μ) = (sa·ha, sb·hb·μ) (frame of :func:`_triangle`) is one the drifter can move in:
    within asin(s/|w|) of the flow when |w| > s, every direction otherwise. lo > hi: none.
    The cone test d·w ≥ 0, (d·w)² ≥ (|w|² − s²)|d|² is quadratic in μ; the feasible set is an
    interval (a convex cone cut by a segment) whose ends are among 0, 1 and the roots."""
    w2 = ua * ua + ub * ub
    if w2 <= s2:
        return 0.0, 1.0
    k = w2 - s2
    A = ha * sa * ua  # d·w = A + Bm·μ
    Bm = hb * sb * ub
    qa = Bm * Bm - k * hb * hb
    qb = 2.0 * A * Bm
    qc = A * A - k * ha * ha
    lo = 2.0
    hi = -1.0
    for m in (0.0, 1.0):
        dw = A + Bm * m
        if dw >= 0.0 and qa * m * m + qb * m + qc >= 0.0:
            lo = min(lo, m)
            hi = max(hi, m)
    r1 = INF
    r2 = INF
    if abs(qa) > 1e-300:
        disc = qb * qb - 4.0 * qa * qc
        if disc >= 0.0:
            sq = np.sqrt(disc)
            r1 = (-qb - sq) / (2.0 * qa)
            r2 = (-qb + sq) / (2.0 * qa)
    elif qb != 0.0:
        r1 = -qc / qb
    for k2 in range(2):
        m = r1 if k2 == 0 else r2
        if 0.0 <= m <= 1.0 and A + Bm * m >= 0.0:
            lo = min(lo, m)
            hi = max(hi, m)
    if lo > hi:
        return 1.0, 0.0
    return lo, hi


@njit(cache=True, nogil=True)
def _box_distance(px, py, x0, x1, y0, y1):
    """(distance, nearest point x, y) from (px, py) to the box [x0, x1] × [y0, y1] (m)."""
    qx = min(max(px, x0), x1)
    qy = min(max(py, y0), y1)
    return np.hypot(px - qx, py - qy), qx, qy


@njit(cache=True, nogil=True)
def _hit_square(x0, x1, y0, y1, u, v, s):
    """(t, qx, qy): the first time t (s) at which a drifter starting at the origin under flow
    (u, v) m/s with control bound s m/s can be on the box [x0, x1] × [y0, y1] (m, origin
    outside), and the point q it reaches there (inf, 0, 0 if never). f(t) = dist(w t, box) − s t
    is convex (the distance to a convex set along a line is convex), f(0) > 0: Newton's method
    from t = 0 increases monotonically to the least root, and f' ≥ 0 at an iterate with
    f > 0 proves there is none."""
    t = 0.0
    scale = max(x1 - x0, y1 - y0)
    for _ in range(100):
        px = u * t
        py = v * t
        d, qx, qy = _box_distance(px, py, x0, x1, y0, y1)
        f = d - s * t
        if f <= 1e-13 * scale:
            return t, qx, qy
        slope = (u * (px - qx) + v * (py - qy)) / d - s
        if slope >= 0.0:
            return INF, 0.0, 0.0
        t_new = t - f / slope
        if t_new <= t:
            return t, qx, qy
        t = t_new
    d, qx, qy = _box_distance(u * t, v * t, x0, x1, y0, y1)
    return t, qx, qy


@njit(cache=True, nogil=True)
def _segment_enters_box(qx, qy, x0, x1, y0, y1):
    """Whether the segment from the origin to (qx, qy) passes through the open box (slab test)."""
    lo, hi = 0.0, 1.0
    for k in range(2):
        d = qx if k == 0 else qy
        a = x0 if k == 0 else y0
        b = x1 if k == 0 else y1
        if d == 0.0:
            if not (a < 0.0 < b):
                return False
        else:
            ta = a / d
            tb = b / d
            if ta > tb:
                ta, tb = tb, ta
            lo = max(lo, ta)
            hi = min(hi, tb)
    return hi - lo > 1e-12


@njit(cache=True, nogil=True)
def _first_ring(V, target, avoid, u, v, s, dy, dx, reach_cells):
    """V of every cell outside target and avoid with a target cell among its 8 neighbours: the
    least hit time of the target squares within ``reach`` cells under the cell's own flow,
    over straight paths that cross no avoid square (SPEC §3: the set's boundary is on faces).
    ``reach_cells`` (int ``[iy, ix]``, :func:`ring_reach`) > 1 where |w| > s: a drifter beside
    a bank it is carried along touches the bank only after drifting ½·h·cot(asin(s/|w|)) along
    it, which can be several cells; a target cell is no vertex of the stencil, so nothing else
    would give those cells a value."""
    ny, nx = V.shape
    for iy in range(ny):
        for ix in range(nx):
            if target[iy, ix] or avoid[iy, ix]:
                continue
            ring = False
            for k in range(8):
                jy = iy + _DI[k]
                jx = ix + _DJ[k]
                if 0 <= jy < ny and 0 <= jx < nx and target[jy, jx]:
                    ring = True
                    break
            if not ring:
                continue
            best = INF
            reach = reach_cells[iy, ix]
            for jy in range(max(0, iy - reach), min(ny, iy + reach + 1)):
                for jx in range(max(0, ix - reach), min(nx, ix + reach + 1)):
                    if not target[jy, jx]:
                        continue
                    x0 = (jx - ix - 0.5) * dx
                    y0 = (jy - iy - 0.5) * dy
                    t, qx, qy = _hit_square(x0, x0 + dx, y0, y0 + dy, u[iy, ix], v[iy, ix], s)
                    if not t < best:
                        continue
                    clear = True
                    # the avoid squares the segment to (qx, qy) can pass: its bounding box of cells
                    my0 = iy + int(np.floor(min(0.0, qy) / dy + 0.5)) - 1
                    my1 = iy + int(np.floor(max(0.0, qy) / dy + 0.5)) + 1
                    mx0 = ix + int(np.floor(min(0.0, qx) / dx + 0.5)) - 1
                    mx1 = ix + int(np.floor(max(0.0, qx) / dx + 0.5)) + 1
                    for my in range(max(0, my0), min(ny, my1 + 1)):
                        for mx in range(max(0, mx0), min(nx, mx1 + 1)):
                            if not avoid[my, mx]:
                                continue
                            bx = (mx - ix - 0.5) * dx
                            by = (my - iy - 0.5) * dy
                            if _segment_enters_box(qx, qy, bx, bx + dx, by, by + dy):
                                clear = False
                                break
                        if not clear:
                            break
                    if clear:
                        best = t
            V[iy, ix] = best


# The blur (cells) of :func:`subcell_ring`: on the disk of benchmarks/solve.py (radius 10 m,
# uniform flow 0.54 m/s, s = 1 m/s) the max |V − exact| within 1 s at 401² and within 5.5 s at
# 101² was 0.212 / 0.488 s at 2 cells, 0.125 / 0.217 at 3, 0.063 s (401²) at 4, against the
# faces' 0.310 / 1.232 and the level set's 0.200 / 0.776 (very_high); a wider blur averages
# more of the staircase's steps but erases more of the mask's features narrower than ~4σ.
SUBCELL_SIGMA_CELLS = 3.0
BOUNDARIES = ("faces", "subcell")  # solve_stationary ``boundary``


def target_window(target, margin):
    """(row slice, column slice) of the target's bounding box grown by ``margin`` cells and
    clipped to the grid; None for an empty target. The first ring lies within one cell of the
    box, so its set-up need not visit the rest of the grid."""
    rows = np.flatnonzero(target.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(target.any(axis=0))
    ny, nx = target.shape
    return (slice(max(0, rows[0] - margin), min(ny, rows[-1] + margin + 1)),
            slice(max(0, cols[0] - margin), min(nx, cols[-1] + margin + 1)))


def subcell_ring(V, target, avoid, u, v, s, spacing, sigma_cells=SUBCELL_SIGMA_CELLS):
    """Overwrite V (s) of the first ring (cells outside ``target``/``avoid`` with a target
    cell among their 8 neighbours) with the time to reach a sub-cell estimate of the boundary
    that the mask's centres sample (:func:`solve_stationary` ``boundary="subcell"``).

    Why: a mask that samples a smooth set (a disk's centres) has squares whose corners stick
    out of the set by up to ~0.7 h, and near a grid axis a face up to h/2 beyond it; the face
    convention (SPEC §3, :func:`_first_ring`) solves that staircase exactly and V inherits its
    O(h) offset. Here the boundary is the ½-level of the mask blurred by a Gaussian of
    ``sigma_cells`` cells (σ m, over the larger spacing), which averages the staircase's steps
    along the boundary: across a straight edge the blur is Φ(−d/σ), so d = −σ·Φ⁻¹(χ) m, less
    the blur's shrink of a curved edge, σ²κ/2 (κ = div n, 1/m, n = −∇χ/|∇χ| the outward
    normal); V = d / (s − w·n), the time to the edge's half-plane at the cell's own flow
    (w m/s), as fast marching starts from a level set's sub-cell crossing.

    Kept at the face value (as given in ``V``): cells with an avoid cell among their 8
    neighbours (the half-plane path is not checked against the avoid set), cells where the
    flow leaves the half-plane faster than s (s ≤ w·n, an underactuated bank: the faces' ring
    searches along it, :func:`ring_reach`), and cells whose estimate is farther than the
    nearest target centre among their neighbours (the boundary lies between a cell's centre
    and that one's: a mask feature narrower than the blur, a one-cell bank). An estimate
    that passes the cell's own centre gives V = 0."""
    dy, dx = spacing
    # everything in a window around the target: the blur's support and the differences'
    # stencil past the ring (nearest-value padding there repeats the window's empty edge,
    # as the grid beyond it is)
    win = target_window(target, int(np.ceil(4.0 * sigma_cells)) + 3)
    if win is None:
        return
    tw, aw = target[win], avoid[win]
    ring = binary_dilation(tw, structure=np.ones((3, 3), bool)) & ~tw & ~aw  # an 8-neighbour of the target
    iy, ix = np.nonzero(ring)
    dmax = np.full(iy.shape, np.inf)  # distance (m) to the nearest target centre of the 8
    by_avoid = np.zeros(iy.shape, dtype=bool)  # an avoid cell among the 8
    tp, ap = np.pad(tw, 1), np.pad(aw, 1)
    for oy in (-1, 0, 1):
        for ox in (-1, 0, 1):
            hit = tp[iy + 1 + oy, ix + 1 + ox]
            dmax[hit] = np.minimum(dmax[hit], np.hypot(oy * dy, ox * dx))
            by_avoid |= ap[iy + 1 + oy, ix + 1 + ox]
    sig = sigma_cells * max(dx, dy)
    # χ and its central differences at the ring cells only (edge-padded at the grid's edge)
    chi = np.pad(gaussian_filter(tw.astype(np.float64), (sig / dy, sig / dx), mode="nearest"), 1,
                 mode="edge")
    py, px = iy + 1, ix + 1
    c = chi[py, px]
    cx = (chi[py, px + 1] - chi[py, px - 1]) / (2.0 * dx)
    cy = (chi[py + 1, px] - chi[py - 1, px]) / (2.0 * dy)
    cxx = (chi[py, px + 1] - 2.0 * c + chi[py, px - 1]) / (dx * dx)
    cyy = (chi[py + 1, px] - 2.0 * c + chi[py - 1, px]) / (dy * dy)
    cxy = (chi[py + 1, px + 1] - chi[py + 1, px - 1] - chi[py - 1, px + 1]
           + chi[py - 1, px - 1]) / (4.0 * dx * dy)
    g = np.hypot(cx, cy)
    uw, vw = u[win][iy, ix], v[win][iy, ix]
    with np.errstate(divide="ignore", invalid="ignore"):
        # κ = div n of n = −∇χ/|∇χ|, the level sets' curvature
        kappa = -(cxx * cy * cy - 2.0 * cx * cy * cxy + cyy * cx * cx) / (g * g * g)
        d = -sig * ndtri(np.clip(c, 1e-300, 1.0)) - 0.5 * sig * sig * kappa
        speed = s + (uw * cx + vw * cy) / g  # s − w·n
        t = np.maximum(d, 0.0) / speed
    ok = (g > 0) & (speed > 0) & np.isfinite(t) & (d <= dmax) & ~by_avoid
    V[win][iy[ok], ix[ok]] = t[ok]


def ring_reach(u, v, s, spacing, w_max=None) -> np.ndarray:
    """Cells (int ``[iy, ix]``) around each first-ring cell searched for target squares, from
    the cell's own flow (the flow the ring uses, so a window of the grid gets the same
    values): 1 when |w| ≤ s everywhere; else the most cells a drifter half a cell from a face
    drifts along it before it can touch it, + 1 (see :func:`_first_ring`), at most
    RING_REACH_MAX. Half a cell from a face normal to y it touches after t = ½·dy / (s − |v|)
    (the flow's part away from the face; where |v| ≥ s only the face the flow carries it
    toward, t = ½·dy / (s + |v|)) and has drifted |u|·t along x, and likewise for faces
    normal to x. The flow's part away from the bank counts: against 0.05 m/s of it a 0.1 m/s
    push needs twice the drift of a parallel flow (benchmarks/sweep_accuracy.py ``away``:
    ½·cot(asin(s/|w|)) cells missed the whole ring, and V_shore was inf everywhere). And
    where |w| > s at least the drift along a bank at any angle that the flow runs along,
    ½·cot(asin(s/|w|)) cells (``slanted_30deg``: without it 2 cells, not 4, and V a cell
    from the staircase up to 13 s high). Per cell, because one slow cross flow (|v| just
    below s) would otherwise set the search of the whole grid (junction 5 m: 16 cells
    everywhere, the ring's cost 3-10×). ``w_max`` (m/s): |w|max of the whole grid when u, v are
    a window of it (a tile's), which picks the branch as the whole grid does."""
    dy, dx = spacing
    au, av = np.abs(np.asarray(u, dtype=np.float64)), np.abs(np.asarray(v, dtype=np.float64))
    w2 = au * au + av * av
    w2max = (float(np.max(w2)) if au.size else 0.0) if w_max is None else float(w_max) ** 2
    if au.size == 0 or w2max <= s * s:
        return np.ones(au.shape, dtype=np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        ty = np.where(av < s, 0.5 * dy / (s - av), 0.5 * dy / (s + av))
        tx = np.where(au < s, 0.5 * dx / (s - au), 0.5 * dx / (s + au))
        cells = np.maximum(au * ty / dx, av * tx / dy)
        along = np.where(w2 > s * s, 0.5 * np.sqrt(np.maximum(w2 - s * s, 0.0)) / s, 0.0)
    cells = np.maximum(cells, along * max(dx, dy) / min(dx, dy))
    return np.minimum(RING_REACH_MAX, np.ceil(cells) + 1).astype(np.int64)


RING_REACH_MAX = 16


# Arrays in the hot loops: numba counts the references of an array passed to a helper — an
# atomic NRT_incref/NRT_decref pair per array per call, whether the helper is inlined by numba
# (``inline="always"``: its parameters become new variables) or called (its entry and exits),
# unless its reference pruning removes them, which it did not for the small helpers here. Those
# atomics were 1/3 of the samples of a V_center solve (perf, junction 2 m, west/ebb6; gdb on
# NRT_incref: _lower's 6 arrays per candidate, the old _val/_kind per triangle vertex,
# _ray_time's 3 per straight path tried). So the loops read the arrays themselves and call
# scalar helpers (_val_of, _ray_time, _lowers), and the heap's steps are written out where
# they are taken (the pop's steps down, _lower's steps up); the helpers that take arrays
# (_lower, _segment_clear, _update_from, _full_update) are called once per lowering or per
# neighbour, not per candidate or per step. The arithmetic and the order of the updates are
# as before: V is the same bit for bit (benchmarks/sweep_kernels.py, junction 2 m).
@njit(cache=True, nogil=True)
def _sift_down(heap, hkey, pos, i, size):
    """Move heap entry i down to its place. The heap holds each entry's key (V, s) beside its
    cell (``hkey``), so a comparison reads the heap's own, mostly cached, arrays, not V at a
    random cell; the keys equal V of the cells, so the order is V's, the same comparisons as on
    V. The same steps are written out in :func:`_heap_loop`'s pop (see "Arrays in the hot
    loops"), and the steps up in :func:`_lower`."""
    c = heap[i]
    key = hkey[i]
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        right = left + 1
        child = left
        if right < size and hkey[right] < hkey[left]:
            child = right
        ck = hkey[child]
        if ck >= key:
            break
        cc = heap[child]
        heap[i] = cc
        hkey[i] = ck
        pos[cc] = i
        i = child
    heap[i] = c
    hkey[i] = key
    pos[c] = i


# A lowering of V by less than V_RTOL·V does not requeue the cell. Where characteristics
# circle (an eddy at a junction, the drifter of V_shore whose 0.1 m/s push is far below the
# flow), the cells of the loop lower each other by geometrically shrinking steps; with a
# tolerance at rounding (1e-13) those steps never end and keep the heap at low V, starving
# the rest (junction 10 m, phase 7 of 12, west V_shore: 3846 free cells, > 2e7 pops, not
# finished; 1e-8: 381 pops a cell; 1e-6: 19.5, max |ΔV| 1.6e-3 s; 1e-5: 4.3, 0.019 s;
# 1e-4: 1.3, 0.12 s against 1e-8; docs/benchmarks.md). 1e-5 keeps that error 1–2 orders
# below the first-order scheme's own (≥ 0.3 s on the analytic cases).
V_RTOL = 1e-5
# Straight paths of up to RAY_CELLS cells (a lattice point, no interpolation) are candidates
# of ψ where |w| > s, and of V for the cells of R the stencil leaves without a value
# (solve_stationary ``rays``). Where the flow's cone is narrow (V_center at the junction's
# ebb: |w| 0.86 m/s against s 0.088 m/s, ±6°) and not along a grid direction, every triangle
# in it interpolates between a vertex nearer the target and one farther out, so the
# stencil's domain of dependence spreads sideways like a random walk; it reaches the cells
# beside the avoid set, which no triangle can leave (a land vertex), and V stays inf on
# the whole channel (2 m, west/ebb6: 36.9 % of the water reached against the level set's
# 83.1 %), ψ > 0 on a band beside the banks. 6 cells: every cone of ±5° or wider holds a lattice
# direction (docs/benchmarks.md).
RAY_CELLS = 6
# A cell goes on the V heap at most MAX_PUSHES times; a later lowering is left to Gauss–Seidel
# sweeps (_v_sweeps). Where the update is not causal in V (the characteristic leaves the
# gradient by far: a narrow cone), the heap, ordered by V, re-pops a cell each time a cell it
# depends on drops, and those drops cascade (junction 2 m, west/ebb4, 145.9 s of the day's
# 279.7 s; stylised 10 m west V_shore 31013 pops -> 7138, max |ΔV| 0.012 s, the loop's
# tolerance); a sweep carries V along the flow in one pass.
MAX_PUSHES = 4
# Lipschitz steps past the horizon at which the heap stops where |w| < s. 4 until 2026-12-24;
# at 2, 1 and 0.5 the V within the horizon was the same bit for bit (the disk of
# benchmarks/solve.py at 401², horizon 1.5: 3610 pops against 5748; tests/test_solve_sweep.py
# test_heap_stops_past_the_horizon..., horizons 4 and 15 s, varying flow and an avoid set).
STOP_CELLS = 2.0
# A lowering of ψ by less than PSI_TOL_CELLS cells is not made. Around an eddy ψ creeps down by
# geometrically shrinking steps (the interpolation mixing the orbit's least value in), and
# at rounding (1e-12) that took 30234 sweeps (junction 5 m, p00 of 12, west V_center) and hit
# the 100000 cap (p01); at 1e-3 the worst phase takes 254 sweeps, and on the three worst
# phases V and its reachable set within the horizon are the same from 1e-6 to 1e-2 (the
# cells the creep adds lie beyond the horizon; docs/benchmarks.md).
PSI_TOL_CELLS = 1e-3
PSI_CAP_CELLS = 3.0  # ψ is clamped at this many cells (only ψ near 0 is used)
FREE, RIM, BLOCKED, TARGET = 0, 1, 2, 3  # V cell kinds: in R and solved / outside R / avoid / target


NO_CELL = -1.0  # _val_of a cell that will never have a value (outside the grid, R, avoid)
ON_TARGET = -2.0  # _val_of a target cell


@njit(cache=True, nogil=True, inline="always")
def _val_of(k, Vc):
    """V of a cell inside R (``Vc``, inf while it has none yet) from its kind ``k``, ON_TARGET
    for a target cell, NO_CELL for any other (a cell outside the grid: NO_CELL, by the caller).
    Scalars, not the arrays: see "Arrays in the hot loops" above _sift_down."""
    if k == TARGET:
        return ON_TARGET
    if k != FREE:
        return NO_CELL
    return Vc


@njit(cache=True, nogil=True, inline="always")
def _extend(Vin, b):
    """V extended linearly one cell past a vertex of value Vin (s) away from the cell beyond it
    (:func:`_val_of` ``b``): 2·Vin − b; past a target cell, whose face (V = 0) lies half a cell
    from the vertex, V(beyond) = −Vin, so 3·Vin (exact for V linear across the bank: a constant
    Vin there made V_shore beside a rim up to 55 % low, benchmarks/sweep_accuracy.py); constant
    where the beyond cell will never have a value."""
    if b == ON_TARGET:
        return 3.0 * Vin
    if b == NO_CELL:
        return Vin
    return 2.0 * Vin - b


@njit(cache=True, nogil=True, inline="always")
def _tri_eval(V1, k1, p1, V2, k2, p2, b1, b2, ua, ub, ha, hb, sa, sb, s, s2):
    """V(x) from one triangle (frame of :func:`_triangle`) whose vertices have values V1, V2
    (s), kinds k1, k2 and reachability ψ1, ψ2 (m); b1, b2: V of the cells beyond vertex 1 and
    beyond vertex 2 on the line of the far edge (inf: none). Both inside R with values: the
    triangle update. One vertex outside R (RIM): V has no value there, so V is extended
    linearly from the inside vertex and the one beyond it — constant where that cell will
    never have a value (target, avoid, outside R or the grid), and not at all while it has
    none yet (a constant extension underestimates V where V rises toward the rim, and that
    spreads inward, so it is kept to the cells that have no other) — and
    only the part of the far edge inside R counts, where ψ interpolated linearly is ≤ 0
    (:func:`_rim`). A target vertex: the half of the far edge outside its square (below). A
    vertex on the avoid set, or inside R without a value yet: inf."""
    if k1 == BLOCKED or k2 == BLOCKED:
        return INF
    # a target vertex: the target's boundary is its square's face, which cuts the far edge
    # at its midpoint (V = 0 there); V is linear from the free vertex to it (the extension
    # of V1 or V2 to −V at the target vertex) and only that half counts: the half inside the
    # square is the first ring's (_first_ring, which hits the squares themselves)
    if k1 == TARGET and k2 == FREE and V2 < INF:
        return _rim(-V2, V2, 0.0, 0.5, ua, ub, ha, hb, sa, sb, s, s2)
    if k2 == TARGET and k1 == FREE and V1 < INF:
        return _rim(V1, -V1, 0.5, 1.0, ua, ub, ha, hb, sa, sb, s, s2)
    if k1 == TARGET or k2 == TARGET:
        return INF
    if V1 < INF and V2 < INF:
        best = _triangle(V1, V2, ua, ub, ha, hb, sa, sb, s, s2)[0]
        return _cone_ends(best, V1, V2, 0.0, 1.0, ua, ub, ha, hb, sa, sb, s2)
    if k1 == RIM and k2 == FREE and V2 < INF and b2 < INF:
        q = min(p2, 0.0)
        V1e = _extend(V2, b2)
        return _rim(V1e, V2, 0.0, q / (q - p1), ua, ub, ha, hb, sa, sb, s, s2)
    if k2 == RIM and k1 == FREE and V1 < INF and b1 < INF:
        q = min(p1, 0.0)
        V2e = _extend(V1, b1)
        return _rim(V1, V2e, 1.0 - q / (q - p2), 1.0, ua, ub, ha, hb, sa, sb, s, s2)
    return INF


@njit(cache=True, nogil=True)
def _update_from(V, kind, psi, u, v, s, dy, dx, yy, yx, k, Vx):
    """Least V of cell (yy, yx) over the edge and the two triangles that contain its neighbour
    x = (yy, yx) + (_DI[k], _DJ[k]), of value Vx (s). The arrays are read here, not in helpers
    (see "Arrays in the hot loops" above _sift_down)."""
    ny, nx = V.shape
    s2 = s * s
    di = _DI[k]
    dj = _DJ[k]
    uu = u[yy, yx]
    vv = v[yy, yx]
    best = Vx + _edge_time(dj * dx, di * dy, uu, vv, s2)
    for t in range(2):
        # the triangle (cell, x1 its axis vertex, x2 its diagonal one; x is one of them) in its
        # frame (a along the axis to x1, b across); b1, b2: the cells beyond x1 and x2 on the
        # far edge's line
        if di == 0:  # x is the axis neighbour along x; the diagonals beside it
            sb = 2 * t - 1
            iy1, ix1, iy2, ix2 = yy, yx + dj, yy + sb, yx + dj
            ib1, jb1, ib2, jb2 = yy - sb, yx + dj, yy + 2 * sb, yx + dj
            ua, ub, ha, hb, sa = uu, vv, dx, dy, dj
        elif dj == 0:  # axis neighbour along y
            sb = 2 * t - 1
            iy1, ix1, iy2, ix2 = yy + di, yx, yy + di, yx + sb
            ib1, jb1, ib2, jb2 = yy + di, yx - sb, yy + di, yx + 2 * sb
            ua, ub, ha, hb, sa = vv, uu, dy, dx, di
        elif t == 0:  # x is a diagonal: the triangle with the x-axis neighbour
            sb = di
            iy1, ix1, iy2, ix2 = yy, yx + dj, yy + di, yx + dj
            ib1, jb1, ib2, jb2 = yy - di, yx + dj, yy + 2 * di, yx + dj
            ua, ub, ha, hb, sa = uu, vv, dx, dy, dj
        else:  # and with the y-axis neighbour
            sb = dj
            iy1, ix1, iy2, ix2 = yy + di, yx, yy + di, yx + dj
            ib1, jb1, ib2, jb2 = yy + di, yx - dj, yy + di, yx + 2 * dj
            ua, ub, ha, hb, sa = vv, uu, dy, dx, di
        k1 = kind[iy1, ix1] if 0 <= iy1 < ny and 0 <= ix1 < nx else BLOCKED
        k2 = kind[iy2, ix2] if 0 <= iy2 < ny and 0 <= ix2 < nx else BLOCKED
        if k1 == BLOCKED or k2 == BLOCKED:
            continue
        b1 = _val_of(kind[ib1, jb1], V[ib1, jb1]) if 0 <= ib1 < ny and 0 <= jb1 < nx else NO_CELL
        b2 = _val_of(kind[ib2, jb2], V[ib2, jb2]) if 0 <= ib2 < ny and 0 <= jb2 < nx else NO_CELL
        c = _tri_eval(V[iy1, ix1], k1, psi[iy1, ix1], V[iy2, ix2], k2, psi[iy2, ix2], b1, b2,
                      ua, ub, ha, hb, sa, sb, s, s2)
        if c < best:
            best = c
    return best


@njit(cache=True, nogil=True)
def _full_update(V, kind, psi, u, v, s, dy, dx, yy, yx):
    """Least V of cell (yy, yx) over all its triangles and edges with the current values: the
    minimum of :func:`_update_from` over its 8 neighbours that have a value, with each of the 8
    triangles evaluated once (there, one holding two such neighbours comes twice, with the same
    arguments) — the same candidates, so the same minimum, at half the triangles."""
    ny, nx = V.shape
    s2 = s * s
    uu = u[yy, yx]
    vv = v[yy, yx]
    best = INF
    for k in range(8):  # the edges
        jy = yy + _DI[k]
        jx = yx + _DJ[k]
        if 0 <= jy < ny and 0 <= jx < nx and kind[jy, jx] == FREE and V[jy, jx] < INF:
            c = V[jy, jx] + _edge_time(_DJ[k] * dx, _DI[k] * dy, uu, vv, s2)
            if c < best:
                best = c
    for t in range(8):  # the triangles, in the frames of _update_from
        sa = 1 if t & 1 else -1
        sb = 1 if t & 2 else -1
        if t < 4:  # axis vertex (yy, yx + sa) along x, diagonal (yy + sb, yx + sa)
            iy1, ix1, iy2, ix2 = yy, yx + sa, yy + sb, yx + sa
            ib1, jb1, ib2, jb2 = yy - sb, yx + sa, yy + 2 * sb, yx + sa
            ua, ub, ha, hb = uu, vv, dx, dy
        else:  # axis vertex (yy + sa, yx) along y, diagonal (yy + sa, yx + sb)
            iy1, ix1, iy2, ix2 = yy + sa, yx, yy + sa, yx + sb
            ib1, jb1, ib2, jb2 = yy + sa, yx - sb, yy + sa, yx + 2 * sb
            ua, ub, ha, hb = vv, uu, dy, dx
        k1 = kind[iy1, ix1] if 0 <= iy1 < ny and 0 <= ix1 < nx else BLOCKED
        k2 = kind[iy2, ix2] if 0 <= iy2 < ny and 0 <= ix2 < nx else BLOCKED
        if k1 == BLOCKED or k2 == BLOCKED:
            continue
        V1 = V[iy1, ix1]
        V2 = V[iy2, ix2]
        if not (k1 == FREE and V1 < INF or k2 == FREE and V2 < INF):
            continue
        b1 = _val_of(kind[ib1, jb1], V[ib1, jb1]) if 0 <= ib1 < ny and 0 <= jb1 < nx else NO_CELL
        b2 = _val_of(kind[ib2, jb2], V[ib2, jb2]) if 0 <= ib2 < ny and 0 <= jb2 < nx else NO_CELL
        c = _tri_eval(V1, k1, psi[iy1, ix1], V2, k2, psi[iy2, ix2], b1, b2, ua, ub, ha, hb, sa, sb,
                      s, s2)
        if c < best:
            best = c
    return best


@njit(cache=True, nogil=True, inline="always")
def _lerp(p1, p2, mu):
    """(1 − μ)·p1 + μ·p2, exact at the ends (an inf at the other end does not leak in)."""
    if mu <= 0.0:
        return p1
    if mu >= 1.0:
        return p2
    if p1 == INF or p2 == INF:
        return INF
    return p1 + mu * (p2 - p1)


@njit(cache=True, nogil=True, inline="always")
def _psi_tri(p1, ok1, p2, ok2, ua, ub, ha, hb, sa, sb, s2):
    """Least ψ (m) on the part of a triangle's far edge the drifter can head for (ψ linear
    along the edge: an end of the feasible range, :func:`_mu_range`); a vertex that is not
    usable (avoid set, outside the grid) leaves only the other vertex itself."""
    if not (ok1 or ok2):
        return INF
    lo, hi = _mu_range(ua, ub, ha, hb, sa, sb, s2)
    if lo > hi:
        return INF
    if ok1 and ok2:
        return min(_lerp(p1, p2, lo), _lerp(p1, p2, hi))
    if ok1 and lo == 0.0:
        return p1
    if ok2 and hi == 1.0:
        return p2
    return INF


@njit(cache=True, nogil=True)
def _psi_update(psi, usable, u, v, s2, dy, dx, iy, ix):
    """Least ψ of cell (iy, ix) over its 8 triangles with the current ψ of its neighbours."""
    ny, nx = psi.shape
    uu = u[iy, ix]
    vv = v[iy, ix]
    best = INF
    for sa in (-1, 1):
        for sb in (-1, 1):
            # axis neighbour along x, diagonal beside it
            jx = ix + sa
            jy = iy + sb
            okx = 0 <= jx < nx
            ok1 = okx and usable[iy, jx]
            ok2 = okx and 0 <= jy < ny and usable[jy, jx]
            c = _psi_tri(psi[iy, jx] if ok1 else INF, ok1, psi[jy, jx] if ok2 else INF, ok2,
                         uu, vv, dx, dy, sa, sb, s2)
            if c < best:
                best = c
            # axis neighbour along y, diagonal beside it
            jy = iy + sa
            jx = ix + sb
            oky = 0 <= jy < ny
            ok1 = oky and usable[jy, ix]
            ok2 = oky and 0 <= jx < nx and usable[jy, jx]
            c = _psi_tri(psi[jy, ix] if ok1 else INF, ok1, psi[jy, jx] if ok2 else INF, ok2,
                         vv, uu, dy, dx, sa, sb, s2)
            if c < best:
                best = c
    return best


@njit(cache=True, nogil=True, inline="always")
def _sweep_cell(sweep, a, b, ny, nx):
    """Cell ``[iy, ix]`` visited at loop position (a, b) of Gauss–Seidel sweep number ``sweep``:
    the four diagonal orders in turn (rows up then down, each with columns left-right then
    right-left), as _psi_sweeps and _v_sweeps both sweep."""
    order = sweep % 4
    iy = a if order < 2 else ny - 1 - a
    ix = b if order % 2 == 0 else nx - 1 - b
    return iy, ix


@njit(cache=True, nogil=True, inline="always")
def _mark_dependents(live, free, u, v, s2, dy, dx, iy, ix, rays):
    """Mark live the free cells whose ψ update reads cell (iy, ix): its 3 × 3 block and, with
    ``rays`` > 0, of the cells farther out only those whose straight path to it their update
    tries (the flow's cone, :func:`_psi_sweeps`' own test). A cell is revisited only when an
    input of its update changed, so the sweeps and ψ are those of marking all (2·rays + 1)²
    cells, at a fraction of the updates."""
    ny, nx = live.shape
    for jy in range(max(0, iy - 1), min(ny, iy + 2)):
        for jx in range(max(0, ix - 1), min(nx, ix + 2)):
            if free[jy, jx]:
                live[jy, jx] = True
    if rays > 0:
        for oy in range(-rays, rays + 1):
            jy = iy - oy
            if jy < 0 or jy >= ny:
                continue
            for ox in range(-rays, rays + 1):
                jx = ix - ox
                if -1 <= oy <= 1 and -1 <= ox <= 1 or jx < 0 or jx >= nx \
                        or not free[jy, jx] or live[jy, jx]:
                    continue
                uj = u[jy, jx]
                vj = v[jy, jx]
                if uj * uj + vj * vj > s2 and _edge_time(ox * dx, oy * dy, uj, vj, s2) < INF:
                    live[jy, jx] = True


@njit(cache=True, nogil=True)
def _psi_seed_live(seed, free, u, v, s, dy, dx, rays):
    """The cells live at the start of :func:`_psi_sweeps` from a fixed point whose ψ then
    dropped at the cells of ``seed`` (bool ``[iy, ix]``): their dependents, as the loop marks
    a cell's when it lowers it."""
    ny, nx = free.shape
    live = np.zeros((ny, nx), dtype=np.bool_)
    s2 = s * s
    for iy in range(ny):
        for ix in range(nx):
            if seed[iy, ix]:
                _mark_dependents(live, free, u, v, s2, dy, dx, iy, ix, rays)
    return live


@njit(cache=True, nogil=True)
def _psi_sweeps(psi, usable, free, live, u, v, s, dy, dx, max_sweeps, tol, rays=0):
    """Gauss–Seidel sweeps of ψ in the four diagonal orders, with locking (a cell is revisited
    only after a neighbour changed), until a sweep changes nothing. ψ is constant along a
    characteristic, so no order by value suits it (a heap keyed by ψ revisits cells
    exponentially often); a sweep carries ψ along every characteristic whose direction stays in
    its quadrant. A lowering by less than ``tol`` (m) is not made (see :data:`PSI_TOL_CELLS`).
    ``live`` (bool ``[iy, ix]``, changed in place): the cells to visit first — every free cell,
    or :func:`_psi_seed_live`'s. Returns (sweeps, cell updates)."""
    ny, nx = psi.shape
    s2 = s * s
    blocked = ~usable
    sweeps = 0
    updates = 0
    while sweeps < max_sweeps:
        changed = 0
        for a in range(ny):
            for b in range(nx):
                iy, ix = _sweep_cell(sweeps, a, b, ny, nx)
                if not live[iy, ix]:
                    continue
                live[iy, ix] = False
                updates += 1
                c = _psi_update(psi, usable, u, v, s2, dy, dx, iy, ix)
                uu = u[iy, ix]
                vv = v[iy, ix]
                if rays > 0 and uu * uu + vv * vv > s2:
                    # the straight paths of up to ``rays`` cells (RAY_CELLS): ψ ≤ ψ where they end
                    for oy in range(-rays, rays + 1):
                        jy = iy + oy
                        if jy < 0 or jy >= ny:
                            continue
                        for ox in range(-rays, rays + 1):
                            jx = ix + ox
                            if -1 <= oy <= 1 and -1 <= ox <= 1 or jx < 0 or jx >= nx \
                                    or not psi[jy, jx] < c - tol:
                                continue
                            if _edge_time(ox * dx, oy * dy, uu, vv, s2) < INF \
                                    and _segment_clear(blocked, iy, ix, oy, ox):
                                c = psi[jy, jx]
                if c < psi[iy, ix] - tol:
                    psi[iy, ix] = c
                    changed += 1
                    _mark_dependents(live, free, u, v, s2, dy, dx, iy, ix, rays)
        sweeps += 1
        if changed == 0:
            break
    return sweeps, updates


@njit(cache=True, nogil=True)
def _segment_clear(blocked, iy, ix, oy, ox):
    """Whether the straight segment from cell (iy, ix)'s centre to (iy + oy, ix + ox)'s passes
    through no square of ``blocked`` (bool ``[iy, ix]``, the avoid set; slab test on the cells
    of its bounding box)."""
    ny, nx = blocked.shape
    for my in range(min(0, oy), max(0, oy) + 1):
        for mx in range(min(0, ox), max(0, ox) + 1):
            jy = iy + my
            jx = ix + mx
            if 0 <= jy < ny and 0 <= jx < nx and blocked[jy, jx] \
                    and _segment_enters_box(float(ox), float(oy), mx - 0.5, mx + 0.5, my - 0.5, my + 0.5):
                return False
    return True


@njit(cache=True, nogil=True)
def _heap_loop(val, free, kind, psi, near, u, v, s, dy, dx, stop, rtol, seed, blocked, rays=0,
               max_pushes=0):
    """The label-correcting loop over V (``val``, s) in increasing order: the cells of ``free``
    and ``seed`` with finite V start on the heap, those of ``free`` are the ones updated;
    ``kind`` and ``psi`` as in :func:`_tri_eval`. Ends when the heap is empty or its least
    value exceeds ``stop``. A lowering by less than ``rtol``·V does not requeue a cell (see
    :data:`V_RTOL`). A cell of ``near`` (within two cells of the rim) is also the cell
    "beyond" a vertex in the rim extension of cells two away, so its change re-evaluates those
    in full. ``rays`` > 0 (RAY_CELLS): a cell no triangle or edge has given a value yet also
    takes the straight paths of up to ``rays`` cells (:func:`_ray_time`). ``max_pushes`` > 0
    (MAX_PUSHES): a cell goes on the heap at most that often; a later lowering is made but
    left to :func:`_v_sweeps` (its cell marked live). Returns (pops, live, by_ray)."""
    ny, nx = val.shape
    n = ny * nx
    nfree = 0
    for iy in range(ny):
        for ix in range(nx):
            if free[iy, ix]:
                nfree += 1
    # a cell is on the heap at most once at a time, and only cells of ``free`` go on it
    heap = np.empty(nfree, dtype=np.int64)  # flat cell index of each entry
    hkey = np.empty(nfree, dtype=np.float64)  # V (s) of each entry's cell
    pos = np.full(n, -1, dtype=np.int64)
    pushes = np.zeros(n, dtype=np.int32)
    live = np.zeros((ny, nx), dtype=np.bool_)
    size = 0
    for c in range(n):
        iy = c // nx
        ix = c - iy * nx
        if free[iy, ix] and seed[iy, ix] and val[iy, ix] < INF:
            heap[size] = c
            hkey[size] = val[iy, ix]
            pos[c] = size
            pushes[c] = 1
            size += 1
    for i in range(size // 2 - 1, -1, -1):  # heapify
        _sift_down(heap, hkey, pos, i, size)
    pops = 0
    s2 = s * s
    by_ray = free & (val == INF)  # cells no triangle or edge has given a value yet
    while size > 0:
        c = heap[0]
        if hkey[0] > stop:
            break
        size -= 1
        pos[c] = -1
        if size > 0:  # the last entry to the root, and its steps down (see _sift_down)
            cl = heap[size]
            key = hkey[size]
            i = 0
            while True:
                left = 2 * i + 1
                if left >= size:
                    break
                right = left + 1
                child = left
                if right < size and hkey[right] < hkey[left]:
                    child = right
                ck = hkey[child]
                if ck >= key:
                    break
                cc = heap[child]
                heap[i] = cc
                hkey[i] = ck
                pos[cc] = i
                i = child
            heap[i] = cl
            hkey[i] = key
            pos[cl] = i
        pops += 1
        iy = c // nx
        ix = c - iy * nx
        vx = val[iy, ix]
        for k in range(8):
            yy = iy - _DI[k]
            yx = ix - _DJ[k]
            if yy < 0 or yy >= ny or yx < 0 or yx >= nx or not free[yy, yx]:
                continue
            cand = _update_from(val, kind, psi, u, v, s, dy, dx, yy, yx, k, vx)
            if _lowers(cand, val[yy, yx], rtol):
                low, size = _lower(val, heap, hkey, pos, pushes, live, yy, yx, cand, rtol, max_pushes, size)
                if low:
                    by_ray[yy, yx] = False
        if rays > 0:
            for oy in range(-rays, rays + 1):
                yy = iy - oy
                if yy < 0 or yy >= ny:
                    continue
                for ox in range(-rays, rays + 1):
                    yx = ix - ox
                    if -1 <= oy <= 1 and -1 <= ox <= 1 or yx < 0 or yx >= nx or not by_ray[yy, yx]:
                        continue
                    cand = _ray_time(u[yy, yx], v[yy, yx], s2, dy, dx, oy, ox, vx)
                    if _lowers(cand, val[yy, yx], rtol) and _segment_clear(blocked, yy, yx, oy, ox):
                        low, size = _lower(val, heap, hkey, pos, pushes, live, yy, yx, cand, rtol, max_pushes,
                                           size)
        if near[iy, ix]:
            for oy in range(-2, 3):
                for ox in range(-2, 3):
                    yy = iy + oy
                    yx = ix + ox
                    if (oy == 2 or oy == -2 or ox == 2 or ox == -2) and 0 <= yy < ny \
                            and 0 <= yx < nx and free[yy, yx]:
                        cand = _full_update(val, kind, psi, u, v, s, dy, dx, yy, yx)
                        if _lowers(cand, val[yy, yx], rtol):
                            low, size = _lower(val, heap, hkey, pos, pushes, live, yy, yx, cand, rtol,
                                               max_pushes, size)
                            if low:
                                by_ray[yy, yx] = False
    return pops, live, by_ray


@njit(cache=True, nogil=True, inline="always")
def _ray_time(uu, vv, s2, dy, dx, oy, ox, vc):
    """V (s) of a cell of flow (uu, vv) m/s by the straight path to the cell ``(oy, ox)`` cells
    away, of value ``vc``: vc + τ where |w| > s and the flow's cone holds the direction (inf
    otherwise). Whether the path is clear of the avoid squares is the caller's test
    (:func:`_segment_clear`, made only for a candidate that lowers; scalars here: see "Arrays in
    the hot loops" above _sift_down)."""
    if uu * uu + vv * vv <= s2:
        return INF
    t = _edge_time(ox * dx, oy * dy, uu, vv, s2)
    if t == INF:
        return INF
    return vc + t


@njit(cache=True, nogil=True, inline="always")
def _lowers(cand, old, rtol):
    """Whether ``cand`` lowers V from ``old`` (s) by more than ``rtol``·cand (:data:`V_RTOL`)."""
    return cand < old and old - cand > rtol * cand


@njit(cache=True, nogil=True)
def _lower(val, heap, hkey, pos, pushes, live, yy, yx, cand, rtol, max_pushes, size):
    """Lower V of (yy, yx) to ``cand`` if that is lower by more than ``rtol``·cand, and
    (re)queue it — or, once it went on the heap ``max_pushes`` times (0: no limit), mark it
    live for :func:`_v_sweeps` instead. Returns (whether it was lowered, the heap's size)."""
    if not _lowers(cand, val[yy, yx], rtol):
        return False, size
    nx = val.shape[1]
    val[yy, yx] = cand
    cy = yy * nx + yx
    if pos[cy] < 0:
        if max_pushes > 0 and pushes[cy] >= max_pushes:
            live[yy, yx] = True
            return True, size
        heap[size] = cy
        pos[cy] = size
        pushes[cy] += 1
        size += 1
    # the entry's steps up to its place (see _sift_down)
    i = pos[cy]
    while i > 0:
        parent = (i - 1) >> 1
        pk = hkey[parent]
        if pk <= cand:
            break
        pc = heap[parent]
        heap[i] = pc
        hkey[i] = pk
        pos[pc] = i
        i = parent
    heap[i] = cy
    hkey[i] = cand
    pos[cy] = i
    return True, size


@njit(cache=True, nogil=True)
def _v_sweeps(val, free, kind, psi, near, by_ray, live, u, v, s, dy, dx, stop, rtol, blocked,
              rays, max_sweeps):
    """Gauss–Seidel sweeps of V in the four diagonal orders over the ``live`` cells (those
    :func:`_heap_loop` lowered after their last turn on the heap), with locking: a cell is
    revisited only after a cell it depends on changed (its 8 neighbours; the 5 × 5 ring of a
    ``near`` cell; the ray sources of a ``by_ray`` cell). The same update and tolerance as the
    heap, so the same fixed point; a sweep carries V along every characteristic whose
    direction stays in its quadrant, where the heap, ordered by V, revisits the cells of a
    slow, non-causal approach again and again. Returns the number of sweeps."""
    ny, nx = val.shape
    s2 = s * s
    sweeps = 0
    while sweeps < max_sweeps:
        changed = 0
        for a in range(ny):
            for b in range(nx):
                iy, ix = _sweep_cell(sweeps, a, b, ny, nx)
                if not live[iy, ix]:
                    continue
                live[iy, ix] = False
                old = val[iy, ix]
                c = _full_update(val, kind, psi, u, v, s, dy, dx, iy, ix)
                low = _lowers(c, old, rtol)
                if low:
                    by_ray[iy, ix] = False
                elif by_ray[iy, ix] and rays > 0:
                    c = INF
                    uu = u[iy, ix]
                    vv = v[iy, ix]
                    for oy in range(-rays, rays + 1):
                        jy = iy + oy
                        if jy < 0 or jy >= ny:
                            continue
                        for ox in range(-rays, rays + 1):
                            jx = ix + ox
                            if -1 <= oy <= 1 and -1 <= ox <= 1 or jx < 0 or jx >= nx \
                                    or kind[jy, jx] != FREE or val[jy, jx] == INF:
                                continue
                            r = _ray_time(uu, vv, s2, dy, dx, oy, ox, val[jy, jx])
                            if r < c and _lowers(r, min(old, c), rtol) \
                                    and _segment_clear(blocked, iy, ix, oy, ox):
                                c = r
                    low = _lowers(c, old, rtol)
                if not low or c > stop:
                    continue
                val[iy, ix] = c
                changed += 1
                for k in range(8):
                    jy = iy + _DI[k]
                    jx = ix + _DJ[k]
                    if 0 <= jy < ny and 0 <= jx < nx and free[jy, jx]:
                        live[jy, jx] = True
                if near[iy, ix]:
                    for oy in range(-2, 3):
                        for ox in range(-2, 3):
                            jy = iy + oy
                            jx = ix + ox
                            if 0 <= jy < ny and 0 <= jx < nx and free[jy, jx]:
                                live[jy, jx] = True
                if rays > 0:
                    for oy in range(-rays, rays + 1):
                        jy = iy - oy
                        if jy < 0 or jy >= ny:
                            continue
                        for ox in range(-rays, rays + 1):
                            jx = ix - ox
                            if 0 <= jx < nx and by_ray[jy, jx]:
                                live[jy, jx] = True
        sweeps += 1
        if changed == 0:
            break
    return sweeps


def reachability(target, u, v, s, spacing, avoid=None, stats=None, given=None, tol=None, seed=None):
    """ψ (m): the least signed distance to ``target`` (tasks.solve.signed_distance, negative
    inside) that a drifter starting in a cell can reach at any time, moving with w + a,
    |a| ≤ s, outside ``avoid``; inf on the avoid set. Where ψ ≤ 0 the target is reachable.

    Why: with |w| > s, V jumps from finite to +inf across the boundary of the reachable set,
    and an update that interpolates V between a reachable and an unreachable vertex has no
    value to interpolate, so the computed set would shrink by about a cell per cell travelled.
    ψ is continuous (Lipschitz) across that boundary and is linear in the offset from it
    (the boundary is a trajectory along the edge of the cone of reachable headings), so its
    interpolation locates the boundary inside a triangle's far edge to first order. Same
    stencil and loop as V: ψ(x) = min(sd(x), least ψ on the part of each triangle's far edge
    the flow lets the drifter head for, and where |w| > s ψ at the end of each straight path
    of up to RAY_CELLS cells the flow allows and the avoid set leaves clear).

    target/avoid: bool ``[iy, ix]``; u, v m/s; s m/s; spacing (dy, dx) m. ``stats``: optional
    dict that receives the wall (s) of the signed distance and of the sweeps, the sweep count
    and the cell updates (what benchmarks/sweep_phases.py logs). ``given``: optional ψ (m)
    ``[iy, ix]``, +inf where none, that every cell starts at or below (ψ only decreases, so any
    value a solve of a larger grid reached is an upper bound: a tile's halo from its
    neighbours' cores, or its own last values; tasks/solve/tiled_sweep.py). ``tol`` (m): the
    least lowering made, default PSI_TOL_CELLS cells. ``seed`` (bool ``[iy, ix]``, with
    ``given``): ``given`` is this function's result on these same inputs and tolerance, lowered
    at the cells of ``seed`` only; the sweeps then start from those cells' dependents instead
    of every cell, and the capped distance is not recomputed (that result is already at most
    it) — the same ψ, bit for bit, as starting every cell live (a cell whose inputs did not
    change repeats its last update, which lowered nothing), at the cost of what changed: a
    tile's ψ rounds after its first (tiled_sweep)."""
    dy, dx = spacing
    target = np.ascontiguousarray(target, dtype=np.bool_)
    avoid = np.zeros_like(target) if avoid is None else np.ascontiguousarray(avoid & ~target)
    if seed is not None and given is None:
        raise ValueError("reachability: seed= needs given= (the last ψ, lowered at the seed cells)")
    # clamped to [−h/2, C]: min over a path commutes with a nondecreasing clamp that keeps the
    # sign, so the set ψ ≤ 0 and ψ below C do not change; the clamp only spares the loop the
    # target's depth and the far field, which otherwise re-lower cells again and again (the
    # capped distance is that clamp, computed only within C of the target)
    t0 = time.perf_counter()
    if seed is None:
        psi = signed_distance(target, (dy, dx), cap=PSI_CAP_CELLS * max(dx, dy))
        if given is not None:
            np.minimum(psi, given, out=psi)
    else:
        psi = np.array(given, dtype=np.float64)
    t1 = time.perf_counter()
    psi[avoid] = np.inf
    usable = ~avoid
    free = usable & ~target
    u = np.ascontiguousarray(u, np.float64)
    v = np.ascontiguousarray(v, np.float64)
    rays = RAY_CELLS if float(np.max(u * u + v * v, initial=0.0)) > s * s else 0
    live = free.copy() if seed is None else _psi_seed_live(np.ascontiguousarray(seed, dtype=np.bool_), free, u, v,
                                                            float(s), float(dy), float(dx), rays)
    n, updates = _psi_sweeps(psi, usable, free, live, u, v, float(s), float(dy), float(dx), 100000,
                             PSI_TOL_CELLS * max(dx, dy) if tol is None else float(tol), rays)
    if stats is not None:
        stats.update(sd_s=t1 - t0, psi_s=time.perf_counter() - t1, psi_sweeps=int(n), psi_updates=int(updates))
    return psi


def default_stop(w_max, s, spacing, horizon):
    """The heap's default stop (s) of :func:`solve_stationary` for |w|max = ``w_max`` m/s: none
    (inf) where |w| ≥ s somewhere, else the horizon plus STOP_CELLS Lipschitz steps."""
    dy, dx = spacing
    if w_max >= s:
        return np.inf
    return horizon + STOP_CELLS * np.sqrt(2.0) * max(dx, dy) / (s - w_max)


def solve_stationary(target, u, v, s, spacing, horizon, avoid=None, stop=None, stats=None,
                     given=None, psi=None, w_max=None, rtol=V_RTOL, seed=None, rays=False,
                     boundary="faces"):
    """V (s) of the stationary HJB on a validated problem (see :func:`tasks.solve.mttr.mttr`,
    ``method="sweep"``): ``target``/``avoid`` bool ``[iy, ix]`` (y increasing with the row
    index), u, v m/s (east, north), s = ā − b̄ m/s, spacing (dy, dx) m, horizon s. Returns
    (V, pops): V = 0 on the target, inf on the avoid set, where unreachable and where V >
    horizon (as the level-set solver reports); pops = cells taken off the V heap.

    The reachable set R is {ψ ≤ 0} (:func:`reachability`) plus the first ring's reachable
    cells; V is solved on R only, and a triangle with one vertex outside R uses the part of
    its far edge inside R (:func:`_rim`).

    ``stop`` (s, default: no limit where |w| ≥ s somewhere, else the horizon plus
    STOP_CELLS Lipschitz steps): the loop ends once every cell left has a tentative V above
    it. A cell's final V may come from a neighbour of larger V (the update is not causal in V
    under anisotropy); where |w| > s that neighbour can lie far above (junction 5 m, V_shore:
    a stop at 1.1·horizon loses 9313 of 17271 cells), so there no stop is the default.
    ``stats``: optional dict that receives the walls (s) and counts of the stages.

    For a window of a larger grid (a tile's, tasks/solve/tiled_sweep.py): ``given`` V (s)
    ``[iy, ix]``, +inf where none, that every cell starts at or below (upper bounds: the halo
    from the neighbours' cores, the window's own last values); ``psi``: ψ of the window already
    solved (:func:`reachability`), ``w_max`` (m/s): the whole grid's |w|max, which picks the
    branch below, the ring's reach and the default stop. ``rtol``: the least relative lowering
    that requeues a cell (:data:`V_RTOL`). ``seed``: bool ``[iy, ix]``, the cells that start
    on the heap (default every cell with a value): a window that was a fixed point before its
    ``given`` values dropped needs only the cells that dropped. ``rays``: where |w| > s, a
    second pass in which the cells of R the stencil left without a value also take straight
    paths of up to RAY_CELLS cells (:func:`mttr` sets it). Which cells those are depends on
    the grid solved, so a window of a larger grid gets other ones: off by default, and the
    tiled path (tasks/solve/tiled_sweep.py) does not take it.

    ``boundary``: "faces" (default, SPEC §3: a mask cell belongs to the target as a whole
    square, and V is that staircase's) or "subcell": the mask read as samples of a smooth set
    at the cell centres, the first ring started from the sub-cell boundary estimate of
    :func:`subcell_ring` and no triangle taking a target vertex (the disk of
    benchmarks/solve.py: max error 0.12 s against the faces' 0.31 s and the level set's
    0.20 s). Not SPEC §3's convention, so an option, and not the tiled path's (a window's
    blur would see only its own part of the mask)."""
    if boundary not in BOUNDARIES:
        raise ValueError(f"boundary must be one of {', '.join(map(repr, BOUNDARIES))}, got {boundary!r}")
    dy, dx = spacing
    target = np.ascontiguousarray(target, dtype=np.bool_)
    avoid = np.zeros_like(target) if avoid is None else np.ascontiguousarray(avoid & ~target)
    u = np.ascontiguousarray(u, dtype=np.float64)
    v = np.ascontiguousarray(v, dtype=np.float64)
    if w_max is None:
        w2 = float(np.max(u * u + v * v)) if u.size else 0.0
    else:
        w2 = float(w_max) ** 2
    if stop is None:
        stop = default_stop(np.sqrt(w2), s, (dy, dx), horizon)
    all_in = False
    if psi is not None:
        if stats is not None:
            stats.update(sd_s=0.0, psi_s=0.0, psi_sweeps=0, psi_updates=0)
    elif w2 < s * s:
        # every heading is open: R is every cell the target connects to, which the heap finds
        # by itself (no RIM cells, so ψ is never read); and V is Lipschitz with constant
        # 1/(s − |w|), so a neighbour's V exceeds a cell's by at most √2·h/(s − |w|) and the
        # loop may stop STOP_CELLS such steps past the horizon (default_stop above;
        # tests/test_solve_sweep.py: the same V as the unbounded loop)
        psi = np.zeros(target.shape)
        all_in = True
        if stats is not None:
            stats.update(sd_s=0.0, psi_s=0.0, psi_sweeps=0, psi_updates=0)
    else:
        psi = reachability(target, u, v, s, (dy, dx), avoid, stats)
    t0 = time.perf_counter()
    V = np.full(target.shape, np.inf)
    # the ring's cells and every square its paths test lie within 2 cells of the target's box
    win = target_window(target, 2)
    if win is not None:
        if w2 <= s * s:  # ring_reach's own branch, without its passes over the grid
            reach = np.ones(target[win].shape, dtype=np.int64)
        else:
            reach = ring_reach(u[win], v[win], float(s), (dy, dx), np.sqrt(w2))
        Vw = np.full(target[win].shape, np.inf)
        _first_ring(Vw, np.ascontiguousarray(target[win]), np.ascontiguousarray(avoid[win]),
                    np.ascontiguousarray(u[win]), np.ascontiguousarray(v[win]), float(s), float(dy),
                    float(dx), reach)
        V[win] = Vw
    if boundary == "subcell":
        subcell_ring(V, target, avoid, u, v, float(s), (dy, dx))  # over the faces' values
    t1 = time.perf_counter()
    if given is not None:
        np.minimum(V, given, out=V)
        V[avoid] = np.inf
    V[target] = 0.0
    if all_in:  # ψ = 0 everywhere: every cell is inside R
        kind = np.full(target.shape, FREE, dtype=np.int8)
    else:
        kind = np.full(target.shape, RIM, dtype=np.int8)
        kind[(psi <= 0.0) | np.isfinite(V)] = FREE
    kind[avoid] = BLOCKED
    # the sub-cell ring is the boundary condition: no triangle takes a target vertex (that
    # vertex's triangles put V = 0 on its square's face, where the faces' staircase lies)
    kind[target] = BLOCKED if boundary == "subcell" else TARGET
    free = kind == FREE
    rim = kind == RIM
    near = np.zeros_like(rim)  # FREE cells within 2 cells (Chebyshev) of a RIM cell
    if rim.any():
        ny, nx = rim.shape
        pad = np.pad(rim, 2)
        for oy in range(5):
            for ox in range(5):
                near |= pad[oy:oy + ny, ox:ox + nx]
        near &= free
    t2 = time.perf_counter()
    under = w2 > s * s
    blocked = kind == BLOCKED
    seed = free if seed is None else np.ascontiguousarray(seed, dtype=np.bool_)
    pops, sweeps = 0, 0
    for reach in ((0, RAY_CELLS) if under and rays else (0,)):
        # pass 1: the stencil alone; pass 2 (``rays``, where |w| > s): the cells of R it left
        # without a value also take straight paths (RAY_CELLS), from every cell with a value
        if reach and not (free & (V == np.inf)).any():
            break
        p, live, by_ray = _heap_loop(V, free, kind, psi, near, u, v, float(s), float(dy), float(dx),
                                     float(stop), float(rtol), free if reach else seed, blocked,
                                     reach, MAX_PUSHES if under else 0)
        pops += p
        # always called (one pass when nothing is live), so tasks.warm compiles it
        sweeps += _v_sweeps(V, free, kind, psi, near, by_ray, live, u, v, float(s), float(dy),
                            float(dx), float(stop), float(rtol), blocked, reach, 100000)
    if stats is not None:
        stats.update(ring_s=t1 - t0, heap_s=time.perf_counter() - t2, pops=int(pops),
                     v_sweeps=int(sweeps), free_cells=int(free.sum()))
    V[V > horizon] = np.inf
    return V, int(pops)
