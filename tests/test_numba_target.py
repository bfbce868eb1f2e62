"""tasks.numba_target: 512-bit vectors for numba where the CPU has AVX-512, never overriding
the user and never too late (each case in a fresh interpreter: numba reads the variable once)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import llvmlite.binding as llvm
import pytest

PROBE = ("import json, os, sys; {pre}import tasks, numba; "
         "print(json.dumps([os.environ.get('NUMBA_CPU_FEATURES'), numba.config.CPU_FEATURES]))")


def _probe(pre="", **env):
    base = {k: v for k, v in os.environ.items()
            if k not in ("NUMBA_CPU_FEATURES", "NUMBA_CPU_NAME", "DRIFTNAV_WIDE_VECTORS")}
    out = subprocess.run([sys.executable, "-c", PROBE.format(pre=pre)], env={**base, **env},
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def test_sets_features_exactly_when_the_host_has_avx512():
    var, cfg = _probe()
    if llvm.get_host_cpu_features().get("avx512f", False):
        assert var == cfg
        assert var.endswith(",-prefer-256-bit") and "+avx512f" in var
    else:
        assert var is None and cfg is None


@pytest.mark.parametrize("pre, env", [
    ("import numba; ", {}),                      # too late: numba already read its config
    ("", {"DRIFTNAV_WIDE_VECTORS": "0"}),       # opted out
    ("", {"NUMBA_CPU_FEATURES": "+sse2"}),      # the user's own choice stays
])
def test_leaves_numba_alone(pre, env):
    var, cfg = _probe(pre, **env)
    assert var == env.get("NUMBA_CPU_FEATURES")
    assert cfg == env.get("NUMBA_CPU_FEATURES")
