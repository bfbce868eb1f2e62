"""Collect, exactly once: chunks accepted by a real gateway into the catalog (log_chunk assets,
then fixes rows with lineage), with a crash between the two catalog steps and a crash after the
catalog but before the gateway heard back; every rerun adds nothing twice."""

from __future__ import annotations

from datetime import timedelta

import httpx
import pytest
from fleet_support import T0, Gateway, fix_lines


class FailMarkOnce(httpx.BaseTransport):
    def __init__(self):
        self.inner, self.failed = httpx.HTTPTransport(), False

    def handle_request(self, request):
        if request.url.path == "/v1/chunks/collected" and not self.failed:
            self.failed = True
            raise httpx.ConnectError("link down before the mark (test)", request=request)
        return self.inner.handle_request(request)


def test_collect_exactly_once_across_crashes(tmp_path):
    from catalog import Catalog
    from tasks.assimilate.collect import collect
    from tasks.deploy.target import GatewayTarget
    from tasks.ingest.region import RegionConfig, default_region_path

    region = RegionConfig.load(default_region_path())
    gw = Gateway("sqlite", tmp_path / "gw")
    try:
        gw.add("fsn-01")
        boot = "a" * 32
        lines = fix_lines("fsn-01", boot, 90, start=T0 - timedelta(hours=2))
        lines[40] = lines[40].replace('"mode":"drift"', '"mode":"sideways"')  # quarantined at the gateway
        with gw.client(gw.tokens["fsn-01"]) as c:
            for k in range(3):
                part = lines[30 * k:30 * (k + 1)]
                r = c.put(f"/v1/drifters/fsn-01/chunks/{boot}/{30 * k}/{30 * k + 29}", content="\n".join(part).encode())
                assert r.status_code == 200
        target = GatewayTarget(gw.url, gw.operator)
        root = tmp_path / "catalog"

        def crash(ids):
            raise KeyboardInterrupt("collect killed between the catalog steps (test)")
        with pytest.raises(KeyboardInterrupt):
            collect(target, root, region=region, after_register=crash, page=2)
        with pytest.raises(httpx.ConnectError):
            collect(target, root, region=region, transport=FailMarkOnce())
        res = collect(target, root, region=region)
        assert res.chunks == 3  # nothing was marked before: all three come again
        again = collect(target, root, region=region)
        assert again.chunks == 0
        cat = Catalog(root)
        df = cat.sql("SELECT boot_id, seq FROM fixes ORDER BY seq")
        assert list(df["seq"]) == [s for s in range(90) if s != 40]  # every accepted fix once
        assert res.quarantined_at_gateway == 1
        n_chunks = cat.sql("SELECT count(*) AS n FROM assets WHERE kind = 'log_chunk'")["n"].iloc[0]
        assert n_chunks == 3
        parents = cat.sql("SELECT DISTINCT l.parent_id FROM lineage l JOIN assets a ON a.id = l.asset_id "
                          "WHERE a.kind = 'fixes'")
        assert len(parents) == 3  # the fixes derive from the three chunks
    finally:
        gw.stop()
