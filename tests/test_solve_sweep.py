"""The stationary solver (``mttr(method="sweep")``, tasks/solve/sweep.py) against exact answers
(SPEC §3) and against the level-set solver: each error is measured for both solvers on the same
grid, so a loss of accuracy shows as a ratio, not only as a bound."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest

from tasks.solve import bearing, mttr
from tasks.solve.sweep import reachability, solve_stationary
from tests.test_solve_analytic import centres, disk_time, square_time
from tests.test_solve_avoid import plate_problem


def _disk(n, c, r, w, s, horizon, method):
    X, Y, h = centres(n)
    target = np.hypot(X - c[0], Y - c[1]) <= r
    V = mttr(target, (np.full(X.shape, w[0]), np.full(X.shape, w[1])), spacing=h, control=s,
             horizon=horizon, method=method, parallel=False)
    return X, Y, h, target, V, disk_time(X, Y, c, r, w, s)


def test_disk_uniform_flow_error_against_the_quadratic_and_the_level_set():
    """|w| < s. Measured (h = 1 m, s = 1 m/s) max/mean |V − exact| (s): sweep 1.26/0.30, level
    set ("high") 0.44/0.098; sweep at h = 0.5 m 0.64/0.18. The sweep's error is set in the first
    ring: it solves the mask's squares exactly, whose outer corners stick out of the circle by
    up to 0.2 h (signed error −0.3 s from 1 m out on), where the level set's WENO smooths
    them; the square test below, whose mask is the exact set, shows the other side."""
    c, r, w, s = (50.0, 50.0), 10.0, (0.5, 0.2), 1.0
    errs = {}
    for method, n in (("sweep", 100), ("levelset", 100), ("sweep", 200)):
        X, Y, h, target, V, exact = _disk(n, c, r, w, s, 60.0, method)
        assert (V[target] == 0).all()
        inner = (np.abs(X - 50) < 40) & (np.abs(Y - 50) < 40) & (exact < 55) & ~target
        assert np.isfinite(V[inner]).all()
        e = np.abs(V - exact)[inner]
        errs[method, n] = (e.max() / h, e.mean() / h)  # in units of h / s
        assert np.isinf(V[exact > 62]).all()  # beyond the 60 s horizon, as the level set
    print({k: tuple(round(float(x), 3) for x in v) for k, v in errs.items()})
    mx, mean = errs["sweep", 100]
    assert mx < 1.4 and mean < 0.33
    assert errs["sweep", 200][1] * 0.5 < 0.7 * mean  # in seconds: 0.18 against 0.30 at h = 1 m
    # the loss against the level set on this case, stated: mean error 3.0x (max 2.9x)
    assert mean < 3.5 * errs["levelset", 100][1]


def test_square_target_sweep_error_below_the_level_set():
    """A mask that is the exact set (faces on x, y = 40, 60 m): corners emit point-source fans.
    Measured mean/max (s), h = 1 m: sweep 0.12/0.49, level set high 0.32/1.10, very_high
    0.20/0.69."""
    X, Y, h = centres(100)
    box, w, s = (40.0, 60.0, 40.0, 60.0), (0.4, -0.3), 1.0
    target = (X > box[0]) & (X < box[1]) & (Y > box[2]) & (Y < box[3])
    flow = (np.full(X.shape, w[0]), np.full(X.shape, w[1]))
    exact = square_time(X, Y, box, w, s, 200.0)
    inner = (np.abs(X - 50) < 40) & (np.abs(Y - 50) < 40) & (exact < 40) & ~target
    e = {}
    for method in ("sweep", "levelset"):
        V = mttr(target, flow, spacing=h, control=s, horizon=60, method=method, parallel=False)
        d = np.abs(V - exact)[inner]
        e[method] = (d.mean(), d.max())
    print(e)
    assert e["sweep"][0] < 0.15 and e["sweep"][1] < 0.6
    assert e["sweep"][0] < 0.5 * e["levelset"][0] and e["sweep"][1] < e["levelset"][1]
    V = mttr(target, flow, spacing=h, control=s, horizon=60, method="sweep")
    # straight out from the east face: exactly d / (s − w_x) (first ring and triangles exact)
    np.testing.assert_allclose(V[50, 61:70], (X[50, 61:70] - 60) / (s - w[0]), atol=1e-9)


def test_underactuated_disk_reachable_set_and_error():
    """|w| = 1.5 > s = 1: V = inf outside the cone of tangents to the disk. "Clearly" reachable
    or not: robust to a 10 % change of s (as tests/test_solve_analytic.py). Measured (h = 1 m)
    on the clearly reachable cells: sweep max/mean error 0.57/0.132 s, level set 0.43/0.021
    (0.70/0.097 before the rim's extension past a target cell became linear to the face,
    2026-12-24: exact on a straight bank, where the constant one was up to 55 % low, but
    +0.14 s on average on 1584 upstream cells here);
    over every cell both reach, 7.1/0.25 against 2.1/0.047 (the sweep's largest along the
    cone's edges, where V is extended from inside the reachable set); cells whose
    reachability differs from the exact one: sweep 30, level set 46 of 4388."""
    c, r, w, s = (60.0, 50.0), 8.0, (1.5, 0.0), 1.0
    errs, wrong = {}, {}
    for method in ("sweep", "levelset"):
        X, Y, h, target, V, exact = _disk(100, c, r, w, s, 80.0, method)
        reach = np.isfinite(disk_time(X, Y, c, r, w, 0.9 * s)) & (disk_time(X, Y, c, r, w, 0.9 * s) < 70)
        never = np.isinf(disk_time(X, Y, c, r, w, 1.1 * s))
        assert reach.sum() > 500 and never.sum() > 3000
        assert np.isinf(V[never]).all(), method
        assert np.isfinite(V[reach]).all(), method
        ok = reach & ~target
        e = np.abs(V[ok] - exact[ok])
        errs[method] = (e.max(), e.mean())
        wrong[method] = int((np.isfinite(V) != np.isfinite(exact)).sum())
    print(errs, wrong)
    assert errs["sweep"][0] < 0.65 and errs["sweep"][1] < 0.145
    assert wrong["sweep"] <= wrong["levelset"]
    # the loss against the level set here, stated: mean error 6.3x (4.6x before)
    assert errs["sweep"][1] < 7.0 * errs["levelset"][1]


def test_reachability_is_the_cone_of_tangents():
    """ψ ≤ 0 exactly where the target can be reached (|w| > s): compared with the exact cone,
    away from its edges by a cell."""
    X, Y, h = centres(100)
    c, r, w, s = (60.0, 50.0), 8.0, (1.5, 0.0), 1.0
    target = np.hypot(X - c[0], Y - c[1]) <= r
    psi = reachability(target, np.full(X.shape, w[0]), np.zeros(X.shape), s, (h, h))
    exact = np.isfinite(disk_time(X, Y, c, r, w, s))
    # distance from the cone's edge lines (tangents at asin(s/|w|) to the flow through c)
    half = np.arcsin(s / np.hypot(*w))
    dX, dY = X - c[0], Y - c[1]
    off = np.abs(dY) * np.cos(half) + dX * np.sin(half)  # > r inside the cone's upstream part
    clear = np.abs(off - r) > 1.5 * h
    assert ((psi <= 0) == exact)[clear].all()
    assert (psi[target] < 0).all() and (psi[~exact & clear] > 0).all()


@pytest.mark.parametrize("lowering", ["neighbour", "patch"])
def test_reachability_seeded_from_its_fixed_point_is_bit_for_bit(lowering):
    """A window's ψ lowered at some cells and solved again from only those cells' dependents
    (``seed=``, tiled_sweep's rounds after a window's first) equals the same solve with every
    cell live, bit for bit. A flow faster than s (the straight paths' cone) with a plate in the
    way; the window is the grid's left 60 columns. "neighbour": the whole grid's ψ on its last
    12 columns (a neighbour's core), which travels through most of the window; "patch": cells at
    the window's upstream edge lowered by 1 cm, which few cells' cones of headings reach (the
    flow is along +x, the cone ±50° about it), so the sweeps revisit a few of the cells."""
    X, Y, h = centres(100)
    target = np.hypot(X - 70.0, Y - 50.0) <= 6.0
    u = 1.2 + 0.3 * np.sin(Y / 9.0)
    v = 0.4 * np.cos(X / 13.0)
    avoid = (np.abs(X - 40.0) < 1.5) & (np.abs(Y - 50.0) < 20.0)
    s = 1.0
    win = np.s_[:, :60]
    tw, uw, vw, aw = target[win], u[win], v[win], avoid[win]
    own = reachability(tw, uw, vw, s, (h, h), aw)
    given = own.copy()
    if lowering == "neighbour":
        whole = reachability(target, u, v, s, (h, h), avoid)
        np.minimum(given[:, 48:], whole[win][:, 48:], out=given[:, 48:])
    else:
        given[80:83, 0:3] -= 0.01
    seed = given < own
    assert seed.sum() >= 9
    every_stats, seeded_stats = {}, {}
    every = reachability(tw, uw, vw, s, (h, h), aw, every_stats, given=given)
    seeded = reachability(tw, uw, vw, s, (h, h), aw, seeded_stats, given=given, seed=seed)
    assert np.array_equal(every, seeded)
    if lowering == "neighbour":
        assert (seeded < given).sum() > 1000  # the lowering travelled upstream
    assert seeded_stats["psi_sweeps"] == every_stats["psi_sweeps"]
    free = int((~aw & ~tw).sum())
    assert every_stats["psi_updates"] >= free  # its first sweep visits every free cell
    assert seeded_stats["psi_updates"] < (every_stats["psi_updates"] if lowering == "neighbour" else free // 4)
    with pytest.raises(ValueError, match="seed= needs given="):
        reachability(tw, uw, vw, s, (h, h), aw, seed=seed)


def test_banks_with_varying_parallel_flow_is_distance_over_speed():
    """Flow along the banks (faster than s, varying along x): V = d / s exactly wherever the
    crossing stays on the grid and away from the downstream edge. The grid's edge is a wall for
    the stationary solver (a path may not leave the grid; the level set extrapolates past it),
    so cells whose crossing would leave through it are unreachable, and the rim of that
    unreachable wedge pulls V of the cells next to it low (the rim's constant extension,
    tasks/solve/sweep.py ``_tri_eval``): measured 0.054 s where the crossing stays on the grid,
    up to 2.4 s below d/s in the wedge's own rim."""
    ny, nx, h = 41, 80, 2.0
    yy, xx = np.indices((ny, nx))
    target = (yy < 5) | (yy >= 36)
    y = (yy + 0.5) * h
    x = (xx + 0.5) * h
    u = 2.5 * (1 - ((y - 41.0) / 41.0) ** 2) * (1 + 0.3 * np.sin(x / 15.0))
    s = 0.8
    V = mttr(target, (u, np.zeros_like(u)), spacing=h, control=s, horizon=100, method="sweep")
    d = np.minimum(y - 5 * h, 36 * h - y)
    exact = np.where(target, 0.0, d / s)
    stays = x + u.max() * d / s < nx * h - h  # the crossing's drift at the fastest current
    err = np.abs(V - exact)
    far = x + u.max() * d / s < nx * h - 40.0  # the crossing ends 40 m or more before the edge
    print("banks max error: crossing on the grid", err[stays].max(), "ending 40 m from the edge",
          err[far].max())
    assert stays.sum() > 1000 and err[stays].max() < 0.06
    assert err[far].max() < 2e-4  # measured 1.5e-4 (the wedge's pull, decaying upstream)


def _bank_grid(h, water_m, length_m, bank_rows=2):
    """Cell centres (X, Y) m of bank rows below y = 0 (a face) and water above, and the bank."""
    ny, nx = bank_rows + int(round(water_m / h)), int(round(length_m / h))
    X, Y = np.meshgrid((np.arange(nx) + 0.5) * h, (np.arange(ny) - bank_rows + 0.5) * h)
    return X, Y, Y < 0


@pytest.mark.parametrize("case", ["along", "toward_10deg", "away"])
def test_straight_bank_underactuated_is_exact(case):
    """A straight bank y ≤ 0 under a uniform flow w faster than the push (U = 0.5 m/s, s = 0.1
    m/s, V_shore's case). Exact: the half-plane is reached first through its face, and the
    drifter's y moves at most at w_y − s (heading straight at it), so V = y / (s − w_y)
    whatever w_x (inf where w_y ≥ s). Along the bank V = y/s; at 10° toward it y / (s + U·sin
    10°); 0.05 m/s away from it y / 0.05 (a drift of ~10 m along per metre across). V is
    linear across the bank, so a first-order scheme has it exact. Judged: paths that end
    40 m or more before the grid's downstream edge (a wall for the sweep: the cells whose
    crossing would leave are unreachable, and the wedge's rim, the edge of a cone like the
    bank end's below, is beside the judged cells).
    No cell may be below the exact V (the wall removes paths, it adds none). Failed before
    the fixes: ``along`` up to 55 % low beside the rim (its extension past the bank was
    constant), ``away`` inf everywhere (the first ring searched too few cells along the
    bank). h = 5 m."""
    U, s, h = 0.5, 0.1, 5.0
    w = {"along": (U, 0.0), "toward_10deg": (U * np.cos(np.radians(10)), -U * np.sin(np.radians(10))),
         "away": (np.sqrt(U * U - 0.05 ** 2), 0.05)}[case]
    X, Y, bank = _bank_grid(h, 20.0 if case == "away" else 30.0, 300.0)
    exact = np.where(bank, 0.0, Y / (s - w[1]))
    judged = ~bank & (X + (w[0] + s) * exact < X.max() - 40.0)
    assert judged.sum() > 100
    V = mttr(bank, (np.full(X.shape, w[0]), np.full(X.shape, w[1])), spacing=h, control=s,
             horizon=600.0, method="sweep")
    np.testing.assert_allclose(V[judged], exact[judged], atol=1e-6)
    fin = np.isfinite(V)
    assert (V[fin] >= exact[fin] - 1e-6).all()


def test_bank_end_reachable_cone_and_exact_values():
    """A bank that ends (target {y ≤ 0, x ≤ x0}, flow U = 0.5 m/s along it, s = 0.1 m/s): past
    the end the drifter is carried away from it; upstream V = y/s where it reaches the face
    before x0 (x + U·y/s ≤ x0), else it must hit the corner (x0, 0): the least root t of
    |p − (x0, 0) + w t| = s t (tests.test_solve_analytic.disk_time with r = 0), inf outside
    the cone of half-angle asin(s/U) upstream of the corner. The sweep's values are exact
    where it has one, and its reachable set lies inside the exact one; it misses cells by
    the cone's edge, where ψ (tasks/solve/sweep.py ``reachability``), linear interpolation
    of the signed distance's kink at the corner, comes out positive: measured here 36 of 164
    cells; benchmarks/sweep_accuracy.py's ``bank_ends`` (a longer bank): 18 of 90 judged
    cells at h = 10 m, 61 of 355 at 5 m, 201 of 1420 at 2.5 m, where the level set misses
    2 / 4 / 9 with a mean error of 2.9 / 0.95 / 0.39 s (max 70 / 42 / 45 s)."""
    U, s, h, x0 = 0.5, 0.1, 5.0, 200.0
    X, Y, bank = _bank_grid(h, 30.0, 300.0)
    bank &= X < x0
    corner = disk_time(X, Y, (x0, 0.0), 0.0, (U, 0.0), s)
    exact = np.where(bank, 0.0, np.where(X + U * Y / s <= x0, Y / s, corner))
    V = mttr(bank, (np.full(X.shape, U), np.zeros(X.shape)), spacing=h, control=s, horizon=600.0,
             method="sweep")
    fin = np.isfinite(V)
    assert fin.sum() > 150
    np.testing.assert_allclose(V[fin], exact[fin], atol=1e-6)
    reach = np.isfinite(exact) & ~bank
    print("bank end: sweep misses", int((reach & ~fin).sum()), "of", int(reach.sum()))
    assert (reach & ~fin).sum() < 0.25 * reach.sum()


def test_narrow_cone_lane_between_banks_is_reached():
    """V_center's case at the junction's ebb (2 m, west/ebb6: |w| 0.86 m/s, s = ā − b̄ = 0.088
    m/s, a cone of ±6°, the flow 1.8° off the lane): a centre lane 32 m wide in a 60 m
    channel at 20° to the grid, the banks the avoid set, the flow uniform. Exact (the lane's
    edge a straight line): the drifter heads straight across, its distance d to the line
    changing at s ± w⊥ (w⊥ the flow's part across it), so V = d / (s ± w⊥), and its path moves
    away from the bank it starts beside; the lane's staircase lies within (cos 20° + sin 20°)·h/2
    of the line, so V within that over s ± w⊥ of it. Judged: cells 2 cells or more from a bank
    whose crossing ends 40 m or more inside the grid. With the stencil alone (RAY_CELLS = 0, as
    before 2026-12-24 10:30) the sweep missed 82 of 1066 judged cells (the stencil's spread
    reaches the banks' cells, which no triangle leaves); measured now 4 (the level set: 0), V
    within 0.93 of the staircase's bound (the level set: 0.72)."""
    h, th, off_lane = 2.0, np.radians(20.0), np.radians(-1.8)
    speed, control, dist = 0.86, 0.6, 0.5116
    s = control - dist
    nx, ny = 150, int(round((20.0 + 300.0 * np.tan(th) + 60.0 + 20.0) / h))
    X, Y = np.meshgrid((np.arange(nx) + 0.5) * h, (np.arange(ny) + 0.5) * h)
    off = (Y - 20.0) * np.cos(th) - X * np.sin(th)  # m across the channel from its lower bank
    land = (off < 0) | (off > 60.0)
    lane = np.abs(off - 30.0) < 16.0
    u = np.full(X.shape, speed * np.cos(th + off_lane))
    v = np.full(X.shape, speed * np.sin(th + off_lane))
    V = mttr(lane, (u, v), spacing=h, control=control, disturbance=dist, horizon=900.0, avoid=land,
             method="sweep")
    nrm = (-np.sin(th), np.cos(th))  # unit normal toward larger ``off``
    toward = np.sign(30.0 - off)  # +1 below the lane: the crossing heads along nrm
    speed_across = s + toward * (u * nrm[0] + v * nrm[1])
    exact = (np.abs(off - 30.0) - 16.0) / speed_across
    ex = X + (u + toward * s * nrm[0]) * exact
    ey = Y + (v + toward * s * nrm[1]) * exact
    judged = (~land & ~lane & (np.minimum(off, 60.0 - off) >= 2 * h) & (ex > 40.0) & (ey > 40.0)
              & (ex < nx * h - 40.0) & (ey < ny * h - 40.0))
    miss = judged & ~np.isfinite(V)
    fin = judged & np.isfinite(V)
    err = np.abs(V - exact)[fin] / ((np.cos(th) + np.sin(th)) * h / 2 / speed_across[fin])
    print("narrow-cone lane: judged", judged.sum(), "missed", miss.sum(),
          "max |V - exact| / staircase bound", err.max())
    assert judged.sum() > 1000
    assert miss.sum() <= 0.01 * judged.sum()
    assert err.max() <= 1.0


def test_plate_obstacle_detour():
    """Reach–avoid: behind a plate V = (shortest path around it) / s. Measured relative errors
    at h = 0.5 m: sweep 0.5–0.8 % (the level set's bound in tests/test_solve_avoid.py: 3 %)."""
    V, _, avoid, errs, _ = plate_problem(200, method="sweep")
    assert np.isinf(V[avoid]).all()
    print("detour relative errors", np.round(errs, 4))
    assert np.abs(errs).max() < 0.03


def test_heap_stops_past_the_horizon_with_the_unbounded_loops_values():
    """|w| < s everywhere: the loop stops STOP_CELLS Lipschitz steps past the horizon (what
    makes a short horizon cheap) and gives the same V, and the same cells within the horizon,
    as the loop run to an empty heap (the oracle), also around an avoid set and in a varying
    flow."""
    X, Y, h = centres(80)
    target = np.hypot(X - 30.0, Y - 40.0) <= 6.0
    avoid = (np.abs(X - 45.0) < 2.0) & (np.abs(Y - 40.0) < 15.0)
    u = 0.7 * np.cos(Y / 9.0)
    v = 0.3 * np.sin(X / 7.0)
    for horizon in (4.0, 15.0):
        V, pops = solve_stationary(target, u, v, 1.0, (h, h), horizon, avoid)
        full, pops_full = solve_stationary(target, u, v, 1.0, (h, h), horizon, avoid, stop=np.inf)
        assert (np.isfinite(V) == np.isfinite(full)).all()
        fin = np.isfinite(full)
        assert np.array_equal(V[fin], full[fin])
        assert pops < pops_full  # it stopped early


def test_unknown_method_is_named():
    t = np.zeros((4, 4), bool)
    t[1, 1] = True
    z = np.zeros((4, 4))
    with pytest.raises(ValueError, match="method must be one of 'levelset', 'sweep', got 'fmm'"):
        mttr(t, (z, z), spacing=1.0, control=1.0, horizon=5.0, method="fmm")


# --- real policies of the stylised test region, both solvers --------------------------------

@pytest.fixture(scope="module")
def stylised_problems():
    """V_shore and V_center of both path variants of the stylised region's first tide phase at
    10 m, with the arguments tasks.solve.policy.build_policy passes (through the inputs file
    tasks.ingest.stage.prepare_inputs writes and tasks.solve.jobs reads)."""
    from tasks.ingest.region import RegionConfig, stylised_region_path
    from tasks.ingest.stage import obtain_forecast, prepare_inputs
    from tasks.solve.jobs import phase_bounds, phase_flow, read_phase_inputs
    from tasks.solve.policy import map_problems

    rp = str(stylised_region_path())
    region = RegionConfig.load(rp)
    params = region.policy
    out = []
    with tempfile.TemporaryDirectory(prefix="driftnav-sweep-") as tmp:
        fc = obtain_forecast(rp, "2026-06-03", None, str(Path(tmp) / "cache"))
        inp = prepare_inputs(rp, fc["path"], "2026-06-03", 10.0, 1, str(Path(tmp) / "run"))
        phase = inp["phases"][0]["name"]
        for variant in region.path_variants:
            ds = read_phase_inputs(inp["inputs_path"], phase, variant)
            grid, u, v, t_shore, t_center, avoid = phase_flow(ds, phase, variant)
            problems = map_problems(t_shore=t_shore, t_center=t_center, avoid=avoid, params=params,
                                    bounds=phase_bounds(ds, phase, params))
            for name, (target, kw) in problems.items():
                V = {m: mttr(target, (u, v), spacing=grid.spacing, accuracy=params.accuracy, parallel=False,
                             method=m, **kw)
                     for m in ("levelset", "sweep")}
                out.append((variant, name, grid.spacing, kw["horizon"], V["levelset"], V["sweep"]))
    return out


def _boundary_cells(finite):
    """Cells with both a finite and an infinite V in their 3 × 3 neighbourhood."""
    p = np.pad(finite, 1, mode="edge")
    ny, nx = finite.shape
    win = np.stack([p[i:i + ny, j:j + nx] for i in range(3) for j in range(3)])
    return win.any(axis=0) & ~win.all(axis=0)


def test_stylised_region_reachable_sets_match_the_level_set(stylised_problems):
    """Same reachable set up to cells on the level set's own boundary of it (within one cell
    of a cell it does not reach) or within 5 % of the horizon (V is cut there, and a first-
    order V differs from the level set's by up to a few per cent). Measured: the sets
    differ in 178 / 38 cells of 42312 / 43438 (west / east V_shore; 153 / 21 before the rim
    extension past a bank became linear, 2026-12-24), the sweep reaches 1 / 5 more of 7216 /
    4790 (V_center)."""
    for variant, name, spacing, horizon, Vl, Vs in stylised_problems:
        fl, fs = np.isfinite(Vl), np.isfinite(Vs)
        differ = fl != fs
        near_cut = (np.where(fl, Vl, np.inf) > 0.95 * horizon) | (np.where(fs, Vs, np.inf) > 0.95 * horizon)
        excused = _boundary_cells(fl) | near_cut
        print(f"{variant} {name}: finite {fl.sum()} / {fs.sum()}, differ {differ.sum()} "
              f"(unexcused {(differ & ~excused).sum()})")
        assert fl.sum() > 1000
        assert differ.sum() < 0.005 * fl.sum(), (variant, name)
        assert not (differ & ~excused).any(), (variant, name)


@pytest.mark.xfail(strict=True, reason="V is not yet within 2 % (median) and 20 % (95th "
                   "percentile) of the level set's on the stylised region: measured median / p95 "
                   "relative |dV| 0.08 / 6.0 % (west V_shore), 2.1 / 5.3 % (west V_center), 0.5 / "
                   "20.05 % (east V_shore), 3.3 / 14.4 % (east V_center)")
def test_stylised_region_values_match_the_level_set(stylised_problems):
    """V within 2 % (median) and 20 % (95th percentile) of the level set's over cells both
    reach: the bar set for making the sweep a default. It does not hold yet (strict xfail:
    passing turns it red, so the mark comes off when it does). The bar is a stated one, and
    stricter than the level set's own error: on the junction's V_shore at 5 m
    (benchmarks/sweep_accuracy.py ``junction``, p07 west and p01 east refined to 1.25 m) the
    level set is 6.7-7.7 % (median relative) from the converged V, the sweep 6.4-7.8 %, with
    opposite signs, so their disagreement is about both errors added; on V_center the level
    set 4.1-5.1 %, the sweep 2.2-2.7 % (docs/benchmarks.md, vshore's section)."""
    for variant, name, spacing, horizon, Vl, Vs in stylised_problems:
        both = np.isfinite(Vl) & np.isfinite(Vs) & (Vl > 0)
        d = np.abs(Vl - Vs)[both]
        rel = d / Vl[both]
        print(f"{variant} {name}: |dV| median {np.median(d):.2f} s, p95 {np.percentile(d, 95):.2f} s, "
              f"relative median {np.median(rel):.3f}, p95 {np.percentile(rel, 95):.3f}")
        assert np.median(rel) < 0.02, (variant, name)
        assert np.percentile(rel, 95) < 0.2, (variant, name)


def test_stylised_region_bearings_match_the_level_set(stylised_problems):
    """Bearing from V_center (tasks.solve.bearing) of both solvers where both are finite:
    median difference < 1°, 90 % within 10°."""
    for variant, name, spacing, horizon, Vl, Vs in stylised_problems:
        if name != "v_center":
            continue
        bl, bs = bearing(Vl, spacing), bearing(Vs, spacing)
        ok = np.isfinite(bl) & np.isfinite(bs)
        db = np.abs((bl - bs + 180.0) % 360.0 - 180.0)[ok]
        print(f"{variant}: bearing |diff| median {np.median(db):.2f}°, p90 {np.percentile(db, 90):.1f}°, "
              f"max {db.max():.1f}° over {ok.sum()} cells")
        assert ok.sum() > 100
        assert np.median(db) < 1.0 and np.percentile(db, 90) < 10.0
