"""Health: liveness and the database's schema revision (no token needed)."""

from __future__ import annotations

from fastapi import APIRouter

from hardware.gateway import client as paths
from hardware.gateway.deps import GatewayDep
from hardware.gateway.schemas import Health

router = APIRouter(tags=["meta"])


@router.get(paths.HEALTH, response_model=Health)
def healthz(gw: GatewayDep) -> Health:
    """Liveness and the schema revision the database is at."""
    return Health(ok=True, schema_revision=gw.revision)
