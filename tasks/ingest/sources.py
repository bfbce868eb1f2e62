"""Pull forecast files through fsspec into a local, SHA-256 content-addressed cache.

Why a cache of our own instead of fsspec's ``filecache::``: fsspec's caches key on the URL and
trust whatever bytes arrived; here an entry only appears after the download has been verified
(size against Content-Length, the expected SHA-256 when known, netCDF structure), so a truncated
or corrupted transfer can never be handed to the ingest stage, and identical content fetched
under two URLs is stored once.

Layout of ``cache_dir``::

    sha256/<hex>[.ext]   verified files, named by the SHA-256 of their bytes
    index.json           {url: {"sha256", "size", "path", ...}} (atomic writes, flock'ed)
    .fetch-*.part        temp downloads of a running fetch (removed on success and failure)

Supported URLs: plain paths, ``file://``, ``http(s)://`` (aiohttp via fsspec), ``s3://`` when
s3fs is installed (any fsspec protocol, really).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import struct
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path
from catalog.atomic import current_umask
from catalog.hashing import sha256_file
from catalog.ncio import NETCDF_LOCK

__all__ = ["SourceError", "fetch", "fetch_with_info", "netcdf_problem", "sha256_file"]

CHUNK_BYTES = 4 * 2**20
_NETCDF_SUFFIXES = (".nc", ".nc4", ".cdf", ".netcdf", ".h5", ".hdf5")


class SourceError(ValueError):
    """A forecast source could not be fetched or its bytes failed verification."""


class _Retryable(Exception):
    """A failure worth another attempt (truncation, hash mismatch, broken netCDF)."""

    def __init__(self, message: str, *, resumable: bool = False) -> None:
        super().__init__(message)
        self.resumable = resumable


# --- public API --------------------------------------------------------------------------

def fetch(url: str | os.PathLike, cache_dir: str | os.PathLike, *, sha256: str | None = None,
          retries: int = 3, backoff_s: float = 0.5, timeout_s: float = 60.0,
          refresh: bool = False) -> Path:
    """Return the local cached path of ``url``, downloading and verifying it if needed.

    See :func:`fetch_with_info` for the arguments; this drops the info dict.
    """
    return fetch_with_info(url, cache_dir, sha256=sha256, retries=retries, backoff_s=backoff_s,
                           timeout_s=timeout_s, refresh=refresh)[0]


def fetch_with_info(url: str | os.PathLike, cache_dir: str | os.PathLike, *,
                    sha256: str | None = None, retries: int = 3, backoff_s: float = 0.5,
                    timeout_s: float = 60.0, refresh: bool = False) -> tuple[Path, dict]:
    """Fetch ``url`` into the cache; return (path, info).

    info = {"url", "sha256", "size", "cached" (bool: served from the cache, no transfer),
    "attempts" (transfers tried, 0 on a cache hit), "resumed_bytes" (bytes kept across a
    resumed HTTP Range transfer)}.

    ``sha256``: expected hex digest; without it a ``<url>.sha256`` sidecar is used when the
    source has one. ``retries``: extra attempts after the first (connection errors, timeouts,
    truncation, hash mismatch, corrupt netCDF), waiting ``backoff_s * 2**k`` seconds before
    attempt k+1; local paths and ``file://`` URLs get no retries (the same bytes would be read
    again), and their error names the source, never the temp ``.part`` copy. ``timeout_s``: per-request timeout for network sources. ``refresh``: ignore
    the URL index (re-download; an identical result is still deduplicated).
    A cache hit is decided from the index (and the file still being there with its size), or,
    when ``sha256`` is given, from a stored file with that digest -- no request is made.
    Raises :class:`SourceError`: "not found" (404 / missing file, no retry) naming the URL, or,
    after the last attempt, a message naming the last cause.
    """
    if retries < 0:
        raise ValueError(f"retries must be >= 0, got {retries}")
    if backoff_s < 0 or timeout_s <= 0:
        raise ValueError(f"backoff_s must be >= 0 and timeout_s > 0, got {backoff_s}, {timeout_s}")
    url = _normalise_url(url)
    expected = _check_hex(sha256, "sha256") if sha256 is not None else None
    cache = Path(cache_dir)
    (cache / "sha256").mkdir(parents=True, exist_ok=True)
    ext = _extension(url)
    local_stamp = _local_stamp(url)

    hit = None if refresh else _lookup(cache, url, expected, local_stamp)
    if hit is not None:
        path, entry = hit
        return path, {"url": url, "sha256": entry["sha256"], "size": entry["size"],
                      "cached": True, "attempts": 0, "resumed_bytes": 0}

    if url.startswith("file://"):
        retries = 0  # a local file reads the same bytes every time: another attempt cannot help
    fs, fs_path = _filesystem(url, timeout_s)
    fd, tmp_name = tempfile.mkstemp(dir=cache, prefix=".fetch-", suffix=".part")
    os.close(fd)
    tmp = Path(tmp_name)
    last_cause = "no attempt made"
    resumed_total = 0
    sidecar_checked = expected is not None
    try:
        for attempt in range(retries + 1):
            if attempt:
                time.sleep(backoff_s * 2 ** (attempt - 1))
            try:
                if not sidecar_checked:
                    expected = _read_sidecar(fs, fs_path)
                    sidecar_checked = True
                resumed_total += _transfer(fs, fs_path, tmp, url)
                digest, size = _verify(tmp, url, expected, ext)
            except FileNotFoundError as exc:
                if not _really_missing(exc):  # fsspec's HTTP info() wraps connection errors
                    last_cause = f"{type(exc.__cause__).__name__}: {exc.__cause__}"
                    continue
                raise SourceError(f"forecast source not found: {url}") from None
            except _Retryable as exc:
                last_cause = str(exc)
                if not exc.resumable:
                    tmp.write_bytes(b"")
                continue
            except (OSError, TimeoutError, ConnectionError) as exc:
                last_cause = f"{type(exc).__name__}: {exc}"
                continue
            except Exception as exc:  # aiohttp / botocore errors are not OSErrors
                if not _is_transport_error(exc):
                    raise
                status = getattr(exc, "status", None)
                if status is not None and 400 <= int(status) < 500 and int(status) != 408:
                    raise SourceError(f"forecast source refused ({status}): {url}: {exc}") from None
                last_cause = f"{type(exc).__name__}: {exc}"
                continue
            final = cache / "sha256" / f"{digest}{ext}"
            os.chmod(tmp, 0o666 & ~current_umask())  # mkstemp makes 0600
            os.replace(tmp, final)
            _record(cache, url, {"sha256": digest, "size": size,
                                 "path": str(final.relative_to(cache)),
                                 "source_stamp": local_stamp,
                                 "fetched_utc": datetime.now(timezone.utc).isoformat()})
            return final, {"url": url, "sha256": digest, "size": size, "cached": False,
                           "attempts": attempt + 1, "resumed_bytes": resumed_total}
        if url.startswith("file://"):
            raise SourceError(f"forecast source {url} is unusable: "
                              f"{last_cause.removeprefix(url + ': ')}")
        raise SourceError(
            f"could not fetch {url} after {retries + 1} attempt(s); last cause: {last_cause}")
    finally:
        tmp.unlink(missing_ok=True)


def netcdf_problem(path: str | os.PathLike) -> str | None:
    """None if ``path`` is a readable, complete netCDF/HDF5 file, else what is wrong with it.

    HDF5 (netCDF-4) files are opened with netCDF4 and the last element of every variable read
    (truncated HDF5 fails there). netCDF classic files open and read *zeros* past the end of a
    truncated file, so their header is parsed (by hand: no library exposes variable offsets) and
    the size the header implies is compared with the file size.
    """
    import netCDF4

    path = Path(path)
    with open(path, "rb") as f:
        head = f.read(8)
    if head[:3] == b"CDF":
        try:
            need = _classic_required_size(path)
        except (ValueError, struct.error) as exc:
            return f"corrupt netCDF classic header ({exc})"
        have = path.stat().st_size
        if need is not None and have < need:
            return f"truncated netCDF: {have} bytes, the header describes {need}"
    elif head != b"\x89HDF\r\n\x1a\n":
        return "not a netCDF/HDF5 file (bad magic bytes)"
    try:
        with NETCDF_LOCK, netCDF4.Dataset(path) as nc:
            for var in _walk_variables(nc):
                if var.size:
                    var.set_auto_mask(False)
                    var[(-1,) * var.ndim] if var.ndim else var[...]
    except (OSError, RuntimeError, IndexError, ValueError) as exc:
        return f"unreadable netCDF ({exc})"
    return None


# --- cache index -----------------------------------------------------------------------

@contextlib.contextmanager
def _index_lock(cache: Path):
    with open(cache / "index.lock", "a+") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _load_index(cache: Path) -> dict:
    try:
        return json.loads((cache / "index.json").read_text())
    except FileNotFoundError:
        return {}
    except json.JSONDecodeError as exc:
        raise SourceError(f"cache index {cache / 'index.json'} is corrupt: {exc}") from None


def _record(cache: Path, url: str, entry: dict) -> None:
    with _index_lock(cache):
        index = _load_index(cache)
        index[url] = entry
        fd, tmp = tempfile.mkstemp(dir=cache, prefix=".index-", suffix=".json")
        try:
            with os.fdopen(fd, "w") as f:
                json.dump(index, f, indent=1, sort_keys=True)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, cache / "index.json")
        finally:
            Path(tmp).unlink(missing_ok=True)


def _lookup(cache: Path, url: str, expected: str | None, stamp):
    if expected is not None:
        for cand in (cache / "sha256").glob(f"{expected}*"):
            if cand.name.split(".")[0] == expected and not cand.name.endswith(".part"):
                entry = {"sha256": expected, "size": cand.stat().st_size}
                index_entry = _load_index(cache).get(url)
                if index_entry is None or index_entry.get("sha256") != expected:
                    _record(cache, url, {**entry, "path": str(cand.relative_to(cache)),
                                         "source_stamp": stamp,
                                         "fetched_utc": datetime.now(timezone.utc).isoformat()})
                return cand, entry
        return None
    entry = _load_index(cache).get(url)
    if not entry:
        return None
    path = cache / entry["path"]
    if not path.is_file() or path.stat().st_size != entry["size"]:
        return None
    if stamp is not None and entry.get("source_stamp") != list(stamp):
        return None  # a local source file changed since it was cached
    return path, entry


# --- transfer --------------------------------------------------------------------------

def _normalise_url(url) -> str:
    url = os.fspath(url)
    if not isinstance(url, str) or not url:
        raise ValueError(f"url must be a non-empty string or path, got {url!r}")
    if "://" not in url:
        return "file://" + str(Path(url).expanduser().resolve())
    return url


def _local_stamp(url: str):
    """(size, mtime_ns) of a local source: a cached copy is stale once the file changes."""
    if url.startswith("file://"):
        try:
            st = os.stat(url[len("file://"):])
        except FileNotFoundError:
            return None
        return [st.st_size, st.st_mtime_ns]
    return None


def _extension(url: str) -> str:
    name = url.split("?")[0].rstrip("/").rsplit("/", 1)[-1]
    suffix = Path(name).suffix.lower()
    return suffix if suffix and len(suffix) <= 8 and suffix[1:].isalnum() else ""


def _filesystem(url: str, timeout_s: float):
    import fsspec

    protocol = url.split("://", 1)[0]
    options = {}
    if protocol in ("http", "https"):
        import aiohttp

        options = {"client_kwargs": {"timeout": aiohttp.ClientTimeout(total=None,
                                                                    sock_connect=timeout_s,
                                                                    sock_read=timeout_s)},
                   "skip_instance_cache": True}
    try:
        fs, path = fsspec.core.url_to_fs(url, **options)
    except ImportError as exc:
        raise SourceError(f"no fsspec backend for {protocol}:// ({exc}); e.g. pip install s3fs "
                          f"for s3://") from None
    except ValueError as exc:
        raise SourceError(f"unsupported URL {url!r}: {exc}") from None
    return fs, path


def _read_sidecar(fs, path: str) -> str | None:
    """Expected digest from ``<url>.sha256`` ("<hex>" or sha256sum's "<hex>  name"), if any."""
    try:
        with fs.open(path + ".sha256", "rb") as f:
            text = f.read(4096).decode("ascii", "replace")
    except FileNotFoundError as exc:
        if not _really_missing(exc):
            raise
        return None
    words = text.split()
    if not words:
        return None
    try:
        return _check_hex(words[0], "sidecar " + path + ".sha256")
    except ValueError as exc:
        raise SourceError(str(exc)) from None


def _transfer(fs, path: str, tmp: Path, url: str) -> int:
    """Download into ``tmp``, resuming from its current size when the source can seek.

    HTTP: a fresh transfer is one streamed GET; a resumed one reads with Range requests and
    falls back to a fresh GET when the server turns Range down. Returns the number of bytes
    kept from an earlier attempt (0 = from scratch).
    """
    info = fs.info(path)
    size = info.get("size")
    have = tmp.stat().st_size
    if size is not None and have >= size:
        have = 0  # a complete-but-rejected body is never resumed
    is_http = getattr(fs, "protocol", None) in ("http", "https", ("http", "https"))
    if have:
        try:
            return _copy(fs, path, tmp, url, size, have,
                         {"block_size": CHUNK_BYTES, "cache_type": "none", "size": size}
                         if is_http else {})
        except ValueError as exc:  # Range not supported / stream not seekable
            if "range" not in str(exc).lower() and "seek" not in str(exc).lower():
                raise
    return _copy(fs, path, tmp, url, size, 0, {"block_size": 0, "size": size} if is_http else {})


def _copy(fs, path, tmp: Path, url: str, size, offset: int, open_kw: dict) -> int:
    with fs.open(path, "rb", **open_kw) as src:
        if offset:
            src.seek(offset)
        with open(tmp, "r+b" if offset else "wb") as out:
            out.seek(offset)
            out.truncate()
            try:
                while True:
                    want = CHUNK_BYTES if size is None else min(CHUNK_BYTES, size - out.tell())
                    if size is not None and want <= 0:
                        break
                    chunk = src.read(want)
                    if not chunk:
                        break
                    out.write(chunk)
            finally:
                out.flush()
                os.fsync(out.fileno())
            got = out.tell()
    if size is not None and got != size:
        raise _Retryable(f"truncated download of {url}: got {got} of {size} bytes "
                         f"(Content-Length)", resumable=got < size)
    return offset


def _verify(tmp: Path, url: str, expected: str | None, ext: str) -> tuple[str, int]:
    digest = sha256_file(tmp)
    size = tmp.stat().st_size
    if expected is not None and digest != expected:
        raise _Retryable(f"sha256 mismatch for {url}: expected {expected}, got {digest}")
    with open(tmp, "rb") as f:
        head = f.read(8)
    if ext in _NETCDF_SUFFIXES or head[:3] == b"CDF" or head == b"\x89HDF\r\n\x1a\n":
        problem = netcdf_problem(tmp)
        if problem is not None:  # name the source, not our temp download
            raise _Retryable(f"{url}: {problem.replace(str(tmp), url)}")
    return digest, size


def _really_missing(exc: FileNotFoundError) -> bool:
    """True for a genuine 404 / missing file; False when fsspec turned a connection failure
    into FileNotFoundError (HTTPFileSystem.info does that with ``raise ... from exc``)."""
    cause = exc.__cause__
    while cause is not None:
        status = getattr(cause, "status", None)
        if status is not None:
            return int(status) in (404, 410)
        if isinstance(cause, FileNotFoundError):
            return True
        if isinstance(cause, (OSError, TimeoutError)) or _is_transport_error(cause):
            return False
        cause = cause.__cause__
    return True


def _is_transport_error(exc: Exception) -> bool:
    """aiohttp / botocore / fsspec transport failures (not programming errors)."""
    mod = type(exc).__module__ or ""
    return mod.startswith(("aiohttp", "botocore", "aiobotocore", "fsspec", "asyncio"))


def _check_hex(value: str, what: str) -> str:
    v = str(value).strip().lower()
    if len(v) != 64 or any(c not in "0123456789abcdef" for c in v):
        raise ValueError(f"{what} must be a 64-digit hex SHA-256, got {value!r}")
    return v


# --- netCDF classic header -------------------------------------------------------------

_NC_TYPE_SIZE = {1: 1, 2: 1, 3: 2, 4: 4, 5: 4, 6: 8, 7: 1, 8: 2, 9: 4, 10: 8, 11: 8}


def _classic_required_size(path: Path) -> int | None:
    """Bytes a netCDF classic (CDF-1/2/5) file must have according to its header.

    None when the record count is indeterminate (streaming). Format: the netCDF classic
    format specification (Unidata), big-endian.
    """
    with open(path, "rb") as f:
        data = f.read(min(path.stat().st_size, 64 * 2**20))
    version = data[3]
    if version not in (1, 2, 5):
        raise ValueError(f"unknown classic version byte {version}")
    big = version == 5
    pos = 4

    def take(fmt):
        nonlocal pos
        val = struct.unpack_from(">" + fmt, data, pos)[0]
        pos += struct.calcsize(fmt)
        return val

    def count():
        return take("q" if big else "i")

    def name():
        nonlocal pos
        n = count()
        pos += (n + 3) // 4 * 4
        return n

    def attrs():
        nonlocal pos
        tag, n = take("i"), count()
        if tag not in (0, 0x0C):
            raise ValueError("bad attribute list tag")
        for _ in range(n):
            name()
            nc_type = take("i")
            k = count()
            pos += (k * _NC_TYPE_SIZE[nc_type] + 3) // 4 * 4

    numrecs = take("q" if big else "I")
    tag, ndims = take("i"), count()
    if tag not in (0, 0x0A):
        raise ValueError("bad dimension list tag")
    dim_len = []
    for _ in range(ndims):
        name()
        dim_len.append(count())
    attrs()
    tag, nvars = take("i"), count()
    if tag not in (0, 0x0B):
        raise ValueError("bad variable list tag")
    fixed_end, rec_vars = 0, []
    for _ in range(nvars):
        name()
        nd = count()
        dimids = [take("q" if big else "i") for _ in range(nd)]
        attrs()
        take("i")
        vsize = take("q" if big else "I")
        begin = take("q" if version in (2, 5) else "I")
        if dimids and dim_len[dimids[0]] == 0:
            rec_vars.append((begin, vsize))
        else:
            fixed_end = max(fixed_end, begin + vsize)
    if not rec_vars:
        return fixed_end - 3 if fixed_end else pos  # the last variable's padding may be absent
    if numrecs in (0xFFFFFFFF, -1):
        return None
    recsize = sum(v for _, v in rec_vars) if len(rec_vars) > 1 else rec_vars[0][1]
    rec_end = max(b + (numrecs - 1) * recsize + v for b, v in rec_vars) if numrecs else 0
    return max(fixed_end - 3, rec_end - 3, pos)


def _walk_variables(group):
    yield from group.variables.values()
    for sub in group.groups.values():
        yield from _walk_variables(sub)
