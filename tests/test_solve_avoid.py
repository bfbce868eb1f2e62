"""Reach–avoid: V around an obstacle is the geometric shortest detour divided by the speed."""

from __future__ import annotations

import numpy as np

from tasks.solve import mttr


def _seg_hits_box(p, q, box):
    """Does segment p–q pass through the open box (x0, x1, y0, y1)? (sampled densely)"""
    t = np.linspace(0, 1, 2001)[:, None]
    pts = p + t * (q - p)
    x0, x1, y0, y1 = box
    return bool(np.any((pts[:, 0] > x0 + 1e-9) & (pts[:, 0] < x1 - 1e-9) & (pts[:, 1] > y0 + 1e-9) & (pts[:, 1] < y1 - 1e-9)))


def _nearest_in_box(p, box):
    x0, x1, y0, y1 = box
    return np.array([np.clip(p[0], x0, x1), np.clip(p[1], y0, y1)])


def shortest_detour(p, target_box, plate):
    """Euclidean shortest path from p to the target box avoiding the plate rectangle: straight
    if unobstructed, else via the plate's two top or two bottom corners (visibility graph of a
    convex obstacle with the target on the far side)."""
    p = np.asarray(p, float)
    q = _nearest_in_box(p, target_box)
    if not _seg_hits_box(p, q, plate):
        return float(np.hypot(*(q - p)))
    x0, x1, y0, y1 = plate
    best = np.inf
    for yc in (y0, y1):
        a, b = np.array([x0, yc]), np.array([x1, yc])
        q = _nearest_in_box(b, target_box)
        best = min(best, np.hypot(*(a - p)) + np.hypot(*(b - a)) + np.hypot(*(q - b)))
    return float(best)


def plate_problem(n, accuracy="very_high", method="levelset"):
    """Reach–avoid behind a plate, a 100 m square on an n × n grid: (V, V without the plate, the plate,
    relative errors against the shortest detour at five points, V - V_free there)."""
    L, s = 100.0, 1.0
    h = L / n
    yy, xx = np.indices((n, n))
    X, Y = (xx + 0.5) * h, (yy + 0.5) * h
    target_box = (70.0, 74.0, 46.0, 54.0)
    plate = (50.0, 52.0, 25.0, 75.0)
    target = (X > target_box[0]) & (X < target_box[1]) & (Y > target_box[2]) & (Y < target_box[3])
    avoid = (X > plate[0]) & (X < plate[1]) & (Y > plate[2]) & (Y < plate[3])
    zero = np.zeros((n, n))
    V = mttr(target, (zero, zero), spacing=h, control=s, horizon=150, avoid=avoid, accuracy=accuracy, method=method)
    V_free = mttr(target, (zero, zero), spacing=h, control=s, horizon=150, accuracy=accuracy, method=method)
    errs, gains = [], []
    for px, py in [(30.0, 50.0), (20.0, 40.0), (40.0, 60.0), (35.0, 30.0), (44.0, 50.0)]:
        ix, iy = int(px / h), int(py / h)
        exact = shortest_detour((X[iy, ix], Y[iy, ix]), target_box, plate) / s
        errs.append((V[iy, ix] - exact) / exact)
        gains.append(V[iy, ix] - V_free[iy, ix])
    return V, V_free, avoid, np.array(errs), np.array(gains)


def test_plate_obstacle_detour_length_over_speed():
    """Points behind a plate: V = (shortest path around the plate)/s. The front diffracts at
    the plate's corners, which costs first-order error (like any corner), so the test checks
    the error at h = 0.5 m and that it halves from h = 1 m."""
    V1, Vf1, avoid1, e1, g1 = plate_problem(100)
    V2, Vf2, avoid2, e2, g2 = plate_problem(200)
    print("relative detour errors h=1", np.round(e1, 4), "h=0.5", np.round(e2, 4), "extra s", np.round(g2, 1))
    assert np.isinf(V2[avoid2]).all()
    assert (V2 >= Vf2 - 0.01).all()  # the constraint only lengthens (up to the scheme's rounding)
    assert np.abs(e2).max() < 0.03
    assert np.abs(e1).max() / np.abs(e2).max() > 1.6  # first-order convergence to the detour
    assert g2.min() > 5.0  # the obstacle really lengthens V (by 7.8 to 30 s for these points)


def test_wall_with_gap_forces_path_through_gap():
    n, h, s = 80, 1.0, 0.8
    yy, xx = np.indices((n, n))
    X, Y = (xx + 0.5) * h, (yy + 0.5) * h
    target = (X > 60) & (X < 64) & (Y > 38) & (Y < 42)
    avoid = (X > 40) & (X < 42) & ~((Y > 10) & (Y < 14))  # wall x in [40,42], gap y in [10,14]
    zero = np.zeros((n, n))
    V = mttr(target, (zero, zero), spacing=h, control=s, horizon=200, avoid=avoid, accuracy="very_high")
    # from (20.5, 40.5): to the gap's left corner (40, 14), across to (42, 14), then to the
    # target's nearest point (60, 38)
    p = np.array([20.5, 40.5])
    length = np.hypot(*(np.array([40, 14]) - p)) + 2.0 + np.hypot(18.0, 24.0)
    got = V[40, 20]
    print("wall-gap detour", got, length / s)
    assert abs(got - length / s) / (length / s) < 0.05  # two diffracting corners at h = 1 m (3.4 %)
    assert np.isinf(V[avoid]).all() and V[40, 20] > 1.4 * np.hypot(60 - 20.5, 38 - 40.5) / s
