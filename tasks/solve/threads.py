"""How many threads one solve may use: the cores free right now, and the rule for thread pools.

Why this exists (docs/benchmarks-history.md, "The solver under a busy machine"): numba's OpenMP layer
(libgomp) keeps its worker threads spinning for some milliseconds at every barrier and after
every parallel region. A WENO5 step is three parallel regions (one per RK stage) of well under a
millisecond at 201², each split statically between the threads. When another process keeps a
core busy, the spinning worker and the competitor share that core: a region ends only when the
descheduled half of its work has run, and the spinning burns the time slices that work needed.
Measured: 6.5× slower than the serial kernel at 201² with one CPU-burning competitor on the
2-core machine. A passive wait policy (``OMP_WAIT_POLICY=passive``) cures that but gives up the
parallel gain on a quiet machine, and it is a process-wide setting fixed when libgomp loads.
So the default kernel choice (``parallel="auto"`` in :func:`tasks.solve.mttr.mttr`) goes
parallel only on cores that nothing else wants right now, re-decided every few milliseconds.

The rule for thread pools (the daily flow's dask worker threads): kernel threads × workers must
not exceed :func:`usable_cores`; concurrent solves in threads use the serial kernel
(``parallel=False``, one thread each), so the pool may have at most that many workers
(:func:`pool_workers`).
"""

from __future__ import annotations

import os


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity set; os.cpu_count() where there is none)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


_LOADAVG = {"fd": None}  # /proc/loadavg, opened on first use and kept open (see _runnable_threads)


def _runnable_threads() -> int:
    """Runnable threads of the machine right now, the caller included (/proc/loadavg's 4th field,
    a snapshot, not the 1-minute average). The file stays open and is re-read with pread at offset
    0 (the kernel regenerates it): 7 µs, where open + read + close took 40 µs on the project's
    2-core EPYC — and the snapshot is taken before every slice of an "auto" solve."""
    if _LOADAVG["fd"] is None:
        _LOADAVG["fd"] = os.open("/proc/loadavg", os.O_RDONLY | os.O_CLOEXEC)
    return int(os.pread(_LOADAVG["fd"], 128, 0).split()[3].split(b"/")[0])


def _running_here() -> int:
    """Runnable threads of this process, the caller included (/proc/self/task/*/stat state R).
    ~150 µs with numba's pool alive (a file per thread): only worth it while the kernel's own
    threads may still be spinning (see :func:`busy_elsewhere`)."""
    n = 0
    for entry in os.scandir("/proc/self/task"):
        try:
            with open(entry.path + "/stat", "rb") as f:
                stat = f.read()
        except OSError:  # the thread ended meanwhile
            continue
        i = stat.rfind(b")")
        n += stat[i + 2:i + 3] == b"R"
    return max(n, 1)


def busy_elsewhere(own: int | None = None) -> int | None:
    """Runnable threads of *other* processes right now, on the cores this process can use:
    runnable threads of the machine minus this process's, minus the cores outside this
    process's affinity set. None where /proc is not available.

    ``own``: this process's runnable threads when the caller knows them — 1 (itself) when its
    kernel threads have been idle long enough to have stopped spinning; then nothing is scanned
    (7 µs instead of ~200 µs), and any other thread of this process counts as busy, which errs
    toward the serial kernel. None: counted from /proc/self/task, so that the kernel's own
    spinning workers right after a parallel slice are not taken for a competitor."""
    try:
        running = _runnable_threads()
        mine = _running_here() if own is None else max(1, int(own))
    except (OSError, ValueError, IndexError):
        return None
    outside = max(0, (os.cpu_count() or 1) - usable_cores())
    return max(0, running - mine - outside)


def free_cores(own: int | None = None) -> int:
    """Usable cores not taken by another process's runnable thread right now (≥ 1: the caller
    has one); ``own`` as in :func:`busy_elsewhere`. Without /proc: every usable core."""
    busy = busy_elsewhere(own)
    cores = usable_cores()
    return cores if busy is None else max(1, cores - busy)


def pool_workers(requested: int | None = None) -> int:
    """Worker threads for a pool of concurrent serial solves: ``requested`` (default: every
    usable core), never more than :func:`usable_cores` — serial kernels are one thread each,
    so threads × workers ≤ cores. Raises ValueError for a count below 1."""
    cores = usable_cores()
    if requested is None or requested == 0:
        return cores
    requested = int(requested)
    if requested < 1:
        raise ValueError(f"workers must be >= 1, got {requested} (DRIFTNAV_WORKERS / --workers)")
    return min(requested, cores)
