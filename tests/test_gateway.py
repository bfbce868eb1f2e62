"""The gateway over real HTTP on 127.0.0.1, the same suite on SQLite (WAL) and on a real
PostgreSQL (one throw-away cluster per session): schema = migrations, identity and refusals,
publish/manifest/Range, idempotent chunks, quarantine accounting, limits, fleet status."""

from __future__ import annotations

import hashlib
import json
import re
from datetime import timedelta
from pathlib import Path

import httpx
import pytest

from fleet_support import T0, Gateway, fix_lines, pack, publish

from hardware.gateway.admin import revoke_identity

BOOT = "0123456789abcdef0123456789abcdef"


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def gw(request, tmp_path_factory):
    g = Gateway(request.param, tmp_path_factory.mktemp(f"gw-{request.param}"))
    for d in ("fsn-01", "fsn-02", "fsn-03"):
        g.add(d)
    yield g
    g.stop()


@pytest.fixture(scope="module")
def published(gw):
    files = {("east", "p0"): pack("east", "p0", version=5), ("west", "p0"): pack("west", "p0", version=5)}
    later = {("east", "p0"): pack("east", "p0", version=6, valid_from=T0 + timedelta(hours=18),
                                  valid_to=T0 + timedelta(hours=30))}
    now_set = publish(gw, files, name="today", assignment={"fsn-01": "east", "fsn-02": "west"})
    next_set = publish(gw, later, name="tomorrow", default_variant="east", valid_from=T0 + timedelta(hours=18),
                       valid_to=T0 + timedelta(hours=42))
    return files, later, now_set, next_set


def test_schema_is_the_migrations_and_models(gw):
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    from hardware.gateway.db import make_engine
    from hardware.gateway.models import Base

    engine = make_engine(gw.db_url)
    with engine.connect() as conn:
        assert MigrationContext.configure(conn).get_current_revision() == "0003"
        assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []
    engine.dispose()
    assert httpx.get(gw.url + "/healthz").json() == {"ok": True, "schema_revision": "0003"}


def test_served_openapi_is_the_checked_in_one(gw):
    served = httpx.get(gw.url + "/openapi.json").json()
    checked_in = json.loads((Path(__file__).parents[1] / "docs" / "openapi.json").read_text())
    assert served == checked_in, "regenerate with: driftnav gateway --openapi docs/openapi.json"


def test_refusals_are_401_or_403_and_logged(gw, published):
    with gw.client(gw.tokens["fsn-01"]) as c:
        own = c.get("/v1/drifters/fsn-01/manifest")
        assert own.status_code == 200
        assert c.get("/v1/drifters/fsn-02/manifest").status_code == 403  # another drifter's manifest
        body = "\n".join(fix_lines("fsn-02", BOOT, 2)).encode()
        assert c.put(f"/v1/drifters/fsn-02/chunks/{BOOT}/0/1", content=body).status_code == 403
        assert c.get("/v1/fleet").status_code == 403  # a drifter token is not the operator's
        west = published[0][("west", "p0")]
        assert c.get(f"/v1/blobs/{hashlib.sha256(west).hexdigest()}").status_code == 403  # not its variant
    name, secret = gw.operator.rsplit(".", 1)
    wrong = f"{name}.{secret[:-2]}xx"
    for headers in ({}, {"Authorization": "Basic abc"}, {"Authorization": "Bearer nodot"},
                    {"Authorization": f"Bearer {wrong}"}):
        r = httpx.get(gw.url + "/v1/fleet", headers=headers)
        assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
    token = gw.add("fsn-99")
    assert httpx.get(gw.url + "/v1/drifters/fsn-99/manifest", headers={"Authorization": f"Bearer {token}"}).status_code == 200

    assert revoke_identity(gw.db_url, "fsn-99") is True
    r = httpx.get(gw.url + "/v1/drifters/fsn-99/manifest", headers={"Authorization": f"Bearer {token}"})
    assert r.status_code == 401 and "revoked" in r.json()["detail"]
    with gw.client() as c:
        events = c.get("/v1/audit", params={"limit": 20}).json()
    reasons = [(e["status"], e["identity"], e["reason"]) for e in events]
    assert (401, "fsn-99", "revoked token") in reasons
    assert (401, "ops", "unknown token") in reasons
    assert sum(1 for s, who, _ in reasons if s == 403 and who == "fsn-01") == 4
    assert sum(1 for s, _, _ in reasons if s == 401) == 5


def test_manifest_now_next_and_ranges(gw, published):
    files, later, now_set, next_set = published
    with gw.client(gw.tokens["fsn-01"]) as c:
        m = c.get("/v1/drifters/fsn-01/manifest").json()
        assert m["now"]["set_id"] == now_set["id"] and m["now"]["variant"] == "east"
        assert m["next"]["set_id"] == next_set["id"]
        (f,) = m["now"]["files"]
        data = files[("east", "p0")]
        assert (f["sha256"], f["size"], f["policy_version"]) == (hashlib.sha256(data).hexdigest(), len(data), 5)
        assert c.get(f["url"]).content == data
        cut = int(0.6 * len(data))
        r = c.get(f["url"], headers={"Range": f"bytes={cut}-"})
        assert r.status_code == 206 and r.content == data[cut:]
        assert r.headers["content-range"] == f"bytes {cut}-{len(data) - 1}/{len(data)}"
        r = c.get(f["url"], headers={"Range": "bytes=-10"})
        assert r.status_code == 206 and r.content == data[-10:]
        r = c.get(f["url"], headers={"Range": f"bytes={len(data)}-"})
        assert r.status_code == 416 and r.headers["content-range"] == f"bytes */{len(data)}"
    with gw.client(gw.tokens["fsn-03"]) as c:  # not in today's assignment, tomorrow's default
        m = c.get("/v1/drifters/fsn-03/manifest").json()
        assert m["now"] is None and m["next"]["variant"] == "east"
    with gw.client() as c:  # publishing checks blobs and assignment
        bad = {"name": "x", "valid_from": T0.isoformat(), "valid_to": (T0 + timedelta(hours=1)).isoformat(),
               "assignment": {"fsn-01": "north"},
               "files": [{"variant": "east", "phase": "p0", "sha256": "0" * 64, "size": 1, "policy_id": "p",
                          "policy_version": 1, "valid_from": T0.isoformat(), "valid_to": T0.isoformat(),
                          "expires": T0.isoformat()}]}
        r = c.post("/v1/policy-sets", json=bad)
        assert r.status_code == 422 and "north" in r.json()["detail"]
        bad["assignment"] = {}
        r = c.post("/v1/policy-sets", json=bad)
        assert r.status_code == 422 and "not uploaded" in r.json()["detail"]
        r = c.put(f"/v1/blobs/{'1' * 64}", content=b"abc")
        assert r.status_code == 422


def test_chunks_idempotent_and_quarantine_accounting(gw):
    lines = fix_lines("fsn-02", BOOT, 12, start=T0 - timedelta(minutes=30))
    nan_line = re.sub(r'"lat":[^,]+', '"lat":NaN', lines[3])
    assert nan_line != lines[3]
    bad = [
        lines[0], lines[1], "{not json", lines[2], nan_line,                            # bad_json, not_finite
        lines[4].replace('"lon":-121.51', '"lon":-200.5'),                              # out_of_range
        lines[5], lines[5],                                                             # out_of_order (repeat)
        lines[6].replace("fsn-02", "fsn-01"),                                           # wrong_drifter
        json.dumps({**json.loads(lines[7]), "t": (T0 + timedelta(hours=2)).isoformat()}),  # future_time
        json.dumps({**json.loads(lines[8]), "t": (T0 - timedelta(hours=5)).isoformat()}),  # before_boot
        lines[9], lines[10],
        json.dumps({**json.loads(lines[11]), "seq": 40}),                               # seq_outside_chunk
    ]
    body = ("\n".join(bad) + "\n").encode()
    with gw.client(gw.tokens["fsn-02"]) as c:
        r1 = c.put(f"/v1/drifters/fsn-02/chunks/{BOOT}/0/11", content=body)
        assert r1.status_code == 200, r1.text
        rec = r1.json()
        assert (rec["received"], rec["accepted"], rec["quarantined"]) == (14, 6, 8)
        assert rec["reasons"] == {"bad_json": 1, "before_boot": 1, "future_time": 1, "not_finite": 1,
                                  "out_of_order": 1, "out_of_range": 1, "seq_outside_chunk": 1, "wrong_drifter": 1}
        r2 = c.put(f"/v1/drifters/fsn-02/chunks/{BOOT}/0/11", content=body)
        assert r2.status_code == 200 and r2.json() == rec and r2.headers["x-duplicate"] == "1"
        r3 = c.put(f"/v1/drifters/fsn-02/chunks/{BOOT}/0/11", content=body + lines[0].encode())
        assert r3.status_code == 409
        # time going backwards in the next chunk of the same boot
        more = fix_lines("fsn-02", BOOT, 3, start=T0 - timedelta(minutes=30), seq0=12)
        back = json.dumps({**json.loads(more[1]), "t": (T0 - timedelta(minutes=30) + timedelta(seconds=5)).isoformat()})
        r4 = c.put(f"/v1/drifters/fsn-02/chunks/{BOOT}/12/14", content="\n".join([more[0], back, more[2]]).encode())
        assert r4.json()["reasons"] == {"time_backwards": 1} and r4.json()["accepted"] == 2
    with gw.client() as c:
        chunks = [ch for ch in c.get("/v1/chunks", params={"collected": False}).json() if ch["drifter"] == "fsn-02"]
        assert len(chunks) == 2
        for ch in chunks:
            assert ch["received"] == ch["accepted"] + ch["quarantined"]
        kept = c.get(f"/v1/chunks/{rec['chunk_id']}/accepted").content.decode().splitlines()
        assert [json.loads(x)["seq"] for x in kept] == [0, 1, 2, 5, 9, 10]
        q = c.get(f"/v1/chunks/{rec['chunk_id']}/quarantine").json()
        assert len(q) == rec["quarantined"] and q[0]["line"] == "{not json" and q[0]["line_no"] == 3
        assert c.post("/v1/chunks/collected", json={"ids": [ch["chunk_id"] for ch in chunks]}).json() == {"marked": 2}
        assert c.post("/v1/chunks/collected", json={"ids": [ch["chunk_id"] for ch in chunks]}).json() == {"marked": 0}
        assert not [ch for ch in c.get("/v1/chunks", params={"collected": False}).json() if ch["drifter"] == "fsn-02"]


def test_body_cap_while_streaming(gw):
    cap = gw.limits.chunk_bytes
    url = f"/v1/drifters/fsn-03/chunks/{BOOT}/0/1"
    with gw.client(gw.tokens["fsn-03"]) as c:
        r = c.put(url, content=b"x" * (cap + 1))  # declared Content-Length over the cap
        assert r.status_code == 413
        sent = 0

        def body():  # no Content-Length: chunked transfer, cut off while streaming
            nonlocal sent
            for _ in range(256):
                sent += 128 * 1024
                yield b"y" * (128 * 1024)
        try:
            r = c.put(url, content=body())
            assert r.status_code == 413
        except (httpx.WriteError, httpx.ReadError, httpx.RemoteProtocolError):  # closed before the client finished
            pass
        assert sent < 256 * 128 * 1024  # cut off, not read to the end
    with gw.client() as c:
        assert all(ch["drifter"] != "fsn-03" for ch in c.get("/v1/chunks").json())


def test_rate_limit_is_per_drifter(tmp_path):
    from hardware.gateway.app import Limits

    g = Gateway("sqlite", tmp_path, limits=Limits(rate=0.5, burst=3))
    try:
        a, b = g.add("fsn-10"), g.add("fsn-11")
        with g.client(a) as ca, g.client(b) as cb:  # same IP, two drifters
            codes = [ca.get("/v1/drifters/fsn-10/manifest").status_code for _ in range(4)]
            assert codes == [200, 200, 200, 429]
            r = ca.get("/v1/drifters/fsn-10/manifest")
            assert r.status_code == 429 and int(r.headers["retry-after"]) >= 1
            assert cb.get("/v1/drifters/fsn-11/manifest").status_code == 200
    finally:
        g.stop()


def test_fleet_status(gw, published):
    gw.add("fsn-98")
    assert revoke_identity(gw.db_url, "fsn-98") is True
    boot = "f" * 32
    lines = fix_lines("fsn-01", boot, 5, start=T0 - timedelta(minutes=5))
    with gw.client(gw.tokens["fsn-01"]) as c:
        assert c.put(f"/v1/drifters/fsn-01/chunks/{boot}/0/4", content="\n".join(lines).encode()).json()["accepted"] == 5
        assert c.post("/v1/drifters/fsn-01/status", json={"installed": ["pid-a"], "set_id": 1}).status_code == 204
    with gw.client() as c:
        rows = {r["drifter"]: r for r in c.get("/v1/fleet").json()}
    last = json.loads(lines[-1])
    row = rows["fsn-01"]
    assert row["mode"] == "drift" and row["battery"] == 12.4 and row["installed"] == ["pid-a"]
    assert row["lat"] == last["lat"] and row["last_fix"].startswith(last["t"][:19])
    assert row["last_contact"] is not None and rows["fsn-98"]["revoked"] is True
