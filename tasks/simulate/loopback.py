"""A whole fleet link on loopback, for the end-to-end test and ``benchmarks/fleet.py``: a
gateway (thread, SQLite), deploy of real policies, N simulated drifters (``tasks.simulate.sim``: the
real controller writing the real fix log) each with a real :class:`hardware.agent.Agent` over a
lossy link, and collect into a catalog, with one collect crashing half-way and rerun.

Everything runs on the simulation's clock (UTC, from the first tide-phase window): the
gateway's "now", the agents' policy checks and the fixes' times agree.
"""

from __future__ import annotations

import random
import time
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np
from scipy.ndimage import distance_transform_edt

from catalog import Catalog
from hardware.agent import Agent, AgentConfig
from hardware.gateway.admin import add_identities, add_identity
from hardware.gateway.app import Limits, create_app
from hardware.gateway.client import GatewayClient
from hardware.gateway.server import BackgroundServer
from hardware.policy_file import generate_keypair
from tasks.assimilate.collect import collect
from tasks.deploy.publish import deploy
from tasks.deploy.target import GatewayTarget
from tasks.simulate.sim import SimConfig, Simulation, drifter_ids, load_flow
from tasks.solve.policy import policy_attrs, read_policy


@dataclass
class LoopbackResult:
    produced: int
    collected: int
    duplicates: int
    quarantined: int
    lost: int
    chunks: int
    dropped_requests: int
    seconds: float

    def line(self) -> str:
        return (f"produced={self.produced} collected={self.collected} duplicates={self.duplicates} "
                f"quarantined={self.quarantined} lost={self.lost}")


class SimulatedCellLink(httpx.BaseTransport):
    """The simulator's model of a drifter's cellular link, a fault-injecting httpx transport:
    each request fails before it is sent with probability ``p_drop``, or after the gateway
    answered (the reply lost, so the request did take effect) with ``p_lost_reply``; ``down`` =
    True drops everything (a dead zone). Deterministic with ``seed``. Written here because the
    harness needs both failure kinds on a real HTTP exchange, which no proxy library gives
    in-process; ``dropped`` counts the injected failures."""

    def __init__(self, p_drop: float = 0.0, p_lost_reply: float = 0.0, seed: int = 0,
                 inner: httpx.BaseTransport | None = None):
        self.p_drop, self.p_lost_reply = p_drop, p_lost_reply
        self.rng = random.Random(seed)
        self.inner = inner or httpx.HTTPTransport()
        self.down = False
        self.dropped = 0

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        if self.down or self.rng.random() < self.p_drop:
            self.dropped += 1
            raise httpx.ConnectError("link down (simulated)", request=request)
        response = self.inner.handle_request(request)
        if self.rng.random() < self.p_lost_reply:
            response.read()
            response.close()
            self.dropped += 1
            raise httpx.ReadError("reply lost (simulated)", request=request)
        return response

    def close(self) -> None:
        self.inner.close()


def release_point(flow):
    """The water cell farthest from land or the grid edge (x, y metres, cell centre): a release
    that is in the water and not at an open boundary."""
    d = distance_transform_edt(np.pad(flow.water, 1))[1:-1, 1:-1]  # beyond the grid counts as land
    iy, ix = np.unravel_index(int(np.argmax(d)), d.shape)
    return flow.x0 + (ix + 0.5) * flow.dx, flow.y0 + (iy + 0.5) * flow.dy


def run_loopback(workdir, *, policy_paths, forecast_path, region, date: str, drifters: int = 20,
                 minutes: float = 20.0, upload_every_s: float = 300.0, p_drop: float = 0.2,
                 p_lost_reply: float = 0.1, seed: int = 0, crash_collect: bool = True) -> LoopbackResult:
    """Run the fleet for ``minutes`` of simulated time; links drop requests with ``p_drop`` and
    lose replies with ``p_lost_reply`` (seeded). Returns the exactly-once accounting."""
    t_start = time.perf_counter()
    work = Path(workdir)
    key, pub = generate_keypair(work / "keys")
    flow = load_flow(forecast_path, region=region)
    start = min(policy_attrs(read_policy(p)).start for p in policy_paths)
    holder = {"now": start}
    clock = lambda: holder["now"]  # noqa: E731  the simulation's clock, shared
    db = f"sqlite:///{work / 'gateway.db'}"
    operator = add_identity(db, "ops", role="operator")
    ids = drifter_ids(drifters)
    tokens = add_identities(db, ids)
    server = BackgroundServer(create_app(db, limits=Limits(rate=50.0, burst=200), clock=clock)).start()
    rng = random.Random(seed)
    try:
        target = GatewayTarget(server.url, operator)
        deploy(policy_paths, date=date, out_dir=work / "deploy", target=target, signing_key=key, published=start)
        links = {d: SimulatedCellLink(p_drop=p_drop, p_lost_reply=p_lost_reply, seed=rng.randrange(2**31)) for d in ids}
        agents = {d: Agent(AgentConfig(gateway=server.url, drifter=d, token=tokens[d], state_dir=work / "agents" / d,
                                       trusted_keys=[pub.read_bytes()], region_id=region.region_id, durable=False),
                           transport=links[d], clock=clock) for d in ids}
        for d, a in agents.items():  # the morning sync, links dropping
            for _ in range(200):
                try:
                    if a.sync_policies().status in ("installed", "up_to_date"):
                        break
                except (httpx.TransportError, RuntimeError):
                    continue
            else:
                raise RuntimeError(f"{d} could not install its policies in 200 tries")
        policies = {d: [p.read_bytes() for p in a.installed_files()] for d, a in agents.items()}
        cfg = SimConfig(start=start, hours=minutes / 60.0, drifters=drifters, release=release_point(flow),
                        release_radius_m=10.0, seed=seed)
        sim = Simulation(flow, policies, cfg, trusted_keys=[pub.read_bytes()], ids=ids,
                         log_dirs={d: a.cfg.log_dir for d, a in agents.items()}, region_id=region.region_id)
        cat_root = work / "catalog"
        crashed = not crash_collect
        steps = int(round(minutes * 60.0 / upload_every_s))
        for k in range(steps):
            sim.step(upload_every_s)
            holder["now"] = sim.now
            for a in agents.values():
                try:
                    a.upload_logs()
                except (httpx.TransportError, RuntimeError):
                    pass  # link down: the chunks wait in the outbox
            if k == steps // 2 and not crashed:  # a collect that dies after registering, then reruns
                def crash(_ids):
                    raise KeyboardInterrupt("collect killed (test)")
                try:
                    collect(target, cat_root, region=region, after_register=crash, page=40)
                except KeyboardInterrupt:
                    crashed = True
                collect(target, cat_root, region=region, page=40)
        sim.close()
        for link in links.values():  # the drifters come back to port: the last chunks get through
            link.p_drop = link.p_lost_reply = 0.0
        for a in agents.values():
            a.upload_logs()
            a.close()
        collect(target, cat_root, region=region)
        produced = sum(p.read_bytes().count(b"\n") for a in agents.values() for p in a.cfg.log_dir.glob("*.jsonl"))
        df = Catalog(cat_root).sql("SELECT drifter, boot_id, seq FROM fixes") if produced else None
        with GatewayClient(server.url, operator) as c:
            chunks = c.all_chunks()
        quarantined = sum(ch.quarantined for ch in chunks)
        collected = len(df)
        distinct = len(df.drop_duplicates()) if collected else 0
        return LoopbackResult(produced=produced, collected=collected, duplicates=collected - distinct,
                              quarantined=quarantined, lost=produced - distinct - quarantined, chunks=len(chunks),
                              dropped_requests=sum(link.dropped for link in links.values()),
                              seconds=time.perf_counter() - t_start)
    finally:
        server.stop()
