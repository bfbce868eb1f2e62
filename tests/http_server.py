"""A real HTTP server on 127.0.0.1 for the fetch tests (http.server in a thread).

Serves files from a folder on an ephemeral port, logs every request, and can be told to
misbehave for the next N data responses: ``truncate`` (announce the full Content-Length, send
half, drop the connection), ``corrupt`` (full length, flipped bytes) or ``unavailable``
(503). Range requests are
honoured (206 + Content-Range) unless ``honour_range`` is False. Sidecar ``*.sha256`` files are
never tampered with.
"""

from __future__ import annotations

import re
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest


class TestHTTPServer:
    __test__ = False  # not a pytest test class

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.requests: list[tuple[str, str, str | None]] = []
        self.truncate_next = 0
        self.corrupt_next = 0
        self.unavailable_next = 0
        self.honour_range = True
        self._lock = threading.Lock()
        handler = type("Handler", (_Handler,), {"server_state": self})
        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), handler)
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.05},
                                       daemon=True)
        self.thread.start()

    @property
    def port(self) -> int:
        return self.httpd.server_address[1]

    def url(self, name: str) -> str:
        return f"http://127.0.0.1:{self.port}/{name}"

    def data_gets(self, name: str) -> list[str | None]:
        """Range headers of the GET requests for ``name`` (None = whole file)."""
        return [r for m, p, r in self.requests if m == "GET" and p == "/" + name]

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(timeout=5)


class _Handler(BaseHTTPRequestHandler):
    server_state: TestHTTPServer

    def log_message(self, *args) -> None:  # keep pytest output clean
        pass

    def do_HEAD(self) -> None:
        self._serve(body=False)

    def do_GET(self) -> None:
        self._serve(body=True)

    def _serve(self, body: bool) -> None:
        st = self.server_state
        rng = self.headers.get("Range")
        with st._lock:
            st.requests.append((self.command, self.path, rng))
        name = self.path.split("?")[0].lstrip("/")
        path = (st.root / name).resolve()
        if st.root.resolve() not in path.parents or not path.is_file():
            self.send_error(404, "Not Found")
            return
        data = path.read_bytes()
        start, end, status = 0, len(data), 200
        m = re.fullmatch(r"bytes=(\d+)-(\d*)", rng or "")
        if m and st.honour_range:
            start = int(m.group(1))
            end = min(len(data), int(m.group(2)) + 1) if m.group(2) else len(data)
            if start >= len(data):
                self.send_response(416)
                self.send_header("Content-Range", f"bytes */{len(data)}")
                self.end_headers()
                return
            status = 206
        payload = data[start:end]
        if body and not name.endswith(".sha256"):
            with st._lock:
                unavailable = st.unavailable_next > 0
                st.unavailable_next -= unavailable
            if unavailable:
                self.send_error(503, "Service Unavailable")
                return
        truncate = corrupt = False
        if body and not name.endswith(".sha256"):
            with st._lock:
                if st.truncate_next > 0:
                    st.truncate_next -= 1
                    truncate = True
                elif st.corrupt_next > 0:
                    st.corrupt_next -= 1
                    corrupt = True
        self.send_response(status)
        self.send_header("Content-Length", str(len(payload)))
        self.send_header("Content-Type", "application/octet-stream")
        if st.honour_range:
            self.send_header("Accept-Ranges", "bytes")
        if status == 206:
            self.send_header("Content-Range", f"bytes {start}-{end - 1}/{len(data)}")
        self.end_headers()
        if not body:
            return
        if truncate:
            self.wfile.write(payload[: len(payload) // 2])
            self.wfile.flush()
            time.sleep(0.3)  # a connection that drops mid-transfer, after data has arrived
            self.close_connection = True
            try:
                self.connection.shutdown(2)
            except OSError:  # the client hung up first
                pass
            return
        if corrupt:
            payload = bytes(b ^ 0xFF for b in payload[:64]) + payload[64:]
        self.wfile.write(payload)


@pytest.fixture
def http_server(tmp_path):
    """A running :class:`TestHTTPServer` serving ``tmp_path / "www"``."""
    root = tmp_path / "www"
    root.mkdir()
    server = TestHTTPServer(root)
    try:
        yield server
    finally:
        server.close()
