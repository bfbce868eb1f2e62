"""Atomic file output: write to a temporary name in the destination folder, then rename.

A reader (or a rerun after a crash) sees either no file or the complete file, never a partial
one: ``os.replace`` within one filesystem is atomic. Used for every product driftnav writes.
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


def current_umask() -> int:
    """The process umask (read by setting and restoring it; there is no getter)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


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
