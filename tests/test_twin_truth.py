"""The twin's synthetic truth is physics, not the analysis's basis: in a straight reach its
velocity follows Manning's uniform flow across a shoaling section (u ∝ h^(2/3)), it carries the
configured discharge through every section, and its tide is ``tide_lag_min`` late."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tasks.grid import Grid
from tasks.ingest import synthetic
from tasks.ingest.region import OpenSection, RegionConfig, stylised_region_path
from tasks.simulate import twin


def straight_channel():
    nx, ny, dx = 30, 80, 10.0
    grid = Grid.from_bounds((0.0, 0.0, nx * dx, ny * dx), dx, "EPSG:32610")
    water = np.zeros((ny, nx), dtype=bool)
    water[:, 5:25] = True  # 200 m wide, north-south, open at both ends
    sections = (OpenSection("south", (150.0, 0.0), -1.0), OpenSection("north", (150.0, ny * dx), 1.0))
    return grid, water, sections


def test_straight_reach_follows_mannings_uniform_flow():
    grid, water, sections = straight_channel()
    spec = twin.TruthSpec()
    h = twin.truth_depth(water, grid, spec, 6.0)
    psi = twin.friction_streamfunction(water, grid, sections, h)
    u, v = synthetic.unit_velocity(psi, grid, 1.0, water)
    v = v / h
    row = 40  # mid-reach: uniform flow, no along-channel change
    prof = v[row, 5:25]
    want = h[row, 5:25] ** (2.0 / 3.0)
    want = want / np.sum(h[row, 5:25] * want) * np.sum(h[row, 5:25] * prof)  # same discharge
    np.testing.assert_allclose(prof, want, rtol=0.02)
    assert prof.max() / prof.min() > 1.5  # real shear: the bank cells are much slower (1.5 m vs ~8 m deep)
    # the unit discharge crosses every row: sum of h v dx = 1 m³/s
    q_rows = np.nansum(h * v, axis=1) * grid.dx
    np.testing.assert_allclose(q_rows[2:-2], 1.0, rtol=1e-3)


def test_fork_truth_carries_the_shares_and_the_tide_lag():
    region = RegionConfig.load(stylised_region_path())
    region = replace(region, synthetic=replace(region.synthetic, model_resolution_m=20.0))
    names = [s.name for s in region.synthetic.sections]
    spec = twin.TruthSpec(shares=((names[1], 0.6), (names[2], 0.4)), tide_lag_min=30.0)
    grid, water, times, u, v = twin.synthetic_truth(region, "2026-06-03", spec)
    h = twin.truth_depth(water, grid, spec, region.synthetic.depth_m)
    s = twin.truth_region(region, spec).synthetic
    psi = twin.friction_streamfunction(water, grid, s.sections, h)
    labels, bank_psi, matched = synthetic.bank_values(water, grid, s.sections)
    # psi jumps by each section's discharge across it: the flux through its grid-edge cells
    uu, vv = synthetic.unit_velocity(psi, grid, 1.0, water)
    ny, nx = water.shape
    for sec in s.sections:
        cells = matched[sec.name]
        iy = {c[0] for c in cells}
        ix = {c[1] for c in cells}
        if len(iy) == 1:  # a section on the south or north edge: flux = sum v dx
            j = iy.pop()
            flux = np.nansum([vv[j, i] for _, i in cells]) * grid.dx * (1 if j == ny - 1 else -1)
        else:  # west or east edge
            i = ix.pop()
            flux = np.nansum([uu[jj, i] for jj, _ in cells]) * grid.dy * (1 if i == nx - 1 else -1)
        assert flux == pytest.approx(sec.outflow_share, abs=0.03)
    q = synthetic.discharge(s, times - 1800.0)
    ratio = u[:, water][:, 100] / q
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-9)  # the whole field follows Q(t - 30 min)


def test_a_truth_file_is_read_back_onto_the_model_grid(tmp_path):
    """Any file ingest reads can be the twin's truth: a written truth comes back on the model
    grid at the forecast's times (between the file's steps: linear in time)."""
    from tasks.assimilate.feedback import write_cf_grid

    region = RegionConfig.load(stylised_region_path())
    region = replace(region, synthetic=replace(region.synthetic, model_resolution_m=20.0))
    grid, water, times, u, v = twin.synthetic_truth(region, "2026-06-03", twin.TruthSpec())
    path = write_cf_grid(tmp_path / "truth.nc", grid, times, u, v, attrs={"title": "truth"})
    half = times[:-1] + 1800
    uu, vv = twin.truth_file_flow(path, region, half)
    np.testing.assert_allclose(uu[:, water], 0.5 * (u[:-1] + u[1:])[:, water], atol=1e-5)  # float32 file
    np.testing.assert_allclose(vv[:, water], 0.5 * (v[:-1] + v[1:])[:, water], atol=1e-5)
