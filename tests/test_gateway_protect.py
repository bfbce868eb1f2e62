"""The gateway protects itself, over real HTTP on 127.0.0.1 (SQLite): requests without a valid
token are rate-limited per address (429, and no audit row past the limit), the audit keeps
what its retention says, and an empty body neither is stored nor uses up a chunk key."""

from __future__ import annotations

from datetime import timedelta

import httpx
import pytest

from fleet_support import T0, Gateway, fix_lines
from hardware.gateway.deps import Limits

BOOT = "d" * 32


@pytest.fixture()
def gw(tmp_path):
    g = Gateway("sqlite", tmp_path, limits=Limits(anon_rate=0.001, anon_burst=3))
    yield g
    g.stop()


def audit(gw) -> list[dict]:
    with gw.client() as c:
        return c.get("/v1/audit", params={"limit": 100}).json()


def test_unauthenticated_requests_are_rate_limited_per_address(gw):
    token = gw.add("fsn-p1")
    bad = {"Authorization": "Bearer fsn-p1.wrongsecret"}
    codes = [httpx.get(gw.url + "/v1/drifters/fsn-p1/manifest", headers=bad).status_code for _ in range(6)]
    assert codes == [401, 401, 401, 429, 429, 429]
    r = httpx.get(gw.url + "/v1/fleet")
    assert r.status_code == 429 and int(r.headers["retry-after"]) >= 1
    assert len(audit(gw)) == 3  # the flood past the limit wrote nothing
    ok = httpx.get(gw.url + "/v1/drifters/fsn-p1/manifest", headers={"Authorization": f"Bearer {token}"})
    assert ok.status_code == 200  # a valid token from the same address is not held back


def test_audit_retention_by_age_and_by_count(tmp_path):
    gw = Gateway("sqlite", tmp_path, limits=Limits(audit_days=1.0, audit_rows=4, audit_prune_s=0.0))
    try:
        for _ in range(3):
            httpx.get(gw.url + "/v1/fleet")
        assert len(audit(gw)) == 3
        gw.clock.advance(2 * 86400)  # older than audit_days
        httpx.get(gw.url + "/v1/fleet")
        rows = audit(gw)
        assert len(rows) == 1 and rows[0]["t"].startswith((T0 + timedelta(days=2)).date().isoformat())
        for _ in range(6):
            httpx.get(gw.url + "/v1/fleet")
        assert len(audit(gw)) == 4  # audit_rows
    finally:
        gw.stop()


def test_empty_bodies_are_refused_and_use_up_nothing(gw):
    token = gw.add("fsn-p2")
    url = f"/v1/drifters/fsn-p2/chunks/{BOOT}/0/2"
    with gw.client(token) as c:
        assert c.put(url, content=b"").status_code == 422
        assert c.put(url, content=b"\n\n").status_code == 422
        r = c.put(url, content="".join(x + "\n" for x in fix_lines("fsn-p2", BOOT, 3)).encode())
        assert r.status_code == 200 and r.json()["accepted"] == 3  # the key was still free
    with gw.client() as c:
        assert c.put("/v1/blobs/" + "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855",
                      content=b"").status_code == 422
