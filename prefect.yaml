# The same deployments `driftnav serve` serves (flows/serving.py), for `prefect deploy --all` with a work pool.
#   prefect server start                       # schedules need a server
#   export PREFECT_API_URL=http://127.0.0.1:4200/api
#   prefect work-pool create driftnav --type process
#   export DRIFTNAV_REPO=$PWD DRIFTNAV_HOME=/srv/driftnav-data DRIFTNAV_GATEWAY_URL=http://gw:8000 \
#          DRIFTNAV_GATEWAY_TOKEN_FILE=/srv/op.token DRIFTNAV_SIGNING_KEY=/srv/keys/signing.key
#   prefect deploy --all && prefect worker start --pool driftnav
# job_variables pass those settings (read when `prefect deploy` runs) to every worker run.
# Schedules are in the embedded region's time zone (tasks/ingest/data/walnut_grove.yaml
# `timezone`; tests/test_flows.py checks they agree); assimilate runs after the day's missions.
# Entrypoints are loaded by path with flows/ first on sys.path: no module in flows/ may be named
# like a package (tests/test_flows_layout.py). Each run installs the heartbeat zombie automation
# and marks runs killed in its workspace Crashed (README, flows/zombies.py).
# tests/test_served.py runs prefect deploy --all against a real server.
name: driftnav
prefect-version: 3.0.0

build: null
push: null
pull:
  - prefect.deployments.steps.set_working_directory:
      directory: "{{ $DRIFTNAV_REPO }}"

definitions:
  job_variables: &driftnav_env
    env:
      DRIFTNAV_HOME: "{{ $DRIFTNAV_HOME }}"
      DRIFTNAV_CATALOG: "{{ $DRIFTNAV_CATALOG }}"
      DRIFTNAV_GATEWAY_URL: "{{ $DRIFTNAV_GATEWAY_URL }}"
      DRIFTNAV_GATEWAY_TOKEN_FILE: "{{ $DRIFTNAV_GATEWAY_TOKEN_FILE }}"
      DRIFTNAV_SIGNING_KEY: "{{ $DRIFTNAV_SIGNING_KEY }}"

deployments:
  - name: daily
    description: Daily navigation policies (pull forecast, tide phases, solve per tide phase x path variant, register, deploy or say why not).
    entrypoint: flows/daily.py:daily
    parameters: {}
    schedules:
      - cron: "0 4 * * *"
        timezone: America/Los_Angeles
        active: true
    work_pool:
      name: driftnav
      job_variables: *driftnav_env
  - name: assimilate
    description: The feedback loop - collect the day's logs from the gateway, assimilate the day; the summary says what the gate decided and which analysis tomorrow uses.
    entrypoint: flows/assimilate.py:assimilate
    parameters: {}
    schedules:
      - cron: "30 21 * * *"
        timezone: America/Los_Angeles
        active: true
    work_pool:
      name: driftnav
      job_variables: *driftnav_env
  - name: mission
    description: "Prepare a mission (manual trigger), e.g. parameters {\"name\": \"walnut-grove-split\"}."
    entrypoint: flows/mission.py:mission
    parameters: {}
    work_pool:
      name: driftnav
      job_variables: *driftnav_env
