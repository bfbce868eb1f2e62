"""Deploy and the fleet CLI: tokens printed once and stored hashed, the deploy stage skipped with
a note without a gateway, and a real deploy of a day's policies with a mission assignment that
the drifters' manifests then follow (policy_file and deployment assets in the catalog)."""

from __future__ import annotations

import hashlib
from datetime import datetime, timedelta, timezone

import pytest
from typer.testing import CliRunner

from fleet_support import Gateway, operator_env, public_pem, tiny_policy
from hardware.agent import Agent, AgentConfig


@pytest.fixture(scope="module")
def cli():
    from flows import cli as cli_mod

    if not any(getattr(g, "name", None) == "fleet" for g in cli_mod.app.registered_groups):
        cli_mod._mount_catalog()
    return cli_mod.app


def test_fleet_add_revoke_cli(cli, tmp_path):
    db = str(tmp_path / "gw.db")
    r = CliRunner().invoke(cli, ["fleet", "add", "fsn-07", "--db", db])
    assert r.exit_code == 0, r.output
    token = r.output.strip()
    assert token.startswith("fsn-07.") and len(token) > 40
    secret = token.split(".", 1)[1].encode()
    raw = b"".join(p.read_bytes() for p in tmp_path.iterdir())
    assert secret not in raw and hashlib.sha256(secret).hexdigest().encode() in raw  # only the hash is stored
    again = CliRunner().invoke(cli, ["fleet", "add", "fsn-07", "--db", db])
    assert again.exit_code == 2 and "--rotate" in again.output          # bad input (docs: exit codes)
    assert CliRunner().invoke(cli, ["fleet", "revoke", "fsn-07", "--db", db]).output.strip() == "revoked fsn-07"
    r = CliRunner().invoke(cli, ["fleet", "revoke", "fsn-08", "--db", db])
    assert r.exit_code == 2 and "driftnav fleet add fsn-08" in r.output


def test_deploy_skipped_without_gateway(cli, monkeypatch, tmp_path):
    from flows.deploy_steps import SKIP_NOTE, deploy_day

    monkeypatch.delenv("DRIFTNAV_GATEWAY_URL", raising=False)
    assert deploy_day(date="2026-06-03", out=str(tmp_path)) == {"skipped": SKIP_NOTE}
    r = CliRunner().invoke(cli, ["deploy", "--date", "2026-06-03", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "DRIFTNAV_GATEWAY_URL" in r.output


def test_deploy_day_with_mission_assignment(cli, monkeypatch, tmp_path):
    from catalog import Catalog
    from flows.workspace import Workspace
    from tasks.solve.policy import write_policy

    gw = Gateway("sqlite", tmp_path / "gw")
    try:
        for d in ("fsn-01", "fsn-02"):
            gw.add(d)
        ws = Workspace.at(tmp_path / "ws")
        pol = ws.run_dir("walnut_grove", "2026-06-03") / "policies"
        pol.mkdir(parents=True)
        for v in ("east", "west"):
            for i, ph in enumerate(("p0", "p1")):
                write_policy(tiny_policy(v, ph, seed=i, valid_from=datetime.now(timezone.utc) - timedelta(hours=1),
                                         valid_to=datetime.now(timezone.utc) + timedelta(hours=5)), pol / f"{v}-{ph}.nc")
        operator_env(monkeypatch, gw, tmp_path)
        from flows.deploy_steps import deploy_day

        gw.clock.t = datetime.now(timezone.utc)
        res = deploy_day(date="2026-06-03", out=str(ws.root), assignment={"fsn-01": "east", "fsn-02": "west"},
                         mission="split")
        assert res["set"]["files"] == 4 and res["set"]["drifters"] == 2 and res["default_variant"] is None
        assert res["version"] == 2  # the TUF repository's counter: targets v1 was the empty set of its creation
        repo = tmp_path / "tuf"  # next to the signing key
        assert res["tuf"] == "root=1 targets=2 snapshot=2 timestamp=2"
        for d, v in (("fsn-01", "east"), ("fsn-02", "west")):
            with gw.client(gw.tokens[d]) as c:
                m = c.get(f"/v1/drifters/{d}/manifest").json()
            assert m["now"]["variant"] == v and len(m["now"]["files"]) == 2
            assert {f["sha256"] for f in m["now"]["files"]} == {f["sha256"] for f in res["files"] if f["variant"] == v}
        cat = Catalog(ws.catalog_root)
        kinds = cat.sql("SELECT kind, count(*) AS n FROM assets GROUP BY kind").set_index("kind")["n"].to_dict()
        assert kinds.get("policy_file") == 4 and kinds.get("deployment") == 1
        # drifters enrolled with the repository's root install their variant from the signed set
        agents = {}
        for d, v in (("fsn-01", "east"), ("fsn-02", "west")):
            state = tmp_path / "agents" / d
            (state / "trusted").mkdir(parents=True)
            (state / "trusted" / "root.json").write_bytes((repo / "1.root.json").read_bytes())
            agents[d] = Agent(AgentConfig(gateway=gw.url, drifter=d, token=gw.tokens[d], state_dir=state,
                                          trusted_keys=[public_pem()], region_id="walnut_grove", durable=False))
            res_d = agents[d].sync_policies()
            assert res_d.status == "installed", res_d
            assert sorted(res_d.installed) == sorted(f["sha256"] for f in res["files"] if f["variant"] == v)
        # a correction the same day: a higher version, installed (not refused as a rollback)
        r = CliRunner().invoke(cli, ["deploy", "--date", "2026-06-03", "--out", str(ws.root)])
        assert r.exit_code == 0 and r.output.startswith("deployed set=2 ") and "default_variant=east" in r.output
        assert "version=3 " in r.output
        res_d = agents["fsn-02"].sync_policies()  # no assignment now: the default variant, east
        assert res_d.status == "installed"
        assert {f["policy_version"] for f in agents["fsn-02"].installed()["files"]} == {3}
        assert {f["phase"] for f in agents["fsn-02"].installed()["files"]} == {"p0", "p1"}
    finally:
        gw.stop()
