"""The drifters' tracks (operator): the positions of the accepted fixes of their uploaded log
chunks, chunk by chunk, for the fleet page.

The tracks come from the chunks, not from the status reports: a status report carries no
position (``StatusIn``), and the chunks' accepted lines are the fixes the gateway checked. A
client keeps a cursor (``after_id``) and asks only for the chunks after it; a chunk held
ahead of a gap is not listed until it is checked, and as it keeps the id it was stored under,
a client polling with a cursor past it reloads from ``after_id=0`` now and then (the page
does every few minutes) to pick it up.
"""

from __future__ import annotations

import json
from datetime import timedelta

from fastapi import APIRouter, Depends, Query
from sqlalchemy import select

from hardware import fixlog
from hardware.gateway import client as paths
from hardware.gateway.deps import ERRORS, GatewayDep, Principal, ReadSession, operator
from hardware.gateway.models import Chunk
from hardware.gateway.schemas import MAX_SEQ, DRIFTER, TrackChunk, TracksOut

router = APIRouter(tags=["operator"])


@router.get(paths.FLEET_TRACKS, response_model=TracksOut, responses=ERRORS)
def tracks(s: ReadSession, gw: GatewayDep, who: Principal = Depends(operator),
           after_id: int = Query(0, ge=0, le=MAX_SEQ, description="only chunks with a larger id"),
           hours: float = Query(24.0, gt=0, le=24 * 366, description="only chunks uploaded in the last HOURS hours"),
           every_s: float = Query(5.0, ge=0, le=86400, description="at most one fix per EVERY_S seconds of a chunk"),
           drifter: str | None = Query(None, pattern=DRIFTER, description="only this drifter's chunks"),
           limit: int = Query(200, ge=1, le=1000, description="chunks per answer")) -> TracksOut:
    """The positions of the checked chunks' accepted fixes, by chunk id (oldest first)."""
    q = (select(Chunk.id, Chunk.drifter, Chunk.accepted_body)
         .where(Chunk.id > after_id, Chunk.held.is_(False), Chunk.created >= gw.clock() - timedelta(hours=hours))
         .order_by(Chunk.id).limit(limit + 1))
    if drifter:
        q = q.where(Chunk.drifter == drifter)
    rows = s.execute(q).all()
    out = [TrackChunk(chunk_id=cid, drifter=name, points=track_points(bytes(body), every_s))
           for cid, name, body in rows[:limit]]
    return TracksOut(chunks=out, next_after_id=out[-1].chunk_id if out else after_id, more=len(rows) > limit)


def track_points(body: bytes, every_s: float) -> list[tuple[float, float, float]]:
    """(t Unix seconds, lat, lon degrees) of the fix-log lines in ``body`` (accepted lines, so
    valid) that have a position, keeping a fix only ``every_s`` seconds or more after the last
    kept one; the chunk's last positioned fix is always kept, so the track ends where the
    drifter's last position is."""
    pts: list[tuple[float, float, float]] = []
    last = None
    for raw in body.splitlines():
        rec = json.loads(raw)
        if rec.get("lat") is None or rec.get("lon") is None:
            continue
        p = (fixlog.parse_time(rec["t"]).timestamp(), float(rec["lat"]), float(rec["lon"]))
        if pts and p[0] - pts[-1][0] < every_s:
            last = p
            continue
        pts.append(p)
        last = None
    if last is not None:
        pts.append(last)
    return pts
