"""The one SHA-256 of a file's bytes, used by every stage that keys or verifies content.

``hashlib.file_digest`` (Python 3.11) streams the file with a buffer of its own and, for plain
files, releases the GIL while hashing; it measured the same speed as a hand-written 4 MiB
read loop (0.15-0.20 s for 200 MiB on this machine), so there is no reason to keep one.
"""

from __future__ import annotations

import hashlib
import os


def sha256_file(path: str | os.PathLike) -> str:
    """Hex SHA-256 of the bytes of the file at ``path`` (streamed, constant memory)."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()
