"""The tiled sweep (tasks/solve/tiled_sweep.py) equals one stationary solve of the same grid.

tests/test_tiled_solve.py's winding river (200 × 160 cells of 4 m, a 0.4 m/s current along a
13-cell channel) cut into 64-cell tiles with a 24-cell halo, on a LocalCluster of 2 threads.
Truth: tasks.solve.sweep.solve_stationary on the whole grid. Two maps: V_center's kind (ā − b̄ =
0.5 m/s > |w|, water only) and V_shore's (s = 0.1 m/s < |w|: the reachable set ψ is iterated
too, no avoid set, land reached). The label-correcting loops stop at tolerances (V_RTOL,
PSI_TOL_CELLS), so two solve orders may differ by about V_RTOL·V: at the defaults V_shore's
tiled V differs from the whole one's by 0.017 s where V reaches 4000 s (same reachable set);
with the tolerances tightened (rtol 1e-12, ψ 1e-9 m, both solves) they agree within 1e-6 s.
A policy's two maps solved side by side (solve_tiled_policy by tiled_sweeps, one read of each
tile file for the two) and stored are each the map solved alone, bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from tasks.solve.mttr import mttr
from tasks.solve.sweep import reachability, solve_stationary
from tasks.solve.tiled import TiledMap, assemble, tiled_client
from tasks.solve.tiled_policy import policy_maps, read_tiled_map, solve_tiled_policy
from tasks.solve import tiled_sweep as tiled_sweep_module
from tasks.solve.tiled_sweep import tiled_sweep, tiled_sweeps
from tasks.solve.window import window_bounds
from tasks.vocab import PolicyParams
from tasks.solve.tiles_files import tiles_from_inputs
from tests.test_tiled_solve import H, write_inputs


@pytest.fixture(scope="module")
def river(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("river")
    water, target, avoid, u, v = write_inputs(tmp / "inputs.nc")
    index = tiles_from_inputs(tmp / "inputs.nc", tmp / "tiles", tile=64, halo=24)
    return tmp / "tiles", index, water, target, avoid, u, v


@pytest.fixture(scope="module")
def client():
    with tiled_client(workers=2, processes=False) as c:
        yield c


@pytest.mark.parametrize("case", ["center", "shore"])
def test_tiled_sweep_equals_whole(river, client, case):
    folder, index, water, target, avoid, u, v = river
    if case == "center":
        control, dist, av, horizon, rtol, psi_tol = 0.6, 0.1, avoid, 2000.0, 1e-5, None
    else:
        control, dist, av, horizon, rtol, psi_tol = 0.1, 0.0, None, 4000.0, 1e-12, 1e-9
    s = control - dist
    psi = None if psi_tol is None else reachability(target, u, v, s, (H, H), av, tol=psi_tol)
    whole, _ = solve_stationary(target, u, v, s, (H, H), horizon, av, psi=psi, rtol=rtol)
    m = TiledMap(str(folder), "t_center_x" if case == "center" else "t_shore_x", "p0", control=control,
                 disturbance=dist, horizon=horizon, avoid="avoid_x" if av is not None else None)
    out = tiled_sweep(index, m, client, rtol=rtol, psi_tol=psi_tol)
    tiled = assemble(index, out["V"])
    covered = np.isfinite(assemble(index, {i: np.zeros(1) for i in index.tiles}))
    assert len(index.tiles) == 8 and out["rounds"] >= 3  # values crossed tiles, more than once
    assert (out["psi_rounds"] > 1) == (case == "shore")
    assert np.array_equal(np.isinf(tiled[covered]), np.isinf(whole[covered]))
    fin = covered & np.isfinite(whole)
    assert fin.sum() > (1800 if case == "center" else 20000)
    assert np.max(np.abs(tiled[fin] - whole[fin])) <= 1e-6
    if case == "center":  # the tiles left out are land, which V_center never enters
        assert np.isinf(whole[~covered]).all()


def test_policy_maps_side_by_side_are_each_alone(river, client, tmp_path):
    folder, index = river[:2]
    params = PolicyParams(method="sweep")
    bounds = window_bounds(params)
    parent = solve_tiled_policy(index, folder, tmp_path, region_id="test-river", variant="x", phase="p0",
                                params=params, bounds=bounds, client=client)  # its two maps side by side
    for name, m in policy_maps(str(folder), "x", "p0", params, bounds).items():
        alone = tiled_sweep(index, m, client)
        run = parent["runs"][name]
        assert (run["rounds"], run["tasks"]) == (alone["rounds"], alone["tasks"])
        stored = read_tiled_map(tmp_path, "x", "p0", name)
        assert stored.keys() == alone["V"].keys()
        assert all(np.array_equal(stored[i], alone["V"][i]) for i in alone["V"])
    assert parent["runs"]["v_shore"]["reached_cells"] > 0 and parent["runs"]["v_center"]["reached_cells"] > 0


def test_one_tile_over_the_grid_is_the_whole_policy_solve(tmp_path, client):
    """A junction-sized region in one tile is solved as mttr solves the whole grid, straight
    paths of the narrow cones included (bit for bit): V_shore's kind, |w| > s."""
    water, target, avoid, u, v = write_inputs(tmp_path / "inputs.nc")
    index = tiles_from_inputs(tmp_path / "inputs.nc", tmp_path / "tiles", tile=256, halo=24)
    assert len(index.tiles) == 1
    whole = mttr(target, (u, v), spacing=H, control=0.1, disturbance=0.0, horizon=4000.0, method="sweep")
    m = TiledMap(str(tmp_path / "tiles"), "t_shore_x", "p0", control=0.1, disturbance=0.0, horizon=4000.0)
    out = tiled_sweep(index, m, client)
    assert out["tasks"] == 1
    tiled = assemble(index, out["V"])
    assert np.isfinite(whole).sum() > 20000
    assert np.array_equal(tiled, whole)


def test_a_round_whose_reports_are_lost_still_ends(river, client, monkeypatch):
    """Every worker event dropped (as if each were lost after its task): each round takes its
    reports from the finished states after the grace, and V is the V the events give."""
    folder, index, *_ = river
    m = TiledMap(str(folder), "t_center_x", "p0", control=0.6, disturbance=0.1, horizon=2000.0, avoid="avoid_x")
    want = tiled_sweep(index, m, client)
    monkeypatch.setattr(tiled_sweep_module, "EVENT_GRACE_S", 0.05)
    monkeypatch.setattr(tiled_sweep_module._Reports, "_on", lambda self, event: None)
    got = tiled_sweep(index, m, client)
    assert got["rounds"] == want["rounds"] and got["rounds"] >= 3
    assert all(np.array_equal(got["V"][i], want["V"][i]) for i in want["V"])


def test_a_policys_pair_on_one_tile_is_one_task_each_map_as_alone(tmp_path, client, monkeypatch):
    """tiled_sweeps on the single tile: consecutive maps of one phase two at a time (a policy's
    V_shore and V_center) in one task that reads the tile file once; each map's V is the one
    tiled_sweep gives it alone, bit for bit. Two policies' maps: two tasks, two reads."""
    write_inputs(tmp_path / "inputs.nc")
    index = tiles_from_inputs(tmp_path / "inputs.nc", tmp_path / "tiles", tile=256, halo=24)
    (tid,) = index.tiles
    params = PolicyParams(method="sweep")
    maps = list(policy_maps(str(tmp_path / "tiles"), "x", "p0", params, window_bounds(params)).values())
    maps += maps  # a second policy of the same phase (another variant of the same masks)
    reads = []
    real_read = tiled_sweep_module.read_tile
    monkeypatch.setattr(tiled_sweep_module, "read_tile", lambda *a, **k: reads.append(a[1]) or real_read(*a, **k))
    got = dict(tiled_sweeps(index, maps, client, at_once=1))
    assert [got[j]["tasks"] for j in range(4)] == [1, 0, 1, 0] and reads == [tid, tid]
    for j, m in enumerate(maps[:2]):
        alone = tiled_sweep(index, m, client)
        assert np.isfinite(alone["V"][tid]).sum() > 100
        assert all(np.array_equal(got[i]["V"][tid], alone["V"][tid]) for i in (j, j + 2))
