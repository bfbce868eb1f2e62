"""The ingest stage's one error type, below every module that raises it (adapters, units, QC),
so that none of them has to import another to share it."""

from __future__ import annotations


class ForecastError(ValueError):
    """A forecast file or dataset is unusable; the message names the file and the problem."""
