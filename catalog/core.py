"""The :class:`Catalog`: one root (a local folder or an fsspec URL) with its content-addressed
store (:mod:`catalog.store`) and DuckDB index (:mod:`catalog.connection`, :mod:`catalog.index`).

A thin facade: registration records live in :mod:`catalog.records`, queries in
:mod:`catalog.queries`, table appends in :mod:`catalog.appends`, decoding in
:mod:`catalog.formats`, store checks in :mod:`catalog.integrity`.

Creating a ``Catalog`` touches nothing. Reads of a root without a catalog raise
:class:`~catalog.connection.CatalogNotFoundError`; the first write creates it.

Units everywhere: times UTC; ``bbox`` of a registration metres of the region CRS; ``bbox`` of
:meth:`Catalog.search` degrees lon/lat unless ``bbox_crs="native"``; of :meth:`Catalog.passive`
metres unless ``bbox_crs="lonlat"``.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import pandas as pd
import xarray as xr

from catalog.ncio import NETCDF_LOCK

from . import index as ix, integrity, queries
from .appends import append_table
from .connection import open_index
from .formats import decode_bytes
from .records import Batch, dataset_metadata
from .store import Store
from .tiled import open_window

DEFAULT_ROOT = "./driftnav-data/catalog"  # the workspace default of flows/
ENV_VAR = "DRIFTNAV_CATALOG"


def default_root() -> str:
    """The analyst's default, ``import catalog`` with no root given: the same rule the CLI and the
    flows resolve once (``flows.settings.Settings``) — ``$DRIFTNAV_CATALOG``, else
    ``$DRIFTNAV_HOME/catalog``, else ``./driftnav-data/catalog``. The flows always pass their root."""
    home = os.environ.get("DRIFTNAV_HOME")
    return os.environ.get(ENV_VAR) or (str(Path(home) / "catalog") if home else DEFAULT_ROOT)


class Catalog:
    """A catalog rooted at ``root`` (local folder or fsspec URL; default :func:`default_root`).

    ``timeout`` (s): how long a call waits for another process's database lock (local) or
    writer lock (remote) before :class:`~catalog.index.CatalogBusyError`. ``storage_options``
    go to fsspec."""

    def __init__(self, root=None, *, timeout: float = 30.0, **storage_options):
        self.root = str(root if root is not None else default_root())
        self.store = Store(self.root, **storage_options)
        self.timeout = float(timeout)
        self.index = open_index(self.store, self.root, self.timeout)

    def __repr__(self) -> str:
        return f"Catalog({self.root!r})"

    @property
    def db_path(self) -> str:
        """The DuckDB file that is opened (for remote roots, the local cached copy)."""
        return self.index.db_path

    def exists(self) -> bool:
        """Whether a catalog (its ``catalog.duckdb``) is at the root."""
        return self.index.exists()

    def create(self) -> "Catalog":
        """Create the root and an empty index if there is none (a writer; idempotent)."""
        with self.index.writer():
            pass
        return self

    def check_writable(self) -> None:
        """Fail now, with one line naming ``--catalog``/``DRIFTNAV_CATALOG``, if registrations
        could not be written (a read-only folder or database file, or a remote backend without
        the writer lock). Creates the root folder; call it at the start of a run that will
        register. :class:`~catalog.connection.CatalogNotWritableError`."""
        self.index.check_writable()

    # --- registration --------------------------------------------------------------------
    @contextlib.contextmanager
    def batch(self):
        """Collect registrations and commit them in **one** transaction on exit (a reader sees
        all or none); an exception inside the block registers nothing. Objects are copied into
        the store as they are added — unreferenced objects are harmless."""
        b = Batch(self.store)
        yield b
        if b.rows or b.edges:
            with self.index.writer() as con:
                ix.insert_assets(con, b.rows, b.edges)

    def register(self, path, kind: str, *, region=None, crs=None, bbox=None, time_start=None,
                 time_end=None, tide_phase=None, path_variant=None, drifter=None, mission=None,
                 flow_run_id=None, code_version=None, properties=None, derived_from=()) -> str:
        """Copy the file at ``path`` into the store and index it; returns its asset id
        (``"<kind>:<sha256[:16]>"``). Idempotent: the same bytes and kind give the same id and
        no second row (new lineage edges are still added).

        ``bbox`` = (xmin, ymin, xmax, ymax) in metres of ``crs`` (the region CRS); the lon/lat
        box is computed from it. Times are UTC-aware (a date means 00:00 UTC); one time alone
        is an instant. ``derived_from``: parent ids, (id, relation) pairs or {id: relation}."""
        with self.batch() as b:
            return b.register(path, kind, region=region, crs=crs, bbox=bbox, time_start=time_start,
                              time_end=time_end, tide_phase=tide_phase, path_variant=path_variant,
                              drifter=drifter, mission=mission, flow_run_id=flow_run_id,
                              code_version=code_version, properties=properties, derived_from=derived_from)

    def register_bytes(self, data, kind: str, *, suffix: str = ".json", **meta) -> str:
        """Like :meth:`register` for in-memory content: ``bytes`` (with ``suffix``) or a
        dict/list stored as canonical JSON (deployment and mission records)."""
        with self.batch() as b:
            return b.register_bytes(data, kind, suffix=suffix, **meta)

    def register_dataset(self, path, kind: str, **meta) -> str:
        """:meth:`register` a netCDF file, taking region, CRS, bbox, time range, tide phase and
        path variant from its attributes (:func:`catalog.records.dataset_metadata`); explicit
        ``meta`` wins."""
        with NETCDF_LOCK, xr.open_dataset(path) as ds:
            derived = dataset_metadata(ds)
        derived.update({k: v for k, v in meta.items() if v is not None})
        return self.register(path, kind, **derived)

    # --- queries -------------------------------------------------------------------------
    def search(self, kind=None, time=None, bbox=None, region=None, drifter=None, tide_phase=None,
               path_variant=None, mission=None, bbox_crs: str = "lonlat", limit=None,
               flow_run_id=None) -> pd.DataFrame:
        """Assets matching every given filter, ordered by ``time_start``.

        ``time``: (start, end) pair (an end given as a date includes that whole UTC day), one
        instant, or a date (the whole UTC day) — assets whose [time_start, time_end] overlaps
        it. ``bbox``: (xmin, ymin, xmax, ymax) — assets whose box intersects it, in degrees
        lon/lat WGS84 (``bbox_crs="lonlat"``, the default, the STAC habit; a box outside
        ±180/±90 is refused as metres given by mistake) or metres of the assets' region CRS
        (``bbox_crs="native"``; only compare within one CRS, e.g. with ``region=``). ``kind``
        may be a list. A ``region``
        no asset has raises :class:`~catalog.queries.UnknownRegionError` listing those that
        exist. ``properties`` comes back as dicts."""
        return queries.search(self.index, kind=kind, time=time, bbox=bbox, region=region, drifter=drifter,
                              tide_phase=tide_phase, path_variant=path_variant, mission=mission,
                              bbox_crs=bbox_crs, limit=limit, flow_run_id=flow_run_id)

    def regions(self) -> list[str]:
        """The region ids that the catalog's assets carry."""
        return queries.regions(self.index)

    def get(self, asset_id: str) -> dict:
        """The asset's row as a dict (``properties`` decoded); :class:`~catalog.queries.UnknownAssetError`."""
        return queries.get(self.index, asset_id)

    def location(self, asset_id: str) -> str:
        """Where the asset's bytes are *now*: the file path (local) or URL under this root —
        not necessarily the recorded ``uri`` of a catalog that was copied or moved since."""
        return self.store.location(self.get(asset_id)["uri"])

    def verify(self, asset_id: str) -> bool:
        """True when the stored bytes still hash to the recorded SHA-256."""
        return integrity.verify(self, asset_id)[0].status == integrity.OK

    def verify_all(self, asset_id: str | None = None) -> list[integrity.Check]:
        """One :class:`~catalog.integrity.Check` per asset (or for ``asset_id``), each naming
        the file it read."""
        return integrity.verify(self, asset_id)

    def read_bytes(self, asset_id: str) -> bytes:
        """The artifact's bytes, after checking their SHA-256
        (:class:`~catalog.store.CorruptArtifactError` names the file read)."""
        row = self.get(asset_id)
        return self.store.read_verified(row["uri"], row["sha256"], what=str(asset_id))

    def open(self, asset_id: str, *, bbox=None, bbox_crs: str = "lonlat"):
        """The artifact's content, after checking its SHA-256 on the very bytes decoded:
        netCDF -> ``xarray.Dataset`` (loaded, file closed); Parquet/CSV -> ``pandas.DataFrame``
        (GeoParquet/GeoJSON/GeoPackage -> ``geopandas.GeoDataFrame``); JSON -> dict/list;
        anything else -> bytes. A hash mismatch raises :class:`~catalog.store.CorruptArtifactError`.

        ``bbox`` (xmin, ymin, xmax, ymax; lon/lat degrees, or metres of the region CRS with
        ``bbox_crs="native"``), for a ``tiled_policy`` only: the policy on the cells whose centre
        lies in the box, as a policy dataset read from only the tiles the box meets
        (:func:`catalog.tiled.open_window`)."""
        if bbox is not None:
            return open_window(self, asset_id, bbox, bbox_crs)
        row = self.get(asset_id)
        data = self.store.read_verified(row["uri"], row["sha256"], what=str(asset_id))
        return decode_bytes(data, row["uri"])

    def lineage(self, asset_id: str, *, descendants: bool = False, max_depth: int = 64) -> pd.DataFrame:
        """Ancestors of ``asset_id`` (recursive; ``depth`` 1 = direct parents), with the edge's
        relation, flow run and code version and the related asset's kind/metadata; with
        ``descendants=True`` also everything derived from it (``direction`` tells which)."""
        return queries.lineage(self.index, asset_id, descendants=descendants, max_depth=max_depth)

    def sql(self, query: str, params=None) -> pd.DataFrame:
        """Run SQL on a read-only connection with tables ``assets``, ``lineage`` and views
        ``fixes``, ``velocities`` (see :mod:`catalog.tables` for their units)."""
        return queries.sql(self.index, query, params)

    def sql_typed(self, query: str, params=None) -> tuple[pd.DataFrame, list[str]]:
        """:meth:`sql` and each result column's DuckDB type name (a DATE and a naive TIMESTAMP
        share one pandas dtype; ``driftnav catalog sql`` prints each by its type)."""
        return queries.sql_typed(self.index, query, params)

    # --- row tables ----------------------------------------------------------------------
    def passive(self, bbox=None, time=None, *, table: str = "velocities", bbox_crs: str = "native",
                tide_phase=None, drifter=None, region=None, mission=None, columns=None) -> pd.DataFrame:
        """Passive rows inside a box during one or more time windows — "all passive velocities
        inside this box during the ebb last week". ``table="fixes"`` keeps ``mode = 'drift'``
        fixes only (motors off: water measurements); velocities are passive by construction.

        ``bbox``: (xmin, ymin, xmax, ymax) metres in the region CRS (``bbox_crs="native"``, columns
        x/y) or degrees (``"lonlat"``, columns lon/lat). ``time``: a (start, end) pair, a date,
        or a list of (start, end) windows (e.g. each ebb of a week): rows with start <= time <= end."""
        query, params = queries.passive_sql(bbox, time, table=table, bbox_crs=bbox_crs, tide_phase=tide_phase,
                                            drifter=drifter, region=region, mission=mission, columns=columns)
        return self.sql(query, params)

    def append_fixes(self, df: pd.DataFrame, *, crs=None, flow_run_id=None, code_version=None,
                     derived_from=(), properties=None, parents_by_drifter=None) -> list[str]:
        """Validate GPS fixes (schema :data:`catalog.tables.FIXES`), write one Parquet file per
        UTC date and drifter atomically and register each as a ``fixes`` asset with its
        ``drifter``, all in one transaction. Any invalid row rejects the whole frame
        (:class:`catalog.tables.InvalidRowsError`). ``crs``: the region CRS of x/y (metres);
        without it only the lon/lat box is indexed. Lineage: each asset derives from
        ``derived_from`` and from ``parents_by_drifter[its drifter]`` ({drifter: ids}). Returns
        the asset ids (one per date and drifter); the same rows appended again give the same
        files and ids (no duplicates)."""
        return append_table(self, "fixes", df, crs=crs, flow_run_id=flow_run_id, code_version=code_version,
                            derived_from=derived_from, properties=properties, parents_by_drifter=parents_by_drifter)

    def append_velocities(self, df: pd.DataFrame, *, crs=None, flow_run_id=None, code_version=None,
                          derived_from=(), properties=None, parents_by_drifter=None) -> list[str]:
        """As :meth:`append_fixes` for passive velocities (schema :data:`catalog.tables.VELOCITIES`,
        u/v m/s east/north)."""
        return append_table(self, "velocities", df, crs=crs, flow_run_id=flow_run_id, code_version=code_version,
                            derived_from=derived_from, properties=properties, parents_by_drifter=parents_by_drifter)
