"""Connections to the catalog's DuckDB index: one read-write transaction per registration, one
read-only connection per query, each opened for one operation and closed at once.

Readers never create anything: a root without ``catalog.duckdb`` raises
:class:`CatalogNotFoundError` (a mistyped path must not look like an empty catalog). Only a
writer creates the root folder and the database.

Local roots use the file in place; DuckDB's own file lock keeps the writer and readers apart
(:func:`catalog.index.connect_with_retry`). Remote roots (``s3://…``): DuckDB cannot write a file
on an object store, so a writer takes the remote writer lock (:mod:`catalog.writer_lock`),
downloads the file to a private temporary copy, commits one transaction there and uploads it with
one PUT; readers keep a cached copy under ``$XDG_CACHE_HOME/driftnav/catalog/<hash of the URL>/``
and download again when the remote object changed (its fsspec ``ukey``).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from pathlib import Path

from . import index as ix
from .store import upload_whole
from .writer_lock import LockLostError, WriterLock, create_exclusive
from catalog.atomic import probe_writable

DB_NAME = "catalog.duckdb"
LOCK_NAME = DB_NAME + ".lock"


class CatalogNotFoundError(FileNotFoundError):
    """No catalog at this root (no ``catalog.duckdb``); raised by reads, never by writes."""


class CatalogNotWritableError(PermissionError):
    """The catalog root (or its database file) cannot be written."""


def not_found(root: str, store) -> CatalogNotFoundError:
    """The one-line error of a read on a missing catalog, with a hint when ``root/catalog`` is
    one (the workspace root was given instead of its catalog folder)."""
    hint = ""
    if store.is_local and os.path.exists(os.path.join(store.path, "catalog", DB_NAME)):
        hint = f"; did you mean {os.path.join(root, 'catalog')}?"
    return CatalogNotFoundError(
        f"no catalog at {root} ({DB_NAME} is missing there){hint} — pass the catalog folder with "
        "--catalog or DRIFTNAV_CATALOG (default ./driftnav-data/catalog); a run's first "
        "registration creates it")


@contextlib.contextmanager
def _connection(db_path: str, *, timeout: float, read_only: bool, store=None, views: bool = False):
    """One DuckDB connection to an index file, closed afterwards: read-only (with the Parquet
    table views over ``store`` when ``views``), or read-write inside one transaction with the
    schema in place. Both index kinds open their file through this."""
    con = ix.connect_with_retry(db_path, read_only=read_only, timeout=timeout)
    try:
        if read_only:
            if views:
                ix.create_table_views(con, store)
            yield con
        else:
            ix.create_schema(con)
            with ix.transaction(con):
                yield con
    finally:
        con.close()


class LocalIndex:
    """The index file of a local root, used in place."""

    def __init__(self, store, root: str, timeout: float):
        self.store, self.root, self.timeout = store, root, timeout
        self.db_path = os.path.join(store.path, DB_NAME)

    def exists(self) -> bool:
        return os.path.isfile(self.db_path)

    @contextlib.contextmanager
    def writer(self):
        """A read-write connection inside one transaction (creates root and schema if needed)."""
        os.makedirs(self.store.path, exist_ok=True)
        with _connection(self.db_path, timeout=self.timeout, read_only=False) as con:
            yield con

    @contextlib.contextmanager
    def reader(self, views: bool = False):
        if not self.exists():
            raise not_found(self.root, self.store)
        with _connection(self.db_path, timeout=self.timeout, read_only=True, store=self.store, views=views) as con:
            yield con

    def check_writable(self) -> None:
        """Create the root if needed and prove it writable with a probe file; the database
        file, when present, must be writable too. :class:`CatalogNotWritableError`."""
        try:
            probe_writable(self.store.path)
        except OSError as exc:
            raise CatalogNotWritableError(
                f"catalog root {self.root} is not writable ({exc.strerror or exc}) — pass a writable "
                "folder with --catalog or DRIFTNAV_CATALOG") from None
        if self.exists() and not os.access(self.db_path, os.W_OK):
            raise CatalogNotWritableError(
                f"catalog database {self.db_path} is read-only — make it writable or pass another "
                "catalog with --catalog or DRIFTNAV_CATALOG")


class RemoteIndex:
    """The index file of an object-store root, edited through a local copy (module docstring)."""

    def __init__(self, store, root: str, timeout: float):
        self.store, self.root, self.timeout = store, root, timeout
        self.remote = store.full_path(DB_NAME)
        key = hashlib.sha256(store.url(DB_NAME).encode()).hexdigest()[:16]
        cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "driftnav" / "catalog" / key
        self.cache_dir = str(cache)
        self.db_path = str(cache / DB_NAME)
        self._cached_ukey = None

    def exists(self) -> bool:
        self.store.fs.invalidate_cache(self.remote)  # listing caches (s3fs) may predate the first write
        return self.store.fs.exists(self.remote)

    def lock(self) -> WriterLock:
        return WriterLock(self.store.fs, self.store.full_path(LOCK_NAME), timeout=self.timeout,
                          label=self.root)

    @contextlib.contextmanager
    def writer(self):
        """Lock, download to a private copy, one transaction, upload with one PUT, unlock.

        The copy is private (not the shared cache file) so that a reader refreshing the cache
        in another process cannot swap the file under the writer."""
        fs = self.store.fs
        os.makedirs(self.cache_dir, exist_ok=True)
        with self.lock().held() as lock:
            fd, work = tempfile.mkstemp(dir=self.cache_dir, prefix=".writer-", suffix=".duckdb")
            os.close(fd)
            os.unlink(work)  # DuckDB creates it (an empty file is not a database)
            try:
                if fs.exists(self.remote):
                    fs.invalidate_cache(self.remote)
                    fs.get_file(self.remote, work)
                with _connection(work, timeout=self.timeout, read_only=False) as con:
                    yield con
                if not lock.still_held():
                    raise LockLostError(
                        f"catalog {self.root}: this writer held the lock past its TTL and another "
                        "writer took it; nothing was uploaded — register again")
                upload_whole(fs, work, self.remote)  # readers see the old or the new file
                fs.invalidate_cache(self.remote)
                self._cached_ukey = fs.ukey(self.remote)
                os.replace(work, self.db_path)  # the fresh upload doubles as the reader cache
            finally:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(work)
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(work + ".wal")

    @contextlib.contextmanager
    def reader(self, views: bool = False):
        self._refresh()
        with _connection(self.db_path, timeout=self.timeout, read_only=True, store=self.store, views=views) as con:
            yield con

    def _refresh(self) -> None:
        fs = self.store.fs
        fs.invalidate_cache(self.remote)
        if not fs.exists(self.remote):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.db_path)  # a stale cache of a catalog that no longer exists
            self._cached_ukey = None
            raise not_found(self.root, self.store)
        ukey = fs.ukey(self.remote)
        if ukey == self._cached_ukey and os.path.exists(self.db_path):
            return
        os.makedirs(self.cache_dir, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.cache_dir, prefix=".tmp-")
        os.close(fd)
        try:
            fs.get_file(self.remote, tmp)
            os.replace(tmp, self.db_path)
        finally:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        self._cached_ukey = ukey

    def check_writable(self) -> None:
        """Refuse early on a backend without an atomic create (no lock possible)."""
        fs = self.store.fs
        probe = self.store.full_path(f".write-probe-{os.getpid()}")
        try:
            create_exclusive(fs, probe, b"probe")
            fs.rm_file(probe)
        except PermissionError as exc:
            raise CatalogNotWritableError(f"catalog root {self.root} is not writable ({exc}) — pass a "
                                          "writable --catalog or DRIFTNAV_CATALOG") from None


def open_index(store, root: str, timeout: float) -> LocalIndex | RemoteIndex:
    return (LocalIndex if store.is_local else RemoteIndex)(store, root, timeout)
