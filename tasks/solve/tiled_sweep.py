"""The stationary sweep (tasks/solve/sweep.py) tile by tile over dask.distributed: a monotone
Schwarz iteration on the water-only tiles, never the bounding raster.

Why not the level set's rounds (tasks/solve/tiled.py): there a round of k steps reads at most
9k cells, so a halo of 9k cells bounds what a core can depend on. The sweep has no steps: its
heap is global (a cell's final V may come from a neighbour of larger V, across the whole grid),
and V_shore has no stop where |w| > s, so no fixed halo bounds a core's domain of dependence.
What does hold: every update is a minimum of values that only decrease (ψ: interpolations with
non-negative weights; V: the semi-Lagrangian update away from the rim), so any value a solve
reached on part of the grid is an upper bound of the whole grid's fixed point. Hence:

- a *round* solves every dirty tile's window (its core grown by ``halo`` cells) with every cell
  started at or below the best value known for it (``given=``, tasks.solve.sweep): the window's
  own last values, lowered to its neighbours' cores where they overlap it; the window's edge is
  a wall, which only raises values, so the result is still an upper bound;
- the tile keeps its core and its window; a tile is dirty again when a neighbour's core lowered a
  cell inside its window; the iteration stops when no tile is dirty. Then every core satisfies
  its update with its neighbours' final values: the whole grid's fixed point (up to the loop's
  own tolerances, which is what tests/test_tiled_sweep.py measures).

ψ (the reachable set, only where |w| ≥ s somewhere in the whole grid) is iterated first, the same
way; V then reads each window's final ψ. The global choices of the whole solve — the branch on
|w|max against s, the first ring's reach and the heap's stop — take the whole grid's |w|max
(``w_max=``), gathered from the cores first. The halo needs only the local reach of one update:
the first ring's search (RING_REACH_MAX + 1 cells) and two stencil cells (:data:`MIN_HALO`).

Arrays ``[iy, ix]`` (y up), metres, m/s, seconds. Tasks are plain functions of small arguments
and of earlier futures; the coordinator moves only per-tile flags and walls.
"""

from __future__ import annotations

import operator
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor, as_completed

import numpy as np
from dask.task_spec import Task, TaskRef
from distributed import Client, get_worker

from tasks.solve.sweep import (PSI_TOL_CELLS, RING_REACH_MAX, V_RTOL, default_stop, reachability,
                               solve_stationary)
from tasks.solve.tiled import TiledMap, check_map, single_tile
from tasks.solve.tiles import TileIndex
from tasks.solve.tiles_files import read_tile

MIN_HALO = RING_REACH_MAX + 3  # cells: the first ring's search (reach + 1) and the stencil's 2
DEFAULT_SWEEP_HALO = 24
DEFAULT_MAPS_AT_ONCE = 4  # tiled_sweeps: the 5 m Delta, 2 phases, 152.9 s against 213 s at 1 or 2 (docs/benchmarks.md)
SHARED_MAPS = 2  # tiled_sweeps on the single tile: maps of one phase a task (a policy's V_shore and V_center)
STAGE_STOP = 2.0  # horizons: the first stage's stop where the whole solve has none (tiled_sweep)


def _window(core, halo: int, grid) -> tuple[int, int, int, int]:
    cy0, cy1, cx0, cx1 = core
    return max(0, cy0 - halo), min(grid.ny, cy1 + halo), max(0, cx0 - halo), min(grid.nx, cx1 + halo)


def _overlap(a, b):
    """(slices of window ``a``, slices of box ``b``) of their common cells, or None."""
    y0, y1, x0, x1 = max(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), min(a[3], b[3])
    if y0 >= y1 or x0 >= x1:
        return None
    return ((slice(y0 - a[0], y1 - a[0]), slice(x0 - a[2], x1 - a[2])),
            (slice(y0 - b[0], y1 - b[0]), slice(x0 - b[2], x1 - b[2])))


def plan_boxes(index: TileIndex, halo: int) -> dict:
    """Per tile: ``win`` its solve window (core grown by ``halo``), ``boxes`` [(neighbour, slices
    of the window, slices of the neighbour's core)] of the neighbours' cells inside it, and
    ``notify`` [(tile, slices of the core)] of its core cells inside each other tile's window."""
    g = index.grid
    win = {i: _window(t.core, halo, g) for i, t in index.tiles.items()}
    out = {i: {"win": win[i], "boxes": [], "notify": []} for i in index.tiles}
    for i, t in index.tiles.items():
        for j in t.neighbours:
            ov = _overlap(win[i], index.tiles[j].core)
            if ov is not None:
                out[i]["boxes"].append((j, *ov))
                out[j]["notify"].append((i, ov[1]))
    return out


# --- the tasks (run on workers) ------------------------------------------------------------


def map_names(m: TiledMap) -> list[str]:
    """The tile-file variables one map reads: its target, the flow, its avoid set."""
    return [m.target, "u", "v"] + ([m.avoid] if m.avoid else [])


def read_window(folder: str, index: TileIndex, tid: str, plan: dict, phase: str, names) -> dict:
    """The arrays ``names`` of one tile file (masks bool, flow of ``phase`` m/s) cut to the
    tile's solve window ``plan["win"]``: what every map of that phase on these tiles reads, so
    the maps of a phase read each file once (:func:`tiled_sweeps`)."""
    t = index.tiles[tid]
    a = read_tile(folder, tid, list(names), phase)
    wy0, wy1, wx0, wx1 = plan["win"]
    fy0, _, fx0, _ = t.window
    cut = (slice(wy0 - fy0, wy1 - fy0), slice(wx0 - fx0, wx1 - fx0))
    for name in ("u", "v"):
        if name in a and not np.isfinite(a[name]).all():
            raise ValueError(f"flow {name} of tile {tid} (phase {phase}) contains NaN or inf; "
                             "repair the flow before cutting tiles")
    return {n: np.ascontiguousarray(x[cut]) for n, x in a.items()}


def prepare(m: TiledMap, index: TileIndex, tid: str, plan: dict, window: dict | None = None) -> dict:
    """The tile's constant data: its solve window's target, avoid and flow (``window``:
    :func:`read_window`'s arrays, shared by the maps of a phase; default read here), the core
    as slices of it, |w|max of the core (m/s)."""
    a = read_window(m.folder, index, tid, plan, m.phase, map_names(m)) if window is None else window
    wy0, _, wx0, _ = plan["win"]
    u, v = a["u"], a["v"]
    cy0, cy1, cx0, cx1 = index.tiles[tid].core
    core = (slice(cy0 - wy0, cy1 - wy0), slice(cx0 - wx0, cx1 - wx0))
    target = a[m.target]
    avoid = a[m.avoid] if m.avoid else None
    w_max = float(np.sqrt(np.max(u[core] ** 2 + v[core] ** 2)))
    return {"id": tid, "u": u, "v": v, "target": target, "avoid": avoid, "core": core,
            "boxes": [(b[1], b[2]) for b in plan["boxes"]], "notify": plan["notify"], "w_max": w_max,
            "shape": target.shape}


def _core(r: dict) -> np.ndarray:
    """A tile state's core: a view of its window."""
    return r["win"][r["core"]]


def _given(st: dict, own, neighbours) -> np.ndarray:
    """The best value known for every window cell: the window's last values, lowered to the
    neighbours' cores (their states, None: none yet) where they overlap it (+inf where nothing
    is known)."""
    given = np.full(st["shape"], np.inf) if own is None else own["win"].copy()
    for (mine, theirs), nb in zip(st["boxes"], neighbours):
        if nb is not None:
            np.minimum(given[mine], _core(nb)[theirs], out=given[mine])
    return given


def _result(st: dict, own, win: np.ndarray, t0: float, work: int, truncated: bool = False) -> dict:
    core = win[st["core"]]
    lower = np.isfinite(core) if own is None else core < _core(own)
    notify = [j for j, box in st["notify"] if lower[box].any()]
    # the neighbours read the core from the state itself (no key of its own: one task a tile a
    # round less, one scheduler hop less along a round's Gauss–Seidel chain)
    return {"core": st["core"], "win": win, "notify": notify, "lowered": int(np.count_nonzero(lower)),
            "work": int(work), "truncated": bool(truncated), "wall_s": time.perf_counter() - t0}


def psi_solve(st: dict, own, *neighbours, p: dict) -> dict:
    """ψ (m) of the tile's window (tasks.solve.sweep.reachability) from the best known values.
    After its first round a window is a fixed point of its last values, so only the cells that
    its neighbours lowered seed the sweeps (the same ψ as every cell live, at a fraction of the
    updates: the 5 m Delta's ψ rounds, docs/benchmarks.md)."""
    t0 = time.perf_counter()
    stats: dict = {}
    given = _given(st, own, neighbours)
    seed = None if own is None else given < own["win"]
    psi = reachability(st["target"], st["u"], st["v"], p["s"], p["spacing"], st["avoid"], stats,
                       given=given, tol=p["psi_tol"], seed=seed)
    return _result(st, own, psi, t0, stats["psi_updates"])


def psi_window(st: dict, own, *neighbours) -> np.ndarray:
    """The window's final ψ: its own, lowered to its neighbours' final cores."""
    return _given(st, own, neighbours)


def v_solve(st: dict, psi, own, *neighbours, p: dict) -> dict:
    """V (s) of the tile's window (tasks.solve.sweep.solve_stationary, no horizon cut: the
    values above it still feed the neighbours) from the best known values."""
    t0 = time.perf_counter()
    if psi is None:  # |w| < s everywhere: every cell is inside R (as the whole solve)
        psi = np.zeros(st["shape"])
    stats: dict = {}
    given = _given(st, own, neighbours)
    # a window that was a fixed point (its last solve not stopped) needs only the cells that dropped
    seed = None if own is None or own["truncated"] else given < own["win"]
    V, pops = solve_stationary(st["target"], st["u"], st["v"], p["s"], p["spacing"], np.inf, avoid=st["avoid"],
                               stop=p["stop"], stats=stats, given=given, psi=psi, w_max=p["w_max"], rtol=p["rtol"],
                               seed=seed)
    return _result(st, own, V, t0, pops, truncated=bool(np.any(np.isfinite(V) & (V > p["stop"]))))


def _whole_solve(m: TiledMap, a: dict, spacing, rtol: float, psi_tol) -> dict:
    """One map on the single tile's arrays ``a`` (:func:`read_tile`'s): ψ where |w| reaches s,
    then solve_stationary with ``rays`` — what :func:`tasks.solve.mttr.mttr` runs."""
    t0 = time.perf_counter()
    avoid = a[m.avoid] if m.avoid else None
    target, u, v = a[m.target], a["u"], a["v"]
    w2 = float(np.max(u * u + v * v))
    psi = None
    if w2 >= m.s ** 2:  # the reachable set at this tolerance (solve_stationary's branch)
        psi = reachability(target, u, v, m.s, spacing, avoid, tol=psi_tol)
    V, pops = solve_stationary(target, u, v, m.s, spacing, float(m.horizon), avoid=avoid, psi=psi, rtol=rtol,
                               rays=True)
    return {"V": V, "pops": pops, "wall_s": time.perf_counter() - t0}


def whole_sweep(m: TiledMap, tid: str, spacing, rtol: float, psi_tol) -> dict:
    """The one tile whose window is the whole grid: solve_stationary on its file's arrays, with
    the second pass's straight paths (``rays``) as :func:`tasks.solve.mttr.mttr` runs it — the
    whole solve exactly. Tiles of a larger grid do without that pass: which cells it touches
    depends on the window solved (docs/tiles.md)."""
    return whole_sweeps([m], tid, spacing, rtol, psi_tol)[0]


def whole_sweeps(maps: list, tid: str, spacing, rtol: float, psi_tol) -> list[dict]:
    """:func:`whole_sweep` of each map of ``maps`` (one folder and phase) in one task, the tile
    file read once for them all: what a whole job does with its phase (one read for V_shore and
    V_center), where two tasks read the file twice and make two round trips (the junction at
    2 m: 0.11-0.24 s of CPU a read, busy; docs/benchmarks.md, tfix). The read's wall is in the
    first map's."""
    t0 = time.perf_counter()
    names: list = []
    for m in maps:
        names += [n for n in map_names(m) if n not in names]
    a = read_tile(maps[0].folder, tid, names, maps[0].phase)
    out = [_whole_solve(m, a, spacing, rtol, psi_tol) for m in maps]
    out[0]["wall_s"] += time.perf_counter() - t0 - sum(r["wall_s"] for r in out)
    return out


def _whole_result(tid: str, r: dict, t_round: float) -> dict:
    """:func:`tiled_sweep`'s result for the single tile solved as one task."""
    return {"V": {tid: r["V"]}, "steps": None, "rounds": 1, "psi_rounds": 0, "tasks": 1, "dt": None,
            "steps_per_round": None, "halo": 0, "cost": {tid: [r["pops"], r["wall_s"], 1]},
            "halo_cells_per_round": 0, "trace": [(time.perf_counter() - t_round, [(tid, r["wall_s"])])]}


def _core_cut(r: dict, horizon: float) -> np.ndarray:
    V = np.array(_core(r))
    V[V > horizon] = np.inf  # as the whole solve reports
    return V


def _small(r: dict) -> dict:
    return {k: r[k] for k in ("notify", "lowered", "work", "truncated", "wall_s")}


def _reported(task, topic: str, tag: int, st: dict, *args, p: dict) -> dict:
    """``task``'s state, its small report (:func:`_small`) sent to the coordinator as a worker
    event on ``topic``: the report takes no task of its own (a task a tile a round less)."""
    r = task(st, *args, p=p)
    get_worker().log_event(topic, [tag, st["id"], _small(r)])
    return r


# --- the coordinator -----------------------------------------------------------------------


class _Ref(int):
    """An argument of :func:`_graph`: the result of the task at this position of its list."""


def _graph(client: Client, tasks: list) -> list:
    """Futures of ``tasks`` — [(name, function, args, kwargs)]; an argument that is a
    :class:`_Ref` is an earlier task's result, a future one already computed or under way —,
    sent as one graph: one message to the scheduler, not one per task."""
    keys, dsk = [], {}
    for name, fn, args, kwargs in tasks:
        key = f"{name}-{uuid.uuid4().hex}"
        dsk[key] = Task(key, fn, *[TaskRef(keys[a]) if isinstance(a, _Ref) else a for a in args], **kwargs)
        keys.append(key)
    return client.get(dsk, keys, sync=False) if keys else []


EVENT_GRACE_S = 30.0  # s a finished round waits for its last worker events before asking the states


class _Reports:
    """The small reports of one map's tasks (:func:`_reported`), received as worker events."""

    def __init__(self, client: Client):
        self.client = client
        self.topic = f"tiled-sweep-{uuid.uuid4().hex}"
        self.got: dict = {}
        self.tag = 0
        self.cond = threading.Condition()
        client.subscribe_topic(self.topic, self._on)

    def _on(self, event) -> None:
        tag, tid, small = event[1]
        with self.cond:
            self.got.setdefault(tag, {})[tid] = small
            self.cond.notify_all()

    def next_tag(self) -> int:
        self.tag += 1
        return self.tag

    def wait(self, tag: int, futures: dict) -> dict:
        """{tile: report} of round ``tag`` once every tile of ``futures`` reported; a task that
        failed sends none, so its error is raised here. Where every task has finished and a
        report is still missing after EVENT_GRACE_S (an event is a message, not a result: a
        worker lost after its task, say), the missing ones are taken from their states by a task
        each, so a round never waits for ever."""
        finished_at = None
        while True:
            with self.cond:
                if len(self.got.get(tag, ())) == len(futures):
                    return self.got.pop(tag)
                self.cond.wait(0.5)
                if len(self.got.get(tag, ())) == len(futures):
                    return self.got.pop(tag)
            for f in futures.values():
                if f.status in ("error", "cancelled"):
                    f.result()
            if all(f.status == "finished" for f in futures.values()):
                finished_at = time.monotonic() if finished_at is None else finished_at
                if time.monotonic() - finished_at > EVENT_GRACE_S:
                    with self.cond:
                        got = self.got.pop(tag, {})
                    missing = [i for i in futures if i not in got]
                    got.update(zip(missing, self.client.gather(
                        [self.client.submit(_small, futures[i], pure=False) for i in missing])))
                    return got

    def close(self) -> None:
        self.client.unsubscribe_topic(self.topic)


def _iterate(client: Client, ids, nbrs: dict, task, static: dict, lead: dict, p: dict, cost: dict,
             trace: list, at: dict, reports: _Reports, states=None, dirty=None) -> tuple[dict, int, int, set]:
    """Rounds of ``task`` over the dirty tiles (default all) until none is dirty: (final states,
    rounds, tasks, the tiles whose last solve stopped at ``p["stop"]`` with cells above it).
    ``lead``: per tile the futures put before (own, neighbours...) — ψ's window for V; ``at``:
    per tile its (ty, tx). A task reads its neighbours' cores from their states (window and
    core slices), on whichever worker holds them.

    Gauss–Seidel over the tiles, like fast sweeping over cells: round r visits the dirty tiles in
    one of the four diagonal orders (r mod 4) and a tile takes the *new* core of a neighbour
    visited before it in the round (a dask dependency; the tiles of one anti-diagonal still run
    side by side), so values cross many tiles a round along the order instead of one. A
    neighbour's lowering that a tile has already read this round does not make it dirty.
    A round is one graph (:func:`_graph`) and its reports come as worker events (``reports``)."""
    states = dict.fromkeys(ids) if states is None else dict(states)
    dirty = set(ids) if dirty is None else set(dirty)
    truncated: set = set()
    rounds = tasks = 0
    while dirty:
        t_round = time.perf_counter()
        oy, ox = ((1, 1), (-1, -1), (1, -1), (-1, 1))[rounds % 4]
        run = sorted(dirty, key=lambda i: (oy * at[i][0] + ox * at[i][1], i))
        pos = {i: k for k, i in enumerate(run)}
        tag = reports.next_tag()
        # _Ref(pos[j]): the new state of a tile j put before i this round
        new = dict(zip(run, _graph(client, [
            (task.__name__, _reported, (task, reports.topic, tag, static[i], *lead.get(i, ()), states[i],
                                        *[_Ref(pos[j]) if pos.get(j, len(run)) < pos[i] else states[j]
                                          for j in nbrs[i]]), {"p": p})
            for i in run])))
        small = reports.wait(tag, new)
        tasks += len(run)
        rounds += 1
        dirty = set()
        for i in run:
            r = small[i]
            states[i] = new[i]
            # a tile visited after i this round has read i's new core already
            dirty.update(j for j in r["notify"] if j not in pos or pos[j] < pos[i])
            (truncated.add if r["truncated"] else truncated.discard)(i)
            c = cost[i]
            c[0] += r["work"]
            c[1] += r["wall_s"]
            c[2] += 1
        trace.append((time.perf_counter() - t_round, [(i, small[i]["wall_s"]) for i in run]))
    return states, rounds, tasks, truncated


def sweep_halo(index: TileIndex, halo: int | None) -> int:
    """The solve windows' cells beyond the core: ``halo`` (default DEFAULT_SWEEP_HALO) clipped to
    the tile files' halo, at least MIN_HALO."""
    halo = min(DEFAULT_SWEEP_HALO if halo is None else int(halo), index.halo)
    if halo < MIN_HALO:
        raise ValueError(f"the tiles' halo of {index.halo} cells is below the sweep's {MIN_HALO} "
                         "(the first ring's reach and the stencil); cut the tiles with a larger halo")
    return halo


def tiled_sweep(index: TileIndex, m: TiledMap, client: Client, *, halo: int | None = None, rtol: float = V_RTOL,
                psi_tol: float | None = None, windows: dict | None = None) -> dict:
    """V (s) per tile core — ``{"V": {tile id: [iy, ix] array of its core}, ...}`` — the fixed
    point of :func:`tasks.solve.sweep.solve_stationary` on the same grid (V = inf above the
    horizon, as it reports). ``halo``: cells of each solve window beyond its core (default
    DEFAULT_SWEEP_HALO, at least MIN_HALO, at most the tile files' halo); ``rtol`` and
    ``psi_tol`` (m, default PSI_TOL_CELLS cells): the loops' tolerances (tasks.solve.sweep).
    Also returns rounds (ψ's and V's), tasks, the per-tile cost (cells popped or swept, wall s,
    solves), the halo cells one full exchange moves, and ``trace`` (per round the coordinator's
    wall and each task's own). One tile whose window is the whole grid is one task. ``windows``:
    {tile id: future of :func:`read_window` on these tiles, ``m.phase``, the same halo, with
    :func:`map_names` of ``m``}, shared with other maps of the phase (default: read here)."""
    check_map(m, index)
    spacing = index.grid.spacing
    dy, dx = spacing
    psi_tol = PSI_TOL_CELLS * max(dx, dy) if psi_tol is None else float(psi_tol)
    ids = sorted(index.tiles)
    only = single_tile(index)
    if only is not None:
        t_round = time.perf_counter()
        r = client.submit(whole_sweep, m, only.id, spacing, rtol, psi_tol, pure=False).result()
        return _whole_result(only.id, r, t_round)
    halo = sweep_halo(index, halo)
    plan = plan_boxes(index, halo)
    nbrs = {i: [b[0] for b in plan[i]["boxes"]] for i in ids}
    at = {i: (index.tiles[i].ty, index.tiles[i].tx) for i in ids}
    n = len(ids)
    fut = _graph(client, [("prepare", prepare, (m, index, i, plan[i], None if windows is None else windows[i]), {})
                          for i in ids] + [("w_max", operator.itemgetter("w_max"), (_Ref(k),), {}) for k in range(n)])
    static = dict(zip(ids, fut[:n]))
    w_max = max(client.gather(fut[n:]))
    del fut
    s = m.s
    p = {"s": s, "spacing": spacing, "psi_tol": psi_tol, "rtol": float(rtol), "w_max": w_max,
         "stop": float(default_stop(w_max, s, spacing, float(m.horizon)))}
    cost = {i: [0, 0.0, 0] for i in ids}
    trace: list = []
    psi_rounds = tasks = 0
    lead: dict = {}
    reports = _Reports(client)
    try:
        if w_max >= s:  # the reachable set first (tasks.solve.sweep.solve_stationary's branch)
            psi, psi_rounds, tasks, _ = _iterate(client, ids, nbrs, psi_solve, static, {}, p, cost, trace, at,
                                                 reports)
            lead = {i: (f,) for i, f in zip(ids, _graph(client, [
                ("psi_window", psi_window, (static[i], psi[i], *[psi[j] for j in nbrs[i]]), {}) for i in ids]))}
            del psi  # ψ's states, let go on the workers once the windows are cut (V reads only those)
            tasks += len(ids)
        else:
            lead = {i: (None,) for i in ids}
        states = dirty = None
        rounds = 0
        if not np.isfinite(p["stop"]):
            # no stop (|w| ≥ s): first with one at STAGE_STOP horizons, which spares a cold window the
            # creep of a loop of characteristics cut by its edge (junction 2 m, a 256-cell tile,
            # halo 24: 2.1 M pops for 23 k cells cold, 23 k warm); a stopped solve is still an upper
            # bound, so the tiles that stopped with cells above it go on without one, warm
            states, rounds, tasks_a, dirty = _iterate(client, ids, nbrs, v_solve, static, lead,
                                                      {**p, "stop": STAGE_STOP * float(m.horizon)}, cost, trace, at,
                                                      reports)
            tasks += tasks_a
        if dirty is None or dirty:
            states, rounds_b, n, _ = _iterate(client, ids, nbrs, v_solve, static, lead, p, cost, trace, at, reports,
                                              states, dirty)
            rounds += rounds_b
            tasks += n
    finally:
        reports.close()
    V = dict(zip(ids, client.gather(_graph(client, [("core_cut", _core_cut, (states[i], float(m.horizon)), {})
                                                    for i in ids]))))
    halo_cells = sum((mine[0].stop - mine[0].start) * (mine[1].stop - mine[1].start)
                     for i in ids for _, mine, _ in plan[i]["boxes"])
    return {"V": V, "steps": None, "rounds": rounds, "psi_rounds": psi_rounds, "tasks": tasks, "dt": None,
            "steps_per_round": None, "halo": halo, "cost": cost, "halo_cells_per_round": halo_cells,
            "trace": trace, "w_max": w_max}


def _pairs(maps: list) -> dict:
    """Position in ``maps`` -> its unit on the single tile: runs of consecutive maps of one
    (folder, phase) cut SHARED_MAPS at a time (a policy's V_shore and V_center, as
    tasks.solve.tiled_policy lists them), each unit {"maps": positions, "future" (of
    :func:`whole_sweeps`, None until its first map starts), "result" (its list, fetched once
    under "fetch" by the first of its maps to ask), "left" (maps not yet taken), "start_s"}."""
    units: dict = {}
    k = 0
    while k < len(maps):
        run = [k]
        while (len(run) < SHARED_MAPS and run[-1] + 1 < len(maps)
               and (maps[run[-1] + 1].folder, maps[run[-1] + 1].phase) == (maps[k].folder, maps[k].phase)):
            run.append(run[-1] + 1)
        unit = {"maps": run, "future": None, "result": None, "fetch": threading.Lock(), "left": len(run),
                "start_s": None}
        units.update(dict.fromkeys(run, unit))
        k = run[-1] + 1
    return units


def tiled_sweeps(index: TileIndex, maps: list, client: Client, *, at_once: int = DEFAULT_MAPS_AT_ONCE,
                 halo: int | None = None, rtol: float = V_RTOL, psi_tol: float | None = None):
    """:func:`tiled_sweep` of every map of ``maps`` (TiledMap on ``index``), ``at_once`` of them
    side by side on ``client`` (coordinator threads; one map's idle rounds fill with another's
    tiles). Yields (position in ``maps``, its result) as each finishes; a result also holds
    ``start_s`` (perf_counter at its start) and ``wall_s``, its own wall side by side. The maps of one (folder,
    phase) read each tile file once: one :func:`read_window` per tile for all of them, read when
    the first of them starts and let go when the last ends. Each map's iteration is the one it
    runs alone (same rounds, orders and V, bit for bit). ``at_once`` bounds the maps whose states
    live on the workers together: on the 5 m Delta (196 tiles) the peak worker was 979 MiB at 1,
    1410 at 2, 2154 at 4 (docs/benchmarks.md, tday); on the 2 m Delta (649 tiles) 7152 MiB at 4.
    On the single tile (a junction-sized grid)
    consecutive maps of one (folder, phase), SHARED_MAPS at a time (a policy's pair), are solved
    in one task (:func:`whole_sweeps`: one read of the file, as a whole job reads its phase once),
    the pair's V fetched once; that task counts in the first map's ``tasks``, 0 in the
    other's."""
    if at_once < 1:
        raise ValueError(f"at_once must be at least 1 (got {at_once})")
    h = sweep_halo(index, halo)
    only = single_tile(index)
    plan = None if only is not None else plan_boxes(index, h)
    units = _pairs(maps) if only is not None else {}
    groups: dict = {}
    for k, m in enumerate(maps):
        g = groups.setdefault((m.folder, m.phase), {"maps": [], "names": [], "left": 0, "windows": None})
        g["maps"].append(k)
        g["names"] += [n for n in map_names(m) if n not in g["names"]]
        g["left"] += 1
    lock = threading.Lock()

    def whole(k: int) -> dict:
        u = units[k]
        with lock:
            if u["future"] is None:
                pair = [maps[j] for j in u["maps"]]
                for m in pair:
                    check_map(m, index)
                dy, dx = index.grid.spacing
                tol = PSI_TOL_CELLS * max(dx, dy) if psi_tol is None else float(psi_tol)
                u["start_s"] = time.perf_counter()
                u["future"] = client.submit(whole_sweeps, pair, only.id, index.grid.spacing, rtol, tol, pure=False)
            fut, t0 = u["future"], u["start_s"]
        try:
            # the pair's V in one transfer, by the first of its maps to ask (a task a map to pick
            # each out cost a scheduler round trip more: 2 m junction, docs/benchmarks.md)
            with u["fetch"]:
                if u["result"] is None:
                    u["result"] = fut.result()
                r = u["result"][u["maps"].index(k)]
        finally:
            with lock:
                u["left"] -= 1
                if u["left"] == 0:
                    u["future"] = u["result"] = None  # the pair's V, let go on the worker and here
        out = _whole_result(only.id, r, t0)
        out["tasks"] = int(k == u["maps"][0])
        out.update(start_s=t0, wall_s=time.perf_counter() - t0)
        return out

    def one(k: int) -> dict:
        if only is not None:
            return whole(k)
        m = maps[k]
        g = groups[(m.folder, m.phase)]
        windows = None
        if plan is not None:
            with lock:
                if g["windows"] is None:
                    ids = sorted(index.tiles)
                    g["windows"] = dict(zip(ids, _graph(client, [
                        ("read_window", read_window, (m.folder, index, i, plan[i], m.phase, g["names"]), {})
                        for i in ids])))
                windows = g["windows"]
        try:
            t0 = time.perf_counter()
            out = tiled_sweep(index, m, client, halo=h, rtol=rtol, psi_tol=psi_tol, windows=windows)
            out.update(start_s=t0, wall_s=time.perf_counter() - t0)
            return out
        finally:
            with lock:
                g["left"] -= 1
                if g["left"] == 0:
                    g["windows"] = None  # the phase's tile reads, let go on the workers

    with ThreadPoolExecutor(max_workers=at_once, thread_name_prefix="tiled-sweep") as pool:
        futures = {pool.submit(one, k): k for k in range(len(maps))}
        for f in as_completed(futures):
            yield futures[f], f.result()


__all__ = ["DEFAULT_MAPS_AT_ONCE", "DEFAULT_SWEEP_HALO", "MIN_HALO", "SHARED_MAPS", "map_names", "plan_boxes",
           "read_window", "sweep_halo", "tiled_sweep", "tiled_sweeps", "whole_sweeps"]
