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


# The longest xdist groups, longest first (seconds of test time summed per group, busy 2-core
# EPYC at load 3-6, the branch wt-suite 2026-12-24 04:28-04:45 UTC: prefect 385, test_served 369, then
# test_solve_sweep 76 ... 14; docs/benchmarks.md). Under ``--dist loadgroup``
# the workers take the groups in this order, the other groups after them largest first by test
# count: pytest-xdist's own order is by test count alone, which queued test_served (5 tests,
# the second-longest group) behind dozens of short groups, to finish alone at the end of a run.
LONGEST_GROUPS = ("prefect", "test_served", "test_solve_sweep", "test_solve_policy", "test_assim_twin",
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
    """xdist groups: "prefect" for every test that uses the session's Prefect harness (one
    harness per run), the module for every other test (its module-scoped fixtures built once per
    group: a module fixture that a Prefect test shares with the module's other tests is built on
    both workers, e.g. test_assim_bad_input's ``case``, a few seconds). On an xdist worker the
    items are then ordered by group, LONGEST_GROUPS first and the rest by test count (largest
    first), each group's tests in their own order: the scheduler hands the groups out in that
    order (pytest_configure). A plain ``pytest`` keeps the collection order."""
    groups = []
    for item in items:
        marker = item.get_closest_marker("xdist_group")
        if marker is None:
            uses_prefect = "prefect_harness" in getattr(item, "fixturenames", ())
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
