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
import threading
from collections import OrderedDict
from datetime import timedelta

import numpy as np
from fastapi import APIRouter, Depends, Query, Request
from sqlalchemy import select

from hardware import fixlog
from hardware.gateway import client as paths
from hardware.gateway.deps import ERRORS, GatewayDep, Principal, ReadSession, operator
from hardware.gateway.models import Chunk
from hardware.gateway.schemas import MAX_SEQ, DRIFTER, TrackChunk, TracksOut

router = APIRouter(tags=["operator"])


@router.get(paths.FLEET_TRACKS, response_model=TracksOut, responses=ERRORS)
def tracks(request: Request, s: ReadSession, gw: GatewayDep, who: Principal = Depends(operator),
           after_id: int = Query(0, ge=0, le=MAX_SEQ, description="only chunks with a larger id"),
           hours: float = Query(24.0, gt=0, le=24 * 366, description="only chunks uploaded in the last HOURS hours"),
           every_s: float = Query(5.0, ge=0, le=86400, description="at most one fix per EVERY_S seconds of a chunk"),
           drifter: str | None = Query(None, pattern=DRIFTER, description="only this drifter's chunks"),
           limit: int = Query(200, ge=1, le=1000, description="chunks per answer")) -> TracksOut:
    """The positions of the checked chunks' accepted fixes, by chunk id (oldest first)."""
    q = (select(Chunk.id, Chunk.drifter)
         .where(Chunk.id > after_id, Chunk.held.is_(False), Chunk.created >= gw.clock() - timedelta(hours=hours))
         .order_by(Chunk.id).limit(limit + 1))
    if drifter:
        q = q.where(Chunk.drifter == drifter)
    rows = s.execute(q).all()
    cache: PointCache = request.app.state.track_cache
    points = {cid: cache.get((cid, every_s)) for cid, _ in rows[:limit]}
    missing = [cid for cid, pts in points.items() if pts is None]
    for i in range(0, len(missing), 500):
        for cid, body in s.execute(select(Chunk.id, Chunk.accepted_body).where(Chunk.id.in_(missing[i:i + 500]))):
            points[cid] = cache.put((cid, every_s), np.array(track_points(bytes(body), every_s), dtype=np.float64))
    out = [TrackChunk(chunk_id=cid, drifter=name, points=points[cid].tolist()) for cid, name in rows[:limit]]
    return TracksOut(chunks=out, next_after_id=out[-1].chunk_id if out else after_id, more=len(rows) > limit)


class PointCache:
    """The tracks of checked chunks (``(n, 3)`` float arrays: 24 bytes a point) by (chunk id,
    every_s), least recently used out first past ``max_points`` (1 M: 24 MB, a day of 20
    drifters at 1 Hz is 350 k points at every_s=5): a checked chunk's accepted lines never
    change, and parsing them (JSON, tens of microseconds a line) was nearly all of a full
    reload's time (benchmarks/fleet_page.py). One per app (``create_app``): chunk ids are
    those of its database."""

    def __init__(self, max_points: int = 1_000_000):
        self.max_points, self.points = max_points, 0
        self._d: OrderedDict[tuple[int, float], np.ndarray] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key):
        with self._lock:
            pts = self._d.get(key)
            if pts is not None:
                self._d.move_to_end(key)
            return pts

    def put(self, key, pts: np.ndarray) -> np.ndarray:
        with self._lock:
            if key not in self._d:
                self._d[key] = pts
                self.points += len(pts) + 1
                while self.points > self.max_points and len(self._d) > 1:
                    _, old = self._d.popitem(last=False)
                    self.points -= len(old) + 1
        return pts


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
