"""The daily and mission flows end to end on the embedded Walnut Grove scenario (coarse grid),
under one session-scoped Prefect test server."""

from __future__ import annotations

import hashlib
import http.server
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import yaml

pytestmark = pytest.mark.usefixtures("prefect_harness")

COARSE = {"resolution": 20.0, "clock_windows": 2, "date": "2026-06-03"}


def sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def run(ws, **kw):
    from flows.daily import run_daily

    return run_daily(workers=2, workspace=str(ws), progress=False, **{**COARSE, **kw})


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    ws = tmp_path_factory.mktemp("ws-a")
    return ws, run(ws)


def test_daily_end_to_end(first_run):
    from catalog import Catalog
    from tasks.ingest.region import RegionConfig, default_region_path
    from tasks.solve.jobs import solve_policy_job

    ws, result = first_run
    region = RegionConfig.load(default_region_path())
    rows = result["rows"]
    assert {(r["variant"], r["phase"]) for r in rows} == {(v, p) for v in region.path_variants for p in ("p00", "p01")}
    assert not any(r["cached"] for r in rows)
    cat = Catalog(result["catalog"])
    policies = cat.search(kind="policy")
    assert len(policies) == 2 * len(region.path_variants)
    # the validity windows of the phases tile the operational day (24 h on 2026-06-03)
    windows = sorted({(r["valid_from"], r["valid_to"]) for r in rows})
    assert windows[0][1] == windows[1][0]
    span = np.datetime64(windows[-1][1][:19]) - np.datetime64(windows[0][0][:19])
    assert span == np.timedelta64(24, "h")
    # every policy carries the passive drift time of the default automaton: 0 on T_shore and land,
    # positive elsewhere, for the config's push (no policy.wind_forecast here: calm) and the margin
    from tasks.solve.drift import DRIFT_MARGIN_M_S
    from tasks.solve.policy import read_policy

    for r in rows:
        p = read_policy(r["path"])
        vd, bank = p["v_drift"].values, p["t_shore"].values.astype(bool) | p["avoid"].values.astype(bool)
        assert np.all(vd[bank] == 0.0) and np.all(vd[~bank] > 0.0)
        a = p["v_drift"].attrs
        assert (a["push_east_m_s"], a["push_north_m_s"], a["margin_m_s"]) == (0.0, 0.0, DRIFT_MARGIN_M_S)
    # lineage of every policy reaches its forecast and the GIS layers
    for pid in policies["id"]:
        kinds = set(cat.lineage(pid)["kind"])
        assert {"regrid", "mask", "forecast", "layers"} <= kinds
    # the orchestrated policy is byte-identical to the plain function run outside Prefect
    r0 = rows[0]
    from tasks.solve.jobs import region_drift_settings
    from tasks.vocab import PolicyParams

    direct = solve_policy_job(result["inputs"], r0["phase"], r0["variant"], PolicyParams(**region.policy.to_dict()),
                              ws / "direct", drift=region_drift_settings(region))
    assert not direct["cached"] and sha(direct["path"]) == sha(r0["path"])
    # no gateway in the test environment: the deploy says so, in the result and the artifact
    from flows.deploy_steps import SKIP_NOTE

    assert result["deploy"]["line"] == SKIP_NOTE and not any("deploy" in w for w in result["warnings"])


@pytest.fixture(scope="module")
def rerun(first_run):
    """The first run's day run again in its workspace, once for the three tests below (each
    reads its own part): a gateway configured (never contacted: the port is closed) with
    ``deploy=True`` on a long-past day, the solver replaced by a function that fails the run if
    called, and a profiler hook counting the region config loads and the solve-grid builds (on
    the functions' code objects, in every thread, however the modules imported them). Returns
    the run's result, the counts and the daily-summary artifact it wrote."""
    from prefect.artifacts import Artifact

    import tasks.solve.jobs as policy_mod   # where the solve job looks build_policy up
    from tasks.ingest.region import RegionConfig, region_grid

    def must_not_solve(*a, **k):
        raise AssertionError("a cached policy was solved again")

    watched = {RegionConfig.load.__func__.__code__: "load", region_grid.__code__: "region_grid"}
    calls: dict = {}

    def hook(frame, event, arg):
        if event == "call" and frame.f_code in watched:
            what = watched[frame.f_code]
            if what == "region_grid":
                what = ("region_grid", frame.f_locals.get("resolution"))
            calls[what] = calls.get(what, 0) + 1

    ws, _ = first_run
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DRIFTNAV_GATEWAY_URL", "http://127.0.0.1:9")
        mp.setenv("DRIFTNAV_GATEWAY_TOKEN", "op.never-used")
        mp.setattr(policy_mod, "build_policy", must_not_solve)
        threading.setprofile(hook)
        sys.setprofile(hook)
        try:
            again = run(ws, deploy=True)
        finally:
            sys.setprofile(None)
            threading.setprofile(None)
        md = Artifact.get("daily-summary").data
    return again, calls, md


def test_a_past_day_is_never_deployed_one_warning(rerun):
    """A gateway configured and 2026-06-03 long past: the run completes, deploys nothing, says
    why once in its warnings, line and artifact."""
    again, _, md = rerun
    line = again["deploy"]["line"]
    assert line.startswith("deploy skipped: 2026-06-03 is a past day (today is ") and "America/Los_Angeles" in line
    assert [w for w in again["warnings"] if "deploy" in w] == [line] and "deployment" not in again["deploy"]
    assert f"**Deploy:** `{line}`" in md and f"**Warning:** {line}" in md


def test_rerun_hits_cache_and_solves_nothing(first_run, rerun):
    """The rerun's solver fails if called (the ``rerun`` fixture): every policy comes from the
    cache, byte-identical, with the same catalog ids."""
    _, result = first_run
    again, _, _ = rerun
    assert all(r["cached"] for r in again["rows"])
    assert [sha(r["path"]) for r in again["rows"]] == [sha(r["path"]) for r in result["rows"]]
    assert again["ids"]["policies"] == result["ids"]["policies"]


def test_crash_in_one_solve_then_rerun_matches_uninterrupted(first_run, tmp_path, monkeypatch):
    import tasks.solve.jobs as policy_mod   # where the solve job looks build_policy up
    from catalog import Catalog

    real = policy_mod.build_policy

    def flaky(**kw):
        if kw["path_variant"] == "east" and kw["tide_phase"].name == "p01":
            raise RuntimeError("injected solver crash east/p01")
        return real(**kw)

    monkeypatch.setattr(policy_mod, "build_policy", flaky)
    # one variant (its two phases: one solved, one crashed) is the whole case; the first run's
    # east policies are the uninterrupted reference
    with pytest.raises(RuntimeError, match="injected solver crash east/p01"):
        run(tmp_path, variants=["east"])
    assert not (tmp_path / "catalog" / "catalog.duckdb").exists() or Catalog(str(tmp_path / "catalog")).search(kind="policy").empty
    monkeypatch.setattr(policy_mod, "build_policy", real)
    rerun = run(tmp_path, variants=["east"])
    solved = [r for r in rerun["rows"] if not r["cached"]]
    assert [(r["variant"], r["phase"]) for r in solved] == [("east", "p01")]
    _, uninterrupted = first_run
    east = [r for r in uninterrupted["rows"] if r["variant"] == "east"]
    assert len(rerun["rows"]) == len(east) == 2
    assert sorted(sha(r["path"]) for r in rerun["rows"]) == sorted(sha(r["path"]) for r in east)
    assert sorted(p["policy"] for p in rerun["ids"]["policies"]) == sorted(
        p["policy"] for p in uninterrupted["ids"]["policies"] if p["variant"] == "east")


def test_bad_region_config_fails_early_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("region_id: nowhere\ncrs: EPSG:32610\n")
    with pytest.raises(ValueError, match="layers"):
        run(tmp_path / "ws", region=str(bad))
    assert not (tmp_path / "ws" / "catalog").exists()


def test_bad_forecast_url_fails_early_and_writes_nothing(tmp_path):
    served = tmp_path / "www"
    served.mkdir()
    handler = lambda *a, **k: http.server.SimpleHTTPRequestHandler(*a, directory=str(served), **k)  # noqa: E731
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/no-such-forecast.nc"
        with pytest.raises(ValueError, match="not found"):
            run(tmp_path / "ws", forecast_url=url)
    finally:
        server.shutdown()
    assert not (tmp_path / "ws" / "catalog" / "catalog.duckdb").exists()  # the start-up write check made the folder
    assert not (tmp_path / "ws" / "work").exists()


def test_mission_reuses_daily_policies_and_registers_assignment(first_run):
    from catalog import Catalog
    from flows.mission import run_mission

    ws, daily_result = first_run
    result = run_mission(workers=2, name="walnut-grove-split", workspace=str(ws), resolution=COARSE["resolution"],
                         clock_windows=COARSE["clock_windows"], progress=False)
    assert result["counts"] == {"east": 10, "west": 20}
    assert len(result["assignment"]) == 30 and len(set(result["assignment"])) == 30
    assert all(r["cached"] for r in result["rows"])  # the daily run already built them
    cat = Catalog(result["catalog"])
    missions = cat.search(kind="mission")
    assert list(missions["id"]) == [result["mission_id"]]
    parents = cat.lineage(result["mission_id"])
    daily_ids = {p["policy"] for p in daily_result["ids"]["policies"]}
    assert daily_ids <= set(parents["id"])
    record = cat.open(result["mission_id"])
    assert record["counts"] == {"east": 10, "west": 20}
    assert set(record["policies"]) == {"east", "west"}


def test_prefect_yaml_names_real_flows():
    from prefect import Flow
    import importlib

    doc = yaml.safe_load((Path(__file__).parents[1] / "prefect.yaml").read_text())
    names = {d["name"] for d in doc["deployments"]}
    assert names == {"daily", "mission", "assimilate"}
    for d in doc["deployments"]:
        module, attr = d["entrypoint"].split(":")
        obj = getattr(importlib.import_module(module.removesuffix(".py").replace("/", ".")), attr)
        assert isinstance(obj, Flow) and obj.name == d["name"]
    from tasks.ingest.region import RegionConfig, default_region_path

    tz = RegionConfig.load(default_region_path()).timezone
    for name in ("daily", "assimilate"):
        (sched,) = next(d for d in doc["deployments"] if d["name"] == name)["schedules"]
        assert sched["timezone"] == tz  # the region's, as `driftnav serve` takes it from the config
    for d in doc["deployments"]:  # every worker run gets the workspace and the fleet link
        env = d["work_pool"]["job_variables"]["env"]
        assert {"DRIFTNAV_HOME", "DRIFTNAV_GATEWAY_URL", "DRIFTNAV_GATEWAY_TOKEN_FILE", "DRIFTNAV_SIGNING_KEY"} <= set(env)


def test_daily_on_an_existing_dask_scheduler(first_run, tmp_path):
    """``--dask-address``: the solves go to a running dask.distributed scheduler (here a
    thread-based LocalCluster on 127.0.0.1, so its workers share this process's Prefect server)."""
    from distributed import LocalCluster

    from flows.daily import run_daily

    _, reference = first_run
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, scheduler_port=0,
                      dashboard_address=None, protocol="tcp", host="127.0.0.1") as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        # one variant's two solves show the scheduler at work; the first run's are the reference
        result = run_daily(dask_address=cluster.scheduler_address, out=str(tmp_path), progress=False,
                           variants=["west"], **COARSE)
        with cluster.get_client() as client:
            prefixes = client.run_on_scheduler(lambda dask_scheduler: list(dask_scheduler.task_prefixes))
        assert prefixes, "no task reached the external scheduler"
    west = [r for r in reference["rows"] if r["variant"] == "west"]
    assert len(result["rows"]) == len(west) == 2
    assert sorted(sha(r["path"]) for r in result["rows"]) == sorted(sha(r["path"]) for r in west)


def damaged_chunk(src: Path, dst: Path) -> None:
    """``dst``: ``src`` with 4 kB of a data chunk overwritten, found so that reading it raises
    RuntimeError (netCDF's "HDF error" for a bad chunk), the case the cache check missed."""
    from tasks.solve.policy import read_policy

    data = src.read_bytes()
    for start in range(len(data) // 8, len(data) - 4000, 2000):
        dst.write_bytes(data[:start] + b"\xff" * 4000 + data[start + 4000:])
        try:
            read_policy(dst)
        except RuntimeError:
            return
        except Exception:  # noqa: BLE001 - ValueError, even AttributeError: try the next offset
            continue
    raise AssertionError("no offset gives a RuntimeError")


@pytest.mark.parametrize("damage", ["truncated", "bad-chunk", "other-key"])
def test_damaged_cache_entry_is_a_miss_solved_again_with_a_warning(first_run, tmp_path, damage, caplog):
    """A policy file in the work folder that cannot be read (netCDF raises RuntimeError for a
    truncated HDF5 file) or that holds another key's policy is re-solved, not fatal."""
    import shutil

    from tasks.ingest.region import RegionConfig, default_region_path
    from tasks.solve.jobs import region_drift_settings, solve_policy_job
    from tasks.vocab import PolicyParams

    _, result = first_run
    r0, r1 = result["rows"][0], result["rows"][1]
    cached = tmp_path / Path(r0["path"]).name
    if damage == "truncated":
        cached.write_bytes(Path(r0["path"]).read_bytes()[:3000])
    elif damage == "bad-chunk":
        damaged_chunk(Path(r0["path"]), cached)
    else:
        shutil.copy(r1["path"], cached)  # a sound policy file, but of another phase/variant
    region = RegionConfig.load(default_region_path())
    params = PolicyParams(**region.policy.to_dict())
    with caplog.at_level("WARNING", logger="tasks.solve.jobs"):
        job = solve_policy_job(result["inputs"], r0["phase"], r0["variant"], params, tmp_path,
                               drift=region_drift_settings(region))
    assert not job["cached"] and job["path"] == str(cached)
    assert sha(cached) == sha(r0["path"])
    (msg,) = [r.getMessage() for r in caplog.records if "damaged" in r.getMessage()]
    assert str(cached) in msg and "solving it again" in msg


def test_summary_artifact_embeds_the_plots_not_local_paths(first_run):
    """The Prefect UI may run elsewhere: the daily summary artifact carries its plots as small
    embedded PNGs (data URIs), not paths on the flow's disk."""
    import base64
    import io
    import re

    from PIL import Image
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import ArtifactFilter, ArtifactFilterKey

    from tasks.report import THUMB_PX

    from catalog import Catalog

    _, result = first_run
    (run_id,) = set(Catalog(result["catalog"]).search(kind="policy")["flow_run_id"])
    with get_client(sync_client=True) as client:
        arts = client.read_artifacts(artifact_filter=ArtifactFilter(key=ArtifactFilterKey(any_=["daily-summary"])))
    (md,) = [a.data for a in arts if str(a.flow_run_id) == run_id]
    print(f"daily-summary artifact: {len(md)} characters, {len(result['rows'])} plots")
    assert not any(r["figure"] in md or Path(r["figure"]).name in md for r in result["rows"])
    images = re.findall(r"!\[(\w+) (p\d\d)\]\(data:image/png;base64,([A-Za-z0-9+/=]+)\)", md)
    assert sorted((v, p) for v, p, _ in images) == sorted((r["variant"], r["phase"]) for r in result["rows"])
    for _, _, b64 in images:
        with Image.open(io.BytesIO(base64.b64decode(b64))) as im:
            assert im.format == "PNG" and im.width == THUMB_PX
    assert len(md) < 25_000 * len(images)  # small thumbnails: measured 49 kB for 4 plots at 320 px


def test_run_settings_do_not_leak_into_the_host_process(first_run):
    """dask's config and the distributed loggers' levels are the run's only while it runs."""
    import logging

    import dask

    from flows.daily import QUIET_LOGGERS, THREAD_CLUSTER_CONFIG, thread_cluster_settings

    import distributed  # noqa: F401  (its defaults in dask's config)

    before = {k: dask.config.get(k) for k in THREAD_CLUSTER_CONFIG}
    levels = {n: logging.getLogger(n).level for n in QUIET_LOGGERS}
    assert before != THREAD_CLUSTER_CONFIG  # the run's settings differ from dask's defaults
    with thread_cluster_settings():
        assert {k: dask.config.get(k) for k in THREAD_CLUSTER_CONFIG} == THREAD_CLUSTER_CONFIG
        assert all(logging.getLogger(n).level == logging.WARNING for n in QUIET_LOGGERS)
    assert {k: dask.config.get(k) for k in THREAD_CLUSTER_CONFIG} == before
    assert {n: logging.getLogger(n).level for n in QUIET_LOGGERS} == levels


def test_read_only_catalog_fails_at_flow_start(tmp_path, read_only, monkeypatch):
    """A served run (no CLI in front) checks the workspace and catalog before pulling anything."""
    import tasks.ingest.stage as stage
    from catalog import CatalogNotWritableError

    monkeypatch.setattr(stage, "obtain_forecast", lambda *a, **k: pytest.fail("the run started pulling"))
    (tmp_path / "catalog").mkdir()
    with read_only(tmp_path / "catalog"), pytest.raises(CatalogNotWritableError, match="--catalog or DRIFTNAV_CATALOG"):
        run(tmp_path)
    assert not (tmp_path / "work").exists()


@pytest.mark.parametrize("bad, why", [({"date": "03/06/2026"}, "Invalid value for date"),
                                      ({"resolution": 0.0}, "Invalid value for resolution: must be > 0"),
                                      ({"n_phases": 0}, "Invalid value for n_phases"),
                                      ({"clock_windows": 0}, "Invalid value for clock_windows"),
                                      ({"n_phases": 4, "clock_windows": 4}, "not both"),
                                      ({"variants": ["north"]}, "unknown path variant")])
def test_bad_flow_parameters_fail_before_the_disk_is_touched(tmp_path, bad, why):
    """A served run gets parameters, not flags: the same checks, before anything is written."""
    with pytest.raises(ValueError, match=why):
        run(tmp_path / "ws", **bad)
    assert not (tmp_path / "ws").exists()


def test_every_run_installs_the_heartbeat_zombie_automation(first_run):
    """Deployments made with ``prefect deploy`` have no ``driftnav serve`` to install it."""
    from prefect.automations import Automation

    from flows.zombies import ZOMBIE_AUTOMATION, install_zombie_automation

    auto = Automation.read(name=ZOMBIE_AUTOMATION)
    assert auto.trigger.within.total_seconds() == 3 * 180 and auto.actions[0].state == "CRASHED"
    assert install_zombie_automation() == str(auto.id)  # idempotent: found by name, not created twice


def test_a_daily_run_loads_its_region_config_once(rerun):
    """Counted by the ``rerun`` fixture's profiler hook: the flow loads the config once and
    hands the object to every stage, and the run's solve grid is built at most once (the
    path-width check's finer grids are its own business: tasks.ingest.path_width)."""
    _, calls, _ = rerun
    assert calls.get("load") == 1, calls
    assert calls.get(("region_grid", COARSE["resolution"]), 0) <= 1, calls
