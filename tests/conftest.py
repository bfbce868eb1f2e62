"""Shared test set-up. Prefect gets a private PREFECT_HOME and no telemetry; flow tests ask for
the one session-scoped ``prefect_harness`` (a temporary Prefect server, started once).

``make test`` runs the suite on pytest-xdist workers, one per core up to 4 (``-n auto
--maxprocesses 4 --dist loadgroup``; 227 s warm on the 2-core EPYC, docs/benchmarks-history.md), where most of the
time is servers starting and end-to-end runs. Each test module stays on one worker (its
module-scoped fixtures are built once), and every test that needs the Prefect harness runs on
the same worker, so the harness starts once per run, not once per worker (it is the most
expensive set-up of the suite); the other tests of those modules stay in their module's group,
off the Prefect worker, which is the longest. A plain ``pytest`` (one process) runs the same tests. On a fresh
clone numba compiles the solver kernels first (39 s serial + 42 s parallel on the 2-core EPYC),
in whichever worker solves first, sometimes in both at once.

OpenMP's workers wait passively here (``OMP_WAIT_POLICY``, set before any test imports numba):
the tests force the prange kernels (``parallel=True``) to check them, and with another worker
on the second core libgomp's spinning waits make those runs many times slower
(tasks/solve/threads.py says why); the library itself never sets it.
"""

import os
import tempfile

import pytest

os.environ["PREFECT_HOME"] = tempfile.mkdtemp(prefix="driftnav-prefect-home-")
os.environ["PREFECT_SERVER_ANALYTICS_ENABLED"] = "false"
os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
os.environ.pop("PREFECT_API_URL", None)
os.environ.pop("DRIFTNAV_CATALOG", None)
os.environ.pop("DRIFTNAV_HOME", None)
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def pytest_collection_modifyitems(config, items):
    """xdist groups: "prefect" for every test that uses the session's Prefect harness (one
    harness per run), the module for every other test (its module-scoped fixtures built once per
    group: a module fixture that a Prefect test shares with the module's other tests is built on
    both workers, e.g. test_assim_bad_input's ``case``, a few seconds). pytest-xdist hands the
    groups out largest first (by test count), not in collection order."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            uses_prefect = "prefect_harness" in getattr(item, "fixturenames", ())
            item.add_marker(pytest.mark.xdist_group("prefect" if uses_prefect else item.module.__name__))


@pytest.fixture(scope="session")
def prefect_harness():
    from prefect.testing.utilities import prefect_test_harness

    with prefect_test_harness(server_startup_timeout=180):
        yield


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
