"""Benchmark: tasks.solve.mttr vs hj_reachability 0.7 on the analytic uniform-flow disk problem.

Problem (SPEC §3 analytic case): square domain 100 m × 100 m, n × n cells, disk target of
radius 10 m at the centre (as a cell mask), uniform flow w = (0.5, 0.2) m/s, s = ā = 1 m/s,
horizon 8 s. Both solvers start from the same φ0 (tasks.solve.signed_distance of the mask) and
run the same scheme: WENO5 + TVD-RK3, local Lax–Friedrichs with α_d = |w_d| + s, CFL 0.75,
Ĥ clipped by min(0, ·), float64. hj_reachability gets a custom Dynamics with
H(p) = p·w − s|p| and partial_max_magnitudes |w| + s, SolverSettings.with_accuracy("very_high",
hamiltonian_postprocessor=backwards_reachable_tube, artificial_dissipation_scheme=
local_lax_friedrichs), integrated backward in time (0 → −T, hj's reach convention), nodes at
our cell centres, extrapolate-away-from-zero boundaries (hj's default, as ours). The crossing
time comes from ``jax.lax.scan`` over ``hj.step`` with outer steps of 0.999·dt (one internal RK3
step each) and linear interpolation of the first sign change, O(grid) carry.

Each solver lives in its own worker process (compiled and warmed up first) and the driver runs
--rounds rounds (default 5): a round times one solve of each solver, back to back, so that a
burst of load from the machine's neighbours hits all of them alike (single runs here varied by
30 %), with a 1 s pause before each run so that no solver's idle-spinning threads overlap the
next one's run, and (ours only) an untimed 2-step solve right before the timed one, so that
waking the thread pool after the pause is not charged to a 0.04 s solve. wall is the median over rounds, min–max beside it; the speed-up row gives the ratio of
the medians and the median (min–max) of the per-round ratios hj / faster of ours.
Ours runs twice: "full grid" updates every cell outside the frozen band (20 cells behind the
front; here that skips little more than the target interior), so it compares the kernels;
"narrow band" is what ``tasks.solve.mttr`` does by default: φ0 also clamped ahead of the front,
ahead_cells(steps) = 31 / 36 / 39 cells here (tasks.solve.mttr.clamp_ahead) and the cells still flat at the clamp skipped (exact for
the clamped problem); its "max ΔV" column is max |V_band − V_full| over reached cells.
ns/cell/step = median wall / (n² cells × RK3 steps), over all n² cells for every solver. Peak memory = peak RSS of the worker process minus its RSS just
before the solve (each solver runs in its own process). Error = max |V − V_exact| over cells
with V_exact ≤ 7 s outside the target (the mask staircase dominates both solvers' error).

Also times one realistic solve: a 750 × 1000 river-like raster (2 m cells, ~20 % water),
V_shore horizon 600 s, a_shore 0.5 m/s, currents ~1 m/s, serial nogil kernel.

--contended starts a CPU-burning competitor process (``while True: pass``, one busy core) for the
whole run. --pairs measures only the kernel choice, in one process (see run_pairs).

--stationary compares the stationary solver (``mttr(method="sweep")``) with hj_reachability and
the level set, in one process (see run_stationary).

Run:  .venv/bin/python benchmarks/solve.py [--sizes 201 501 1001] [--rounds 5] [--markdown FILE]
      [--contended] [--pairs [--repeat 3]] [--stationary [--horizon 8]]
      [--compare-region stylised|junction [--resolution 10] [--phases 1]]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

L, R, W, S, HORIZON = 100.0, 10.0, (0.5, 0.2), 1.0, 8.0
SETTLE_S = 1.0  # pause before each timed run (OpenMP and XLA threads spin for a while after work)
HJ_NOTE = (
    "What ran for hj_reachability 0.7.0 (jax CPU, `jax_enable_x64`): a custom `hj.Dynamics` with "
    "H(p) = p·w − s|p| and `partial_max_magnitudes` = |w| + s; `SolverSettings.with_accuracy(\"very_high\", "
    "hamiltonian_postprocessor=backwards_reachable_tube, artificial_dissipation_scheme=local_lax_friedrichs)` "
    "(WENO5 + TVD-RK3, CFL 0.75); grid nodes on our cell centres, default extrapolate-away-from-zero "
    "boundaries; the same φ0 array; integrated backward 0 → −8 s by `jax.lax.scan` over `hj.step` with "
    "outer steps of 0.999·dt (one internal RK3 step each), the first sign change of φ interpolated "
    "linearly in the scan carry (O(grid)); jit-compiled ahead of the timed call (`lower().compile()`). "
    "Ours: `tasks.solve.mttr.solve_phi` with the WENO5 + TVD-RK3 kernel (accuracy \"very_high\"), "
    "default = `parallel=\"auto\"` (numba prange over chunks of rows on the cores no other process uses, "
    "else the serial kernel, re-decided every ~5 ms: tasks/solve/threads.py), prange = `parallel=True` "
    "(always the prange kernels, 2 threads), serial = the nogil kernel; two warm-up calls "
    "first. \"Full grid\" updates every cell outside the frozen band 20 cells behind the front (the kernels "
    "compared); \"narrow band\" also clamps φ0 at `ahead_level(h, ahead_cells(steps))` and skips the cells still flat there, as "
    "`tasks.solve.mttr.mttr` does by default; its ΔV column is the change against the full grid. "
    "The error column is max |V − exact| (the mask staircase dominates it); all solvers agree to the digits shown."
)


def problem(n):
    h = L / n
    x = (np.arange(n) + 0.5) * h
    X, Y = np.meshgrid(x, x)
    target = np.hypot(X - 50.0, Y - 50.0) <= R
    return X, Y, h, target


def exact_disk(X, Y):
    dX, dY = X - 50.0, Y - 50.0
    A = W[0] ** 2 + W[1] ** 2 - S * S
    B = 2 * (dX * W[0] + dY * W[1] - R * S)
    C = dX ** 2 + dY ** 2 - R * R
    disc = B * B - 4 * A * C
    with np.errstate(invalid="ignore"):
        t = (-B - np.sqrt(np.maximum(disc, 0))) / (2 * A)
        t2 = (-B + np.sqrt(np.maximum(disc, 0))) / (2 * A)
    t = np.where(t >= 0, t, t2)
    return np.where(C <= 0, 0.0, np.where(disc >= 0, t, np.inf))


def judged(X, Y, target):
    """The cells the error columns judge: outside the target, exact V ≤ min(7, horizon − 0.5) s."""
    return (exact_disk(X, Y) <= min(7.0, HORIZON - 0.5)) & ~target


def max_error(V, X, Y, target):
    ex = exact_disk(X, Y)
    m = judged(X, Y, target)
    return float(np.max(np.abs(V[m] - ex[m])))


def exact_squares(X, Y, h, target, cells, chunk=512):
    """Exact V (s) at ``cells`` (bool ``[iy, ix]``) for the target that SPEC §3 makes of the
    mask: the union of its squares. Under the uniform flow a drifter's best path is straight,
    so V = the least, over the squares on the mask's boundary, of the first t with
    dist(x + w t, square) ≤ s t (convex in t, one crossing: bisection to rounding). Brute
    force, independent of both solvers' stencils."""
    ty, tx = np.nonzero(target)
    pad = np.pad(target, 1)
    inner = pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:]
    edge = ~inner[ty, tx]
    cx, cy = X[ty[edge], tx[edge]], Y[ty[edge], tx[edge]]
    px, py = X[cells], Y[cells]
    out = np.empty(px.shape)
    for a in range(0, px.size, chunk):
        qx0 = px[a:a + chunk, None] + 0.0 * cx - cx
        qy0 = py[a:a + chunk, None] + 0.0 * cy - cy
        lo, hi = np.zeros(qx0.shape), np.full(qx0.shape, 4.0 * L / (S - np.hypot(*W)))
        for _ in range(64):
            t = 0.5 * (lo + hi)
            dxg = np.maximum(np.abs(qx0 + W[0] * t) - 0.5 * h, 0.0)
            dyg = np.maximum(np.abs(qy0 + W[1] * t) - 0.5 * h, 0.0)
            ok = np.hypot(dxg, dyg) <= S * t
            hi, lo = np.where(ok, t, hi), np.where(ok, lo, t)
        out[a:a + chunk] = hi.min(axis=1)
    return out


def rss_mb():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def peak_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def setup_ours(n, parallel, ahead):
    """Compile and warm up; returns (one timed solve -> seconds, summary dict after the runs).
    parallel: "auto" (mttr's default), True (prange kernels) or False (serial nogil).
    ahead: False = every cell outside the frozen band is updated (the kernel on the full grid);
    True = the default narrow band ahead of the front too (φ0 clamped ahead_cells(steps) ahead)."""
    from tasks.solve.mttr import (DEFAULT_CFL, ahead_cells, ahead_level, clamp_ahead, solve_phi,
                                  time_step)
    from tasks.solve.signed_distance import signed_distance

    X, Y, h, target = problem(n)
    u, v = np.full(X.shape, W[0]), np.full(X.shape, W[1])
    phi_full = signed_distance(target, (h, h))
    band = 20.0 * h
    dt = time_step(u, v, S, (h, h), DEFAULT_CFL)
    # as mttr(ahead="auto"): the clamp distance grows with the step count
    flat = ahead_level((h, h), ahead_cells(int(np.ceil(HORIZON / dt)))) if ahead else np.inf
    phi0 = clamp_ahead(phi_full, None, flat)[0] if ahead else phi_full
    kw = dict(band_m=band, flat=flat, parallel=parallel)
    for _ in range(2):  # warm-up: numba cache, thread pool
        solve_phi(phi0, None, u, v, S, (h, h), 2 * dt, 5, 3, **kw)
    base = rss_mb()
    out = {}

    def run():
        # untimed 2-step solve first: wakes the thread pool (asleep after the settle pause) so
        # that a 0.04 s solve is not charged the wake-up; hj's runs are long enough not to care
        solve_phi(phi0, None, u, v, S, (h, h), 2 * dt, 5, 3, **kw)
        t0 = time.perf_counter()
        out["V"], out["steps"] = solve_phi(phi0, None, u, v, S, (h, h), HORIZON, 5, 3, **kw)
        return time.perf_counter() - t0

    def summary(with_v=False):
        res = {"steps": out["steps"], "err": max_error(out["V"], X, Y, target),
               "mem": peak_mb() - base, "dt": dt}
        if ahead:  # what the clamp changes: max |ΔV| against the full-grid solve
            Vf, _ = solve_phi(phi_full, None, u, v, S, (h, h), HORIZON, 5, 3, band_m=band,
                              parallel=parallel)
            f = np.isfinite(Vf)
            same = bool((np.isfinite(out["V"]) == f).all())
            res["dV"] = float(np.abs(out["V"][f] - Vf[f]).max()) if same else float("inf")
        return dict(res, V=out["V"]) if with_v else res

    return run, summary


def setup_hj(n):
    import jax

    jax.config.update("jax_enable_x64", True)
    import hj_reachability as hj
    import jax.numpy as jnp

    from tasks.solve.mttr import DEFAULT_CFL, time_step
    from tasks.solve.signed_distance import signed_distance

    class Drift(hj.Dynamics):
        """dx/dt = w + a, |a| <= s: H(p) = p·w − s|p| (control minimises: reach)."""

        def __init__(self, w, s):
            self.w, self.s = jnp.asarray(w), s
            super().__init__("min", "max", hj.sets.Ball(jnp.zeros(2), s), hj.sets.Ball(jnp.zeros(2), 0.0))

        def __call__(self, state, control, disturbance, time):
            return self.w + control + disturbance

        def optimal_control_and_disturbance(self, state, time, grad_value):
            nrm = jnp.linalg.norm(grad_value)
            a = jnp.where(nrm > 0, -self.s * grad_value / jnp.where(nrm > 0, nrm, 1.0), 0.0)
            return a, jnp.zeros(2)

        def hamiltonian(self, state, time, value, grad_value):
            return grad_value @ self.w - self.s * jnp.linalg.norm(grad_value)

        def partial_max_magnitudes(self, state, time, value, grad_value_box):
            return jnp.abs(self.w) + self.s

    X, Y, h, target = problem(n)
    u, v = np.full(X.shape, W[0]), np.full(X.shape, W[1])
    phi0 = signed_distance(target, (h, h))
    grid = hj.Grid.from_lattice_parameters_and_boundary_conditions(
        hj.sets.Box(np.array([0.5 * h, 0.5 * h]), np.array([L - 0.5 * h, L - 0.5 * h])), (n, n))
    settings = hj.SolverSettings.with_accuracy(
        "very_high", hamiltonian_postprocessor=hj.solver.backwards_reachable_tube,
        artificial_dissipation_scheme=hj.artificial_dissipation.local_lax_friedrichs)
    dyn = Drift(W, S)
    dt = 0.999 * time_step(u, v, S, (h, h), DEFAULT_CFL)
    steps = int(np.ceil(HORIZON / dt))
    times = -np.minimum(np.arange(1, steps + 1) * dt, HORIZON)

    def body(carry, t_next):
        t, vals, V = carry
        new = hj.step(settings, dyn, grid, t, vals, t_next, progress_bar=False)
        cross = (vals > 0) & (new <= 0) & jnp.isinf(V)
        tc = -t + (t - t_next) * vals / jnp.where(cross, vals - new, 1.0)
        return (t_next, new, jnp.where(cross, tc, V)), None

    @jax.jit
    def run(values0):
        V0 = jnp.where(values0 < 0, 0.0, jnp.inf)
        (_, _, V), _ = jax.lax.scan(body, (jnp.float64(0.0), values0, V0), jnp.asarray(times))
        return V

    x0 = jnp.asarray(phi0.T)  # hj indexes [ix, iy] (state order x, y)
    compiled = run.lower(x0).compile()
    base = rss_mb()
    out = {}

    def run_once():
        t0 = time.perf_counter()
        out["V"] = np.asarray(compiled(x0).block_until_ready()).T
        return time.perf_counter() - t0

    def summary(with_v=False):
        res = {"steps": steps, "err": max_error(out["V"], X, Y, target), "mem": peak_mb() - base,
               "dt": dt}
        return dict(res, V=out["V"]) if with_v else res

    return run_once, summary


def setup_sweep(n, boundary="faces"):
    """The stationary solver (``mttr(method="sweep")``, tasks/solve/sweep.py) on the same
    problem: the mask and the flow from which the others build φ0; here |w| < s, so its heap
    stops a few Lipschitz steps past the horizon (tasks.solve.sweep.STOP_CELLS). ``boundary``:
    mttr's (``"subcell"``: the first ring from the sub-cell boundary the mask samples)."""
    from tasks.solve import mttr

    X, Y, h, target = problem(n)
    u, v = np.full(X.shape, W[0]), np.full(X.shape, W[1])
    kw = dict(spacing=h, control=S, horizon=HORIZON, method="sweep", boundary=boundary)
    mttr(target, (u, v), **kw)  # warm-up
    out = {}

    def run_once():
        t0 = time.perf_counter()
        out["V"] = mttr(target, (u, v), **kw)
        return time.perf_counter() - t0

    def summary(with_v=False):
        res = {"err": max_error(out["V"], X, Y, target)}
        return dict(res, V=out["V"]) if with_v else res

    return run_once, summary


def run_stationary(a):
    """--stationary: hj_reachability, the level set (serial kernel; full grid and the default
    narrow band) and the stationary solver on the disk problem, all in this process, one solve
    of each per round (a 1 s pause before each), medians over rounds; the ratio column is
    hj's median over the solver's (or, without hj, the level set full grid's)."""
    global HORIZON
    HORIZON = a.horizon
    use_hj = not a.no_hj and hj_available()
    print(f"| grid | horizon (s) | solver | wall, median (s) | min–max ({a.rounds} rounds) | max err vs circle (s) | "
          f"max err vs squares (s) | {'hj' if use_hj else 'level set full grid'} / solver |")
    print("|---|---|---|---|---|---|---|---|")
    for n in a.sizes:
        X, Y, h, target = problem(n)
        cells = judged(X, Y, target)
        squares = exact_squares(X, Y, h, target, cells)
        print(f"<!-- {n}²: {int(cells.sum())} judged cells; the mask's squares against the circle: max "
              f"{np.abs(squares - exact_disk(X, Y)[cells]).max():.3f} s -->", flush=True)
        solvers = {}
        if use_hj:
            solvers["hj_reachability 0.7.0"] = setup_hj(n)
        solvers["level set, full grid (serial)"] = setup_ours(n, False, False)
        solvers["level set, narrow band (serial)"] = setup_ours(n, False, True)
        solvers["sweep (stationary)"] = setup_sweep(n)
        solvers["sweep, boundary=\"subcell\""] = setup_sweep(n, "subcell")
        walls = {k: [] for k in solvers}
        for _ in range(a.rounds):
            for k, (run, _) in solvers.items():
                time.sleep(SETTLE_S)
                walls[k].append(run())
        base = float(np.median(walls[next(iter(solvers))]))
        for k, (_, summary) in solvers.items():
            w = walls[k]
            med = float(np.median(w))
            res = summary(with_v=True)
            err_sq = float(np.abs(res["V"][cells] - squares).max())
            print(f"| {n}² | {HORIZON:g} | {k} | {med:.4f} | {min(w):.4f}–{max(w):.4f} | "
                  f"{res['err']:.3f} | {err_sq:.3f} | {base / med:.1f}× |", flush=True)


def compare_region(which, resolution, phases, boundary="faces"):
    """--compare-region: V_shore and V_center of the first tide phase (of ``phases``) of both
    path variants, with the arguments build_policy passes (inputs from prepare_inputs, read as
    tasks.solve.jobs does), by the level set (serial kernel) and the stationary solver; one
    line per map: wall of each, reachable cells, |ΔV| over cells both reach, and the bearing
    difference from V_center. ``boundary``: the sweep's (mttr's ``boundary``)."""
    import tempfile

    from tasks.ingest.region import RegionConfig, default_region_path, stylised_region_path
    from tasks.ingest.stage import obtain_forecast, prepare_inputs
    from tasks.solve import bearing, mttr
    from tasks.solve.jobs import phase_bounds, phase_flow, read_phase_inputs
    from tasks.solve.policy import map_problems

    rp = str(default_region_path() if which == "junction" else stylised_region_path())
    region = RegionConfig.load(rp)
    params = region.policy
    with tempfile.TemporaryDirectory(prefix="driftnav-bench-sweep-") as tmp:
        fc = obtain_forecast(rp, "2026-06-03", None, str(Path(tmp) / "cache"))
        inp = prepare_inputs(rp, fc["path"], "2026-06-03", resolution, phases, str(Path(tmp) / "run"))
        phase = inp["phases"][0]["name"]
        for var in region.path_variants:
            ds = read_phase_inputs(inp["inputs_path"], phase, var)
            grid, u, v, ts, tc, av = phase_flow(ds, phase, var)
            probs = map_problems(t_shore=ts, t_center=tc, avoid=av, params=params,
                                 bounds=phase_bounds(ds, phase, params))
            for name, (target, kw) in probs.items():
                out, wall = {}, {}
                for m in ("levelset", "sweep"):
                    t0 = time.perf_counter()
                    out[m] = mttr(target, (u, v), spacing=grid.spacing, accuracy=params.accuracy,
                                  parallel=False, method=m, **kw,
                                  **({"boundary": boundary} if m == "sweep" else {}))
                    wall[m] = time.perf_counter() - t0
                L, S_ = out["levelset"], out["sweep"]
                fl, fs = np.isfinite(L), np.isfinite(S_)
                both = fl & fs & (L > 0)
                d = np.abs(L - S_)[both]
                line = (f"{which} {resolution:g} m {phase} {var} {name} {grid.shape[0]}x{grid.shape[1]} "
                        f"(sweep boundary={boundary}): "
                        f"wall level set {wall['levelset']:.2f} s, sweep {wall['sweep']:.2f} s; reached "
                        f"{fl.sum()} / {fs.sum()} (level set only {(fl & ~fs).sum()}, sweep only "
                        f"{(fs & ~fl).sum()}); |dV| median {np.median(d):.2f} s, p95 "
                        f"{np.percentile(d, 95):.2f} s, max {d.max():.1f} s")
                if name == "v_center":
                    bl, bs = bearing(L, grid.spacing), bearing(S_, grid.spacing)
                    ok = np.isfinite(bl) & np.isfinite(bs)
                    db = np.abs((bl - bs + 180.0) % 360.0 - 180.0)[ok]
                    line += (f"; bearing |diff| median {np.median(db):.2f} deg, p90 "
                             f"{np.percentile(db, 90):.1f}, p99 {np.percentile(db, 99):.1f}")
                print(line, flush=True)


def river_raster(ny=750, nx=1000, h=2.0):
    """A meandering river (~20 % water) with a tributary and an island; flow along the channel."""
    yy, xx = np.indices((ny, nx))
    x, y = (xx + 0.5) * h, (yy + 0.5) * h
    yc = 750.0 + 320.0 * np.sin(2 * np.pi * x / 1600.0)
    half = 120.0
    dist = np.abs(y - yc)
    main = dist < half
    trib = (np.abs(x - 1300.0 - 0.4 * (y - 750.0)) < 35.0) & (y > yc)
    island = np.hypot(x - 800.0, (y - yc) * 2.0) < 60.0
    water = (main | trib) & ~island
    slope = (2 * np.pi / 1600.0) * 320.0 * np.cos(2 * np.pi * x / 1600.0)
    speed = np.where(main, 1.1 * (1 - (dist / half) ** 2), 0.0)
    nrm = np.hypot(1.0, slope)
    u = np.where(water, speed / nrm, 0.0)
    v = np.where(water, speed * slope / nrm, 0.0)
    u = np.where(trib & ~main, -0.3, u)  # tributary inflow
    v = np.where(trib & ~main, -0.75, v)
    return ~water, u, v, h


def worker_river():
    from tasks.solve import mttr

    land, u, v, h = river_raster()
    mttr(land[:60, :60].copy(), (u[:60, :60].copy(), v[:60, :60].copy()), spacing=h, control=0.5,
         horizon=20.0, parallel=False, progress=False)
    base = rss_mb()
    t0 = time.perf_counter()
    V = mttr(land, (u, v), spacing=h, control=0.5, horizon=600.0, accuracy="high", parallel=False,
             progress=False)
    wall = time.perf_counter() - t0
    water = ~land
    return {"wall": wall, "water_fraction": float(water.mean()), "mem": peak_mb() - base,
            "finite_water": float(np.isfinite(V[water]).mean()), "max_V_water": float(np.nanmax(np.where(np.isfinite(V), V, np.nan)))}


def run_worker(args):
    """One-shot worker (the river solve): run it, return its JSON line."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", *args]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=3600)
    if out.returncode != 0:
        return {"error": (out.stderr or out.stdout).strip().splitlines()[-1:]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def serve_pairs(n):
    """Worker of --pairs: the narrow-band solve with each kernel choice in this one process;
    per "run K1 K2 ..." line, one timed solve of each, back to back in that order."""
    runs = {k: setup_ours(n, parallel=KERNELS[k.removesuffix("_again")], ahead=True)[0] for k in PAIR_KERNELS}
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        words = line.split()
        if not words or words[0] != "run":
            return
        print(json.dumps({k: runs[k]() for k in words[1:]}), flush=True)


# --pairs: the kernels of a round; "serial_again" is a second, identical serial solver, the A/A
# control: serial_again / serial is the noise floor of a single comparison on this machine (under a
# competitor it spans as much as default / serial does). The order rotates from round to round, so
# that none is always the first solve after the competitor starts.
PAIR_KERNELS = ("auto", "serial", "prange", "serial_again")
PAIR_ORDERS = tuple(PAIR_KERNELS[i:] + PAIR_KERNELS[:i] for i in range(len(PAIR_KERNELS)))


def run_pairs(a):
    """--pairs: kernel choice vs serial in one process, solves a fraction of a second apart,
    each round once on the machine as it is and once with a competitor started for it. A round
    times each kernel --repeat times, interleaved, and keeps each kernel's median; the table
    gives the median of the per-round ratios and their range, beside the A/A control (the
    table's rounds sit seconds apart in separate processes, which a shared machine's load
    changes in between)."""
    for n in a.sizes:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "pairs", str(n)]
        w = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT)
        json.loads(w.stdout.readline())
        got = {"as is": [], "contended": []}
        for i in range(a.rounds):
            for cond in got:
                comp = start_competitor() if cond == "contended" else None
                try:
                    reps = []
                    for j in range(a.repeat):
                        w.stdin.write("run " + " ".join(PAIR_ORDERS[(i + j) % len(PAIR_ORDERS)]) + "\n")
                        w.stdin.flush()
                        reps.append(json.loads(w.stdout.readline()))
                    got[cond].append({k: float(np.median([r[k] for r in reps])) for k in PAIR_KERNELS})
                finally:
                    if comp is not None:
                        comp.kill()
                        comp.wait()
        w.stdin.write("done\n")
        w.stdin.flush()
        w.wait()
        for cond, rows in got.items():
            t = {k: np.array([r[k] for r in rows]) for k in PAIR_KERNELS}

            def ratio(k):
                r = t[k] / t["serial"]
                return f"{np.median(r):.2f} ({r.min():.2f}–{r.max():.2f})"

            print(f"| {n}² | {cond} | {np.median(t['auto']):.3f} | {np.median(t['serial']):.3f} | "
                  f"{np.median(t['prange']):.3f} | {ratio('auto')} | {ratio('serial_again')} | {ratio('prange')} | "
                  f"{len(rows)} × {a.repeat} |", flush=True)


def serve(kind, n):
    """Persistent worker: set up, say "ready", then time one solve per "run" line on stdin;
    "done" prints the summary (steps, error, peak memory) and exits."""
    if kind == "pairs":
        return serve_pairs(n)
    if kind == "hj":
        run, summary = setup_hj(n)
    else:
        run, summary = setup_ours(n, parallel=KERNELS[kind.split("-")[0]], ahead=kind.endswith("band"))
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        if line.strip() == "run":
            print(json.dumps({"wall": run()}), flush=True)
        else:
            print(json.dumps(summary()), flush=True)
            return


class Worker:
    """A solver in its own process (own numba/jax state, own peak-memory count), driven round
    by round so that every solver's k-th run happens next to the others' k-th run."""

    def __init__(self, kind, n):
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", kind, str(n)]
        self.p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                  cwd=ROOT)
        self.walls = []
        self.error = None
        self._read()

    def _read(self):
        line = self.p.stdout.readline()
        if not line:
            self.error = f"worker exited with {self.p.wait()}"
            return None
        return json.loads(line)

    def ask(self, word):
        if self.error:
            return None
        self.p.stdin.write(word + "\n")
        self.p.stdin.flush()
        return self._read()

    def run(self):
        time.sleep(SETTLE_S)  # let the previous solver's spinning worker threads go idle
        r = self.ask("run")
        if r is not None:
            self.walls.append(r["wall"])
            return r["wall"]
        return None

    def finish(self):
        r = self.ask("done")
        self.p.wait()
        if r is None:
            return {"error": self.error}
        return {"wall": float(np.median(self.walls)), "walls": self.walls, **r}


def hj_available():
    try:
        import hj_reachability  # noqa: F401
        import jax  # noqa: F401
    except Exception as exc:  # ImportError or a jax/hj incompatibility
        print(f"hj_reachability not available ({type(exc).__name__}: {exc}); skipping it. "
              "Install the bench extra: .venv/bin/pip install -e '.[bench]'", file=sys.stderr)
        return False
    return True


HJ = "hj_reachability 0.7.0"
KERNELS = {"auto": "auto", "prange": True, "serial": False}  # worker kind -> solve_phi(parallel=)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[201, 501, 1001])
    ap.add_argument("--markdown", type=Path, help="also write the table (markdown) to this file")
    ap.add_argument("--rounds", type=int, default=5,
                    help="timed rounds per size; a round runs each solver once, back to back")
    ap.add_argument("--no-hj", action="store_true", help="skip hj_reachability")
    ap.add_argument("--no-river", action="store_true", help="skip the realistic river solve")
    ap.add_argument("--contended", action="store_true",
                    help="run every case with a CPU-burning competitor process (one busy core)")
    ap.add_argument("--pairs", action="store_true",
                    help="only the kernel choice: default vs serial vs prange in one process, "
                         "quiet and contended rounds alternating (a markdown table on stdout)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="--pairs: solves of each kernel per round (interleaved; the round keeps the median)")
    ap.add_argument("--stationary", action="store_true",
                    help="hj_reachability, the level set and the stationary solver (method=\"sweep\") "
                         "in one process on the disk problem at --horizon (a markdown table)")
    ap.add_argument("--horizon", type=float, default=HORIZON,
                    help="--stationary: the solve horizon in seconds (default %(default)s)")
    ap.add_argument("--compare-region", choices=["stylised", "junction"],
                    help="the level set against the stationary solver on a region's real policies")
    ap.add_argument("--resolution", type=float, default=10.0,
                    help="--compare-region: grid cell size in metres (default %(default)s)")
    ap.add_argument("--phases", type=int, default=1,
                    help="--compare-region: tide phases built (the first is solved; default %(default)s)")
    ap.add_argument("--boundary", choices=["faces", "subcell"], default="faces",
                    help="--compare-region: the sweep's target boundary (mttr's boundary=)")
    ap.add_argument("--worker", nargs="*", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        from tasks.numba_target import prefer_wide_vectors

        prefer_wide_vectors()  # as the CLI does: before any numba function exists in the worker
        if a.worker[0] == "river":
            print(json.dumps(worker_river()))
        else:
            serve(a.worker[0], int(a.worker[1]))
        return

    if a.stationary:
        run_stationary(a)
        return
    if a.compare_region:
        compare_region(a.compare_region, a.resolution, a.phases, a.boundary)
        return
    if a.pairs:
        print("| grid | machine | default (s) | serial (s) | prange (s) | default / serial, per round "
              "(min–max) | A/A: serial again / serial | prange / serial | rounds × repeats |\n"
              "|---|---|---|---|---|---|---|---|---|")
        run_pairs(a)
        return
    use_hj = not a.no_hj and hj_available()
    competitor = start_competitor() if a.contended else None
    try:
        rows = run_sizes(a, use_hj)
    finally:
        if competitor is not None:
            competitor.kill()
            competitor.wait()
    head = ["| grid | solver | wall, median (s) | min–max (runs) | RK3 steps | ns/cell/step | max err (s) | max ΔV vs full grid (s) | peak mem Δ (MB) |",
            "|---|---|---|---|---|---|---|---|---|"]
    table = "\n".join(head + rows)
    river = ""
    if not a.no_river:
        competitor = start_competitor() if a.contended else None
        try:
            r = run_worker(["river"])
        finally:
            if competitor is not None:
                competitor.kill()
                competitor.wait()
        if "error" in r:
            river = f"River solve failed: {r['error']}"
        else:
            river = (f"Realistic solve (serial nogil kernel, accuracy high): 750 × 1000 river raster, 2 m cells, "
                     f"{100 * r['water_fraction']:.0f} % water, V_shore (a_shore 0.5 m/s, currents ≤ 1.1 m/s, "
                     f"horizon 600 s): **{r['wall']:.2f} s**, peak memory Δ {r['mem']:.0f} MB, "
                     f"{100 * r['finite_water']:.0f} % of water cells reached, max V {r['max_V_water']:.0f} s.")
    print()
    print(table)
    print()
    print(river)
    if a.markdown:
        import platform

        cpu = subprocess.run("lscpu | grep 'Model name'", shell=True, capture_output=True, text=True).stdout.strip()
        date = subprocess.run(["date", "-u"], capture_output=True, text=True).stdout.strip()
        mode = " --contended" if a.contended else ""
        cond = ("with one CPU-burning competitor process started by the script for the whole run"
                if a.contended else "no competitor started (the machine's own load only)")
        text = (f"## Solver\n\nMachine: `{cpu}`, {os.cpu_count()} CPUs visible, Python {platform.python_version()}; "
                f"date: {date}; {cond}. Command: `.venv/bin/python benchmarks/solve.py{mode} --markdown {a.markdown}`.\n"
                "Problem and definitions: see the docstring of benchmarks/solve.py (WENO5 + TVD-RK3, LLF, "
                "CFL 0.75, float64, disk target r = 10 m in 100 m × 100 m, w = (0.5, 0.2) m/s, s = 1 m/s, "
                "horizon 8 s; wall = median of the timed runs; ns/cell/step = wall / (n² × RK3 steps)).\n\n" + HJ_NOTE + "\n\n" + table + "\n\n"
                + river + "\n")
        a.markdown.parent.mkdir(parents=True, exist_ok=True)
        a.markdown.write_text(text)


def start_competitor():
    """A process that keeps one core busy (``while True: pass``), as a neighbour would."""
    p = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    time.sleep(0.5)
    return p


def run_sizes(a, use_hj):
    rows = []
    for n in a.sizes:
        workers = {}
        for grid, suffix in (("full grid", ""), ("narrow band", "-band")):
            for label, kind in (("default", "auto"), ("serial nogil", "serial"), ("prange", "prange")):
                if kind == "prange" and not suffix:
                    continue  # the prange kernels alone: narrow band only (contended, minutes)
                workers[f"ours, {grid} ({label})"] = Worker(kind + suffix, n)
        if use_hj:
            workers[HJ] = Worker("hj", n)
        groups = {"full grid": [k for k in workers if "full" in k],
                  "narrow band": [k for k in workers if "band" in k]}
        ratios = {g: [] for g in groups}  # per round: hj / default of ours, runs back to back
        vs_serial = {g: [] for g in groups}  # per round: default / serial
        solvers = list(workers)
        for i in range(a.rounds):  # the order rotates, so that no solver always runs first
            order = solvers[i % len(solvers):] + solvers[:i % len(solvers)]
            walls = {k: workers[k].run() for k in order}
            for g, names in groups.items():
                default, serial = walls[names[0]], walls[names[1]]
                if default is not None and serial is not None:
                    vs_serial[g].append(default / serial)
                if use_hj and walls.get(HJ) is not None and default is not None:
                    ratios[g].append(walls[HJ] / default)
        res = {k: w.finish() for k, w in workers.items()}
        first = len(rows)
        for name, r in res.items():
            if "error" in r:
                rows.append(f"| {n}² | {name} | failed: {r['error']} | | | | | | |")
                continue
            ns = r["wall"] / (n * n * r["steps"]) * 1e9
            spread = f"{min(r['walls']):.3f}–{max(r['walls']):.3f} ({len(r['walls'])})"
            dv = f"{r['dV']:.1e}" if "dV" in r else "–"
            rows.append(f"| {n}² | {name} | {r['wall']:.3f} | {spread} | {r['steps']} | {ns:.1f} | {r['err']:.4f} | {dv} | {r['mem']:.0f} |")
        parts = []
        for g, names in groups.items():
            dflt = res[names[0]]
            if "error" in dflt:
                continue
            vs = vs_serial[g] or [float("nan")]
            part = f"{g}: default / serial per round {np.median(vs):.2f} (max {max(vs):.2f})"
            if use_hj and "error" not in res[HJ] and ratios[g]:
                rr = ratios[g]
                part += (f", hj / default {res[HJ]['wall'] / dflt['wall']:.1f}× (per round {np.median(rr):.1f}×, "
                         f"{min(rr):.1f}–{max(rr):.1f})")
            parts.append(part)
        rows.append(f"| {n}² | **ratios** (of medians; per-round median, min–max): {'; '.join(parts)} | | | | | | | |")
        print("\n".join(rows[first:]), flush=True)
    return rows


if __name__ == "__main__":
    main()
