"""Registration records: the ``assets`` row and lineage edges of an artifact, batches of them
committed in one transaction, and the catalog metadata read from a driftnav dataset.

Units: times UTC; ``bbox`` metres of ``crs`` (the region CRS), ``bbox_lonlat`` degrees.
"""

from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path

import pandas as pd

from hardware.policy_attrs import grid_attrs

from . import index as ix
from .args import bbox_to_lonlat, check_bbox, derived_edges, name_of, normalise_crs, to_utc
from .formats import media_type_of
from .store import artifact_suffix


class Batch:
    """Registrations collected and committed in one transaction (see :meth:`Catalog.batch`)."""

    def __init__(self, store):
        self.store = store
        self.rows: list[dict] = []
        self.edges: list[dict] = []
        self.ids: list[str] = []

    def register(self, path, kind: str, **meta) -> str:
        ix.check_kind(kind)
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"register: path {str(path)!r} is not an existing file")
        sha, uri = self.store.put_file(path)
        return self._add(kind, sha, uri, path.stat().st_size, artifact_suffix(path), meta)

    def register_bytes(self, data, kind: str, *, suffix: str = ".json", **meta) -> str:
        ix.check_kind(kind)
        if isinstance(data, (dict, list)):
            data = canonical_json(data)
            suffix = ".json"
        if not isinstance(data, (bytes, bytearray)):
            raise ValueError(f"register_bytes: data must be bytes or a JSON-able dict/list, got {type(data).__name__}")
        sha, uri = self.store.put_bytes(bytes(data), suffix=suffix)
        return self._add(kind, sha, uri, len(data), suffix, meta)

    def register_stored(self, uri: str, sha256: str, size: int, kind: str, suffix: str, **meta) -> str:
        """Index an object already written into the store (table partitions)."""
        ix.check_kind(kind)
        return self._add(kind, sha256, uri, size, suffix, meta)

    def _add(self, kind, sha, uri, size, suffix, meta) -> str:
        row, parents = asset_row(kind, sha, uri, size, suffix, **meta)
        self.rows.append(row)
        for parent, relation in parents:
            self.edges.append({"asset_id": row["id"], "parent_id": parent, "relation": relation,
                               "flow_run_id": row["flow_run_id"], "code_version": row["code_version"]})
        self.ids.append(row["id"])
        return row["id"]


def dataset_metadata(ds) -> dict:
    """Catalog metadata found in a driftnav dataset's attributes (docs/interfaces.md): ``grid_*``
    -> crs and bbox (grid edges, metres); ``region_id``; ``tide_phase``/``path_variant``;
    ``valid_from``/``valid_to`` -> time range, else the range of a ``time`` coordinate (CF times
    decode to naive UTC). Missing attributes are simply left out."""
    attrs = dict(ds.attrs)
    meta: dict = {}
    if "grid_crs" in attrs:
        crs, grid = grid_attrs(attrs)
        meta["crs"], meta["bbox"] = crs, grid.bounds
    for src, dst in (("region_id", "region"), ("tide_phase", "tide_phase"), ("path_variant", "path_variant")):
        if attrs.get(src) not in (None, ""):
            meta[dst] = str(attrs[src])
    if attrs.get("valid_from") and attrs.get("valid_to"):
        meta["time_start"], meta["time_end"] = to_utc(str(attrs["valid_from"])), to_utc(str(attrs["valid_to"]))
    elif "time" in ds.coords and ds["time"].size:
        t = pd.to_datetime(ds["time"].values.ravel())
        t = t.tz_localize("UTC") if t.tz is None else t.tz_convert("UTC")
        meta["time_start"], meta["time_end"] = t.min(), t.max()
    return meta


def canonical_json(obj) -> bytes:
    """Sorted-key compact JSON: equal records give equal bytes, hence equal ids."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str).encode()


def asset_row(kind, sha, uri, size, suffix, *, region=None, crs=None, bbox=None,
              bbox_lonlat=None, time_start=None, time_end=None, tide_phase=None, path_variant=None,
              drifter=None, mission=None, flow_run_id=None, code_version=None, properties=None,
              derived_from=()) -> tuple[dict, list[tuple[str, str]]]:
    """One ``assets`` row (columns of :mod:`catalog.index`) and its lineage edges as (parent id,
    relation) pairs, every argument normalised and checked (:mod:`catalog.args`). Writes nothing."""
    bbox = check_bbox(bbox)
    crs = normalise_crs(str(crs)) if crs is not None else None
    if bbox is not None and crs is None:
        raise ValueError("bbox is in the region CRS (metres): pass crs= (e.g. 'EPSG:32610') with it")
    lonlat = check_bbox(bbox_lonlat, "bbox_lonlat") if bbox_lonlat is not None else (
        bbox_to_lonlat(bbox, crs) if bbox is not None else None)
    t0, t1 = to_utc(time_start, "time_start"), to_utc(time_end, "time_end")
    t0, t1 = (t0 if t0 is not None else t1), (t1 if t1 is not None else t0)
    if t0 is not None and t1 < t0:
        raise ValueError(f"time_end {t1} is before time_start {t0}")
    props = dict(properties or {})
    if tide_phase is not None and hasattr(tide_phase, "to_dict"):
        props.setdefault("tide_phase_window", tide_phase.to_dict())
    try:
        props_json = json.dumps(props, sort_keys=True, default=_json_default) if props else None
    except (TypeError, ValueError) as exc:
        raise ValueError(f"properties must be JSON-serialisable: {exc}") from None
    edges = derived_edges(derived_from)
    row = {
        "id": ix.asset_id(kind, sha), "kind": kind, "uri": uri, "sha256": sha,
        "size_bytes": int(size), "media_type": media_type_of(suffix),
        "time_start": t0, "time_end": t1,
        "xmin": None, "ymin": None, "xmax": None, "ymax": None,
        "lon_min": None, "lat_min": None, "lon_max": None, "lat_max": None,
        "crs": crs, "region": region, "tide_phase": name_of(tide_phase),
        "path_variant": name_of(path_variant), "drifter": None if drifter is None else str(drifter),
        "mission": None if mission is None else str(mission),
        "flow_run_id": None if flow_run_id is None else str(flow_run_id),
        "code_version": None if code_version is None else str(code_version),
        "created": pd.Timestamp.now(tz="UTC"), "properties": props_json,
    }
    if bbox is not None:
        row.update(zip(("xmin", "ymin", "xmax", "ymax"), bbox))
    if lonlat is not None:
        row.update(zip(("lon_min", "lat_min", "lon_max", "lat_max"), lonlat))
    return row, edges


def _json_default(o):
    if isinstance(o, (_dt.datetime, _dt.date, pd.Timestamp)):
        return o.isoformat()
    if hasattr(o, "tolist"):
        return o.tolist()
    if hasattr(o, "to_dict"):
        return o.to_dict()
    raise TypeError(f"{type(o).__name__} is not JSON-serialisable")
