"""The drifter agent: fetches the policies the gateway names, installs only what verifies on
board, and forwards the controller's fix log to the gateway.

Runs on the drifter (plain Python: httpx, tenacity, the policy-file decoder) as
``driftnav agent``, and in-process for many drifters in the simulator (one :class:`Agent` each).

Trust. The gateway is not trusted: its manifest only says what to fetch. A file is installed
when its length and SHA-256 match the manifest AND ``hardware.policy_file.decode`` accepts it
with this drifter's trusted Ed25519 keys, region, CRS, clock and version floor (the lowest
version of the installed set, or any higher floor seen before: an older file is a rollback).
A replayed manifest older than one already seen is ignored (freeze); a frozen gateway can only
withhold new policies, and the installed ones expire by their own signed date. python-tuf was
considered: its metadata (versions, expiry, key thresholds, a trusted root with rotation) would
replace the version floor and the manifest watermark, at the cost of a second signing pipeline
(root/targets/snapshot/timestamp roles) and a dependency not installed here. With one signing
key per fleet the signed policy header already carries what TUF would sign (version, expiry,
hash of the arrays), so this module keeps to it; key rotation and thresholds are what TUF
would add.

State directory (``--state DIR``), every write atomic (temp file, fsync, ``os.replace``, fsync
of the directory)::

    active              "a" or "b": the slot in use (switched last)
    slots/a, slots/b    <sha256>.dnp policy files + set.json (written after the files)
    seen.json           version floor and the newest manifest time seen
    downloads/          <sha256>.part: partial downloads, resumed with HTTP Range
    log/                the controller's fix logs, one file per boot (see LOG_NAME)
    outbox/             chunks cut from the logs, deleted only after the gateway's ack
    upload.json         how far each log file has been cut into chunks (byte offsets)

A power cut at any point leaves the active slot complete and verified: the inactive slot is
written in full before the one-line pointer is replaced. Chunks are cut at fixed byte offsets
of the append-only log, so a chunk cut again after a crash has the same key and bytes, and the
gateway's idempotent upload stores it once.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import logging
import os
import random
import re
import threading
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import httpx

from hardware.gateway.client import GatewayBusy, GatewayClient, GatewayError
from hardware.gateway.schemas import StatusIn

log = logging.getLogger("driftnav.agent")

SLOTS = ("a", "b")
LOG_NAME = "{started:%Y%m%dT%H%M%SZ}-{boot}.jsonl"  # sorts in boot order; the controller writes these
CHUNK_LINES = 2000
CHUNK_BYTES = 1024 * 1024  # under the gateway's 2 MiB chunk cap
_CHUNK = re.compile(r"^(?P<log>.+)__(?P<start>\d{12})__(?P<end>\d{12})__(?P<boot>[0-9a-f]{32})__(?P<first>\d+)__(?P<last>\d+)\.chunk$")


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
    drifter accepts (None = any); ``poll_s``: seconds between polls when all is well;
    ``backoff_s``/``max_backoff_s``: the exponential backoff (with full jitter) after failures."""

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
    pending: int = 0


RETRYABLE = (httpx.TransportError, GatewayBusy)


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
        self.cfg = config
        self.clock = clock
        self.on_step = on_step or (lambda name: None)
        self.state = config.state_dir
        for d in ("slots/a", "slots/b", "downloads", "outbox"):
            (self.state / d).mkdir(parents=True, exist_ok=True)
        config.log_dir.mkdir(parents=True, exist_ok=True)
        self.gateway = GatewayClient(config.gateway, config.token, transport=transport, timeout=config.timeout_s,
                                     verify=_tls_context())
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
        from hardware.policy_file import PolicyRejected, decode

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
        """Fetch the manifest; download, verify and install the set it names if it differs from
        the installed one. Network errors propagate (the caller backs off and retries)."""
        man = self.gateway.manifest(self.cfg.drifter).model_dump(mode="json")
        seen = _read_json(self.state / "seen.json", {})
        generated = man.get("generated")
        if seen.get("manifest") and generated and _time(generated) < _time(seen["manifest"]):
            log.warning("%s: manifest of %s is older than one seen (%s): ignored", self.cfg.drifter, generated,
                        seen["manifest"])
            return SyncResult("stale_manifest", self._installed_shas())
        wanted: dict[str, dict] = {}
        set_id = None
        for part in ("now", "next"):
            s = man.get(part)
            if s:
                set_id = set_id or s["set_id"]
                for f in s["files"]:
                    wanted.setdefault(f["sha256"], f)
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
                log.warning("%s: policy %s rejected: %s", self.cfg.drifter, sha[:12], reason)
            else:
                verified[sha] = data
        if rejected:
            for sha in rejected:
                (self.state / "downloads" / f"{sha}.part").unlink(missing_ok=True)
            self._remember(seen, generated)
            return SyncResult("rejected", self._installed_shas(), rejected)
        self.install(verified, wanted, set_id=set_id, name=(man.get("now") or man.get("next"))["name"])
        self._remember(seen, generated)
        for sha in verified:
            (self.state / "downloads" / f"{sha}.part").unlink(missing_ok=True)
        self.report_status()
        return SyncResult("installed", self._installed_shas())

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
        from hardware.policy_file import PolicyRejected, decode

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
                    for piece in r.iter_bytes():  # as received: a dropped link keeps what came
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

    def report_status(self, battery: float | None = None) -> None:
        rec = self.installed()
        self.gateway.post_status(self.cfg.drifter, StatusIn(
            installed=[f["policy_id"] for f in rec["files"]] if rec else [],
            set_id=rec.get("set_id") if rec else None, battery=battery))

    # ---- store and forward ----

    @_with_durability
    def cut_chunks(self) -> int:
        """Cut the complete, not yet cut lines of every log file into outbox chunks; returns the
        number of new chunks. Deterministic in the log's bytes: re-cutting after a crash gives
        the same chunk names and contents."""
        cursors = _read_json(self.state / "upload.json", {})
        outbox = self.state / "outbox"
        ends: dict[str, int] = {}
        for c in outbox.glob("*.chunk"):
            m = _CHUNK.match(c.name)
            if m:
                ends[m["log"]] = max(ends.get(m["log"], 0), int(m["end"]))
        made = 0
        for path in sorted(self.cfg.log_dir.glob("*.jsonl")):
            offset = max(int(cursors.get(path.name, 0)), ends.get(path.name, 0))
            size = path.stat().st_size
            if size <= offset:
                continue
            with open(path, "rb") as f:
                f.seek(offset)
                data = f.read(size - offset)
            complete = data[:data.rfind(b"\n") + 1]
            pos = 0
            while pos < len(complete):
                lines, boot, seqs, end = self._take(complete, pos)
                start_off, end_off = offset + pos, offset + end
                if boot is None:  # no readable line at all: name it after the log's boot
                    m = re.search(r"([0-9a-f]{32})\.jsonl$", path.name)
                    boot = m.group(1) if m else "0" * 32
                    seqs = [0]
                name = (f"{path.name}__{start_off:012d}__{end_off:012d}__{boot}__{min(seqs)}__{max(seqs)}.chunk")
                write_atomic(outbox / name, complete[pos:end], sync_dir=False)
                made += 1
                pos = end
            if made:
                fsync_dir(outbox)
            cursors[path.name] = offset + len(complete)
        if made:
            write_atomic(self.state / "upload.json", json.dumps(cursors, sort_keys=True).encode())
        return made

    def _take(self, data: bytes, pos: int):
        """Lines from ``pos`` up to the chunk limits, stopping where the boot id changes."""
        boot, seqs, n, end = None, [], 0, pos
        while end < len(data) and n < self.cfg.chunk_lines:
            nl = data.index(b"\n", end) + 1
            if n and nl - pos > self.cfg.chunk_bytes:
                break
            try:
                rec = json.loads(data[end:nl])
                b, s = rec.get("boot"), rec.get("seq")
                ok = isinstance(b, str) and re.fullmatch(r"[0-9a-f]{32}", b) and isinstance(s, int) and s >= 0
            except (ValueError, AttributeError):
                ok = False
            if ok:
                if boot is not None and b != boot:
                    break
                boot = b
                seqs.append(s)
            end = nl
            n += 1
        return n, boot, seqs, end

    def pending_chunks(self) -> list[Path]:
        """Outbox chunks, oldest first (log file order = boot order, then byte offset)."""
        items = []
        for c in self.state.joinpath("outbox").glob("*.chunk"):
            m = _CHUNK.match(c.name)
            if m:
                items.append(((m["log"], int(m["start"])), c))
        return [c for _, c in sorted(items)]

    @_with_durability
    def upload_logs(self) -> UploadResult:
        """Cut new chunks, upload the outbox oldest first, delete each chunk after its ack."""
        with self._lock:
            self.cut_chunks()
            res = UploadResult()
            pending = self.pending_chunks()
            for c in pending:
                m = _CHUNK.match(c.name)
                body = c.read_bytes()
                receipt = self.gateway.put_chunk(self.cfg.drifter, m["boot"], int(m["first"]), int(m["last"]), body)
                if receipt.sha256 != _sha(body):
                    raise GatewayError(f"gateway acknowledged chunk {c.name} with sha256 {receipt.sha256}, "
                                       f"not that of the bytes sent")
                c.unlink()
                res.chunks += 1
                res.lines += receipt.received
                res.accepted += receipt.accepted
                res.quarantined += receipt.quarantined
            if res.chunks:
                fsync_dir(self.state / "outbox")
            self._prune_logs()
            res.pending = len(self.pending_chunks())
            return res

    def _prune_logs(self) -> None:
        """Delete log files of earlier boots once every line was cut and acknowledged."""
        logs = sorted(self.cfg.log_dir.glob("*.jsonl"))
        cursors = _read_json(self.state / "upload.json", {})
        pending = {(_CHUNK.match(c.name) or {"log": None})["log"] for c in self.state.joinpath("outbox").glob("*.chunk")}
        changed = False
        for p in logs[:-1]:
            if p.name not in pending and int(cursors.get(p.name, 0)) >= p.stat().st_size:
                p.unlink()
                cursors.pop(p.name, None)
                changed = True
        if changed:
            write_atomic(self.state / "upload.json", json.dumps(cursors, sort_keys=True).encode())

    # ---- the loop ----

    def run_once(self) -> tuple[SyncResult, UploadResult]:
        return self.sync_policies(), self.upload_logs()

    def run_forever(self, stop: threading.Event | None = None, max_cycles: int | None = None) -> None:
        """Poll every ``poll_s`` (±20 % jitter); after failures back off exponentially with
        full jitter (tenacity's ``wait_random_exponential``), honouring a gateway's Retry-After."""
        from tenacity import Retrying, retry_if_exception_type, wait_random_exponential

        stop = stop or threading.Event()
        cycles = 0
        while not stop.is_set() and (max_cycles is None or cycles < max_cycles):
            cycles += 1
            backoff = wait_random_exponential(multiplier=self.cfg.backoff_s, max=self.cfg.max_backoff_s)

            def wait(retry_state):
                exc = retry_state.outcome.exception()
                extra = getattr(exc, "retry_after", None) or 0.0
                return max(extra, backoff(retry_state))

            for attempt in Retrying(retry=retry_if_exception_type(RETRYABLE), wait=wait, reraise=True,
                                    sleep=lambda s: stop.wait(s),
                                    before_sleep=lambda rs: log.info("%s: link down (%s), retry in %.1f s",
                                                                     self.cfg.drifter, rs.outcome.exception(),
                                                                     rs.next_action.sleep)):
                with attempt:
                    if stop.is_set():
                        return
                    self.run_once()
            stop.wait(self.cfg.poll_s * random.uniform(0.8, 1.2))


@functools.cache
def _tls_context():
    """One TLS context per process (building one reads the CA bundle: ~0.1 s per client)."""
    import ssl

    return ssl.create_default_context()


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _time(s: str) -> datetime:
    t = datetime.fromisoformat(s.replace("Z", "+00:00"))
    return t if t.tzinfo else t.replace(tzinfo=timezone.utc)


def load_config(gateway: str, drifter: str, token_file, state_dir, *, pubkeys=(), region_id=None, crs=None,
                log_dir=None, poll_s: float = 60.0) -> AgentConfig:
    """The agent's configuration from the CLI's files: the token file (one line), the trusted
    public keys (PEM files; default ``STATE/trusted/*.pub``)."""
    token = Path(token_file).read_text().strip()
    if not token:
        raise ValueError(f"token file {token_file} is empty (write the token `driftnav fleet add` printed)")
    keys = [Path(p).read_bytes() for p in pubkeys] or [p.read_bytes() for p in sorted(Path(state_dir, "trusted").glob("*.pub"))]
    if not keys:
        raise ValueError(f"no trusted policy key: pass --pubkey signing.pub or put it in {Path(state_dir, 'trusted')}/")
    return AgentConfig(gateway=gateway, drifter=drifter, token=token, state_dir=Path(state_dir), trusted_keys=keys,
                       region_id=region_id, crs=crs, log_dir=log_dir, poll_s=poll_s)
