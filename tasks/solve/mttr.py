"""Minimum time to reach (MTTR) a target set under a steady flow, via dφ/dτ = min(0, Ĥ).

SPEC §3: φ(x, 0) = signed distance to the target (negative inside, zero set on cell faces),
H(x, p) = p·w(x) − s|p| with s = ā − b̄, local Lax–Friedrichs, upwind ENO/WENO derivatives,
TVD Runge–Kutta, CFL-limited constant step (the flow is steady). V(x) is the first time φ(x, ·)
crosses zero, interpolated linearly inside the step. Memory is O(grid): a few padded copies
of φ, no time history.

Work is spent only on *active* cells. A cell leaves the active list for good when it is held by
the avoid constraint (φ == g; exact) or lies more than ``band`` cells behind the front
(φ < −band·max(dx, dy)). Ahead of the front, φ0 is clamped at a level C ``ahead`` cells or more
away (:func:`clamp_ahead`), and cells whose neighbourhood is still exactly C are skipped (exact
for the clamped problem). Both bands are wide enough that V changes by far less than the
scheme's error (tests/test_solve_analytic.py measures it against ``band=None, ahead=None``,
which updates every cell).
The solve stops at the horizon, when no active cell is left unreached (V cannot change any
more; exact), or when a step reaches no new cell and changes φ nowhere.
"""

from __future__ import annotations

import math
import numbers
import sys
import time
from contextlib import contextmanager
from fractions import Fraction

import numba
import numpy as np

from tasks.solve import levelset
from tasks.solve.signed_distance import signed_distance
from tasks.solve.sweep import BOUNDARIES, solve_stationary
from tasks.solve.threads import free_cores

ACCURACY = {  # name -> (upwind scheme code, RK stages), as hj_reachability's with_accuracy
    "low": (1, 1),
    "medium": (2, 2),
    "high": (3, 3),
    "very_high": (5, 3),
}
DEFAULT_BAND_CELLS = 20.0
DEFAULT_CFL = 0.75
METHODS = ("levelset", "sweep")


def _spacing(spacing) -> tuple[float, float]:
    if np.ndim(spacing) == 0:
        dy = dx = float(spacing)
    else:
        sp = tuple(float(v) for v in np.asarray(spacing, dtype=float).ravel())
        if len(sp) != 2:
            raise ValueError(f"spacing must be a float or (dy, dx) in metres, got {spacing!r}")
        dy, dx = sp
    if not (math.isfinite(dy) and math.isfinite(dx) and dy > 0 and dx > 0):
        raise ValueError(f"spacing must be positive and finite (metres), got {spacing!r}")
    return dy, dx


def _mask(name: str, m, shape=None) -> np.ndarray:
    a = np.asarray(m)
    if a.ndim != 2:
        raise ValueError(f"{name} must be a 2-D [iy, ix] mask, got shape {a.shape}")
    if a.dtype != bool:
        if not np.isin(a, (0, 1)).all():
            raise ValueError(f"{name} must be a boolean mask (0/1 values), got dtype {a.dtype}")
        a = a.astype(bool)
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name} has shape {a.shape}, expected {shape} (the target's shape)")
    return a


def check_inputs(target, flow, spacing, control, disturbance, horizon, avoid, accuracy):
    """Validate and normalise the arguments of :func:`mttr`; every error names its argument."""
    target = _mask("target", target)
    if min(target.shape) < 2:
        raise ValueError(f"target must be at least 2 x 2 cells, got shape {target.shape}")
    if not target.any():
        raise ValueError("target is empty: no cell to reach")
    try:
        u, v = flow
    except (TypeError, ValueError):
        raise ValueError("flow must be a pair (u, v) of [iy, ix] arrays in m/s") from None
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    for name, a in (("flow u", u), ("flow v", v)):
        if a.shape != target.shape:
            raise ValueError(f"{name} has shape {a.shape}, expected {target.shape} (the target's shape)")
        if not np.isfinite(a).all():
            raise ValueError(f"{name} contains NaN or inf ({int((~np.isfinite(a)).sum())} cells); "
                             "repair the flow before solving")
    dy, dx = _spacing(spacing)
    control = float(control)
    disturbance = float(disturbance)
    if not (math.isfinite(control) and control > 0):
        raise ValueError(f"control (ā, m/s) must be positive and finite, got {control}")
    if not (math.isfinite(disturbance) and disturbance >= 0):
        raise ValueError(f"disturbance (b̄, m/s) must be >= 0 and finite, got {disturbance}")
    if disturbance >= control:
        raise ValueError(f"disturbance b̄={disturbance} m/s must be smaller than control ā={control} m/s "
                         "(the effective control ā − b̄ must be positive)")
    horizon = float(horizon)
    if not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon must be positive and finite (seconds), got {horizon}")
    if avoid is not None:
        avoid = _mask("avoid", avoid, target.shape)
        avoid = avoid & ~target
        if not avoid.any():
            avoid = None
    if accuracy not in ACCURACY:
        raise ValueError(f"accuracy must be one of {sorted(ACCURACY)}, got {accuracy!r}")
    return target, np.ascontiguousarray(u), np.ascontiguousarray(v), (dy, dx), control - disturbance, horizon, avoid


def mttr(target, flow, *, spacing, control, disturbance=0.0, horizon, avoid=None,
         accuracy="high", parallel="auto", progress=None, cfl=DEFAULT_CFL,
         band=DEFAULT_BAND_CELLS, ahead="auto", method="levelset",
         boundary="faces") -> np.ndarray:
    """Minimum time (s) to reach ``target`` with propulsion ``control`` against ``disturbance``.

    target: bool ``[iy, ix]`` (y increases with the row index); flow: (u, v) m/s, u toward +x
    (east), v toward +y (north); spacing: metres, float or (dy, dx); control ā, disturbance b̄:
    m/s, the solve uses s = ā − b̄ (the game equals a one-player problem for this dynamics);
    horizon: s; avoid: optional bool mask the trajectory may not enter (reach–avoid, cells that
    are also target count as target). accuracy: "low" | "medium" | "high" | "very_high"
    (upwind1+Euler, ENO2+RK2, WENO3+RK3, WENO5+RK3). parallel: "auto" (default) runs the numba
    prange kernels on the cores that no other process is using, re-decided every few
    milliseconds, and the serial kernel when fewer than two are free (tasks/solve/threads.py
    says why: the prange kernels collapse when a core is taken); True always the prange kernels
    (numba's thread count), for one solve at a time; ``False`` the serial ``nogil`` kernel that
    concurrent threads must use (bit-identical run to run; "auto" may mix the two kernels,
    which differ in the last bits with WENO5). progress: rich bar on a TTY unless False. band:
    cells behind the front still updated (None = all). ahead: cells ahead of the front that are
    updated (at least; φ0 is clamped at :func:`ahead_level`): "auto" = :func:`ahead_cells` of
    the solve's step count, a number ≥ 10,
    or None = no clamp, every cell is updated. Returns float64 seconds: 0 in the target, inf
    where not reached by ``horizon``.

    method: "levelset" (default) the time-dependent level-set solve above; "sweep" the
    stationary solver of tasks/solve/sweep.py (s|∇V| − w·∇V = 1 solved once, first-order
    semi-Lagrangian update in heap order; serial and ``nogil`` whatever ``parallel`` says; no
    time steps, so ``accuracy``, ``cfl``, ``band``, ``ahead`` and ``progress`` do not apply to it,
    though they are still checked).

    boundary: "faces" (default): the target is the union of its mask's squares (SPEC §3);
    "subcell" (``method="sweep"`` only): the mask read as samples of a smooth set at the cell
    centres, the sweep started from a sub-cell estimate of its boundary
    (tasks.solve.sweep.subcell_ring) — for masks rasterised from smooth shapes.
    """
    target, u, v, (dy, dx), s, horizon, avoid = check_inputs(
        target, flow, spacing, control, disturbance, horizon, avoid, accuracy)
    _check_parallel(parallel)
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(map(repr, METHODS))}, got {method!r}")
    if not (math.isfinite(cfl) and 0 < cfl <= 1):
        raise ValueError(f"cfl must be in (0, 1], got {cfl}")
    if band is not None and not band > 0:
        raise ValueError(f"band must be positive (cells) or None, got {band}")
    if not (ahead is None or (isinstance(ahead, str) and ahead == "auto")
            or (isinstance(ahead, numbers.Real) and not isinstance(ahead, bool)
                and math.isfinite(ahead) and ahead >= 10)):
        raise ValueError(f'ahead must be "auto", a number of cells >= 10, or None, got {ahead!r}')
    if boundary not in BOUNDARIES:
        raise ValueError(f"boundary must be one of {', '.join(map(repr, BOUNDARIES))}, got {boundary!r}")
    if boundary != "faces" and method != "sweep":
        raise ValueError(f"boundary={boundary!r} needs method='sweep' (the level set starts from the "
                         "faces' signed distance)")
    if method == "sweep":
        return solve_stationary(target, u, v, s, (dy, dx), horizon, avoid, rays=True,
                                boundary=boundary)[0]
    phi0 = signed_distance(target, (dy, dx))
    g = None
    if avoid is not None:
        g = -signed_distance(avoid, (dy, dx))
        phi0 = np.maximum(phi0, g)
    band_m = np.inf if band is None else float(band) * max(dx, dy)
    flat = np.inf
    if ahead is not None:
        if ahead == "auto":
            steps = math.ceil(horizon / time_step(u, v, s, (dy, dx), cfl))
            ahead = ahead_cells(steps)
        flat = ahead_level((dy, dx), ahead)
        phi0, g = clamp_ahead(phi0, g, flat)
    scheme, stages = ACCURACY[accuracy]
    show = progress is not False and sys.stderr.isatty()
    V, _ = solve_phi(phi0, g, u, v, s, (dy, dx), horizon, scheme, stages, cfl=cfl, band_m=band_m,
                     flat=flat, parallel=parallel, progress=show)
    return V


def _check_parallel(parallel):
    if not (isinstance(parallel, (bool, np.bool_)) or (isinstance(parallel, str) and parallel == "auto")):
        raise ValueError(f'parallel must be "auto", True or False, got {parallel!r}')


def ahead_cells(steps: int) -> float:
    """Cells between the front and the clamp level for a solve of ``steps`` RK steps:
    max(24, 8.4 + 5.45·ln steps) — 24.0 cells up to 14 steps, 30.5 at 58, 35.5 at 145, 38.9 at
    270, 39.3 at 289, 46.1 at 1000, 54.8 at 5000. The level itself, :func:`ahead_level`, lies up
    to 1.6 % farther (the next value the RK stages keep exact). This is the one statement of
    the distance; docs and comments refer here.

    A fit, not a bound: the clamp's effect on V decays exponentially with the distance (about
    ×0.58 per cell) and grows with the step count; with this rule the measured max |ΔV| stays
    at 1e-6 s or below, against scheme errors of 0.1 s (see :func:`clamp_ahead`)."""
    return max(24.0, 8.4 + 5.45 * math.log(max(int(steps), 1)))


def ahead_level(spacing, cells) -> float:
    """The level C (m) at which φ0 is clamped: the smallest j/64·2^k (64 ≤ j ≤ 128) at or above
    ``cells`` cells (so within 1.6 % of it) that the RK stages keep exact — a·C + b·C rounds
    to C for the weights (0, 1), (1/2, 1/2), (3/4, 1/4), (1/3, 2/3), with or without a fused
    multiply-add (:func:`kept_exact`) — which is what lets the solver skip flat cells."""
    dy, dx = spacing
    want = cells * max(dx, dy)
    k = math.floor(math.log2(want))
    for j in range(64, 129):
        c = math.ldexp(j, k - 6)
        if c >= want and kept_exact(c):
            return c
    raise AssertionError("unreachable: a power of two is always kept exact")


_RK_WEIGHTS = ((0.0, 1.0), (0.5, 0.5), (0.75, 0.25), (1.0 / 3.0, 2.0 / 3.0))


def kept_exact(c: float) -> bool:
    """Whether a·c + b·c == c in float64 for every RK stage's weights (a, b), evaluated as
    a·c + b·c, fma(a, c, b·c) or fma(b, c, a·c) (numba may contract either way); the fused forms
    are emulated exactly with fractions (round once)."""
    for a, b in _RK_WEIGHTS:
        if a * c + b * c != c:
            return False
        if float(Fraction(a) * Fraction(c) + Fraction(b * c)) != c:
            return False
        if float(Fraction(b) * Fraction(c) + Fraction(a * c)) != c:
            return False
    return True


def clamp_ahead(phi0, g, flat):
    """(min(φ0, C), min(g, C)): the narrow band ahead of the front.

    For this Hamiltonian (degree one in p) and min(0, ·), every level set of φ moves on its
    own, so a nondecreasing function of φ0 has the same zero level set at every time; the clamp
    only changes how the scheme sees the far field. The scheme smears the kink at C, and a
    little of that reaches back to the front. Measured max |ΔV| (s), WENO5 + RK3, as
    "problem (steps): clamp distance in cells → ΔV":

    - disk, w = (0.5, 0.2) m/s, s = 1 m/s, 201² (58): 16 → 4e-5, 32 → 5e-8, auto 31 → 9e-8
    - the same at 501² (145): 20 → 1e-4, 40 → 3e-7, auto 36 → 1e-6
    - the same at 1001² (289): 40 → 2e-8
    - disk, w = (0.9, 0), 201² (234): 24 → 2e-5, 32 → 5e-7, auto 38 → 6e-8
    - disk, w = (0.5, 0.2), 201², horizon 40 s (290): 32 → 9e-7, auto 39 → 7e-8
    - swirl + island, 120 × 150 (267; largest at the west edge): 32 → 1e-5, auto 39 → 3e-7,
      48 → 2e-8, 64 → 2e-12
    - disk, w = (1.5, 0), underactuated, 501² (468): 32 → 1e-6, auto 42 → 3e-8
    - disk, w = (0.9, 0), 501² (582): 32 → 1e-6, auto 43 → 1e-8
    - river 375 × 500, 4 m cells, horizon 600 s (512): 24 → 4e-4, 32 → 0, auto 42 → 0

    In exchange the solver skips every cell that is still flat at C; tests/test_solve_ahead.py
    and test_solve_analytic.py bound the change."""
    phi0 = np.minimum(phi0, flat)
    if g is not None:
        g = np.minimum(g, flat)
    return phi0, g


def time_step(u, v, s, spacing, cfl) -> float:
    """CFL-limited step (s): cfl / max over cells of (|u|+s)/dx + (|v|+s)/dy."""
    dy, dx = spacing
    rate = float(np.max((np.abs(u) + s) / dx + (np.abs(v) + s) / dy))
    return cfl / rate


def solve_phi(phi0, g, u, v, s, spacing, horizon, scheme, stages, *, cfl=DEFAULT_CFL,
              band_m=np.inf, flat=np.inf, parallel="auto", progress=False):
    """Run the scheme from initial data ``phi0`` (m) with optional avoid constraint ``g``
    (φ ≥ g, m). Returns (V seconds, number of steps). This is the kernel path the NumPy
    oracle in tests/solve_oracle.py reproduces. ``band_m`` (metres, where :func:`mttr`'s
    ``band`` counts cells): cells with φ < −band_m freeze; inf: none. ``flat`` (m): the value phi0 and g are clamped
    at (from :func:`ahead_level`, see :func:`clamp_ahead`); cells whose neighbourhood is all at
    ``flat`` are skipped, which changes no bit of V (levelset.tiles_init). inf: nothing is
    skipped. parallel: "auto" | True | False as in :func:`mttr`."""
    _check_parallel(parallel)
    ny, nx = phi0.shape
    if flat != np.inf:  # skipping is exact only for data clamped at a level the RK keeps exact
        if not (flat > 0 and kept_exact(float(flat))):
            raise ValueError(f"flat={flat!r} m is not a clamp level: use ahead_level()")
        if np.max(phi0) > flat or (g is not None and np.max(g) > flat):
            raise ValueError(f"phi0 and g must be clamped at flat={flat} m (clamp_ahead) "
                             "before cells flat at it can be skipped")
    V = np.full((ny, nx), np.inf)
    V[phi0 < 0] = 0.0
    problem, work, tiles, at = kernel_state(phi0, g, u, v, s, spacing, time_step(u, v, s, spacing, cfl),
                                            horizon, scheme, stages, band_m=band_m, flat=flat, V=V)
    V = work.V

    def run(at, parallel_kernel, nthreads, max_steps):
        if parallel_kernel:
            try:
                return levelset.advance_parallel(problem, work, tiles, at, nthreads, max_steps)
            finally:
                _POOL["last_parallel"] = time.perf_counter()
        return levelset.advance_serial(problem, work, tiles, at, max_steps)

    if parallel != "auto" and not progress:  # the whole solve in one compiled call
        at, _ = run(at, parallel, numba.get_num_threads(), np.iinfo(np.int64).max)
        return V, at.steps
    bar = None
    if progress:
        from rich.progress import Progress  # only with progress=True

        bar = Progress(transient=True)
        bar.start()
        task = bar.add_task("MTTR solve", total=horizon)
    most = numba.get_num_threads()
    per_step = None  # wall per step of the last slice (s); the first slice is 2 steps
    serial_run = 0  # serial slices in a row ("auto"): each one twice as long, up to SERIAL_SLICE_S
    pick = _KernelChoice()
    try:
        done = False
        while not done:
            if parallel == "auto":
                nthreads = pick.threads(most)
                kernel = nthreads >= 2
                serial_run = 0 if kernel else serial_run + 1
                wall = SLICE_S if kernel else min(SERIAL_SLICE_S, SLICE_S * 2.0 ** (serial_run - 1))
                k = 2 if per_step is None else max(1, min(256, int(wall / max(per_step, 1e-7))))
            else:
                nthreads, kernel, k = most, parallel, 16  # progress bar only: fixed slices
            t0, steps0 = time.perf_counter(), at.steps
            with _thread_count(nthreads if kernel else None):
                at, done = run(at, kernel, nthreads, k)
            per_step = (time.perf_counter() - t0) / max(1, at.steps - steps0)
            pick.record(kernel, per_step)
            if bar is not None:
                bar.update(task, completed=min(at.t, horizon))
    finally:
        if bar is not None:
            bar.stop()
    return V, at.steps


def kernel_state(phi, g, u, v, s, spacing, dt, horizon, scheme, stages, *, band_m, flat, V,
                 t=0.0, steps=0):
    """The time loop's state (levelset.Problem, Work, Tiles, At) from φ ``phi`` (m, [iy, ix],
    clamped at ``flat`` as :func:`solve_phi` checks), crossing times ``V`` (s, updated in place)
    and the clock (``t`` s after ``steps`` steps of the CFL step ``dt`` s). :func:`solve_phi`
    starts here at t = 0; the tiled solve (tasks/solve/tiled.py) restarts every tile here after
    each exchange of halos, with the whole grid's ``dt``: frozen cells (φ < −band_m, φ == g) are
    frozen again by a zero-length step and the dormant tiles rebuilt, which is exact because
    both follow from the values alone."""
    dy, dx = spacing
    ny, nx = phi.shape
    G = levelset.GHOST
    bufs = np.zeros((3, ny + 2 * G, nx + 2 * G))
    bufs[0, G:-G, G:-G] = phi
    has_g = g is not None
    g_arr = np.ascontiguousarray(g, dtype=np.float64) if has_g else np.zeros((1, 1))
    cap = ny * (nx // 2 + 1)  # most runs a row can split into, times rows
    runs = levelset.empty_runs(cap)
    runs[0, 0, :ny] = np.arange(ny)
    runs[0, 1, :ny] = 0
    runs[0, 2, :ny] = nx
    # A zero-length "step" from phi to itself: freezes what is frozen from the start.
    nrun, unreached, _ = levelset.finish_step(bufs[0], bufs[0], bufs[1], g_arr, has_g, band_m, V, 0.0,
                                              0.0, runs[0], ny, runs[1])
    bufs[1] = bufs[0]
    bufs[2] = bufs[0]
    tiles = levelset.tiles_state(bufs[0], g_arr, has_g, band_m, flat)
    # every tile row is dirty and every awake tile new: the runs of the awake tiles' non-frozen
    # cells, built from no runs (finish_step's in runs[1] are not used; finish_step is here for
    # V, the counts and the frozen copies)
    nrun = levelset.rebuild_runs(bufs[0], g_arr, has_g, band_m, tiles.awake, tiles.dirty, *runs[1], 0,
                                 *runs[0])
    coeffs = levelset.Coeffs(int(scheme), g_arr, has_g, u, v, float(s), 1.0 / dx, 1.0 / dy)
    problem = levelset.Problem(coeffs, int(stages), float(dt), float(horizon),
                               float(band_m), 1e-12 * max(dx, dy))  # tol: "φ did not change" (m)
    work = levelset.Work(bufs, np.array([0, 1, 2], dtype=np.int64), runs, V,
                         np.zeros(cap, dtype=np.int64), np.zeros(cap, dtype=np.int64),
                         np.zeros(cap, dtype=np.int32), np.zeros(cap, dtype=np.int32))
    at = levelset.At(float(t), int(steps), int(nrun), int(unreached), 0)  # current runs: runs[0]
    return problem, work, tiles, at


# Slices of the compiled loop between decisions (parallel="auto"): a parallel slice is about
# SLICE_S of wall, so that a competitor that starts mid-solve costs at most one slice at the
# parallel kernel's contended speed. Serial slices in a row double from SLICE_S up to
# SERIAL_SLICE_S: they risk nothing, and a slice costs ~0.14 ms of its own (the call into the
# compiled loop; the snapshot is 7 µs), measured 6 % of a 501² solve in 5 ms slices and < 1 % in
# 20 ms ones (docs/benchmarks-history.md, 2026-12-20); a snapshot that saw a passing blip
# costs one short serial slice, a competitor that stays costs 1 %, and one that leaves is
# noticed within SERIAL_SLICE_S.
SLICE_S = 0.005
SERIAL_SLICE_S = 0.02

# When this process last ran a parallel kernel (perf_counter s; process-wide, as numba's thread
# pool is). libgomp's workers spin for ~4-9 ms after a parallel region (measured, threads.py):
# until POOL_SPIN_S after one, the snapshot must count this process's runnable threads; later it
# may take them to be the caller alone (tasks.solve.threads.busy_elsewhere's ``own``).
_POOL = {"last_parallel": -math.inf}
POOL_SPIN_S = 0.05


class _KernelChoice:
    """parallel="auto": the thread count of the next slice. Parallel on the cores no other
    process is using right now (:func:`tasks.solve.threads.free_cores`, a snapshot), unless the
    last parallel slice was slower per step than the last serial one, or twice as slow as the
    slice before it (a competitor the snapshot missed): then serial for 4, 8, ... 64 slices."""

    def __init__(self):
        self.serial_step = None  # wall per step of the last serial slice (s)
        self.last_step = None  # wall per step of the last slice (s)
        self.backoff = 0  # serial slices left
        self.penalty = 2  # backoff after the next loss (doubles, at most 64)

    def threads(self, most: int) -> int:
        if self.backoff > 0:
            self.backoff -= 1
            return 1
        pool_asleep = time.perf_counter() - _POOL["last_parallel"] > POOL_SPIN_S
        return min(most, free_cores(1 if pool_asleep else None))

    def record(self, parallel_kernel: bool, per_step: float) -> None:
        if not parallel_kernel:
            self.serial_step = per_step
        elif ((self.serial_step is not None and per_step > self.serial_step)
              or (self.last_step is not None and per_step > 2.0 * self.last_step)):
            self.penalty = min(64, 2 * self.penalty)
            self.backoff = self.penalty
        self.last_step = per_step


@contextmanager
def _thread_count(n):
    """numba.set_num_threads(n) for the block (a thread-local setting), then back; None: no
    change."""
    if n is None:
        yield
        return
    before = numba.get_num_threads()
    numba.set_num_threads(n)
    try:
        yield
    finally:
        numba.set_num_threads(before)
