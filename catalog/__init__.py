"""driftnav data catalog: every product findable and loadable by analysts.

Artifacts live in a content-addressed fsspec store (:mod:`catalog.store`), metadata and lineage in
an embedded DuckDB file (:mod:`catalog.index`, opened by :mod:`catalog.connection`), GPS fixes and
passive velocities in hive-partitioned Parquet (:mod:`catalog.tables`). The contract:
``catalog.search``, ``catalog.open``, ``catalog.lineage``, ``catalog.sql`` on the default catalog
(``$DRIFTNAV_CATALOG`` or ``./driftnav-data/catalog``; :mod:`catalog.api`), and
:class:`catalog.Catalog` for an explicit root (:mod:`catalog.core`). Maps for field engineers are
presentation and live in :mod:`catalog.maps`.
"""

from importlib import import_module as _import_module

# Each name is loaded from its module on first use (PEP 562), not here: the package pulls in
# DuckDB, pandas and xarray (about a second), and ``from catalog.atomic import atomic_output`` or
# the ``driftnav`` CLI's start-up need none of them.
_EXPORTS = {
    "get_catalog": "api", "lineage": "api", "open": "api", "search": "api", "sql": "api",
    "CatalogNotFoundError": "connection", "CatalogNotWritableError": "connection", "Catalog": "core",
    "KINDS": "index", "CatalogBusyError": "index", "UnknownAssetError": "queries", "UnknownRegionError": "queries",
    "Batch": "records", "CorruptArtifactError": "store", "Store": "store", "FIXES": "tables",
    "VELOCITIES": "tables", "InvalidRowsError": "tables", "LockLostError": "writer_lock",
    "RemoteWriteUnsupported": "writer_lock",
}


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'catalog' has no attribute {name!r}")
    value = getattr(_import_module(f".{_EXPORTS[name]}", __name__), name)
    globals()[name] = value  # once: later lookups do not come here
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))


__all__ = [
    "Batch", "Catalog", "CatalogBusyError", "CatalogNotFoundError", "CatalogNotWritableError",
    "CorruptArtifactError", "FIXES", "InvalidRowsError", "KINDS", "LockLostError", "RemoteWriteUnsupported",
    "Store", "UnknownAssetError", "UnknownRegionError", "VELOCITIES", "get_catalog", "lineage", "search", "sql",
]  # `open` is deliberately not in __all__: `from catalog import *` must not shadow builtins.open
