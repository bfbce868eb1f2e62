"""Forecast adapters: one interface (``open_forecast``), one reader per model output format.

``READERS = {"cf_grid": ..., "ugrid": ..., "anuga": ...}`` (OpenDrift style); ``open_forecast(path, grid=...)``
detects the format (a ``cf_role = "mesh_topology"`` variable means UGRID, triangle ``volumes`` with
``xmomentum`` an ANUGA ``.sww``) and returns u, v
(m/s after ``tasks.ingest.qc.standardize``) on (time, y, x) of the solve grid, y up.
``validate_forecast`` is ``tasks.ingest.qc.validate_forecast``; ``ForecastError`` lives in
``tasks.ingest.errors`` and speed units in ``tasks.ingest.units``, below both.
"""

from tasks.ingest.adapters.base import (
    READERS,
    ForecastError,
    detect_format,
    load_netcdf,
    open_forecast,
)
from tasks.ingest.adapters import cf_grid as _cf_grid  # noqa: F401  (registers "cf_grid")
from tasks.ingest.adapters import ugrid as _ugrid  # noqa: F401  (registers "ugrid")
from tasks.ingest.adapters import anuga as _anuga  # noqa: F401  (registers "anuga")
from tasks.ingest.adapters.ugrid import Mesh, UgridRegridder, get_regridder, read_mesh
from tasks.ingest.qc import validate_forecast

__all__ = ["READERS", "ForecastError", "Mesh", "UgridRegridder", "detect_format",
           "get_regridder", "load_netcdf", "open_forecast", "read_mesh", "validate_forecast"]
