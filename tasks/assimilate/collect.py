"""Collect: the log chunks the gateway accepted since the last collection -> the catalog
(kind ``log_chunk``, then rows of the ``fixes`` table), exactly once.

Exactly once without a cursor of our own: the gateway marks a chunk collected only when collect
tells it to, after the chunk is in the catalog. ``register_bytes`` of the same accepted lines
gives the same ``log_chunk`` id (no second row), and a chunk's fixes are appended only if no
``fixes`` asset derives from that log_chunk yet (lineage), in one catalog transaction per page
of chunks. A collect that crashes anywhere is simply run again.

The fixes table is built by assimilation's parser (``tasks.assimilate.parse.parse_logs``, the
one reader of the fix log); rows it quarantines (none, normally: the gateway already applied
the same line rules) are counted in the result, never dropped silently.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import httpx

from catalog import Catalog
from hardware.gateway.client import GatewayClient
from tasks.assimilate.parse import parse_logs
from tasks.assimilate.register import append_chunk_fixes, register_gateway_chunks
from tasks.ingest.region import RegionConfig

PAGE = 200


@dataclass
class CollectResult:
    chunks: int = 0
    lines: int = 0
    fixes: int = 0
    quarantined_at_gateway: int = 0
    quarantined_at_parse: int = 0
    log_chunk_ids: list[str] = field(default_factory=list)
    fixes_ids: list[str] = field(default_factory=list)

    def line(self) -> str:
        return (f"collected chunks={self.chunks} fixes={self.fixes} "
                f"quarantined={self.quarantined_at_gateway + self.quarantined_at_parse}")


def collect(target, catalog_root, *, region, known_drifters=None, transport: httpx.BaseTransport | None = None,
            after_register=None, page: int = PAGE) -> CollectResult:
    """Pull every uncollected chunk from the gateway ``target`` (``tasks.deploy.publish.
    GatewayTarget``) into the catalog at ``catalog_root``. ``region``: RegionConfig or config
    path (CRS of the fixes' x/y, metres). Works a page of chunks at a time: their ``log_chunk``
    assets in one catalog transaction, then the fixes of those not yet in the fixes table in a
    second (one ``append_fixes``), then the gateway marks them collected. ``after_register(ids)``
    is called between the two catalog steps (the tests put a crash there)."""
    reg = region if isinstance(region, RegionConfig) else RegionConfig.load(region)
    cat = Catalog(catalog_root)
    res = CollectResult()
    with GatewayClient(target.url, target.token, transport=transport, timeout=60) as c:
        after = 0
        while True:
            infos = [info.model_dump(mode="json") for info in c.chunks(collected=False, after_id=after, limit=page)]
            if not infos:
                break
            after = infos[-1]["chunk_id"]
            bodies = [c.chunk_accepted(info["chunk_id"]) for info in infos]
            ids = register_gateway_chunks(cat, [(info["drifter"], _props(info), data)
                                                for info, data in zip(infos, bodies)], region_id=reg.region_id)
            if after_register is not None:
                after_register(ids)
            done = chunks_with_fixes(cat, ids)
            todo = [(i, info, data) for i, info, data in zip(ids, infos, bodies) if i not in done]
            if todo:
                parsed = parse_logs([(_name(info), data) for _, info, data in todo], region=reg,
                                    known_drifters=known_drifters)
                if len(parsed.fixes):
                    res.fixes_ids += append_chunk_fixes(cat, parsed.fixes, todo, crs=reg.crs)
                res.fixes += len(parsed.fixes)
                res.quarantined_at_parse += len(parsed.quarantined)
            c.mark_collected([info["chunk_id"] for info in infos])
            res.log_chunk_ids += ids
            res.chunks += len(infos)
            res.lines += sum(info["accepted"] for info in infos)
            res.quarantined_at_gateway += sum(info["quarantined"] for info in infos)
    return res


def _name(info) -> str:
    return f"{info['drifter']}_{info['boot']}_{info['first_seq']}-{info['last_seq']}"


def _props(info) -> dict:
    return {k: info[k] for k in ("chunk_id", "boot", "first_seq", "last_seq", "received", "accepted",
                                 "quarantined", "reasons")}


def chunks_with_fixes(cat, chunk_ids) -> set[str]:
    """The log_chunk ids among ``chunk_ids`` that some fixes asset already derives from."""
    if not chunk_ids:
        return set()
    marks = ",".join("?" * len(chunk_ids))
    df = cat.sql(f"SELECT DISTINCT l.parent_id FROM lineage l JOIN assets a ON a.id = l.asset_id "
                 f"WHERE a.kind = 'fixes' AND l.parent_id IN ({marks})", list(chunk_ids))
    return set(df["parent_id"])
