"""Benchmark: who is right where the stationary solver (``mttr(method="sweep")``) and the level
set disagree — V_shore, the underactuated case (|w| > s).

Two studies, both solvers on each grid:

1. ``analytic``: a straight bank (a half-plane target, its face on y = 0) under a uniform flow
   faster than the push (U = 0.5 m/s, s = 0.1 m/s, like V_shore's a_shore against the river):
   along the bank, at 10° toward it, at an angle away from it, and a bank that ends or starts
   (a quadrant: the reachable set's edge is the cone from its corner); a staircase bank at 30°
   to the grid, a 60 m channel at 12° under 0.9 m/s along it (its centre a ridge of V), and
   the same channel under a sheared (parabolic) flow.
   V is exact (uniform flow: the least t at which the disk of radius s·t about x + w·t meets
   the target; :func:`quadrant_time`, :func:`squares_time` for a union of squares). Errors at h = 10, 5, 2.5 (and 1.25) m give each solver's order and
   constant.
2. ``junction``: a window of the junction's 5 m V_shore problem (one tide phase, one path
   variant) refined by 2 and 4 with the same geometry (each cell split into k × k, the flow
   interpolated bilinearly), so the continuous problem is the same at every h: each solver
   against its own finest grid and the two against each other — which converges, and to what.

Run:  PYTHONPATH=. .venv/bin/python benchmarks/sweep_accuracy.py [analytic] [junction]
      [--hs 10 5 2.5] [--npz FILE] [--window iy0 iy1 ix0 ix1] [--ks 1 2 4]
(the junction's npz: target, u, v, spacing, control, horizon [, disturbance, avoid] of one
problem, as benchmarks/sweep_phases.py's ``problems`` yields it)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
from scipy.ndimage import map_coordinates

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tasks.solve import mttr  # noqa: E402

U, S = 0.5, 0.1  # m/s: the flow's speed and the push (V_shore's a_shore)
WATER_M, LENGTH_M, BANK_ROWS_M = 50.0, 500.0, 10.0
HORIZON = 600.0


def quadrant_time(px, py, w, s, x0, side):
    """Exact V (s) to reach the bank quadrant {y ≤ 0, x ≤ x0} (side = −1) or {y ≤ 0, x ≥ x0}
    (side = +1; x0 = ±inf: the half-plane y ≤ 0) from (px, py) (m) under the uniform flow
    w (m/s) and push s (m/s). The reachable set at time t is the disk of radius s·t about
    p + w·t; the first t at which it meets the quadrant has its nearest point on the bottom
    face (py + w_y·t = s·t, with the centre's x on the bank's side of x0), on the end face
    (side·(x0 − px − w_x·t) = s·t, centre below y = 0: not for a point above the bank whose
    flow keeps it above) or at the corner (|p − (x0, 0) + w·t| = s·t, the least root of a
    quadratic); V is the least of the candidates that hold (inf: none)."""
    px, py = np.broadcast_arrays(np.asarray(px, float), np.asarray(py, float))
    wx, wy = w
    V = np.full(px.shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        if s > wy:
            t = py / (s - wy)
            cx = px + wx * t
            ok = (t >= 0) & ((side * (cx - x0) >= 0) if np.isfinite(x0) else True)
            V = np.where(ok, np.minimum(V, t), V)
        if np.isfinite(x0):
            dX, dY = px - x0, py
            A = wx * wx + wy * wy - s * s
            B = 2 * (dX * wx + dY * wy)
            C = dX * dX + dY * dY
            disc = B * B - 4 * A * C
            sq = np.sqrt(np.maximum(disc, 0))
            r = np.stack([(-B - sq) / (2 * A), (-B + sq) / (2 * A)])
            r = np.where((disc >= 0) & (r >= 0), r, np.inf).min(axis=0)
            V = np.minimum(V, r)
    return np.where(py <= 0, 0.0, V)


def squares_time(X, Y, squares, h, w, s):
    """Exact V (s) to reach a union of h-metre squares (centres ``squares``, (n, 2) m) from the
    cell centres (X, Y) under the uniform flow w and push s (m/s): the least over the squares,
    each the least t at which p + w·t lies within s·t of it — on a face (the centre's
    coordinate along the face inside it: a linear equation per face) or at a corner (the
    least root of |p − corner + w·t| = s·t). Only squares on the union's boundary matter (the
    first touch is on it), the caller passes those."""
    wx, wy = w
    V = np.full(X.shape, np.inf)
    A = wx * wx + wy * wy - s * s
    with np.errstate(divide="ignore", invalid="ignore"):
        for cx, cy in squares:
            x0, x1, y0, y1 = cx - h / 2, cx + h / 2, cy - h / 2, cy + h / 2
            for face, lo_, hi_ in ((("y", y1, 1), x0, x1), (("y", y0, -1), x0, x1),
                                   (("x", x1, 1), y0, y1), (("x", x0, -1), y0, y1)):
                axis, c, n = face  # the face at coordinate c, outward normal n along axis
                p_n, w_n, p_t, w_t = (Y, wy, X, wx) if axis == "y" else (X, wx, Y, wy)
                # n·(p_n + w_n t − c) = s t
                den = s - n * w_n
                t = n * (p_n - c) / den
                along = p_t + w_t * t
                ok = (den > 0) & (t >= 0) & (along >= lo_) & (along <= hi_)
                V = np.where(ok & (t < V), t, V)
            for qx, qy in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)):
                dX, dY = X - qx, Y - qy
                B = 2 * (dX * wx + dY * wy)
                C = dX * dX + dY * dY
                disc = B * B - 4 * A * C
                sq = np.sqrt(np.maximum(disc, 0))
                for r in ((-B - sq) / (2 * A), (-B + sq) / (2 * A)):
                    V = np.where((disc >= 0) & (r >= 0) & (r < V), r, V)
    return V


def slanted_problem(h, theta_deg=30.0, width=None, speed=U):
    """(X, Y, bank, u, v, exact, judged): a straight bank at theta to the grid's x axis, as the
    mask's staircase (cells whose centre lies below the line through (0, 20 m)), or a channel
    of ``width`` m between two such banks; the flow ``speed`` along the line (V_shore's case on
    banks the grid does not follow; a channel's centre is a ridge of V along the flow); exact
    V of that staircase (:func:`squares_time`); judged: water within 50 m of the bank, the
    path's end (at most (w_x + s, w_y + s)·V away) 40 m inside the grid, V clearly inside
    the horizon."""
    th = np.radians(theta_deg)
    nx = int(round(LENGTH_M / h))
    ny = int(round((20.0 + LENGTH_M * np.tan(th) + (width or 60.0) + 40.0) / h))
    X, Y = np.meshgrid((np.arange(nx) + 0.5) * h, (np.arange(ny) + 0.5) * h)
    off = (Y - 20.0) * np.cos(th) - X * np.sin(th)  # signed distance above the line (m)
    bank = off < 0
    if width is not None:
        bank |= off > width
    p = np.pad(bank, 1, constant_values=True)
    inner = p[:-2, 1:-1] & p[2:, 1:-1] & p[1:-1, :-2] & p[1:-1, 2:]
    boundary = bank & ~inner
    w = (speed * np.cos(th), speed * np.sin(th))
    exact = squares_time(X, Y, np.c_[X[boundary], Y[boundary]], h, w, S)
    exact[bank] = 0.0
    with np.errstate(invalid="ignore"):
        ex, ey = X + (w[0] + S) * exact, Y + (w[1] + S) * exact
    judged = (~bank & (off < 50.0 if width is None else True) & np.isfinite(exact) & (exact < 0.9 * HORIZON)
              & (ex < LENGTH_M - 40.0) & (ey < ny * h - 40.0))
    return X, Y, bank, np.full(X.shape, w[0]), np.full(X.shape, w[1]), exact, judged


def sheared_channel_problem(h, theta_deg=12.0, width=60.0, peak=0.9):
    """(X, Y, bank, u, v, exact, judged): a channel of ``width`` m at theta to the grid (the
    masks' staircase, as :func:`slanted_problem`) under a sheared flow along it, parabolic
    across, ``peak`` m/s in the middle and 0 at the banks. Exact for the banks' lines (not
    the staircase, so both solvers carry the staircase's O(h) offset): a flow parallel to
    the banks never moves a drifter across, so V = min(d, width − d) / s with d the distance
    from the lower bank; the middle is a ridge of V along the flow."""
    th = np.radians(theta_deg)
    nx = int(round(LENGTH_M / h))
    ny = int(round((20.0 + LENGTH_M * np.tan(th) + width + 20.0) / h))
    X, Y = np.meshgrid((np.arange(nx) + 0.5) * h, (np.arange(ny) + 0.5) * h)
    off = (Y - 20.0) * np.cos(th) - X * np.sin(th)
    bank = (off < 0) | (off > width)
    prof = peak * np.clip(4.0 * off * (width - off) / width ** 2, 0.0, None)
    u, v = prof * np.cos(th), prof * np.sin(th)
    exact = np.where(bank, 0.0, np.minimum(off, width - off) / S)
    judged = (~bank & (X + (peak * np.cos(th) + S) * exact < LENGTH_M - 40.0)
              & (Y + (peak * np.sin(th) + S) * exact < ny * h - 40.0) & (exact < 0.9 * HORIZON))
    return X, Y, bank, u, v, exact, judged


SLANTED = {"slanted_30deg": dict(theta_deg=30.0),
           "channel_12deg_60m_0.9m_s": dict(theta_deg=12.0, width=60.0, speed=0.9)}


CASES = {  # name: (flow (u, v) m/s, bank end x0 (m), side)
    "along": ((U, 0.0), np.inf, 1),
    "toward_10deg": ((U * np.cos(np.radians(10)), -U * np.sin(np.radians(10))), np.inf, 1),
    "away_w_perp_0.05": ((np.sqrt(U * U - 0.05 ** 2), 0.05), np.inf, 1),
    "bank_ends": ((U, 0.0), 0.6 * LENGTH_M, -1),
    "bank_starts": ((U, 0.0), 0.3 * LENGTH_M, 1),
}


def bank_problem(case, h):
    """(X, Y, target, u, v, exact, judged) of one case on cells of h metres: rows of bank below
    y = 0 (a face), water above; judged: cells whose optimal path ends 2 cells or more inside
    the grid (the sweep's grid edge is a wall, the level set's is not) and whose exact V is
    clearly inside the horizon."""
    w, x0, side = CASES[case]
    nb = int(round(BANK_ROWS_M / h))
    ny, nx = nb + int(round(WATER_M / h)), int(round(LENGTH_M / h))
    X, Y = np.meshgrid((np.arange(nx) + 0.5) * h, (np.arange(ny) - nb + 0.5) * h)
    bank = Y < 0
    if np.isfinite(x0):
        bank &= (X < x0) if side < 0 else (X > x0)
    exact = quadrant_time(X, Y, w, S, x0, side)
    with np.errstate(invalid="ignore"):
        end_x = X + (w[0] + S) * exact  # the path's end, at most this far downstream
    judged = (Y > 0) & np.isfinite(exact) & (exact < 0.9 * HORIZON) & (end_x < LENGTH_M - 2 * h)
    u, v = np.full(X.shape, w[0]), np.full(X.shape, w[1])
    return X, Y, bank, u, v, exact, judged


def solve(method, target, u, v, h, control=S, horizon=HORIZON, avoid=None, disturbance=0.0):
    t0 = time.perf_counter()
    V = mttr(target, (u, v), spacing=h, control=control, disturbance=disturbance, horizon=horizon,
             avoid=avoid, method=method, accuracy="high", parallel=False)
    return V, time.perf_counter() - t0


def analytic(hs):
    print("## analytic: straight bank, U = 0.5 m/s, s = 0.1 m/s (|V − exact| over judged cells, s)")
    print("case h_m method | judged | mean max p95 bias | reach wrong (clear) | order(mean) | wall_s")
    for case in list(CASES) + list(SLANTED) + ["sheared_channel_12deg_60m_0.9m_s"]:
        prev = {}
        for h in hs:
            if case in SLANTED or case.startswith("sheared"):
                X, Y, bank, u, v, exact, judged = (slanted_problem(h, **SLANTED[case]) if case in SLANTED
                                                   else sheared_channel_problem(h))
                clear = judged
            else:
                X, Y, bank, u, v, exact, judged = bank_problem(case, h)
                w, x0, side = CASES[case]
                clear = (np.isfinite(quadrant_time(X, Y, w, 0.9 * S, x0, side))
                         == np.isfinite(quadrant_time(X, Y, w, 1.1 * S, x0, side))) & (Y > 0)
                clear &= ~np.isfinite(exact) | judged
            for method in ("sweep", "levelset"):
                V, wall = solve(method, bank, u, v, h)
                ok = judged & np.isfinite(V)
                e = (V - exact)[ok]
                a = np.abs(e)
                if not ok.any():
                    e = a = np.array([np.nan])
                wrong = int(((np.isfinite(V) != np.isfinite(exact)) & clear).sum())
                missing = int((judged & ~np.isfinite(V)).sum())
                order = ""
                if method in prev and np.isfinite(prev[method]):
                    order = f"{np.log2(prev[method] / a.mean()):.2f}" if a.mean() > 1e-9 else "exact"
                prev[method] = a.mean()
                print(f"{case} {h:g} {method} | {judged.sum()} | {a.mean():.3f} {a.max():.3f} "
                      f"{np.percentile(a, 95):.3f} {e.mean():+.3f} | {wrong} (missing {missing}) | "
                      f"{order} | {wall:.2f}", flush=True)


def refine(a, k, kind):
    """The field of a grid refined k times: masks split (same squares), flows bilinear."""
    if k == 1:
        return a
    if kind == "mask":
        return np.repeat(np.repeat(a, k, axis=0), k, axis=1)
    ny, nx = a.shape
    # centres of the fine cells in coarse index units
    fy = (np.arange(ny * k) + 0.5) / k - 0.5
    fx = (np.arange(nx * k) + 0.5) / k - 0.5
    FY, FX = np.meshgrid(fy, fx, indexing="ij")
    return map_coordinates(a, [FY, FX], order=1, mode="nearest")


def coarsen(V, k):
    """V of the fine grid at the coarse cells' centres (the mean of each k × k block's
    centre cells: k even, the 4 cells around the centre; inf if any is)."""
    if k == 1:
        return V
    ny, nx = V.shape[0] // k, V.shape[1] // k
    b = V.reshape(ny, k, nx, k)
    if k % 2:
        return b[:, k // 2, :, k // 2]
    c = b[:, k // 2 - 1:k // 2 + 1, :, k // 2 - 1:k // 2 + 1]
    return c.mean(axis=(1, 3))


def junction(npz, window, ks, save=None):
    d = np.load(npz)
    iy0, iy1, ix0, ix1 = window
    tgt = d["target"][iy0:iy1, ix0:ix1]
    u0, v0 = d["u"][iy0:iy1, ix0:ix1], d["v"][iy0:iy1, ix0:ix1]
    h0 = float(d["spacing"][0])
    s, horizon = float(d["control"]), float(d["horizon"])
    b = float(d["disturbance"]) if "disturbance" in d else 0.0
    av = d["avoid"][iy0:iy1, ix0:ix1] if "avoid" in d else None
    print(f"## junction window {window} of {npz}: {tgt.shape} cells of {h0:g} m, ā − b̄ = {s - b:.3f} m/s, "
          f"|w| max {np.hypot(u0, v0).max():.2f} m/s, target {tgt.sum()} cells")
    res = {}
    for k in ks:
        t, u, v = refine(tgt, k, "mask"), refine(u0, k, "flow"), refine(v0, k, "flow")
        for method in ("sweep", "levelset"):
            V, wall = solve(method, t, u, v, h0 / k, control=s, horizon=horizon, disturbance=b,
                            avoid=None if av is None else refine(av, k, "mask"))
            res[method, k] = coarsen(V, k)
            print(f"# {method} h = {h0 / k:g} m: {t.size} cells, finite {np.isfinite(V).sum()}, "
                  f"wall {wall:.1f} s", flush=True)
    kf = max(ks)
    # judged: cells whose paths cannot reach the window's edge within their V (the sweep's
    # edge is a wall, the level set's is not): V·(|w|max + s) below the distance to the edge
    ny, nx = tgt.shape
    iy, ix = np.indices(tgt.shape)
    d_edge = h0 * np.minimum(np.minimum(iy + 0.5, ny - iy - 0.5), np.minimum(ix + 0.5, nx - ix - 0.5))
    reach_m = (np.hypot(u0, v0).max() + s - b)
    water = ~tgt if av is None else ~tgt & ~av
    print(f"# judged: water cells farther than V x {reach_m:.2f} m/s from the window's edge")
    print("compare (on the coarse cells) | both finite | |dV| median p95 max (s) | bias | "
          "finite only in A / only in B")

    def label(a):
        return f"{a[0]}@{h0 / a[1]:g}" if isinstance(a[1], int) else f"{a[0]}@{a[1]}"

    def cmp(a, b):
        A, B = res[a], res[b]
        judged = water & (d_edge > np.fmin(np.where(np.isfinite(A), A, np.nan),
                                           np.where(np.isfinite(B), B, np.nan)) * reach_m)
        both = np.isfinite(A) & np.isfinite(B) & judged
        dd = (A - B)[both]
        ad = np.abs(dd)
        print(f"{label(a)} vs {label(b)} | {both.sum()} | {np.median(ad):.2f} "
              f"{np.percentile(ad, 95):.2f} {ad.max():.1f} | {dd.mean():+.2f} | "
              f"{(np.isfinite(A) & ~np.isfinite(B) & judged).sum()} / "
              f"{(~np.isfinite(A) & np.isfinite(B) & judged).sum()}", flush=True)

    for method in ("sweep", "levelset"):
        for k in ks:
            if k != kf:
                cmp((method, k), (method, kf))
    if len(ks) >= 2:
        # first order: the limit of each solver ≈ 2·V(h_f) − V(2·h_f) (Richardson); their mean
        # is the reference each solver's error is measured against
        k2 = sorted(ks)[-2]
        for method in ("sweep", "levelset"):
            res[method, "limit"] = 2.0 * res[method, kf] - res[method, k2]
        res["ref", "limit"] = 0.5 * (res["sweep", "limit"] + res["levelset", "limit"])
        cmp(("sweep", "limit"), ("levelset", "limit"))
        for method in ("sweep", "levelset"):
            for k in ks:
                cmp((method, k), ("ref", "limit"))
    for k in ks:
        cmp(("sweep", k), ("levelset", k))
    for k in ks:
        cmp(("sweep", k), ("levelset", kf))
        cmp(("levelset", k), ("sweep", kf))
    if save:
        np.savez_compressed(save, **{f"{m}_{k}": a for (m, k), a in res.items()})
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("studies", nargs="*", default=["analytic"], choices=["analytic", "junction"])
    ap.add_argument("--hs", type=float, nargs="*", default=[10.0, 5.0, 2.5])
    ap.add_argument("--npz", help="one V_shore problem (target, u, v, spacing, control, horizon)")
    ap.add_argument("--window", type=int, nargs=4, metavar=("IY0", "IY1", "IX0", "IX1"))
    ap.add_argument("--ks", type=int, nargs="*", default=[1, 2, 4])
    ap.add_argument("--save", help="write every V (on the coarse cells) to this npz")
    a = ap.parse_args()
    if "junction" in a.studies and not (a.npz and a.window):
        ap.error("the junction study needs --npz FILE and --window IY0 IY1 IX0 IX1")
    print(f"# sweep_accuracy {' '.join(a.studies)}; load {os.getloadavg()[0]:.2f}", flush=True)
    if "analytic" in a.studies:
        analytic(a.hs)
    if "junction" in a.studies:
        junction(a.npz, a.window, a.ks, a.save)


if __name__ == "__main__":
    main()
