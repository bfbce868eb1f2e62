"""Ingest: GIS layers, region config, rasterised masks, flow forecasts per tide phase.

``build_inputs``/``write_inputs`` are imported lazily so that the light modules (region,
expressions, tides) import without the forecast adapters."""

from __future__ import annotations

__all__ = ["build_inputs", "write_inputs", "read_inputs"]


def __getattr__(name):
    if name in __all__:
        from tasks.ingest import inputs  # lazy: `import tasks.ingest` stays cheap for the CLI (xarray, rasterio)

        return getattr(inputs, name)
    raise AttributeError(f"module 'tasks.ingest' has no attribute {name!r}")
