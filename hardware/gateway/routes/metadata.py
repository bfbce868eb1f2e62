"""The fleet's signed TUF metadata (``tasks.deploy.tuf_repo`` signs it, ``hardware.signed_set``
verifies it on board): stored and served as uploaded. The gateway cannot forge it; what it
serves only decides how fast a drifter learns of a new set."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException, Path, Request, Response
from sqlalchemy.exc import IntegrityError
from starlette.concurrency import run_in_threadpool

from hardware.gateway import client as paths
from hardware.gateway.deps import ERRORS, GatewayDep, Principal, operator, principal, read_body
from hardware.gateway.models import TufMetadata

router = APIRouter(tags=["metadata"])

NAME = r"^([1-9][0-9]{0,9}\.root|timestamp|snapshot|targets)\.json$"
MUTABLE = ("timestamp.json", "snapshot.json", "targets.json")  # replaced by each publication


def path_name():
    return Path(..., pattern=NAME, description="N.root.json, timestamp.json, snapshot.json or targets.json")


@router.put(paths.METADATA, status_code=204, openapi_extra={"requestBody": {"required": True, "content": {
    "application/json": {"schema": {"type": "object"}}}}},
            responses={**ERRORS, 409: {"description": "this root version was stored with other content"},
                       422: {"description": "empty body"}})
async def put_metadata(request: Request, gw: GatewayDep, name: str = path_name(),
                       who: Principal = Depends(operator)) -> Response:
    """Store one signed metadata file; a root version, once stored, never changes."""
    body = await read_body(request)
    if not body:
        raise HTTPException(422, detail=f"empty body for {name}")

    def store():
        with gw.write() as s, s.begin():
            row = s.get(TufMetadata, name)
            if row is None:
                s.add(TufMetadata(name=name, body=body, created=gw.clock()))
            elif bytes(row.body) != body:
                if name not in MUTABLE:
                    raise HTTPException(409, detail=f"{name} was stored with other content (a root version "
                                                    f"never changes: publish the next one)")
                row.body, row.created = body, gw.clock()
    try:
        await run_in_threadpool(store)
    except IntegrityError:  # the same name stored concurrently: the next upload settles it
        raise HTTPException(409, detail=f"{name} was being stored concurrently; upload again") from None
    return Response(status_code=204)


@router.get(paths.METADATA, responses={**ERRORS, 200: {"content": {"application/json": {}},
                                                          "description": "the metadata file as signed"},
                                          404: {"description": "no such file (a root version not yet published)"}})
def get_metadata(gw: GatewayDep, name: str = path_name(), who: Principal = Depends(principal)) -> Response:
    """One signed metadata file, as uploaded."""
    with gw.read() as s:
        row = s.get(TufMetadata, name)
        if row is None:
            raise HTTPException(404, detail=f"no {name}")
        data = bytes(row.body)
    return Response(data, media_type="application/json")
