"""The served deployments of ``driftnav serve``: ``daily`` and ``assimilate`` on cron schedules
(the region's time zone), ``mission`` manual. ``prefect.yaml`` describes the same three for
``prefect deploy`` (tests/test_flows.py keeps the two in step).

Where the scheduled runs write and which gateway they talk to: the workspace given to ``serve``
(else ``$DRIFTNAV_HOME``, else ``./driftnav-data``, made absolute) is every deployment's default
``workspace`` parameter (visible and changeable in the Prefect UI); the served runs start from
this process and inherit its environment, so its ``DRIFTNAV_GATEWAY_URL``, token file and
signing key. (Prefect refuses ``job_variables`` on served deployments; ``prefect.yaml`` passes
the same settings to worker runs through them, as :func:`worker_env` lists.)
"""

from __future__ import annotations

from prefect import serve as prefect_serve

from flows.assimilate import assimilate as assimilate_flow
from flows.daily import daily as daily_flow
from flows.mission import mission as mission_flow
from flows.settings import ENV, Settings
from flows.zombies import install_zombie_automation

PASSED_ENV = ("home", "catalog", "gateway_url", "gateway_token_file", "signing_key")


def worker_env(settings: Settings, workspace: str | None) -> dict:
    """The settings a run started elsewhere needs, as environment (prefect.yaml's
    ``job_variables["env"]``): the workspace (absolute) and the fleet link; unset ones are left
    out. The token itself is never copied, only the name of its file."""
    env = {ENV[k]: getattr(settings, k) for k in PASSED_ENV if getattr(settings, k)}
    env[ENV["home"]] = str(settings.workspace_root(workspace))
    return env


def deployments(daily_schedule, assimilate_schedule, *, region: str | None = None, workspace: str | None = None,
                settings: Settings | None = None) -> list:
    """The three RunnerDeployments (not yet served)."""
    s = settings or Settings.from_env()
    ws = str(s.workspace_root(workspace))
    common = {"workspace": ws, **({"region": region} if region else {})}
    return [
        daily_flow.to_deployment(name="daily", schedules=[daily_schedule], parameters=common,
                                 description="Daily navigation policies: pull the forecast, tide phases, solve "
                                             "every phase x path variant, register, deploy (or say why not)."),
        assimilate_flow.to_deployment(name="assimilate", schedules=[assimilate_schedule], parameters=common,
                                      description="The feedback loop: collect the day's logs from the gateway, "
                                                  "assimilate the day; the summary says what the gate decided "
                                                  "and which analysis tomorrow uses."),
        mission_flow.to_deployment(name="mission", parameters=common,
                                   description="Prepare a mission (manual trigger), e.g. parameters "
                                               "{\"name\": \"walnut-grove-split\"}."),
    ]


def serve_deployments(daily_schedule, assimilate_schedule, *, region: str | None = None,
                      workspace: str | None = None) -> None:
    """Install the heartbeat zombie automation and serve :func:`deployments` until stopped."""
    install_zombie_automation()
    prefect_serve(*deployments(daily_schedule, assimilate_schedule, region=region, workspace=workspace))
