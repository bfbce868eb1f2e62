"""Fleet-link load and fault benchmark, on 127.0.0.1: N drifter agent *processes* against one
gateway *process* (``hardware.gateway.server.run``, SQLite WAL, its rate limiters on), the gateway killed
with SIGKILL mid-run and restarted, every fix counted at its source.

Each agent process plays a drifter: its "controller" appends fixes (and now and then a garbage
line) to the boot's log file and counts them as it writes them, before the agent could cut or
delete anything; its real :class:`hardware.agent.Agent` uploads every ``--upload-s`` seconds,
riding out the dead gateway with backoff. At the end every agent drains its outbox and the
benchmark reads back from the gateway (operator API) every accepted fix and every quarantined
line. Last line::

    produced=N collected=N duplicates=0 quarantined=Q lost=0 gateway_kills=K p99_ms=P

``produced``: valid fixes written; ``collected``: fixes the gateway accepted (with repeats);
``duplicates``: collected - distinct; ``quarantined``: lines set aside on board or at the
gateway (the garbage lines); ``lost``: produced fixes not collected; ``p99_ms``: the 99th
percentile of the chunk uploads' request latency (answered requests). ``--quick``: 6 agents,
20 s, 1 kill (about a minute on 2 busy cores); default: 24 agents, 120 s, 3 kills.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timedelta, timezone
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hardware import fixlog  # noqa: E402  (after the path: the benchmark runs from a checkout)
from hardware.agent import Agent, AgentConfig, log_path  # noqa: E402
from hardware.gateway.admin import add_identities, add_identity  # noqa: E402
from hardware.gateway import client as paths  # noqa: E402
from hardware.gateway.client import GatewayClient  # noqa: E402
from hardware.gateway.server import free_port  # noqa: E402

GARBAGE_EVERY = 40  # one unparseable line (a torn write) per this many fixes


class Timed(httpx.BaseTransport):
    """Records the latency of every answered chunk upload (seconds)."""

    def __init__(self):
        self.inner = httpx.HTTPTransport()
        self.latencies: list[float] = []

    def handle_request(self, request):
        t = time.perf_counter()
        r = self.inner.handle_request(request)
        if request.method == "PUT" and "/chunks/" in request.url.path:
            r.read()
            self.latencies.append(time.perf_counter() - t)
        return r


def agent_worker(args) -> None:
    """One drifter process: write fixes at ``--rate`` per second, upload every ``--upload-s``
    seconds, until ``WORK/stop`` exists; then drain and write ``WORK/<drifter>.json``."""
    logging.getLogger("driftnav.agent").setLevel(logging.ERROR)  # the planted garbage would log each line
    work = Path(args.work)
    link = Timed()
    cfg = AgentConfig(gateway=args.url, drifter=args.drifter, token=args.token, state_dir=work / args.drifter,
                      trusted_keys=[], region_id="walnut_grove", backoff_s=0.2, max_backoff_s=2.0)
    agent = Agent(cfg, transport=link)
    (work / f"{args.drifter}.ready").touch()
    while not (work / "go").exists():  # every process started: the clock starts for all at once
        time.sleep(0.05)
    boot = os.urandom(16).hex()
    t0 = datetime.now(timezone.utc)
    path = log_path(cfg.log_dir, boot, t0)
    produced = garbage = seq = 0
    failures = 0
    next_upload = time.monotonic()
    start = time.monotonic()
    with open(path, "ab") as log:
        while not (work / "stop").exists():
            due = int((time.monotonic() - start) * args.rate)
            lines = []
            while seq < due:
                lines.append(fixlog.format_record({
                    "drifter": args.drifter, "boot": boot, "seq": seq, "t": t0 + timedelta(seconds=seq / args.rate),
                    "lat": 38.24, "lon": -121.51, "fix": 1, "mode": "drift"}))
                seq += 1
                produced += 1
                if seq % GARBAGE_EVERY == 0:
                    lines.append('{"drifter": "' + args.drifter + '", torn write')
                    garbage += 1
            if lines:  # counted above as written: the source, before any cut or deletion
                log.write(("\n".join(lines) + "\n").encode())
                log.flush()
            if time.monotonic() >= next_upload:
                try:
                    agent.upload_logs()
                    failures = 0
                except Exception:  # noqa: BLE001  the gateway is down or busy: back off, as run_forever does
                    failures += 1
                next_upload = time.monotonic() + min(2.0, args.upload_s * 2 ** min(failures, 3))
            time.sleep(0.05)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:  # back in port: drain the outbox
        try:
            if agent.upload_logs().pending == 0:
                break
        except Exception:  # noqa: BLE001
            time.sleep(0.5)
    agent.close()
    (work / f"{args.drifter}.json").write_text(json.dumps({
        "produced": produced, "garbage": garbage, "pending": len(agent.pending_chunks()),
        "latencies": link.latencies}))


def start_gateway(db: str, port: int, log) -> subprocess.Popen:
    """The gateway in a process of its own: ``hardware.gateway.server.run``, what ``driftnav
    gateway`` calls, with its default limits, started without the CLI's imports (the whole
    pipeline's: seconds on a busy machine, which a restart after SIGKILL would wait for)."""
    code = f"from hardware.gateway.server import run; run({db!r}, port={port}, log_level='warning')"
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=log, stderr=subprocess.STDOUT,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)))
    for _ in range(600):
        try:
            if httpx.get(f"http://127.0.0.1:{port}{paths.HEALTH}", timeout=1).status_code == 200:
                return proc
        except httpx.TransportError:
            time.sleep(0.05)
    raise RuntimeError("the gateway did not start")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="6 agents, 20 s, 1 gateway kill (about a minute)")
    ap.add_argument("--agents", type=int, help="agent processes (default 24; --quick 6)")
    ap.add_argument("--seconds", type=float, help="seconds of fix production (default 120; --quick 20)")
    ap.add_argument("--kills", type=int, help="SIGKILLs of the gateway (default 3; --quick 1)")
    ap.add_argument("--rate", type=float, default=10.0, help="fixes per second per drifter")
    ap.add_argument("--upload-s", type=float, default=0.5, help="seconds between an agent's uploads")
    ap.add_argument("--agent-worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--work", help=argparse.SUPPRESS)
    ap.add_argument("--url", help=argparse.SUPPRESS)
    ap.add_argument("--drifter", help=argparse.SUPPRESS)
    ap.add_argument("--token", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.agent_worker:
        return agent_worker(args)
    n = args.agents or (6 if args.quick else 24)
    seconds = args.seconds or (20.0 if args.quick else 120.0)
    kills = args.kills if args.kills is not None else (1 if args.quick else 3)
    with tempfile.TemporaryDirectory(prefix="driftnav-bench-fleet-") as tmp:
        work = Path(tmp)
        db = f"sqlite:///{work / 'gateway.db'}"
        operator = add_identity(db, "ops", role="operator")
        names = [f"fsn-{i:03d}" for i in range(n)]
        tokens = add_identities(db, names)
        port = free_port()
        url = f"http://127.0.0.1:{port}"
        log = open(work / "gateway.log", "ab")
        gw = start_gateway(db, port, log)
        workers = [subprocess.Popen([sys.executable, __file__, "--agent-worker", "--work", str(work), "--url", url,
                                     "--drifter", d, "--token", tokens[d], "--rate", str(args.rate),
                                     "--upload-s", str(args.upload_s)], env=dict(os.environ, PYTHONPATH=str(ROOT)))
                   for d in names]
        while not all((work / f"{d}.ready").exists() for d in names):
            if any(w.poll() is not None for w in workers):
                raise RuntimeError("an agent process exited before it was ready")
            time.sleep(0.1)
        (work / "go").touch()
        t_start = time.monotonic()
        kill_at = [seconds * (k + 1) / (kills + 1) for k in range(kills)]
        down_s = []
        for at in kill_at:
            time.sleep(max(0.0, t_start + at - time.monotonic()))
            gw.send_signal(signal.SIGKILL)  # mid-run: uploads in flight, SQLite mid-transaction
            gw.wait()
            t = time.monotonic()
            time.sleep(1.0)
            gw = start_gateway(db, port, log)
            down_s.append(time.monotonic() - t)
        time.sleep(max(0.0, t_start + seconds - time.monotonic()))
        (work / "stop").touch()
        for w in workers:
            w.wait(timeout=300)
        wall = time.monotonic() - t_start
        reports = {d: json.loads((work / f"{d}.json").read_text()) for d in names}
        with GatewayClient(url, operator, timeout=60) as c:
            chunks = c.all_chunks()
            keys = []
            for ch in chunks:
                keys += [(ch.drifter, json.loads(x)["boot"], json.loads(x)["seq"])
                         for x in c.chunk_accepted(ch.chunk_id).splitlines()]
            on_board = 0
            after = 0
            while True:
                recs = c.quarantine(after_id=after, limit=1000)
                if not recs:
                    break
                on_board += sum(len(r.lines) + r.omitted for r in recs)
                after = recs[-1].id
        gw.terminate()
        gw.wait(timeout=30)
        log.close()
        produced = sum(r["produced"] for r in reports.values())
        garbage = sum(r["garbage"] for r in reports.values())
        distinct = len(set(keys))
        quarantined = on_board + sum(ch.quarantined for ch in chunks)
        lat = sorted(x for r in reports.values() for x in r["latencies"])
        p99 = 1000 * lat[min(len(lat) - 1, int(0.99 * len(lat)))] if lat else 0.0
        print(f"{n} agent processes x {seconds:.0f} s at {args.rate:g} fixes/s, gateway process on SQLite WAL "
              f"(rate limiters on), {kills} SIGKILL(s), wall {wall:.1f} s")
        print(f"  {'chunks':>7} {'uploads':>8} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'garbage':>8} "
              f"{'pending':>8} {'down s':>7}")
        print(f"  {len(chunks):>7} {len(lat):>8} {1000 * statistics.median(lat) if lat else 0:>7.0f} {p99:>7.0f} "
              f"{1000 * lat[-1] if lat else 0:>7.0f} {garbage:>8} {sum(r['pending'] for r in reports.values()):>8} "
              f"{' '.join(f'{d:.1f}' for d in down_s) or '-':>7}")
        print(f"produced={produced} collected={len(keys)} duplicates={len(keys) - distinct} quarantined={quarantined} "
              f"lost={produced - distinct} gateway_kills={kills} p99_ms={p99:.0f}")


if __name__ == "__main__":
    main()
