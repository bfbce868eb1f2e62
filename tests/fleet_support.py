"""Shared set-up of the fleet-link tests (gateway, agent, deploy, collect): tiny signed policy
files, fix-log lines, a throw-away PostgreSQL cluster (one per test session) and a gateway on a
free loopback port with a settable clock.

PostgreSQL: the cluster is made with the Debian binaries (initdb + pg_ctl, run as the
``postgres`` user when the tests run as root, which PostgreSQL refuses to run as), fsync off,
on a free port in a temporary directory; each gateway gets its own database. Where the binaries
or a non-root user are missing, the PostgreSQL half is skipped with the reason printed.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
from datetime import datetime, timedelta, timezone
from pathlib import Path

import httpx
import numpy as np
import pytest
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from hardware.policy_file import read_header
from tasks.deploy import tuf_repo
from tasks.deploy.publish import upload_metadata
from tasks.deploy.target import GatewayTarget

PG_BIN = Path("/usr/lib/postgresql/15/bin")
T0 = datetime(2026, 6, 3, 12, 0, tzinfo=timezone.utc)  # the tests' "now"


class FlakyLink(httpx.BaseTransport):
    """A test double of a drifter's cell link: ``down`` drops every request before it is sent;
    ``lose_every = k`` loses every k-th reply after the gateway answered (so the request took
    effect and the agent must retry it without duplicating anything)."""

    def __init__(self):
        self.inner = httpx.HTTPTransport()
        self.down = False
        self.lose_every = 0
        self.n = 0

    def handle_request(self, request):
        if self.down:
            raise httpx.ConnectError("no coverage (test)", request=request)
        r = self.inner.handle_request(request)
        self.n += 1
        if self.lose_every and self.n % self.lose_every == 0:
            r.read()
            r.close()
            raise httpx.ReadError("reply lost (test)", request=request)
        return r

    def close(self):
        self.inner.close()


class Clock:
    """A settable UTC clock shared by a gateway and its agents."""

    def __init__(self, t: datetime = T0):
        self.t = t
        self._lock = threading.Lock()

    def __call__(self) -> datetime:
        with self._lock:
            return self.t

    def advance(self, seconds: float) -> None:
        with self._lock:
            self.t += timedelta(seconds=seconds)


@functools.cache
def signing_key():
    return Ed25519PrivateKey.from_private_bytes(bytes(range(7, 39)))


@functools.cache
def public_pem() -> bytes:
    return signing_key().public_key().public_bytes(serialization.Encoding.PEM,
                                                   serialization.PublicFormat.SubjectPublicKeyInfo)


def private_pem() -> bytes:
    """The fleet signing key as the PKCS8 PEM file ``DRIFTNAV_SIGNING_KEY`` names."""
    return signing_key().private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                       serialization.NoEncryption())


def operator_env(monkeypatch, gw: "Gateway", folder: Path) -> Path:
    """The shore's deploy settings for ``gw``, as an operator sets them: the signing key and the
    operator token written under ``folder``, DRIFTNAV_GATEWAY_URL / _TOKEN_FILE / SIGNING_KEY set.
    Returns the key's path."""
    key = folder / "signing.key"
    key.write_bytes(private_pem())
    (folder / "op").write_text(gw.operator)
    monkeypatch.setenv("DRIFTNAV_GATEWAY_URL", gw.url)
    monkeypatch.setenv("DRIFTNAV_GATEWAY_TOKEN_FILE", str(folder / "op"))
    monkeypatch.setenv("DRIFTNAV_SIGNING_KEY", str(key))
    return key


def tiny_policy(variant: str = "west", phase: str = "p0", *, valid_from: datetime = T0 - timedelta(hours=3),
                valid_to: datetime = T0 + timedelta(hours=3), region_id: str = "walnut_grove", seed: int = 0):
    """A 6 x 8 policy Dataset in the tasks.solve.policy layout (values are arbitrary but finite)."""
    import xarray as xr

    rng = np.random.default_rng(seed)
    ny, nx = 6, 8
    avoid = np.zeros((ny, nx), np.uint8)
    avoid[0, :] = 1
    t_shore = np.zeros((ny, nx), np.uint8)
    t_shore[1, :] = 1
    ds = xr.Dataset({
        "v_shore": (("y", "x"), rng.uniform(0, 600, (ny, nx))),
        "v_center": (("y", "x"), rng.uniform(0, 60, (ny, nx))),
        "bearing": (("y", "x"), rng.uniform(0, 360, (ny, nx))),
        "avoid": (("y", "x"), avoid), "t_shore": (("y", "x"), t_shore),
        "t_center": (("y", "x"), np.zeros((ny, nx), np.uint8))})
    ds.attrs.update(region_id=region_id, path_variant=variant, tide_phase=phase, tide_time=valid_from.isoformat(),
                    valid_from=valid_from.isoformat(), valid_to=valid_to.isoformat(), grid_crs="EPSG:32610",
                    grid_x0=620000.0, grid_y0=4230000.0, grid_dx=10.0, grid_dy=10.0, grid_nx=nx, grid_ny=ny,
                    v_shore_threshold_s=300.0, v_center_threshold_s=8.0, a_center=0.6, b_center=0.1, a_shore=0.6,
                    solver_version="test")
    return ds


def pack(variant="west", phase="p0", *, version: int = 1, expires: datetime = T0 + timedelta(days=7),
         created: datetime = T0 - timedelta(days=1), **kw) -> bytes:
    from hardware.policy_file import encode

    return encode(tiny_policy(variant, phase, **kw), signing_key=signing_key(), policy_version=version,
                  expires=expires, created=created)


def fix_lines(drifter: str, boot: str, n: int, *, start: datetime = T0 - timedelta(hours=1), seq0: int = 0,
              period_s: float = 2.0) -> list[str]:
    from hardware import fixlog

    return [fixlog.format_record({"drifter": drifter, "boot": boot, "seq": seq0 + i,
                                  "t": start + timedelta(seconds=period_s * (seq0 + i)),
                                  "lat": 38.24 + 1e-5 * i, "lon": -121.51, "x": 620000.0 + i, "y": 4230000.0,
                                  "fix": 1, "sats": 9, "hdop": 0.9, "mode": "drift", "thrust": 0.0,
                                  "battery": 12.4}) for i in range(n)]


# ---- PostgreSQL ----

class PgCluster:
    def __init__(self):
        self.dir = Path(tempfile.mkdtemp(prefix="driftnav-pg-"))
        from hardware.gateway.server import free_port

        self.port = free_port()
        self.user = None if os.geteuid() != 0 else "postgres"
        data = self.dir / "data"
        if self.user:
            shutil.chown(self.dir, self.user)
        self._run([str(PG_BIN / "initdb"), "-D", str(data), "-A", "trust", "-U", "gw", "--no-sync", "-E", "UTF8"])
        self._run([str(PG_BIN / "pg_ctl"), "-D", str(data), "-l", str(self.dir / "log"), "-w", "-t", "30", "-o",
                   f"-p {self.port} -k {self.dir} -c listen_addresses=127.0.0.1 -c fsync=off "
                   f"-c synchronous_commit=off -c full_page_writes=off -c max_connections=300", "start"])
        self.data = data
        self._n = 0

    def _run(self, cmd):
        if self.user:
            cmd = ["runuser", "-u", self.user, "--"] + cmd
        subprocess.run(cmd, check=True, capture_output=True, timeout=60)

    def new_database(self) -> str:
        import psycopg

        self._n += 1
        name = f"gw{self._n}"
        with psycopg.connect(f"host=127.0.0.1 port={self.port} user=gw dbname=postgres", autocommit=True) as c:
            c.execute(f"CREATE DATABASE {name}")
        return f"postgresql://gw@127.0.0.1:{self.port}/{name}"

    def stop(self):
        try:
            self._run([str(PG_BIN / "pg_ctl"), "-D", str(self.data), "-m", "immediate", "stop"])
        finally:
            shutil.rmtree(self.dir, ignore_errors=True)


def pg_unavailable() -> str | None:
    if not (PG_BIN / "initdb").exists():
        return f"PostgreSQL binaries not found in {PG_BIN} (make postgresql installs them)"
    if os.geteuid() == 0:
        import pwd

        try:
            pwd.getpwnam("postgres")
        except KeyError:
            return "running as root and there is no 'postgres' user to run the server as"
    return None


_cluster: PgCluster | None = None
_cluster_lock = threading.Lock()


def pg_cluster() -> PgCluster:
    """The session's cluster (started on first use, stopped at exit)."""
    global _cluster
    with _cluster_lock:
        if _cluster is None:
            why = pg_unavailable()
            if why:
                print(f"SKIP PostgreSQL: {why}")
                pytest.skip(why)
            import atexit

            _cluster = PgCluster()
            atexit.register(_cluster.stop)
        return _cluster


def database_url(backend: str, tmp: Path) -> str:
    if backend == "sqlite":
        return f"sqlite:///{tmp / 'gateway.db'}"
    return pg_cluster().new_database()


class Gateway:
    """A running gateway (thread) with an operator token and helpers to add drifters."""

    def __init__(self, backend: str, tmp: Path, *, limits=None, clock: Clock | None = None):
        from hardware.gateway.app import Limits, create_app
        from hardware.gateway.server import BackgroundServer

        self.backend, self.tmp = backend, Path(tmp)
        self.tmp.mkdir(parents=True, exist_ok=True)
        self.db_url = database_url(backend, self.tmp)
        self.clock = clock or Clock()
        self.limits = limits or Limits()
        self.app = create_app(self.db_url, limits=self.limits, clock=self.clock)
        self.server = BackgroundServer(self.app).start()
        self.url = self.server.url
        self.operator = self.add("ops", role="operator")
        self.tokens: dict[str, str] = {}

    def add(self, name: str, role: str = "drifter") -> str:
        from hardware.gateway.admin import add_identity

        token = add_identity(self.db_url, name, role=role)
        if role == "drifter":
            self.tokens[name] = token
        return token

    def client(self, token: str | None = None):
        import httpx

        headers = {"Authorization": f"Bearer {token or self.operator}"}
        return httpx.Client(base_url=self.url, headers=headers, timeout=30)

    def restart(self):
        from hardware.gateway.app import create_app
        from hardware.gateway.server import BackgroundServer

        self.server.stop()
        self.app = create_app(self.db_url, limits=self.limits, clock=self.clock)
        self.server = BackgroundServer(self.app, port=self.server.port).start()

    def stop(self):
        self.server.stop()


def set_entries(files: dict) -> list[dict]:
    """The set's file entries ({(variant, phase): bytes} -> what the gateway and the signed
    targets list: hash, length, and the header's id, version, window and expiry)."""
    entries = []
    for (variant, phase), data in files.items():
        h = read_header(data)
        entries.append({"variant": variant, "phase": phase, "sha256": hashlib.sha256(data).hexdigest(),
                        "size": len(data), "policy_id": h["policy_id"], "policy_version": h["policy_version"],
                        "valid_from": h["windows"][0][0], "valid_to": h["windows"][-1][1], "expires": h["expires"]})
    return entries


def publish(gw: Gateway, files: dict, *, name="day", assignment=None, default_variant=None,
            valid_from=T0 - timedelta(hours=6), valid_to=T0 + timedelta(hours=18)) -> dict:
    """Upload ``files`` ({(variant, phase): bytes}) and publish them as one set."""
    entries = set_entries(files)
    with gw.client() as c:
        for e, data in zip(entries, files.values()):
            assert c.put(f"/v1/blobs/{e['sha256']}", content=data).status_code == 200
        r = c.post("/v1/policy-sets", json={"name": name, "valid_from": valid_from.isoformat(),
                                            "valid_to": valid_to.isoformat(), "assignment": assignment or {},
                                            "default_variant": default_variant, "files": entries})
        assert r.status_code == 201, r.text
        return r.json()


def sign_metadata(gw: Gateway, repo, files: dict, *, assignment: dict, now: datetime | None = None) -> None:
    """Sign ``files`` into the TUF repository ``repo`` (tasks.deploy.tuf_repo, the fleet's
    signing key) and upload its metadata to the gateway, as a deploy does after the set."""
    tuf_repo.publish(repo, signing_key(), set_entries(files), assignment=assignment, default_variant=None, now=now)
    upload_metadata(GatewayTarget(gw.url, gw.operator), repo)
