"""Signed distance of a cell mask: zero set on cell faces, checked against brute force."""

from __future__ import annotations

import numpy as np
import pytest

from tasks.solve.signed_distance import signed_distance


def brute(mask, dy, dx):
    """min over the squares of the other set of the point-to-square distance (O(n²))."""
    yy, xx = np.indices(mask.shape)
    out = np.empty(mask.shape)
    for iy, ix in np.ndindex(mask.shape):
        other = mask != mask[iy, ix]
        ey = np.maximum(np.abs(yy[other] - iy) * dy - 0.5 * dy, 0)
        ex = np.maximum(np.abs(xx[other] - ix) * dx - 0.5 * dx, 0)
        d = np.hypot(ey, ex).min()
        out[iy, ix] = -d if mask[iy, ix] else d
    return out


def test_half_plane_and_rectangle_are_exact():
    m = np.zeros((10, 12), bool)
    m[:, :4] = True
    sd = signed_distance(m, (1.0, 2.0))
    expected = ((np.arange(12) + 0.5) * 2.0 - 8.0)[None, :].repeat(10, 0)  # face at x = 8 m
    assert np.allclose(sd, expected, atol=1e-12)
    r = np.zeros((15, 15), bool)
    r[5:9, 4:11] = True
    assert np.allclose(signed_distance(r, (1.5, 1.0)), brute(r, 1.5, 1.0), atol=1e-12)


def test_random_masks_against_brute_force():
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(20):
        m = rng.random((13, 11)) < rng.uniform(0.05, 0.6)
        if m.all() or not m.any():
            continue
        dy, dx = rng.uniform(0.5, 2.0, 2)
        err = np.abs(signed_distance(m, (dy, dx)) - brute(m, dy, dx)) / max(dy, dx)
        worst = max(worst, err.max())
        # cells next to the boundary are exactly half a cell from it (faces, not centres)
        sd = signed_distance(m, (dy, dx))
        edge_x = m[:, :-1] != m[:, 1:]
        assert np.all(np.abs(np.abs(sd[:, :-1][edge_x]) - 0.5 * dx) <= 1e-12 + 0.5 * abs(dx - dy))
    print("worst |sd - brute| in cells", worst)
    assert worst < 1e-12


def test_degenerate_masks_stay_finite():
    assert (signed_distance(np.ones((4, 5), bool), (1.0, 1.0)) < 0).all()
    assert (signed_distance(np.zeros((4, 5), bool), (1.0, 1.0)) > 0).all()


def river(ny, nx, width):
    """A meandering channel (True = water) of ``width`` cells: land is its complement."""
    yy, xx = np.indices((ny, nx))
    centre = 0.5 * ny + 0.3 * ny * np.sin(2 * np.pi * xx / nx)
    return np.abs(yy - centre) < 0.5 * width


def test_capped_equals_the_clamped_exact_distance():
    """cap= is the clamp ψ starts from, bit for bit: on random masks (sparse and dense, unequal
    spacings, caps from below half a cell to past the grid) and on a river and its land."""
    rng = np.random.default_rng(1)
    masks = [rng.random((rng.integers(2, 40), rng.integers(2, 40))) < rng.uniform(0.002, 0.9) for _ in range(40)]
    masks += [river(37, 53, 5), ~river(37, 53, 5), np.zeros((6, 7), bool), np.ones((6, 7), bool)]
    for m in masks:
        dy, dx = rng.uniform(0.3, 3.0, 2)
        for cap in (0.2 * min(dy, dx), 3.0 * max(dy, dx), rng.uniform(0.5, 10.0) * dx, 1e9):
            expected = np.clip(signed_distance(m, (dy, dx)), -0.5 * min(dy, dx), cap)
            got = signed_distance(m, (dy, dx), cap=cap)
            assert np.array_equal(got, expected), (m.shape, dy, dx, cap)
    with pytest.raises(ValueError, match="cap must be a positive distance"):
        signed_distance(masks[0], (1.0, 1.0), cap=0.0)
