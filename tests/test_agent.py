"""The drifter agent against a real gateway on 127.0.0.1: resumed downloads, on-board
verification (flipped byte, compromised gateway, rollback, expiry, replayed manifest), a real
kill -9 at every install step, store and forward across reboots, five days offline, lost
replies and a gateway restarted mid-upload."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
from datetime import timedelta
from pathlib import Path

import httpx
import pytest

from fleet_support import T0, FlakyLink, Gateway, fix_lines, pack, public_pem, publish, sign_metadata, signing_key
from flows.cli import main as cli_main
from hardware.agent import Agent, AgentConfig, log_path
from tasks.deploy import tuf_repo

ROOT = Path(__file__).parents[1]
STEPS = ("slot_cleared", "file_written", "file_synced", "file_renamed", "set_written", "slot_synced",
         "pointer_written", "switched", "done")


@pytest.fixture(scope="module")
def gw(tmp_path_factory):
    g = Gateway("sqlite", tmp_path_factory.mktemp("gw-agent"))
    yield g
    g.stop()


def make_agent(gw, drifter, state, transport=None, **kw) -> Agent:
    if drifter not in gw.tokens:
        gw.add(drifter)
    kw.setdefault("durable", False)  # the power-cut test (a killed process) runs with fsync on
    cfg = AgentConfig(gateway=gw.url, drifter=drifter, token=gw.tokens[drifter], state_dir=state,
                      trusted_keys=[public_pem()], region_id="walnut_grove", crs="EPSG:32610", **kw)
    return Agent(cfg, transport=transport, clock=gw.clock)


def day_files(variant, version, **kw):
    return {(variant, ph): pack(variant, ph, version=version, seed=i, **kw) for i, ph in enumerate(("p0", "p1"))}


def shas(files):
    return sorted(hashlib.sha256(d).hexdigest() for d in files.values())


class CutDownload(httpx.BaseTransport):
    """Serves the first blob download only up to ``fraction`` of its bytes, then drops the link."""

    def __init__(self, fraction: float):
        self.inner = httpx.HTTPTransport()
        self.fraction = fraction
        self.cut_done = False
        self.ranges: list[str | None] = []
        self.body_bytes = 0

    def handle_request(self, request):
        r = self.inner.handle_request(request)
        if "/v1/blobs/" not in request.url.path:
            return r
        self.ranges.append(request.headers.get("range"))
        data = r.read()
        if not self.cut_done:
            self.cut_done = True
            keep = data[:int(self.fraction * len(data))]
            self.body_bytes += len(keep)

            def stream():
                yield keep
                raise httpx.ReadError("link dropped (test)", request=request)
            return httpx.Response(r.status_code, headers=r.headers, stream=_Iter(stream()), request=request)
        self.body_bytes += len(data)
        return httpx.Response(r.status_code, headers=r.headers, content=data, request=request)


class _Iter(httpx.SyncByteStream):
    def __init__(self, it):
        self.it = it

    def __iter__(self):
        yield from self.it


def test_download_dropped_at_60_percent_then_resumed(gw, tmp_path):
    files = {("east", "p0"): pack("east", "p0", version=3, seed=11)}
    publish(gw, files, name="resume", assignment={"fsn-r1": "east"})
    t = CutDownload(0.6)
    a = make_agent(gw, "fsn-r1", tmp_path, transport=t)
    with pytest.raises(httpx.ReadError):
        a.sync_policies()
    assert a.installed() is None  # nothing installed from a partial file
    data = files[("east", "p0")]
    part = tmp_path / "downloads" / f"{hashlib.sha256(data).hexdigest()}.part"
    assert part.stat().st_size == int(0.6 * len(data))
    res = a.sync_policies()
    assert res.status == "installed" and res.installed == shas(files)
    assert t.ranges == [None, f"bytes={int(0.6 * len(data))}-"]
    assert t.body_bytes == len(data)  # every byte fetched once
    assert not part.exists()


def test_flipped_byte_compromised_gateway_rollback_expiry_and_replayed_manifest(gw, tmp_path):
    good = day_files("west", 20260603)
    publish(gw, good, name="good", assignment={"fsn-v1": "west"})
    a = make_agent(gw, "fsn-v1", tmp_path)
    assert a.sync_policies().status == "installed"
    installed = a.installed()

    def expect_rejected(files, reason, tamper=None, **pub):
        publish(gw, files, assignment={"fsn-v1": "west"}, **pub)
        if tamper:
            tamper()
        res = a.sync_policies()
        assert res.status == "rejected", res
        assert reason in set(res.rejected.values()), res.rejected
        assert a.installed() == installed  # the last good set is still the one in use
        assert len(a.load_policies()) == 2

    # a flipped byte in a served policy: the gateway's copy changed after publication
    newer = day_files("west", 20260604)
    sha = hashlib.sha256(newer[("west", "p1")]).hexdigest()
    from sqlalchemy import text

    from hardware.gateway.db import make_engine

    def flip():
        eng = make_engine(gw.db_url)
        with eng.begin() as c:
            data = bytearray(c.execute(text("select data from blobs where sha256=:s"), {"s": sha}).scalar_one())
            data[len(data) // 2] ^= 0x01
            c.execute(text("update blobs set data=:d where sha256=:s"), {"d": bytes(data), "s": sha})
        eng.dispose()
    expect_rejected(newer, "hash: content does not match its address", tamper=flip, name="flipped")
    # a compromised gateway: bytes changed and re-addressed, so length and hash agree
    forged = dict(newer)
    raw = bytearray(newer[("west", "p0")])
    raw[-3] ^= 0x40
    forged[("west", "p0")] = bytes(raw)
    expect_rejected(forged, "hash_mismatch", name="forged")
    # an older version than the installed one: rollback
    expect_rejected(day_files("west", 20260601), "rollback", name="older")
    # an expired one
    expect_rejected(day_files("west", 20260605, expires=T0 - timedelta(minutes=1), created=T0 - timedelta(days=2)),
                    "expired", name="expired")
    # a replayed (frozen) manifest: older than one already seen
    with gw.client(gw.tokens["fsn-v1"]) as c:
        old_manifest = c.get("/v1/drifters/fsn-v1/manifest").json()
    gw.clock.advance(60)
    a.sync_policies()
    replay = httpx.MockTransport(lambda req: httpx.Response(200, json=old_manifest))
    b = make_agent(gw, "fsn-v1", tmp_path, transport=replay)
    assert b.sync_policies().status == "stale_manifest"
    assert b.installed() == installed
    # a manifest dated 2099 is not believed, so it cannot make the honest ones after it look old
    future = httpx.MockTransport(lambda req: httpx.Response(200, json={**old_manifest, "generated": "2099-01-01T00:00:00Z"}))
    assert make_agent(gw, "fsn-v1", tmp_path, transport=future).sync_policies().status == "stale_manifest"
    assert make_agent(gw, "fsn-v1", tmp_path).sync_policies().status != "stale_manifest"
    assert json.loads((tmp_path / "seen.json").read_text())["manifest"] < "2099"


ZYGOTE = r"""
import os, signal, sys
from datetime import datetime
sys.path.insert(0, {root!r})
from hardware.agent import Agent, AgentConfig
import hardware.policy_file  # imported once here; every forked child starts warm
for line in sys.stdin:
    want, state = line.split()
    pid = os.fork()
    if pid == 0:  # the agent process that loses power at step `want`
        def on_step(name):
            if name == want:
                os.kill(os.getpid(), signal.SIGKILL)
        cfg = AgentConfig(gateway={url!r}, drifter="fsn-k1", token={token!r}, state_dir=state,
                          trusted_keys=[{pub!r}], region_id="walnut_grove")
        Agent(cfg, on_step=on_step, clock=lambda: datetime.fromisoformat({now!r})).sync_policies()
        os._exit(0)
    _, status = os.waitpid(pid, 0)
    print(want, os.WIFSIGNALED(status) and os.WTERMSIG(status), flush=True)
"""


def test_kill_9_at_every_install_step(gw, tmp_path):
    """A real process per step, killed with SIGKILL there (forked from one warm parent process
    so nine power cuts cost one interpreter start-up), then the reboot's view of the state."""
    old = day_files("east", 20260602)
    publish(gw, old, name="k-old", assignment={"fsn-k1": "east"})
    base = tmp_path / "base"
    a = make_agent(gw, "fsn-k1", base)
    assert a.sync_policies().status == "installed"
    a.close()
    new = day_files("east", 20260603, valid_from=T0 - timedelta(hours=2))
    publish(gw, new, name="k-new", assignment={"fsn-k1": "east"})
    for step in STEPS:
        shutil.copytree(base, tmp_path / step)
    code = ZYGOTE.format(root=str(ROOT), url=gw.url, token=gw.tokens["fsn-k1"], pub=public_pem(),
                         now=gw.clock().isoformat())
    p = subprocess.run([sys.executable, "-c", code], input="".join(f"{s} {tmp_path / s}\n" for s in STEPS),
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.split() == [x for s in STEPS for x in (s, str(int(signal.SIGKILL)))], p.stdout
    for step in STEPS:
        b = make_agent(gw, "fsn-k1", tmp_path / step)  # the reboot
        rec = b.installed()
        assert rec is not None, step
        got = sorted(f["sha256"] for f in rec["files"])
        expected = shas(new) if STEPS.index(step) >= STEPS.index("switched") else shas(old)
        assert got == expected, step
        assert len(b.load_policies()) == 2  # complete and verified
        assert b.sync_policies().status in ("installed", "up_to_date")
        assert sorted(f["sha256"] for f in b.installed()["files"]) == shas(new)
        b.close()


def write_log(log_dir: Path, drifter: str, boot: str, n: int, start, period_s: float) -> list[str]:
    lines = fix_lines(drifter, boot, n, start=start, period_s=period_s)
    p = log_path(log_dir, boot, start)
    with open(p, "a") as f:
        f.write("".join(x + "\n" for x in lines))
    return lines


def accepted(gw, drifter):
    out = []
    with gw.client() as c:
        for ch in c.get("/v1/chunks", params={"limit": 1000}).json():
            if ch["drifter"] == drifter:
                out += [json.loads(x) for x in c.get(f"/v1/chunks/{ch['chunk_id']}/accepted").text.splitlines()]
    return out


def test_five_days_offline_reboots_then_reconnect_no_gaps_no_duplicates(gw, tmp_path):
    link = FlakyLink()
    link.down = True
    state = tmp_path / "state"
    a = make_agent(gw, "fsn-o1", state, transport=link, chunk_lines=500)
    start = T0 - timedelta(days=5, hours=1)
    produced = []
    boots = [f"{i:032x}" for i in (1, 2, 3)]
    for day, boot in enumerate(boots):  # three boots over five days, 20 s fixes
        t = start + timedelta(days=day * 5 / 3)
        produced += write_log(state / "log", "fsn-o1", boot, 4000, t, 20.0)
        with pytest.raises(httpx.ConnectError):
            a.upload_logs()
        a.close()
        a = make_agent(gw, "fsn-o1", state, transport=link, chunk_lines=500)  # reboot
    assert len(a.pending_chunks()) == 3 * 8
    link.down, link.lose_every = False, 3  # back in coverage; a third of the replies get lost
    for _ in range(60):
        try:
            res = a.upload_logs()
            if res.pending == 0:
                break
        except httpx.TransportError:
            continue
    assert a.pending_chunks() == []
    got = accepted(gw, "fsn-o1")
    key = lambda r: (r["boot"], r["seq"])  # noqa: E731
    assert sorted(map(key, got)) == sorted(key(json.loads(x)) for x in produced)  # no gap, no duplicate
    assert len(got) == len({key(r) for r in got}) == 12000
    assert sorted((state / "log").iterdir())[:-1] == []  # earlier boots' logs pruned after their acks


class RestartingLink(httpx.BaseTransport):
    """Restarts the gateway around the ``at``-th chunk upload: before it reaches the server
    (``when="before"``) or after the server stored it but before the reply arrives ("after")."""

    def __init__(self, gw, at: int, when: str):
        self.gw, self.at, self.when, self.n = gw, at, when, 0
        self.inner = httpx.HTTPTransport()

    def handle_request(self, request):
        if request.method == "PUT" and "/chunks/" in request.url.path:
            self.n += 1
            if self.n == self.at and self.when == "before":
                self.gw.server.stop()
                try:
                    return self.inner.handle_request(request)
                finally:
                    self.gw.restart()
            r = self.inner.handle_request(request)
            if self.n == self.at and self.when == "after":
                r.read()
                self.gw.restart()
                raise httpx.RemoteProtocolError("gateway restarted before replying (test)", request=request)
            return r
        return self.inner.handle_request(request)


@pytest.mark.parametrize("when", ["before", "after"])
def test_gateway_restarted_mid_upload(gw, tmp_path, when):
    drifter = f"fsn-g{when[0]}"
    state = tmp_path / "state"
    link = RestartingLink(gw, 3, when)
    a = make_agent(gw, drifter, state, transport=link, chunk_lines=100)
    produced = write_log(state / "log", drifter, "e" * 32, 600, T0 - timedelta(hours=2), 2.0)
    with pytest.raises(httpx.TransportError):
        a.upload_logs()
    res = a.upload_logs()
    assert res.pending == 0
    got = accepted(gw, drifter)
    assert [r["seq"] for r in got] == [json.loads(x)["seq"] for x in produced]
    with gw.client() as c:
        mine = [ch for ch in c.get("/v1/chunks", params={"limit": 1000}).json() if ch["drifter"] == drifter]
    assert len(mine) == 6 and sum(ch["quarantined"] for ch in mine) == 0


def test_agent_cli_once(gw, tmp_path, capfd):
    """`driftnav agent --once`: refused before enrolment (no --region, then no --root) with
    nothing written, then enrolled with --region/--crs/--root it installs the set the signed TUF
    metadata lists and uploads the log (that run as a real process, the installed entry point);
    later runs need no --root, and a --region or a root that disagrees with the enrolment is
    refused. The runs other than the install are flows.cli.main in this process (what the entry
    point runs; a ``driftnav`` start is ~4.5 CPU-s, benchmarks/cli_startup.py)."""
    from datetime import datetime, timezone

    now = datetime.now(timezone.utc).replace(microsecond=0)
    gw.add("fsn-c1")
    repo = tmp_path / "tuf"
    root = tuf_repo.init_repo(repo, signing_key())
    files = day_files("west", tuf_repo.next_version(repo), created=now - timedelta(hours=1),
                      expires=now + timedelta(days=1), valid_from=now - timedelta(hours=3),
                      valid_to=now + timedelta(hours=3))   # the drifter's clock is the real one
    publish(gw, files, name="cli", assignment={"fsn-c1": "west"})
    sign_metadata(gw, repo, files, assignment={"fsn-c1": "west"}, now=now)
    token = tmp_path / "token"
    token.write_text(gw.tokens["fsn-c1"] + "\n")
    pub = tmp_path / "signing.pub"
    pub.write_bytes(public_pem())
    state = tmp_path / "state"
    (state / "log").mkdir(parents=True)
    write_log(state / "log", "fsn-c1", "c" * 32, 50, T0 - timedelta(hours=1), 2.0)
    env = dict(os.environ, PYTHONPATH=str(ROOT))

    argv = ["agent", "--gateway", gw.url, "--drifter", "fsn-c1", "--token-file", str(token), "--state", str(state),
            "--pubkey", str(pub), "--once"]

    def agent(*flags):
        capfd.readouterr()
        code = cli_main([*argv, *flags])
        out, err = capfd.readouterr()
        return subprocess.CompletedProcess(argv, code, out, err)
    p = agent("--root", str(root))
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "--region ID" in p.stderr, p.stderr
    p = agent("--region", "walnut_grove", "--crs", "EPSG:32610")
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "--root 1.root.json" in p.stderr, p.stderr
    assert not (state / "enrolment.json").exists() and not (state / "trusted").exists()
    p = subprocess.run([str(Path(sys.executable).parent / "driftnav"), *argv, "--region", "walnut_grove", "--crs",
                        "EPSG:32610", "--root", str(root)], capture_output=True, text=True, timeout=120, env=env)
    assert p.returncode == 0, p.stderr[-2000:]
    line = p.stdout.strip().splitlines()[-1]
    assert line == "policies=installed installed=2 rejected=0 chunks=1 pending=0", line
    assert json.loads((state / "enrolment.json").read_text()) == {"region": "walnut_grove", "crs": "EPSG:32610"}
    assert (state / "trusted" / "root.json").read_bytes() == root.read_bytes()
    installed = json.loads((state / "slots" / (state / "active").read_text().strip() / "set.json").read_text())
    assert sorted(f["sha256"] for f in installed["files"]) == shas(files)
    p = agent()
    assert p.returncode == 0 and p.stdout.strip().splitlines()[-1].startswith("policies=up_to_date"), p.stdout
    p = agent("--region", "sacramento")
    assert p.returncode == 2 and "disagrees" in p.stderr and p.stderr.count("\n") == 1, p.stderr
    other = tmp_path / "other-root.json"
    other.write_bytes(root.read_bytes().replace(b"{", b"{ ", 1))
    p = agent("--root", str(other))
    assert p.returncode == 2 and "enrolled with" in p.stderr and p.stderr.count("\n") == 1, p.stderr


def test_run_forever_backs_off_until_the_link_returns(gw, tmp_path):
    """The polling loop: the link is down for the first 5 requests; tenacity's jittered
    exponential backoff retries until the set is installed and the log uploaded."""
    publish(gw, day_files("east", 20260603), name="loop", assignment={"fsn-l1": "east"})

    class DownFirst(httpx.BaseTransport):
        def __init__(self, n):
            self.n, self.inner, self.calls = n, httpx.HTTPTransport(), 0

        def handle_request(self, request):
            self.calls += 1
            if self.calls <= self.n:
                raise httpx.ConnectError("no coverage (test)", request=request)
            return self.inner.handle_request(request)
    link = DownFirst(5)
    a = make_agent(gw, "fsn-l1", tmp_path, transport=link, backoff_s=0.01, max_backoff_s=0.05, poll_s=0.01)
    write_log(a.cfg.log_dir, "fsn-l1", "d" * 32, 20, T0 - timedelta(minutes=10), 2.0)
    a.run_forever(max_cycles=1)
    assert link.calls > 5 and a.installed() is not None and a.pending_chunks() == []
    assert len(accepted(gw, "fsn-l1")) == 20
