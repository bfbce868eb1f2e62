"""Policy dataset: contents equal the direct solves, CF attributes, byte-determinism, I/O."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace

import numpy as np
import pytest
import xarray as xr

from tasks.grid import Grid
from tasks.solve import SOLVER_VERSION, bearing, mttr
from tasks.solve.plot import plot_policy
from tasks.solve.policy import build_policy, read_policy, write_policy
from tasks.vocab import PolicyParams, TidePhase


def _inputs():
    grid = Grid("EPSG:32610", 620000.0, 4210000.0, 4.0, 4.0, 36, 28)
    yy, xx = np.indices(grid.shape)
    land = (yy < 6) | (yy >= 22) | ((xx > 14) & (xx < 18) & (yy < 14))  # river with a jetty
    t_shore = land.copy()
    t_center = (~land) & (np.abs(yy - 15) <= 1) & (xx > 24)
    u = np.where(land, 0.0, 0.6 + 0.1 * np.sin(xx / 5.0))
    v = np.where(land, 0.0, 0.05)
    phase = TidePhase("flood", "2026-03-01T10:00:00+00:00", "2026-03-01T08:00:00+00:00", "2026-03-01T12:00:00+00:00")
    params = PolicyParams(a_shore=0.5, a_center=0.6, b_center=0.1, horizon_shore_s=300.0,
                          horizon_center_s=400.0, accuracy="high")
    return grid, u, v, t_shore, t_center, land, phase, params


def _build(**over):
    grid, u, v, t_shore, t_center, land, phase, params = _inputs()
    kw = dict(grid=grid, u=u, v=v, t_shore=t_shore, t_center=t_center, avoid=land, params=params,
              tide_phase=phase, path_variant="west", region_id="test_region",
              provenance={"inputs": "sha256:abc", "code": "1.0"})
    kw.update(over)
    return build_policy(**kw)


def test_policy_contents_equal_direct_solves():
    grid, u, v, t_shore, t_center, land, phase, params = _inputs()
    ds = _build()
    vs = mttr(t_shore, (u, v), spacing=grid.spacing, control=0.5, horizon=300.0)
    vc = mttr(t_center, (u, v), spacing=grid.spacing, control=0.6, disturbance=0.1, horizon=400.0, avoid=land)
    np.testing.assert_array_equal(ds["v_shore"].values, vs)
    np.testing.assert_array_equal(ds["v_center"].values, vc)
    np.testing.assert_array_equal(ds["bearing"].values, bearing(vc, grid.spacing))
    assert np.isinf(ds["v_center"].values[land]).all()  # through water only
    assert (ds["v_shore"].values[land] == 0).all()
    for name, m in (("t_shore", t_shore), ("t_center", t_center), ("avoid", land)):
        assert ds[name].dtype == np.uint8 and np.array_equal(ds[name].values.astype(bool), m)
    assert ds["v_center"].attrs["units"] == "s" and ds["v_center"].attrs["grid_mapping"] == "crs"
    np.testing.assert_allclose(ds["x"].values, grid.x)
    np.testing.assert_allclose(ds["y"].values, grid.y)
    a = ds.attrs
    assert a["Conventions"] == "CF-1.8" and a["solver_version"] == SOLVER_VERSION
    assert a["tide_phase"] == "flood" and a["valid_from"] == "2026-03-01T08:00:00+00:00"
    assert a["tide_time"] == "2026-03-01T10:00:00+00:00" and a["valid_to"] == "2026-03-01T12:00:00+00:00"
    assert a["path_variant"] == "west" and a["region_id"] == "test_region"
    assert a["a_center"] == 0.6 and a["v_center_threshold_s"] == 8.0 and a["paper_mode"] == 0
    assert a["accuracy"] == "high" and Grid.from_attrs(a) == grid
    assert json.loads(a["provenance"]) == {"code": "1.0", "inputs": "sha256:abc"}
    assert "crs_wkt" in ds["crs"].attrs and ds["crs"].attrs["epsg_code"] == "EPSG:32610"
    # paper mode: no avoid set for V_center -> the front crosses land
    paper = _build(params=PolicyParams(a_shore=0.5, a_center=0.6, b_center=0.1, horizon_shore_s=300.0,
                                       horizon_center_s=400.0, paper_mode=True))
    assert np.isfinite(paper["v_center"].values[land]).any() and paper.attrs["paper_mode"] == 1


def test_written_files_are_byte_identical_and_round_trip(tmp_path):
    ds1, ds2 = _build(), _build()
    p1 = write_policy(ds1, tmp_path / "a" / "policy.nc")
    p2 = write_policy(ds2, tmp_path / "b" / "policy.nc")
    h = [hashlib.sha256(p.read_bytes()).hexdigest() for p in (p1, p2)]
    assert h[0] == h[1]
    assert [p.name for p in (tmp_path / "a").iterdir()] == ["policy.nc"]  # no temp file left
    back = read_policy(p1)
    np.testing.assert_array_equal(back["v_shore"].values, ds1["v_shore"].values)  # inf kept
    np.testing.assert_array_equal(back["bearing"].values, ds1["bearing"].values)  # NaN kept
    assert np.isinf(back["v_center"].values).any() and np.isnan(back["bearing"].values).any()
    assert back["avoid"].dtype == np.uint8
    assert back.attrs["provenance"] == ds1.attrs["provenance"]
    p1.unlink()  # loaded: the file is closed and not needed any more
    assert float(back["v_center"].max()) == np.inf


def test_read_policy_rejects_other_files(tmp_path):
    other = tmp_path / "other.nc"
    xr.Dataset({"a": ("x", np.arange(3.0))}).to_netcdf(other)
    with pytest.raises(ValueError, match="not a driftnav policy"):
        read_policy(other)
    junk = tmp_path / "junk.nc"
    junk.write_bytes(b"not netcdf at all")
    with pytest.raises(ValueError, match="not a readable netCDF"):
        read_policy(junk)


def test_build_policy_checks_shapes():
    grid, u, v, *_ = _inputs()
    with pytest.raises(ValueError, match="t_center has shape"):
        _build(t_center=np.zeros((3, 3), bool))
    with pytest.raises(ValueError, match="flow u"):
        _build(u=u[:, :-1])


def test_plot_policy_writes_png(tmp_path):
    out = plot_policy(_build(), tmp_path / "fig" / "policy.png")
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


# --- window bounds (issue 12 §2) and the controller regions (SPEC §6) -------------------------
from tasks.solve.policy import assemble_policy  # noqa: E402
from tasks.solve.summary import controller_regions, policy_summary  # noqa: E402
from tasks.solve.checks import PolicyRefused  # noqa: E402
from tasks.solve.window import window_bounds  # noqa: E402


def test_window_bounds_enter_both_solves_and_the_attrs():
    grid, u, v, t_shore, t_center, land, _, params = _inputs()
    two = TidePhase("ebb2", "2026-03-01T21:00:00+00:00", "2026-03-01T08:00:00+00:00", "2026-03-01T09:00:00+00:00",
                    (("2026-03-01T08:00:00+00:00", "2026-03-01T09:00:00+00:00"),
                     ("2026-03-01T20:30:00+00:00", "2026-03-01T21:30:00+00:00")))
    b = window_bounds(params, 0.2, 0.12, phase_rule="tide", phase_note="n")
    assert (b.a_shore_m_s, b.b_center_m_s, b.bounds_rule) == (pytest.approx(0.7), pytest.approx(0.3), "max")
    ds = _build(tide_phase=two, bounds=b)
    vs = mttr(t_shore, (u, v), spacing=grid.spacing, control=0.5 + 0.2, horizon=300.0)
    vc = mttr(t_center, (u, v), spacing=grid.spacing, control=0.6, disturbance=0.1 + 0.2, horizon=400.0, avoid=land)
    np.testing.assert_array_equal(ds["v_shore"].values, vs)
    np.testing.assert_array_equal(ds["v_center"].values, vc)
    a = ds.attrs
    assert json.loads(a["windows"]) == [["2026-03-01T08:00:00+00:00", "2026-03-01T09:00:00+00:00"],
                                        ["2026-03-01T20:30:00+00:00", "2026-03-01T21:30:00+00:00"]]
    assert a["valid_from"] == "2026-03-01T08:00:00+00:00" and a["valid_to"] == "2026-03-01T09:00:00+00:00"
    assert a["phase_rule"] == "tide" and a["bounds_rule"] == "max" and a["window_bounds"] == "max"
    assert a["delta_max_m_s"] == 0.2 and a["delta_p95_m_s"] == 0.12
    assert a["s_worst_m_s"] == pytest.approx(0.6 - 0.1 - 0.2)
    assert a["a_shore_bound_m_s"] == pytest.approx(0.7) and a["b_center_bound_m_s"] == pytest.approx(0.3)
    s = policy_summary(ds)
    assert (s["phase_rule"], s["delta_max_m_s"], s["delta_p95_m_s"]) == ("tide", 0.2, 0.12)
    assert s["s_worst_m_s"] == pytest.approx(0.3) and s["b_center_bound_m_s"] == pytest.approx(0.3)
    assert len(s["windows"]) == 2
    # the old single-window phase and no bounds: the fixed (paper) bounds, δ = 0
    plain = policy_summary(_build())
    assert plain["bounds_rule"] == "max" and plain["delta_max_m_s"] == 0.0 and plain["a_shore_bound_m_s"] == 0.5


def test_window_bounds_rules():
    p = PolicyParams(a_shore=0.1, a_center=0.6, b_center=0.1)
    assert window_bounds(p, 0.3, 0.2)[:2] == (pytest.approx(0.4), pytest.approx(0.4))
    p95 = PolicyParams(a_shore=0.1, a_center=0.6, b_center=0.1, window_bounds="p95")
    assert window_bounds(p95, 0.3, 0.2)[:2] == (pytest.approx(0.3), pytest.approx(0.3))
    off = PolicyParams(a_shore=0.1, a_center=0.6, b_center=0.1, window_bounds="off")
    b = window_bounds(off, 0.3, 0.2)
    assert b[:2] == (0.1, 0.1) and b.bounds_rule == "off" and b.s_worst_m_s == pytest.approx(0.2)
    with pytest.raises(PolicyRefused, match="tide phase 'ebb1': no headway .* tide_phases"):  # b̄ + δ >= ā
        window_bounds(p, 0.55, 0.4, phase="ebb1")                                             # never δ dropped
    with pytest.raises(ValueError, match="window_bounds"):
        PolicyParams(window_bounds="median")


def test_controller_regions_on_a_hand_made_map_show_the_8s_band():
    """V_center rises 4 s per column away from T_center (columns 0-1); V_shore 100 s per row from
    the bank row 0. L must be T_center plus the two columns within 8 s, outside T_shore and land;
    the old rule ({V_center <= 8} ∩ T_center) would give T_center alone."""
    grid = Grid("EPSG:32610", 0.0, 0.0, 10.0, 10.0, 10, 8)
    yy, xx = np.indices(grid.shape)
    t_center = (xx <= 1) & (yy >= 2) & (yy <= 6)
    t_shore = yy == 0
    land = yy == 7
    v_center = np.where(t_center, 0.0, 4.0 * np.maximum(xx - 1, 0) + 0.5 * (~t_center & (xx <= 1)))
    v_center[land] = np.inf
    v_shore = 100.0 * yy
    v_shore[land] = np.inf
    ds = assemble_policy(grid=grid, v_shore=v_shore, v_center=v_center, bearing_deg=np.zeros(grid.shape),
                         t_shore=t_shore, t_center=t_center, avoid=land, params=PolicyParams(),
                         tide_phase=TidePhase("p", "2026-03-01T10:00:00+00:00", "2026-03-01T08:00:00+00:00",
                                              "2026-03-01T12:00:00+00:00"),
                         path_variant="west", region_id="r")
    L, D = controller_regions(ds)
    expect_L = (v_center <= 8.0) & ~t_shore & ~land            # columns 0..3, rows 1..6
    assert expect_L.sum() == 4 * 6 and (expect_L & ~t_center).sum() == 24 - t_center.sum()
    np.testing.assert_array_equal(L, expect_L)
    expect_D = (v_shore <= 300.0) & ~expect_L                  # rows 0..3 minus L
    np.testing.assert_array_equal(D, expect_D)
    s = policy_summary(ds)
    water = ~land
    assert s["target_frac"] == pytest.approx(expect_L.sum() / water.sum())
    assert s["danger_frac"] == pytest.approx(expect_D.sum() / water.sum())
    assert s["target_frac"] > (t_center.sum() / water.sum())   # the 8 s band is visible


def test_policy_method_picks_the_solver_of_both_maps():
    """``method="sweep"`` (region config policy.method, daily --method): both maps are the
    stationary solver's, exactly as mttr(method="sweep") gives them; the attrs say which."""
    grid, u, v, t_shore, t_center, land, phase, params = _inputs()
    ds = _build(params=replace(params, method="sweep"))
    vs = mttr(t_shore, (u, v), spacing=grid.spacing, control=0.5, horizon=300.0, method="sweep")
    vc = mttr(t_center, (u, v), spacing=grid.spacing, control=0.6, disturbance=0.1, horizon=400.0, avoid=land,
              method="sweep")
    np.testing.assert_array_equal(ds["v_shore"].values, vs)
    np.testing.assert_array_equal(ds["v_center"].values, vc)
    assert ds.attrs["method"] == "sweep" and _build().attrs["method"] == "levelset"
    with pytest.raises(ValueError, match="policy parameter method"):
        PolicyParams(method="fmm")
