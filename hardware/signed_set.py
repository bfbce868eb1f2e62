"""The drifter's view of the fleet's signed policy set, TUF's way (python-tuf's
``tuf.ngclient``): the gateway serves the metadata, this module trusts only what verifies
from the root the drifter was enrolled with (``STATE/trusted/root.json``).

``tuf.ngclient.Updater.refresh`` walks the root chain (rotation), then checks the timestamp
(signature, version never lower than the last seen, not expired: freeze), the snapshot (the
hash and length the timestamp pins, versions never lower: rollback) and the targets (the hash
and length the snapshot pins); every download is bounded by the length the metadata before it
signed (endless data). The verified metadata is kept in ``STATE/tuf/``, so a rollback is
caught across reboots. :func:`signed_set` then reads the verified targets: every policy file
of this drifter's variant (from the signed assignment; a reach file signed for this drifter in
place of the whole file, and no other drifter's reach file), with its length and hash, which
bound and check each download.

Depends on ``tuf`` (and its ``securesystemslib``), installed on the drifter.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import httpx
from tuf.api.exceptions import DownloadHTTPError
from tuf.api.metadata import Metadata, Targets
from tuf.ngclient import Updater, UpdaterConfig
from tuf.ngclient.fetcher import FetcherInterface

ASSIGNMENT_FIELD = "x-driftnav-assignment"  # in targets' signed part: {"drifters": {id: variant}, "default": v}
TRUSTED_ROOT = "trusted/root.json"
METADATA_DIR = "tuf"
# upper bounds of each metadata file (bytes): a gateway serving endless data is cut off there
LIMITS = UpdaterConfig(root_max_length=256_000, timestamp_max_length=16_384, snapshot_max_length=256_000,
                       targets_max_length=4_000_000, max_root_rotations=32)


class GatewayFetcher(FetcherInterface):
    """tuf.ngclient's downloads over the agent's own httpx client (its token, TLS context and
    transport), streamed so that ngclient's length bound stops an endless body."""

    def __init__(self, http: httpx.Client):
        self.http = http

    def _fetch(self, url: str):
        r = self.http.send(self.http.build_request("GET", url), stream=True)
        if r.status_code != 200:
            r.read()
            r.close()
            raise DownloadHTTPError(f"GET {r.request.url.path}: {r.status_code}", r.status_code)

        def body():
            try:
                yield from r.iter_bytes()
            finally:
                r.close()
        return body()


@dataclass(frozen=True)
class SignedSet:
    """The policy files this drifter must hold, as the verified targets metadata lists them:
    sha256 -> {sha256, size, phase, policy_id, policy_version, valid_from, valid_to, expires}."""

    version: int  # the targets version
    variant: str | None
    files: dict[str, dict]


def enrolled(state_dir) -> bool:
    """True when this drifter trusts a TUF root (``STATE/trusted/root.json``)."""
    return (Path(state_dir) / TRUSTED_ROOT).is_file()


def refresh(state_dir, http: httpx.Client, metadata_base_url: str) -> None:
    """Update the verified metadata in ``STATE/tuf/`` from the gateway (tuf.ngclient's client
    workflow). Raises tuf's ``RepositoryError`` subclasses for every refused attack (forged,
    rolled back, frozen, mixed) and ``DownloadError`` when the link fails or data runs over."""
    md = Path(state_dir) / METADATA_DIR
    md.mkdir(parents=True, exist_ok=True)
    if not (md / "root.json").exists():
        shutil.copyfile(Path(state_dir) / TRUSTED_ROOT, md / "root.json")
    Updater(str(md), metadata_base_url, fetcher=GatewayFetcher(http), config=LIMITS, bootstrap=None).refresh()


def signed_set(state_dir, drifter: str, now: datetime | None = None) -> SignedSet:
    """The files of ``drifter``'s variant in the last verified targets (after :func:`refresh`),
    those whose window has not ended by ``now``. A reach file (``custom["drifter"]``: the policy
    cut to one drifter's reach) is that drifter's alone: it replaces the whole file of the same
    phase and window for it, and no other drifter is given it."""
    now = now or datetime.now(timezone.utc)
    targets: Targets = Metadata.from_file(str(Path(state_dir) / METADATA_DIR / "targets.json")).signed
    assign = targets.unrecognized_fields.get(ASSIGNMENT_FIELD) or {}
    variant = (assign.get("drifters") or {}).get(drifter, assign.get("default"))
    whole, own = {}, {}
    for tf in targets.targets.values():
        custom = tf.unrecognized_fields.get("custom") or {}
        if variant is None or custom.get("variant") != variant or _utc(custom["valid_to"]) <= now:
            continue
        who = custom.get("drifter")
        if who is not None and who != drifter:
            continue
        sha = tf.hashes["sha256"]
        rec = {"sha256": sha, "size": tf.length, **{k: custom[k] for k in (
            "phase", "policy_id", "policy_version", "valid_from", "valid_to", "expires")}}
        slot = (custom["phase"], custom["valid_from"], custom["valid_to"])
        (own if who == drifter else whole).setdefault(slot, {})[sha] = rec
    files = {}
    for slot in sorted(set(whole) | set(own)):
        files.update(own.get(slot) or whole[slot])
    return SignedSet(targets.version, variant, dict(sorted(files.items())))  # by hash, as targets lists them


def _utc(s: str) -> datetime:
    t = datetime.fromisoformat(str(s).replace("Z", "+00:00"))
    return t if t.tzinfo else t.replace(tzinfo=timezone.utc)
