"""The sweep's sub-cell start (``mttr(method="sweep", boundary="subcell")``,
tasks.solve.sweep.subcell_ring) against exact answers (SPEC §3's analytic disk; a strip's
distance over speed) and against the level-set solver on the same grid."""

from __future__ import annotations

import numpy as np
import pytest

from tasks.solve import mttr
from tests.test_solve_analytic import centres, disk_time


def test_subcell_disk_error_at_or_below_the_level_set():
    """The disk mask of benchmarks/solve.py at 101² (h = 0.99 m): the faces' staircase sticks
    out of the circle, so the sweep's max error with ``boundary="faces"`` is the staircase's
    (measured 1.23 s, the level set 0.75 s); from the sub-cell boundary 0.22 s (mean 0.046 s
    against the level set's 0.100 s)."""
    c, r, w, s, horizon = (50.0, 50.0), 10.0, (0.5, 0.2), 1.0, 6.0
    X, Y, h = centres(101)
    target = np.hypot(X - c[0], Y - c[1]) <= r
    flow = (np.full(X.shape, w[0]), np.full(X.shape, w[1]))
    exact = disk_time(X, Y, c, r, w, s)
    judged = (exact <= horizon - 0.5) & ~target
    err = {}
    for name, kw in (("faces", dict(method="sweep")), ("subcell", dict(method="sweep", boundary="subcell")),
                     ("levelset", dict(method="levelset", parallel=False))):
        V = mttr(target, flow, spacing=h, control=s, horizon=horizon, **kw)
        assert (V[target] == 0).all() and np.isfinite(V[judged]).all()
        e = np.abs(V - exact)[judged]
        err[name] = (e.max(), e.mean())
    print({k: tuple(round(float(x), 3) for x in v) for k, v in err.items()})
    assert err["faces"][0] > err["levelset"][0]  # the staircase: why the option exists
    assert err["subcell"][0] <= err["levelset"][0] and err["subcell"][1] <= err["levelset"][1]


@pytest.mark.parametrize("angle", [12.0, 30.0])
def test_subcell_slanted_half_plane_at_or_below_the_level_set(angle):
    """A half-plane target {x·n ≤ 30 m} with its normal n at ``angle``° to x, sampled at the
    centres (h = 1 m): V = (x·n − 30) / (s − w·n) under the uniform flow w, judged where the
    straight path stays 10 m inside the grid. Measured max / mean |error| (s), 12° and 30°:
    faces 0.71 / 0.45 and 0.93 / 0.59 (the staircase sticks out: low by 0.43-0.57 s on
    average), sub-cell 0.13 / 0.054 and 0.15 / 0.046, level set 0.48 / 0.093 and 0.41 / 0.064."""
    X, Y, h = centres(80, L=80.0)
    n = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
    w, s = np.array([0.3, 0.1]), 1.0
    off = X * n[0] + Y * n[1] - 30.0
    target = off <= 0
    exact = np.where(target, 0.0, off / (s - w @ n))
    ex, ey = X + (w[0] - s * n[0]) * exact, Y + (w[1] - s * n[1]) * exact
    judged = ~target & (exact < 30) & (ex > 10) & (ey > 10) & (X > 10) & (X < 70) & (Y > 10) & (Y < 70)
    flow = (np.full(X.shape, w[0]), np.full(X.shape, w[1]))
    err = {}
    for name, kw in (("faces", dict(method="sweep")), ("subcell", dict(method="sweep", boundary="subcell")),
                     ("levelset", dict(method="levelset", parallel=False))):
        V = mttr(target, flow, spacing=h, control=s, horizon=40.0, **kw)
        e = np.abs(V - exact)[judged]
        err[name] = (e.max(), e.mean())
    print(angle, {k: tuple(round(float(x), 3) for x in v) for k, v in err.items()})
    assert err["faces"][1] > err["levelset"][1]
    assert err["subcell"][0] <= err["levelset"][0] and err["subcell"][1] <= err["levelset"][1]


def test_subcell_one_cell_strip_keeps_the_faces():
    """A one-cell-wide strip across the grid under a flow along it: the blur cannot see a
    feature that narrow (its ½-level vanishes), so the first ring keeps the faces' value and V
    is the distance to the strip's face over s, exactly (flow along a straight edge adds
    nothing) away from the grid's east edge (a wall, whose effect seeps upstream, with either
    boundary)."""
    X, Y, h = centres(40, L=40.0)
    target = np.zeros(X.shape, dtype=bool)
    target[20, :] = True
    s = 1.0
    flow = (np.full(X.shape, 0.3), np.zeros(X.shape))
    V = mttr(target, flow, spacing=h, control=s, horizon=30.0, method="sweep", boundary="subcell")
    exact = np.where(target, 0.0, np.abs(Y - Y[20, 0]) / s - 0.5 * h / s)
    judged = (exact < 15.0) & (X + 0.3 * exact < X.max() - 10.0)  # the wall seeps upstream
    np.testing.assert_allclose(V[judged], exact[judged], atol=1e-9)


@pytest.mark.parametrize("kw, word", [(dict(method="sweep", boundary="centres"), "boundary must be"),
                                      (dict(boundary="subcell"), "needs method='sweep'")])
def test_boundary_keyword_is_checked(kw, word):
    X, Y, h = centres(10)
    with pytest.raises(ValueError, match=word):
        mttr(X > 50, (np.zeros(X.shape), np.zeros(X.shape)), spacing=h, control=1.0, horizon=5.0, **kw)
