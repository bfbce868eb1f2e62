"""What every route depends on: the gateway's settings and shared objects (:class:`Gateway`,
one per app, on ``app.state.gateway``), database sessions, and who is asking
(:func:`principal`, :func:`operator`), with each refusal written to ``auth_events`` and the log.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from datetime import datetime, timedelta, timezone
from typing import Annotated, Callable, Iterator, NoReturn

from fastapi import Depends, HTTPException, Path, Request
from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session, sessionmaker

from hardware.gateway import auth
from hardware.gateway.limits import RateLimiter
from hardware.gateway.models import AuthEvent, DrifterStatus, Identity
from hardware.gateway.schemas import BOOT, DRIFTER, MAX_SEQ, SHA256, MiB

log = logging.getLogger("driftnav.gateway")


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


@dataclass(frozen=True)
class Limits:
    """Body caps in bytes; the per-drifter rate limit (requests/s and burst); the per-address
    limit on requests without a valid token (``anon_rate``/``anon_burst``: a token guesser
    gets 429 and writes no more audit rows); how long refused requests stay in the audit
    (``audit_days``) and how many at most (``audit_rows``), checked at most every
    ``audit_prune_s`` seconds."""

    chunk_bytes: int = 2 * MiB
    blob_bytes: int = 64 * MiB
    json_bytes: int = 1 * MiB
    rate: float = 20.0
    burst: int = 60
    anon_rate: float = 1.0
    anon_burst: int = 30
    audit_days: float = 30.0
    audit_rows: int = 100_000
    audit_prune_s: float = 60.0


@dataclass(frozen=True)
class Principal:
    name: str
    role: str


@dataclass
class Gateway:
    """The app's settings and shared state: database URL, limits, clock (UTC now), the rate
    limiter, and the session factories (set when the app starts)."""

    db_url: str
    limits: Limits
    clock: Callable[[], datetime]
    limiter: RateLimiter
    anon_limiter: RateLimiter
    revision: str = ""
    engine: object = None
    read: sessionmaker | None = None
    write: sessionmaker | None = None
    contact_cache: dict[str, float] = field(default_factory=dict)
    audit_pruned: float = -1e9  # time.monotonic() of the last audit retention pass


def gateway(request: Request) -> Gateway:
    return request.app.state.gateway


GatewayDep = Annotated[Gateway, Depends(gateway)]


def read_session(gw: GatewayDep) -> Iterator[Session]:
    """A read-only session for the request (SQLite: never waits for the writer, WAL)."""
    with gw.read() as s:
        yield s


ReadSession = Annotated[Session, Depends(read_session)]


def refuse(gw: Gateway, request: Request, status: int, reason: str, identity: str | None = None) -> NoReturn:
    """Log and record the refusal, then raise it as the HTTP answer. A 401 counts against the
    client address's limit first: over it, the answer is 429 and nothing is written."""
    host = request.client.host if request.client else "?"
    if status == 401:
        wait = gw.anon_limiter.acquire(host)
        if wait > 0:
            raise HTTPException(429, detail="too many requests without a valid token from this address",
                                headers={"Retry-After": str(max(1, round(wait + 0.5)))})
    log.warning("refused %s %s %s: %s (identity %s, client %s)", status, request.method, request.url.path,
                reason, identity, request.client.host if request.client else "?")
    try:
        with gw.write() as s, s.begin():
            s.add(AuthEvent(t=gw.clock(), status=status, method=request.method, path=request.url.path[:512],
                            identity=identity, reason=reason[:128]))
        prune_audit(gw)
    except Exception:  # the audit row must never turn a 401 into a 500
        log.exception("could not record the refused request")
    headers = {"WWW-Authenticate": "Bearer"} if status == 401 else None
    raise HTTPException(status, detail=reason, headers=headers)


def prune_audit(gw: Gateway) -> int:
    """Retention of ``auth_events``: rows older than ``audit_days`` and all but the newest
    ``audit_rows`` go, at most once per ``audit_prune_s`` seconds; returns the rows deleted."""
    now = time.monotonic()
    if now - gw.audit_pruned < gw.limits.audit_prune_s:
        return 0
    gw.audit_pruned = now
    cutoff = gw.clock() - timedelta(days=gw.limits.audit_days)
    with gw.write() as s, s.begin():
        n = s.execute(delete(AuthEvent).where(AuthEvent.t < cutoff)).rowcount
        top = s.execute(select(func.max(AuthEvent.id))).scalar_one_or_none()
        if top is not None:
            n += s.execute(delete(AuthEvent).where(AuthEvent.id <= top - gw.limits.audit_rows)).rowcount
    if n:
        log.info("audit retention: %d refused-request rows deleted", n)
    return n


def principal(request: Request, gw: GatewayDep) -> Principal:
    """The bearer token's identity; 401 for none, a malformed, unknown or revoked one; 429 for
    a drifter over its rate limit."""
    header = request.headers.get("authorization", "")
    scheme, _, token = header.partition(" ")
    if scheme.lower() != "bearer" or not token:
        refuse(gw, request, 401, "no bearer token (Authorization: Bearer NAME.SECRET)")
    parts = auth.split_token(token)
    if parts is None:
        refuse(gw, request, 401, "malformed token")
    name, secret = parts
    with gw.read() as s:
        row = s.get(Identity, name)
    if row is None or not auth.secret_matches(secret, row.token_hash if row else "0" * 64):
        refuse(gw, request, 401, "unknown token", name)
    if row.revoked is not None:
        refuse(gw, request, 401, "revoked token", name)
    who = Principal(row.name, row.role)
    if who.role == "drifter":
        wait = gw.limiter.acquire(who.name)
        if wait > 0:
            log.info("rate limit: %s waits %.2f s", who.name, wait)
            raise HTTPException(429, detail=f"rate limit of drifter {who.name} exceeded",
                                headers={"Retry-After": str(max(1, round(wait + 0.5)))})
        _touch(gw, who.name)
    return who


def _touch(gw: Gateway, name: str) -> None:
    """Record the drifter's last contact, at most every 10 s (a write per request would queue
    every drifter's requests on SQLite's one writer)."""
    now = time.monotonic()
    if now - gw.contact_cache.get(name, -1e9) < 10.0:
        return
    gw.contact_cache[name] = now
    with gw.write() as s, s.begin():
        status_row(s, name).last_contact = gw.clock()


def operator(request: Request, gw: GatewayDep, who: Principal = Depends(principal)) -> Principal:
    if who.role != "operator":
        refuse(gw, request, 403, "operator token required", who.name)
    return who


def status_row(s: Session, drifter: str) -> DrifterStatus:
    st = s.get(DrifterStatus, drifter)
    if st is None:
        st = DrifterStatus(drifter=drifter)
        s.add(st)
    return st


def aware(t: datetime) -> datetime:
    return t.replace(tzinfo=timezone.utc) if t.tzinfo is None else t.astimezone(timezone.utc)


# ---- path parameters ----

def path_sha():
    return Path(..., pattern=SHA256, description="SHA-256 of the content, lowercase hex")


def path_drifter():
    return Path(..., pattern=DRIFTER, description="drifter id")


def path_boot():
    return Path(..., pattern=BOOT, description="boot id, 32 lowercase hex")


def path_seq():
    return Path(..., ge=0, le=MAX_SEQ)


def path_id():
    return Path(..., ge=1, le=MAX_SEQ)


ERRORS = {401: {"description": "missing, unknown or revoked token"},
          403: {"description": "a valid token asking for another's data"},
          429: {"description": "rate limit exceeded: this drifter's, or this address's requests without a valid "
                                "token (Retry-After says when)"}}
OCTETS = {"requestBody": {"required": True, "content": {
    "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}}}


async def read_body(request: Request) -> bytes:
    """The body, read as it streams (the cap middleware stops it at the limit)."""
    parts = bytearray()
    async for piece in request.stream():
        parts += piece
    return bytes(parts)
