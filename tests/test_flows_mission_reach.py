"""``driftnav mission FILE`` with ``reaches:`` for one of its two drifters, today, with a real
gateway (loopback HTTP, SQLite): the deploy line says how many reach files the set holds, the
catalog has them (derived from the policies they cut), and each drifter's agent, enrolled with
the TUF root the deploy made, installs its own files: fsn-01 its reach files, fsn-02 the whole
ones. Kept small: 20 m cells (the coarsest the region checks pass), one clock window, one path variant."""

from __future__ import annotations

import re
from datetime import datetime, timezone

import pytest
import yaml
from fleet_support import Gateway, operator_env, public_pem

from hardware.agent import Agent, AgentConfig

pytestmark = pytest.mark.usefixtures("prefect_harness")

X0, Y0 = 628900.0, 4232300.0  # the embedded region's grid origin (metres, EPSG:32610)
ROUTE = [[X0 + 50.0, Y0 + 1010.0], [X0 + 810.0, Y0 + 1130.0]]  # along the east-west channel


def test_a_mission_with_a_reach_deploys_it_to_its_drifter_only(tmp_path, monkeypatch, capfd):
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
        key = operator_env(monkeypatch, gw, tmp_path)
        mission = tmp_path / "reach.yaml"
        mission.write_text(yaml.safe_dump({
            "name": "reach", "date": today, "assignments": {"west": ["fsn-01", "fsn-02"]},
            "reaches": {"fsn-01": {"route": ROUTE, "half_width_m": 30.0, "tile": 16}}}))
        ws = tmp_path / "ws"
        capfd.readouterr()
        code = main(["mission", str(mission), "--resolution", "20", "--clock-windows", "1", "--workspace", str(ws)])
        out, err = capfd.readouterr()
        assert code == 0, err[-3000:]
        with gw.client() as c:
            (s,) = c.get("/v1/policy-sets").json()
        assert s["reaches"] == {"fsn-01": 1} and s["files"] == 2  # west x 1 window, whole + fsn-01's reach
        assert re.search(rf"^deployed: set={s['id']} files=2 drifters=2 reach_files=1$", out, re.M), out[-2000:]
        cat = Catalog(str(ws / "catalog"))
        files = cat.search(kind="policy_file")
        (policy,) = cat.search(kind="policy")["id"]
        assert len(files) == 2
        for fid in files["id"]:
            parents = cat.lineage(fid)
            assert list(parents[parents["depth"] == 1]["id"]) == [policy]
        installed = {}
        for d in ("fsn-01", "fsn-02"):
            state = tmp_path / "agents" / d
            (state / "trusted").mkdir(parents=True)
            (state / "trusted" / "root.json").write_bytes((key.parent / "tuf" / "1.root.json").read_bytes())
            a = Agent(AgentConfig(gateway=gw.url, drifter=d, token=gw.tokens[d], state_dir=state,
                                  trusted_keys=[public_pem()], region_id="walnut_grove", durable=False))
            r = a.sync_policies()
            assert r.status == "installed", r
            (p,) = a.load_policies()
            installed[d] = (r.installed, p)
        reach, whole = installed["fsn-01"][1], installed["fsn-02"][1]
        assert installed["fsn-01"][0] != installed["fsn-02"][0]
        assert reach.header["reach"]["drifter"] == "fsn-01" and "reach" not in whole.header
        assert reach.policy_id != whole.policy_id and reach.header["reach"]["of_policy_id"] == whole.policy_id
        assert 0 < int((~reach.avoid).sum()) < int((~whole.avoid).sum())
    finally:
        gw.stop()
