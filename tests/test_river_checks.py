"""Checks before a policy ships (tasks/solve/checks.py, tasks/solve/window.py) on constructed
rivers whose answer is known by construction: a centre lane through an island, an island only
in the avoid set, a piece of water cut off from every centre strip, a policy whose V_center is
inf on a counted share of its water, and a window without headway; plus the conservatism of
the window bounds, which must only grow with δ (a larger δ never shrinks D)."""

from __future__ import annotations

import numpy as np
import pytest
import typer
import xarray as xr

from flows.failures import run as cli_run
from hardware.regions import controller_masks, path_water
from tasks.grid import Grid
from tasks.solve.checks import (PolicyRefused, lane_refusals, lane_warnings, navigability, policy_warnings,
                                run_warnings)
from tasks.solve.policy import build_policy
from tasks.solve.window import window_bounds
from tasks.vocab import PolicyParams, TidePhase

GRID = Grid("EPSG:32610", 0.0, 0.0, 10.0, 10.0, 40, 24)     # 40 columns x 24 rows of 10 m


def reach_with_island(*, island_in_t_shore: bool = True, lane_row: int = 12):
    """A reach along x: land rows 0-1 and 22-23, bank bands (T_shore) rows 2-3 and 20-21, an
    island at rows 10-14, columns 18-23; the centre strip is row ``lane_row``."""
    yy, xx = np.indices(GRID.shape)
    water = (yy >= 2) & (yy <= 21)
    island = (yy >= 10) & (yy <= 14) & (xx >= 18) & (xx <= 23)
    water &= ~island
    land = ~water
    t_shore = land & ~island | ((yy <= 3) | (yy >= 20)) & water
    if island_in_t_shore:
        t_shore |= island
    t_center = (yy == lane_row) & water
    return t_shore, t_center, land, water, island


def test_a_centre_lane_through_the_island_is_refused_naming_the_key_and_the_place():
    t_shore, _, avoid, water, island = reach_with_island()
    yy, xx = np.indices(GRID.shape)
    through = yy == 12                                   # the lane drawn straight through the island
    (line,) = lane_refusals(t_shore, through, avoid, water, variant="main", x=GRID.x, y=GRID.y)
    assert line.startswith("path variant 'main': its centre strip T_center lies on land")
    assert f"in {int((through & island).sum())} cells" in line and "path_variants.main.t_center" in line
    assert "around (210, 125) m" in line                 # row 12's island cells: x centres 185..235, y 125


def test_an_island_only_in_the_avoid_set_is_refused_and_is_fine_once_in_t_shore():
    t_shore, t_center, avoid, water, island = reach_with_island(island_in_t_shore=False, lane_row=6)
    (line,) = lane_refusals(t_shore, t_center, avoid, water, variant="main", x=GRID.x, y=GRID.y)
    c = path_water(t_shore, avoid, water)
    yy, xx = np.indices(GRID.shape)
    beside = c & ~island & (  # water cells 4-adjacent to the island, counted by hand
        ((yy >= 10) & (yy <= 14) & ((xx == 17) | (xx == 24))) | (((yy == 9) | (yy == 15)) & (xx >= 18) & (xx <= 23)))
    assert f"{int(beside.sum())} cells of its water touch land that is not in T_shore" in line
    assert "add that land to path_variants.main.t_shore" in line
    t_shore2, *_ = reach_with_island(island_in_t_shore=True, lane_row=6)
    assert lane_refusals(t_shore2, t_center, avoid, water, variant="main", x=GRID.x, y=GRID.y) == []


def test_build_policy_refuses_before_solving():
    t_shore, _, avoid, water, _ = reach_with_island()
    zero = np.zeros(GRID.shape)
    with pytest.raises(PolicyRefused, match="centre strip T_center lies on land"):
        build_policy(grid=GRID, u=zero, v=zero, t_shore=t_shore, t_center=np.indices(GRID.shape)[0] == 12,
                     avoid=avoid, params=PolicyParams(), tide_phase=PHASE, path_variant="main", region_id="r")


def test_water_cut_off_from_every_centre_strip_is_warned_with_its_share():
    t_shore, t_center, avoid, water, _ = reach_with_island(lane_row=6)   # lane in the south channel only
    yy, xx = np.indices(GRID.shape)
    t_shore = t_shore | ((xx == 30) & water)           # a bank band drawn across the river at column 30
    t_center = t_center & (xx < 30)                    # and the centre lane ending there
    c = path_water(t_shore, avoid, water)
    cut = c & (xx > 30)
    (line,) = lane_warnings(t_shore, t_center, avoid, water, variant="main", x=GRID.x, y=GRID.y)
    assert line.startswith(f"path variant 'main': {int(cut.sum())} cells ({100 * cut.sum() / c.sum():.1f} %)")
    assert "in 1 pieces that hold no centre strip" in line


def policy(v_center, *, a_center=0.6, variant="east", phase="ebb3"):
    """A policy-shaped Dataset on the reach: T_shore/avoid of the reach, V_shore 1000 s (no
    danger), the given V_center."""
    t_shore, t_center, avoid, water, _ = reach_with_island(lane_row=6)
    vs = np.full(GRID.shape, 1000.0)
    return xr.Dataset({"v_shore": (("y", "x"), vs), "v_center": (("y", "x"), v_center),
                       "t_shore": (("y", "x"), t_shore.astype(np.uint8)),
                       "avoid": (("y", "x"), avoid.astype(np.uint8))},
                      attrs={"path_variant": variant, "tide_phase": phase, "a_center": a_center,
                             "v_shore_threshold_s": 300.0, "v_center_threshold_s": 8.0})


def test_navigability_counts_the_share_without_a_way_to_the_centre():
    t_shore, _, avoid, water, _ = reach_with_island(lane_row=6)
    c = path_water(t_shore, avoid, water)
    iy, ix = np.nonzero(c)
    k = round(0.34 * c.sum())                       # the first k cells of C (row-major) unreachable
    vc = np.zeros(GRID.shape)
    vc[iy[:k], ix[:k]] = np.inf
    ds = policy(vc)
    assert navigability(ds)["unreachable"] == pytest.approx(k / c.sum())
    lines = policy_warnings(ds, max_unreachable_share=0.1, max_danger_share=0.9)
    assert lines == [f"policy east/ebb3: {round(100 * k / c.sum())} % of the path's water cannot reach the centre "
                     "against this flow with 0.6 m/s thrust (above checks.max_unreachable_share = 10 %)"]
    assert policy_warnings(ds, max_unreachable_share=0.5, max_danger_share=0.9) == []


def test_danger_share_and_l_beside_land():
    t_shore, _, avoid, water, _ = reach_with_island(lane_row=6)
    ds = policy(np.full(GRID.shape, 100.0))
    ds["v_shore"][:] = 10.0                           # every cell within 300 s of the shore: all D
    (line,) = policy_warnings(ds, max_unreachable_share=0.1, max_danger_share=0.9)
    assert line.startswith("policy east/ebb3: 100 % of the path's water is in the danger region D")
    vc = np.full(GRID.shape, 100.0)
    vc[:, :] = np.where(np.indices(GRID.shape)[0] == 15, 0.0, 100.0)  # L = row 15, beside the island's south face
    near = policy(vc)
    target, _ = controller_masks(near["v_shore"].values, vc, path_water(t_shore, avoid, water),
                                 v_shore_threshold_s=300.0, v_center_threshold_s=8.0)
    assert navigability(near)["target_next_to_land"] == 6     # island columns 18-23 above row 15
    masks = {"x": GRID.x, "y": GRID.y, "water": water, "t_shore_east": t_shore,
             "t_center_east": np.indices(GRID.shape)[0] == 6, "avoid_east": avoid}
    (w,) = run_warnings(masks, ["east"], [near], max_unreachable_share=0.1, max_danger_share=0.9)
    assert w.startswith("path variant 'east': its target region L lies next to land in 1 of 1 policies (up to 6 cells")


def test_a_window_without_headway_is_refused_never_solved_with_delta_dropped():
    p = PolicyParams(a_shore=0.1, a_center=0.6, b_center=0.1)
    assert window_bounds(p, 0.49, 0.3).b_center_m_s == pytest.approx(0.59)
    for d in (0.5, 0.9):
        with pytest.raises(PolicyRefused, match=r"tide phase 'flood1': no headway .*b_center \+ delta_max"):
            window_bounds(p, d, 0.3, phase="flood1")
    p95 = PolicyParams(a_shore=0.1, a_center=0.6, b_center=0.1, window_bounds="p95")
    assert window_bounds(p95, 0.9, 0.3).b_center_m_s == pytest.approx(0.4)   # p95 decides in p95 mode


def test_a_refusal_exits_2_with_one_line(capsys):
    app = typer.Typer()

    @app.command()
    def go() -> None:
        raise PolicyRefused("tide phase 'p00': no headway in its window (...)")

    assert cli_run(typer.main.get_command(app), [], "driftnav", debug=False) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: tide phase 'p00': no headway in its window (...)") and err.count("\n") == 1


PHASE = TidePhase("ebb3", "2026-06-03T10:00:00+00:00", "2026-06-03T09:00:00+00:00", "2026-06-03T11:00:00+00:00")


def test_a_larger_delta_never_shrinks_the_danger_region():
    """A channel with a uniform 0.3 m/s current along x and one bank band: the bounds grow with
    δ (a_shore + δ, b_center + δ), so V_shore can only fall and V_center only rise, and
    D = {V_shore <= 300 s} \\ L can only grow — up to the δ that leaves no headway, refused."""
    g = Grid("EPSG:32610", 0.0, 0.0, 10.0, 10.0, 24, 12)
    yy, xx = np.indices(g.shape)
    t_shore = yy <= 1
    avoid = np.zeros(g.shape, dtype=bool)
    t_center = (yy >= 8) & (yy <= 9)
    u, v = np.full(g.shape, 0.3), np.zeros(g.shape)
    params = PolicyParams(a_shore=0.05, a_center=0.6, b_center=0.1, v_shore_threshold_s=300.0,
                          horizon_shore_s=600.0, horizon_center_s=300.0, accuracy="low")
    c = path_water(t_shore, avoid)
    prev = None
    for d in (0.0, 0.1, 0.2, 0.35):
        ds = build_policy(grid=g, u=u, v=v, t_shore=t_shore, t_center=t_center, avoid=avoid, params=params,
                          tide_phase=PHASE, path_variant="main", region_id="r", parallel=False,
                          bounds=window_bounds(params, d, d))
        _, danger = controller_masks(ds["v_shore"].values, ds["v_center"].values, c,
                                     v_shore_threshold_s=300.0, v_center_threshold_s=8.0)
        if prev is not None:
            assert not (prev & ~danger).any() and danger.sum() > prev.sum()
        prev = danger
    with pytest.raises(PolicyRefused):
        window_bounds(params, 0.5, 0.5)


def test_forced_equal_windows_get_the_fixed_bounds_every_phase_alike_and_say_so():
    from tasks.solve.checks import fixed_bounds_warnings
    from tasks.solve.window import FORCED_RULE

    p = PolicyParams(a_shore=0.1, a_center=0.6, b_center=0.1)
    slow, fast = window_bounds(p, 0.2, 0.1, forced=True), window_bounds(p, 1.9, 1.2, forced=True)
    assert slow[:2] == fast[:2] == (0.1, 0.1) and slow.bounds_rule == fast.bounds_rule == FORCED_RULE
    pols = [xr.Dataset(attrs={"bounds_rule": b.bounds_rule, "delta_max_m_s": b.delta_max_m_s, "path_variant": "east",
                              "tide_phase": ph}) for b, ph in ((slow, "p00"), (fast, "p01"))]
    (line,) = fixed_bounds_warnings(pols + [xr.Dataset(attrs={"bounds_rule": "max", "delta_max_m_s": 0.3})])
    assert line.startswith("2 of 3 policies use the paper's fixed bounds (--phases N forces equal clock windows): "
                           "the flow changes by up to 1.90 m/s within their windows (policy east/p01)")
    assert fixed_bounds_warnings([xr.Dataset(attrs={"bounds_rule": "off", "delta_max_m_s": 0.0})]) == []
