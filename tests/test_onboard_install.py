"""Packaging a drifter: ``pip install 'driftnav[onboard]'`` into a clean virtual environment
(no system site-packages) installs what the drifter runs and none of the shore's libraries; the
on-board modules import there, a real signed policy file decodes there, and the ``driftnav``
entry point starts for ``onboard``. One test (it builds the wheel and installs it: tens of
seconds, through the machine's configured package index)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from datetime import timedelta
from pathlib import Path

from cryptography.hazmat.primitives import serialization

from tests import hw_support as S
from tests.onboard_support import expire_window, now_s, pack

ROOT = Path(__file__).resolve().parents[1]
ONBOARD_MODULES = ["hardware.agent", "hardware.controller", "hardware.fixlog",
                   "hardware.geodesy", "hardware.gps", "hardware.interfaces", "hardware.main_loop", "hardware.motor",
                   "hardware.onboard", "hardware.policy_file", "hardware.regions", "flows.cli", "flows.cmd_drifter",
                   "pymavlink.mavutil"]
SHORE = ["scipy", "numba", "xarray", "pandas", "prefect", "geopandas", "shapely", "pyproj", "rasterio", "dask",
         "netCDF4", "matplotlib", "fastapi", "sqlalchemy", "duckdb", "ioos_qc"]

CHECK = """
import importlib, importlib.util, json, sys
from datetime import timedelta
for m in {mods!r}:
    importlib.import_module(m)
from hardware.policy_file import decode, load_public_key
p = decode(open(sys.argv[1], "rb").read(), trusted_keys=[load_public_key(sys.argv[2])], region_id="test")
print(json.dumps({{"present": [m for m in {shore!r} if importlib.util.find_spec(m) is not None],
                  "loaded": sorted(m for m in sys.modules if m.split(".")[0] in {shore!r}),
                  "policy": [p.region_id, p.grid.nx, p.grid.ny], "prefix": sys.prefix}}))
"""


CLEAN_ENV = {"PATH": "/usr/bin:/bin", "HOME": str(Path.home())}  # no PYTHONPATH: nothing of this checkout leaks in
PIP_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # pip's index configuration, not our path


def _run(cmd, **kw):
    r = subprocess.run(cmd, capture_output=True, text=True, env=kw.pop("env", CLEAN_ENV), **kw)
    assert r.returncode == 0, f"{cmd[:4]} ...: {r.stderr[-2000:]}"
    return r


def test_onboard_extra_in_a_clean_venv(tmp_path):
    # built from a copy: a build leaves driftnav.egg-info next to pyproject.toml
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "flows", "tasks", "hardware", "catalog"):
        copy = shutil.copytree if (ROOT / name).is_dir() else shutil.copy2
        copy(ROOT / name, src / name, **({"ignore": shutil.ignore_patterns("__pycache__")} if copy is shutil.copytree else {}))
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp_path / "wheel"), str(src)],
         env=PIP_ENV)
    (wheel,) = (tmp_path / "wheel").glob("driftnav-*.whl")
    venv = tmp_path / "venv"
    _run([getattr(sys, "_base_executable", sys.executable), "-m", "venv", "--without-pip", str(venv)])
    assert "include-system-site-packages = false" in (venv / "pyvenv.cfg").read_text()
    # --no-compile: pip byte-compiling every installed module (pymavlink's generated dialects
    # most) was two thirds of this test's time; the venv's interpreter compiles what it imports
    _run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install", "-q", "--no-compile",
          f"driftnav[onboard] @ {wheel.as_uri()}"], env=PIP_ENV)
    t0 = now_s()
    (tmp_path / "p.dnp").write_bytes(pack(expire_window(t0), created=t0 - timedelta(hours=1),
                                          expires=t0 + timedelta(days=1)))
    (tmp_path / "k.pub").write_bytes(S.signing_key().public_key().public_bytes(
        serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo))
    script = CHECK.format(mods=ONBOARD_MODULES, shore=SHORE)
    out = _run([str(venv / "bin" / "python"), "-c", script, str(tmp_path / "p.dnp"), str(tmp_path / "k.pub")], cwd=tmp_path)
    got = json.loads(out.stdout)
    assert Path(got["prefix"]) == venv                     # the clean venv's interpreter, not ours
    assert got["present"] == [] and got["loaded"] == []
    assert got["policy"] == ["test", 20, 10]
    # the entry point starts for the drifter's command, and says what is missing for the shore's
    r = _run([str(venv / "bin" / "driftnav"), "onboard", "--help"], cwd=tmp_path)
    assert "--motor-protocol" in r.stdout
    r = _run([str(venv / "bin" / "driftnav"), "agent", "--help"], cwd=tmp_path)
    assert "--token-file" in r.stdout
    r = _run([str(venv / "bin" / "driftnav"), "--help"], cwd=tmp_path)
    text = " ".join(r.stdout.split())
    assert "onboard" in text and "their libraries not installed (the shore extra: pip install 'driftnav[shore]'): catalog (" in text
    r = subprocess.run([str(venv / "bin" / "driftnav"), "onboard", "--gps", "/dev/null", "--motor", "/dev/null",
                        "--motor-protocol", "line", "--state", str(tmp_path / "none"), "--drifter", "fsn-01"], capture_output=True, text=True,
                       cwd=tmp_path, env=CLEAN_ENV)
    assert r.returncode == 2 and "not enrolled" in r.stderr and len(r.stderr.strip().splitlines()) == 1
