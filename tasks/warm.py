"""Compile the project's numba code into numba's on-disk caches ahead of first use, one process
per kernel family, in parallel (``make`` runs it after installing: ``python -m tasks.warm``).

Why: numba compiles a function the first time a process calls it and keeps the machine code in a
cache beside the source (``cache=True``), keyed by the source file's modification time — so
every fresh checkout and every fresh virtual environment starts cold. On the project's 2-core
EPYC the solver's serial kernel takes 39 s to compile and the parallel one 42 s
(tasks/solve/levelset.py, one specialisation each: the scheme is a run-time value), and
numba_celltree's point location (the UGRID adapter's quadrilaterals, the hydro model's
triangles) ~20 s more, the stationary solver (tasks/solve/sweep.py) ~80 s. Left to the first
solve, a test run pays that inside its tests, in both pytest-xdist workers at once when both reach a solve
before either has written the cache; a first ``driftnav daily`` pays it inside the run. Here the
families compile side by side on the machine's cores, once, before anything is timed. A later call
finds the caches and returns in about a second per family.
"""

from __future__ import annotations

import subprocess
import sys
import time

FAMILIES = ("solve-serial", "solve-parallel", "solve-sweep", "celltree", "drift")


def compile_family(name: str) -> None:
    """Call one family's compiled code on a tiny problem (which compiles it, or loads it from
    the cache); the result is checked so that a broken build fails here, not later."""
    import numpy as np

    if name in ("solve-serial", "solve-parallel"):  # not "solve-sweep": its own branch below
        from tasks.solve import mttr

        target = np.zeros((12, 12), bool)
        target[6, 6] = True
        z = np.zeros((12, 12))
        V = mttr(target, (z, z), spacing=1.0, control=1.0, horizon=3.0, accuracy="very_high",
                 parallel=name == "solve-parallel")
        if not (V[6, 6] == 0.0 and np.isfinite(V[6, 8]) and 1.0 < V[6, 8] < 2.5):
            raise RuntimeError(f"warm-up solve gave V={V[6, 8]!r} s two cells from a point target "
                               "in still water at 1 m/s (expected about 1.5 s)")
    elif name == "solve-sweep":  # tasks/solve/sweep.py: ~80 s to compile on the 2-core EPYC
        from tasks.solve import mttr

        # underactuated (|w| > s) with an avoid cell: every kernel of the stationary solver runs
        target = np.zeros((12, 12), bool)
        target[5:7, 8:10] = True
        avoid = np.zeros((12, 12), bool)
        avoid[2, 4] = True
        z = np.zeros((12, 12))
        V = mttr(target, (z + 1.5, z), spacing=1.0, control=1.0, horizon=10.0, avoid=avoid,
                 method="sweep")
        # two cells west of the target's west face (x = 8 m) at 2.5 m/s downstream: 1.5 m / 2.5 m/s
        if not (V[5, 8] == 0.0 and abs(V[5, 6] - 0.6) < 1e-9 and np.isinf(V[5, 11])):
            raise RuntimeError(f"warm-up stationary solve gave V={V[5, 6]!r} s 1.5 m upstream of the "
                               f"target at 2.5 m/s (expected 0.6 s) and V={V[5, 11]!r} downstream (inf)")
    elif name == "drift":  # tasks/solve/drift.py: the passive drift time of every daily policy
        from tasks.solve.drift import passive_drift_time

        target = np.zeros((3, 12), bool)
        target[:, 10:] = True
        V = passive_drift_time(np.full((3, 12), 0.5), np.zeros((3, 12)), target, spacing=(1.0, 1.0), max_step_s=0.5)
        # from the centre of column 2 to the target's face at x = 9.5 cells: 7.5 m at 0.5 m/s
        if not (V[1, 10] == 0.0 and abs(V[1, 2] - 15.0) <= 0.5):
            raise RuntimeError(f"warm-up drift time gave V={V[1, 2]!r} s for 7.5 m at 0.5 m/s (expected 15 s)")
    elif name == "celltree":
        from numba_celltree import CellTree2d

        nodes = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
        faces = np.array([[0, 1, 2, 3]])
        face, _ = CellTree2d(nodes, faces, -1).compute_barycentric_weights(np.array([[0.5, 0.5], [2.0, 2.0]]))
        if face.tolist() != [0, -1]:
            raise RuntimeError(f"warm-up point location gave faces {face.tolist()}, expected [0, -1]")
        # a triangle (the hydro model's mesh: its own weights kernel); (0.25, 0.25) weighs 1/2, 1/4, 1/4
        tri = CellTree2d(nodes, np.array([[0, 1, 3]]), -1)
        face, w = tri.compute_barycentric_weights(np.array([[0.25, 0.25]]))
        if face.tolist() != [0] or not np.allclose(w[0], [0.5, 0.25, 0.25]):
            raise RuntimeError(f"warm-up triangle weights gave face {face.tolist()} weights {w.tolist()}, "
                               "expected [0] and [0.5, 0.25, 0.25]")
    else:
        raise ValueError(f"unknown family {name!r}: one of {', '.join(FAMILIES)}")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv:  # one family, in this process (what the parent below starts)
        compile_family(argv[0])
        return 0
    t0 = time.perf_counter()
    procs = {f: subprocess.Popen([sys.executable, "-m", "tasks.warm", f]) for f in FAMILIES}
    failed = [f for f, p in procs.items() if p.wait() != 0]
    if failed:
        print(f"tasks.warm: compiling {', '.join(failed)} failed (see above)", file=sys.stderr)
        return 1
    print(f"numba caches warm ({', '.join(FAMILIES)}): {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
