"""A daily run of today with a real gateway (loopback HTTP, SQLite): the policies are published
and the run says so in one line on stdout, in its result and in its Prefect artifact, with the
set, the number of files (variants x phases solved) and of drifters (those registered at the
gateway); the signed files are in the catalog, derived from the policies they pack. A rerun with
``--no-deploy --format json`` publishes nothing more and says why in its JSON summary."""

from __future__ import annotations

import json
from datetime import datetime, timezone

import pytest
from fleet_support import Gateway, operator_env, tiny_policy

pytestmark = pytest.mark.usefixtures("prefect_harness")


def test_todays_daily_deploys_and_says_so(tmp_path, monkeypatch, capfd):
    from prefect.artifacts import Artifact

    from catalog import Catalog
    from flows.cli import main
    from flows.deploy_steps import today_in
    from tasks.ingest.region import RegionConfig, default_region_path

    today = today_in(RegionConfig.load(default_region_path()).timezone)
    gw = Gateway("sqlite", tmp_path / "gw")
    try:
        gw.clock.t = datetime.now(timezone.utc)
        for d in ("fsn-01", "fsn-02"):
            gw.add(d)
        operator_env(monkeypatch, gw, tmp_path)
        ws = tmp_path / "ws"
        argv = ["daily", "--date", today, "--resolution", "20", "--clock-windows", "2", "--variant", "east",
                "--workspace", str(ws)]
        capfd.readouterr()
        code = main(argv)
        out, err = capfd.readouterr()
        assert code == 0, err[-3000:]
        last = out.strip().splitlines()[-1]
        with gw.client() as c:
            sets = c.get("/v1/policy-sets").json()
        (s,) = sets
        assert last == f"deployed: set={s['id']} files=2 drifters=2"        # east x 2 windows; 2 drifters added
        assert f"**Deploy:** `{last}`" in Artifact.get("daily-summary").data
        cat = Catalog(str(ws / "catalog"))
        files = cat.search(kind="policy_file")
        policies = set(cat.search(kind="policy")["id"])
        assert len(files) == 2 and len(cat.search(kind="deployment")) == 1
        for fid in files["id"]:
            parents = cat.lineage(fid)
            assert set(parents[parents["depth"] == 1]["id"]) <= policies and len(parents[parents["depth"] == 1]) == 1

        code = main(argv + ["--no-deploy", "--format", "json"])
        out, err = capfd.readouterr()
        assert code == 0, err[-3000:]
        summary = json.loads(out)
        assert summary["deploy"]["line"] == "deploy skipped: --no-deploy" and summary["date"] == today
        assert len(cat.search(kind="deployment")) == 1
    finally:
        gw.stop()


def test_deploy_of_a_past_day_is_refused_before_signing(tmp_path, monkeypatch):
    """``driftnav deploy --date 2026-06-03`` (the README's date) months later: its files would
    expire before a drifter installs them, so deploy says so in one line (exit 2) before it
    signs or contacts anything (the gateway's port is closed)."""
    from typer.testing import CliRunner

    from flows import cli as cli_mod
    from flows.deploy_steps import deploy_day
    from flows.workspace import Workspace
    from tasks.deploy.target import DeployConfigError
    from tasks.solve.policy import write_policy

    ws = Workspace.at(tmp_path / "ws")
    pol = ws.run_dir("walnut_grove", "2026-06-03") / "policies"
    pol.mkdir(parents=True)
    write_policy(tiny_policy("east", "p0"), pol / "east-p0.nc")  # windows end 2026-06-03 15:00 UTC
    monkeypatch.setenv("DRIFTNAV_GATEWAY_URL", "http://127.0.0.1:9")
    monkeypatch.setenv("DRIFTNAV_GATEWAY_TOKEN", "op.never-used")
    monkeypatch.setenv("DRIFTNAV_SIGNING_KEY", str(tmp_path / "no-key-needed"))
    with pytest.raises(DeployConfigError, match=r"^the policies of 2026-06-03 expired at 2026-06-04 03:00 UTC"):
        deploy_day(date="2026-06-03", out=str(ws.root))
    cli_mod._mount_catalog()
    r = CliRunner().invoke(cli_mod.app, ["deploy", "--date", "2026-06-03", "--out", str(ws.root)])
    assert r.exit_code == 2 and "a past day is not deployed" in r.output
    assert not (ws.run_dir("walnut_grove", "2026-06-03") / "deploy").exists()
