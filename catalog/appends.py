"""Appending rows to the two Parquet tables (GPS fixes, passive velocities): validate the whole
frame (:mod:`catalog.tables`), write one Parquet file per UTC date and drifter atomically into
the store and register every file as an asset of the table's kind (its ``drifter`` set), all in
one catalog transaction.

Units: see :mod:`catalog.tables` (time UTC, x/y metres of ``crs``, lon/lat degrees, u/v m/s).
"""

from __future__ import annotations

import pandas as pd

from . import tables
from .args import derived_edges, normalise_crs
from .store import sha256_bytes


def append_table(catalog, name: str, df: pd.DataFrame, *, crs=None, flow_run_id=None, code_version=None,
                 derived_from=(), properties=None, parents_by_drifter=None) -> list[str]:
    """Rows of ``df`` into table ``name`` of ``catalog``; returns the asset ids (one per UTC
    date and drifter, in that order). Any invalid row rejects the whole frame
    (:class:`catalog.tables.InvalidRowsError`); the same rows appended again give the same files
    and ids. ``crs``: the CRS of x/y; without it only the lon/lat box is indexed. Lineage: every
    part derives from ``derived_from``, and a drifter's parts also from
    ``parents_by_drifter[drifter]`` (e.g. that drifter's log chunks)."""
    table = tables.to_arrow(name, df)
    parts = tables.partitions(name, table)
    crs = normalise_crs(str(crs)) if crs is not None else None
    store = catalog.store
    with catalog.batch() as b:
        for p in parts:
            uri = store.url(p.key)
            if not store.fs.exists(store.full_path(p.key)):
                store.write_bytes_atomic(p.key, p.data)
            single = p.common.get
            parents = list(derived_edges(derived_from)) + derived_edges((parents_by_drifter or {}).get(single("drifter"), ()))
            props = {"rows": p.n_rows, "table": name, "date": p.date, **(properties or {})}
            b.register_stored(
                uri, sha256_bytes(p.data), len(p.data), name, ".parquet",
                region=single("region"), crs=crs if p.bbox is not None else None,
                bbox=p.bbox if crs is not None else None, bbox_lonlat=p.bbox_lonlat,
                time_start=p.time_start, time_end=p.time_end, drifter=single("drifter"),
                mission=single("mission"), tide_phase=single("tide_phase"),
                flow_run_id=flow_run_id, code_version=code_version, properties=props,
                derived_from=parents)
    return b.ids
