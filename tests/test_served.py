"""The served deployments for real (issue 11 §1): a ``prefect server start`` on 127.0.0.1, the
``driftnav serve`` command as a subprocess, flow runs of the served ``daily`` and ``mission``
deployments created through the REST API exactly as the server's scheduler creates the cron's
runs, each Completed with its policies in the catalog, the serve host set up with a
``driftnav gateway`` process (its URL, operator token and signing key in the environment); two
days in a row with real agents between them; ``prefect deploy --all`` from
prefect.yaml against the same server; and a run killed with SIGKILL, marked Crashed and cleaned
up by the next run. The one heavy end-to-end file (coarse grid; the Prefect server is the test
session's, which the harness's flow tests use too, in the same xdist group).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from datetime import date, datetime, timedelta, timezone
from pathlib import Path
from zoneinfo import ZoneInfo

import httpx
import numpy as np
import pytest
from pyproj import Transformer

from fleet_support import private_pem, public_pem
from flows.cli import main as cli_main
from flows.deploy_steps import today_in
from flows.zombies import ZOMBIE_AUTOMATION
from hardware import fixlog
from hardware.agent import Agent, load_config, log_path
from hardware.gateway.admin import add_identity
from hardware.gateway.client import HEALTH
from hardware.policy_file import read_header
from tasks.grid import Grid
from tasks.ingest.inputs import read_inputs
from tasks.ingest.region import RegionConfig, default_region_path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
SMALL = {"resolution": 20.0, "clock_windows": 2, "date": "2026-06-03", "progress": False}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def tail(path: Path, n: int = 40) -> str:
    return "\n".join(path.read_text(errors="replace").splitlines()[-n:]) if path.exists() else ""


class RetryBusy(httpx.HTTPTransport):
    """Retries 429/502/503 with back-off, as Prefect's own client does: a Prefect server on
    SQLite answers 503 while its database is locked by a write, which happens on a busy machine."""

    def handle_request(self, request):
        for attempt in range(6):
            response = super().handle_request(request)
            if response.status_code not in (429, 502, 503) or attempt == 5:
                return response
            response.close()
            time.sleep(0.25 * 2 ** attempt)


class Served:
    """``driftnav gateway`` and ``driftnav serve`` in subprocesses on the session's Prefect server
    (conftest's ``prefect_server``, a real ``prefect server start``), and a REST client for it."""

    def __init__(self, tmp: Path, api: str):
        self.tmp = tmp
        self.api = api
        self.env = {k: v for k, v in os.environ.items() if not k.startswith(("DRIFTNAV_", "PREFECT_"))}
        self.env.update(PREFECT_HOME=str(tmp / "prefect-home"), PREFECT_API_URL=self.api,
                        PREFECT_SERVER_ANALYTICS_ENABLED="false", PREFECT_LOGGING_LEVEL="INFO",
                        PREFECT_RUNNER_POLL_FREQUENCY="1")  # the runner looks for new runs every 1 s, not 10
        self.procs: list[subprocess.Popen] = []
        self.http = httpx.Client(base_url=self.api, timeout=10.0, transport=RetryBusy())

    def start(self, name: str, *args: str, cwd: Path = ROOT) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "wb")
        p = subprocess.Popen(args, cwd=cwd, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                             start_new_session=True)
        self.procs.append(p)
        return p

    def wait_for(self, what: str, check, timeout: float, log: str) -> object:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                got = check()
                if got:
                    return got
            except httpx.HTTPError:
                pass
            time.sleep(0.25)
        raise AssertionError(f"{what} not seen within {timeout} s; log:\n{tail(self.tmp / log)}")

    def deployment(self, flow: str, name: str) -> dict | None:
        r = self.http.get(f"/deployments/name/{flow}/{name}")
        return r.json() if r.status_code == 200 else None

    def run_deployment(self, flow: str, name: str, parameters: dict, timeout: float = 60.0) -> dict:
        """Create a flow run of a deployment (what the scheduler does when the cron fires) and
        wait for a terminal state."""
        dep = self.deployment(flow, name)
        assert dep, f"deployment {flow}/{name} is not registered"
        r = self.http.post(f"/deployments/{dep['id']}/create_flow_run", json={"parameters": parameters})
        r.raise_for_status()
        run_id = r.json()["id"]
        return self.wait_run(run_id, timeout)

    def wait_run(self, run_id: str, timeout: float) -> dict:
        def terminal():
            fr = self.http.get(f"/flow_runs/{run_id}").json()
            return fr if fr["state"]["type"] in ("COMPLETED", "FAILED", "CRASHED", "CANCELLED") else None

        return self.wait_for(f"flow run {run_id} finished", terminal, timeout, "serve.log")

    def start_gateway(self) -> None:
        """A ``driftnav gateway`` process on a free 127.0.0.1 port (SQLite), its operator token
        and the fleet's signing key in the environment every later process gets, as an operator
        sets up the host that runs ``driftnav serve`` (docs/fleet.md)."""
        self.gw_db = f"sqlite:///{self.tmp / 'gateway.db'}"
        self.gw_url = f"http://127.0.0.1:{free_port()}"
        port = self.gw_url.rsplit(":", 1)[1]
        self.start("gateway", str(BIN / "driftnav"), "gateway", "--db", self.gw_db, "--port", port)
        with httpx.Client() as http:   # one client for the wait (a bare httpx.get loads the CA bundle each time)
            self.wait_for("gateway health", lambda: http.get(f"{self.gw_url}{HEALTH}").status_code == 200, 60,
                          "gateway.log")
        (self.tmp / "operator.token").write_text(add_identity(self.gw_db, "ops", role="operator") + "\n")
        keys = self.tmp / "keys"
        keys.mkdir()
        (keys / "signing.key").write_bytes(private_pem())
        (keys / "signing.pub").write_bytes(public_pem())
        self.env.update(DRIFTNAV_GATEWAY_URL=self.gw_url, DRIFTNAV_GATEWAY_TOKEN_FILE=str(self.tmp / "operator.token"),
                        DRIFTNAV_SIGNING_KEY=str(keys / "signing.key"))

    def stop(self) -> None:
        """SIGKILL: the gateway's database and the workspaces are throw-away (the Prefect server
        is the session's, stopped at its end)."""
        self.http.close()
        for p in self.procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
            p.wait()


@pytest.fixture(scope="module")
def served(tmp_path_factory, prefect_server):
    tmp = tmp_path_factory.mktemp("served")
    s = Served(tmp, prefect_server)
    try:
        s.start_gateway()
        for auto in s.http.post("/automations/filter", json={"automations": {"name": {"any_": [ZOMBIE_AUTOMATION]}}}).json():
            s.http.delete(f"/automations/{auto['id']}").raise_for_status()   # the harness's flow runs installed it
        s.start("serve", str(BIN / "driftnav"), "serve")
        s.wait_for("served deployments",
                   lambda: all(s.deployment(f, f) for f in ("daily", "mission", "assimilate")), 60, "serve.log")
        yield s
    finally:
        s.stop()


def policies_in(catalog_root: Path):
    from catalog import Catalog

    return Catalog(str(catalog_root)).search(kind="policy")


def killed_writer(final: Path) -> Path:
    """A real writer (catalog.atomic.atomic_output) killed with SIGKILL mid-write: returns the
    temporary file it leaves behind."""
    code = ("import sys, time; from catalog.atomic import atomic_output\n"
            "with atomic_output(sys.argv[1], '.png') as tmp:\n"
            "    print(tmp, flush=True); time.sleep(120)\n")
    p = subprocess.Popen([sys.executable, "-c", code, str(final)], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    tmp = Path(p.stdout.readline().strip())
    p.kill()
    p.wait()
    assert tmp.exists() and tmp.stat().st_size == 0 and tmp.name.startswith(f".{final.name}.")
    return tmp


def test_killed_run_is_crashed_and_cleaned_by_the_next_cron_run(served):
    """A ``driftnav daily`` killed with SIGKILL stays Running in Prefect; the next run of the
    served ``daily`` deployment (as the cron fires it) marks it Crashed, removes the temporary
    files of interrupted writers, and completes with its policies in the catalog."""
    ws = served.tmp / "ws"
    killed = served.start("killed", str(BIN / "driftnav"), "daily", "--date", SMALL["date"], "--resolution", "20",
                          "--clock-windows", "2", "--variant", "east", "--out", str(ws))
    lease = served.wait_for("the killed run's lease", lambda: sorted((ws / "runs").glob("*.json")), 60,
                            "killed.log")[0]
    os.killpg(killed.pid, signal.SIGKILL)
    assert killed.wait(10) == -signal.SIGKILL
    killed_id, killed_pid = lease.stem, json.loads(lease.read_text())["pid"]
    assert killed_pid == killed.pid
    assert served.http.get(f"/flow_runs/{killed_id}").json()["state"]["type"] == "RUNNING"
    leftover = killed_writer(ws / "work" / "walnut_grove" / SMALL["date"] / "policies" / "policy_x.png")

    run = served.run_deployment("daily", "daily", {**SMALL, "variants": ["east"], "workspace": str(ws)})
    assert run["state"]["type"] == "COMPLETED", f"{run['state']}\n{tail(served.tmp / 'serve.log')}"
    state = served.http.get(f"/flow_runs/{killed_id}").json()["state"]
    assert state["type"] == "CRASHED" and f"process {killed_pid} on {socket.gethostname()}" in state["message"]
    assert f"found by flow run {run['id']}" in state["message"]
    assert not leftover.exists() and not lease.exists()
    pol = policies_in(ws / "catalog")
    assert sorted(zip(pol["path_variant"], pol["tide_phase"])) == [("east", "p00"), ("east", "p01")]
    assert set(pol["flow_run_id"]) == {run["id"]}
    # what the Prefect UI shows: the summary with its two plots embedded, no path on the flow's disk
    arts = served.http.post("/artifacts/filter", json={"artifacts": {"flow_run_id": {"any_": [run["id"]]}}}).json()
    (summary,) = [a["data"] for a in arts if a["key"] == "daily-summary"]
    assert summary.count("](data:image/png;base64,") == 2 and str(served.tmp) not in summary
    dep = served.deployment("daily", "daily")
    assert [(s["schedule"]["cron"], s["schedule"]["timezone"]) for s in dep["schedules"]] == [
        ("0 4 * * *", "America/Los_Angeles")]


def test_served_mission_completes_with_its_policies_in_the_catalog(served):
    ws = served.tmp / "ws"
    params = {k: v for k, v in SMALL.items() if k != "date"}
    run = served.run_deployment("mission", "mission", {"name": "walnut-grove-split", "workspace": str(ws), **params})
    assert run["state"]["type"] == "COMPLETED", f"{run['state']}\n{tail(served.tmp / 'serve.log')}"
    from catalog import Catalog

    cat = Catalog(str(ws / "catalog"))
    missions = cat.search(kind="mission")
    assert len(missions) == 1 and missions["flow_run_id"].iloc[0] == run["id"]
    pol = policies_in(ws / "catalog")
    assert sorted(zip(pol["path_variant"], pol["tide_phase"])) == [
        ("east", "p00"), ("east", "p01"), ("west", "p00"), ("west", "p01")]
    assert set(cat.lineage(missions["id"].iloc[0])["id"]) >= set(pol["id"])


def test_serve_installs_the_heartbeat_zombie_automation(served):
    found = served.http.post("/automations/filter", json={"automations": {"name": {"any_": [ZOMBIE_AUTOMATION]}}})
    (auto,) = found.json()
    assert auto["trigger"]["posture"] == "Proactive" and auto["trigger"]["after"] == ["prefect.flow-run.heartbeat"]
    assert auto["actions"][0]["type"] == "change-flow-run-state" and auto["actions"][0]["state"] == "CRASHED"


def artifact(served, run_id: str, key: str) -> str:
    arts = served.http.post("/artifacts/filter", json={"artifacts": {"flow_run_id": {"any_": [run_id]}}}).json()
    (md,) = [a["data"] for a in arts if a["key"] == key]
    return md


def drift_lines(inputs_path: str, start: datetime, drifters: int, fixes: int = 300,
                stagger_min: float = 0.0) -> dict[str, list[str]]:
    """Passive drift fix-log lines of ``drifters`` drifters (fsn-01, ...), the first released at
    ``start`` (UTC), each ``stagger_min`` after the one before, one fix every 2 s, constructed:
    each moves 0.3 m/s north up the water column with the most water cells of the run's inputs,
    so every fix is in the water and drifting (the analysis gets observations; staggered
    releases are separate held-out groups of the gate's k-fold)."""
    ds = read_inputs(inputs_path)
    grid, water = Grid.from_attrs(ds.attrs), ds["water"].values.astype(bool)
    col = int(np.argmax(water.sum(axis=0)))
    rows = np.flatnonzero(water[:, col])
    inv = Transformer.from_crs(grid.crs, "EPSG:4326", always_xy=True)
    out = {}
    for k in range(drifters):
        x, y = grid.x[col], grid.y[rows[len(rows) // 3 + 4 * k]]
        t1 = start + timedelta(minutes=stagger_min * k)
        lines = []
        for i in range(fixes):
            lon, lat = inv.transform(x, y + 0.6 * i)
            lines.append(fixlog.format_record({"drifter": f"fsn-{k + 1:02d}", "boot": f"{k + 1:032x}", "seq": i,
                                               "t": t1 + timedelta(seconds=2 * i), "mode": "drift", "thrust": 0.0,
                                               "fix": 1, "sats": 9, "hdop": 0.9, "lat": lat, "lon": lon,
                                               "battery": 12.0 + 0.1 * k}))
        out[f"fsn-{k + 1:02d}"] = lines
    return out


DRIFTERS, FIXES, STAGGER_MIN = 6, 300, 20.0   # the fleet of the two days: 6 releases 20 min apart, 10 min each


@pytest.mark.timeout(900)  # three flow runs and six agents; on the shared 2-core machine > 300 s
def test_two_days_in_a_row_the_second_uses_the_first_days_analysis(served, monkeypatch, capfd):
    """What cron does over two days with the fleet link, through the served deployments and a
    ``driftnav gateway`` process: daily on day 1 (today, the region's time zone, real clock: a
    past day is never deployed) publishes its set; six drifters' real agents install it and
    upload the day's drift; ``driftnav fleet ls`` shows each one's last fix, installed set and
    battery; the assimilate deployment collects from the gateway and assimilates (its
    artifact: collected, the gate, tomorrow's analysis); daily on day 2 with assimilate on is
    solved on the forecast corrected by exactly that analysis (lineage, source, artifact) and
    deploys too."""
    from catalog import Catalog

    tz = RegionConfig.load(default_region_path()).timezone
    now = datetime.now(timezone.utc)
    day1 = today_in(tz, now)
    day2 = (date.fromisoformat(day1) + timedelta(days=1)).isoformat()
    span = timedelta(minutes=STAGGER_MIN * (DRIFTERS - 1), seconds=2 * FIXES)
    end = now - timedelta(minutes=6)           # every fix is in the past: the gateway refuses GPS times ahead of it
    start = (end - span).replace(microsecond=0)
    midnight = datetime.combine(date.fromisoformat(day1), datetime.min.time(), ZoneInfo(tz))
    if start < midnight:
        pytest.skip(f"{day1} began in {tz} less than {span + timedelta(minutes=6)} ago: no room for day 1's "
                    f"drift before now (the gateway refuses fixes from the future)")
    tokens = {f"fsn-{k + 1:02d}": add_identity(served.gw_db, f"fsn-{k + 1:02d}") for k in range(DRIFTERS)}

    ws = served.tmp / "two-days"
    small = {**SMALL, "variants": ["east"], "workspace": str(ws)}
    run1 = served.run_deployment("daily", "daily", {**small, "date": day1}, timeout=240)
    assert run1["state"]["type"] == "COMPLETED", f"{run1['state']}\n{tail(served.tmp / 'serve.log')}"
    operator = httpx.Client(base_url=served.gw_url, timeout=30,
                            headers={"Authorization": f"Bearer {(served.tmp / 'operator.token').read_text().strip()}"})
    (set1,) = operator.get("/v1/policy-sets").json()
    md1 = artifact(served, run1["id"], "daily-summary")
    assert f"**Deploy:** `deployed: set={set1['id']} files=2 drifters={DRIFTERS}`" in md1   # east x 2 windows

    cat = Catalog(str(ws / "catalog"))
    (inputs_path,) = [p for p in cat.search(kind="regrid")["uri"]]  # one day, one inputs file
    logs = drift_lines(str(cat.store.location(inputs_path)), start, DRIFTERS, FIXES, STAGGER_MIN)
    keys = served.tmp / "keys"
    held = {}
    for d, lines in logs.items():   # each drifter's agent: install the signed set, upload the day's log
        state = served.tmp / "agents" / d
        state.mkdir(parents=True)
        (state / "token").write_text(tokens[d] + "\n")
        cfg = load_config(served.gw_url, d, state / "token", state, pubkeys=[keys / "signing.pub"],
                          region_id="walnut_grove", root=keys / "tuf" / "1.root.json")
        agent = Agent(cfg)
        first = json.loads(lines[0])   # the controller's log of this boot, where the agent reads it
        log_path(cfg.log_dir, first["boot"], datetime.fromisoformat(first["t"].replace("Z", "+00:00"))).write_text(
            "\n".join(lines) + "\n")
        try:
            sync, up = agent.run_once()
            held[d] = sorted(f["policy_id"] for f in agent.installed()["files"])   # the files serving it now
        finally:
            agent.close()
        assert (sync.status, up.accepted, up.quarantined) == ("installed", FIXES, 0), (d, sync, up)

    # ``driftnav fleet ls`` with the serve host's settings (gateway URL, operator token file) in
    # the environment, in this process: flows.cli.main is what the entry point runs, and a
    # ``driftnav`` start of its own is ~4.5 CPU-s (benchmarks/cli_startup.py)
    for k in ("DRIFTNAV_GATEWAY_URL", "DRIFTNAV_GATEWAY_TOKEN_FILE"):
        monkeypatch.setenv(k, served.env[k])
    monkeypatch.delenv("DRIFTNAV_GATEWAY_TOKEN", raising=False)
    capfd.readouterr()
    code = cli_main(["fleet", "ls", "--format", "json"])
    out, err = capfd.readouterr()
    assert code == 0, err[-2000:]
    fleet = {r["drifter"]: r for r in json.loads(out)}
    signed = sorted((ws / "work" / "walnut_grove" / day1 / "deploy").glob("*.dnp"))   # what day 1's deploy signed
    set1_ids = sorted(read_header(f.read_bytes())["policy_id"] for f in signed)
    assert len(set1_ids) == set1["files"] == 2
    for d, lines in logs.items():
        last, row = json.loads(lines[-1]), fleet[d]
        assert (row["lat"], row["lon"], row["mode"], row["battery"]) == (last["lat"], last["lon"], "drift",
                                                                          last["battery"])
        assert datetime.fromisoformat(row["last_fix"].replace("Z", "+00:00")) == datetime.fromisoformat(
            last["t"].replace("Z", "+00:00"))
        # the signed targets give a drifter the files whose windows serve now (one or both phases)
        assert held[d] and set(held[d]) <= set(set1_ids)
        assert sorted(row["installed"]) == held[d] and row["rejected"] == {}
        assert datetime.fromisoformat(row["last_contact"].replace("Z", "+00:00")) >= now

    run_a = served.run_deployment("assimilate", "assimilate", {"date": day1, "workspace": str(ws)}, timeout=240)
    assert run_a["state"]["type"] == "COMPLETED", f"{run_a['state']}\n{tail(served.tmp / 'serve.log')}"
    (analysis,) = cat.search(kind="analysis")["id"]
    md_a = artifact(served, run_a["id"], "assimilate-summary")
    n = DRIFTERS * FIXES
    assert f"**Collected:** `collected chunks={DRIFTERS} fixes={n} quarantined=0`" in md_a
    assert f"**Fixes of the day:** {n} " in md_a
    (gate,) = [x for x in md_a.splitlines() if x.startswith("**Gate:** ")]
    applied = gate.startswith("**Gate:** applied: ")
    if applied:
        assert f"**Tomorrow ({day2}) uses:** analysis {analysis} of {day1}" in md_a
    else:
        assert gate.startswith("**Gate:** not applied: ")
        assert f"**Tomorrow ({day2}) uses:** the forecast alone" in md_a

    run2 = served.run_deployment("daily", "daily", {**small, "date": day2, "assimilate": True}, timeout=240)
    assert run2["state"]["type"] == "COMPLETED", f"{run2['state']}\n{tail(served.tmp / 'serve.log')}"
    md2 = artifact(served, run2["id"], "daily-summary")
    set2 = max(operator.get("/v1/policy-sets").json(), key=lambda s: s["id"])
    operator.close()
    assert set2["id"] != set1["id"] and f"**Deploy:** `deployed: set={set2['id']} files=2 drifters={DRIFTERS}`" in md2
    pol2 = cat.search(kind="policy")
    pol2 = pol2[pol2["flow_run_id"] == run2["id"]]
    assert len(pol2) == 2
    lineage = set(cat.lineage(pol2["id"].iloc[0])["id"])
    if applied:      # policy <- regrid <- corrected forecast <- day 1's analysis
        assert f"+ correction {analysis}" in md2 and analysis in lineage
    else:
        assert "+ correction" not in md2 and analysis not in lineage


def test_prefect_deploy_resolves_prefect_yaml_entrypoints(served):
    """``prefect deploy --all`` loads each entrypoint of prefect.yaml and registers it for a
    process work pool. Last in this file: it replaces the served daily/daily and mission/mission.
    (The served runs above already load the same entrypoints by path, as a worker does.)"""
    env = {**served.env, "DRIFTNAV_REPO": str(ROOT)}
    served.http.post("/work_pools/", json={"name": "driftnav", "type": "process"}).raise_for_status()
    p = subprocess.run([str(BIN / "prefect"), "--no-prompt", "deploy", "--all"], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    for flow, entry in (("daily", "flows/daily.py:daily"), ("mission", "flows/mission.py:mission"),
                        ("assimilate", "flows/assimilate.py:assimilate")):
        dep = served.deployment(flow, flow)
        assert dep["entrypoint"] == entry and dep["work_pool_name"] == "driftnav"
        assert set(dep["job_variables"]["env"]) >= {"DRIFTNAV_HOME", "DRIFTNAV_GATEWAY_URL"}
