"""The narrow band ahead of the front (tasks.solve.mttr.clamp_ahead + the dormant tiles of
tasks.solve.levelset): skipping the cells that are still flat at the clamp level changes no
bit of V, on problems where tiles sleep at the start and wake up during the solve."""

from __future__ import annotations

import numpy as np
import pytest

from tasks.solve import levelset, mttr
from tasks.solve.mttr import ACCURACY, ahead_level, clamp_ahead, kept_exact, solve_phi
from tasks.solve.signed_distance import signed_distance


def _problem():
    """120 x 150 cells of 1 m x 0.8 m: a small target, an island on the way, a swirling flow."""
    ny, nx = 120, 150
    dy, dx = 1.0, 0.8
    yy, xx = np.indices((ny, nx))
    target = np.hypot(yy - 30, xx - 40) <= 6
    avoid = (np.abs(yy - 60) < 5) & (np.abs(xx - 75) < 12)
    u = 0.4 * np.sin(yy / 17.0)
    v = 0.3 * np.cos(xx / 23.0)
    phi0 = signed_distance(target, (dy, dx))
    g = -signed_distance(avoid, (dy, dx))
    phi0 = np.maximum(phi0, g)
    return phi0, g, u, v, (dy, dx)


def _dormant_at_start(phi0, g, band, flat):
    shape = (-(-phi0.shape[0] // levelset.TILE), -(-phi0.shape[1] // levelset.TILE))
    G = levelset.GHOST
    pad = np.zeros((phi0.shape[0] + 2 * G, phi0.shape[1] + 2 * G))
    pad[G:-G, G:-G] = phi0
    hot, awake = np.zeros(shape, np.uint8), np.zeros(shape, np.uint8)
    free = np.zeros(shape, np.int64)
    asleep = levelset.tiles_init(pad, g, True, band, flat, hot, awake, free)
    return asleep, int(awake.sum()), awake.size


@pytest.mark.parametrize("accuracy", sorted(ACCURACY))
def test_skipping_flat_cells_is_exact(accuracy):
    phi0, g, u, v, spacing = _problem()
    flat = ahead_level(spacing, 10 if accuracy in ("low", "high") else 14)  # 12 m / 16 m
    pc, gc = clamp_ahead(phi0, g, flat)
    band = 20.0 * max(spacing)
    asleep, n_awake, n_tiles = _dormant_at_start(pc, gc, band, flat)
    assert asleep > 0.5 * phi0.size and n_awake < 0.5 * n_tiles
    scheme, stages = ACCURACY[accuracy]
    for parallel in (False, True):
        Vs, ns = solve_phi(pc, gc, u, v, 0.9, spacing, 80.0, scheme, stages, band=band, flat=flat,
                           parallel=parallel)
        Vf, nf = solve_phi(pc, gc, u, v, 0.9, spacing, 80.0, scheme, stages, band=band,
                           parallel=parallel)
        assert ns == nf
        # the front crossed most of the grid: tiles woke up on the way
        assert np.isfinite(Vs).sum() > 0.6 * phi0.size
        assert np.array_equal(np.isfinite(Vs), np.isfinite(Vf))
        if parallel and scheme == 5:  # other chunk boundaries: last bits (levelset docstring)
            f = np.isfinite(Vf)
            assert np.abs(Vs[f] - Vf[f]).max() <= 1e-12
        else:
            assert np.array_equal(Vs, Vf)


def test_clamp_level_is_just_far_enough_ahead_and_kept_exact_by_the_rk_stages():
    from fractions import Fraction

    for spacing in ((1.0, 0.8), (0.1, 0.1), (0.3, 2.5), (7.0, 7.0), (0.2, 0.2), (0.4975, 0.4975)):
        for cells in (10, 31.3, 40, 48):
            C = ahead_level(spacing, cells)
            want = cells * max(spacing)
            assert want <= C <= 1.016 * want
            for a, b in ((0.0, 1.0), (0.75, 0.25), (1.0 / 3.0, 2.0 / 3.0), (0.5, 0.5)):
                assert a * C + b * C == C  # the RK stages keep flat cells exactly flat
                assert float(Fraction(a) * Fraction(C) + Fraction(b * C)) == C  # fma(a, C, b·C)
    # the check can fail: many values are not kept exact by (1/3, 2/3)
    bad = [c for c in np.linspace(1.0, 2.0, 101) if not kept_exact(float(c))]
    assert len(bad) > 20 and not kept_exact(1.05)


def test_ahead_changes_v_far_less_than_the_scheme_error_with_avoid():
    """Reach–avoid through the public API: default clamp vs none, same frozen band (267 steps;
    a clamp 32 cells ahead changes V by 1e-5 s here, at the west edge)."""
    phi0, g, u, v, (dy, dx) = _problem()
    yy, xx = np.indices(phi0.shape)
    target = np.hypot(yy - 30, xx - 40) <= 6
    avoid = (np.abs(yy - 60) < 5) & (np.abs(xx - 75) < 12)
    kw = dict(spacing=(dy, dx), control=0.9, horizon=80.0, avoid=avoid, accuracy="very_high")
    Vd = mttr(target, (u, v), **kw)
    Vn = mttr(target, (u, v), ahead=None, **kw)
    assert np.array_equal(np.isfinite(Vd), np.isfinite(Vn))
    f = np.isfinite(Vn)
    assert f.sum() > 0.5 * f.size
    assert np.abs(Vd[f] - Vn[f]).max() <= 1e-6
    V32 = mttr(target, (u, v), ahead=32, **kw)  # the test can see a clamp too close
    assert np.abs(V32[f] - Vn[f]).max() > 1e-6


@pytest.mark.parametrize("ahead", [0, 5, -3, float("nan"), float("inf"), True, "far"])
def test_bad_ahead_is_named(ahead):
    target = np.zeros((8, 8), bool)
    target[3:5, 3:5] = True
    flow = (np.zeros((8, 8)), np.zeros((8, 8)))
    with pytest.raises(ValueError, match="ahead"):
        mttr(target, flow, spacing=1.0, control=1.0, horizon=5.0, ahead=ahead)


def test_solve_phi_refuses_unclamped_data_or_an_inexact_level():
    phi0, g, u, v, spacing = _problem()
    flat = ahead_level(spacing, 14)
    pc, gc = clamp_ahead(phi0, g, flat)
    with pytest.raises(ValueError, match="clamped"):
        solve_phi(phi0, gc, u, v, 0.9, spacing, 5.0, 5, 3, flat=flat)
    with pytest.raises(ValueError, match="clamp level"):
        solve_phi(np.minimum(pc, 10.5), gc, u, v, 0.9, spacing, 5.0, 5, 3, flat=10.5 * 1.05)
