"""driftnav stages: ingest -> solve -> deploy -> assimilate, as plain Prefect-free functions."""

from tasks.numba_target import prefer_wide_vectors

prefer_wide_vectors()  # before any submodule imports numba (see tasks/numba_target.py)
