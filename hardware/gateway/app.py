"""The gateway's HTTP API (FastAPI): publish, manifest, content-addressed download with Range,
idempotent log-chunk upload, fleet status, and the operator's collect endpoints.

Who may do what: a drifter token reads its own manifest, the blobs its assignments name, and
writes its own chunks and status; the operator token publishes, collects and reads anything.
Everything else is 401 (no, unknown, malformed or revoked token) or 403 (a valid token asking
for another's data), each written to ``auth_events`` and the log (``hardware.gateway.deps``).
The routes, one module per resource, are in ``hardware.gateway.routes``; ``/fleet`` is the
operator's live fleet page (static, its data from the operator endpoints).
"""

from __future__ import annotations

import json
from contextlib import asynccontextmanager
from datetime import datetime
from typing import Callable

from fastapi import FastAPI
from starlette.concurrency import run_in_threadpool

from hardware.gateway import client as paths
from hardware.gateway import db
from hardware.gateway.deps import Gateway, Limits, Principal, utcnow
from hardware.gateway.limits import BodyCapMiddleware, RateLimiter
from hardware.gateway.routes import drifter, meta, metadata, operator, page, publish, regions, tracks

__all__ = ["Limits", "Principal", "create_app", "openapi_document"]


def create_app(db_url: str, *, limits: Limits = Limits(), clock: Callable[[], datetime] = utcnow) -> FastAPI:
    """The gateway on the database at ``db_url`` (SQLite path/URL or PostgreSQL URL). The schema
    is upgraded to Alembic's head when the app starts (lifespan), not when it is created, so
    the OpenAPI document can be produced without a database."""
    gw = Gateway(db_url=db_url, limits=limits, clock=clock, limiter=RateLimiter(limits.rate, limits.burst),
                 anon_limiter=RateLimiter(limits.anon_rate, limits.anon_burst))

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        gw.engine = db.make_engine(db_url)
        gw.revision = await run_in_threadpool(db.upgrade, gw.engine)
        gw.read, gw.write = db.sessions(gw.engine)
        yield
        gw.engine.dispose()

    app = FastAPI(title="driftnav gateway", version="1", lifespan=lifespan,
                  description="Policies to the drifters, fix logs back. Bearer tokens: "
                              "`driftnav fleet add DRIFTER` / `driftnav fleet add NAME --operator`.")
    app.state.gateway = gw
    app.state.track_cache = tracks.PointCache()
    app.add_middleware(BodyCapMiddleware, cap_for=lambda path: _cap_for(limits, path))
    for module in (meta, publish, metadata, drifter, operator, tracks, regions, page):
        app.include_router(module.router)
    return app


def _cap_for(limits: Limits, path: str) -> int:
    """The body cap of a request path: blobs, chunks, else JSON."""
    if path.startswith(paths.BLOB.split("{")[0]):
        return limits.blob_bytes
    if path.startswith(paths.MANIFEST.split("{")[0]) and "/chunks/" in path:
        return limits.chunk_bytes
    return limits.json_bytes


def openapi_document(app: FastAPI | None = None) -> str:
    """The OpenAPI document as checked in under docs/openapi.json (sorted keys, 2-space indent)."""
    app = app or create_app("sqlite:///:memory:")
    return json.dumps(app.openapi(), indent=2, sort_keys=True) + "\n"
