"""The drifter agent: fetches the policies the gateway names, installs only what verifies on
board, and forwards the controller's fix log to the gateway.

Runs on the drifter (plain Python: httpx, pydantic, tenacity, tuf, the policy-file decoder) as
``driftnav agent``, and in-process for many drifters in the simulator (one :class:`Agent` each).

Trust. The gateway is not trusted. A drifter enrolled with the fleet's TUF root
(``STATE/trusted/root.json``) installs the set the signed TUF metadata lists for its variant
(``hardware.signed_set``, python-tuf's ``ngclient``: root rotation, versions that only go up,
a short-lived timestamp, the snapshot pinning the targets, every download bounded by a signed
length), all of it or none. Without a root (the simulator) the gateway's unsigned manifest
only says what to fetch. Either way a file is installed only when its length and SHA-256 match
AND ``hardware.policy_file.decode`` accepts it with this drifter's trusted Ed25519 keys,
region, CRS, clock and version floor (the lowest version of the installed set, or any higher
floor seen before: an older file is a rollback), and, for a reach file (a policy cut to one
drifter's reach), only when its signed header names this drifter. What each attack gets: docs/fleet.md.

State directory (``--state DIR``), every write atomic (temp file, fsync, ``os.replace``, fsync
of the directory)::

    active              "a" or "b": the slot in use (switched last)
    slots/a, slots/b    <sha256>.dnp policy files + set.json (written after the files)
    seen.json           version floor and the newest manifest time seen
    downloads/          <sha256>.part: partial downloads, resumed with HTTP Range
    log/                the controller's fix logs, one file per boot (see LOG_NAME)
    outbox/             chunks cut from the logs (*.chunk) and quarantine records of the
                        lines no chunk can carry (*.quarantine), deleted after the gateway's ack
    quarantine/         those lines in full (*.lines) and the chunks the gateway refused: kept
    upload.json         how far each log file was cut (byte offsets) and each boot's next seq
    enrolment.json      the region id and CRS this drifter was enrolled for (first run)

A power cut at any point leaves the active slot complete and verified: the inactive slot is
written in full before the one-line pointer is replaced. Chunks and quarantine records tile the
append-only log in order, each written atomically, so a log cut again after a crash gives the
same keys and bytes, and the gateway's idempotent upload stores each once. No log content can
wedge the upload: a line that cannot be keyed goes to a quarantine record, and a chunk the
gateway refuses becomes one (with its key, so the gateway stops waiting for it).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import ipaddress
import json
import logging
import os
import random
import re
import ssl
import threading
from dataclasses import dataclass, field
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Callable

import httpx
from tenacity import Retrying, retry_if_exception_type, wait_random_exponential
from tuf.api import exceptions as tuf_exceptions

from hardware import signed_set
from hardware.gateway.client import GatewayBusy, GatewayClient, GatewayError
from hardware.gateway.schemas import QuarantineRecordIn, StatusIn
from hardware.policy_file import PolicyRejected, decode

log = logging.getLogger("driftnav.agent")

SLOTS = ("a", "b")
LOG_NAME = "{started:%Y%m%dT%H%M%SZ}-{boot}.jsonl"  # sorts in boot order; the controller writes these
CHUNK_LINES = 2000
CHUNK_BYTES = 1024 * 1024  # under the gateway's 2 MiB chunk cap
_CHUNK = re.compile(r"^(?P<log>.+)__(?P<start>\d{12})__(?P<end>\d{12})__(?P<boot>[0-9a-f]{32})__(?P<first>\d+)__(?P<last>\d+)\.chunk$")
_QREC = re.compile(r"^(?P<log>.+)__(?P<start>\d{12})__(?P<end>\d{12})__(?P<kind>lines|refused)\.quarantine$")
_BOOT = re.compile(r"[0-9a-f]{32}")
MAX_SEQ = 2**62
QUARANTINE_LINES = 1000  # lines listed per quarantine record (the rest counted): under the gateway's JSON cap
QUARANTINE_HEAD = 256    # characters of each quarantined line that travel
MAX_RETRY_AFTER_S = 3600.0  # a gateway's Retry-After is honoured up to this (a hostile one says 10**9)
MANIFEST_CLOCK_SKEW = timedelta(minutes=5)  # an unsigned manifest dated further ahead is not believed
CHUNK_REFUSALS = (409, 413, 422)  # the gateway refuses this chunk itself: a retry gets the same answer


def log_path(log_dir, boot: str, started: datetime) -> Path:
    """Where the controller writes the fix log of one boot (``started``: UTC boot time)."""
    return Path(log_dir) / LOG_NAME.format(started=started.astimezone(timezone.utc), boot=boot)


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


# ---- atomic files ----

_DURABLE = threading.local()


def _fsync(fd: int) -> None:
    if getattr(_DURABLE, "on", True):
        os.fsync(fd)


def fsync_dir(path) -> None:
    if not getattr(_DURABLE, "on", True):
        return
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path, data: bytes, *, sync_dir: bool = True) -> None:
    """Temp file in the same directory, fsync, ``os.replace``, fsync of the directory."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        _fsync(f.fileno())
    os.replace(tmp, path)
    if sync_dir:
        fsync_dir(path.parent)


def _read_json(path, default):
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        return default


# ---- configuration and results ----

@dataclass
class AgentConfig:
    """``trusted_keys``: Ed25519 public keys (PEM/raw bytes); ``region_id``/``crs``: what this
    drifter accepts (None = any: the simulator; ``driftnav agent`` always sets them from the
    enrolment, :func:`enrol`); ``poll_s``: seconds between polls when all is well;
    ``backoff_s``/``max_backoff_s``: the exponential backoff (with full jitter) after failures;
    ``chunk_lines``/``chunk_bytes``: the most lines and bytes per uploaded chunk."""

    gateway: str
    drifter: str
    token: str
    state_dir: Path
    trusted_keys: list
    region_id: str | None = None
    crs: str | None = None
    log_dir: Path | None = None
    chunk_lines: int = CHUNK_LINES
    chunk_bytes: int = CHUNK_BYTES
    poll_s: float = 60.0
    backoff_s: float = 2.0
    max_backoff_s: float = 600.0
    timeout_s: float = 30.0
    durable: bool = True  # fsync files and directories; False only for many simulated drifters on one disk
    ca: Path | None = None  # CA file (PEM) the gateway's TLS certificate must chain to; None = the system's
    insecure_http: bool = False  # allow http:// to a host other than loopback (a test bench, never the field)

    def __post_init__(self):
        self.state_dir = Path(self.state_dir)
        self.log_dir = Path(self.log_dir) if self.log_dir else self.state_dir / "log"


@dataclass
class SyncResult:
    status: str  # "installed" | "up_to_date" | "no_policies" | "rejected" | "stale_manifest"
    installed: list[str] = field(default_factory=list)  # sha256 of the active set
    rejected: dict[str, str] = field(default_factory=dict)  # sha256 -> reason


@dataclass
class UploadResult:
    chunks: int = 0
    lines: int = 0
    accepted: int = 0
    quarantined: int = 0
    on_board_quarantined: int = 0  # lines no chunk could carry, reported in quarantine records
    pending: int = 0


def _with_durability(method):
    @functools.wraps(method)
    def wrapper(self, *a, **kw):
        with self._durability():
            return method(self, *a, **kw)
    return wrapper


class Agent:
    """One drifter's link. ``on_step(name)`` is called at each install step (observability; the
    power-cut tests kill the process there). ``clock`` gives UTC now (the simulator's clock)."""

    def __init__(self, config: AgentConfig, *, transport: httpx.BaseTransport | None = None,
                 clock: Callable[[], datetime] = utcnow, on_step: Callable[[str], None] | None = None):
        check_gateway_url(config.gateway, config.insecure_http)
        self.cfg = config
        self.clock = clock
        self.on_step = on_step or (lambda name: None)
        self.state = config.state_dir
        for d in ("slots/a", "slots/b", "downloads", "outbox", "quarantine"):
            (self.state / d).mkdir(parents=True, exist_ok=True)
        config.log_dir.mkdir(parents=True, exist_ok=True)
        self.gateway = GatewayClient(config.gateway, config.token, transport=transport, timeout=config.timeout_s,
                                     verify=tls_context(str(config.ca) if config.ca else None))
        self._lock = threading.Lock()
        with self._durability():
            self.recover()

    def close(self) -> None:
        self.gateway.close()

    @contextlib.contextmanager
    def _durability(self):
        """fsync on or off for this thread while this agent works (``AgentConfig.durable``).
        Off is for the simulator's many drifters on one disk: a simulated power cut there is
        a killed process, which the page cache survives; a drifter always runs with it on."""
        prev = getattr(_DURABLE, "on", True)
        _DURABLE.on = self.cfg.durable
        try:
            yield
        finally:
            _DURABLE.on = prev

    # ---- installed set ----

    def active_slot(self) -> str | None:
        try:
            name = (self.state / "active").read_text().strip()
        except FileNotFoundError:
            return None
        return name if name in SLOTS else None

    def slot_set(self, slot: str) -> dict | None:
        """The set record of ``slot`` if it is complete (every listed file there, right hash)."""
        d = self.state / "slots" / slot
        rec = _read_json(d / "set.json", None)
        if rec is None:
            return None
        for f in rec["files"]:
            p = d / f"{f['sha256']}.dnp"
            if not p.is_file() or p.stat().st_size != f["size"] or _sha(p.read_bytes()) != f["sha256"]:
                return None
        return rec

    def installed(self) -> dict | None:
        """The active set's record (files with sha256, size, version, phase), or None."""
        slot = self.active_slot()
        return self.slot_set(slot) if slot else None

    def installed_files(self) -> list[Path]:
        slot = self.active_slot()
        rec = self.installed()
        if not rec:
            return []
        return [self.state / "slots" / slot / f"{f['sha256']}.dnp" for f in rec["files"]]

    def load_policies(self, now: datetime | None = None) -> list:
        """The active set decoded (``OnboardPolicy`` each) for the controller; files that no
        longer decode (expired by now) are left out."""
        out = []
        for p in self.installed_files():
            try:
                out.append(decode(p.read_bytes(), trusted_keys=self.cfg.trusted_keys, region_id=self.cfg.region_id,
                                  crs=self.cfg.crs, now=now or self.clock()))
            except PolicyRejected as exc:
                log.info("%s: installed %s no longer usable: %s", self.cfg.drifter, p.name, exc)
        return out

    def recover(self) -> None:
        """After a restart: drop temp files; if the active slot is not complete (it always is,
        by construction) fall back to the other one."""
        for d in (self.state, self.state / "slots" / "a", self.state / "slots" / "b", self.state / "outbox"):
            for tmp in d.glob(".*.tmp"):
                tmp.unlink()
        slot = self.active_slot()
        if slot is not None and self.slot_set(slot) is None:
            other = SLOTS[1 - SLOTS.index(slot)]
            if self.slot_set(other) is not None:
                log.warning("%s: active slot %s incomplete, back to %s", self.cfg.drifter, slot, other)
                write_atomic(self.state / "active", other.encode())

    def version_floor(self) -> int:
        seen = _read_json(self.state / "seen.json", {})
        rec = self.installed()
        floor = min((f["policy_version"] for f in rec["files"]), default=0) if rec else 0
        return max(floor, int(seen.get("floor", 0)))

    # ---- sync ----

    @_with_durability
    def sync_policies(self) -> SyncResult:
        """Learn the set this drifter must hold, then download, verify and install it if it
        differs from the installed one, all of it or none. Enrolled with a TUF root
        (``STATE/trusted/root.json``) the set is the signed targets metadata
        (``hardware.signed_set``); otherwise the gateway's unsigned manifest, each file then
        trusted for its own signature only. Network errors propagate (the caller backs off)."""
        seen = _read_json(self.state / "seen.json", {})
        if signed_set.enrolled(self.state):
            try:
                signed_set.refresh(self.state, self.gateway.http, self.gateway.metadata_base_url())
            except tuf_exceptions.DownloadHTTPError as exc:
                if exc.status_code == 404:  # nothing signed published yet
                    return SyncResult("no_policies", self._installed_shas())
                raise GatewayBusy(f"metadata download failed: {exc}") from exc
            except tuf_exceptions.DownloadLengthMismatchError as exc:
                return self._refused({"metadata": f"endless data: {exc}"})
            except tuf_exceptions.DownloadError as exc:  # the link, not the metadata
                raise GatewayBusy(f"metadata download failed: {exc}") from exc
            except tuf_exceptions.RepositoryError as exc:  # forged, rolled back, frozen or mixed
                return self._refused({"metadata": f"{type(exc).__name__}: {exc}"})
            signed = signed_set.signed_set(self.state, self.cfg.drifter, self.clock())
            wanted, set_id, name, generated = signed.files, signed.version, f"targets v{signed.version}", None
        else:
            man = self.gateway.manifest(self.cfg.drifter).model_dump(mode="json")
            generated = man.get("generated")
            if generated and _time(generated) > self.clock() + MANIFEST_CLOCK_SKEW:
                # unsigned: remembering it would make every honest manifest after it look old
                log.warning("%s: manifest dated %s is ahead of this drifter's clock: ignored", self.cfg.drifter,
                            generated)
                return SyncResult("stale_manifest", self._installed_shas())
            if seen.get("manifest") and generated and _time(generated) < _time(seen["manifest"]):
                log.warning("%s: manifest of %s is older than one seen (%s): ignored", self.cfg.drifter, generated,
                            seen["manifest"])
                return SyncResult("stale_manifest", self._installed_shas())
            wanted, set_id = {}, None
            for part in ("now", "next"):
                s = man.get(part)
                if s:
                    set_id = set_id or s["set_id"]
                    for f in s["files"]:
                        wanted.setdefault(f["sha256"], f)
            name = (man.get("now") or man.get("next") or {}).get("name", "")
        if not wanted:
            return SyncResult("no_policies", self._installed_shas())
        current = self.installed()
        if current and {f["sha256"] for f in current["files"]} == set(wanted):
            self._remember(seen, generated)
            return SyncResult("up_to_date", self._installed_shas())
        floor = self.version_floor()
        verified: dict[str, bytes] = {}
        rejected: dict[str, str] = {}
        for sha, f in wanted.items():
            data = self._fetch(sha, f["size"])
            reason = self._verify(data, f, floor)
            if reason:
                rejected[sha] = reason
            else:
                verified[sha] = data
        if rejected:
            for sha in rejected:
                (self.state / "downloads" / f"{sha}.part").unlink(missing_ok=True)
            self._remember(seen, generated)
            return self._refused(rejected)
        self.install(verified, wanted, set_id=set_id, name=name)
        self._remember(seen, generated)
        for sha in verified:
            (self.state / "downloads" / f"{sha}.part").unlink(missing_ok=True)
        self.report_status()
        return SyncResult("installed", self._installed_shas())

    def _refused(self, rejected: dict[str, str]) -> SyncResult:
        """Nothing installed; the shore learns why (the next sync reports again if this is lost)."""
        for what, reason in rejected.items():
            log.warning("%s: %s rejected: %s", self.cfg.drifter, what[:12], reason)
        try:
            self.report_status(rejected=rejected)
        except (httpx.TransportError, GatewayError, GatewayBusy) as exc:
            log.warning("%s: could not report the rejected policies: %s", self.cfg.drifter, exc)
        return SyncResult("rejected", self._installed_shas(), rejected)

    def _remember(self, seen: dict, generated: str | None) -> None:
        new = dict(seen, floor=self.version_floor())
        if generated:
            new["manifest"] = generated
        if new != seen:
            write_atomic(self.state / "seen.json", json.dumps(new).encode())

    def _installed_shas(self) -> list[str]:
        rec = self.installed()
        return [f["sha256"] for f in rec["files"]] if rec else []

    def _verify(self, data: bytes, f: dict, floor: int) -> str | None:
        """None if the file may be installed, else the reason (length, hash, or decode's)."""
        if len(data) != f["size"]:
            return f"length: {len(data)} bytes, manifest says {f['size']}"
        if _sha(data) != f["sha256"]:
            return "hash: content does not match its address"
        try:
            p = decode(data, trusted_keys=self.cfg.trusted_keys, region_id=self.cfg.region_id, crs=self.cfg.crs,
                       min_version=floor, now=self.clock())
        except PolicyRejected as exc:
            return exc.reason
        if p.policy_version != f["policy_version"]:
            return f"version: file says {p.policy_version}, manifest says {f['policy_version']}"
        owner = (p.header.get("reach") or {}).get("drifter")
        if owner is not None and owner != self.cfg.drifter:
            return f"reach: the file is drifter {owner}'s reach, not {self.cfg.drifter}'s"
        return None

    def _fetch(self, sha: str, size: int) -> bytes:
        """The blob's bytes, resuming ``downloads/<sha>.part`` with a Range request."""
        part = self.state / "downloads" / f"{sha}.part"
        slot = self.active_slot()
        have = self.state / "slots" / slot / f"{sha}.dnp" if slot else None
        if have is not None and have.is_file():
            return have.read_bytes()
        done = part.stat().st_size if part.exists() else 0
        if done > size:
            part.unlink()
            done = 0
        if done < size:
            with self.gateway.blob_stream(sha, done) as r:
                if done and r.status_code != 206:  # server ignored the range: start again
                    done = 0
                    part.unlink(missing_ok=True)
                with open(part, "ab") as out:
                    got = done
                    for piece in r.iter_bytes():  # as received: a dropped link keeps what came
                        got += len(piece)
                        if got > size:  # more than the listed length: endless data, stop here
                            out.write(piece[:len(piece) - (got - size)])
                            break
                        out.write(piece)
                        out.flush()
                    _fsync(out.fileno())
        return part.read_bytes()

    @_with_durability
    def install(self, files: dict[str, bytes], meta: dict[str, dict], *, set_id, name: str) -> None:
        """Write ``files`` into the inactive slot, then switch the ``active`` pointer."""
        slot = self.active_slot()
        target = SLOTS[1] if slot == SLOTS[0] else SLOTS[0]
        d = self.state / "slots" / target
        step = self.on_step
        (d / "set.json").unlink(missing_ok=True)  # the slot is incomplete from here on
        for p in d.glob("*.dnp"):
            p.unlink()
        fsync_dir(d)
        step("slot_cleared")
        for sha, data in files.items():
            tmp = d / f".{sha}.dnp.tmp"
            with open(tmp, "wb") as f:
                f.write(data)
                f.flush()
                step("file_written")
                _fsync(f.fileno())
            step("file_synced")
            os.replace(tmp, d / f"{sha}.dnp")
            step("file_renamed")
        rec = {"set_id": set_id, "name": name, "installed": self.clock().isoformat(),
               "files": [{k: meta[sha][k] for k in ("sha256", "size", "phase", "policy_id", "policy_version",
                                                    "valid_from", "valid_to", "expires")} for sha in files]}
        write_atomic(d / "set.json", json.dumps(rec, indent=1).encode(), sync_dir=False)
        step("set_written")
        fsync_dir(d)
        step("slot_synced")
        tmp = self.state / ".active.tmp"
        with open(tmp, "wb") as f:
            f.write(target.encode())
            f.flush()
            _fsync(f.fileno())
        step("pointer_written")
        os.replace(tmp, self.state / "active")
        step("switched")
        fsync_dir(self.state)
        step("done")
        log.info("%s: installed set %s (%d files) in slot %s", self.cfg.drifter, name, len(files), target)

    def report_status(self, battery: float | None = None, rejected: dict[str, str] | None = None) -> None:
        """Tell the gateway the installed policy ids, the files the last sync refused
        (sha256 -> reason; none clears the list) and the battery (volts)."""
        rec = self.installed()
        self.gateway.post_status(self.cfg.drifter, StatusIn(
            installed=[f["policy_id"] for f in rec["files"]] if rec else [],
            set_id=rec.get("set_id") if rec else None, battery=battery,
            rejected={sha: reason[:300] for sha, reason in list((rejected or {}).items())[:1000]}))

    # ---- store and forward ----

    def _cursors(self) -> tuple[dict[str, int], dict[str, int]]:
        """``(offsets, next_seq)``: how far each log file was cut (bytes) and the first seq of
        each boot's next chunk. Read from ``upload.json``; the outbox's names win where they
        are further on (a crash after writing chunks, before ``upload.json``)."""
        raw = _read_json(self.state / "upload.json", {})
        if "logs" in raw:
            offsets, next_seq = dict(raw["logs"]), dict(raw.get("next_seq", {}))
        else:  # a state folder written before seq cursors were kept
            offsets, next_seq = {k: int(v) for k, v in raw.items()}, {}
        for p in self.state.joinpath("outbox").iterdir():
            m = _CHUNK.match(p.name) or _QREC.match(p.name)
            if not m:
                continue
            offsets[m["log"]] = max(int(offsets.get(m["log"], 0)), int(m["end"]))
            if "boot" in m.groupdict():
                next_seq[m["boot"]] = max(int(next_seq.get(m["boot"], 0)), int(m["last"]) + 1)
        return offsets, next_seq

    def _save_cursors(self, offsets, next_seq) -> None:
        write_atomic(self.state / "upload.json",
                     json.dumps({"logs": offsets, "next_seq": next_seq}, sort_keys=True).encode())

    @_with_durability
    def cut_chunks(self) -> int:
        """Cut the complete, not yet cut lines of every log file into outbox chunks; returns the
        number of new chunks. Deterministic in the log's bytes: re-cutting after a crash gives
        the same chunk names and contents.

        Lines no chunk can carry go to a quarantine record in the outbox instead (uploaded like
        a chunk): not JSON, no valid ``boot``/``seq``, longer than a chunk may be, or a seq an
        earlier chunk of the boot already covered. So a chunk's key ``(boot, first_seq,
        last_seq)`` is contiguous with the boot's previous chunk and never used twice."""
        offsets, next_seq = self._cursors()
        before = (dict(offsets), dict(next_seq))
        outbox = self.state / "outbox"
        made = 0
        for path in sorted(self.cfg.log_dir.glob("*.jsonl")):
            offset = int(offsets.get(path.name, 0))
            size = path.stat().st_size
            if size <= offset:
                continue
            with open(path, "rb") as f:
                f.seek(offset)
                data = f.read(size - offset)
            complete = data[:data.rfind(b"\n") + 1]
            if not complete:
                continue
            chunk: list[bytes] = []
            bad: list[dict] = []
            bad_raw: list[bytes] = []
            state = {"boot": None, "last": -1, "start": offset, "bytes": 0}

            def close(end_off: int) -> None:  # the open chunk ends at end_off
                nonlocal made
                if chunk:
                    boot = state["boot"]
                    first = int(next_seq.get(boot, 0))
                    name = f"{path.name}__{state['start']:012d}__{end_off:012d}__{boot}__{first}__{state['last']}.chunk"
                    write_atomic(outbox / name, b"".join(chunk), sync_dir=False)
                    next_seq[boot] = state["last"] + 1
                    made += 1
                    chunk.clear()
                if bad:
                    self._write_quarantine(path.name, bad[0]["offset"], end_off, bad, raw=b"".join(bad_raw))
                    bad.clear()
                    bad_raw.clear()

            pos = 0
            while pos < len(complete):  # chunks and runs of bad lines tile the log, in order
                nl = complete.index(b"\n", pos) + 1
                line, at = complete[pos:nl], offset + pos
                reason, boot, seq = self._classify(line)
                if reason is None and seq < int(next_seq.get(boot, 0)):
                    reason = "seq_covered"  # a seq an earlier chunk of this boot already carried
                if reason is not None:
                    if chunk:
                        close(at)
                    bad.append(_bad_line(line, at, reason))
                    bad_raw.append(line)
                else:
                    if bad or (chunk and (boot != state["boot"] or len(chunk) >= self.cfg.chunk_lines
                                          or state["bytes"] + len(line) > self.cfg.chunk_bytes)):
                        close(at)
                    if not chunk:
                        state.update(boot=boot, last=-1, start=at, bytes=0)
                    state["last"] = max(state["last"], seq)
                    state["bytes"] += len(line)
                    chunk.append(line)
                pos = nl
            close(offset + len(complete))
            offsets[path.name] = offset + len(complete)
        if (offsets, next_seq) != before:
            fsync_dir(outbox)
            self._save_cursors(offsets, next_seq)
        return made

    def _classify(self, line: bytes) -> tuple[str | None, str | None, int]:
        """``(reason, boot, seq)``: reason None when the line can go in a chunk. Only what the
        chunk key needs is judged here; the gateway checks the rest of the fix-log contract."""
        if len(line) > self.cfg.chunk_bytes:
            return "oversize", None, -1
        try:
            rec = json.loads(line)
        except ValueError:
            return "unparseable", None, -1
        if not isinstance(rec, dict):
            return "not_a_record", None, -1
        b, s = rec.get("boot"), rec.get("seq")
        if not (isinstance(b, str) and _BOOT.fullmatch(b) and isinstance(s, int) and not isinstance(s, bool)
                and 0 <= s <= MAX_SEQ):
            return "no_key", None, -1
        return None, b, s

    def _write_quarantine(self, log_name: str, start: int, end: int, bad: list[dict], *, kind: str = "lines",
                          key: tuple | None = None, detail: str = "", raw: bytes | None = None) -> Path:
        """An outbox record of lines no chunk carries (``kind`` "lines"), or of a chunk the
        gateway refused ("refused", with its ``key`` = (boot, first_seq, last_seq))."""
        rec = {"log": log_name, "start": start, "end": end, "detail": detail[:2000],
               "lines": bad[:QUARANTINE_LINES], "omitted": max(0, len(bad) - QUARANTINE_LINES)}
        if key is not None:
            rec.update(boot=key[0], first_seq=key[1], last_seq=key[2])
        path = self.state / "outbox" / f"{log_name}__{start:012d}__{end:012d}__{kind}.quarantine"
        if raw is not None:  # the lines themselves stay on board, in full
            write_atomic(self.state / "quarantine" / f"{path.stem}.lines", raw, sync_dir=False)
        write_atomic(path, json.dumps(rec).encode(), sync_dir=False)
        log.warning("%s: %d line(s) of %s [%d, %d) quarantined on board (%s)", self.cfg.drifter, len(bad), log_name,
                    start, end, detail or ", ".join(sorted({b["reason"] for b in bad})))
        return path

    def pending_chunks(self) -> list[Path]:
        """Outbox chunks and quarantine records, oldest first (log file order = boot order,
        then byte offset)."""
        items = []
        for c in self.state.joinpath("outbox").iterdir():
            m = _CHUNK.match(c.name) or _QREC.match(c.name)
            if m:
                items.append(((m["log"], int(m["start"]), c.suffix), c))
        return [c for _, c in sorted(items)]

    @_with_durability
    def upload_logs(self) -> UploadResult:
        """Cut new chunks, upload the outbox oldest first, delete each item after its ack.

        A chunk the gateway refuses for itself (409, 413, 422: a retry cannot change the
        answer) moves to ``quarantine/`` and is reported in a quarantine record naming its key
        and the refusal, so the chunks after it go on; any other refusal (401/403: this
        drifter's token; 404, a proxy in the way; 429/5xx) stops the pass (raised: the loop
        backs off) and the outbox waits."""
        with self._lock:
            self.cut_chunks()
            res = UploadResult()
            for c in self.pending_chunks():
                if c.suffix == ".quarantine":
                    self._upload_quarantine(c, res)
                    continue
                m = _CHUNK.match(c.name)
                body = c.read_bytes()
                try:
                    receipt = self.gateway.put_chunk(self.cfg.drifter, m["boot"], int(m["first"]), int(m["last"]),
                                                     body)
                except GatewayError as exc:
                    if exc.status not in CHUNK_REFUSALS:
                        raise
                    bad, at = [], int(m["start"])
                    for line in chunk_lines(body):  # a chunk is contiguous bytes of its log
                        bad.append(_bad_line(line, at, f"refused_{exc.status}"))
                        at += len(line) + 1
                    q = self._write_quarantine(m["log"], int(m["start"]), int(m["end"]), bad, kind="refused",
                                               key=(m["boot"], int(m["first"]), int(m["last"])), detail=str(exc))
                    os.replace(c, self.state / "quarantine" / c.name)  # its bytes stay on board
                    self._upload_quarantine(q, res)
                    continue
                if receipt.sha256 != _sha(body):
                    raise GatewayError(f"gateway acknowledged chunk {c.name} with sha256 {receipt.sha256}, "
                                       f"not that of the bytes sent")
                c.unlink()
                res.chunks += 1
                res.lines += receipt.received
                res.accepted += receipt.accepted
                res.quarantined += receipt.quarantined
            fsync_dir(self.state / "outbox")
            self._prune_logs()
            res.pending = len(self.pending_chunks())
            return res

    def _upload_quarantine(self, path: Path, res: UploadResult) -> None:
        rec = QuarantineRecordIn.model_validate_json(path.read_bytes())
        kind = path.name.rsplit("__", 1)[1].split(".")[0]
        try:
            self.gateway.put_quarantine(self.cfg.drifter, rec, kind=kind)
        except GatewayError as exc:
            if exc.status not in CHUNK_REFUSALS:
                raise
            log.error("%s: gateway refused quarantine record %s (%s): dropped", self.cfg.drifter, path.name, exc)
        path.unlink()
        res.on_board_quarantined += len(rec.lines) + rec.omitted

    def _prune_logs(self) -> None:
        """Delete log files of earlier boots once every line was cut and acknowledged."""
        logs = sorted(self.cfg.log_dir.glob("*.jsonl"))
        offsets, next_seq = self._cursors()
        pending = {(_CHUNK.match(c.name) or _QREC.match(c.name))["log"] for c in self.pending_chunks()}
        changed = False
        for p in logs[:-1]:
            if p.name not in pending and int(offsets.get(p.name, 0)) >= p.stat().st_size:
                p.unlink()
                offsets.pop(p.name, None)
                changed = True
        if changed:
            self._save_cursors(offsets, next_seq)

    # ---- the loop ----

    def run_once(self) -> tuple[SyncResult, UploadResult]:
        """One poll: sync the policies, then upload the log, the upload even when the sync
        failed (a gateway that garbles manifests still gets the fixes); after both were tried
        the error with the longest Retry-After is raised, else the first."""
        errors = []
        sync = upload = None
        try:
            sync = self.sync_policies()
        except Exception as exc:  # noqa: BLE001  re-raised below, after the upload had its turn
            errors.append(exc)
        try:
            upload = self.upload_logs()
        except Exception as exc:  # noqa: BLE001
            errors.append(exc)
        if errors:  # the one that asks to wait longest (a 429's Retry-After), else the first
            raise max(errors, key=lambda e: getattr(e, "retry_after", None) or 0.0)
        return sync, upload

    def run_forever(self, stop: threading.Event | None = None, max_cycles: int | None = None) -> None:
        """Poll every ``poll_s`` (±20 % jitter). Any failure (link down, a refusal, an answer
        that does not parse) is logged and retried with exponential backoff and full jitter
        (tenacity's ``wait_random_exponential``, at most ``max_backoff_s``), or a gateway's
        Retry-After when longer (up to ``MAX_RETRY_AFTER_S``): the daemon never exits on what
        the gateway says."""
        stop = stop or threading.Event()
        cycles = 0
        while not stop.is_set() and (max_cycles is None or cycles < max_cycles):
            cycles += 1
            backoff = wait_random_exponential(multiplier=self.cfg.backoff_s, max=self.cfg.max_backoff_s)

            def wait(retry_state):
                exc = retry_state.outcome.exception()
                extra = getattr(exc, "retry_after", None) or 0.0
                return max(min(extra, MAX_RETRY_AFTER_S), backoff(retry_state))

            for attempt in Retrying(retry=retry_if_exception_type(Exception), wait=wait, reraise=True,
                                    sleep=lambda s: stop.wait(s),
                                    before_sleep=lambda rs: log.warning("%s: %s: %s, retry in %.1f s",
                                                                        self.cfg.drifter,
                                                                        type(rs.outcome.exception()).__name__,
                                                                        rs.outcome.exception(), rs.next_action.sleep)):
                with attempt:
                    if stop.is_set():
                        return
                    self.run_once()
            stop.wait(self.cfg.poll_s * random.uniform(0.8, 1.2))


def chunk_lines(body: bytes) -> list[bytes]:
    """The lines of a chunk or log region, without their newlines."""
    return [x for x in body.split(b"\n") if x]


def _bad_line(line: bytes, offset: int, reason: str) -> dict:
    """A quarantined line as the gateway's ``QuarantinedLineIn``: where it was, how long, its
    hash and its first bytes (a 3 MiB line is reported, not sent)."""
    raw = line.rstrip(b"\n")
    return {"offset": offset, "length": len(raw), "reason": reason, "sha256": _sha(raw),
            "head": raw[:QUARANTINE_HEAD].decode("utf-8", "replace")[:QUARANTINE_HEAD]}


def tls_context(ca: str | None = None) -> ssl.SSLContext:
    """The TLS context that verifies the gateway: against the CA file ``ca`` (PEM) only, or the
    system's CA bundle; hostname checked. One per CA per process (building one reads the
    bundle: ~0.1 s per client)."""
    return _tls_context(ca)


@functools.cache
def _tls_context(ca: str | None) -> ssl.SSLContext:
    if ca is not None and not Path(ca).is_file():
        raise ValueError(f"CA file {ca} does not exist (--ca)")
    return ssl.create_default_context(cafile=ca) if ca else ssl.create_default_context()


def check_gateway_url(url: str, insecure_http: bool = False) -> None:
    """Refuse a gateway URL that would send the token and the positions in clear: ``https://``
    always, ``http://`` only to a loopback address (the simulator, a proxy on board) or with
    ``insecure_http``."""
    u = httpx.URL(url)
    if u.scheme == "https":
        return
    if u.scheme != "http":
        raise ValueError(f"gateway URL {url}: use https://HOST[:PORT] (--gateway)")
    if insecure_http or _loopback(u.host):
        return
    raise ValueError(f"gateway URL {url} is plain http to a non-loopback host: use https:// (with --ca CA.pem "
                     f"for a private CA), or --insecure-http on a test bench")


def _loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _time(s: str) -> datetime:
    t = datetime.fromisoformat(s.replace("Z", "+00:00"))
    return t if t.tzinfo else t.replace(tzinfo=timezone.utc)


ENROLMENT = "enrolment.json"


def enrol(state_dir, region_id: str | None = None, crs: str | None = None) -> tuple[str, str | None]:
    """The region id and CRS (``EPSG:n``; None = any) this drifter accepts policies for. The
    first run records them in ``STATE/enrolment.json``; later runs read them from there, and a
    flag that disagrees is refused (ValueError, one line), as is a first run without
    ``region_id``: a drifter must never install a policy signed for another river."""
    path = Path(state_dir) / ENROLMENT
    rec = _read_json(path, None)
    if rec is None:
        if not region_id:
            raise ValueError(f"{state_dir} is not enrolled yet: pass --region ID (and --crs EPSG:n) on this "
                             f"drifter's first run")
        Path(state_dir).mkdir(parents=True, exist_ok=True)
        write_atomic(path, json.dumps({"region": region_id, "crs": crs}).encode())
        return region_id, crs
    for flag, key, given in (("--region", "region", region_id), ("--crs", "crs", crs)):
        if given is not None and given != rec.get(key):
            raise ValueError(f"{flag} {given} disagrees with this drifter's enrolment ({key} {rec.get(key)}, in "
                             f"{path}); drop the flag, or enrol again with a new state folder")
    return rec["region"], rec.get("crs")


def enrol_root(state_dir, root_file) -> None:
    """Trust the fleet's TUF root ``root_file`` (its ``1.root.json``): copied to
    ``STATE/trusted/root.json`` on enrolment; later the chain of rotations is followed on board
    (``STATE/tuf/``), and a different file offered again is refused (ValueError, one line)."""
    target = Path(state_dir) / signed_set.TRUSTED_ROOT
    data = Path(root_file).read_bytes()
    if target.exists():
        if target.read_bytes() != data:
            raise ValueError(f"--root {root_file} is not the root this drifter was enrolled with ({target}); "
                             f"drop the flag (rotations are followed on board)")
        return
    target.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(target, data)


def load_config(gateway: str, drifter: str, token_file, state_dir, *, pubkeys=(), region_id=None, crs=None,
                log_dir=None, poll_s: float = 60.0, ca=None, insecure_http: bool = False,
                root=None) -> AgentConfig:
    """The agent's configuration from the CLI's files: the token file (one line), the trusted
    public keys (PEM files; default ``STATE/trusted/*.pub``), the enrolment (:func:`enrol`) and
    the fleet's TUF root (:func:`enrol_root`): compulsory, given on the first run (``root``) or
    already in ``STATE/trusted/root.json``; refused in one line (ValueError) before anything is
    written otherwise."""
    check_gateway_url(gateway, insecure_http)  # before the enrolment is written
    if root is not None and not Path(root).is_file():
        raise ValueError(f"--root {root}: no such file (the fleet's 1.root.json, from deploy's TUF repository)")
    if root is None and not signed_set.enrolled(state_dir):
        # A field drifter takes its set only from signed metadata: without the root a hostile
        # gateway could mix, drop or freeze files (docs/fleet.md). The simulator, which builds
        # an AgentConfig itself, is the only agent on the unsigned manifest.
        raise ValueError(f"{state_dir} trusts no TUF root yet: pass --root 1.root.json (the fleet's root, in "
                         f"deploy's TUF repository next to the signing key) on this drifter's first run")
    region_id, crs = enrol(state_dir, region_id, crs)
    if root is not None:
        enrol_root(state_dir, root)
    token = Path(token_file).read_text().strip()
    if not token:
        raise ValueError(f"token file {token_file} is empty (write the token `driftnav fleet add` printed)")
    keys = [Path(p).read_bytes() for p in pubkeys] or [p.read_bytes() for p in sorted(Path(state_dir, "trusted").glob("*.pub"))]
    if not keys:
        raise ValueError(f"no trusted policy key: pass --pubkey signing.pub or put it in {Path(state_dir, 'trusted')}/")
    if ca is not None and not Path(ca).is_file():
        raise ValueError(f"CA file {ca} does not exist (--ca)")
    return AgentConfig(gateway=gateway, drifter=drifter, token=token, state_dir=Path(state_dir), trusted_keys=keys,
                       region_id=region_id, crs=crs, log_dir=log_dir, poll_s=poll_s, ca=Path(ca) if ca else None,
                       insecure_http=insecure_http)
