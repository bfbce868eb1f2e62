"""The operator-facing rules of the flows that need no solve: settings read once from the
environment, the deploy decision (past days, --no-deploy, no gateway), the one line of a
network failure or a bad input (real sockets), ``--debug``/``--version`` placement, the typed
and described deployment parameters, and ``driftnav serve``'s deployments kept in step with
prefect.yaml (schedules in the region's time zone, workspace and gateway passed on)."""

from __future__ import annotations

import socket
from datetime import datetime
from pathlib import Path

import httpx
import pytest
import yaml

from flows.cli import main
from flows.failures import one_line

ROOT = Path(__file__).resolve().parents[1]


def closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# --- settings ------------------------------------------------------------------------------

def test_settings_resolve_each_default_once(tmp_path):
    from flows.settings import Settings
    from flows.workspace import Workspace

    s = Settings.from_env({"DRIFTNAV_HOME": str(tmp_path / "home"), "DRIFTNAV_WORKERS": "3",
                           "DRIFTNAV_GATEWAY_URL": ""})
    assert s.workers == 3 and s.gateway_url is None and s.gateway() is None  # empty = unset
    ws = Workspace.at(settings=s)
    assert ws.root == tmp_path / "home" and ws.catalog_root == str(tmp_path / "home" / "catalog")
    ws = Workspace.at(tmp_path / "flag", settings=Settings.from_env({"DRIFTNAV_CATALOG": "s3://bucket/cat"}))
    assert ws.root == tmp_path / "flag" and ws.catalog_root == "s3://bucket/cat"   # the flag wins for the root
    assert Workspace.at(settings=Settings()).root == Path("driftnav-data").resolve()
    with pytest.raises(ValueError, match="DRIFTNAV_WORKERS"):
        Settings.from_env({"DRIFTNAV_WORKERS": "many"})


def test_gateway_settings_name_what_is_missing(tmp_path):
    from flows.settings import Settings
    from tasks.deploy.target import DeployConfigError

    with pytest.raises(DeployConfigError, match="DRIFTNAV_GATEWAY_TOKEN_FILE"):
        Settings(gateway_url="http://gw:8000").gateway()
    (tmp_path / "op").write_text("op.secret\n")
    t = Settings(gateway_url="http://gw:8000/", gateway_token_file=str(tmp_path / "op")).gateway()
    assert (t.url, t.token) == ("http://gw:8000", "op.secret")
    with pytest.raises(DeployConfigError, match="--key / DRIFTNAV_SIGNING_KEY"):
        Settings(signing_key=str(tmp_path / "nope")).signing_key_path()


def test_stage_code_reads_no_environment_variable():
    """Only flows/settings.py reads DRIFTNAV_* among the modules this rule covers (the catalog
    package and tasks/deploy/publish.py are listed for their owners to change)."""
    import re

    read = re.compile(r"""(environ\.get\(|environ\[|getenv\()\s*["']DRIFTNAV_""")
    readers = [str(p.relative_to(ROOT)) for p in sorted([*ROOT.glob("tasks/**/*.py"), *ROOT.glob("flows/*.py")])
               if read.search(p.read_text())]
    assert "flows/settings.py" not in readers  # it reads them through its ENV table, by design
    assert set(readers) <= {"tasks/deploy/publish.py", "flows/cmd_fleet.py"}, readers


# --- the deploy decision ---------------------------------------------------------------------

LA = "America/Los_Angeles"


@pytest.mark.parametrize("date, now, deploy, gateway, expect", [
    ("2026-06-03", "2026-06-03T20:00:00Z", None, True, "deploy"),            # today (13:00 in LA)
    ("2026-06-04", "2026-06-03T20:00:00Z", None, True, "deploy"),            # tomorrow's, built the evening before
    ("2026-06-03", "2026-06-04T06:59:00Z", None, True, "deploy"),            # 23:59 on the 3rd in LA, 4th in UTC
    ("2026-06-03", "2026-06-04T07:00:00Z", None, True, "past 2026-06-04"),   # 00:00 on the 4th in LA
    ("2026-06-02", "2026-06-03T20:00:00Z", True, True, "past 2026-06-03"),   # --deploy does not override it
    ("2026-06-03", "2026-06-03T20:00:00Z", False, True, "no-deploy"),
    ("2026-06-03", "2026-06-03T20:00:00Z", None, False, "no gateway"),
    ("2026-06-03", "2026-06-03T20:00:00Z", True, False, "no gateway"),
])
def test_deploy_decision(date, now, deploy, gateway, expect):
    from flows.deploy_steps import NO_DEPLOY_NOTE, SKIP_NOTE, deploy_decision

    d = deploy_decision(date, LA, deploy=deploy, gateway=gateway,
                        now=datetime.fromisoformat(now.replace("Z", "+00:00")))
    if expect == "deploy":
        assert d == {"deploy": True}
    elif expect.startswith("past"):
        today = expect.split()[1]
        why = f"{date} is a past day (today is {today} in {LA}); its policies are not sent to the drifters"
        assert d == {"deploy": False, "skipped": f"deploy skipped: {why}", "warning": f"deploy skipped: {why}"}
    else:
        assert d == {"deploy": False, "skipped": NO_DEPLOY_NOTE if expect == "no-deploy" else SKIP_NOTE,
                     "warning": None}


def test_deploy_line_says_set_files_drifters():
    from flows.deploy_steps import deploy_line

    assert deploy_line({"set": {"id": 7, "files": 24, "drifters": 30}}) == "deployed: set=7 files=24 drifters=30"
    assert deploy_line({"skipped": "deploy skipped: --no-deploy"}) == "deploy skipped: --no-deploy"


# --- one line for a failure --------------------------------------------------------------------

def test_a_refused_connection_names_the_url_and_the_setting(monkeypatch):
    from flows.failures import network_line, one_line

    port = closed_port()
    monkeypatch.setenv("DRIFTNAV_GATEWAY_URL", f"http://127.0.0.1:{port}")
    with pytest.raises(httpx.ConnectError) as gw:
        httpx.get(f"http://127.0.0.1:{port}/v1/chunks")
    assert one_line(gw.value).startswith(f"cannot reach http://127.0.0.1:{port}/v1/chunks (")
    assert one_line(gw.value).endswith("check --gateway or DRIFTNAV_GATEWAY_URL")
    other = closed_port()
    with pytest.raises(httpx.ConnectError) as fc:
        httpx.get(f"http://127.0.0.1:{other}/forecast.nc")
    try:  # wrapped, as a stage re-raises it
        raise RuntimeError("pull failed") from fc.value
    except RuntimeError as wrapped:
        assert network_line(wrapped).endswith("check --forecast-url or the region config's forecast.url")
    assert network_line(ValueError("not a network problem")) is None


def test_a_slow_temporary_prefect_server_names_the_settings(monkeypatch):
    monkeypatch.setenv("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "120")
    # Prefect's own text (prefect/server/api/server.py), with what it appends when the process died
    exc = RuntimeError("Timed out while attempting to connect to ephemeral Prefect API server. "
                       "Ephemeral server process exited with code 1.\nstdout: ...")
    line = one_line(exc)
    assert line.startswith("RuntimeError: Timed out while attempting to connect to ephemeral Prefect API server.")
    assert "(waited 120 s)" in line and "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS" in line
    assert "PREFECT_API_URL" in line and "\n" not in line


def test_bad_input_port_in_use_and_option_placement_exit_2(capfd):
    import typer

    from flows.failures import BadInput, run

    app = typer.Typer()

    @app.command()
    def go(what: str = "drifter") -> None:
        if what == "drifter":
            raise BadInput("drifter fsn-07 exists: pass --rotate for a new token")
        with socket.socket() as a, socket.socket() as b:
            a.bind(("127.0.0.1", 0))
            a.listen()
            b.bind(a.getsockname())  # the real EADDRINUSE a second server gets

    @app.command()
    def other() -> None:
        pass

    cmd = typer.main.get_command(app)
    capfd.readouterr()
    assert run(cmd, ["go"], "driftnav", debug=False) == 2
    assert capfd.readouterr().err == "error: drifter fsn-07 exists: pass --rotate for a new token\n"
    assert run(cmd, ["go", "--what", "port"], "driftnav", debug=False) == 2
    err = capfd.readouterr().err
    assert err.startswith("error: address already in use") and "--port" in err and len(err.splitlines()) == 1
    assert run(cmd, ["go", "--debug"], "driftnav", debug=False) == 2
    assert capfd.readouterr().err == "error: --debug goes before the command: driftnav --debug go\n"


def test_version_and_debug_after_the_command(capfd):
    from flows.cli import main
    from tasks.lineage import code_version

    capfd.readouterr()
    assert main(["--version"]) == 0
    assert capfd.readouterr().out.strip() == code_version()
    assert main(["daily", "--debug", "--date", "2026-06-03"]) == 2
    err = capfd.readouterr().err
    assert err.strip() == "error: --debug goes before the command: driftnav --debug daily --date 2026-06-03"


def test_the_gateway_on_a_port_in_use_is_one_line_exit_2_and_writes_nothing(capfd, tmp_path):
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        capfd.readouterr()
        code = main(["gateway", "--db", str(tmp_path / "gw.db"), "--port", str(held.getsockname()[1])])
    err = capfd.readouterr().err
    assert code == 2 and err.startswith("error: address already in use") and "--port" in err
    assert len(err.splitlines()) == 1 and not (tmp_path / "gw.db").exists()


# --- the deployments --------------------------------------------------------------------------

@pytest.mark.parametrize("flow_path", ["flows.daily:daily", "flows.mission:mission", "flows.assimilate:assimilate"])
def test_every_deployment_parameter_is_typed_and_described(flow_path):
    import importlib

    from prefect.utilities.callables import parameter_schema

    module, name = flow_path.split(":")
    props = parameter_schema(getattr(importlib.import_module(module), name)).model_dump()["properties"]
    undescribed = [k for k, v in props.items() if not v.get("description")]
    untyped = [k for k, v in props.items() if not ("type" in v or "anyOf" in v)]
    assert not undescribed and not untyped, (undescribed, untyped)
    if "date" in props:
        assert "null = today" in props["date"]["description"]


def test_serve_deploys_what_prefect_yaml_describes(tmp_path):
    """The served deployments (built, not served: no server needed) and prefect.yaml: same
    names, the same cron in the region's time zone, the workspace as a parameter; prefect.yaml
    passes to worker runs what ``worker_env`` says a run needs."""
    from prefect.schedules import Cron

    from flows.cli import ASSIMILATE_CRON
    from flows.serving import deployments, worker_env
    from flows.settings import Settings
    from tasks.ingest.region import RegionConfig, default_region_path

    tz = RegionConfig.load(default_region_path()).timezone
    s = Settings(gateway_url="http://gw:8000", gateway_token_file="/srv/op.token", signing_key="/srv/k")
    deps = {d.name: d for d in deployments(Cron("0 4 * * *", timezone=tz), Cron(ASSIMILATE_CRON, timezone=tz),
                                             workspace=str(tmp_path / "ws"), settings=s)}
    doc = {d["name"]: d for d in yaml.safe_load((ROOT / "prefect.yaml").read_text())["deployments"]}
    assert set(deps) == set(doc) == {"daily", "mission", "assimilate"}
    env = worker_env(s, str(tmp_path / "ws"))
    assert env == {"DRIFTNAV_HOME": str(tmp_path / "ws"), "DRIFTNAV_GATEWAY_URL": "http://gw:8000",
                   "DRIFTNAV_GATEWAY_TOKEN_FILE": "/srv/op.token", "DRIFTNAV_SIGNING_KEY": "/srv/k"}
    for name, dep in deps.items():
        assert dep.parameters["workspace"] == str(tmp_path / "ws")
        assert set(env) <= set(doc[name]["work_pool"]["job_variables"]["env"]), name
        served = [(sc.schedule.cron, sc.schedule.timezone) for sc in dep.schedules or []]
        written = [(sc["cron"], sc["timezone"]) for sc in doc[name].get("schedules", [])]
        assert served == written, name
    assert [sc.schedule.cron for sc in deps["assimilate"].schedules] == [ASSIMILATE_CRON]


def test_a_cold_solver_cache_is_announced_on_stderr(tmp_path):
    """A fresh install: numba's cache (here an empty NUMBA_CACHE_DIR) has no solver kernel, so
    the command says, before solving, that the first run compiles."""
    import os
    import subprocess
    import sys

    from flows.progress import COMPILING_NOTE

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"), "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-c", "from flows.progress import note_if_compiling as n; print(n())"],
                       capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "True" and p.stderr.strip().splitlines() == [COMPILING_NOTE]
