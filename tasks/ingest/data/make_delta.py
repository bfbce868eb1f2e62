"""Reproduce ``delta.gpkg``: the Sacramento–San Joaquin Delta's channel network (Sacramento
River below Sutter Slough, Steamboat Slough, the Rio Vista reach, the lower San Joaquin and
the lower Mokelumne, Sherman Lake) as ONE region, derived from public data.

Source (MIT licence, ``sources/LICENSE-deltacd``): California DWR's DETAW subareas
(``detaw_168_subareas.geojson``) and DSM2 8.2 channel nodes (``dsm2_nodes_8_2.geojson``) from
the ``deltacd`` 0.9.2 source distribution, EPSG:26910. The channel polygon
``92_UNDESIGNATED_AREA`` (55.48 km², one polygon, 3 576 vertices, a 32 × 32 km box) is copied
unchanged (no simplification: 132 kB) into ``sources/detaw_channels_delta.geojson``, the DSM2
nodes in its box + 800 m into ``sources/dsm2_nodes_delta.geojson``; ``--from-sdist DIR``
re-derives both from an unpacked sdist after checking the published files' hashes
(``sources/README.md``).

How the layers are derived (every number is a named constant below):

1. Water = the channel polygon, with two kinds of cut (``CUTS``: straight lines across a
   channel, metres EPSG:32610):
   - the **open ends** where the network leaves the polygon: the Sacramento at its north tip
     (above it the river is the subarea ``126_UNDESIGNATED_AREA``), the west end toward
     Suisun Bay (the polygon's only edge shared with no subarea) and the Mokelumne's east end
     (against ``19_TERMINOUS_TRACT``); each is cut straight a little inside the polygon's own
     end so that the open section is one straight face of the water;
   - the **closed Delta Cross Channel**: cut at the gate line of ``make_walnut_grove.py``
     (150 m beyond the Sacramento's widened strip there); the water beyond (the DCC, Snodgrass
     Slough and the north fork of the Mokelumne, which this polygon joins to the network only
     through the DCC) becomes the gate/land.
   Then the piece of water joined to the Sacramento's section is kept.
2. The San Joaquin does not end in the polygon: it meets the Mokelumne reach at the bend by
   Andrus Island as a shared boundary of subareas (like the Georgiana Slough at Walnut Grove).
   Its open section is that stretch of the bend's south bank, ``SAN_JOAQUIN_WIDTH_M`` wide
   around ``SAN_JOAQUIN_AT`` (an ASSUMED width of the river's mouth, not a survey).
3. Land = the region box less the water (islands: the land that does not reach the box edge);
   the DCC gate = the cut's 30 m strip of the dropped water.
4. Lanes are not drawn: the region config gives only water + open sections and
   ``tasks/ingest/lanes.py`` derives them (medial axis).

Unlike the Walnut Grove junction no width is widened: the polygon takes in part of the levees
(it is narrower than the river by a few tens of metres), which a network-scale region accepts.

Run: ``python -m tasks.ingest.data.make_delta [out.gpkg] [--from-sdist DIR]`` (prints the open
sections: point, width, and whether on the box edge); ``--openings XMIN YMIN XMAX YMAX`` prints
the open sections of a sub-box (``delta_north.yaml``'s come from it).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import geopandas as gpd
import shapely
from shapely.geometry import LineString, Point, box
from shapely.ops import split, unary_union

from catalog.atomic import atomic_output
from catalog.hashing import sha256_file
from tasks.ingest.layers import write_layers

HERE = Path(__file__).resolve().parent
SOURCES = HERE / "sources"
CHANNELS_CLIP = SOURCES / "detaw_channels_delta.geojson"
NODES_CLIP = SOURCES / "dsm2_nodes_delta.geojson"
CRS = "EPSG:32610"
SOURCE_CRS = "EPSG:26910"
SUBAREAS_SHA256 = "3f20bdc1c79b706eb3a25c124646639f973bf990eb082169c3c2e4333bd5ba62"
NODES_SHA256 = "b0dbe49eb6421fab93e324eb03215c7edefae8297a29cb758a004e3ff6fa451e"
CHANNELS = "92_UNDESIGNATED_AREA"
NODES_MARGIN_M = 800.0
# straight cuts (x0, y0, x1, y1) m: the open ends and the closed DCC gate
CUTS = {
    "sacramento_north": (624550.0, 4240620.0, 624950.0, 4240620.0),  # below the polygon's north tip
    "suisun_west": (600200.0, 4213500.0, 600200.0, 4214500.0),       # the west end toward Suisun Bay
    "mokelumne_east": (631500.0, 4219450.0, 631500.0, 4220150.0),    # the Mokelumne's east end
    "dcc_gate": (630483.2, 4233850.0, 630483.2, 4234350.0),          # closed Delta Cross Channel
}
OPEN_CUTS = ("sacramento_north", "suisun_west", "mokelumne_east")
SAN_JOAQUIN_AT = (624800.0, 4217450.0)  # near the San Joaquin's mouth on the bend's south bank
SAN_JOAQUIN_WIDTH_M = 250.0  # ASSUMED width of its mouth
GATE_STRIP_M = 30.0
BOX_ROUND_M = 10.0
NOTE = "DWR DETAW channel polygon 92_UNDESIGNATED_AREA (deltacd 0.9.2, MIT), cut at the open ends and the closed DCC; see make_delta.py"


def clip_from_sdist(sdist_dir: Path) -> tuple[Path, Path]:
    """Write the channel polygon and the DSM2 nodes in its box (+ NODES_MARGIN_M), EPSG:26910 as
    published, from an unpacked deltacd 0.9.2 sdist after checking the published hashes."""
    maps = Path(sdist_dir) / "notebooks" / "maps"
    sub, nodes = maps / "detaw_168_subareas.geojson", maps / "dsm2_nodes_8_2.geojson"
    for f, h in ((sub, SUBAREAS_SHA256), (nodes, NODES_SHA256)):
        if sha256_file(f) != h:
            raise SystemExit(f"{f}: sha256 differs from the recorded {h} (another release?)")
    gdf = gpd.read_file(sub)
    keep = gdf[gdf.SUB_NAME == CHANNELS][["SUB_NAME", "NEW_SUB", "geometry"]]
    ext = box(*keep.total_bounds).buffer(NODES_MARGIN_M, join_style="mitre")
    n = gpd.read_file(nodes)
    n = n[n.within(ext)].sort_values("id")
    for path, frame in ((CHANNELS_CLIP, keep), (NODES_CLIP, n)):
        with atomic_output(path) as tmp:
            Path(tmp).write_text(frame.to_json(drop_id=True, to_wgs84=False))
    return CHANNELS_CLIP, NODES_CLIP


def _read(path: Path) -> gpd.GeoDataFrame:
    gdf = gpd.read_file(path)
    if gdf.crs is None:
        gdf = gdf.set_crs(SOURCE_CRS)
    return gdf.to_crs(CRS)


def channels():
    """The channel polygon (EPSG:32610)."""
    return _read(CHANNELS_CLIP).geometry.iloc[0]


def dsm2_nodes() -> gpd.GeoDataFrame:
    """The DSM2 8.2 channel nodes near the region (EPSG:32610), columns id, geometry."""
    return _read(NODES_CLIP)


def build() -> tuple[dict[str, gpd.GeoDataFrame], dict]:
    """(layers, info): layers water / R1 (land, dcc_gate) / sections (the open faces' lines);
    info: bounds (m) and the open sections {name: {at, width_m, on_box_edge}}."""
    poly = channels()
    lines = {k: LineString([(x0, y0), (x1, y1)]) for k, (x0, y0, x1, y1) in CUTS.items()}
    pieces = list(shapely.get_parts(split(poly, shapely.MultiLineString(list(lines.values())))))
    sac_cap = lines["sacramento_north"].intersection(poly)
    # the cuts split the polygon into pieces that touch only along the cuts: the water is the
    # piece just below the Sacramento's north cut (the network), the rest is beyond a cut
    below = Point(sac_cap.centroid.x, sac_cap.centroid.y - 5.0)
    water = next(p for p in pieces if p.buffer(1e-6).contains(below))
    dropped = unary_union([p for p in pieces if p is not water])
    x0, y0, x1, y1 = water.bounds
    r = BOX_ROUND_M  # the region box: the kept water's bounding box, rounded out
    bounds = (float(x0 // r * r), float(y0 // r * r), float(-(-x1 // r) * r), float(-(-y1 // r) * r))
    region_box = box(*bounds)
    land = region_box.difference(water)
    gate_zone = lines["dcc_gate"].buffer(GATE_STRIP_M, cap_style="flat")
    gate = dropped.intersection(gate_zone)
    edge = region_box.exterior
    sections, section_lines = {}, []
    for name in OPEN_CUTS:
        face = lines[name].intersection(water.buffer(0.5))
        face = max(shapely.get_parts(face), key=lambda g: g.length)
        mid = face.interpolate(0.5, normalized=True)
        sections[name] = {"at": [round(mid.x, 1), round(mid.y, 1)], "width_m": round(face.length, 1),
                          "on_box_edge": bool(face.distance(edge) < 1.0)}
        section_lines.append((name, face))
    sj = water.exterior.interpolate(water.exterior.project(Point(SAN_JOAQUIN_AT)))
    sj_face = water.exterior.intersection(sj.buffer(SAN_JOAQUIN_WIDTH_M / 2))
    sections["san_joaquin"] = {"at": [round(sj.x, 1), round(sj.y, 1)], "width_m": SAN_JOAQUIN_WIDTH_M,
                               "on_box_edge": bool(sj.distance(edge) < 1.0)}
    section_lines.append(("san_joaquin", sj_face))

    def layer(role, feats):
        return gpd.GeoDataFrame({"name": [f[0] for f in feats], "description": [f[1] for f in feats],
                                 "role": [role] * len(feats), "stylised": [False] * len(feats)},
                                geometry=[f[2] for f in feats], crs=CRS)

    layers = {
        "water": layer("water", [("water", "the Delta's channels (DETAW 92_UNDESIGNATED_AREA), cut at the open ends and the closed DCC", water)]),
        "R1": layer("obstacle", [("land", "islands and tracts beyond the channels, and everything outside them in the box", land),
                                 ("dcc_gate", "closed Delta Cross Channel gates", gate)]),
        "sections": layer("section", [(n, f"open section {n} (where the network leaves the region)", g) for n, g in section_lines]),
    }
    return layers, {"bounds": bounds, "sections": sections, "water_km2": water.area / 1e6,
                    "dropped_km2": dropped.area / 1e6}


def openings(bounds) -> dict:
    """Where the committed network's water crosses the edge of a sub-box ``bounds`` (m): {k:
    {at, width_m}} in the box edge's counter-clockwise order from the SW corner — the open
    sections of a sub-network region over ``delta.gpkg`` (``delta_north.yaml``)."""
    water = gpd.read_file(HERE / "delta.gpkg", layer="water").geometry.iloc[0]
    ring = box(*bounds).exterior
    faces = [g for g in shapely.get_parts(ring.intersection(water)) if g.length > 0]
    faces.sort(key=lambda g: ring.project(g.interpolate(0.5, normalized=True)))
    out = {}
    for k, g in enumerate(faces):
        mid = g.interpolate(0.5, normalized=True)
        out[k] = {"at": [round(mid.x, 1), round(mid.y, 1)], "width_m": round(g.length, 1)}
    return out


def write(path: Path) -> tuple[Path, dict]:
    """Write all layers to ``path`` atomically; returns (path, the build's info)."""
    layers, info = build()
    return write_layers(path, layers, title="Delta channel network", note=NOTE, prefix="delta"), info


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default=str(HERE / "delta.gpkg"))
    ap.add_argument("--from-sdist", help="unpacked deltacd-0.9.2 sdist: re-derive the clipped sources first")
    ap.add_argument("--openings", nargs=4, type=float, metavar=("XMIN", "YMIN", "XMAX", "YMAX"),
                    help="only print where the committed water crosses this sub-box's edge (m)")
    a = ap.parse_args()
    if a.openings:
        print(json.dumps(openings(a.openings)))
        raise SystemExit(0)
    if a.from_sdist:
        print("clipped sources:", *clip_from_sdist(Path(a.from_sdist)))
    out, info = write(Path(a.out))
    print(out, json.dumps(info))
