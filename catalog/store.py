"""Content-addressed artifact store over fsspec (a local folder by default, ``s3://…`` with s3fs).

Layout under the store root::

    objects/<aa>/<sha256><suffix>     immutable artifacts, named by the SHA-256 of their bytes
    tables/<table>/date=YYYY-MM-DD/   hive-partitioned Parquet (fixes, velocities; see tables.py)
    catalog.duckdb                    the index (see index.py)

Why content addressing: the same bytes always land at the same key, so storing an artifact twice
is a no-op, a key can never point at different bytes, and a reader can check what it got.

Atomicity: on a local filesystem every write goes to a temporary name on the same filesystem
(the destination folder, or ``objects/.staging`` while a file is hashed during its copy) and is
then renamed (``os.replace``), so a half-written object is never visible under its final name. On an
object store a single ``put`` is atomic (the object appears only when complete); behind fsspec
wrappers of local files (``dir://``) writes go to a temporary name and are renamed
(:func:`upload_whole`).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import uuid
from pathlib import Path

import fsspec
from catalog.atomic import current_umask
from catalog.hashing import sha256_file  # the project's one file SHA-256 (re-exported here)

CHUNK = 1 << 20  # bytes read per hashing step


class CorruptArtifactError(Exception):
    """Stored bytes do not match the SHA-256 recorded for them (the artifact is not returned)."""


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def artifact_suffix(path: str | os.PathLike) -> str:
    """The file suffix kept on the stored object (``.nc``, ``.tar.gz``…), lower-case, so that
    tools that look at names still recognise the format."""
    name = Path(str(path)).name.lower()
    for double in (".tar.gz", ".geojson.gz", ".csv.gz"):
        if name.endswith(double):
            return double
    return Path(name).suffix


class Store:
    """A content-addressed store rooted at ``root`` (a local path or an fsspec URL).

    ``uri``s returned are full URLs (``file:///abs/…`` or ``s3://bucket/…``). :meth:`resolve`
    maps any URI whose tail is ``objects/…`` or ``tables/…`` back under *this* root, so a store
    folder that was moved or synced elsewhere keeps working.
    """

    def __init__(self, root: str | os.PathLike, **storage_options):
        root = str(root)
        self.fs, path = fsspec.core.url_to_fs(root, **storage_options)
        self.is_local = _is_local(self.fs)
        if self.is_local:
            path = os.path.abspath(path)  # created by the first write, not here (readers create nothing)
        self.path = path.rstrip("/") if path != "/" else path
        self.protocol = "file" if self.is_local else _protocol(self.fs)

    # --- naming ---------------------------------------------------------------------------
    def url(self, key: str) -> str:
        """Full URL of a key relative to the root (``objects/ab/abcd….nc``)."""
        full = self.full_path(key)
        if self.is_local:
            return "file://" + full  # not percent-encoded: keys contain '=' (hive partitions)
        return f"{self.protocol}://{full.lstrip('/')}" if self.protocol != "memory" else f"memory://{full}"

    def full_path(self, key: str) -> str:
        return f"{self.path}/{key.lstrip('/')}"

    def object_key(self, sha256: str, suffix: str = "") -> str:
        return f"objects/{sha256[:2]}/{sha256}{suffix}"

    def location(self, uri: str) -> str:
        """What a user can open for ``uri`` under *this* root: a plain file path for a local
        store, else the object's URL — the file actually read, whatever root was recorded."""
        path = self.resolve(uri)
        if self.is_local:
            return path
        return f"{self.protocol}://{path.lstrip('/')}" if self.protocol != "memory" else f"memory://{path}"

    def relative_key(self, uri: str) -> str | None:
        """The key under the root (``objects/…``, ``tables/…``) of ``uri``, None if it has none."""
        s = str(uri)
        for marker in ("/objects/", "/tables/"):
            i = s.rfind(marker)
            if i >= 0:
                return s[i + 1:]
        return None

    def resolve(self, uri: str) -> str:
        """Filesystem path (for ``self.fs``) of ``uri``; URIs of another root that contain an
        ``objects/`` or ``tables/`` segment are re-rooted here (moved/synced stores)."""
        key = self.relative_key(uri)
        if key is not None:
            return self.full_path(key)
        _, p = fsspec.core.url_to_fs(str(uri))
        return p

    # --- writing --------------------------------------------------------------------------
    def put_file(self, path: str | os.PathLike, suffix: str | None = None) -> tuple[str, str]:
        """Copy a local file into the store; returns ``(sha256, uri)``. Idempotent: an object
        already present is not rewritten.

        Locally the file is hashed *while* it is copied to a temporary name and then renamed to
        its hash, so the name always matches the bytes even if the source changes meanwhile."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"put_file: path {str(path)!r} is not an existing file")
        suffix = artifact_suffix(path) if suffix is None else suffix
        if not self.is_local:
            sha = sha256_file(path)
            key = self.object_key(sha, suffix)
            if not self.fs.exists(self.full_path(key)):
                upload_whole(self.fs, str(path), self.full_path(key))
            return sha, self.url(key)
        staging = os.path.join(self.path, "objects", ".staging")
        os.makedirs(staging, exist_ok=True)
        tmp = os.path.join(staging, f".tmp-{uuid.uuid4().hex}")
        h = hashlib.sha256()
        try:
            with open(path, "rb") as src, open(tmp, "wb") as dst:
                for block in iter(lambda: src.read(CHUNK), b""):
                    h.update(block)
                    dst.write(block)
                dst.flush()
                os.fsync(dst.fileno())
            sha = h.hexdigest()
            key = self.object_key(sha, suffix)
            dest = self.full_path(key)
            if os.path.exists(dest):
                os.unlink(tmp)
            else:
                os.makedirs(os.path.dirname(dest), exist_ok=True)
                os.replace(tmp, dest)  # same filesystem: atomic
        except BaseException:
            _unlink_quietly(tmp)
            raise
        return sha, self.url(key)

    def put_bytes(self, data: bytes, suffix: str = "") -> tuple[str, str]:
        """Store ``data``; returns ``(sha256, uri)``. Idempotent like :meth:`put_file`."""
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise ValueError(f"put_bytes: data must be bytes, got {type(data).__name__}")
        data = bytes(data)
        sha = sha256_bytes(data)
        key = self.object_key(sha, suffix)
        if not self.fs.exists(self.full_path(key)):
            self.write_bytes_atomic(key, data)
        return sha, self.url(key)

    def write_bytes_atomic(self, key: str, data: bytes) -> str:
        """Write ``data`` at ``key`` so it is never visible half-written; returns the URI."""
        dest = self.full_path(key)
        if self.is_local:
            folder = os.path.dirname(dest)
            os.makedirs(folder, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=".tmp-", dir=folder)
            try:
                with os.fdopen(fd, "wb") as f:
                    f.write(data)
                    f.flush()
                    os.fsync(f.fileno())
                os.chmod(tmp, 0o666 & ~current_umask())  # mkstemp makes 0600; objects are shared
                os.replace(tmp, dest)
            except BaseException:
                _unlink_quietly(tmp)
                raise
        else:
            upload_whole(self.fs, data, dest)
        return self.url(key)

    # --- reading --------------------------------------------------------------------------
    def exists(self, uri: str) -> bool:
        return self.fs.exists(self.resolve(uri))

    def open(self, uri: str, mode: str = "rb"):
        """A file object for ``uri`` (read-only; objects are immutable)."""
        if "r" not in mode or "+" in mode:
            raise ValueError(f"Store.open: objects are immutable, mode must be read-only, got {mode!r}")
        return self.fs.open(self.resolve(uri), mode)

    def read(self, uri: str) -> bytes:
        with self.open(uri) as f:
            return f.read()

    def size(self, uri: str) -> int:
        return int(self.fs.size(self.resolve(uri)))

    def sha256(self, uri: str) -> str:
        """Hex SHA-256 of the object ``uri`` resolves to under this root."""
        with self.open(uri) as f:
            return hashlib.file_digest(f, "sha256").hexdigest()

    def verify(self, uri: str, sha256: str) -> bool:
        """True when the stored bytes hash to ``sha256``; False on mismatch or a missing object."""
        try:
            return self.sha256(uri) == sha256
        except FileNotFoundError:
            return False

    def read_verified(self, uri: str, sha256: str, what: str = "") -> bytes:
        """Bytes of ``uri`` after checking their SHA-256 (the check and the data are the same
        read, so nothing can change in between); raises :class:`CorruptArtifactError`."""
        where = self.location(uri)
        try:
            data = self.read(uri)
        except FileNotFoundError:
            raise CorruptArtifactError(f"artifact {what or uri} is missing from the store: {where} does not "
                                       "exist (check with: driftnav catalog verify)") from None
        got = sha256_bytes(data)
        if got != sha256:
            raise CorruptArtifactError(
                f"artifact {what or uri} is corrupt: SHA-256 of {where} is {got}, catalog says {sha256}"
            )
        return data

    def glob(self, pattern_key: str) -> list[str]:
        """Full paths (for ``self.fs``) matching a glob relative to the root, sorted."""
        return sorted(self.fs.glob(self.full_path(pattern_key)))


def _local_underneath(fs) -> bool:
    from fsspec.implementations.dirfs import DirFileSystem
    from fsspec.implementations.local import LocalFileSystem

    while isinstance(fs, DirFileSystem):
        fs = fs.fs
    return isinstance(fs, LocalFileSystem)


def upload_whole(fs, source: str | bytes, dest: str) -> None:
    """Write ``source`` (a local file path, or bytes) at ``dest`` on ``fs`` so that no reader can
    see half of it: an object store's single PUT is atomic already; a file system behind fsspec
    (``dir://`` over local files) writes in place, so it writes a temporary name and renames."""
    def put(target):
        if isinstance(source, (bytes, bytearray)):
            fs.pipe_file(target, bytes(source))
        else:
            fs.put_file(source, target)

    if not _local_underneath(fs):
        put(dest)
        return
    tmp = f"{dest}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        put(tmp)
        fs.mv(tmp, dest)
    finally:
        if fs.exists(tmp):
            fs.rm_file(tmp)


def _is_local(fs) -> bool:
    from fsspec.implementations.local import LocalFileSystem

    return isinstance(fs, LocalFileSystem)


def _protocol(fs) -> str:
    p = fs.protocol
    return p[0] if isinstance(p, (tuple, list)) else p


def _unlink_quietly(path: str) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass
