"""A real SIGKILL of a gateway process (SQLite WAL) while a drifter's agent uploads: the uploads
fail while it is down, the restarted gateway has every chunk it acknowledged, and the agent's
next pass delivers the rest; every fix stored exactly once."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from datetime import timedelta
from pathlib import Path

import httpx
import pytest

from fleet_support import T0, fix_lines, public_pem
from hardware.agent import Agent, AgentConfig, log_path
from hardware.gateway.admin import add_identity
from hardware.gateway.client import GatewayClient
from hardware.gateway.server import free_port

ROOT = Path(__file__).parents[1]
BOOT = "9" * 32


def start(db: str, port: int) -> subprocess.Popen:
    code = f"from hardware.gateway.server import run; run({db!r}, port={port}, log_level='warning')"
    p = subprocess.Popen([sys.executable, "-c", code], env=dict(os.environ, PYTHONPATH=str(ROOT)),
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    with httpx.Client(timeout=1) as http:   # one client: a bare httpx.get loads the CA bundle each time (~0.05 CPU-s)
        for _ in range(1200):
            try:
                if http.get(f"http://127.0.0.1:{port}/healthz").status_code == 200:
                    return p
            except httpx.TransportError:
                time.sleep(0.05)
    p.kill()
    raise RuntimeError("gateway process did not start")


def test_sigkill_of_the_gateway_process_loses_and_duplicates_nothing(tmp_path):
    db = f"sqlite:///{tmp_path / 'gw.db'}"
    op, token = add_identity(db, "ops", role="operator"), add_identity(db, "fsn-k9")
    port = free_port()
    gw = start(db, port)
    try:
        cfg = AgentConfig(gateway=f"http://127.0.0.1:{port}", drifter="fsn-k9", token=token, state_dir=tmp_path / "s",
                          trusted_keys=[public_pem()], region_id="walnut_grove", chunk_lines=50)
        a = Agent(cfg)
        lines = fix_lines("fsn-k9", BOOT, 400, start=T0 - timedelta(hours=1))
        path = log_path(cfg.log_dir, BOOT, T0 - timedelta(hours=1))
        path.write_text("".join(x + "\n" for x in lines[:200]))
        assert a.upload_logs().pending == 0
        with open(path, "a") as f:
            f.write("".join(x + "\n" for x in lines[200:]))
        gw.send_signal(signal.SIGKILL)
        gw.wait()
        with pytest.raises(httpx.TransportError):
            a.upload_logs()
        assert len(a.pending_chunks()) == 4  # cut, kept in the outbox
        gw = start(db, port)
        assert a.upload_logs().pending == 0
        with GatewayClient(f"http://127.0.0.1:{port}", op) as c:
            seqs = [json.loads(x)["seq"] for ch in c.all_chunks() for x in c.chunk_accepted(ch.chunk_id).splitlines()]
        assert sorted(seqs) == list(range(400)) and len(seqs) == 400
        a.close()
    finally:
        gw.kill()
        gw.wait()
