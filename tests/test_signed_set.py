"""The signed set, TUF's way, against a hostile gateway: a real gateway on 127.0.0.1 (SQLite)
serving the metadata the signing side (``tasks.deploy.tuf_repo``) uploaded, behind a link that
swaps in what an attacker serves: future-dated, mixed, dropped, oversized, replayed and frozen
metadata, a blob that never ends, a rotated root. Each attack is refused as TUF specifies and
the installed set stays as it was; the honest set after it installs."""

from __future__ import annotations

import hashlib
import json
from datetime import datetime, timedelta, timezone

import httpx
import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from fleet_support import Gateway, pack, public_pem, publish, sign_metadata, signing_key
from securesystemslib.signer import CryptoSigner, SSlibKey
from tuf.api.metadata import Metadata

from hardware.agent import Agent, AgentConfig
from tasks.deploy import tuf_repo
from tasks.deploy.publish import upload_metadata
from tasks.deploy.target import GatewayTarget


class Hostile(httpx.BaseTransport):
    """The link through an attacker: ``swap[path]`` = bytes (or a callable giving a stream)
    answered instead of the gateway's; everything else passes through."""

    def __init__(self):
        self.inner = httpx.HTTPTransport()
        self.swap: dict = {}
        self.sent = 0

    def handle_request(self, request):
        fake = self.swap.get(request.url.path)
        if fake is None:
            return self.inner.handle_request(request)
        if callable(fake):
            return httpx.Response(200, stream=fake(self), request=request)
        return httpx.Response(200, content=fake, request=request)


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("signed")
    gw = Gateway("sqlite", tmp / "gw")
    repo = tmp / "repo"
    tuf_repo.init_repo(repo, signing_key())
    yield {"gw": gw, "repo": repo, "target": GatewayTarget(gw.url, gw.operator), "n": [0]}
    gw.stop()


def sign_day(fleet, drifter, variant="west", phases=("p0", "p1", "p2")) -> dict:
    """A new set on the gateway and in the signed metadata: {(variant, phase): bytes}."""
    fleet["n"][0] += 1
    version = tuf_repo.next_version(fleet["repo"])
    files = {(variant, ph): pack(variant, ph, version=version, seed=10 * fleet["n"][0] + i)
             for i, ph in enumerate(phases)}
    publish(fleet["gw"], files, name=f"day{fleet['n'][0]}", assignment={drifter: variant})
    sign_metadata(fleet["gw"], fleet["repo"], files, assignment={drifter: variant})
    return files


def enrolled_agent(fleet, drifter, state, link=None) -> Agent:
    gw = fleet["gw"]
    if drifter not in gw.tokens:
        gw.add(drifter)
    (state / "trusted").mkdir(parents=True, exist_ok=True)
    (state / "trusted" / "root.json").write_bytes((fleet["repo"] / "1.root.json").read_bytes())
    cfg = AgentConfig(gateway=gw.url, drifter=drifter, token=gw.tokens[drifter], state_dir=state,
                      trusted_keys=[public_pem()], region_id="walnut_grove", durable=False)
    return Agent(cfg, transport=link, clock=gw.clock)


def test_enrolment_with_a_root_and_a_different_one_refused(fleet, tmp_path):
    from hardware.agent import enrol_root

    enrol_root(tmp_path, fleet["repo"] / "1.root.json")
    assert (tmp_path / "trusted" / "root.json").read_bytes() == (fleet["repo"] / "1.root.json").read_bytes()
    enrol_root(tmp_path, fleet["repo"] / "1.root.json")  # the same again: fine
    other = tmp_path / "other.json"
    other.write_bytes(attacker_signed((fleet["repo"] / "1.root.json").read_bytes()))
    with pytest.raises(ValueError, match="not the root this drifter was enrolled with"):
        enrol_root(tmp_path, other)


def shas(files) -> list[str]:
    return sorted(hashlib.sha256(d).hexdigest() for d in files.values())


def attacker_signed(data: bytes, **changes) -> bytes:
    """The metadata ``data`` with ``changes`` to its signed part, signed by a key root never named."""
    md = Metadata.from_bytes(data)
    for k, v in changes.items():
        setattr(md.signed, k, v)
    key = Ed25519PrivateKey.generate()
    md.signatures.clear()
    md.sign(CryptoSigner(key, SSlibKey.from_crypto(key.public_key())))
    return md.to_bytes()


def refused(agent, before, cls: str):
    res = agent.sync_policies()
    assert res.status == "rejected" and cls in res.rejected["metadata"], res
    assert res.installed == before  # the installed set is untouched
    return res


def test_the_set_installs_whole_and_a_correction_replaces_it(fleet, tmp_path):
    day = sign_day(fleet, "fsn-s1")
    a = enrolled_agent(fleet, "fsn-s1", tmp_path)
    res = a.sync_policies()
    assert res.status == "installed" and res.installed == shas(day)
    fix = sign_day(fleet, "fsn-s1", phases=("p0", "p1"))  # the same day, corrected: fewer phases, newer
    res = a.sync_policies()
    assert res.status == "installed" and res.installed == shas(fix)  # the whole new set, nothing of the old
    assert a.sync_policies().status == "up_to_date"


def test_future_dated_mixed_and_dropped_metadata_are_refused(fleet, tmp_path):
    day = sign_day(fleet, "fsn-s2")
    link = Hostile()
    a = enrolled_agent(fleet, "fsn-s2", tmp_path, link)
    assert a.sync_policies().installed == shas(day)
    repo = fleet["repo"]
    # future-dated: a timestamp valid until 2099 with a huge version, not signed by the root's key
    link.swap["/v1/metadata/timestamp.json"] = attacker_signed(
        (repo / "timestamp.json").read_bytes(), version=10**6, expires=datetime(2099, 1, 1, tzinfo=timezone.utc))
    refused(a, shas(day), "UnsignedMetadataError")
    link.swap.clear()
    newer = sign_day(fleet, "fsn-s2")
    assert a.sync_policies().installed == shas(newer)  # not frozen out by the 2099 one
    # dropped: the targets with a file taken out (re-signed by the attacker)
    t = Metadata.from_bytes((repo / "targets.json").read_bytes())
    dropped = dict(list(t.signed.targets.items())[1:])
    link.swap["/v1/metadata/targets.json"] = attacker_signed((repo / "targets.json").read_bytes(), targets=dropped)
    old_targets = (repo / "targets.json").read_bytes()
    sign_day(fleet, "fsn-s2")  # a new honest set, so the agent fetches targets again
    refused(a, shas(newer), "LengthOrHashMismatchError")  # the snapshot pins the targets' hash and length
    # mixed: yesterday's genuinely signed targets with today's snapshot
    link.swap["/v1/metadata/targets.json"] = old_targets
    refused(a, shas(newer), "LengthOrHashMismatchError")
    link.swap.clear()
    assert a.sync_policies().status == "installed"
    with fleet["gw"].client() as c:
        row = {r["drifter"]: r for r in c.get("/v1/fleet").json()}["fsn-s2"]
    assert row["rejected"] == {}  # cleared by the install that followed


def test_replayed_frozen_and_oversized_metadata_are_refused(fleet, tmp_path):
    day = sign_day(fleet, "fsn-s3")
    link = Hostile()
    a = enrolled_agent(fleet, "fsn-s3", tmp_path, link)
    assert a.sync_policies().installed == shas(day)
    repo = fleet["repo"]
    old = {n: (repo / n).read_bytes() for n in ("timestamp.json", "snapshot.json", "targets.json")}
    newer = sign_day(fleet, "fsn-s3")
    assert a.sync_policies().installed == shas(newer)
    # replayed: yesterday's whole, genuinely signed state (a rollback)
    link.swap.update({f"/v1/metadata/{n}": b for n, b in old.items()})
    refused(a, shas(newer), "BadVersionNumberError")
    a.close()
    b = enrolled_agent(fleet, "fsn-s3", tmp_path, link)  # the floor survives a reboot (STATE/tuf)
    refused(b, shas(newer), "BadVersionNumberError")
    link.swap.clear()
    # frozen: the newest timestamp there is, kept past its expiry
    tuf_repo.renew_timestamp(repo, signing_key(), now=datetime.now(timezone.utc) - timedelta(days=3))
    upload_metadata(fleet["target"], repo)
    with fleet["gw"].client(fleet["gw"].tokens["fsn-s3"]) as c:
        stale = c.get("/v1/metadata/timestamp.json").content
    link.swap["/v1/metadata/timestamp.json"] = stale
    refused(b, shas(newer), "ExpiredMetadataError")
    # oversized: a timestamp of 100 kB (the limit is 16 kB): cut off, refused
    link.swap["/v1/metadata/timestamp.json"] = b"{" + b" " * 100_000 + b"}"
    refused(b, shas(newer), "endless data")
    with fleet["gw"].client() as c:
        row = {r["drifter"]: r for r in c.get("/v1/fleet").json()}["fsn-s3"]
    assert "endless data" in row["rejected"]["metadata"]  # the shore sees why
    link.swap.clear()
    tuf_repo.renew_timestamp(repo, signing_key())
    upload_metadata(fleet["target"], repo)
    assert b.sync_policies().status in ("installed", "up_to_date")


def test_a_blob_that_never_ends_is_cut_at_its_signed_length(fleet, tmp_path):
    link = Hostile()
    a = enrolled_agent(fleet, "fsn-s4", tmp_path, link)
    day = sign_day(fleet, "fsn-s4", phases=("p0",))
    ((_, data),) = day.items()
    sha = hashlib.sha256(data).hexdigest()

    def endless(t):
        class Stream(httpx.SyncByteStream):
            def __iter__(self):
                yield data
                for _ in range(10_000):  # 640 MB if read to the end
                    t.sent += 65536
                    yield b"\0" * 65536
        return Stream()
    link.swap[f"/v1/blobs/{sha}"] = endless
    res = a.sync_policies()
    assert res.status == "installed" and res.installed == [sha]  # the signed length's worth, verified
    assert link.sent <= 2 * 65536  # stopped reading right after the listed length


def test_root_rotation_is_followed_and_a_forged_root_refused(fleet, tmp_path):
    link = Hostile()
    a = enrolled_agent(fleet, "fsn-s5", tmp_path, link)
    day = sign_day(fleet, "fsn-s5")
    assert a.sync_policies().installed == shas(day)
    repo = fleet["repo"]
    n = json.loads((repo / "root.json").read_bytes())["signed"]["version"]
    # forged: root n+1 signed by a new key only (not by the trusted one)
    forged = attacker_signed((repo / "root.json").read_bytes(), version=n + 1)
    link.swap[f"/v1/metadata/{n + 1}.root.json"] = forged
    refused(a, shas(day), "UnsignedMetadataError")
    link.swap.clear()
    tuf_repo.rotate_root(repo, Ed25519PrivateKey.generate())  # signed by the old root key and the new
    later = sign_day(fleet, "fsn-s5")
    assert a.sync_policies().installed == shas(later)
    trusted = json.loads((tmp_path / "tuf" / "root.json").read_bytes())["signed"]
    assert trusted["version"] == n + 1
