"""driftnav data catalog: every product findable and loadable by analysts.

Artifacts live in a content-addressed fsspec store (:mod:`catalog.store`), metadata and lineage in
an embedded DuckDB file (:mod:`catalog.index`, opened by :mod:`catalog.connection`), GPS fixes and
passive velocities in hive-partitioned Parquet (:mod:`catalog.tables`). The contract:
``catalog.search``, ``catalog.open``, ``catalog.lineage``, ``catalog.sql`` on the default catalog
(``$DRIFTNAV_CATALOG`` or ``./driftnav-data/catalog``; :mod:`catalog.api`), and
:class:`catalog.Catalog` for an explicit root (:mod:`catalog.core`). Maps for field engineers are
presentation and live in :mod:`catalog.maps`.
"""

from .api import get_catalog, lineage, open, search, sql  # noqa: A004 - `open` is the contract's name
from .connection import CatalogNotFoundError, CatalogNotWritableError
from .core import Catalog
from .index import KINDS, CatalogBusyError
from .queries import UnknownAssetError, UnknownRegionError
from .records import Batch
from .store import CorruptArtifactError, Store
from .tables import FIXES, VELOCITIES, InvalidRowsError
from .writer_lock import LockLostError, RemoteWriteUnsupported

__all__ = [
    "Batch", "Catalog", "CatalogBusyError", "CatalogNotFoundError", "CatalogNotWritableError",
    "CorruptArtifactError", "FIXES", "InvalidRowsError", "KINDS", "LockLostError", "RemoteWriteUnsupported",
    "Store", "UnknownAssetError", "UnknownRegionError", "VELOCITIES", "get_catalog", "lineage", "search", "sql",
]  # `open` is deliberately not in __all__: `from catalog import *` must not shadow builtins.open
