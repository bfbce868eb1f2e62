"""Deploy: pack the day's policies into signed policy files and publish them, with a mission's
assignment of drifters to path variants, on the gateway (issue 15).

Plain functions over paths and small dicts (the flows' ``deploy`` stage wraps :func:`deploy`).
Configuration: the gateway URL (``DRIFTNAV_GATEWAY_URL`` or ``--gateway``), the operator token
(``DRIFTNAV_GATEWAY_TOKEN`` or a file named by ``DRIFTNAV_GATEWAY_TOKEN_FILE`` / ``--token-file``)
and the Ed25519 signing key (``DRIFTNAV_SIGNING_KEY`` or ``--key``; ``driftnav keys new DIR``).

Versions: a file's ``policy_version`` is ``YYYYMMDD * 10000 + minute of the UTC day it was
published``, so every later publication of a day, and every later day, has a higher version,
and republishing an earlier day after a later one is refused on board as a rollback.
Times: UTC; the set is valid from the earliest to the latest tide-phase window of the day and
every file expires ``EXPIRY_MARGIN`` after the set's end.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import asdict, dataclass
from datetime import datetime, timedelta, timezone
from pathlib import Path

import httpx

EXPIRY_MARGIN = timedelta(hours=12)


class DeployConfigError(ValueError):
    """The gateway, token or key is not configured (the message names the setting)."""


@dataclass(frozen=True)
class PackedFile:
    """One signed policy file on disk, with what the gateway's publish call needs."""

    variant: str
    phase: str
    path: str
    sha256: str
    size: int
    policy_id: str
    policy_version: int
    valid_from: str
    valid_to: str
    expires: str


@dataclass(frozen=True)
class GatewayTarget:
    url: str
    token: str


def gateway_from_env(url: str | None = None, token_file: str | None = None) -> GatewayTarget | None:
    """The gateway to deploy to, or None when none is configured (the flows skip the stage)."""
    url = url or os.environ.get("DRIFTNAV_GATEWAY_URL")
    if not url:
        return None
    token = os.environ.get("DRIFTNAV_GATEWAY_TOKEN") if not token_file else None
    token_file = token_file or os.environ.get("DRIFTNAV_GATEWAY_TOKEN_FILE")
    if not token and token_file:
        try:
            token = Path(token_file).read_text().strip()
        except OSError as exc:
            raise DeployConfigError(f"operator token file {token_file}: {exc.strerror}; fix --token-file or "
                                    f"DRIFTNAV_GATEWAY_TOKEN_FILE") from None
    if not token:
        raise DeployConfigError(f"gateway {url} configured but no operator token: pass --token-file or set "
                                f"DRIFTNAV_GATEWAY_TOKEN_FILE (driftnav fleet add NAME --operator prints one)")
    return GatewayTarget(url.rstrip("/"), token)


def signing_key_path(key: str | None = None) -> Path:
    key = key or os.environ.get("DRIFTNAV_SIGNING_KEY")
    if not key:
        raise DeployConfigError("no signing key: pass --key KEY or set DRIFTNAV_SIGNING_KEY "
                                "(driftnav keys new DIR writes DIR/signing.key)")
    if not Path(key).is_file():
        raise DeployConfigError(f"signing key {key} does not exist (--key / DRIFTNAV_SIGNING_KEY)")
    return Path(key)


def policy_version(date: str, published: datetime) -> int:
    """``YYYYMMDD * 10000 + minute of the UTC day of publication`` (see the module docstring)."""
    day = datetime.strptime(date, "%Y-%m-%d")
    p = published.astimezone(timezone.utc)
    return int(day.strftime("%Y%m%d")) * 10000 + p.hour * 60 + p.minute


def pack_policies(policy_paths, *, signing_key, version: int, out_dir, created: datetime | None = None,
                  expires: datetime | None = None) -> list[PackedFile]:
    """Sign every policy netCDF of ``policy_paths`` into ``out_dir/<variant>-<phase>.dnp``
    (atomic). ``expires`` defaults to the latest window end of all files + ``EXPIRY_MARGIN``."""
    from hardware.policy_file import encode, read_header
    from catalog.atomic import atomic_output
    from tasks.solve.policy import read_policy

    datasets = [read_policy(p) for p in policy_paths]
    if not datasets:
        raise ValueError("deploy: no policy files to pack (run `driftnav daily --date D` first)")
    if expires is None:
        ends = [datetime.fromisoformat(str(ds.attrs["valid_to"]).replace("Z", "+00:00")) for ds in datasets]
        expires = max(ends) + EXPIRY_MARGIN
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    packed = []
    for ds in datasets:
        data = encode(ds, signing_key=signing_key, policy_version=version, expires=expires, created=created)
        h = read_header(data)
        path = out_dir / f"{h['path_variant']}-{h['tide_phase']}.dnp"
        with atomic_output(path) as tmp:
            Path(tmp).write_bytes(data)
        packed.append(PackedFile(variant=h["path_variant"], phase=h["tide_phase"], path=str(path),
                                 sha256=hashlib.sha256(data).hexdigest(), size=len(data), policy_id=h["policy_id"],
                                 policy_version=h["policy_version"], valid_from=h["windows"][0][0],
                                 valid_to=h["windows"][-1][1], expires=h["expires"]))
    return packed


def publish_set(target: GatewayTarget, packed: list[PackedFile], *, name: str, assignment: dict | None = None,
                default_variant: str | None = None, mission: str | None = None,
                transport: httpx.BaseTransport | None = None) -> dict:
    """Upload each file (content-addressed, so a repeat is a no-op) and publish the set.
    Returns the gateway's record of the set (id, window, counts)."""
    with httpx.Client(base_url=target.url, headers={"Authorization": f"Bearer {target.token}"}, timeout=60,
                      transport=transport) as c:
        for f in packed:
            r = c.put(f"/v1/blobs/{f.sha256}", content=Path(f.path).read_bytes(),
                      headers={"Content-Type": "application/octet-stream"})
            _raise(r, f"upload of {f.variant}/{f.phase}")
        body = {"name": name, "mission": mission, "valid_from": min(f.valid_from for f in packed),
                "valid_to": max(f.valid_to for f in packed), "assignment": dict(assignment or {}),
                "default_variant": default_variant,
                "files": [{k: v for k, v in asdict(f).items() if k != "path"} for f in packed]}
        r = c.post("/v1/policy-sets", json=body)
        _raise(r, "publish")
        return r.json()


def _raise(r: httpx.Response, what: str) -> None:
    if r.status_code >= 400:
        raise RuntimeError(f"gateway refused the {what}: {r.status_code} {r.text[:300]}")


def deploy(policy_paths, *, date: str, out_dir, target: GatewayTarget, signing_key, mission: str | None = None,
           assignment: dict | None = None, published: datetime | None = None,
           transport: httpx.BaseTransport | None = None) -> dict:
    """Pack ``policy_paths`` (one day's policies) and publish them; ``assignment`` (drifter ->
    variant, from the mission) or, without one, every drifter gets the day's first variant
    (alphabetical) as the default. Returns {set, files, version, default_variant}."""
    published = published or datetime.now(timezone.utc)
    version = policy_version(date, published)
    packed = pack_policies(policy_paths, signing_key=signing_key, version=version, out_dir=out_dir,
                           created=published.replace(microsecond=0))
    variants = sorted({f.variant for f in packed})
    missing = sorted(set((assignment or {}).values()) - set(variants))
    if missing:
        raise ValueError(f"mission {mission!r} assigns variant(s) {missing} but the day's policies have {variants}")
    default = None if assignment else variants[0]
    name = f"{date}" + (f"-{mission}" if mission else "")
    rec = publish_set(target, packed, name=name, assignment=assignment, default_variant=default, mission=mission,
                      transport=transport)
    return {"set": rec, "files": [asdict(f) for f in packed], "version": version, "default_variant": default}


def day_policy_paths(run_dir, variants: list[str] | None = None) -> list[Path]:
    """The policy netCDF files of one day's run directory (``<workspace>/work/<region>/<date>``)."""
    paths = sorted(Path(run_dir, "policies").glob("*.nc"))
    if variants:
        from tasks.solve.policy import read_policy

        paths = [p for p in paths if str(read_policy(p).attrs.get("path_variant")) in variants]
    return paths
