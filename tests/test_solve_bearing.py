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


def _brute_bearing(V, dy, dx):
    """Cell by cell: central differences where both neighbours give finite ones, one-sided where
    one does; NaN at V = 0, inf, or |∇V| ≤ 1e-12 of the largest."""
    ny, nx = V.shape

    def partial(iy, ix, oy, ox, h):
        d = []
        for s in (1, -1):
            jy, jx = iy + s * oy, ix + s * ox
            if 0 <= jy < ny and 0 <= jx < nx:
                g = (V[jy, jx] - V[iy, ix]) / h if s > 0 else (V[iy, ix] - V[jy, jx]) / h
                d.append(g if np.isfinite(g) else None)
            else:
                d.append(None)
        f, b = d
        return 0.5 * (f + b) if f is not None and b is not None else (f if f is not None else (b if b is not None else np.nan))

    g = np.full((ny, nx, 2), np.nan)
    with np.errstate(invalid="ignore"):
        for iy in range(ny):
            for ix in range(nx):
                if np.isfinite(V[iy, ix]):
                    g[iy, ix] = partial(iy, ix, 0, 1, dx), partial(iy, ix, 1, 0, dy)
    mag = np.hypot(g[..., 0], g[..., 1])
    scale = np.nanmax(mag) if np.isfinite(mag).any() else 0.0
    out = np.degrees(np.arctan2(-g[..., 0], -g[..., 1])) % 360.0
    out[~np.isfinite(V) | (V == 0) | ~np.isfinite(mag) | (mag <= 1e-12 * scale)] = np.nan
    return out


def test_bearing_equals_the_cell_by_cell_rule():
    rng = np.random.default_rng(3)
    for _ in range(30):
        ny, nx = rng.integers(1, 10, 2)
        V = rng.uniform(0.0, 10.0, (ny, nx))
        V[rng.random((ny, nx)) < 0.3] = np.inf
        V[rng.random((ny, nx)) < 0.1] = 0.0
        dy, dx = rng.uniform(0.5, 3.0, 2)
        b, want = bearing(V, (dy, dx)), _brute_bearing(V, dy, dx)
        assert np.array_equal(np.isnan(b), np.isnan(want))
        assert np.allclose(b[~np.isnan(b)], want[~np.isnan(want)], rtol=0, atol=1e-9)
