"""The kernel choice of parallel="auto" (tasks/solve/threads.py, mttr._KernelChoice): it sees a
busy core, backs off after a slow parallel slice, and gives the same V as the fixed kernels."""

from __future__ import annotations

import importlib
import os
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
    """Another process keeping one core busy, as a neighbour on a shared machine would; yielded
    once the kernel reports it runnable (state R in /proc/PID/stat), however loaded the host."""
    p = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    stat = f"/proc/{p.pid}/stat"
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        with open(stat, "rb") as f:
            raw = f.read()
        if raw[raw.rfind(b")") + 2:][:1] == b"R":
            break
        time.sleep(0.01)
    else:
        pytest.fail("the competitor process never became runnable")
    yield p
    p.kill()
    p.wait()


def test_a_busy_process_elsewhere_is_seen(competitor):
    seen = [busy_elsewhere() for _ in range(20)]
    assert all(b is not None and b >= 1 for b in seen)  # the competitor is always runnable
    assert free_cores() <= usable_cores() - 1 or usable_cores() == 1


def test_the_cheap_snapshot_counts_what_the_scan_counts(competitor):
    """``own=1`` (the caller alone, no /proc/self/task scan) sees the same competitor as the
    full scan while this process's kernel threads sleep."""
    assert [busy_elsewhere(own=1) >= 1 for _ in range(20)] == [True] * 20
    assert free_cores(own=1) <= usable_cores() - 1 or usable_cores() == 1


@pytest.fixture
def snapshot(monkeypatch, tmp_path):
    """A constructed machine: /proc/loadavg replaced by a file of ours, this process's runnable
    threads, the machine's CPUs and the affinity set chosen by the test."""
    T = importlib.import_module("tasks.solve.threads")

    def set_(running: int, mine: int, cpus: int, usable: int):
        f = tmp_path / "loadavg"
        f.write_text(f"1.52 0.98 0.61 {running}/412 31337\n")
        if T._LOADAVG["fd"] is not None:
            os.close(T._LOADAVG["fd"])
        T._LOADAVG["fd"] = os.open(f, os.O_RDONLY)
        monkeypatch.setattr(T, "_running_here", lambda: mine)
        monkeypatch.setattr(T.os, "cpu_count", lambda: cpus)
        monkeypatch.setattr(T, "usable_cores", lambda: usable)
    yield T, set_
    if T._LOADAVG["fd"] is not None:
        os.close(T._LOADAVG["fd"])
    T._LOADAVG["fd"] = None   # the next real snapshot reopens /proc/loadavg


@pytest.mark.parametrize("running, mine, cpus, usable, busy, free", [
    (1, 1, 2, 2, 0, 2),     # only the caller runs: every core free
    (3, 3, 2, 2, 0, 2),     # the caller's own spinning kernel threads are not "elsewhere"
    (3, 1, 2, 2, 2, 1),     # two other processes' threads: one core left to the caller
    (9, 2, 8, 4, 3, 1),     # 4 of 8 CPUs outside the affinity set are not ours to count
    (4, 1, 8, 8, 3, 5),
])
def test_busy_and_free_cores_of_a_constructed_snapshot(snapshot, running, mine, cpus, usable, busy, free):
    """busy = machine's runnable threads - this process's - CPUs outside the affinity set;
    free = usable - busy, the caller keeping its own core."""
    T, set_ = snapshot
    set_(running, mine, cpus, usable)
    assert T.busy_elsewhere() == busy
    assert T.free_cores() == free
    assert T.busy_elsewhere(own=1) == max(0, running - 1 - (cpus - usable))   # own=1 scans nothing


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
