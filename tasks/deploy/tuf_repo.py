"""The signing side of the fleet's policy distribution, TUF's way (python-tuf's
``tuf.api.metadata``): a repository folder holding the four roles' metadata and their version
counters, kept by whoever signs (deploy), uploaded to the gateway, verified on board by
``hardware.signed_set`` (``tuf.ngclient``).

Roles and keys: ``root`` (its own Ed25519 key, ``root.key`` in the repository folder, which an
operator should move offline after :func:`init_repo`; :func:`rotate_root` replaces it) names the
keys of the other three; ``targets``, ``snapshot`` and ``timestamp`` are signed with the fleet's
online policy-signing key (the deploy ``--key``). ``targets`` lists every policy file the fleet
must hold (path = its SHA-256, length, hash, and a ``custom`` record: variant, phase, policy id,
policy version, window, expiry; ``drifter`` too for a reach file, which only that drifter
installs) plus the signed drifter -> variant assignment; ``snapshot`` pins
the targets version, hash and length; ``timestamp`` pins the snapshot and expires soon
(``TIMESTAMP_EXPIRY``), so a gateway that replays old metadata is caught within that time.

Versions: each publication bumps every role's counter in the repository folder (never the
clock), and the policy files it packs carry the new targets version as their ``policy_version``:
a correction published later the same day is newer.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import datetime, timedelta, timezone
from pathlib import Path

from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from securesystemslib.signer import CryptoSigner, SSlibKey
from tuf.api.metadata import MetaFile, Metadata, Root, Snapshot, TargetFile, Targets, Timestamp

from hardware.signed_set import ASSIGNMENT_FIELD
from catalog.atomic import atomic_output

ROOT_EXPIRY = timedelta(days=365)
TARGETS_EXPIRY = timedelta(days=14)
SNAPSHOT_EXPIRY = timedelta(days=14)
TIMESTAMP_EXPIRY = timedelta(days=2)
ONLINE_ROLES = ("targets", "snapshot", "timestamp")
ROOT_KEY = "root.key"


class RepoError(ValueError):
    """The repository folder or a key is missing or does not match (the message names it)."""


@dataclass(frozen=True)
class Published:
    """What one publication wrote: the metadata files (name -> bytes) to upload, in order."""

    files: dict[str, bytes]
    targets_version: int


def _now() -> datetime:
    return datetime.now(timezone.utc).replace(microsecond=0)


def _signer(key: Ed25519PrivateKey) -> CryptoSigner:
    return CryptoSigner(key, SSlibKey.from_crypto(key.public_key()))


def _write(path: Path, data: bytes) -> None:
    with atomic_output(path) as tmp:
        Path(tmp).write_bytes(data)


def _load(repo: Path, role: str) -> Metadata:
    path = repo / f"{role}.json"
    if not path.is_file():
        raise RepoError(f"TUF repository {repo}: no {role}.json (create it with tasks.deploy.tuf_repo.init_repo)")
    return Metadata.from_bytes(path.read_bytes())


def init_repo(repo, online_key: Ed25519PrivateKey, *, now: datetime | None = None) -> Path:
    """A new repository in ``repo``: a fresh root key (``repo/root.key``), ``1.root.json``
    naming it for root and ``online_key`` for the other roles, and empty targets, snapshot and
    timestamp (version 1). Returns the path of ``1.root.json``, which every drifter is
    enrolled with (``STATE/trusted/root.json``)."""
    repo = Path(repo)
    if (repo / "root.json").exists():
        raise RepoError(f"TUF repository {repo} exists already")
    repo.mkdir(parents=True, exist_ok=True)
    now = now or _now()
    root_key = Ed25519PrivateKey.generate()
    _write(repo / ROOT_KEY, root_key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                                   serialization.NoEncryption()))
    root = Metadata(Root(expires=now + ROOT_EXPIRY, consistent_snapshot=False))
    root.signed.add_key(SSlibKey.from_crypto(root_key.public_key()), "root")
    for role in ONLINE_ROLES:
        root.signed.add_key(SSlibKey.from_crypto(online_key.public_key()), role)
    root.sign(_signer(root_key))
    data = root.to_bytes()
    _write(repo / "1.root.json", data)
    _write(repo / "root.json", data)
    _sign_online(repo, online_key, Targets(expires=now + TARGETS_EXPIRY, unrecognized_fields={
        ASSIGNMENT_FIELD: {"drifters": {}, "default": None}}), now=now, version=1)
    return repo / "1.root.json"


def _sign_online(repo: Path, key: Ed25519PrivateKey, targets: Targets, *, now: datetime, version: int) -> dict:
    """Sign targets (at ``version``), then a snapshot and a timestamp one version above the
    repository's; write them; return name -> bytes."""
    signer = _signer(key)
    targets.version = version
    t = Metadata(targets)
    t.sign(signer)
    tb = t.to_bytes()
    old_snap = (repo / "snapshot.json").is_file() and _load(repo, "snapshot").signed.version or 0
    snap = Metadata(Snapshot(version=old_snap + 1, expires=now + SNAPSHOT_EXPIRY,
                             meta={"targets.json": MetaFile(version=version)}))
    snap.signed.meta["targets.json"] = MetaFile.from_data(version, tb, ["sha256"])
    snap.sign(signer)
    sb = snap.to_bytes()
    old_ts = (repo / "timestamp.json").is_file() and _load(repo, "timestamp").signed.version or 0
    ts = Metadata(Timestamp(version=old_ts + 1, expires=now + TIMESTAMP_EXPIRY,
                            snapshot_meta=MetaFile.from_data(snap.signed.version, sb, ["sha256"])))
    ts.sign(signer)
    tsb = ts.to_bytes()
    for name, data in (("targets.json", tb), ("snapshot.json", sb), ("timestamp.json", tsb)):
        _write(repo / name, data)
    return {"targets.json": tb, "snapshot.json": sb, "timestamp.json": tsb}


def check_online_key(repo, online_key: Ed25519PrivateKey) -> None:
    """RepoError unless ``online_key`` is the key root names for the online roles."""
    root = _load(Path(repo), "root").signed
    keyid = SSlibKey.from_crypto(online_key.public_key()).keyid
    for role in ONLINE_ROLES:
        if keyid not in root.roles[role].keyids:
            raise RepoError(f"the signing key (--key) is not the {role} key of the TUF repository {repo}")


def next_version(repo) -> int:
    """The targets version the next publication will have (= its files' policy_version)."""
    return _load(Path(repo), "targets").signed.version + 1


def publish(repo, online_key: Ed25519PrivateKey, files: list[dict], *, assignment: dict[str, str],
            default_variant: str | None, now: datetime | None = None) -> Published:
    """Sign a new targets version listing ``files`` (dicts with sha256, size, variant, phase,
    policy_id, policy_version, valid_from, valid_to, expires: ISO strings; optional drifter: a
    reach file's one drifter) together with the
    files of earlier publications still valid at ``now`` (a day's set published ahead of time
    stays listed), then snapshot and timestamp. The assignment and default are those of this
    publication."""
    repo = Path(repo)
    now = now or _now()
    check_online_key(repo, online_key)
    old = _load(repo, "targets").signed
    version = old.version + 1
    keep = {}
    for path, tf in old.targets.items():
        custom = tf.unrecognized_fields.get("custom", {})
        if _utc(custom.get("valid_to", "1970-01-01T00:00:00+00:00")) > now:
            keep[path] = tf
    new_variants = {f["variant"] for f in files}
    keep = {p: tf for p, tf in keep.items()
            if tf.unrecognized_fields["custom"]["variant"] not in new_variants
            or _utc(tf.unrecognized_fields["custom"]["valid_from"]) > max(_utc(f["valid_to"]) for f in files)}
    for f in files:
        custom = {k: f[k] for k in ("variant", "phase", "policy_id", "policy_version", "valid_from", "valid_to",
                                    "expires")}
        if f.get("drifter"):  # a reach file: for this one drifter only (hardware.signed_set)
            custom["drifter"] = f["drifter"]
        keep[f["sha256"]] = TargetFile(length=int(f["size"]), hashes={"sha256": f["sha256"]}, path=f["sha256"],
                                       unrecognized_fields={"custom": custom})
    targets = Targets(expires=now + TARGETS_EXPIRY, targets=keep, unrecognized_fields={
        ASSIGNMENT_FIELD: {"drifters": dict(sorted(assignment.items())), "default": default_variant}})
    return Published(_sign_online(repo, online_key, targets, now=now, version=version), version)


def renew_timestamp(repo, online_key: Ed25519PrivateKey, *, now: datetime | None = None) -> dict[str, bytes]:
    """A new timestamp (same snapshot, next version, fresh expiry): run it more often than
    ``TIMESTAMP_EXPIRY`` when no publication does, or the drifters see a freeze."""
    repo = Path(repo)
    now = now or _now()
    old = _load(repo, "timestamp").signed
    ts = Metadata(Timestamp(version=old.version + 1, expires=now + TIMESTAMP_EXPIRY, snapshot_meta=old.snapshot_meta))
    ts.sign(_signer(online_key))
    data = ts.to_bytes()
    _write(repo / "timestamp.json", data)
    return {"timestamp.json": data}


def rotate_root(repo, new_root_key: Ed25519PrivateKey, *, online_key: Ed25519PrivateKey | None = None,
                now: datetime | None = None) -> dict[str, bytes]:
    """Root N+1 naming ``new_root_key`` (and ``online_key`` for the online roles, when it
    changes too), signed by the old root key and the new one, as TUF requires; the new key
    replaces ``repo/root.key``. Drifters walk the chain N -> N+1 on their next refresh."""
    repo = Path(repo)
    now = now or _now()
    old_key = serialization.load_pem_private_key((repo / ROOT_KEY).read_bytes(), password=None)
    root = _load(repo, "root")
    r = root.signed
    for keyid in list(r.roles["root"].keyids):
        r.revoke_key(keyid, "root")
    r.add_key(SSlibKey.from_crypto(new_root_key.public_key()), "root")
    if online_key is not None:
        for role in ONLINE_ROLES:
            for keyid in list(r.roles[role].keyids):
                r.revoke_key(keyid, role)
            r.add_key(SSlibKey.from_crypto(online_key.public_key()), role)
    r.version += 1
    r.expires = now + ROOT_EXPIRY
    root.signatures.clear()
    root.sign(_signer(old_key), append=True)
    root.sign(_signer(new_root_key), append=True)
    data = root.to_bytes()
    _write(repo / f"{r.version}.root.json", data)
    _write(repo / "root.json", data)
    _write(repo / ROOT_KEY, new_root_key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                                       serialization.NoEncryption()))
    return {f"{r.version}.root.json": data}


def all_metadata(repo) -> dict[str, bytes]:
    """Every file the gateway should serve: each ``N.root.json`` and the three online roles."""
    repo = Path(repo)
    out = {p.name: p.read_bytes() for p in sorted(repo.glob("[0-9]*.root.json"))}
    for name in ("targets.json", "snapshot.json", "timestamp.json"):
        out[name] = (repo / name).read_bytes()
    return out


def _utc(s: str) -> datetime:
    t = datetime.fromisoformat(str(s).replace("Z", "+00:00"))
    return t if t.tzinfo else t.replace(tzinfo=timezone.utc)


def describe(repo) -> str:
    """One line: the roles' versions (for logs and the CLI)."""
    repo = Path(repo)
    v = {role: json.loads((repo / f"{role}.json").read_bytes())["signed"]["version"]
         for role in ("root", "targets", "snapshot", "timestamp")}
    return " ".join(f"{k}={n}" for k, n in v.items())
