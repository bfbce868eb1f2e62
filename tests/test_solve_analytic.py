"""MTTR against exact answers (SPEC §3): uniform flow + disk, underactuated case, banks with a
spatially varying flow, a square target (kinks), per-accuracy errors and observed order."""

from __future__ import annotations

import numpy as np
import pytest

from tasks.solve import mttr
from tasks.solve.mttr import ACCURACY, solve_phi


def disk_time(X, Y, c, r, w, s):
    """SPEC §3: least t >= 0 with |x − c + w t| <= r + s t (0 inside, inf without a root)."""
    dX, dY = X - c[0], Y - c[1]
    A = w[0] ** 2 + w[1] ** 2 - s * s
    B = 2 * (dX * w[0] + dY * w[1] - r * s)
    C = dX ** 2 + dY ** 2 - r * r
    with np.errstate(invalid="ignore", divide="ignore"):
        if abs(A) < 1e-14:
            V = np.where((B < 0), -C / B, np.inf)
        else:
            disc = B * B - 4 * A * C
            sq = np.sqrt(np.maximum(disc, 0))
            t1, t2 = (-B - sq) / (2 * A), (-B + sq) / (2 * A)
            lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
            V = np.where(disc >= 0, np.where(lo >= 0, lo, np.where(hi >= 0, hi, np.inf)), np.inf)
    return np.where(C <= 0, 0.0, V)


def square_time(X, Y, box, w, s, tmax):
    """Least t with dist(x + w t, box) <= s t, by bisection (dist is 1-Lipschitz, |w| < s, so
    dist(x + w t) − s t is strictly decreasing)."""
    x0, x1, y0, y1 = box

    def dist(px, py):
        return np.hypot(np.maximum(np.maximum(x0 - px, px - x1), 0), np.maximum(np.maximum(y0 - py, py - y1), 0))

    lo = np.zeros(X.shape)
    hi = np.full(X.shape, tmax)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        ok = dist(X + w[0] * mid, Y + w[1] * mid) <= s * mid
        hi = np.where(ok, mid, hi)
        lo = np.where(ok, lo, mid)
    return np.where(dist(X, Y) == 0, 0.0, hi)


def centres(n, L=100.0):
    h = L / n
    x = (np.arange(n) + 0.5) * h
    X, Y = np.meshgrid(x, x)
    return X, Y, h


def test_disk_uniform_flow_matches_quadratic():
    X, Y, h = centres(100)
    c, r, w, s = (50.0, 50.0), 10.0, (0.5, 0.2), 1.0
    target = np.hypot(X - c[0], Y - c[1]) <= r
    V = mttr(target, (np.full(X.shape, w[0]), np.full(X.shape, w[1])), spacing=h, control=s, horizon=60)
    exact = disk_time(X, Y, c, r, w, s)
    assert (V[target] == 0).all()
    inner = (np.abs(X - 50) < 40) & (np.abs(Y - 50) < 40) & (exact < 55) & ~target
    err = np.abs(V - exact)[inner]
    print("disk max/mean error (s)", err.max(), err.mean())
    # The mask disk is a staircase (its faces lie up to ~h/2 from the circle): error O(h/s).
    assert err.max() < 0.8 * h / s
    assert err.mean() < 0.15 * h / s
    assert np.isinf(V[exact > 62]).all()  # beyond the 60 s horizon


def test_disk_underactuated_has_unreachable_region():
    X, Y, h = centres(100)
    c, r, w, s = (60.0, 50.0), 8.0, (1.5, 0.0), 1.0
    target = np.hypot(X - c[0], Y - c[1]) <= r
    V = mttr(target, (np.full(X.shape, w[0]), np.zeros(X.shape)), spacing=h, control=s, horizon=80)
    exact = disk_time(X, Y, c, r, w, s)
    # "clearly" = robust to a 10 % change of the control bound
    reach = np.isfinite(disk_time(X, Y, c, r, w, 0.9 * s)) & (disk_time(X, Y, c, r, w, 0.9 * s) < 70)
    never = np.isinf(disk_time(X, Y, c, r, w, 1.1 * s))
    assert reach.sum() > 500 and never.sum() > 3000
    assert np.isinf(V[never]).all()
    assert np.isfinite(V[reach]).all()
    err = np.abs(V[reach & ~target] - exact[reach & ~target])
    print("underactuated max/mean error (s)", err.max(), err.mean())
    assert err.max() < 1.5 * h / s and err.mean() < 0.2 * h / s


def test_banks_with_varying_parallel_flow_is_distance_over_speed():
    ny, nx, h = 41, 80, 2.0
    yy, xx = np.indices((ny, nx))
    target = (yy < 5) | (yy >= 36)  # banks along x, 5 rows each
    y = (yy + 0.5) * h
    x = (xx + 0.5) * h
    u = 2.5 * (1 - ((y - 41.0) / 41.0) ** 2) * (1 + 0.3 * np.sin(x / 15.0))  # faster than s: still exact
    s = 0.8
    V = mttr(target, (u, np.zeros_like(u)), spacing=h, control=s, horizon=100, accuracy="high")
    d = np.minimum(y - 5 * h, 36 * h - y)  # distance to the nearest bank face
    exact = np.where(target, 0.0, d / s)
    err = np.abs(V - exact)
    print("banks max error off the ridge (s)", err[(np.abs(yy - 20) > 7)].max(), "ridge", err.max())
    # exact up to rounding where the stencils do not reach the ridge where both fronts meet
    assert err[np.abs(yy - 20) > 7].max() < 1e-9
    assert err.max() < 1e-4


def _square_errors(n, accuracy):
    X, Y, h = centres(n)
    box, w, s = (40.0, 60.0, 40.0, 60.0), (0.4, -0.3), 1.0
    target = (X > box[0]) & (X < box[1]) & (Y > box[2]) & (Y < box[3])  # faces on x, y = 40, 60
    V = mttr(target, (np.full(X.shape, w[0]), np.full(X.shape, w[1])), spacing=h, control=s,
             horizon=60, accuracy=accuracy)
    exact = square_time(X, Y, box, w, s, 200.0)
    inner = (np.abs(X - 50) < 40) & (np.abs(Y - 50) < 40) & (exact < 40) & ~target
    e = np.abs(V - exact)[inner]
    return e.mean(), e.max(), V, exact


def test_square_target_with_kinks():
    """Corners emit expanding fans (point sources) where every scheme is first order; straight
    out from a face the answer is close to exact. h = 1 m, s = 1 m/s; measured mean/max (s):
    medium 0.40/1.44, high 0.32/1.10, very_high 0.20/0.69."""
    limits = {"medium": (0.5, 1.8), "high": (0.4, 1.4), "very_high": (0.25, 0.9)}
    errs = {acc: _square_errors(100, acc) for acc in limits}
    for acc, (mean, mx, _, _) in errs.items():
        print(f"square {acc}: mean {mean:.3f} max {mx:.3f}")
        assert mean < limits[acc][0] and mx < limits[acc][1], acc
    assert errs["very_high"][0] < errs["high"][0] < errs["medium"][0]
    _, _, V, exact = errs["high"]
    assert np.abs(V[50, 61:70] - exact[50, 61:70]).max() < 0.02  # east of the east face


def _disk_errors(n, accuracy):
    """Smooth, non-trivial data: exact signed distance to a disk, front moving under flow."""
    X, Y, h = centres(n)
    c, r, w, s = (50.0, 50.0), 10.0, (0.5, 0.2), 1.0
    phi0 = np.hypot(X - c[0], Y - c[1]) - r
    scheme, stages = ACCURACY[accuracy]
    V, _ = solve_phi(phi0, None, np.full(X.shape, w[0]), np.full(X.shape, w[1]), s, (h, h), 45.0,
                     scheme, stages)
    exact = disk_time(X, Y, c, r, w, s)
    inner = (np.abs(X - 50) < 40) & (np.abs(Y - 50) < 40) & (exact < 30) & (phi0 > 0)
    e = np.abs(V - exact)[inner]
    return e.mean(), e.max()


# Observed orders (mean error h = 2 m → 1 m, docs/benchmarks-history.md): low 1.3, medium 2.2, high 3.2,
# very_high 4.0; each asserted within ±0.3 (a scheme that lost an order, or data that flatter it,
# leaves the interval).
ORDERS = {"low": (1.0, 1.6), "medium": (1.9, 2.5), "high": (2.9, 3.5), "very_high": (3.7, 4.3)}


def test_error_per_accuracy_and_observed_order():
    errs = {acc: (_disk_errors(50, acc), _disk_errors(100, acc)) for acc in ACCURACY}
    orders = {}
    for acc, ((m1, x1), (m2, x2)) in errs.items():
        orders[acc] = np.log2(m1 / m2)
        print(f"{acc:9s} L1 h=2: {m1:.2e} h=1: {m2:.2e} order {orders[acc]:.2f}  max {x1:.2e} {x2:.2e}")
        lo, hi = ORDERS[acc]
        assert lo <= orders[acc] <= hi, (acc, orders[acc])
    fine = {acc: e[1][0] for acc, e in errs.items()}
    assert fine["low"] > fine["medium"] > fine["high"] > fine["very_high"]
    assert fine["very_high"] < 1e-3 and fine["low"] > 0.1


@pytest.mark.parametrize("accuracy", ["medium", "very_high"])
def test_narrow_band_does_not_change_result(accuracy):
    """The default narrow band (cells 20 cells behind the front freeze, φ0 clamped
    tasks.solve.mttr.ahead_cells(steps) cells ahead of it) vs updating every cell of the
    unclamped problem."""
    X, Y, h = centres(200)
    c, r, w, s = (50.0, 50.0), 10.0, (0.5, 0.2), 1.0
    target = np.hypot(X - c[0], Y - c[1]) <= r
    flow = (np.full(X.shape, w[0]), np.full(X.shape, w[1]))
    Vb = mttr(target, flow, spacing=h, control=s, horizon=60, accuracy=accuracy)
    Vf = mttr(target, flow, spacing=h, control=s, horizon=60, accuracy=accuracy, band=None,
              ahead=None)
    assert (np.isfinite(Vb) == np.isfinite(Vf)).all()
    f = np.isfinite(Vf)
    diff = np.abs(Vb[f] - Vf[f]).max()
    ok = f & (Vf < 55)
    scheme_err = np.abs(Vf[ok] - disk_time(X, Y, c, r, w, s)[ok]).mean()
    print("band vs full: max |dV|", diff, "scheme mean error", scheme_err)
    assert diff <= 0.01 * scheme_err
    # a narrow band does change the answer: the test can see the difference
    Vn = mttr(target, flow, spacing=h, control=s, horizon=60, accuracy=accuracy, band=2)
    g = np.isfinite(Vn) & f
    assert np.abs(Vn[g] - Vf[g]).max() > 0.05
    # ... and so does a clamp too close ahead of the front (10 cells → C = 8 m = 16 cells)
    Va = mttr(target, flow, spacing=h, control=s, horizon=60, accuracy=accuracy, band=None,
              ahead=10)
    assert np.abs(Va[f] - Vf[f]).max() > 1e-7


def test_rectangular_cells_and_flow_direction():
    """dy != dx and the sign of each flow component: straight out from the faces of a square
    target, V = d / (s − w·n) with n the face's outward normal (w pushing away slows)."""
    dy, dx, n_y, n_x = 0.5, 1.0, 200, 100
    yy, xx = np.indices((n_y, n_x))
    X, Y = (xx + 0.5) * dx, (yy + 0.5) * dy
    target = (X > 40) & (X < 60) & (Y > 40) & (Y < 60)
    w, s = (0.3, -0.2), 1.0
    V = mttr(target, (np.full(X.shape, w[0]), np.full(X.shape, w[1])), spacing=(dy, dx),
             control=s, horizon=40, accuracy="very_high")
    row, col = 100, 50  # y = 50.25 m, x = 50.5 m: through the middle of the square
    east = X[row] > 62
    west = X[row] < 38
    north = Y[:, col] > 62
    south = Y[:, col] < 38
    cases = [(V[row, east], (X[row, east] - 60) / (s - w[0])),
             (V[row, west], (40 - X[row, west]) / (s + w[0])),
             (V[north, col], (Y[north, col] - 60) / (s - w[1])),
             (V[south, col], (40 - Y[south, col]) / (s + w[1]))]
    for got, exact in cases:
        inside = exact < 20  # farther out the corner fans (first order) reach the centre line
        assert inside.sum() >= 10
        np.testing.assert_allclose(got[inside], exact[inside], atol=0.02)
        assert np.isinf(got[exact > 41]).all()
