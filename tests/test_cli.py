"""The ``driftnav`` command line: help, mission assignment parsing, and ``serve`` refusing to
run without a Prefect server (schedules need one)."""

import subprocess
import sys

import pytest


def driftnav(*args, env=None):
    return subprocess.run([sys.executable, "-m", "flows.cli", *args], capture_output=True, text=True,
                          env=env, timeout=120)


def test_help_lists_commands():
    p = driftnav("--help")
    assert p.returncode == 0
    for cmd in ("daily", "mission", "serve", "demo", "catalog"):
        assert cmd in p.stdout


def test_serve_without_server_says_how(monkeypatch):
    import os

    env = {**os.environ, "PREFECT_API_URL": "http://127.0.0.1:9/api"}
    p = driftnav("serve", env=env)
    assert p.returncode == 2
    assert "prefect server start" in p.stderr and "not reachable" in p.stderr


def test_parse_assignments_counts_ranges_and_errors():
    from tasks.mission import parse_assignments

    a = parse_assignments({"east": 10, "west": "fsn-11..fsn-30"})
    assert sum(v == "east" for v in a.values()) == 10 and sum(v == "west" for v in a.values()) == 20
    assert sorted(a) == [f"fsn-{i:02d}" for i in range(1, 31)]
    with pytest.raises(ValueError, match="assigned twice"):
        parse_assignments({"east": ["fsn-01"], "west": ["fsn-01"]})
    with pytest.raises(ValueError, match="range"):
        parse_assignments({"east": "fsn-1..x"})
