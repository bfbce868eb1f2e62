"""A drifter never wedges: whatever is in its log and whatever the gateway answers, every valid
fix is uploaded exactly once and the daemon keeps going. Real gateway on 127.0.0.1 (SQLite)
unless the point is a gateway that answers nonsense (httpx.MockTransport)."""

from __future__ import annotations

import hashlib
import json
import threading
from datetime import timedelta

import httpx
import pytest

from fleet_support import T0, Gateway, fix_lines, pack, public_pem, publish
from hardware.agent import Agent, AgentConfig, log_path
from hardware.gateway.deps import Limits

BOOT = "b" * 32


@pytest.fixture(scope="module")
def gw(tmp_path_factory):
    g = Gateway("sqlite", tmp_path_factory.mktemp("gw-wedge"), limits=Limits(chunk_bytes=40_000))
    yield g
    g.stop()


def agent(gw, drifter, state, transport=None, **kw) -> Agent:
    if drifter not in gw.tokens:
        gw.add(drifter)
    cfg = AgentConfig(gateway=gw.url, drifter=drifter, token=gw.tokens[drifter], state_dir=state,
                      trusted_keys=[public_pem()], region_id="walnut_grove", durable=False, **kw)
    return Agent(cfg, transport=transport, clock=gw.clock)


def accepted_seqs(gw, drifter) -> list[int]:
    out = []
    with gw.client() as c:
        for ch in c.get("/v1/chunks", params={"limit": 1000}).json():
            if ch["drifter"] == drifter:
                assert not ch["held"], ch
                out += [json.loads(x)["seq"] for x in c.get(f"/v1/chunks/{ch['chunk_id']}/accepted").text.splitlines()]
    return out


def records(gw, drifter) -> list[dict]:
    with gw.client() as c:
        return c.get("/v1/quarantine", params={"drifter": drifter}).json()


def test_garbage_oversize_and_repeated_lines_go_to_quarantine_and_the_rest_once(gw, tmp_path):
    good = fix_lines("fsn-w1", BOOT, 300, start=T0 - timedelta(hours=1))
    oversize = json.dumps({"drifter": "fsn-w1", "boot": BOOT, "seq": 999, "junk": "x" * 20_000})
    log = ["{torn first line"] + good[:50] + ["{garbage"] + good[50:150] + [oversize] + good[150:260] + [good[10], "[1, 2]"] + good[260:]
    state = tmp_path / "state"
    a = agent(gw, "fsn-w1", state, chunk_lines=100, chunk_bytes=16_000)
    path = log_path(a.cfg.log_dir, BOOT, T0 - timedelta(hours=1))
    path.write_text("".join(x + "\n" for x in log))
    res = a.upload_logs()
    assert res.pending == 0 and res.on_board_quarantined == 5
    assert sorted(accepted_seqs(gw, "fsn-w1")) == list(range(300))  # every valid fix, once (no 409 on (boot, 0, 0))
    with gw.client() as c:
        keys = sorted((ch["first_seq"], ch["last_seq"]) for ch in c.get("/v1/chunks", params={"limit": 1000}).json()
                      if ch["drifter"] == "fsn-w1")
    assert keys[0][0] == 0 and all(b[0] == a_[1] + 1 for a_, b in zip(keys, keys[1:]))  # contiguous, never reused
    got = sorted((line["reason"], line["length"]) for r in records(gw, "fsn-w1") for line in r["lines"])
    assert got == sorted([("unparseable", len("{torn first line")), ("unparseable", len("{garbage")),
                          ("oversize", len(oversize)),
                          ("seq_covered", len(good[10])), ("not_a_record", len("[1, 2]"))])
    raw = b"".join(p.read_bytes() for p in sorted((state / "quarantine").glob("*.lines")))
    assert raw == "".join(x + "\n" for x in ["{torn first line", "{garbage", oversize, good[10], "[1, 2]"]).encode()
    by_reason = {line["reason"]: line for r in records(gw, "fsn-w1") for line in r["lines"]}
    assert by_reason["oversize"]["sha256"] == hashlib.sha256(oversize.encode()).hexdigest()
    assert len(by_reason["oversize"]["head"]) <= 256
    with gw.client() as c:
        row = {r["drifter"]: r for r in c.get("/v1/fleet").json()}["fsn-w1"]
    assert row["quarantined_on_board"] == 5
    # a reboot cuts nothing again and uploads nothing twice
    a.close()
    assert agent(gw, "fsn-w1", state, chunk_lines=100, chunk_bytes=16_000).upload_logs().chunks == 0
    assert sorted(accepted_seqs(gw, "fsn-w1")) == list(range(300))


def test_a_refused_chunk_does_not_block_the_chunks_after_it(gw, tmp_path):
    """The gateway's chunk cap (40 kB) is below the agent's (1 MiB): one chunk with a 30 kB
    line is refused (413); it becomes a quarantine record with its key, and the chunks after
    it are checked at once rather than held."""
    lines = fix_lines("fsn-w2", BOOT, 200, start=T0 - timedelta(hours=1))
    fat = json.loads(lines[120])
    fat["note"] = "y" * 30_000
    lines[120] = json.dumps(fat)
    state = tmp_path / "state"
    a = agent(gw, "fsn-w2", state, chunk_lines=50)
    log_path(a.cfg.log_dir, BOOT, T0 - timedelta(hours=1)).write_text("".join(x + "\n" for x in lines))
    res = a.upload_logs()
    assert res.pending == 0 and res.on_board_quarantined == 50
    assert sorted(accepted_seqs(gw, "fsn-w2")) == [s for s in range(200) if not 100 <= s < 150]
    (rec,) = records(gw, "fsn-w2")
    assert (rec["boot"], rec["first_seq"], rec["last_seq"]) == (BOOT, 100, 149) and "413" in rec["detail"]
    assert {line["reason"] for line in rec["lines"]} == {"refused_413"} and len(rec["lines"]) == 50
    (kept,) = (state / "quarantine").glob("*.chunk")
    assert kept.read_bytes() == "".join(x + "\n" for x in lines[100:150]).encode()


def test_a_policy_signed_for_another_region_is_refused(gw, tmp_path):
    publish(gw, {("west", "p0"): pack("west", "p0", version=9, region_id="sacramento_deep_water")}, name="other",
            assignment={"fsn-w5": "west"})
    res = agent(gw, "fsn-w5", tmp_path).sync_policies()
    assert res.status == "rejected" and set(res.rejected.values()) == {"wrong_region"}


def test_rejected_policies_are_reported_and_shown_in_the_fleet(gw, tmp_path):
    ok = {("west", "p0"): pack("west", "p0", version=7)}
    publish(gw, ok, name="ok", assignment={"fsn-w3": "west"})
    a = agent(gw, "fsn-w3", tmp_path)
    assert a.sync_policies().status == "installed"
    old = {("west", "p0"): pack("west", "p0", version=3, seed=4)}
    publish(gw, old, name="old", assignment={"fsn-w3": "west"})
    res = a.sync_policies()
    assert res.status == "rejected"
    sha = hashlib.sha256(old[("west", "p0")]).hexdigest()
    with gw.client() as c:
        row = {r["drifter"]: r for r in c.get("/v1/fleet").json()}["fsn-w3"]
    assert row["rejected"] == {sha: res.rejected[sha]} and "rollback" in res.rejected[sha]


class RecordingStop(threading.Event):
    """The loop's stop event: records each backoff it is asked to sleep, sleeps none."""

    def __init__(self):
        super().__init__()
        self.waits: list[float] = []

    def wait(self, timeout=None):
        self.waits.append(timeout)
        return self.is_set()


def test_run_forever_survives_any_gateway_answer_and_backs_off(tmp_path):
    answers = [httpx.Response(500), httpx.Response(401, json={"detail": "revoked token"}),
               httpx.Response(200, content=b"<html>captive portal</html>"), httpx.Response(404),
               httpx.Response(409, json={"detail": "x"}), httpx.Response(429, headers={"Retry-After": "1"}),
               httpx.Response(200, json={"drifter": "fsn-w4", "generated": "not a time"}), httpx.Response(413)]
    seen = []
    stop = RecordingStop()

    def hostile(request):
        seen.append(request.url.path)
        if len(seen) >= 2 * len(answers):
            stop.set()
        return answers[len(seen) % len(answers)]
    cfg = AgentConfig(gateway="http://127.0.0.1:9", drifter="fsn-w4", token="fsn-w4.x", state_dir=tmp_path,
                      trusted_keys=[public_pem()], region_id="walnut_grove", durable=False, backoff_s=0.01,
                      max_backoff_s=0.5)
    a = Agent(cfg, transport=httpx.MockTransport(hostile))
    log_path(a.cfg.log_dir, BOOT, T0).write_text("".join(x + "\n" for x in fix_lines("fsn-w4", BOOT, 5, start=T0)))
    a.run_forever(stop=stop)  # returns when stopped: nothing the gateway said ended it
    assert len(seen) >= 2 * len(answers)
    assert len(stop.waits) >= len(seen) // 2 - 1  # a backoff after each failed poll (two requests each)
    # the jittered exponential stays under max_backoff_s; the 429's Retry-After (1 s) is longer and honoured
    assert stop.waits.count(1.0) == 2 and all(0 <= w <= 0.5 for w in stop.waits if w != 1.0), stop.waits
    # the 409 set the chunk aside (a 404 or 401 would not have): its bytes stay on board
    (kept,) = [p for p in (tmp_path / "quarantine").iterdir() if p.suffix == ".chunk"]
    assert kept.read_bytes() == "".join(x + "\n" for x in fix_lines("fsn-w4", BOOT, 5, start=T0)).encode()


def test_the_drifter_side_imports_no_shore_dependency():
    """The agent, the client and the protocol's schemas run on the drifter: importing them
    loads neither the gateway's server stack nor any shore package of the project."""
    import subprocess
    import sys
    from pathlib import Path

    code = ("import sys, hardware.agent, hardware.gateway.client, hardware.signed_set; "
            "print(sorted(m for m in ('fastapi', 'starlette', 'sqlalchemy', 'alembic', 'uvicorn', 'tasks', "
            "'flows', 'catalog') if m in sys.modules))")
    root = Path(__file__).parents[1]
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=root,
                       env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"})
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.strip() == "[]"
