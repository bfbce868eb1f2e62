"""Let numba's LLVM use 512-bit vectors on AVX-512 machines — opt-in, for this process only.

LLVM tunes recent Intel server cores with "prefer-256-bit" (it avoided the clock drop of wide
vectors on older Xeons), so numba code stays on 256-bit vectors even where the CPU has AVX-512.
For the level-set kernels (tasks/solve/levelset.py), whose inner loops are long chains of
vectorised float64 arithmetic, dropping that preference made WENO5 solves 12–15 % faster on the
2-core Xeon this project runs on (docs/benchmarks-history.md, "Solver"). The results do not
change beyond the last bits (vector width only changes which cells take the scalar remainder
loop, see levelset's note on reproducibility).

Importing driftnav changes nothing: a library must leave its host's settings alone, and an
environment variable would be inherited by child processes, possibly on other hosts (a
scheduler that forwards the environment). Programs that own their process call
:func:`prefer_wide_vectors` first: the ``driftnav`` CLI (``flows/cli.py: main``), the benchmark
scripts; a notebook may too. It sets ``numba.config.CPU_FEATURES`` in this process (not the
environment) and creates numba's CPU code generator at once, which fixes the target features
for every function the process compiles or loads from the cache afterwards (numba keys its
cache by the features, so caches of both settings coexist). It does nothing when numba has
compiled anything already, when the user set ``NUMBA_CPU_FEATURES`` or ``NUMBA_CPU_NAME``,
when the CPU has no AVX-512, or when ``DRIFTNAV_WIDE_VECTORS=0``.
"""

from __future__ import annotations

import os

OPT_OUT = "DRIFTNAV_WIDE_VECTORS"


def prefer_wide_vectors() -> bool:
    """Drop "prefer-256-bit" from the features numba compiles for, in this process, where that
    can still take effect. Returns True when it did."""
    if os.environ.get(OPT_OUT, "1").strip().lower() in ("0", "false", "no", "off"):
        return False
    if "NUMBA_CPU_FEATURES" in os.environ or "NUMBA_CPU_NAME" in os.environ:
        return False
    try:
        import llvmlite.binding as llvm
        from numba.core import config
        from numba.core.registry import cpu_target
    except Exception:  # no numba/llvmlite: nothing to tune
        return False
    if "_toplevel_target_context" in vars(cpu_target):  # the code generator exists: too late
        return False
    if config.CPU_FEATURES is not None or config.CPU_NAME is not None:
        return False
    try:
        features = llvm.get_host_cpu_features()
    except Exception:  # an unknown host: leave numba's default
        return False
    if not features.get("avx512f", False):
        return False
    config.CPU_FEATURES = features.flatten() + ",-prefer-256-bit"
    cpu_target.target_context  # noqa: B018 — build the code generator now, with these features
    return True


def wide_vectors_active() -> bool:
    """Whether numba's code generator in this process compiles without "prefer-256-bit"."""
    from numba.core.registry import cpu_target

    if "_toplevel_target_context" not in vars(cpu_target):
        return False
    return "-prefer-256-bit" in cpu_target.target_context.codegen()._tm_features
