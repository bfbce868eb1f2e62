"""The level-set MTTR solve of tasks/solve/mttr.py, tile by tile over dask.distributed.

Every tile (tasks/solve/tiles.py) advances its window on a worker for a *round* of ``k`` steps
with the step the whole-grid solve would take (the CFL step of the fastest cell of all tiles),
then keeps its core; the next round's window is put together from its own core and its
neighbours' cores (the halo exchange). A step reads at most ``3 × GHOST`` = 9 cells away (three
RK stages of a WENO stencil), so with ``halo ≥ 9k`` the errors a window's edge makes (the ghost
extrapolation, the missing cells beyond) reach no core cell within a round: each core follows
the whole-grid solve. The rest follows from the values alone: frozen cells (φ < −band, φ == g)
and the dormant tiles of the narrow band ahead are rebuilt from φ at every restart
(tasks.solve.mttr.kernel_state), φ0 and g are computed on the window, which is exact in the
core when the halo also covers the clamp distance and the band (:func:`needed_halo`).

The whole solve stops early when a step reaches no cell and lowers φ nowhere; that test is
global, so every tile reports its core's counts after every step, the coordinator sums them,
and a round in which the whole solve would have stopped is done again, cut at that step.
Cells of no tile (no water within ``keep`` cells) are held at the clamp level: exact for a map
that avoids land (the constraint holds them there in the whole solve too); for a map without
avoid set the front does not cross the left-out land (docs/tiles.md).

Arrays are ``[iy, ix]`` (y up), metres, m/s, seconds. Tasks are plain functions of small
arguments and of the futures of earlier ones; the coordinator moves only per-step counts.
"""

from __future__ import annotations

import math
import operator
import time
from contextlib import contextmanager
from dataclasses import dataclass

import dask
import numpy as np
from distributed import Client, LocalCluster

from tasks.solve import levelset
from tasks.solve.mttr import (ACCURACY, DEFAULT_BAND_CELLS, DEFAULT_CFL, ahead_cells, ahead_level,
                              kernel_state, mttr)
from tasks.solve.signed_distance import signed_distance
from tasks.solve.tiles import Tile, TileIndex
from tasks.solve.tiles_files import read_tile

STEP_REACH = 3 * levelset.GHOST  # cells one step (≤ 3 RK stages of radius GHOST) reads


@dataclass(frozen=True)
class TiledMap:
    """One map to solve on the tiles of ``folder``: the mask variable ``target``, optional
    ``avoid`` variable, flow of tide ``phase``; ``control``/``disturbance`` m/s, ``horizon`` s,
    ``accuracy``, ``cfl``, ``band`` (cells) as :func:`tasks.solve.mttr.mttr`."""

    folder: str
    target: str
    phase: str
    control: float
    horizon: float
    disturbance: float = 0.0
    avoid: str | None = None
    accuracy: str = "high"
    cfl: float = DEFAULT_CFL
    band: float = DEFAULT_BAND_CELLS

    @property
    def s(self) -> float:
        return float(self.control) - float(self.disturbance)


def needed_halo(spacing, flat: float, band_m: float, steps_per_round: int) -> int:
    """Halo cells a round of ``steps_per_round`` steps needs: the steps' domain of dependence,
    and the distances over which φ0 = clamp(signed distance) and g must be exact in the core —
    the clamp level ``flat`` (m) and the band (m) plus one stencil behind the front."""
    dy, dx = spacing
    h = min(dx, dy)
    return max(STEP_REACH * steps_per_round, math.ceil(flat / h) + 1,
               math.ceil((band_m + levelset.GHOST * max(dx, dy)) / h) + 1)


# --- the tasks (run on workers) ------------------------------------------------------------


def tile_rate(m: TiledMap, t: Tile, spacing) -> tuple[float, bool]:
    """(max over the core of (|u|+s)/dx + (|v|+s)/dy in 1/s, whether the core holds avoid
    cells outside the target): what the global step and the avoid switch need."""
    a = read_tile(m.folder, t.id, [m.target, "u", "v"] + ([m.avoid] if m.avoid else []), m.phase)
    cy, cx = t.core_in_window
    dy, dx = spacing
    u, v = a["u"][cy, cx], a["v"][cy, cx]
    for name in ("u", "v"):
        if not np.isfinite(a[name]).all():
            raise ValueError(f"flow {name} of tile {t.id} (phase {m.phase}) contains NaN or inf; "
                             "repair the flow before cutting tiles")
    rate = float(np.max((np.abs(u) + m.s) / dx + (np.abs(v) + m.s) / dy))
    has_avoid = bool(m.avoid) and bool((a[m.avoid] & ~a[m.target])[cy, cx].any())
    return rate, has_avoid


def prepare(m: TiledMap, index: TileIndex, tid: str, flat: float, has_g: bool) -> dict:
    """The tile's constant data for every round: flow, g (clamped), its neighbours' cores."""
    t = index.tiles[tid]
    a = read_tile(m.folder, t.id, [m.target, "u", "v"] + ([m.avoid] if m.avoid else []), m.phase)
    spacing = index.grid.spacing
    target = a[m.target]
    phi0 = signed_distance(target, spacing)
    g = None
    if has_g:
        avoid = a[m.avoid] & ~target
        g = np.minimum(-signed_distance(avoid, spacing), flat)
        phi0 = np.maximum(phi0, g)
    phi0 = np.minimum(phi0, flat)
    cy, cx = t.core_in_window
    return {"id": tid, "u": a["u"], "v": a["v"], "g": g, "core": (cy, cx), "boxes": neighbour_boxes(index, t),
            "phi0_core": np.ascontiguousarray(phi0[cy, cx]), "shape": t.window_shape}


def neighbour_boxes(index: TileIndex, t: Tile) -> list:
    """Per neighbour of ``t`` (in ``t.neighbours`` order): (slices of t's window, slices of the
    neighbour's core) of the cells of its core inside t's window — t's halo from that tile."""
    wy0, _, wx0, _ = t.window
    out = []
    for nid in t.neighbours:
        ny0, ny1, nx0, nx1 = index.tiles[nid].core
        y0, y1 = max(ny0, t.window[0]), min(ny1, t.window[1])
        x0, x1 = max(nx0, t.window[2]), min(nx1, t.window[3])
        out.append(((slice(y0 - wy0, y1 - wy0), slice(x0 - wx0, x1 - wx0)),
                    (slice(y0 - ny0, y1 - ny0), slice(x0 - nx0, x1 - nx0))))
    return out


def _frozen(phi, g, band_m):
    """The freeze rule of levelset._is_frozen on arrays."""
    f = phi < -band_m
    if g is not None:
        f |= phi == g
    return f


def init_state(st: dict, band_m: float) -> dict:
    """Round 0: the core's φ0 and V (0 in the target, inf elsewhere), with its unreached count."""
    phi = st["phi0_core"].copy()
    V = np.where(phi < 0, 0.0, np.inf)
    g = None if st["g"] is None else st["g"][st["core"]]
    return {"phi": phi, "V": V, "stats": [(int(np.count_nonzero(np.isinf(V) & ~_frozen(phi, g, band_m))), 0)]}


def advance(st: dict, own: dict, *neighbours: dict, p: dict, n0: int, nsteps: int) -> dict:
    """Up to ``nsteps`` steps of the tile's window from step ``n0``: the window's φ from the
    cores of this tile and its neighbours (cells of no tile at the clamp level), the kernel
    restarted there (tasks.solve.mttr.kernel_state), stepped one step at a time so that the
    core's counts after every step can be reported. Returns the core's φ, V and the counts
    (unreached, decreased) per step."""
    t0 = time.perf_counter()
    phi = np.full(st["shape"], p["flat"])
    cy, cx = st["core"]
    phi[cy, cx] = own["phi"]
    for (mine, theirs), nb in zip(st["boxes"], neighbours):
        phi[mine] = nb["phi"][theirs]
    V = np.full(st["shape"], np.inf)
    V[cy, cx] = own["V"]
    g = st["g"]
    dt = p["dt"]
    problem, work, tiles, at = kernel_state(phi, g, st["u"], st["v"], p["s"], p["spacing"], dt, p["horizon"],
                                            p["scheme"], p["stages"], band_m=p["band_m"], flat=p["flat"],
                                            V=V, t=n0 * dt, steps=n0)
    G = levelset.GHOST
    gc = None if g is None else g[cy, cx]
    core = lambda: work.bufs[work.order[0]][G:-G, G:-G][cy, cx]  # noqa: E731
    prev = core().copy()
    stats = []
    cell_steps = 0
    for _ in range(nsteps):
        if not at.t < p["horizon"]:
            break
        cell_steps += _active_cells(work.runs[at.which], at.nrun)
        # the tile's own stop tests are the whole grid's business (the coordinator's): one step
        at, _ = levelset.advance_serial(problem, work, tiles, at._replace(unreached=max(at.unreached, 1)), 1)
        cur = core()
        ndec = int(np.count_nonzero(prev - cur > problem.tol))
        unreached = int(np.count_nonzero(np.isinf(work.V[cy, cx]) & ~_frozen(cur, gc, p["band_m"])))
        stats.append((unreached, ndec))
        prev = cur.copy()
    return {"phi": prev, "V": np.ascontiguousarray(work.V[cy, cx]), "stats": stats, "t": at.t,
            "changed": not np.array_equal(prev, own["phi"]), "cell_steps": cell_steps,
            "wall_s": time.perf_counter() - t0}


def solve_whole(m: TiledMap, t: Tile, spacing) -> dict:
    """The one tile whose window is the whole grid, solved as one task: mttr with the serial
    kernel on the tile file's arrays (what the rounds would give, without their overhead)."""
    t0 = time.perf_counter()
    a = read_tile(m.folder, t.id, [m.target, "u", "v"] + ([m.avoid] if m.avoid else []), m.phase)
    V = mttr(a[m.target], (a["u"], a["v"]), spacing=spacing, control=m.control, disturbance=m.disturbance,
             horizon=m.horizon, avoid=a[m.avoid] if m.avoid else None, accuracy=m.accuracy, parallel=False,
             progress=False, cfl=m.cfl, band=m.band)
    return {"V": V, "wall_s": time.perf_counter() - t0}


def _active_cells(runs, nrun) -> int:
    return int(np.sum(runs[2, :nrun] - runs[1, :nrun], dtype=np.int64))


def _small(r: dict) -> dict:
    return {k: r[k] for k in ("stats", "t", "changed", "cell_steps", "wall_s") if k in r}


# --- the coordinator -----------------------------------------------------------------------


def first_stop(before: int, stats) -> int | None:
    """Steps of ``stats`` [(unreached, decreased)] (whole-grid sums, in order) after which the
    whole-grid solve stops: a step that reaches no cell and lowers φ nowhere (counted), or no
    unreached cell left; None: it goes on. ``before``: unreached cells before the first."""
    for i, (unreached, ndec) in enumerate(stats):
        if (unreached == before and ndec == 0) or unreached == 0:
            return i + 1
        before = unreached
    return None


def check_map(m: TiledMap, index: TileIndex) -> None:
    """The checks every tiled solver makes before it submits a task: a map it can solve
    (control > disturbance ≥ 0 m/s, horizon > 0 s) on an index that holds a tile."""
    if not (m.control > 0 and 0 <= m.disturbance < m.control and m.horizon > 0):
        raise ValueError("control must exceed disturbance >= 0 (m/s) and horizon must be positive (s)")
    if not index.tiles:
        raise ValueError("the tile index holds no tile (no water in the grid)")


def single_tile(index: TileIndex) -> Tile | None:
    """The one tile whose window is the whole grid (a junction-sized region, solved as one
    task with nothing to exchange), else None."""
    if len(index.tiles) != 1:
        return None
    only = next(iter(index.tiles.values()))
    return only if only.window == (0, index.grid.ny, 0, index.grid.nx) else None


def tiled_mttr(index: TileIndex, m: TiledMap, client: Client, *, steps_per_round: int | None = None) -> dict:
    """V (s) per tile core — ``{"V": {tile id: [iy, ix] array of its core}, ...}`` — equal to
    :func:`tasks.solve.mttr.mttr` on the same grid (ahead="auto", the serial kernel) up to the
    last bits. ``steps_per_round``: default the most the halo allows (halo // 9); the halo
    must also cover :func:`needed_halo`, else a ValueError names the tile cutter's ``halo``.
    Also returns steps, rounds, redone rounds, tasks, the per-tile cost (cell-steps, wall s,
    rounds run), the halo cells a full exchange moves, and ``trace``: per round the
    coordinator's wall and each task's own (what benchmarks/delta.py projects from).
    One tile whose window is the whole grid is solved as one task (``steps`` and ``dt`` None,
    cost in cells rather than cell-steps)."""
    if m.accuracy not in ACCURACY:
        raise ValueError(f"accuracy must be one of {sorted(ACCURACY)}, got {m.accuracy!r}")
    check_map(m, index)
    spacing = index.grid.spacing
    dy, dx = spacing
    k = steps_per_round or index.halo // STEP_REACH
    if k < 1:
        raise ValueError(f"halo {index.halo} cells is below one step's reach ({STEP_REACH}); cut the tiles "
                         "with a larger halo")
    ids = sorted(index.tiles)
    only = single_tile(index)
    if only is not None:
        # one tile covers the grid (a junction-sized region): no halo to exchange, one task
        t_round = time.perf_counter()
        r = client.submit(solve_whole, m, only, spacing, pure=False).result()
        return {"V": {only.id: r["V"]}, "steps": None, "rounds": 1, "redone": 0, "tasks": 1, "dt": None,
                "steps_per_round": None, "cost": {only.id: [only.cells, r["wall_s"], 1]},
                "halo_cells_per_round": 0, "trace": [(time.perf_counter() - t_round, [(only.id, r["wall_s"])])]}
    rates = client.gather([client.submit(tile_rate, m, index.tiles[i], spacing, pure=False) for i in ids])
    dt = m.cfl / max(r for r, _ in rates)
    has_g = any(h for _, h in rates)
    steps_max = math.ceil(m.horizon / dt)
    flat = ahead_level(spacing, ahead_cells(steps_max))
    band_m = float(m.band) * max(dx, dy)
    need = needed_halo(spacing, flat, band_m, k)
    if index.halo < need:
        raise ValueError(f"the tiles' halo of {index.halo} cells is too small for this solve "
                         f"(needs {need}: {k} steps a round, clamp {flat:g} m, band {band_m:g} m); "
                         "cut the tiles with halo >= that")
    scheme, stages = ACCURACY[m.accuracy]
    p = {"flat": flat, "dt": dt, "s": m.s, "spacing": spacing, "horizon": float(m.horizon),
         "scheme": scheme, "stages": stages, "band_m": band_m}
    static = {i: client.submit(prepare, m, index, i, flat, has_g, pure=False) for i in ids}
    states = {i: client.submit(init_state, static[i], band_m, pure=False) for i in ids}
    last = dict(zip(ids, (s[0][0] for s in client.gather(
        [client.submit(operator.itemgetter("stats"), states[i]) for i in ids]))))  # unreached per tile
    before = sum(last.values())
    changed = dict.fromkeys(ids, True)
    n = rounds = redone = tasks = 0
    cost = {i: [0, 0.0, 0] for i in ids}  # cell-steps, wall s, rounds run
    trace = []  # per round: (coordinator wall s, [(tile, task wall s), ...]) of the rounds kept
    while True:
        t_round = time.perf_counter()
        full = m.horizon - (n + k - 1) * dt >= dt  # no step of the round is the short last one
        # a tile whose window is as it was when it last changed nothing changes nothing again
        # (the kernel is deterministic); the short last step is run everywhere
        run = [i for i in ids if not full or changed[i]
               or any(changed[j] for j in index.tiles[i].neighbours)]
        new, small = _round(client, index, run, static, states, p, n, k)
        tasks += 2 * len(run)
        rounds += 1
        nsteps = len(small[run[0]]["stats"]) if run else k
        sums = _sums(ids, small, last, nsteps)
        stop = first_stop(before, sums)
        if stop is not None and stop < nsteps:  # the whole grid stopped inside the round
            new, small = _round(client, index, run, static, states, p, n, stop)
            tasks += 2 * len(run)
            redone += 1
            nsteps = stop
            sums = sums[:stop]
        trace.append((time.perf_counter() - t_round, [(i, small[i]["wall_s"]) for i in run]))
        for i in ids:
            if i in small:
                r = small[i]
                cost[i][0] += r["cell_steps"]
                cost[i][1] += r["wall_s"]
                cost[i][2] += 1
                changed[i] = r["changed"]
                states[i] = new[i]
                if r["stats"]:
                    last[i] = r["stats"][-1][0]
            else:
                changed[i] = False
        n += nsteps
        if sums:
            before = sums[-1][0]
        if stop is not None or nsteps == 0 or not m.horizon - n * dt > 0:
            break
    V = dict(zip(ids, client.gather([client.submit(operator.itemgetter("V"), states[i]) for i in ids])))
    halo_cells = sum((mine[0].stop - mine[0].start) * (mine[1].stop - mine[1].start)
                     for i in ids for mine, _ in neighbour_boxes(index, index.tiles[i]))
    return {"V": V, "steps": n, "rounds": rounds, "redone": redone, "tasks": tasks, "dt": dt,
            "steps_per_round": k, "cost": cost, "halo_cells_per_round": halo_cells, "trace": trace}


def _sums(ids, small, last, nsteps):
    """Whole-grid (unreached, decreased) per step of a round: the tiles that ran report theirs,
    an idle tile its last unreached count and no decrease."""
    out = []
    for step in range(nsteps):
        u = d = 0
        for i in ids:
            if i in small:
                u += small[i]["stats"][step][0]
                d += small[i]["stats"][step][1]
            else:
                u += last[i]
        out.append((u, d))
    return out


def _round(client, index, run, static, states, p, n0, nsteps):
    """Submit one round of the tiles ``run``; returns (their futures, their small results)."""
    new = {i: client.submit(advance, static[i], states[i], *[states[j] for j in index.tiles[i].neighbours],
                            p=p, n0=n0, nsteps=nsteps, pure=False) for i in run}
    small = dict(zip(run, client.gather([client.submit(_small, new[i], pure=False) for i in run])))
    return new, small


def assemble(index: TileIndex, cores: dict, fill=np.inf) -> np.ndarray:
    """The whole grid ``[iy, ix]`` from per-tile core arrays (cells of no tile: ``fill``). Builds
    the bounding raster: for checks on grids small enough to solve whole."""
    out = np.full(index.grid.shape, fill, dtype=np.float64)
    for tid, a in cores.items():
        cy0, cy1, cx0, cx1 = index.tiles[tid].core
        out[cy0:cy1, cx0:cx1] = a
    return out


# distributed's nanny sets MALLOC_TRIM_THRESHOLD_=65536 in every worker process it spawns (its
# "pre-spawn-environ": freed memory back to the OS at once). Any M_* setting also freezes glibc's
# mmap threshold at 128 KiB, so every grid-sized array a solve allocates is a fresh mmap whose pages
# fault in again (the junction at 5 m, V_shore: 23,493 minor faults in a worker, 0 in this process,
# and ~1.5-2x the CPU; docs/benchmarks.md, tfix). Unset here, the workers allocate as the process
# of a whole solve does (glibc's own thresholds); a value in this process's environment still wins.
WORKER_ENV_UNSET = ("MALLOC_TRIM_THRESHOLD_",)


@contextmanager
def tiled_client(dask_address: str | None = None, workers: int = 2, processes: bool = True):
    """A dask.distributed Client: of the scheduler at ``dask_address`` (its workers must see the
    tile folder at the same path), else of a LocalCluster of ``workers`` single-threaded worker
    processes (``processes=False``: threads of this process, which share its compiled solver),
    spawned without :data:`WORKER_ENV_UNSET`."""
    if dask_address:
        with Client(dask_address) as c:
            yield c
        return
    with dask.config.set({f"distributed.nanny.pre-spawn-environ.{k}": None for k in WORKER_ENV_UNSET}):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=processes, dashboard_address=None)
    with cluster, Client(cluster) as c:
        yield c


__all__ = ["TiledMap", "WORKER_ENV_UNSET", "tiled_mttr", "tiled_client", "assemble", "needed_halo", "first_stop",
           "check_map", "single_tile"]
