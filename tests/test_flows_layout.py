"""Prefect loads a flow by its file path and puts that file's folder (``flows/``) first on
sys.path; a ``flows/tasks.py`` then hid the ``tasks`` package and every served run crashed
(issue 11). Scripts in ``benchmarks/`` run the same way. No module there may be named like an
importable top-level package: ours, the standard library's, or an installed distribution's."""

import importlib.metadata
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def top_level_names() -> set[str]:
    ours = {p.parent.name for p in ROOT.glob("*/__init__.py")}
    installed = set(importlib.metadata.packages_distributions())
    return ours | installed | set(sys.stdlib_module_names)


def test_project_packages_are_found():
    assert {"tasks", "catalog", "hardware", "flows"} <= top_level_names()


def test_no_flow_or_benchmark_module_shadows_a_package():
    names = top_level_names()
    clashes = [str(p.relative_to(ROOT)) for d in ("flows", "benchmarks") for p in (ROOT / d).glob("*.py")
               if p.stem in names and p.stem != "__init__"]
    assert clashes == []


def test_importing_the_flows_changes_no_process_wide_setting():
    """A program may import flows.cli / flows.daily (e.g. to serve them): its environment, dask
    config and logger levels stay as they were (issue 13: no settings changed at import)."""
    import subprocess

    code = """
import json, logging, os
import dask, distributed, prefect.main, prefect.artifacts, prefect_dask  # prefect.main sets up Prefect's logging
import netCDF4, rasterio  # their wheels set HDF5_PLUGIN_PATH and GDAL/PROJ_CURL_CA_BUNDLE at import: theirs, not ours
env, cfg = dict(os.environ), json.dumps(dask.config.config, sort_keys=True, default=str)
levels = {n: logging.getLogger(n).level for n in ("distributed", "distributed.worker", "prefect")}
import flows.cli, flows.daily, flows.mission, flows.zombies
assert dict(os.environ) == env, set(os.environ.items()) ^ set(env.items())
assert json.dumps(dask.config.config, sort_keys=True, default=str) == cfg
assert {n: logging.getLogger(n).level for n in levels} == levels
"""
    env = {k: v for k, v in __import__("os").environ.items() if not k.startswith("PREFECT_SERVER_ANALYTICS")}
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)
    assert p.returncode == 0, p.stderr[-2000:]
