"""Shared test set-up. Prefect gets a private PREFECT_HOME and no telemetry; flow tests ask for
the one session-scoped ``prefect_harness`` (their flows run in the test's process against the
session's ``prefect_server``, a real ``prefect server start`` started once), and
tests/test_served.py serves its deployments on that same server.

``make test`` runs the suite on pytest-xdist workers, one per core up to 4 (``-n auto
--maxprocesses 4 --dist loadgroup``; 227 s warm on the 2-core EPYC, docs/benchmarks-history.md), where most of the
time is servers starting and end-to-end runs. Each test module stays on one worker (its
module-scoped fixtures are built once), and every test that needs the Prefect server (the
harness's and test_served's) runs on the same worker, so the server starts once per run, not
once per worker or module (it is the most expensive set-up of the suite); the other tests of
the harness modules stay in their module's group, off the Prefect worker, which is the longest.
A plain ``pytest`` (one process) runs the same tests. On a fresh
clone numba compiles the solver kernels first (39 s serial + 42 s parallel on the 2-core EPYC),
in whichever worker solves first, sometimes in both at once.

OpenMP's workers wait passively here (``OMP_WAIT_POLICY``, set before any test imports numba):
the tests force the prange kernels (``parallel=True``) to check them, and with another worker
on the second core libgomp's spinning waits make those runs many times slower
(tasks/solve/threads.py says why); the library itself never sets it.
"""

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import pytest

os.environ["PREFECT_HOME"] = tempfile.mkdtemp(prefix="driftnav-prefect-home-")
os.environ["PREFECT_SERVER_ANALYTICS_ENABLED"] = "false"
os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
os.environ.pop("PREFECT_API_URL", None)
os.environ.pop("DRIFTNAV_CATALOG", None)
os.environ.pop("DRIFTNAV_HOME", None)
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

# The server's polling services that nothing in the suite uses, off: the tests create the flow runs
# the scheduler would create from the crons (test_served.py), and a cron firing by the clock while
# ``driftnav serve`` runs would start a full-size daily in the middle of the suite; no run is
# cancelled or paused, no work-pool worker or concurrency lease exists. Kept: the task-run
# recorder, the events, triggers and actions (the zombie automation). A start 25.0 -> 20.9
# CPU-s, idle 2.65 -> 1.44 CPU-s a minute (2-core EPYC, load ~4-6, 2026-12-24).
IDLE_SERVICES = ("SCHEDULER", "LATE_RUNS", "FOREMAN", "CANCELLATION_CLEANUP", "PAUSE_EXPIRATIONS", "REPOSSESSOR",
                 "DB_VACUUM", "CLEANUP_RECONCILER")
SERVER_START_S = 180   # a Prefect server's start to its health check: ~30 s quiet, minutes at load ~20


# The longest xdist groups, longest first (seconds of test time summed per group, busy 2-core
# EPYC at load 3-6, the branch wt-suite 2026-12-24 04:28-04:45 UTC: prefect 385, test_served 369 (one
# group "prefect" since they share the server), then test_solve_sweep 76 ... 14; docs/benchmarks.md).
# Under ``--dist loadgroup`` the workers take the groups in this order, the other groups after them
# largest first by test count: pytest-xdist's own order is by test count alone, which queued a
# long group of few tests (test_served, 5) behind dozens of short groups, to finish alone at the end.
LONGEST_GROUPS = ("prefect", "test_solve_sweep", "test_solve_policy", "test_assim_twin",
                  "test_tiles_cli", "test_experiments", "test_onboard_install", "test_cli_onboard",
                  "test_numba_target", "test_agent", "test_fleet", "test_hw_sim", "test_tiled_solve",
                  "test_gateway_kill", "test_catalog_stac_cli", "test_tiles", "test_assim_feedback",
                  "test_flows_layout", "test_onboard_hil", "test_catalog_api", "test_reach_fleet",
                  "test_solve_analytic", "test_sim_world", "test_figures_axes", "test_solve_ahead",
                  "test_river_sim", "test_river_experiments", "test_agent_wedge", "test_assim_gate")


def pytest_configure(config):
    """``--dist loadgroup``: the groups go out in collection order (LONGEST_GROUPS first, the order
    pytest_collection_modifyitems gives the workers), not xdist's by-test-count order."""
    if getattr(config.option, "dist", "no") == "loadgroup":
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(config, items):
    """xdist groups: "prefect" for every test that uses the session's Prefect server (the
    harness's and test_served's: one server per run), the module for every other test (its
    module-scoped fixtures built once per group: a module fixture that a Prefect test shares with the module's other tests is built on
    both workers, e.g. test_assim_bad_input's ``case``, a few seconds). On an xdist worker the
    items are then ordered by group, LONGEST_GROUPS first and the rest by test count (largest
    first), each group's tests in their own order: the scheduler hands the groups out in that
    order (pytest_configure). A plain ``pytest`` keeps the collection order."""
    groups = []
    for item in items:
        marker = item.get_closest_marker("xdist_group")
        if marker is None:
            uses_prefect = "prefect_server" in getattr(item, "fixturenames", ())
            decorator = pytest.mark.xdist_group("prefect" if uses_prefect else item.module.__name__)
            item.add_marker(decorator)
            marker = decorator.mark
        groups.append(marker.args[0] if marker.args else marker.kwargs.get("name"))
    if not (hasattr(config, "workerinput") and getattr(config.option, "loadgroup", False)):  # set on workers
        return
    count: dict = {}
    for g in groups:
        count[g] = count.get(g, 0) + 1
    rank = {g: i for i, g in enumerate(LONGEST_GROUPS)}
    order = sorted(range(len(items)), key=lambda i: (rank.get(groups[i], len(rank)), -count[groups[i]], groups[i], i))
    items[:] = [items[i] for i in order]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def prefect_server(tmp_path_factory):
    """The API URL of the run's one Prefect server: a real ``prefect server start`` on
    127.0.0.1 (every service but IDLE_SERVICES, its own PREFECT_HOME and SQLite database), started when a test
    first asks and SIGKILLed at the session's end (the database is throw-away). The harness and
    test_served.py's served deployments share it, in the one xdist group "prefect": a server
    start is 17-31 CPU-s on the 2-core EPYC, half of it the database migrations."""
    tmp = tmp_path_factory.mktemp("prefect-server")
    port = free_port()
    api = f"http://127.0.0.1:{port}/api"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("DRIFTNAV_", "PREFECT_"))}
    env.update(PREFECT_HOME=str(tmp / "home"), PREFECT_SERVER_ANALYTICS_ENABLED="false", PREFECT_LOGGING_LEVEL="INFO")
    env.update({f"PREFECT_SERVER_SERVICES_{name}_ENABLED": "false" for name in IDLE_SERVICES})
    log_path = tmp / "server.log"
    with open(log_path, "wb") as log:
        proc = subprocess.Popen([str(Path(sys.executable).parent / "prefect"), "server", "start", "--host", "127.0.0.1",
                                 "--port", str(port), "--no-ui"], env=env, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
    try:
        deadline = time.monotonic() + SERVER_START_S
        # one client for the whole wait: each bare httpx.get builds a client and loads the CA
        # bundle (~0.13 CPU-s), which polling every 0.25 s made ~18 CPU-s of the server's start
        with httpx.Client(timeout=5.0) as http:
            while True:
                try:
                    if http.get(f"{api}/health").status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                if proc.poll() is not None or time.monotonic() > deadline:
                    tail = "\n".join(log_path.read_text(errors="replace").splitlines()[-40:])
                    raise RuntimeError(f"prefect server on port {port} not healthy within {SERVER_START_S} s "
                                       f"(exit code {proc.poll()}); log:\n{tail}")
                time.sleep(0.25)
        yield api
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


@pytest.fixture(scope="session")
def prefect_harness(prefect_server):
    """Flows called in this process run against the session's Prefect server (this process's
    Prefect settings point at it); its logs and events are sent before the server stops. Prefect
    is imported here, not at the top: it reads PREFECT_HOME and the rest when first imported."""
    from prefect.events.worker import EventsWorker
    from prefect.logging.handlers import APILogWorker
    from prefect.settings import PREFECT_API_URL, temporary_settings

    with temporary_settings(updates={PREFECT_API_URL: prefect_server}):
        yield
        APILogWorker.drain_all()
        EventsWorker.drain_all()


@pytest.fixture
def read_only():
    """``with read_only(folder):`` makes ``folder`` unwritable, even for root (who ignores mode
    bits): chmod 0555 for a normal user, the immutable attribute (chattr +i) for root."""
    import contextlib
    import shutil
    import subprocess

    @contextlib.contextmanager
    def lock(folder):
        if os.geteuid() != 0:
            folder.chmod(0o555)
            try:
                yield
            finally:
                folder.chmod(0o755)
            return
        if not shutil.which("chattr") or subprocess.run(["chattr", "+i", str(folder)]).returncode != 0:
            pytest.skip("root without chattr +i cannot make a folder read-only")
        try:
            yield
        finally:
            subprocess.run(["chattr", "-i", str(folder)], check=True)

    return lock
