"""driftnav data catalog: every product findable and loadable by analysts.

Artifacts live in a content-addressed fsspec store (:mod:`catalog.store`), metadata and lineage in
an embedded DuckDB file (:mod:`catalog.index`), GPS fixes and passive velocities in hive-
partitioned Parquet (:mod:`catalog.tables`). The contract: ``catalog.search``, ``catalog.open``,
``catalog.lineage``, ``catalog.sql`` on the default catalog (``$DRIFTNAV_CATALOG`` or
``./driftnav-data/catalog``), and :class:`catalog.Catalog` for an explicit root.
"""

from .api import (
    Batch,
    Catalog,
    UnknownAssetError,
    get_catalog,
    lineage,
    open,  # noqa: A004 - the contract's name
    search,
    sql,
)
from .index import KINDS, CatalogBusyError
from .store import CorruptArtifactError, Store
from .tables import FIXES, VELOCITIES, InvalidRowsError

__all__ = [
    "Batch", "Catalog", "CatalogBusyError", "CorruptArtifactError", "FIXES", "InvalidRowsError",
    "KINDS", "Store", "UnknownAssetError", "VELOCITIES", "get_catalog", "lineage", "search", "sql",
]  # `open` is deliberately not in __all__: `from catalog import *` must not shadow builtins.open
