"""Publishing (operator): policy files as content-addressed blobs, and policy sets (a time
window, the files of each path variant, the mission's drifter -> variant assignment, and the
reach files of single drifters: a file with ``drifter`` set is that drifter's alone, sent to it
instead of its variant's whole files)."""

from __future__ import annotations

import hashlib
import re

from fastapi import APIRouter, Depends, HTTPException, Query, Request
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from starlette.concurrency import run_in_threadpool

from hardware.gateway import client as paths
from hardware.gateway.deps import (ERRORS, OCTETS, GatewayDep, Principal, ReadSession, aware, operator, path_sha,
                                   read_body)
from hardware.gateway.models import Assignment, Blob, PolicySet, PolicySetFile
from hardware.gateway.schemas import DRIFTER, BlobOut, PolicySetIn, PolicySetOut

router = APIRouter(tags=["publish"])


@router.put(paths.BLOB, response_model=BlobOut, openapi_extra=OCTETS,
            responses={**ERRORS, 413: {"description": "body over the blob limit"},
                       422: {"description": "body does not hash to the address"}})
async def put_blob(request: Request, gw: GatewayDep, sha256: str = path_sha(),
                   who: Principal = Depends(operator)) -> BlobOut:
    """Store a policy file (opaque bytes) under its SHA-256; storing it again is a no-op."""
    body = await read_body(request)
    if not body:
        raise HTTPException(422, detail="empty blob: a policy file is never empty")
    actual = hashlib.sha256(body).hexdigest()
    if actual != sha256:
        raise HTTPException(422, detail=f"body hashes to {actual}, not to the address {sha256}")

    def store() -> bool:
        with gw.write() as s, s.begin():
            if s.get(Blob, sha256) is not None:
                return False
            s.add(Blob(sha256=sha256, size=len(body), data=body, created=gw.clock()))
            return True
    try:
        created = await run_in_threadpool(store)
    except IntegrityError:  # stored concurrently by another request: same bytes
        created = False
    return BlobOut(sha256=sha256, size=len(body), created=created)


@router.post(paths.POLICY_SETS, response_model=PolicySetOut, status_code=201,
             responses={**ERRORS, 422: {"description": "unknown blob, wrong size or bad assignment"}})
def publish(body: PolicySetIn, gw: GatewayDep, who: Principal = Depends(operator)) -> PolicySetOut:
    """Publish a policy set for a time window and the mission's drifter -> variant assignment."""
    vf, vt = aware(body.valid_from), aware(body.valid_to)
    if vt <= vf:
        raise HTTPException(422, detail=f"valid_to {vt.isoformat()} is not after valid_from {vf.isoformat()}")
    variants = {f.variant for f in body.files}
    wanted = set(body.assignment.values()) | ({body.default_variant} if body.default_variant else set())
    missing = sorted(wanted - variants)
    if missing:
        raise HTTPException(422, detail=f"assignment names variant(s) {missing} with no file; files have {sorted(variants)}")
    bad_ids = [d for d in body.assignment if not re.match(DRIFTER, d)]
    if bad_ids:
        raise HTTPException(422, detail=f"assignment: invalid drifter id(s) {bad_ids[:5]}")
    for f in body.files:  # a reach file is for a drifter the set assigns, of that drifter's variant
        if f.drifter is not None and body.assignment.get(f.drifter) != f.variant:
            raise HTTPException(422, detail=f"file {f.variant}/{f.phase}: reach file of drifter {f.drifter}, whom "
                                            f"the assignment gives {body.assignment.get(f.drifter)!r}")
    with gw.write() as s, s.begin():
        for f in body.files:
            blob = s.execute(select(Blob.size).where(Blob.sha256 == f.sha256)).scalar_one_or_none()
            if blob is None:
                raise HTTPException(422, detail=f"file {f.variant}/{f.phase}: blob {f.sha256} not uploaded "
                                                f"(PUT {paths.BLOB.format(sha256=f.sha256)} first)")
            if blob != f.size:
                raise HTTPException(422, detail=f"file {f.variant}/{f.phase}: size {f.size} but blob has {blob} bytes")
        ps = PolicySet(name=body.name, mission=body.mission, valid_from=vf, valid_to=vt,
                       default_variant=body.default_variant, created=gw.clock(), published_by=who.name)
        s.add(ps)
        s.flush()
        for f in body.files:
            s.add(PolicySetFile(set_id=ps.id, variant=f.variant, phase=f.phase, sha256=f.sha256, size=f.size,
                                policy_id=f.policy_id, policy_version=f.policy_version,
                                valid_from=aware(f.valid_from), valid_to=aware(f.valid_to),
                                expires=aware(f.expires), drifter=f.drifter))
        for d, v in body.assignment.items():
            s.add(Assignment(set_id=ps.id, drifter=d, variant=v))
    reaches: dict[str, int] = {}
    for f in body.files:
        if f.drifter is not None:
            reaches[f.drifter] = reaches.get(f.drifter, 0) + 1
    return PolicySetOut(id=ps.id, name=ps.name, mission=ps.mission, valid_from=vf, valid_to=vt,
                        default_variant=ps.default_variant, files=len(body.files),
                        drifters=len(body.assignment), created=ps.created, reaches=dict(sorted(reaches.items())))


@router.get(paths.POLICY_SETS, response_model=list[PolicySetOut], responses=ERRORS)
def list_sets(s: ReadSession, who: Principal = Depends(operator),
              limit: int = Query(100, ge=1, le=1000)) -> list[PolicySetOut]:
    """The published policy sets, newest first; ``reaches``: drifter -> its reach files."""
    sets = s.execute(select(PolicySet).order_by(PolicySet.id.desc()).limit(limit)).scalars().all()
    out = []
    for ps in sets:
        nf = s.execute(select(func.count()).select_from(PolicySetFile).where(PolicySetFile.set_id == ps.id)).scalar_one()
        nd = s.execute(select(func.count()).select_from(Assignment).where(Assignment.set_id == ps.id)).scalar_one()
        reaches = dict(s.execute(select(PolicySetFile.drifter, func.count())
                                 .where(PolicySetFile.set_id == ps.id, PolicySetFile.drifter.is_not(None))
                                 .group_by(PolicySetFile.drifter).order_by(PolicySetFile.drifter)).all())
        out.append(PolicySetOut(id=ps.id, name=ps.name, mission=ps.mission, valid_from=ps.valid_from,
                                valid_to=ps.valid_to, default_variant=ps.default_variant, files=nf,
                                drifters=nd, created=ps.created, reaches=reaches))
    return out
