"""Solve stage: HJ minimum-time-to-reach maps and the navigation policies built from them.

Public: :func:`mttr` (seconds to reach a target under a steady flow), :func:`bearing` (optimal
compass heading from a time map), ``SOLVER_VERSION`` (part of every policy cache key; bumped
whenever the numerics change). Arrays are ``[iy, ix]`` with y increasing with the row index.
"""

from tasks.solve.bearing import bearing
from tasks.solve.mttr import mttr

# 1.3: narrow band ahead (φ0 clamped ahead_cells(steps) cells ahead; ΔV ≤ 1e-6 s).
# 1.4: 3 × 3 dormant tiles (other runs) and WENO5 in neighbour differences: V changes in the
# last bits only (≤ 1e-14 s).
# 1.5: the kernels' state as NamedTuples: LLVM's code for WENO5 changed, V of accuracy
# "very_high" moves by ≤ 1e-13 s (the other schemes are bit-identical).
# 1.6: the stationary sweep (method "sweep") gains straight-path candidates in narrow cones and
# the heap's push cap (Gauss-Seidel sweeps after it): its V changes (junction 2 m: p99 ≤ 0.005 s,
# max 1.66 s; reach up to 42 points larger); the level set's V is unchanged.
# 1.7: the sweep's heap stops 2 Lipschitz steps past the horizon (was 4) where |w| < s: V within
# the horizon bit for bit the same on every case measured (sweepA), bumped so no cached sweep
# policy rests on that alone; the level set's V is unchanged.
SOLVER_VERSION = "mttr-1.7"

__all__ = ["mttr", "bearing", "SOLVER_VERSION"]
