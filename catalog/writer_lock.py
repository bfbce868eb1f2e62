"""The writer lock of a catalog on an object store (``s3://…``, or any non-local fsspec root).

Why: DuckDB cannot write its file on an object store, so a remote writer downloads
``catalog.duckdb``, changes it locally and uploads it again. Two writers doing that at once would
each upload their own copy and one would lose the other's registrations. The lock makes remote
writers take turns: a writer first creates the lock object ``catalog.duckdb.lock`` with an
*atomic create-if-absent*; whoever fails to create it waits (jittered back-off) until it is gone,
and gives up with :class:`~catalog.index.CatalogBusyError` naming the holder after ``timeout``
seconds.

Create-if-absent per backend (:func:`create_exclusive`):
- local files (also behind fsspec's ``dir://``): a complete temporary file is hard-linked to the
  lock name (``os.link`` fails if the name exists, atomically, and the lock never appears
  half-written; where hard links are not supported, ``O_CREAT | O_EXCL``);
- ``memory://`` (in-process, for tests): a process-wide mutex around check-and-write;
- ``s3://`` (s3fs): a conditional PUT with ``If-None-Match: *`` (S3 answers 412 when the object
  exists; supported by AWS S3 since 2024 and by MinIO). Not exercised by the tests (s3fs is an
  optional extra and there is no object store here); the local and memory paths are.
Other backends have no atomic create that fsspec exposes, so writes to them are refused with
:class:`RemoteWriteUnsupported` (reads work everywhere).

A crashed writer leaves its lock behind: a lock older than its ``ttl_s`` (recorded in the lock,
default 900 s, far beyond a download-edit-upload round trip) is stale. Breaking it is itself
guarded by an atomic create of ``catalog.duckdb.lock.break-<token of the stale lock>``, so of
several writers that find the same stale lock exactly one removes it. Before uploading, the
holder checks that the lock is still its own (:meth:`WriterLock.still_held`): a writer that was
paused past its TTL and lost the lock aborts instead of overwriting the newer catalog.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import random
import socket
import tempfile
import threading
import time
import uuid

from fsspec.implementations.dirfs import DirFileSystem
from fsspec.implementations.local import LocalFileSystem
from fsspec.implementations.memory import MemoryFileSystem

from .index import CatalogBusyError

DEFAULT_TTL_S = 900.0
_MEMORY_MUTEX = threading.Lock()


class RemoteWriteUnsupported(ValueError):
    """The catalog root's filesystem offers no atomic create, so concurrent writers cannot be
    kept apart; writes are refused."""


class LockLostError(RuntimeError):
    """The writer's lock was broken (it was held past its TTL) before the upload: nothing was
    uploaded, the catalog keeps the other writer's state."""


def create_exclusive(fs, path: str, data: bytes) -> bool:
    """Create ``path`` holding ``data`` if nothing exists there, atomically; True if this call
    created it, False if it existed. :class:`RemoteWriteUnsupported` for backends without an
    atomic create (see the module docstring)."""
    if isinstance(fs, DirFileSystem):
        return create_exclusive(fs.fs, fs._join(path), data)
    if isinstance(fs, LocalFileSystem):
        return _create_local(fs._strip_protocol(path), data)
    if isinstance(fs, MemoryFileSystem):
        with _MEMORY_MUTEX:
            if fs.exists(path):
                return False
            fs.pipe_file(path, data)
            return True
    protocol = fs.protocol[0] if isinstance(fs.protocol, (tuple, list)) else fs.protocol
    if protocol in ("s3", "s3a"):
        return _create_s3(fs, path, data)
    raise RemoteWriteUnsupported(
        f"catalog writes to a {protocol}:// root are refused: it has no atomic create-if-absent "
        "for the writer lock, so two writers could lose each other's registrations; write to a "
        "local folder or an s3:// root (reads of this root work)")


def _create_local(path: str, data: bytes) -> bool:
    folder = os.path.dirname(path) or "."
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".lock-tmp-", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        try:
            os.link(tmp, path)  # atomic; fails when the name exists
        except FileExistsError:
            return False
        except OSError:  # no hard links here (some network file systems): exclusive create
            try:
                fd2 = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                return False
            with os.fdopen(fd2, "wb") as f:
                f.write(data)
        return True
    finally:
        os.unlink(tmp)


def _create_s3(fs, path: str, data: bytes) -> bool:
    bucket, key, _ = fs.split_path(path)
    try:
        fs.call_s3("put_object", Bucket=bucket, Key=key, Body=data, IfNoneMatch="*")
    except FileExistsError:
        return False
    except Exception as exc:  # s3fs/botocore wrap HTTP 412 PreconditionFailed (409: a racing PUT)
        text = f"{type(exc).__name__} {exc}"
        if any(m in text for m in ("PreconditionFailed", "412", "ConditionalRequestConflict", "409")):
            return False
        raise
    fs.invalidate_cache(path)
    return True


def _now() -> _dt.datetime:
    return _dt.datetime.now(_dt.timezone.utc)


class WriterLock:
    """The lock object at ``path`` on ``fs`` (see the module docstring). ``timeout`` (s): how
    long :meth:`acquire` waits for another holder; ``ttl_s``: when a held lock counts as stale."""

    def __init__(self, fs, path: str, *, timeout: float = 30.0, ttl_s: float = DEFAULT_TTL_S,
                 label: str | None = None):
        self.fs, self.path = fs, path
        self.timeout, self.ttl_s = float(timeout), float(ttl_s)
        self.label = label or path
        self.token: str | None = None

    def _payload(self) -> bytes:
        return json.dumps({"token": self.token, "host": socket.gethostname(), "pid": os.getpid(),
                           "acquired": _now().isoformat(), "ttl_s": self.ttl_s}).encode()

    def holder(self) -> dict | None:
        """The current lock record (token, host, pid, acquired, ttl_s), None when unlocked;
        ``{}`` when the object exists but cannot be parsed."""
        try:
            raw = self.fs.cat_file(self.path)
        except FileNotFoundError:
            return None
        try:
            rec = json.loads(raw)
            return rec if isinstance(rec, dict) else {}
        except ValueError:
            return {}

    def _stale(self, rec: dict) -> bool:
        try:
            age = (_now() - _dt.datetime.fromisoformat(rec["acquired"])).total_seconds()
            return age > float(rec.get("ttl_s", self.ttl_s))
        except (KeyError, TypeError, ValueError):
            return False  # unparsable: an unknown holder, never broken automatically

    def _break(self, rec: dict) -> None:
        """Remove a stale lock; only the writer that creates its break marker does."""
        marker = f"{self.path}.break-{rec.get('token')}"
        if not create_exclusive(self.fs, marker, self.token.encode()):
            return
        try:
            if (self.holder() or {}).get("token") == rec.get("token"):
                self.fs.rm_file(self.path)
        finally:
            with contextlib.suppress(FileNotFoundError):
                self.fs.rm_file(marker)

    def acquire(self) -> None:
        self.token = uuid.uuid4().hex
        deadline = time.monotonic() + self.timeout
        delay = 0.01
        while True:
            if create_exclusive(self.fs, self.path, self._payload()):
                return
            rec = self.holder()
            if rec is not None and self._stale(rec):
                self._break(rec)
            elif time.monotonic() > deadline:
                who = (f"{rec.get('host')} pid {rec.get('pid')} since {rec.get('acquired')}" if rec
                       else "an unknown writer")
                self.token = None
                raise CatalogBusyError(
                    f"catalog {self.label} is being written by {who} (lock object {self.path}); "
                    f"waited {self.timeout:g} s — retry later, or remove that object if its writer is gone")
            time.sleep(delay * (0.5 + random.random()))
            delay = min(delay * 2, 0.5)

    def still_held(self) -> bool:
        return self.token is not None and (self.holder() or {}).get("token") == self.token

    def release(self) -> None:
        if self.still_held():
            with contextlib.suppress(FileNotFoundError):
                self.fs.rm_file(self.path)
        self.token = None

    @contextlib.contextmanager
    def held(self):
        self.acquire()
        try:
            yield self
        finally:
            self.release()
