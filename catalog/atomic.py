"""Atomic file output: write to a temporary name in the destination folder, then rename.

A reader (or a rerun after a crash) sees either no file or the complete file, never a partial
one: ``os.replace`` within one filesystem is atomic. Used for every product driftnav writes.
"""

from __future__ import annotations

import os
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path


def _read_umask() -> int:
    """The process umask, without changing it: Linux reports it in /proc/self/status; elsewhere
    it can only be read by setting and restoring it, which is done once, under a lock."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    with _LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


_LOCK = threading.Lock()
_UMASK: int | None = None


def current_umask() -> int:
    """The process umask, read once (at the first call) and remembered. Setting and restoring it
    on every call raced under dask threads: a file another thread created in between was
    created under the temporary mask, not the user's. A program that changes its umask later
    gets the one in force at its first atomic write."""
    global _UMASK
    if _UMASK is None:
        _UMASK = _read_umask()
    return _UMASK


@contextmanager
def atomic_output(path, suffix: str = ".part"):
    """Yield a temporary path beside ``path``; on normal exit it is renamed to ``path``, on an
    exception it is removed and the exception propagates (``path`` is left untouched)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~current_umask())  # mkstemp makes 0600; products are for sharing
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def probe_writable(folder) -> None:
    """Create ``folder`` if needed and prove it writable by creating and removing a probe file
    (``os.access`` says nothing about read-only mounts or immutable folders); OSError otherwise.
    The one check behind the workspace's and the catalog's "is it writable" at flow start."""
    os.makedirs(folder, exist_ok=True)
    fd, probe = tempfile.mkstemp(prefix=".write-probe-", dir=folder)
    os.close(fd)
    os.unlink(probe)
