"""The fleet-link stages of the flows: ``deploy`` (after the day's policies are registered) and
``collect``; plain glue functions for the CLI plus thin Prefect ``@task``s for the flows.

Every run says what happened to its deploy in one line, on stdout, in the run's summary and in
its Prefect artifact (:func:`deploy_line`): ``deployed: set=N files=F drifters=K`` (then
`` reach_files=R`` when a mission's reaches added per-drifter files) or ``deploy skipped:
<reason>``. Skipped when no gateway is configured (``DRIFTNAV_GATEWAY_URL`` unset: a
workstation run needs none), when the run says ``--no-deploy``, and for a past day,
whose policies would reach the drifters already expired (then also one ``warning:`` line).
The stages register what they make themselves (``tasks.deploy.register``,
``tasks.assimilate.collect``).
"""

from __future__ import annotations

import logging
from datetime import datetime
from pathlib import Path
from zoneinfo import ZoneInfo

from prefect import task
from prefect.cache_policies import NO_CACHE

from flows.settings import Settings
from flows.workspace import Workspace
from hardware.gateway.client import GatewayClient
from hardware.policy_attrs import windows as policy_windows
from tasks.assimilate.collect import collect
from tasks.deploy.publish import EXPIRY_MARGIN, day_policy_paths, deploy
from tasks.deploy.reach import source_attrs
from tasks.deploy.register import register_deployment
from tasks.deploy.target import DeployConfigError
from tasks.ingest.region import default_region_path
from tasks.ingest.stage import as_region
from tasks.mission import load_mission

log = logging.getLogger("driftnav.deploy")

SKIP_NOTE = "deploy skipped: no gateway configured (set DRIFTNAV_GATEWAY_URL or pass --gateway)"
NO_DEPLOY_NOTE = "deploy skipped: --no-deploy"


def today_in(tz: str, now: datetime | None = None) -> str:
    """The local calendar day (YYYY-MM-DD) in time zone ``tz`` at ``now`` (default: the clock)."""
    return (now.astimezone(ZoneInfo(tz)) if now else datetime.now(ZoneInfo(tz))).date().isoformat()


def deploy_decision(date: str, tz: str, *, deploy: bool | None, gateway: bool, now: datetime | None = None) -> dict:
    """Whether a run of operational day ``date`` (YYYY-MM-DD in ``tz``) deploys: ``{"deploy":
    True}`` or ``{"deploy": False, "skipped": "deploy skipped: ...", "warning": text or None}``
    (the text of the run's ``warning:`` line).
    ``deploy``: the run's ``--deploy/--no-deploy`` (None: deploy when a gateway is configured);
    ``gateway``: whether one is. A day before today (in ``tz``) is never deployed: its files
    would expire before a drifter installs them."""
    if deploy is False:
        return {"deploy": False, "skipped": NO_DEPLOY_NOTE, "warning": None}
    if not gateway:
        return {"deploy": False, "skipped": SKIP_NOTE, "warning": None}
    today = today_in(tz, now)
    if date < today:
        why = f"{date} is a past day (today is {today} in {tz}); its policies are not sent to the drifters"
        return {"deploy": False, "skipped": f"deploy skipped: {why}", "warning": f"deploy skipped: {why}"}
    return {"deploy": True}


def deploy_line(res: dict) -> str:
    """The run's one deploy line (see the module docstring); ``drifters``: those the set
    reaches (``res["reaches"]`` when the set's default variant goes to the whole fleet, else the
    assigned ones); `` reach_files=N`` at the end when the set holds per-drifter reach files
    (``files`` counts them too)."""
    if res.get("skipped"):
        return res["skipped"]
    s = res["set"]
    line = f"deployed: set={s['id']} files={s['files']} drifters={res.get('reaches', s['drifters'])}"
    n = len(res.get("reach_files") or ())
    return line + (f" reach_files={n}" if n else "")


def fleet_size(target) -> int:
    """Drifters of the gateway's fleet that are not revoked: who a set with a default variant
    reaches (the gateway's set record counts explicit assignments only)."""
    with GatewayClient(target.url, target.token, timeout=30) as c:
        return sum(1 for row in c.fleet() if not row.revoked)


def expired_already(policy_paths, now: datetime | None = None) -> datetime | None:
    """When the signed files of ``policy_paths`` would expire (their last window's end +
    ``EXPIRY_MARGIN``, UTC), if that is not after ``now``: a past day, which deploy refuses
    before it signs anything; None when they are still good."""
    ends = [policy_windows(source_attrs(p))[-1][1] for p in policy_paths]  # a whole file or a tiled folder
    expires = max(ends) + EXPIRY_MARGIN
    return expires if expires <= (now or datetime.now(expires.tzinfo)) else None


def deploy_day(*, date: str, mission: str | None = None, region=None, out: str | None = None,
               gateway: str | None = None, token_file: str | None = None, key: str | None = None,
               policy_paths=None, assignment: dict | None = None, settings: Settings | None = None,
               policy_ids: list[str] | None = None, flow_run_id: str | None = None,
               catalog: str | None = None, reaches: dict | None = None) -> dict:
    """Publish one day's policies (and the mission's assignment) on the configured gateway;
    ``{"skipped": note}`` when there is none. Registers each signed file (kind ``policy_file``)
    and the publication (kind ``deployment``) in the workspace's catalog
    (``tasks.deploy.register``). ``assignment`` (drifter -> variant) overrides the mission
    file's (a mission made with ``--assign``); ``reaches`` (drifter -> route, half-width) the
    mission file's (tasks.mission: per-drifter reach files); ``region``: RegionConfig or config path;
    ``settings``: the environment the caller resolved (default: read now)."""
    s = settings or Settings.from_env()
    target = s.gateway(gateway, token_file)
    if target is None:
        log.info(SKIP_NOTE)
        return {"skipped": SKIP_NOTE}
    m = load_mission(mission) if mission and assignment is None else None
    cfg = as_region(region or (m.region_path if m and m.region_path else None) or default_region_path())
    ws = Workspace.at(out, catalog=catalog, settings=s)
    run_dir = ws.run_dir(cfg.region_id, date)
    paths = list(policy_paths) if policy_paths is not None else day_policy_paths(run_dir, m.variants if m else None)
    if not paths:
        raise ValueError(f"no policies for {cfg.region_id} {date} in {run_dir}/policies: run "
                         f"`driftnav daily --date {date}`" + (f" or `driftnav mission {mission}`" if mission else "")
                         + " first (or pass --workspace to the workspace that has them)")
    expired = expired_already(paths)
    if expired is not None:
        raise DeployConfigError(f"the policies of {date} expired at {expired:%Y-%m-%d %H:%M} UTC (last window + "
                                f"{EXPIRY_MARGIN}): a past day is not deployed; run `driftnav daily` for today")
    res = deploy(paths, date=date, out_dir=Path(run_dir) / "deploy", target=target,
                 signing_key=s.signing_key_path(key), mission=mission,
                 assignment=assignment if assignment is not None else (m.assignment if m else None),
                 reaches=reaches if reaches is not None else (m.reaches if m else None))
    from catalog import Catalog  # DuckDB and the store: only once something was published

    ids = register_deployment(Catalog(ws.catalog_root), res, region_id=cfg.region_id, gateway_url=target.url,
                              mission=mission, flow_run_id=flow_run_id, policy_ids=policy_ids)
    res["deployment"] = ids["deployment"]
    res["policy_file_ids"] = ids["policy_files"]
    if res.get("default_variant"):
        res["reaches"] = fleet_size(target)
    return res


def collect_logs(*, gateway: str | None = None, token_file: str | None = None, region=None,
                 out: str | None = None, settings: Settings | None = None, catalog: str | None = None):
    """Collect every uncollected chunk into the workspace's catalog (``tasks.assimilate.collect``)."""
    s = settings or Settings.from_env()
    target = s.gateway(gateway, token_file)
    if target is None:
        raise DeployConfigError("no gateway configured: pass --gateway URL or set DRIFTNAV_GATEWAY_URL")
    return collect(target, Workspace.at(out, catalog=catalog, settings=s).catalog_root,
                   region=region or default_region_path())


@task(name="deploy", cache_policy=NO_CACHE)
def deploy_stage(date: str, policy_paths: list[str], region, ws: Workspace, settings: Settings,
                 mission: str | None = None, assignment: dict | None = None, deploy: bool | None = None,
                 policy_ids: list[str] | None = None, flow_run_id: str | None = None,
                 reaches: dict | None = None) -> dict:
    """The flows' deploy stage: publish the policies just built, or skip with the reason
    (:func:`deploy_decision`); the result carries ``line`` (:func:`deploy_line`) and, for a
    past day, ``warning``. ``region``: the flow's loaded RegionConfig."""
    cfg = region
    decision = deploy_decision(date, cfg.timezone, deploy=deploy, gateway=settings.gateway() is not None)
    if not decision["deploy"]:
        res = {"skipped": decision["skipped"], "warning": decision["warning"]}
    else:
        res = deploy_day(date=date, mission=mission, region=cfg, out=str(ws.root), catalog=ws.catalog_root,
                         policy_paths=policy_paths, assignment=assignment, settings=settings,
                         policy_ids=policy_ids, flow_run_id=flow_run_id, reaches=reaches)
    res["line"] = deploy_line(res)
    log.info(res["line"])
    return res
