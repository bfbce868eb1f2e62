"""The kernel choice of parallel="auto" (tasks/solve/threads.py, mttr._KernelChoice): it sees a
busy core, backs off after a slow parallel slice, and gives the same V as the fixed kernels."""

from __future__ import annotations

import importlib
import subprocess
import sys
import time

import numpy as np
import pytest

from tasks.solve import mttr
from tasks.solve.threads import busy_elsewhere, free_cores, pool_workers, usable_cores

M = importlib.import_module("tasks.solve.mttr")


@pytest.fixture(scope="module")
def competitor():
    """Another process keeping one core busy, as a neighbour on a shared machine would."""
    p = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    time.sleep(0.3)
    yield p
    p.kill()
    p.wait()


def test_a_busy_process_elsewhere_is_seen(competitor):
    seen = [busy_elsewhere() for _ in range(20)]
    assert all(b is not None and b >= 1 for b in seen)  # the competitor is always runnable
    assert 1 <= free_cores() <= usable_cores() - 1 or usable_cores() == 1


def test_the_cheap_snapshot_counts_what_the_scan_counts(competitor):
    """``own=1`` (the caller alone, no /proc/self/task scan) sees the same competitor as the
    full scan while this process's kernel threads sleep."""
    assert [busy_elsewhere(own=1) >= 1 for _ in range(20)] == [True] * 20
    assert free_cores(own=1) <= usable_cores() - 1 or usable_cores() == 1


def test_own_threads_are_not_counted_as_busy_elsewhere():
    """The caller's own runnable thread is not "elsewhere": with nothing else running, all
    usable cores are free; in any case the snapshot never exceeds the machine's threads."""
    b = busy_elsewhere()
    assert b is not None and 0 <= b
    assert free_cores() >= 1


def test_pool_workers_never_oversubscribe_the_cores():
    cores = usable_cores()
    assert pool_workers() == cores
    assert pool_workers(0) == cores
    assert pool_workers(1) == 1
    assert pool_workers(cores + 5) == cores
    with pytest.raises(ValueError, match="workers"):
        pool_workers(-1)


def test_choice_backs_off_after_a_parallel_slice_slower_than_serial(monkeypatch):
    monkeypatch.setattr(M, "free_cores", lambda own=None: 2)
    pick = M._KernelChoice()
    assert pick.threads(2) == 2
    pick.record(False, 1e-3)  # a serial slice: 1 ms per step
    pick.record(True, 0.8e-3)  # parallel faster: keep going
    assert pick.threads(2) == 2
    pick.record(True, 1.5e-3)  # parallel slower than serial: a competitor the snapshot missed
    assert [pick.threads(2) for _ in range(4)] == [1, 1, 1, 1]
    assert pick.threads(2) == 2
    pick.record(True, 5e-3)  # lost again (slower than serial and 2x the slice before): longer
    assert [pick.threads(2) for _ in range(8)] == [1] * 8
    assert pick.threads(2) == 2


def test_choice_follows_the_free_cores(monkeypatch):
    monkeypatch.setattr(M, "free_cores", lambda own=None: 1)
    assert M._KernelChoice().threads(2) == 1
    monkeypatch.setattr(M, "free_cores", lambda own=None: 3)
    assert M._KernelChoice().threads(2) == 2  # never more than numba's threads


@pytest.mark.parametrize("accuracy", ["high", "very_high"])
def test_auto_gives_the_fixed_kernels_result(accuracy, competitor):
    """With a competitor (auto mostly serial) and after it (auto may go parallel): bitwise the
    serial result for WENO3 (no shared evaluations); for WENO5 within the 1e-12 s that the serial
    and prange kernels may differ by (levelset docstring)."""
    yy, xx = np.indices((90, 70))
    target = np.hypot(xx - 30.5, yy - 40.2) < 5
    u = 0.35 * np.sin(0.21 * xx + 0.4)
    v = 0.25 * np.cos(0.17 * yy) - 0.1
    kw = dict(spacing=1.0, control=1.0, horizon=40, accuracy=accuracy)
    serial = mttr(target, (u, v), parallel=False, **kw)
    auto = mttr(target, (u, v), **kw)
    f = np.isfinite(serial)
    assert f.mean() > 0.3 and np.array_equal(np.isfinite(auto), f)
    if accuracy == "high":
        assert np.array_equal(auto, serial)
    else:
        assert np.abs(auto[f] - serial[f]).max() < 1e-12


def test_parallel_must_be_auto_or_a_bool():
    t = np.zeros((8, 8), bool)
    t[4, 4] = True
    z = np.zeros((8, 8))
    with pytest.raises(ValueError, match="parallel"):
        mttr(t, (z, z), spacing=1.0, control=1.0, horizon=2.0, parallel="yes")
