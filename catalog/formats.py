"""File formats by suffix: the media type recorded for an artifact, and how :meth:`Catalog.open`
decodes verified bytes (netCDF, Parquet/GeoParquet, GeoJSON/GeoPackage, CSV, JSON; anything else
stays bytes). Decoding happens in memory, on the very bytes whose SHA-256 was checked, so no
second read can see different content.
"""

from __future__ import annotations

import io
import json

import pandas as pd

from catalog.ncio import NETCDF_LOCK

from .store import artifact_suffix

MEDIA_TYPES = {
    ".nc": "application/x-netcdf",
    ".nc4": "application/x-netcdf",
    ".sww": "application/x-netcdf",  # ANUGA's output (netCDF)
    ".parquet": "application/vnd.apache.parquet",
    ".json": "application/json",
    ".geojson": "application/geo+json",
    ".gpkg": "application/geopackage+sqlite3",
    ".csv": "text/csv",
    ".tif": "image/tiff; application=geotiff",
    ".tiff": "image/tiff; application=geotiff",
    ".png": "image/png",
    ".svg": "image/svg+xml",
    ".html": "text/html",
    ".yaml": "application/yaml",
    ".yml": "application/yaml",
}


def media_type_of(suffix: str) -> str:
    return MEDIA_TYPES.get(suffix.lower(), "application/octet-stream")


def decode_bytes(data: bytes, name: str):
    """Decode verified artifact bytes by the suffix of ``name`` (see :meth:`Catalog.open`)."""
    suffix = artifact_suffix(name)
    if suffix in (".nc", ".nc4", ".cdf", ".sww"):
        import netCDF4
        import xarray as xr

        with NETCDF_LOCK:
            nc = netCDF4.Dataset("in-memory.nc", mode="r", memory=data)
            try:
                ds = xr.open_dataset(xr.backends.NetCDF4DataStore(nc)).load()
            finally:
                nc.close()
        return ds
    if suffix == ".parquet":
        import pyarrow.parquet as pq

        meta = pq.read_schema(io.BytesIO(data)).metadata or {}
        if b"geo" in meta:
            import geopandas as gpd

            return gpd.read_parquet(io.BytesIO(data))
        return pd.read_parquet(io.BytesIO(data))
    if suffix in (".geojson", ".gpkg"):
        import geopandas as gpd

        return gpd.read_file(io.BytesIO(data))
    if suffix in (".csv", ".csv.gz"):
        return pd.read_csv(io.BytesIO(data), compression="gzip" if suffix.endswith(".gz") else None)
    if suffix == ".json":
        return json.loads(data)
    return data
