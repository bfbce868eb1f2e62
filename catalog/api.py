"""The module-level API on the default catalog (the contract analysts use in notebooks):
``catalog.search``, ``catalog.open``, ``catalog.lineage``, ``catalog.sql``.

The default catalog is ``$DRIFTNAV_CATALOG`` (a path or an fsspec URL), else
``./driftnav-data/catalog``; one :class:`~catalog.core.Catalog` per root is kept for the process
(it holds no open connection, only the root's store and index settings). Units as in
:class:`~catalog.core.Catalog`: times UTC, ``search``'s ``bbox`` lon/lat degrees (``bbox_crs="native"``:
metres of the region CRS).
"""

from __future__ import annotations

import os

import pandas as pd

from .core import DEFAULT_ROOT, ENV_VAR, Catalog, default_root

_CATALOGS: dict[str, Catalog] = {}


def get_catalog(root=None) -> Catalog:
    """The catalog at ``root``, else ``$DRIFTNAV_CATALOG``, else ``./driftnav-data/catalog`` (cached)."""
    root = str(root if root is not None else default_root())
    key = root if "://" in root else os.path.abspath(root)
    if key not in _CATALOGS:
        _CATALOGS[key] = Catalog(root)
    return _CATALOGS[key]


def search(kind=None, time=None, bbox=None, region=None, drifter=None, bbox_crs: str = "lonlat",
           **filters) -> pd.DataFrame:
    """:meth:`Catalog.search` on the default catalog: ``bbox`` in lon/lat degrees, or metres of
    the region CRS with ``bbox_crs="native"``."""
    return get_catalog().search(kind=kind, time=time, bbox=bbox, region=region, drifter=drifter,
                                bbox_crs=bbox_crs, **filters)


def open(asset_id: str, *, bbox=None, bbox_crs: str = "lonlat"):  # noqa: A001 - the contract's name
    """:meth:`Catalog.open` on the default catalog (``bbox``: a tiled policy on that box,
    lon/lat degrees unless ``bbox_crs="native"``)."""
    return get_catalog().open(asset_id, bbox=bbox, bbox_crs=bbox_crs)


def lineage(asset_id: str, **kwargs) -> pd.DataFrame:
    """:meth:`Catalog.lineage` on the default catalog."""
    return get_catalog().lineage(asset_id, **kwargs)


def sql(query: str, params=None) -> pd.DataFrame:
    """:meth:`Catalog.sql` on the default catalog."""
    return get_catalog().sql(query, params)


__all__ = ["DEFAULT_ROOT", "ENV_VAR", "get_catalog", "search", "open", "lineage", "sql"]
