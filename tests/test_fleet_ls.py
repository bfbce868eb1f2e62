"""``driftnav fleet ls`` against a real gateway on 127.0.0.1: the table and the JSON say what
``GET /v1/fleet`` says (last fix, position, mode, battery, installed set, refused policies)."""

from __future__ import annotations

import json
from datetime import timedelta

import pytest
from typer.testing import CliRunner

from fleet_support import T0, Gateway, fix_lines

BOOT = "a1" * 16


@pytest.fixture(scope="module")
def cli():
    from flows import cli as cli_mod

    if not any(getattr(g, "name", None) == "fleet" for g in cli_mod.app.registered_groups):
        cli_mod._mount_catalog()
    return cli_mod.app


def test_fleet_ls_table_and_json(cli, tmp_path, monkeypatch):
    gw = Gateway("sqlite", tmp_path / "gw")
    try:
        for d in ("fsn-01", "fsn-02"):
            gw.add(d)
        lines = fix_lines("fsn-01", BOOT, 5, start=T0 - timedelta(minutes=5))
        with gw.client(gw.tokens["fsn-01"]) as c:
            assert c.put(f"/v1/drifters/fsn-01/chunks/{BOOT}/0/4", content="\n".join(lines).encode()).status_code == 200
            assert c.post("/v1/drifters/fsn-01/status", json={"installed": ["pid-a", "pid-b"], "set_id": 3,
                                                              "rejected": {"ab" * 32: "rollback: version 1 < 5"}}
                          ).status_code == 204
        (tmp_path / "op").write_text(gw.operator + "\n")
        monkeypatch.delenv("DRIFTNAV_GATEWAY_TOKEN", raising=False)
        args = ["fleet", "ls", "--gateway", gw.url, "--token-file", str(tmp_path / "op")]
        r = CliRunner().invoke(cli, args + ["--format", "json"])
        assert r.exit_code == 0, r.output
        rows = {x["drifter"]: x for x in json.loads(r.output)}
        last = json.loads(lines[-1])
        assert rows["fsn-01"]["lat"] == last["lat"] and rows["fsn-01"]["installed"] == ["pid-a", "pid-b"]
        assert rows["fsn-01"]["rejected"] == {"ab" * 32: "rollback: version 1 < 5"}
        assert rows["fsn-02"]["last_fix"] is None
        r = CliRunner().invoke(cli, args)
        assert r.exit_code == 0, r.output
        table = r.output.splitlines()
        (one,) = [x for x in table if x.startswith("fsn-01 ")]
        assert f"{last['lat']:.5f}" in one and " drift " in one and "12.4" in one and one.split()[-4:] == ["3", "2", "1", "0"]
        assert any(x.strip() == f"fsn-01 refused {'ab' * 6}: rollback: version 1 < 5" for x in table)
        r = CliRunner().invoke(cli, ["fleet", "ls", "--gateway", "http://127.0.0.1:9", "--token-file", str(tmp_path / "op")])
        assert r.exit_code == 1 and "--gateway" in r.output and "127.0.0.1:9" in r.output
    finally:
        gw.stop()
