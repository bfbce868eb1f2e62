"""Run leases and the clean-up after killed runs (flows.leases, flows.zombies.reap) with real
processes and real writers; the Prefect side (a killed run marked Crashed) is exercised against
a real server in tests/test_served.py."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from flows.leases import TEMP_NAME, Lease, read_leases, release_lease, sweep_temp_files, take_lease


def dead_pid() -> tuple[int, float]:
    """The pid and start time of a process that has exited (and been reaped)."""
    import psutil

    p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(0.2)"])
    started = psutil.Process(p.pid).create_time()
    p.wait()
    return p.pid, started


def test_temp_pattern_matches_the_real_writers_and_nothing_else(tmp_path):
    from catalog.atomic import atomic_output

    names = []
    for final, suffix in (("policy_wg_east_p00_0123456789abcdef.nc", ".tmp"), ("inputs.nc", ".nc.part"),
                          ("policy_wg_east_p00_0123456789abcdef.png", ".png"), ("layer.tif", ".tif.part"),
                          ("map.html", ".html"), ("record.json", ".json.part"), ("x", ".part")):
        with atomic_output(tmp_path / final, suffix) as tmp:
            names.append(Path(tmp).name)
    fd, fetch = tempfile.mkstemp(dir=tmp_path, prefix=".fetch-", suffix=".part")  # tasks.ingest.sources
    os.close(fd)
    names.append(Path(fetch).name)
    assert all(TEMP_NAME.match(n) for n in names), names
    products = ["policy_wg_east_p00_0123456789abcdef.nc", "policy_wg_east_p00_0123456789abcdef.png",
                "catalog.duckdb", ".gitignore", ".write-probe-abcd1234", ".index-abcd1234.json",
                "inputs.nc", ".cache"]
    assert not any(TEMP_NAME.match(n) for n in products)


def test_sweep_removes_only_temp_files_older_than_the_live_runs(tmp_path):
    policies = tmp_path / "work" / "wg" / "2026-06-03" / "policies"
    policies.mkdir(parents=True)
    old = policies / ".policy_a.png.abcd1234.png"
    new = policies / ".policy_b.png.efgh5678.png"
    product = policies / "policy_a.png"
    for p in (old, new, product):
        p.write_bytes(b"")
    now = time.time()
    os.utime(old, (now - 100, now - 100))
    os.utime(product, (now - 100, now - 100))
    removed = sweep_temp_files([tmp_path / "work", tmp_path / "missing"], older_than=now - 50)
    assert removed == [old]
    assert new.exists() and product.exists() and not old.exists()


def test_lease_of_this_process_is_live_and_of_a_dead_one_is_stale(tmp_path):
    path = take_lease(tmp_path, "run-a", "daily")
    assert path == tmp_path / "runs" / "run-a.json"
    (mine,) = read_leases(tmp_path)
    assert mine.pid == os.getpid() and mine.flow == "daily" and not mine.is_stale()
    pid, started = dead_pid()
    assert Lease("run-b", "daily", socket.gethostname(), pid, started, time.time()).is_stale()
    # a pid now held by another process (here: this one) with another start time is stale
    assert Lease("run-c", "daily", socket.gethostname(), os.getpid(), mine.pid_started - 3600, 0.0).is_stale()
    # a lease from another host cannot be checked here: live
    assert not Lease("run-d", "daily", "some-other-host", pid, started, 0.0).is_stale()
    release_lease(tmp_path, "run-a")
    assert read_leases(tmp_path) == []


def test_reap_drops_stale_leases_and_sweeps_but_spares_a_live_runs_files(tmp_path):
    from flows.workspace import Workspace
    from flows.zombies import reap

    ws = Workspace.at(tmp_path)
    work = tmp_path / "work" / "wg" / "2026-06-03" / "policies"
    work.mkdir(parents=True)
    pid, started = dead_pid()
    t0 = time.time()
    (tmp_path / "runs").mkdir()
    # a killed run (not a Prefect id, so no server is asked) and a live run on another host
    # that started 60 s ago; the leftover of the killed run is 100 s old, the live run's 10 s
    for lease in (Lease("killed-run", "daily", socket.gethostname(), pid, started, t0 - 200),
                  Lease("live-run", "mission", "some-other-host", 1, 0.0, t0 - 60)):
        (tmp_path / "runs" / f"{lease.flow_run_id}.json").write_text(json.dumps(lease.__dict__))
    leftover, in_use = work / ".policy_a.nc.abcd1234.tmp", work / ".policy_b.nc.efgh5678.tmp"
    for p, age in ((leftover, 100), (in_use, 10)):
        p.write_bytes(b"x")
        os.utime(p, (t0 - age, t0 - age))
    done = reap(ws, "me", t0)
    assert done == {"crashed": [], "removed": [str(leftover)]}
    assert in_use.exists() and not leftover.exists()
    assert [lease.flow_run_id for lease in read_leases(tmp_path)] == ["live-run"]


def test_read_only_workspace_and_catalog_fail_in_one_line(tmp_path, read_only):
    from catalog import CatalogNotWritableError
    from flows.workspace import Workspace, WorkspaceNotWritableError

    locked = tmp_path / "locked"
    locked.mkdir()
    with read_only(locked):
        with pytest.raises(WorkspaceNotWritableError, match=r"^workspace .*locked is not writable .*--workspace or DRIFTNAV_HOME$"):
            Workspace.at(locked).check_writable()
    ws = tmp_path / "ws"
    (ws / "catalog").mkdir(parents=True)
    with read_only(ws / "catalog"):
        with pytest.raises(CatalogNotWritableError, match=r"--catalog or DRIFTNAV_CATALOG") as info:
            Workspace.at(ws).check_writable()
    assert "\n" not in str(info.value)
