"""Assimilation of drifter logs into the next flow estimate (ROADMAP item 2).

This package will turn collected GPS logs into QC-flagged passive velocities and an analysis of
the flow, written in a forecast format that ``tasks.ingest.adapters`` reads, so the next daily
run can use it as its forecast source. The catalog already has the ``fixes``, ``velocities`` and
``analysis`` kinds and their table schemas (``catalog.tables``).
"""
