"""The operator's side: the fleet's status, the log chunks for collect (list, accepted lines,
quarantined lines, mark collected), and the audit of refused requests."""

from __future__ import annotations

import hashlib
import json
from typing import Optional

from fastapi import APIRouter, Depends, HTTPException, Query, Response
from sqlalchemy import func, select, update

from hardware.gateway import client as paths
from hardware.gateway.deps import ERRORS, GatewayDep, Principal, ReadSession, operator, path_id
from hardware.gateway.models import AuthEvent, Chunk, DrifterQuarantine, DrifterStatus, Identity, QuarantinedLine
from hardware.gateway.schemas import (MAX_SEQ, AuthEventOut, ChunkInfo, CollectedIn, CollectedOut, FleetRow,
                                      QuarantineRecordIn, QuarantineRecordOut, QuarantineRow)

router = APIRouter(tags=["operator"])


@router.get(paths.FLEET, response_model=list[FleetRow], responses=ERRORS)
def fleet(s: ReadSession, who: Principal = Depends(operator)) -> list[FleetRow]:
    """Every drifter: last fix (time, position, mode), battery, installed policies, last contact."""
    ids = s.execute(select(Identity).where(Identity.role == "drifter").order_by(Identity.name)).scalars().all()
    on_board = dict(s.execute(select(DrifterQuarantine.drifter, func.sum(DrifterQuarantine.lines))
                              .group_by(DrifterQuarantine.drifter)).all())
    out = []
    for i in ids:
        st = s.get(DrifterStatus, i.name) or DrifterStatus(drifter=i.name)
        out.append(FleetRow(drifter=i.name, revoked=i.revoked is not None, last_contact=st.last_contact,
                            last_fix=st.last_fix_t, lat=st.lat, lon=st.lon, mode=st.mode, battery=st.battery,
                            installed=json.loads(st.installed or "[]"), set_id=st.set_id,
                            rejected=json.loads(st.rejected or "{}"), quarantined_on_board=on_board.get(i.name, 0)))
    return out


@router.get(paths.CHUNKS, response_model=list[ChunkInfo], responses=ERRORS)
def list_chunks(s: ReadSession, who: Principal = Depends(operator), collected: Optional[bool] = Query(None),
                after_id: int = Query(0, ge=0, le=MAX_SEQ), limit: int = Query(100, ge=1, le=1000)) -> list[ChunkInfo]:
    """Chunks by id; ``collected=false``: those checked that no collect has marked yet (a held
    chunk, waiting for the chunks before it, is not ready for collect)."""
    q = select(Chunk).where(Chunk.id > after_id).order_by(Chunk.id).limit(limit)
    if collected is not None:
        q = q.where(Chunk.collected.is_(None) & Chunk.held.is_(False) if not collected else Chunk.collected.is_not(None))
    rows = s.execute(q).scalars().all()
    return [ChunkInfo(**json.loads(c.response), created=c.created, collected=c.collected) for c in rows]


@router.get(paths.CHUNK_ACCEPTED,
            responses={**ERRORS, 200: {"content": {"application/x-ndjson": {}}, "description": "accepted lines"},
                       404: {"description": "no such chunk"}})
def chunk_lines(s: ReadSession, chunk_id: int = path_id(), who: Principal = Depends(operator)) -> Response:
    """The accepted lines of a chunk, as uploaded (JSON Lines); ETag = their SHA-256."""
    c = s.get(Chunk, chunk_id)
    if c is None:
        raise HTTPException(404, detail=f"no chunk {chunk_id}")
    data = bytes(c.accepted_body)
    return Response(data, media_type="application/x-ndjson",
                    headers={"ETag": f'"{hashlib.sha256(data).hexdigest()}"'})


@router.get(paths.CHUNK_QUARANTINE, response_model=list[QuarantineRow],
            responses={**ERRORS, 404: {"description": "no such chunk"}})
def chunk_quarantine(s: ReadSession, chunk_id: int = path_id(), who: Principal = Depends(operator)) -> list[QuarantineRow]:
    """The quarantined lines of a chunk with their reasons."""
    if s.get(Chunk, chunk_id) is None:
        raise HTTPException(404, detail=f"no chunk {chunk_id}")
    rows = s.execute(select(QuarantinedLine).where(QuarantinedLine.chunk_id == chunk_id)
                     .order_by(QuarantinedLine.line_no)).scalars().all()
    return [QuarantineRow(line_no=q.line_no, reason=q.reason, detail=q.detail,
                          line=bytes(q.line).decode("utf-8", "replace")) for q in rows]


@router.post(paths.CHUNKS_COLLECTED, response_model=CollectedOut, responses=ERRORS)
def mark_collected(body: CollectedIn, gw: GatewayDep, who: Principal = Depends(operator)) -> CollectedOut:
    """Mark chunks as collected (after collect has them in the catalog); repeating is harmless."""
    ids = sorted(set(body.ids))
    marked = 0
    with gw.write() as s, s.begin():
        for i in range(0, len(ids), 500):
            r = s.execute(update(Chunk).where(Chunk.id.in_(ids[i:i + 500]), Chunk.collected.is_(None),
                                        Chunk.held.is_(False))
                          .values(collected=gw.clock()))
            marked += r.rowcount
    return CollectedOut(marked=marked)


@router.get(paths.AUDIT, response_model=list[AuthEventOut], responses=ERRORS)
def audit(s: ReadSession, who: Principal = Depends(operator),
          limit: int = Query(100, ge=1, le=1000)) -> list[AuthEventOut]:
    """The latest refused requests (401/403)."""
    rows = s.execute(select(AuthEvent).order_by(AuthEvent.id.desc()).limit(limit)).scalars().all()
    return [AuthEventOut(t=e.t, status=e.status, method=e.method, path=e.path, identity=e.identity,
                         reason=e.reason) for e in rows]


@router.get(paths.QUARANTINE_LIST, response_model=list[QuarantineRecordOut], responses=ERRORS)
def quarantine_records(s: ReadSession, who: Principal = Depends(operator),
                       drifter: Optional[str] = Query(None, max_length=64),
                       after_id: int = Query(0, ge=0, le=MAX_SEQ),
                       limit: int = Query(100, ge=1, le=1000)) -> list[QuarantineRecordOut]:
    """The drifters' own quarantine records (lines no chunk carried), by id."""
    q = select(DrifterQuarantine).where(DrifterQuarantine.id > after_id).order_by(DrifterQuarantine.id).limit(limit)
    if drifter:
        q = q.where(DrifterQuarantine.drifter == drifter)
    return [QuarantineRecordOut(**QuarantineRecordIn.model_validate_json(r.record).model_dump(), id=r.id,
                                drifter=r.drifter, key=r.key, created=r.created) for r in s.execute(q).scalars()]
