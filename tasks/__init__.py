"""driftnav stages: ingest -> solve -> deploy -> assimilate, as plain Prefect-free functions."""
