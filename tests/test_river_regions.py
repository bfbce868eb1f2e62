"""The checks before shipping on regions of our own making (tests/rivers): a straight reach
ships clean, a meander whose centre lane runs through its island and one whose island is
missing from T_shore are refused before anything is solved, a fork (not Walnut Grove) ships
both branches, a fast river is warned about with the share of its water that an analytic
bound says cannot reach the centre, and the path-width advice names a resolution at which the
path is wide enough.

The pipeline is the real one: synthetic forecast through the cache, rasterised GeoPackage
layers, phases, solve jobs, then tasks.solve.checks.check_run — what ``daily`` runs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hardware.regions import path_water
from tasks.ingest.inputs import variant_masks_at
from tasks.ingest.path_width import MIN_CELLS, path_width_warnings, variant_width
from tasks.ingest.region import RegionConfig
from tasks.ingest.stage import obtain_forecast, prepare_inputs
from tasks.solve.checks import PolicyRefused, check_run
from tasks.solve.jobs import solve_policy_job
from tests import rivers


def pipeline(region_path, tmp_path, resolution=None):
    """Inputs, policy paths and the run's warnings (as daily collects them)."""
    region = RegionConfig.load(region_path)
    fc = obtain_forecast(str(region_path), rivers.DATE, None, str(tmp_path / "cache"))
    out = prepare_inputs(str(region_path), fc["path"], rivers.DATE, resolution, None, str(tmp_path / "run"),
                         forecast_sha256=fc["sha256"])
    paths = [solve_policy_job(out["inputs_path"], p["name"], v, region.policy, tmp_path / "pol")["path"]
             for v in out["variants"] for p in out["phases"]]
    warnings = out["warnings"] + check_run(out["inputs_path"], paths, out["variants"], **region.checks.to_dict())
    return out, paths, warnings


def test_a_straight_reach_ships_without_a_warning(tmp_path):
    out, paths, warnings = pipeline(rivers.straight_reach(tmp_path / "r"), tmp_path)
    assert len(paths) == 4 and warnings == []


def test_a_centre_lane_through_the_island_is_refused_before_solving(tmp_path):
    with pytest.raises(PolicyRefused, match=r"path variant 'main': its centre strip T_center lies on land .*"
                                            r"path_variants\.main\.t_center"):
        pipeline(rivers.meander_with_island(tmp_path / "m", lane="through"), tmp_path)
    assert not (tmp_path / "pol").exists() or not list((tmp_path / "pol").glob("*.nc"))


def test_an_island_missing_from_t_shore_is_refused(tmp_path):
    with pytest.raises(PolicyRefused, match=r"touch land that is not in T_shore .*path_variants\.main\.t_shore"):
        pipeline(rivers.meander_with_island(tmp_path / "m", lane="around"), tmp_path)


def test_a_fork_that_is_not_walnut_grove_ships_both_branches(tmp_path):
    out, paths, warnings = pipeline(rivers.fork(tmp_path / "f"), tmp_path)
    assert sorted(out["variants"]) == ["east", "west"] and len(paths) == 4
    assert not [w for w in warnings if "cannot reach the centre" in w or "refused" in w]


def test_a_fast_river_is_warned_with_the_share_that_cannot_reach_the_centre(tmp_path):
    """Uniform current U = 2 m/s along the reach, control s = a_center − b_center = 0.5 m/s
    (steady flow: δ = 0), centre strip ending at x_end. With U > s no drifter makes way
    upstream, so the centre is out of reach from everywhere below x_end; above it, heading
    upstream at the best angle, a drifter d metres beside the strip is carried at least
    d·sqrt(U² − s²)/s downstream before it gets there, so it misses the strip when it starts
    closer than that to x_end. The share of such cells in the path's water is the independent
    truth; the check's number (rounded to 1 %) must match it within the solver's discretisation
    (accuracy "high": 3 of 780 cells differ)."""
    region_path = rivers.fast_river(tmp_path / "f", u_m_s=2.0)
    out, paths, warnings = pipeline(region_path, tmp_path)
    lines = [w for w in warnings if "cannot reach the centre" in w]
    assert len(lines) == len(paths)
    import xarray as xr

    ds = xr.open_dataset(out["inputs_path"])
    x, y = ds["x"].values, ds["y"].values
    c = path_water(ds["t_shore_main"].values.astype(bool), ds["avoid_main"].values.astype(bool),
                   ds["water"].values.astype(bool))
    tc = ds["t_center_main"].values.astype(bool)
    rows = np.nonzero(tc.any(axis=1))[0]
    y_lo, y_hi = y[rows.min()] - 5.0, y[rows.max()] + 5.0          # the strip's faces (10 m cells)
    yy, xx = np.meshgrid(y, x, indexing="ij")
    d = np.where(yy < y_lo, y_lo - yy, np.where(yy > y_hi, yy - y_hi, 0.0))
    u, s = 2.0, 0.5
    x_end = rivers.X0 + rivers.FAST_STRIP_END
    unreachable = c & ((xx > x_end) | ((d > 0) & (x_end - xx < d * math.sqrt(u * u - s * s) / s)))  # at centres
    truth = unreachable.sum() / c.sum()
    shares = [float(w.split(": ")[1].split(" %")[0]) for w in lines]
    assert all(abs(sh - 100 * truth) <= 1.0 for sh in shares), (shares, 100 * truth)   # measured: 49.0 vs 48.6
    assert lines[0].endswith("against this flow with 0.6 m/s thrust (above checks.max_unreachable_share = 10 %)")


def test_the_path_width_advice_names_a_resolution_that_passes(tmp_path):
    """A reach 50 m wide keeps 20 m of path water between its 15 m bank bands: 2 cells at
    10 m. The advice must name a cell size at which the same layers, rasterised again, give a
    path at least MIN_CELLS wide — and a path the lanes close must not be sent to a finer grid."""
    region = RegionConfig.load(rivers.straight_reach(tmp_path / "r", width=50.0, name="narrow"))
    coarse = variant_masks_at(region, 10.0)
    assert variant_width(coarse, "main") == pytest.approx(2.0)
    (line,) = path_width_warnings(coarse, ["main"], 10.0, remask=lambda cell: variant_masks_at(region, cell))
    assert line.startswith("path variant 'main': its water narrows to 2.0 cells (20 m) at 10 m cells")
    cell = float(line.split("resolution_m ")[1].split(":")[0])
    assert cell < 10.0 and variant_width(variant_masks_at(region, cell), "main") >= MIN_CELLS
    closed = RegionConfig.load(rivers.straight_reach(tmp_path / "c", width=50.0, name="closed", weir_at=300.0))
    (shut,) = path_width_warnings(variant_masks_at(closed, 10.0), ["main"], 10.0,
                                  remask=lambda cell: variant_masks_at(closed, cell))
    assert "narrows to 0.0 cells" in shut and "the lanes (T_shore, the avoid set) close the path" in shut
    assert "resolution_m" not in shut
