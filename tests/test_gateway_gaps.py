"""Chunks of one boot arriving out of order over real HTTP (SQLite): a chunk ahead of a gap is
held, not judged, and checked in seq order once the gap fills, by the missing chunk or by the
drifter's record that it gave that chunk up; collect never sees a held chunk."""

from __future__ import annotations

import json
from datetime import timedelta

from fleet_support import T0, Gateway, fix_lines
from hardware.gateway.client import quarantine_key

BOOT = "c" * 32


def body(lines, a, b):
    return "".join(x + "\n" for x in lines[a:b + 1]).encode()


def test_out_of_order_chunks_are_accepted_once_the_gap_fills(tmp_path):
    gw = Gateway("sqlite", tmp_path)
    try:
        gw.add("fsn-q1")
        lines = fix_lines("fsn-q1", BOOT, 60, start=T0 - timedelta(hours=1))
        url = f"/v1/drifters/fsn-q1/chunks/{BOOT}/{{}}/{{}}"
        with gw.client(gw.tokens["fsn-q1"]) as c, gw.client() as op:
            late = c.put(url.format(10, 19), content=body(lines, 10, 19)).json()
            assert late["held"] is True and late["accepted"] == 0
            assert op.get("/v1/chunks", params={"collected": False}).json() == []  # not ready for collect
            first = c.put(url.format(0, 9), content=body(lines, 0, 9)).json()
            assert (first["held"], first["accepted"], first["quarantined"]) == (False, 10, 0)
            ready = {ch["first_seq"]: ch for ch in op.get("/v1/chunks", params={"collected": False}).json()}
            assert sorted(ready) == [0, 10] and ready[10]["accepted"] == 10 and not ready[10]["held"]
            # the repeat of the once-held chunk answers its final receipt
            again = c.put(url.format(10, 19), content=body(lines, 10, 19))
            assert again.headers["x-duplicate"] == "1" and again.json()["accepted"] == 10
            # 20..29 never comes (the drifter gave it up); 30..39 waits until the drifter says so
            assert c.put(url.format(30, 39), content=body(lines, 30, 39)).json()["held"] is True
            record = {"log": "x.jsonl", "start": 100, "end": 200, "boot": BOOT, "first_seq": 20, "last_seq": 29,
                      "detail": "gateway refused PUT: 413", "lines": [], "omitted": 10}
            key = quarantine_key("x.jsonl", 100, 200, "refused")
            r = c.put(f"/v1/drifters/fsn-q1/quarantine/{key}", json=record)
            assert r.status_code == 200 and r.json()["lines"] == 10
            assert c.put(f"/v1/drifters/fsn-q1/quarantine/{key}", json=record).status_code == 200  # stored once
            assert c.put(f"/v1/drifters/fsn-q1/quarantine/{key}", json={**record, "omitted": 9}).status_code == 409
            ready = {ch["first_seq"]: ch for ch in op.get("/v1/chunks", params={"collected": False}).json()}
            assert sorted(ready) == [0, 10, 30] and ready[30]["accepted"] == 10
            seqs = [json.loads(x)["seq"] for k in sorted(ready)
                    for x in op.get(f"/v1/chunks/{ready[k]['chunk_id']}/accepted").text.splitlines()]
            assert seqs == list(range(20)) + list(range(30, 40))  # each once, none judged out_of_order
            assert op.get("/v1/quarantine", params={"drifter": "fsn-q1"}).json()[0]["omitted"] == 10
    finally:
        gw.stop()
