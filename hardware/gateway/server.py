"""Running the gateway: in the foreground (``driftnav gateway``) or in a background thread on a
free loopback port (tests, benchmarks, the simulator); with TLS (a certificate and key in PEM)
or plain HTTP behind a TLS-terminating reverse proxy (docs/fleet.md)."""

from __future__ import annotations

import socket
from pathlib import Path
import threading
import time

import uvicorn

from hardware.gateway.app import Limits, create_app


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def listening_socket(host: str, port: int) -> socket.socket:
    """A TCP socket bound to (``host``, ``port``), bound here rather than by uvicorn so that a
    port in use is an ``OSError`` (EADDRINUSE) the CLI reports in one line, exit 2; uvicorn
    binding it itself logs the error and exits 3."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
    except OSError:
        sock.close()
        raise
    return sock


def tls_options(cert=None, key=None) -> dict:
    """uvicorn's TLS arguments for a certificate (chain) and key file; both or neither, each an
    existing file (ValueError naming the flag otherwise)."""
    if cert is None and key is None:
        return {}
    if cert is None or key is None:
        raise ValueError("TLS needs both --tls-cert CERT.pem and --tls-key KEY.pem")
    for flag, path in (("--tls-cert", cert), ("--tls-key", key)):
        if not Path(path).is_file():
            raise ValueError(f"{flag} {path}: no such file")
    return {"ssl_certfile": str(cert), "ssl_keyfile": str(key)}


class BackgroundServer:
    """uvicorn serving ``app`` in a daemon thread; ``url`` once :meth:`start` returned (https
    with ``tls_cert``/``tls_key``)."""

    def __init__(self, app, host: str = "127.0.0.1", port: int | None = None, log_level: str = "warning",
                 tls_cert=None, tls_key=None):
        self.host, self.port = host, port or free_port(host)
        tls = tls_options(tls_cert, tls_key)
        self.scheme = "https" if tls else "http"
        self.config = uvicorn.Config(app, host=self.host, port=self.port, log_level=log_level,
                                     lifespan="on", timeout_keep_alive=30, limit_concurrency=1000, **tls)
        self.server = uvicorn.Server(self.config)
        self.thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"{self.scheme}://{self.host}:{self.port}"

    def start(self, timeout: float = 30.0) -> "BackgroundServer":
        self.thread = threading.Thread(target=self.server.run, name=f"gateway:{self.port}", daemon=True)
        self.thread.start()
        deadline = time.monotonic() + timeout
        while not self.server.started:
            if not self.thread.is_alive():
                raise RuntimeError(f"gateway on {self.url} failed to start (see the log above)")
            if time.monotonic() > deadline:
                raise RuntimeError(f"gateway on {self.url} did not start within {timeout} s")
            time.sleep(0.02)
        return self

    def stop(self) -> None:
        self.server.should_exit = True
        if self.thread is not None:
            self.thread.join(timeout=5)
            if self.thread.is_alive():  # a client holding a connection open: stop anyway
                self.server.force_exit = True
                self.thread.join(timeout=5)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


def run(db_url: str, host: str = "127.0.0.1", port: int = 8080, limits=None, log_level: str = "info",
        tls_cert=None, tls_key=None, forwarded_allow_ips: str | None = None) -> None:
    """Serve the gateway in the foreground until interrupted; TLS with ``tls_cert``/``tls_key``.
    ``forwarded_allow_ips``: the reverse proxy's address(es), whose X-Forwarded-For is trusted
    for the client address (the per-address limit on unauthenticated requests)."""
    tls = tls_options(tls_cert, tls_key)
    sock = listening_socket(host, port)  # before anything else: a port in use fails at once
    with sock:
        app = create_app(db_url, limits=limits or Limits())
        proxy = {"proxy_headers": True, "forwarded_allow_ips": forwarded_allow_ips} if forwarded_allow_ips else {}
        server = uvicorn.Server(uvicorn.Config(app, host=host, port=port, log_level=log_level, timeout_keep_alive=30,
                                               **tls, **proxy))
        server.run(sockets=[sock])
    if not server.started:
        raise RuntimeError(f"gateway on {host}:{port} did not start (see the log above)")
