"""Let numba's LLVM use 512-bit vectors on AVX-512 machines.

LLVM tunes recent Intel server cores with "prefer-256-bit" (it avoided the clock drop of wide
vectors on older Xeons), so numba code stays on 256-bit vectors even where the CPU has AVX-512.
For the level-set kernels (tasks/solve/levelset.py), whose inner loops are long chains of
vectorised float64 arithmetic, dropping that preference made WENO5 solves 12–15 % faster on the
2-core Xeon this project runs on (docs/benchmarks.md, "512-bit vectors"). The results do not
change beyond the last bits (vector width only changes which cells take the scalar remainder
loop, see levelset's note on reproducibility).

Numba reads ``NUMBA_CPU_FEATURES`` once, when it is first imported, and applies it to every
function it compiles in the process, so this must run before anything imports numba; it is
called from ``tasks/__init__.py``. It does nothing when numba is already imported, when the user
set ``NUMBA_CPU_FEATURES`` (or ``NUMBA_CPU_NAME``) themselves, when the CPU has no AVX-512, or
when ``DRIFTNAV_WIDE_VECTORS=0``. Child processes (dask workers, benchmark workers) inherit the
variable, so they compile the same code.
"""

from __future__ import annotations

import os
import sys

OPT_OUT = "DRIFTNAV_WIDE_VECTORS"


def prefer_wide_vectors() -> bool:
    """Set NUMBA_CPU_FEATURES to the host's features minus "prefer-256-bit" where that can
    still take effect. Returns True when it set the variable."""
    if os.environ.get(OPT_OUT, "1").strip() in ("0", "false", "no", "off"):
        return False
    if "numba" in sys.modules or "NUMBA_CPU_FEATURES" in os.environ or "NUMBA_CPU_NAME" in os.environ:
        return False
    try:
        import llvmlite.binding as llvm

        features = llvm.get_host_cpu_features()
    except Exception:  # no llvmlite or an unknown host: leave numba's default
        return False
    if not features.get("avx512f", False):
        return False
    os.environ["NUMBA_CPU_FEATURES"] = features.flatten() + ",-prefer-256-bit"
    return True
