"""Run leases: each flow run of a workspace says who runs it, so that the next run can tell a run
that was killed (``kill -9``, a power cut) from one that is still working.

A lease is ``<workspace>/runs/<flow_run_id>.json`` with the host, the pid and that process's start
time (a pid is reused after a restart; its start time is not). It is written when a flow starts
and removed when it ends, however it ends, short of the process dying. A lease left behind by a
dead process on this host is *stale*. A lease from another host cannot be checked here and counts
as live (the Prefect heartbeat automation of ``flows.zombies`` covers those runs).

Plain functions, no Prefect: ``flows.zombies`` tells Prefect about what they find.
"""

from __future__ import annotations

import json
import re
import socket
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import psutil

from catalog.atomic import atomic_output

# The temporary names of the writers that publish by rename (catalog.atomic.atomic_output:
# mkstemp with prefix ".<final name>." and a suffix such as ".part", ".nc.part", ".png"; and the
# fetches of tasks.ingest.sources: ".fetch-<8 random>.part"). mkstemp's random part is 8 of
# [a-z0-9_]. tests/test_flows_zombies.py checks the pattern against the real writers.
TEMP_NAME = re.compile(r"^\.(?:.+\.|fetch-)[a-z0-9_]{8}\.[A-Za-z0-9.]+$")


@dataclass(frozen=True)
class Lease:
    flow_run_id: str
    flow: str
    host: str
    pid: int
    pid_started: float  # the process's start time, seconds since the epoch (psutil)
    started: float  # when the run took the lease, seconds since the epoch

    def is_stale(self) -> bool:
        """True when this lease's process is gone: same host, and the pid is dead or now
        belongs to a process started at another time."""
        if self.host != socket.gethostname():
            return False
        try:
            return abs(psutil.Process(self.pid).create_time() - self.pid_started) > 1.0
        except psutil.NoSuchProcess:
            return True


def lease_dir(root: str | Path) -> Path:
    return Path(root) / "runs"


def take_lease(root: str | Path, flow_run_id: str, flow: str) -> Path:
    """Write this process's lease for ``flow_run_id`` into the workspace ``root``."""
    me = psutil.Process()
    lease = Lease(flow_run_id, flow, socket.gethostname(), me.pid, me.create_time(), time.time())
    path = lease_dir(root) / f"{flow_run_id}.json"
    with atomic_output(path, ".part") as tmp:
        Path(tmp).write_text(json.dumps(asdict(lease)))
    return path


def release_lease(root: str | Path, flow_run_id: str) -> None:
    (lease_dir(root) / f"{flow_run_id}.json").unlink(missing_ok=True)


def read_leases(root: str | Path) -> list[Lease]:
    """Every lease in the workspace; an unreadable one (cut mid-write by an old version) is
    skipped, since atomic writes make it impossible now."""
    leases = []
    for p in sorted(lease_dir(root).glob("*.json")):
        try:
            leases.append(Lease(**json.loads(p.read_text())))
        except (OSError, ValueError, TypeError):
            continue
    return leases


def sweep_temp_files(folders: list[Path], older_than: float) -> list[Path]:
    """Remove the writers' temporary files (``TEMP_NAME``) under ``folders`` last modified before
    ``older_than`` (seconds since the epoch): files of runs that died mid-write. A live run's
    temporary file was created after that run started, so passing the earliest start of the
    live runs never removes one in use. Returns what was removed."""
    removed = []
    for folder in folders:
        if not folder.is_dir():
            continue
        for p in folder.rglob(".*"):
            if not TEMP_NAME.match(p.name) or not p.is_file():
                continue
            try:
                if p.stat().st_mtime < older_than:
                    p.unlink()
                    removed.append(p)
            except FileNotFoundError:  # its writer finished or another sweep got it
                continue
    return removed
