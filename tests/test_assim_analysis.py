"""The analysis stays physical by construction (divergence-free to rounding, no flux through
banks, NaN on land), recovers a branch-split error from observations of the truth, leaves the
forecast alone without data, and its prior does not correlate across land."""

from __future__ import annotations


import numpy as np
import pandas as pd
import pytest

from tasks.assimilate import analysis as A
from tasks.grid import Grid
from tasks.ingest import synthetic
from tests.assim_support import split_world

DATE = "2026-06-03"


@pytest.fixture(scope="module")
def setup():
    return split_world(DATE)


def observe(grid, water, tt, truth, n=300, noise=0.02, seed=0, where=None):
    rng = np.random.default_rng(seed)
    iy, ix = np.nonzero(water if where is None else where)
    k = rng.integers(0, len(iy), n)
    x = grid.x[ix[k]] + rng.uniform(-0.3, 0.3, n) * grid.dx
    y = grid.y[iy[k]] + rng.uniform(-0.3, 0.3, n) * grid.dy
    t0, t1 = tt[0].astype(np.int64), tt[-1].astype(np.int64)
    ot = rng.uniform(t0 + 3 * 3600e9, t1 - 3 * 3600e9, n).astype(np.int64).astype("datetime64[ns]")
    Wm, ok = A.point_weights(grid, water, x, y)
    uo, vo = A.background_at(truth[0], truth[1], tt, Wm, ot)
    return pd.DataFrame({"time": pd.to_datetime(ot, utc=True), "x": x, "y": y, "u": uo + rng.normal(0, noise, n),
                         "v": vo + rng.normal(0, noise, n), "u_err": noise, "v_err": noise})


def test_correction_is_divergence_free_tangential_at_banks_and_dry_on_land(setup):
    region, grid, water, tt, fc, truth = setup
    an = A.analyse(*fc, tt, grid, observe(grid, water, tt, truth))
    chi = an.chi
    # staggered face velocities of the correction (synthetic.face_velocity with depth 1)
    U, V = synthetic.face_velocity(chi, grid, 1.0)
    div = (U[:, 1:] - U[:, :-1]) / grid.dx + (V[1:, :] - V[:-1, :]) / grid.dy
    scale = np.abs(U).max() / grid.dx
    assert np.abs(div).max() < 1e-12 * scale  # exactly divergence-free (to rounding)
    # a face between a water cell and a land cell carries no flow
    wet = water
    land_x = wet[:, :-1] != wet[:, 1:]  # x-faces between a water and a land cell
    land_y = wet[:-1, :] != wet[1:, :]
    assert np.abs(U[:, 1:-1][land_x]).max() < 1e-9 and np.abs(V[1:-1, :][land_y]).max() < 1e-9
    ua, va, s = A.corrected(*fc, chi, an.ref_u, an.ref_v, grid)
    assert np.isnan(ua[:, ~water]).all() and np.isfinite(ua[:, water]).all()
    assert np.abs(ua - fc[0])[:, water].max() > 0.01  # it did change the flow


def test_branch_split_error_is_recovered_from_observations(setup):
    region, grid, water, tt, fc, truth = setup
    an = A.analyse(*fc, tt, grid, observe(grid, water, tt, truth, n=600))
    bg, got = an.info["bank_values_background"], an.info["bank_values_analysis"]
    # truth bank values: fit the truth's strongest field on the same potential-flow basis
    basis = A.build_basis(water, grid)
    ref_t = A.reference_flow(*truth)
    m = water.ravel()
    G = np.vstack([(basis.Su @ basis.phi)[m], (basis.Sv @ basis.phi)[m]])
    want, *_ = np.linalg.lstsq(G, np.concatenate([ref_t[0].ravel()[m], ref_t[1].ravel()[m]]), rcond=None)
    for k, b in enumerate(basis.banks):
        change_true = want[k] - bg[str(b)]
        change_got = got[str(b)] - bg[str(b)]
        assert change_got == pytest.approx(change_true, rel=0.15, abs=0.01 * np.abs(want).max())
    ua, va, _ = A.corrected(*fc, an.chi, an.ref_u, an.ref_v, grid)
    err_f = np.sqrt(np.nanmean((fc[0] - truth[0])[:, water] ** 2 + (fc[1] - truth[1])[:, water] ** 2))
    err_a = np.sqrt(np.nanmean((ua - truth[0])[:, water] ** 2 + (va - truth[1])[:, water] ** 2))
    assert err_a < 0.4 * err_f


def test_no_observation_leaves_the_forecast_and_off_water_points_are_counted(setup):
    region, grid, water, tt, fc, truth = setup
    an = A.analyse(*fc, tt, grid, observe(grid, water, tt, truth).iloc[:0])
    assert not an.chi.any() and an.info["n_obs_used"] == 0
    far = pd.DataFrame({"time": pd.to_datetime([tt[5]], utc=True), "x": [grid.x0 - 500.0], "y": [grid.y0 - 500.0],
                        "u": [1.0], "v": [0.0], "u_err": [0.1], "v_err": [0.1]})
    an = A.analyse(*fc, tt, grid, far)
    assert an.info["n_obs_off_water_or_time"] == 1 and not an.chi.any()


def test_prior_does_not_correlate_across_land():
    """Two parallel channels joined at their ends: an observation in one channel moves the
    smooth part of the correction there, not in the other channel at the same place."""
    ny, nx = 60, 21
    grid = Grid.from_bounds((0.0, 0.0, nx * 10.0, ny * 10.0), 10.0, "EPSG:32610")
    water = np.zeros((ny, nx), dtype=bool)
    water[:, 2:8] = True
    water[:, 13:19] = True
    water[:3, 2:19] = True
    water[-3:, 2:19] = True
    basis = A.build_basis(water, grid)
    times = np.array(["2026-06-03T00:00", "2026-06-03T12:00"], dtype="datetime64[ns]")
    ub = np.where(water, 0.0, np.nan)[None].repeat(2, 0)
    vb = np.where(water, 0.5, np.nan)[None].repeat(2, 0)
    vb[:, :3] = np.where(water[:3], 0.0, np.nan)
    obs = pd.DataFrame({"time": pd.to_datetime(["2026-06-03T06:00"], utc=True), "x": [grid.x[5]], "y": [grid.y[30]],
                        "u": [0.0], "v": [0.8], "u_err": [0.01], "v_err": [0.01]})
    an = A.analyse(ub, vb, times, grid, obs, settings=A.AnalysisSettings(sigma_split=1e-6, length_m=150.0, tune=False), basis=basis)
    du, dv = A.curl_cells(an.chi.ravel(), basis)
    near = np.abs(dv[28:33, 3:7]).max()
    across = np.abs(dv[28:33, 14:18]).max()
    assert near > 0.1 and across < 0.02 * near
