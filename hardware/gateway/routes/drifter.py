"""The drifter's side: its manifest (what to hold now and next), policy-file download with
Range, idempotent log-chunk upload, and its status report.

The manifest is not trusted by the drifter: it only says what to fetch. What a drifter installs
is decided on board (``hardware.agent``), so a replayed manifest, an older policy served again
or a compromised gateway cannot make it install a bad policy.
"""

from __future__ import annotations

import hashlib
import json
import logging
import re

from fastapi import APIRouter, Depends, HTTPException, Request, Response
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from starlette.concurrency import run_in_threadpool

from hardware.gateway import client as paths
from hardware.gateway.chunks import check_chunk, parse_chunk
from hardware.gateway.deps import (ERRORS, OCTETS, Gateway, GatewayDep, Principal, path_boot,
                                   path_drifter, path_seq, path_sha, principal, read_body, refuse, status_row)
from hardware.gateway.models import (Assignment, Blob, Boot, Chunk, DrifterQuarantine, PolicySet, PolicySetFile,
                                     QuarantinedLine)
from hardware.gateway.schemas import (ChunkReceipt, Manifest, ManifestFile, ManifestSet, QuarantineReceipt,
                                      QuarantineRecordIn, StatusIn)

log = logging.getLogger("driftnav.gateway")

router = APIRouter(tags=["drifter"])


def _variant(s, ps: PolicySet, drifter: str) -> str | None:
    a = s.get(Assignment, (ps.id, drifter))
    return a.variant if a is not None else ps.default_variant


def _manifest_set(s, ps: PolicySet, drifter: str) -> ManifestSet | None:
    """The set's files for ``drifter``: its reach files when the set has some for it, else its
    variant's whole files (never another drifter's reach files)."""
    variant = _variant(s, ps, drifter)
    if variant is None:
        return None
    q = select(PolicySetFile).where(PolicySetFile.set_id == ps.id, PolicySetFile.variant == variant)
    own = s.execute(select(func.count()).select_from(PolicySetFile)
                    .where(PolicySetFile.set_id == ps.id, PolicySetFile.drifter == drifter)).scalar_one()
    q = q.where(PolicySetFile.drifter == drifter) if own else q.where(PolicySetFile.drifter.is_(None))
    files = s.execute(q.order_by(PolicySetFile.valid_from, PolicySetFile.phase)).scalars().all()
    return ManifestSet(set_id=ps.id, name=ps.name, mission=ps.mission, variant=variant, valid_from=ps.valid_from,
                       valid_to=ps.valid_to,
                       files=[ManifestFile(sha256=f.sha256, size=f.size, phase=f.phase, policy_id=f.policy_id,
                                           policy_version=f.policy_version, valid_from=f.valid_from,
                                           valid_to=f.valid_to, expires=f.expires,
                                           url=paths.BLOB.format(sha256=f.sha256))
                              for f in files])


@router.get(paths.MANIFEST, response_model=Manifest, responses=ERRORS)
def manifest(request: Request, gw: GatewayDep, drifter: str = path_drifter(),
             who: Principal = Depends(principal)) -> Manifest:
    """The policy files this drifter must hold now and next (newest publication wins)."""
    if who.role == "drifter" and who.name != drifter:
        refuse(gw, request, 403, f"drifter {who.name} may not act for {drifter}", who.name)
    now = gw.clock()
    current = nxt = None
    with gw.read() as s:
        sets = s.execute(select(PolicySet).where(PolicySet.valid_to > now)
                         .order_by(PolicySet.valid_from, PolicySet.id.desc())).scalars().all()
        for ps in sets:
            if ps.valid_from <= now and (current is None or ps.id > current.set_id):
                current = _manifest_set(s, ps, drifter) or current
        for ps in sets:
            if ps.valid_from > now:
                nxt = _manifest_set(s, ps, drifter)
                if nxt is not None:
                    break
    return Manifest(drifter=drifter, generated=now, now=current, next=nxt)


def _may_read(s, sha256: str, drifter: str) -> bool:
    """A whole file of the drifter's variant in some set, or its own reach file."""
    rows = s.execute(select(PolicySetFile.variant, PolicySetFile.drifter, PolicySet)
                     .join(PolicySet, PolicySet.id == PolicySetFile.set_id)
                     .where(PolicySetFile.sha256 == sha256)).all()
    return any(_variant(s, ps, drifter) == variant and who in (None, drifter) for variant, who, ps in rows)


@router.get(paths.BLOB, responses={**ERRORS, 200: {"content": {"application/octet-stream": {}}, "description": "the file"},
                                   206: {"description": "the requested byte range"},
                                   404: {"description": "no such blob"},
                                   416: {"description": "range not satisfiable"}})
def get_blob(request: Request, gw: GatewayDep, sha256: str = path_sha(),
             who: Principal = Depends(principal)) -> Response:
    """A policy file by content hash; ``Range: bytes=START-[END]`` resumes a download (206)."""
    with gw.read() as s:
        size = s.execute(select(Blob.size).where(Blob.sha256 == sha256)).scalar_one_or_none()
        allowed = size is None or who.role == "operator" or _may_read(s, sha256, who.name)
    if not allowed:
        refuse(gw, request, 403, f"blob {sha256[:12]} is not assigned to drifter {who.name}", who.name)
    if size is None:
        raise HTTPException(404, detail=f"no blob {sha256}")
    with gw.read() as s:
        rng = parse_range(request.headers.get("range"), size)
        headers = {"Accept-Ranges": "bytes", "ETag": f'"{sha256}"'}
        if rng == "unsatisfiable":
            return Response(status_code=416, headers={**headers, "Content-Range": f"bytes */{size}"})
        if rng is None:
            data = s.execute(select(Blob.data).where(Blob.sha256 == sha256)).scalar_one()
            return Response(bytes(data), media_type="application/octet-stream", headers=headers)
        start, end = rng
        data = s.execute(select(func.substr(Blob.data, start + 1, end - start + 1))
                         .where(Blob.sha256 == sha256)).scalar_one()
    return Response(bytes(data), status_code=206, media_type="application/octet-stream",
                    headers={**headers, "Content-Range": f"bytes {start}-{end}/{size}"})


def parse_range(header: str | None, size: int):
    """One ``bytes=`` range -> (start, end) inclusive; None = whole file (no or multi-range
    header: RFC 9110 lets a server ignore those); "unsatisfiable" -> 416."""
    if not header:
        return None
    m = re.fullmatch(r"\s*bytes=(\d*)-(\d*)\s*", header)
    if not m or (not m.group(1) and not m.group(2)):
        return None
    if m.group(1):
        start = int(m.group(1))
        end = int(m.group(2)) if m.group(2) else size - 1
        if start >= size or end < start:
            return "unsatisfiable"
        return start, min(end, size - 1)
    suffix = int(m.group(2))
    if suffix == 0 or size == 0:
        return "unsatisfiable"
    return max(0, size - suffix), size - 1


@router.put(paths.CHUNK, response_model=ChunkReceipt, openapi_extra=OCTETS,
            responses={**ERRORS, 409: {"description": "this chunk key was already used with other content"},
                       413: {"description": "body over the chunk limit"},
                       422: {"description": "empty body, or last_seq < first_seq"}})
async def put_chunk(request: Request, response: Response, gw: GatewayDep, drifter: str = path_drifter(),
                    boot: str = path_boot(), first_seq: int = path_seq(), last_seq: int = path_seq(),
                    who: Principal = Depends(principal)) -> ChunkReceipt:
    """Upload log lines (JSON Lines, ``hardware.fixlog``) with seq first_seq..last_seq of one boot.
    Idempotent: the same key and bytes are stored once and answered the same (header
    ``X-Duplicate: 1`` on a repeat). Bad lines are quarantined with a reason, the others kept."""
    if who.name != drifter or who.role != "drifter":
        refuse(gw, request, 403, f"{who.role} {who.name} may not upload logs of {drifter}", who.name)
    if last_seq < first_seq:
        raise HTTPException(422, detail=f"last_seq {last_seq} < first_seq {first_seq}")
    body = await read_body(request)
    if not body.strip():
        raise HTTPException(422, detail="empty chunk body: a chunk carries at least one log line")
    receipt, duplicate = await run_in_threadpool(store_chunk, gw, drifter, boot, first_seq, last_seq, body)
    if duplicate:
        response.headers["X-Duplicate"] = "1"
    return receipt


def store_chunk(gw: Gateway, drifter, boot, first_seq, last_seq, body: bytes):
    """Store one chunk once: ``(receipt, duplicate)``. A chunk that starts beyond what the
    boot's earlier chunks covered is held (stored, not checked) until they arrive."""
    sha = hashlib.sha256(body).hexdigest()
    with gw.read() as s:  # a repeat is answered without the write lock
        old = _chunk_by_key(s, drifter, boot, first_seq, last_seq)
        if old is not None and old.body_sha256 == sha:
            return ChunkReceipt(**json.loads(old.response)), True
    lines = parse_chunk(body)  # the per-line half, outside the write lock
    for attempt in range(3):
        try:
            return _store_chunk_once(gw, drifter, boot, first_seq, last_seq, body, lines, sha)
        except IntegrityError:  # a concurrent upload of the same key or boot got in first
            if attempt == 2:
                raise
    raise AssertionError("unreachable")


def _chunk_by_key(s, drifter, boot, first_seq, last_seq):
    return s.execute(select(Chunk).where(Chunk.drifter == drifter, Chunk.boot == boot, Chunk.first_seq == first_seq,
                                         Chunk.last_seq == last_seq)).scalar_one_or_none()


def boot_row(s, drifter: str, boot: str) -> Boot:
    b = s.execute(select(Boot).where(Boot.drifter == drifter, Boot.boot == boot).with_for_update()).scalar_one_or_none()
    if b is None:
        b = Boot(drifter=drifter, boot=boot, started=None, max_seq=-1, last_t=None, covered=-1)
        s.add(b)
    return b


def _store_chunk_once(gw: Gateway, drifter, boot, first_seq, last_seq, body, lines, sha):
    with gw.write() as s, s.begin():
        old = _chunk_by_key(s, drifter, boot, first_seq, last_seq)
        if old is not None:
            if old.body_sha256 != sha:
                raise HTTPException(409, detail=f"chunk {boot}/{first_seq}-{last_seq} was stored with other "
                                                f"content (sha256 {old.body_sha256[:12]}, this {sha[:12]})")
            return ChunkReceipt(**json.loads(old.response)), True
        b = boot_row(s, drifter, boot)
        c = Chunk(drifter=drifter, boot=boot, first_seq=first_seq, last_seq=last_seq, body_sha256=sha,
                  received=len(lines), accepted=0, quarantined=0, accepted_body=b"", response="",
                  created=gw.clock(), collected=None, held=first_seq > b.covered + 1,
                  held_body=body if first_seq > b.covered + 1 else None)
        s.add(c)
        s.flush()
        if c.held:
            receipt = ChunkReceipt(chunk_id=c.id, drifter=drifter, boot=boot, first_seq=first_seq, last_seq=last_seq,
                                   sha256=sha, received=len(lines), accepted=0, quarantined=0, reasons={}, held=True)
            c.response = receipt.model_dump_json()
            log.info("chunk %s %s/%d-%d held: the boot is covered up to seq %d", drifter, boot, first_seq, last_seq,
                     b.covered)
        else:
            receipt = _check_into(gw, s, c, b, lines)
            release_held(gw, s, b)
        status_row(s, drifter).last_contact = gw.clock()
    return receipt, False


def _check_into(gw: Gateway, s, c: Chunk, b: Boot, lines) -> ChunkReceipt:
    """Check the chunk's lines against its boot's context, store the verdict, advance the boot."""
    res = check_chunk(lines, drifter=c.drifter, boot=c.boot, first_seq=c.first_seq, last_seq=c.last_seq,
                      now=gw.clock(), prev_max_seq=b.max_seq, prev_last_t=b.last_t, boot_started=b.started)
    b.max_seq, b.last_t, b.started = res.max_seq, res.last_t, res.started
    b.covered = max(b.covered, c.last_seq)
    c.received, c.accepted, c.quarantined = res.received, len(res.accepted_lines), len(res.quarantined)
    c.accepted_body = b"".join(line + b"\n" for line in res.accepted_lines)
    c.held, c.held_body = False, None
    receipt = ChunkReceipt(chunk_id=c.id, drifter=c.drifter, boot=c.boot, first_seq=c.first_seq, last_seq=c.last_seq,
                           sha256=c.body_sha256, received=res.received, accepted=len(res.accepted_lines),
                           quarantined=len(res.quarantined), reasons=res.reasons)
    c.response = receipt.model_dump_json()
    for q in res.quarantined:
        s.add(QuarantinedLine(chunk_id=c.id, line_no=q.line_no, reason=q.reason, detail=q.detail[:2000],
                              line=q.line[:65536]))
    if res.accepted_records:
        last = res.accepted_records[-1]
        st = status_row(s, c.drifter)
        t = res.last_t
        if st.last_fix_t is None or t >= st.last_fix_t:
            st.last_fix_t, st.lat, st.lon = t, last.get("lat"), last.get("lon")
            st.mode = last.get("mode")
            if last.get("battery") is not None:
                st.battery = last["battery"]
    if receipt.quarantined:
        log.info("chunk %s %s/%d-%d: %d of %d lines quarantined %s", c.drifter, c.boot, c.first_seq, c.last_seq,
                 receipt.quarantined, receipt.received, receipt.reasons)
    return receipt


def release_held(gw: Gateway, s, b: Boot) -> int:
    """Check the held chunks of boot ``b`` that the covered range now reaches, in seq order; a
    chunk the drifter gave up (a quarantine record with its key) covers its range too."""
    done = 0
    while True:
        c = s.execute(select(Chunk).where(Chunk.drifter == b.drifter, Chunk.boot == b.boot, Chunk.held.is_(True),
                                          Chunk.first_seq <= b.covered + 1)
                      .order_by(Chunk.first_seq).limit(1)).scalar_one_or_none()
        skip = s.execute(select(func.max(DrifterQuarantine.last_seq))
                         .where(DrifterQuarantine.drifter == b.drifter, DrifterQuarantine.boot == b.boot,
                                DrifterQuarantine.first_seq <= b.covered + 1,
                                DrifterQuarantine.last_seq > b.covered)).scalar_one_or_none()
        if skip is not None:
            b.covered = skip
            continue
        if c is None:
            return done
        _check_into(gw, s, c, b, parse_chunk(bytes(c.held_body or b"")))
        done += 1


@router.put(paths.QUARANTINE, response_model=QuarantineReceipt,
            responses={**ERRORS, 409: {"description": "this key was already used with another record"}})
def put_quarantine(request: Request, record: QuarantineRecordIn, gw: GatewayDep, drifter: str = path_drifter(),
                   key: str = path_sha(), who: Principal = Depends(principal)) -> QuarantineReceipt:
    """Log lines the drifter could not upload as fixes (unparseable, over the chunk limit, or a
    chunk this gateway refused), keyed by the log bytes they came from; stored once per key. A
    record naming a refused chunk's key lets the chunks after it be checked."""
    if who.name != drifter or who.role != "drifter":
        refuse(gw, request, 403, f"{who.role} {who.name} may not report for {drifter}", who.name)
    body = record.model_dump_json()
    sha = hashlib.sha256(body.encode()).hexdigest()
    n = len(record.lines) + record.omitted
    ranged = record.boot is not None and record.first_seq is not None and record.last_seq is not None
    if ranged and record.last_seq < record.first_seq:
        raise HTTPException(422, detail=f"last_seq {record.last_seq} < first_seq {record.first_seq}")
    with gw.write() as s, s.begin():
        old = s.execute(select(DrifterQuarantine).where(DrifterQuarantine.drifter == drifter,
                                                        DrifterQuarantine.key == key)).scalar_one_or_none()
        if old is not None:
            if old.body_sha256 != sha:
                raise HTTPException(409, detail=f"quarantine record {key[:12]} was stored with other content")
            return QuarantineReceipt(id=old.id, drifter=drifter, key=key, lines=old.lines)
        q = DrifterQuarantine(drifter=drifter, key=key, body_sha256=sha, lines=n, record=body, created=gw.clock(),
                              boot=record.boot if ranged else None, first_seq=record.first_seq if ranged else None,
                              last_seq=record.last_seq if ranged else None)
        s.add(q)
        s.flush()
        if ranged:
            b = boot_row(s, drifter, record.boot)
            s.flush()
            release_held(gw, s, b)
        status_row(s, drifter).last_contact = gw.clock()
    log.info("quarantine record from %s: %d lines of %s [%d, %d) %s", drifter, n, record.log, record.start,
             record.end, record.detail[:200])
    return QuarantineReceipt(id=q.id, drifter=drifter, key=key, lines=n)


@router.post(paths.STATUS, status_code=204, responses=ERRORS)
def post_status(request: Request, body: StatusIn, gw: GatewayDep, drifter: str = path_drifter(),
                who: Principal = Depends(principal)) -> Response:
    """The drifter reports its installed policy ids, the policy files its last sync refused
    (and why), and its battery."""
    if who.name != drifter or who.role != "drifter":
        refuse(gw, request, 403, f"{who.role} {who.name} may not report for {drifter}", who.name)
    with gw.write() as s, s.begin():
        st = status_row(s, drifter)
        st.installed, st.set_id, st.last_contact = json.dumps(body.installed), body.set_id, gw.clock()
        st.rejected = json.dumps(body.rejected) if body.rejected else None
        if body.battery is not None:
            st.battery = body.battery
    return Response(status_code=204)
