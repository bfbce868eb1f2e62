"""Prefect flows of driftnav: ``daily`` (scheduled policy run) and ``mission`` (manual).

Prefect is imported only in this package; the science lives in ``tasks`` as plain functions.
Nothing else in the project imports ``flows``.
"""
