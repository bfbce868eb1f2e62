"""Read named GIS layers (GeoPackage, GeoJSON, Shapefile) with geopandas/pyogrio, reprojected
to the region CRS (metres); write a region's layers as one GeoPackage (the data scripts). A layer is either a layer of a multi-layer file (GeoPackage) or,
for single-layer formats, a file ``<folder>/<layer>.<ext>`` next to the configured path."""

from __future__ import annotations

import os
from pathlib import Path

import geopandas as gpd
import pyogrio

from catalog.atomic import atomic_output

_SINGLE_LAYER_EXT = (".geojson", ".json", ".shp")


def list_layers(path: str | Path) -> list[str]:
    """Layer names available at ``path`` (a multi-layer file, or a folder of single-layer files)."""
    path = Path(path)
    if path.is_dir():
        return sorted({p.stem for p in path.iterdir() if p.suffix.lower() in _SINGLE_LAYER_EXT})
    if not path.exists():
        raise ValueError(f"GIS layers file {str(path)!r} does not exist")
    return [str(name) for name, _ in pyogrio.list_layers(path)]


def read_layer(path: str | Path, layer: str, crs: str) -> gpd.GeoDataFrame:
    """Features of ``layer`` reprojected to ``crs`` (an ``EPSG:nnnn`` code, metres).

    Raises ValueError for a missing file/layer or a layer without a CRS (never guess one)."""
    path = Path(path)
    if path.is_dir():
        files = [p for p in path.iterdir() if p.stem == layer and p.suffix.lower() in _SINGLE_LAYER_EXT]
        if not files:
            raise ValueError(f"GIS layer {layer!r} not found in folder {str(path)!r} (have {list_layers(path)})")
        gdf = gpd.read_file(sorted(files)[0], engine="pyogrio")
    else:
        available = list_layers(path)
        if layer not in available and path.suffix.lower() not in _SINGLE_LAYER_EXT:
            raise ValueError(f"GIS layer {layer!r} not found in {str(path)!r} (have {available})")
        kwargs = {} if path.suffix.lower() in _SINGLE_LAYER_EXT else {"layer": layer}
        gdf = gpd.read_file(path, engine="pyogrio", **kwargs)
    if gdf.crs is None:
        raise ValueError(f"GIS layer {layer!r} in {str(path)!r} has no CRS; refusing to guess one")
    gdf = gdf[~(gdf.geometry.is_empty | gdf.geometry.isna())]
    return gdf.to_crs(crs)


def write_layers(path: str | Path, layers: dict, *, title: str, note: str, prefix: str) -> Path:
    """Write ``layers`` (name -> GeoDataFrame with a ``role`` column) to the GeoPackage ``path``
    atomically (a temp file in the same folder, then rename): each layer described as
    ``"{title}, layer {name} ({role}): {note}"`` and identified ``{prefix}_{name}``."""
    with atomic_output(path, ".gpkg") as tmp:
        os.unlink(tmp)  # the GPKG driver creates the file itself
        for name, gdf in layers.items():
            desc = f"{title}, layer {name} ({gdf['role'].iloc[0]}): {note}"
            gdf.to_file(tmp, layer=name, driver="GPKG", engine="pyogrio",
                        layer_options={"DESCRIPTION": desc, "IDENTIFIER": f"{prefix}_{name}"})
    return Path(path)
