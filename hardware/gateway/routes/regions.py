"""The signed set's policy regions (operator): water, danger D and lanes L of every policy file
the fleet's signed targets list for a time (default: now), for the fleet page's map.

Which set: the TUF metadata the signing side uploaded (``targets.json``, the same set a drifter
installs through ``hardware.signed_set``). The gateway walks its stored root chain (each
``N+1.root.json`` signed by root N and by itself, python-tuf's ``verify_delegate``), checks
the targets' signature against the newest root, and verifies each listed policy file with
``hardware.policy_file.decode`` against the keys that root names for ``targets`` (deploy signs
the targets and the policy files with the same online key). Nothing here trusts a blob the
signed metadata does not list. A gateway without TUF metadata (the simulator's) has no signed
set: the answer says so in ``notes``.

The masks are computed once per (file, keys) and kept: a policy file never changes under its
hash, and the page asks again every minute.
"""

from __future__ import annotations

import threading
from datetime import datetime

import numpy as np
from fastapi import APIRouter, Depends, Query
from sqlalchemy import select
from tuf.api.exceptions import RepositoryError
from tuf.api.metadata import Metadata, Root, Targets

from hardware.gateway import client as paths
from hardware.gateway.deps import ERRORS, GatewayDep, Principal, ReadSession, aware, operator
from hardware.gateway.models import Blob, TufMetadata
from hardware.gateway.schemas import GridOut, RegionLayer, RegionsOut
from hardware.policy_attrs import utc
from hardware.policy_file import PolicyRejected, decode
from hardware.regions import controller_masks

router = APIRouter(tags=["operator"])

_CACHE: dict[tuple[str, tuple[bytes, ...]], dict] = {}
_CACHE_MAX = 128
_CACHE_LOCK = threading.Lock()


@router.get(paths.FLEET_REGIONS, response_model=RegionsOut, responses=ERRORS)
def regions(s: ReadSession, gw: GatewayDep, who: Principal = Depends(operator),
            at: datetime | None = Query(None, description="UTC time the policies serve (default: now)")) -> RegionsOut:
    """Water, danger and lanes of the signed set's policy files that serve at ``at`` (one of
    their windows holds it); a drifter's reach file only where no whole file covers it."""
    t = aware(at) if at is not None else gw.clock()
    notes: list[str] = []
    signed = signed_targets({r.name: bytes(r.body) for r in s.execute(select(TufMetadata)).scalars()}, notes)
    if signed is None:
        return RegionsOut(at=t, targets_version=None, layers=[], notes=notes)
    targets, keys = signed
    layers = []
    # a reach file (custom "drifter") is a cut of the whole file of its variant, phase and window:
    # drawn only where the set has no whole file for it (a tiled network's policy)
    whole = {(c.get("variant"), c.get("phase"), c.get("valid_from"), c.get("valid_to"))
             for c in ((tf.unrecognized_fields.get("custom") or {}) for tf in targets.targets.values())
             if not c.get("drifter")}
    for path, tf in sorted(targets.targets.items()):
        custom = tf.unrecognized_fields.get("custom") or {}
        try:
            serving = utc(custom["valid_from"]) <= t < utc(custom["valid_to"])
        except (KeyError, TypeError, ValueError):
            notes.append(f"{path[:12]}: the signed targets give no window")
            continue
        if not serving:
            continue
        if custom.get("drifter") and (custom.get("variant"), custom.get("phase"), custom.get("valid_from"),
                                      custom.get("valid_to")) in whole:
            continue
        sha = tf.hashes.get("sha256", "")
        cached = _CACHE.get((sha, keys))
        if cached is None:
            blob = s.execute(select(Blob.data).where(Blob.sha256 == sha)).scalar_one_or_none()
            if blob is None:
                notes.append(f"{custom.get('variant')}/{custom.get('phase')}: blob {sha[:12]} not on this gateway")
                continue
            try:
                cached = layer_masks(bytes(blob), keys, t)
            except PolicyRejected as exc:
                notes.append(f"{custom.get('variant')}/{custom.get('phase')}: {sha[:12]} refused ({exc})")
                continue
            with _CACHE_LOCK:
                if len(_CACHE) >= _CACHE_MAX:
                    _CACHE.clear()
                _CACHE[(sha, keys)] = cached
        elif utc(custom.get("expires", custom["valid_to"])) <= t:
            notes.append(f"{custom.get('variant')}/{custom.get('phase')}: {sha[:12]} expired")
            continue
        if any(a <= t < b for a, b in cached["windows"]):  # inside the envelope, and in one of its windows
            layers.append(RegionLayer(sha256=sha, **cached))
    return RegionsOut(at=t, targets_version=targets.version, layers=layers, notes=notes)


def signed_targets(files: dict[str, bytes], notes: list[str]) -> tuple[Targets, tuple[bytes, ...]] | None:
    """The targets metadata among the stored ``files`` (name -> bytes) verified against the
    stored root chain, and the raw Ed25519 keys (32 bytes each) the newest root names for
    ``targets``; None (with a note why) when there is no signed set or it does not verify."""
    roots = sorted((int(n.split(".")[0]), n) for n in files if n.endswith(".root.json"))
    if not roots or "targets.json" not in files:
        notes.append("no signed set on this gateway (deploy with a TUF repository uploads one)")
        return None
    try:
        trusted = Metadata[Root].from_bytes(files[roots[0][1]])
        for version, name in roots[1:]:
            new = Metadata[Root].from_bytes(files[name])
            trusted.signed.verify_delegate(Root.type, new.signed_bytes, new.signatures)
            new.signed.verify_delegate(Root.type, new.signed_bytes, new.signatures)
            if new.signed.version != version:
                raise RepositoryError(f"{name} says version {new.signed.version}")
            trusted = new
        targets = Metadata[Targets].from_bytes(files["targets.json"])
        trusted.signed.verify_delegate(Targets.type, targets.signed_bytes, targets.signatures)
    except (RepositoryError, ValueError, KeyError) as exc:
        notes.append(f"the stored signed set does not verify: {exc}")
        return None
    role = trusted.signed.roles[Targets.type]
    keys = tuple(sorted(bytes.fromhex(trusted.signed.keys[k].keyval["public"]) for k in role.keyids))
    return targets.signed, keys


def layer_masks(data: bytes, keys: tuple[bytes, ...], now: datetime) -> dict:
    """A verified policy file's description and its water, danger and lanes as row runs (the
    :class:`hardware.gateway.schemas.RegionLayer` fields but the hash); PolicyRejected when
    ``decode`` refuses it."""
    p = decode(data, trusted_keys=list(keys), now=now)
    reg = controller_masks(p.v_shore, p.v_center, p.path_water, v_shore_threshold_s=p.v_shore_threshold_s,
                           v_center_threshold_s=p.v_center_threshold_s)
    g = p.grid
    return dict(region_id=p.region_id, variant=p.path_variant, phase=p.tide_phase, policy_id=p.policy_id,
                policy_version=p.policy_version, windows=list(p.windows),
                grid=GridOut(epsg=p.epsg, x0=g.x0, y0=g.y0, dx=g.dx, dy=g.dy, nx=g.nx, ny=g.ny),
                water=row_runs(~p.avoid), danger=row_runs(reg.danger), lanes=row_runs(reg.target))


def row_runs(mask: np.ndarray) -> list[tuple[int, int, int]]:
    """The True cells of a ``[iy, ix]`` mask as runs (iy, ix_from, ix_to) with ix_to exclusive,
    row by row: a river's few runs per row instead of a cell each."""
    m = np.asarray(mask, dtype=bool)
    padded = np.zeros((m.shape[0], m.shape[1] + 2), dtype=np.int8)
    padded[:, 1:-1] = m
    d = np.diff(padded, axis=1)
    starts = np.argwhere(d == 1)
    ends = np.argwhere(d == -1)
    return [(int(iy), int(a), int(b)) for (iy, a), (_, b) in zip(starts, ends)]
