"""Solve stage: HJ minimum-time-to-reach maps and the navigation policies built from them.

Public: :func:`mttr` (seconds to reach a target under a steady flow), :func:`bearing` (optimal
compass heading from a time map), ``SOLVER_VERSION`` (part of every policy cache key; bumped
whenever the numerics change). Arrays are ``[iy, ix]`` with y increasing with the row index.
"""

from tasks.solve.bearing import bearing
from tasks.solve.mttr import mttr

SOLVER_VERSION = "mttr-1.3"  # 1.3: narrow band ahead (φ0 clamped ≥ 40 cells ahead; ΔV ≲ 2e-7 s)

__all__ = ["mttr", "bearing", "SOLVER_VERSION"]
