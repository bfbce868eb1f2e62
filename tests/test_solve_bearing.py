"""Bearing from an analytic V: compass degrees of −∇V, NaN where undefined."""

from __future__ import annotations

import numpy as np

from tasks.solve import bearing, mttr


def test_cone_points_to_its_apex():
    ny, nx, dy, dx = 40, 50, 2.0, 1.0
    yy, xx = np.indices((ny, nx))
    X, Y = (xx + 0.5) * dx, (yy + 0.5) * dy
    c = (20.25, 41.5)
    V = np.hypot(X - c[0], Y - c[1]) / 0.7
    b = bearing(V, (dy, dx))
    expected = np.degrees(np.arctan2(c[0] - X, c[1] - Y)) % 360
    far = np.hypot(X - c[0], Y - c[1]) > 6
    d = np.abs(b[far] - expected[far])
    d = np.minimum(d, 360 - d)
    assert d.max() < 1.0
    assert np.isfinite(b[far]).all()


def test_compass_convention_and_nan_rules():
    yy, xx = np.indices((6, 7)).astype(float)
    assert np.allclose(bearing(10.0 - xx, 1.0), 90.0)  # V falls toward +x: head east
    assert np.allclose(bearing(10.0 - yy, 1.0), 0.0)  # V falls toward +y: head north
    assert np.allclose(bearing(10.0 + yy, 1.0), 180.0)
    assert np.allclose(bearing(10.0 + xx, 1.0), 270.0)
    V = 10.0 - xx
    V[2, 3] = 0.0
    V[4, :] = np.inf
    b = bearing(V, 1.0)
    assert np.isnan(b[2, 3]) and np.isnan(b[4]).all()
    assert np.isfinite(b[3, :]).all()  # one-sided differences next to the inf row
    assert np.isnan(bearing(np.full((5, 5), 3.0), 1.0)).all()  # ∇V = 0


def test_bearing_of_solved_map_points_to_target():
    n = 60
    yy, xx = np.indices((n, n))
    target = np.hypot(xx - 30, yy - 30) < 4
    z = np.zeros((n, n))
    V = mttr(target, (z, z), spacing=1.0, control=1.0, horizon=60)
    b = bearing(V, 1.0)
    expected = np.degrees(np.arctan2(30 - xx, 30 - yy)) % 360
    ring = (np.hypot(xx - 30, yy - 30) > 8) & (np.hypot(xx - 30, yy - 30) < 25)
    d = np.abs(b[ring] - expected[ring])
    d = np.minimum(d, 360 - d)
    # the mask disk is a staircase polygon, whose distance field is not exactly radial
    assert d.max() < 6.0 and d.mean() < 2.0
