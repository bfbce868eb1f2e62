"""Static STAC export of the catalog for users who browse with STAC tools (pystac).

One collection per asset kind, one item per asset: geometry/bbox in lon/lat degrees, ``datetime``
for an instant or ``start_datetime``/``end_datetime`` for a range (the registration time when the
asset has none), the projection extension (``proj:code`` — STAC projection v2 replaced
``proj:epsg`` by ``proj:code``, e.g. ``"EPSG:32610"`` — and ``proj:bbox`` in metres), one ``data``
asset with ``file:checksum`` (SHA-256 multihash) and ``file:size``, and ``derived_from`` links
for lineage.

Self-contained (STAC's ``SELF_CONTAINED`` catalog type): every link *and every asset href* is
relative and stays inside ``out_dir``. Each artifact's bytes are copied next to its item
(``<kind>/<item id>/<sha256><suffix>``, the store's name for them), checked against the recorded SHA-256 while they are
copied (a corrupt or missing object fails the export with
:class:`~catalog.store.CorruptArtifactError`), so the folder alone can be moved, zipped or served,
from a local or a remote (fsspec) store alike. The cost is a second copy of the bytes.

The export is built in a temporary folder next to ``out_dir`` and renamed into place, so a
half-written STAC catalog is never visible.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import pandas as pd

from catalog.atomic import current_umask

from .index import KINDS
from .store import CHUNK, CorruptArtifactError, artifact_suffix

SHA256_MULTIHASH_PREFIX = "1220"  # multihash: 0x12 = sha2-256, 0x20 = 32 bytes


def stac_id(asset_id: str) -> str:
    """A file-name-safe STAC id for an asset id (``kind:hash`` -> ``kind-hash``)."""
    return str(asset_id).replace(":", "-").replace("/", "_")


def _dt(v):
    return None if v is None or pd.isna(v) else pd.Timestamp(v).tz_convert("UTC").to_pydatetime()


def _item(row: dict, href: str):
    import pystac
    from pystac.extensions.file import FileExtension
    from pystac.extensions.projection import ProjectionExtension

    bbox = geometry = None
    if pd.notna(row.get("lon_min")):
        x0, y0, x1, y1 = (float(row[k]) for k in ("lon_min", "lat_min", "lon_max", "lat_max"))
        bbox = [x0, y0, x1, y1]
        geometry = {"type": "Polygon", "coordinates": [[[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]]}
    t0, t1 = _dt(row.get("time_start")), _dt(row.get("time_end"))
    props = {"driftnav:asset_id": row["id"], "driftnav:kind": row["kind"], "created": _dt(row["created"]).isoformat()}
    for k in ("region", "tide_phase", "path_variant", "drifter", "mission", "flow_run_id", "code_version"):
        if row.get(k) is not None and not (isinstance(row[k], float) and pd.isna(row[k])):
            props[f"driftnav:{k}"] = str(row[k])
    extra = row.get("properties")
    if isinstance(extra, str):
        extra = json.loads(extra)
    if extra:
        props["driftnav:properties"] = extra
    if t0 is None:
        dt, kw = _dt(row["created"]), {}
    elif t0 == t1:
        dt, kw = t0, {}
    else:
        dt, kw = None, {"start_datetime": t0, "end_datetime": t1}
    item = pystac.Item(stac_id(row["id"]), geometry, bbox, dt, props, collection=row["kind"], **kw)
    if row.get("crs") and isinstance(row["crs"], str):
        proj = ProjectionExtension.ext(item, add_if_missing=True)
        proj.code = row["crs"]
        if pd.notna(row.get("xmin")):
            proj.bbox = [float(row[k]) for k in ("xmin", "ymin", "xmax", "ymax")]
    asset = pystac.Asset(href, media_type=row.get("media_type"), roles=["data"],
                         title=f"{row['kind']} {row['id']}")
    item.add_asset("data", asset)
    fe = FileExtension.ext(asset, add_if_missing=True)
    fe.checksum = SHA256_MULTIHASH_PREFIX + row["sha256"]
    if pd.notna(row.get("size_bytes")):
        fe.size = int(row["size_bytes"])
    return item


def _extent(items):
    import pystac

    boxes = [i.bbox for i in items if i.bbox]
    spatial = ([[min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes), max(b[3] for b in boxes)]]
               if boxes else [[-180.0, -90.0, 180.0, 90.0]])
    times = []
    for i in items:
        p = i.properties
        for k in ("start_datetime", "end_datetime"):
            if p.get(k):
                times.append(pd.Timestamp(p[k]))
        if i.datetime is not None:
            times.append(pd.Timestamp(i.datetime))
    interval = [[min(times).to_pydatetime(), max(times).to_pydatetime()]] if times else [[None, None]]
    return pystac.Extent(pystac.SpatialExtent(spatial), pystac.TemporalExtent(interval))


def _copy_verified(store, row: dict, dest: Path) -> None:
    """Copy the stored object of asset ``row`` to ``dest``, hashing while copying; a missing
    object or one whose SHA-256 differs from the recorded one is a CorruptArtifactError."""
    where = store.location(row["uri"])
    dest.parent.mkdir(parents=True, exist_ok=True)
    h = hashlib.sha256()
    try:
        with store.open(row["uri"]) as src, open(dest, "wb") as dst:
            for block in iter(lambda: src.read(CHUNK), b""):
                h.update(block)
                dst.write(block)
    except FileNotFoundError:
        raise CorruptArtifactError(f"artifact {row['id']} is missing from the store: {where} does not exist "
                                   "(check with: driftnav catalog verify); nothing exported") from None
    if h.hexdigest() != row["sha256"]:
        raise CorruptArtifactError(f"artifact {row['id']} is corrupt: SHA-256 of {where} is {h.hexdigest()}, "
                                   f"catalog says {row['sha256']}; nothing exported")


def export_stac(catalog, out_dir, *, title: str = "driftnav catalog") -> Path:
    """Write a self-contained static STAC catalog of every asset of ``catalog`` (a
    :class:`catalog.Catalog`) to ``out_dir``; returns the path of its ``catalog.json``."""
    import pystac

    out_dir = Path(out_dir).absolute()
    assets = catalog.sql("SELECT * FROM assets ORDER BY kind, time_start NULLS LAST, id")
    edges = catalog.sql("SELECT asset_id, parent_id, relation FROM lineage ORDER BY asset_id, parent_id")
    root = pystac.Catalog("driftnav", f"{title}: {len(assets)} assets from {catalog.root}", title=title)
    items = {}
    for kind in KINDS:
        rows = assets[assets["kind"] == kind]
        if rows.empty:
            continue
        kind_items = [_item(r, r["uri"]) for r in rows.to_dict("records")]  # href set once the item has a folder
        coll = pystac.Collection(kind, f"driftnav {kind} assets", _extent(kind_items), title=kind,
                                 license="other")
        for it in kind_items:
            coll.add_item(it)
            items[it.properties["driftnav:asset_id"]] = it
        root.add_child(coll)
    for e in edges.to_dict("records"):
        child, parent = items.get(e["asset_id"]), items.get(e["parent_id"])
        if child is not None and parent is not None:
            child.add_link(pystac.Link("derived_from", parent, media_type=pystac.MediaType.GEOJSON,
                                       extra_fields={"driftnav:relation": e["relation"]}))

    out_dir.parent.mkdir(parents=True, exist_ok=True)
    # no '.' in the name: pystac takes a dotted last segment for a file name
    tmp = Path(tempfile.mkdtemp(prefix="_stac-export-tmp-", dir=out_dir.parent))
    try:
        os.chmod(tmp, 0o777 & ~current_umask())  # mkdtemp makes 0700; the export is meant to be shared
        root.normalize_hrefs(str(tmp))
        by_id = {r["id"]: r for r in assets.to_dict("records")}
        for aid, it in items.items():
            folder = Path(it.get_self_href()).parent
            row = by_id[aid]
            dest = folder / (row["sha256"] + artifact_suffix(row["uri"]))  # the store's name: never the item's
            _copy_verified(catalog.store, row, dest)
            it.assets["data"].href = str(dest)
        root.make_all_asset_hrefs_relative()  # relative to each item: they hold after the rename
        root.save(catalog_type=pystac.CatalogType.SELF_CONTAINED)
        if out_dir.exists():
            old = out_dir.with_name(f"_stac-export-old-{os.getpid()}")
            os.replace(out_dir, old)
            os.replace(tmp, out_dir)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir / "catalog.json"
