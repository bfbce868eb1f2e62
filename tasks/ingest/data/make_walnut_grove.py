"""Reproduce ``walnut_grove.gpkg``: the Sacramento River / Georgiana Slough fork at Walnut Grove,
CA, on the REAL channel geometry, derived from public data.

Source (MIT licence, see ``sources/LICENSE-deltacd``): California DWR's DETAW subareas
(``detaw_168_subareas.geojson``) and DSM2 channel nodes (``dsm2_nodes_8_2.geojson``) from the
``deltacd`` 0.9.2 source distribution on the package index, EPSG:26910 (NAD83 / UTM 10N). The
subareas near the fork are clipped into ``sources/detaw_subareas_walnut_grove.geojson`` (with the
SHA-256 of the original file recorded in ``sources/README.md``) so that this script runs offline;
``--from-sdist DIR`` re-derives that clip from an unpacked sdist.

How the water is derived (every number is a named constant below):

1. The subareas are the islands and tracts. In this release the Delta's channels are one
   polygon of their own, ``92_UNDESIGNATED_AREA``; "the gaps between the other subareas" is the
   same set. Water = that polygon within the region bounds.
2. The subareas take in the levees, so that polygon is narrower than the river: 66–116 m across
   on the Sacramento here (median 92 m; 65 m between 21_WALNUT_GROVE and 3_GRAND_ISLAND). We keep
   the course of its centre-line and widen it to ``SACRAMENTO_WIDTH_M`` wherever it is narrower.
   The centre-line is the set of points equidistant from the west bank (3_GRAND_ISLAND) and the
   east/south bank (every other subarea): the zero contour of the difference of the two distance
   maps on a 2 m raster (contourpy), which follows the polygon's own medial line.
3. The Georgiana Slough is only a shared boundary: 22_ANDRUS_ISLAND_UPPER with 21_WALNUT_GROVE
   (its first ~500 m) and with 23_TYLER_ISLAND. That line is its centre-line, buffered to
   ``GEORGIANA_WIDTH_M``.
4. The Delta Cross Channel (between 99_LOCKE_AREA and 21_WALNUT_GROVE) is closed (its gates are
   shut for fish protection for much of the year; the scenario assumes closed gates): its water
   ends at a gate line ``DCC_GATE_FROM_SAC_M`` east of the Sacramento's east bank.
5. Bank corners at the junctions are rounded by ``JUNCTION_ROUNDING_M`` (a knife-edge wedge is a
   speed singularity of potential flow).

Widths: ``SACRAMENTO_WIDTH_M = 150`` and ``GEORGIANA_WIDTH_M = 55`` are ASSUMPTIONS (read off
public aerial imagery of the reach at Walnut Grove to the nearest 5 m, not a survey); the
channel-width test checks the derived mean widths against stated ranges.

Lanes (SPEC §5, paper Fig. 4), built on the centre-lines:
- R1: land (the complement of the water) plus the DCC gate;
- R6: 30 m centre strip of the Sacramento from the region's north edge to the lane start;
- the lanes start ``LANE_START_M`` upstream of the fork (measured along the centre-line);
  upstream of the fork the river is split along its centre-line: the half on the Georgiana side
  (east bank) is the east lane, the other half the west lane; below the fork the west lane is the
  whole Sacramento, the east lane the whole Georgiana;
- R3: 30 m centre strip of the west lane; R5: 20 m centre strip of the east lane; R2 = west lane −
  R3; R4 = east lane − R5.

Run: ``python -m tasks.ingest.data.make_walnut_grove [out.gpkg] [--from-sdist DIR]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import contourpy
import geopandas as gpd
import numpy as np
import rasterio.features
import shapely
from affine import Affine
from scipy import ndimage
from shapely.geometry import LineString, Point, box
from shapely.ops import linemerge, substring, unary_union

from catalog.atomic import atomic_output
from catalog.hashing import sha256_file
from tasks.ingest.layers import write_layers

HERE = Path(__file__).resolve().parent
SOURCES = HERE / "sources"
CLIP = SOURCES / "detaw_subareas_walnut_grove.geojson"
CRS = "EPSG:32610"
SOURCE_CRS = "EPSG:26910"
# sha256 of the files inside deltacd-0.9.2.tar.gz (notebooks/maps/)
SUBAREAS_SHA256 = "3f20bdc1c79b706eb3a25c124646639f973bf990eb082169c3c2e4333bd5ba62"
NODES_SHA256 = "b0dbe49eb6421fab93e324eb03215c7edefae8297a29cb758a004e3ff6fa451e"

BOUNDS = (628900.0, 4232300.0, 630700.0, 4235600.0)  # region bounds (m, EPSG:32610)
DERIVE_MARGIN_M = 400.0  # the layers reach this far beyond the bounds (open sections on the grid edge)
CHANNELS = "92_UNDESIGNATED_AREA"  # the channel-network polygon of the DETAW subareas
WEST_BANK = "3_GRAND_ISLAND"  # the Sacramento's west/north bank throughout the region
GEORGIANA_BANKS = ("22_ANDRUS_ISLAND_UPPER", ("21_WALNUT_GROVE", "23_TYLER_ISLAND"))
SACRAMENTO_WIDTH_M = 150.0  # assumption (aerial imagery), applied where the subarea gap is narrower
GEORGIANA_WIDTH_M = 55.0  # assumption (aerial imagery)
DCC_GATE_FROM_SAC_M = 150.0  # closed Delta Cross Channel: water ends this far beyond the Sacramento strip
JUNCTION_ROUNDING_M = 20.0
LANE_START_M = 600.0  # lanes start this far upstream of the fork, along the Sacramento centre-line
JOIN_M = 40.0  # the centre strips cross over to their branch between JOIN_M before and after the fork
R3_WIDTH_M = 30.0  # west lane centre strip
R5_WIDTH_M = 20.0  # east lane centre strip
RASTER_M = 2.0  # raster of the centre-line construction
NOTE = "real channel course from DWR DETAW subareas (deltacd 0.9.2, MIT); widths partly assumed, see make_walnut_grove.py"


def clip_from_sdist(sdist_dir: Path) -> Path:
    """Write ``sources/detaw_subareas_walnut_grove.geojson`` (EPSG:26910, as published) from an
    unpacked deltacd 0.9.2 sdist, after checking the published file's hash."""
    src = Path(sdist_dir) / "notebooks" / "maps" / "detaw_168_subareas.geojson"
    if sha256_file(src) != SUBAREAS_SHA256:
        raise SystemExit(f"{src}: sha256 differs from the recorded {SUBAREAS_SHA256} (another release?)")
    gdf = gpd.read_file(src)
    ext = gpd.GeoSeries([box(*BOUNDS).buffer(2 * DERIVE_MARGIN_M, join_style="mitre")], crs=CRS).to_crs(gdf.crs)[0]
    keep = gdf[gdf.intersects(ext)][["SUB_NAME", "NEW_SUB", "geometry"]].sort_values("NEW_SUB")
    with atomic_output(CLIP) as tmp:
        Path(tmp).write_text(keep.to_json(drop_id=True, to_wgs84=False))
    return CLIP


def subareas() -> dict:
    """{SUB_NAME: polygon in EPSG:32610} of the clipped DETAW subareas."""
    gdf = gpd.read_file(CLIP)
    if gdf.crs is None:
        gdf = gdf.set_crs(SOURCE_CRS)
    gdf = gdf.to_crs(CRS)
    return {r.SUB_NAME: r.geometry for r in gdf.itertuples()}


def sacramento_centreline(sub: dict, ext) -> LineString:
    """The points equidistant from the west bank and every other subarea, inside the channel
    polygon: the zero contour of d_west − d_east on a RASTER_M raster, oriented downstream
    (from the north edge to the west edge)."""
    channels = sub[CHANNELS].intersection(ext)
    east = unary_union([g for n, g in sub.items() if n not in (CHANNELS, WEST_BANK)]).intersection(ext)
    west = sub[WEST_BANK].intersection(ext)
    x0, y0, x1, y1 = ext.bounds
    nx, ny = int(round((x1 - x0) / RASTER_M)), int(round((y1 - y0) / RASTER_M))
    t = Affine(RASTER_M, 0, x0, 0, -RASTER_M, y1)

    def raster(g):
        return rasterio.features.rasterize([g], out_shape=(ny, nx), transform=t).astype(bool)

    d_west = ndimage.distance_transform_edt(~raster(west)) * RASTER_M
    d_east = ndimage.distance_transform_edt(~raster(east)) * RASTER_M
    field = np.where(raster(channels), d_west - d_east, np.nan)
    xs = x0 + (np.arange(nx) + 0.5) * RASTER_M
    ys = y1 - (np.arange(ny) + 0.5) * RASTER_M
    lines = contourpy.contour_generator(xs, ys, field).lines(0.0)
    line = LineString(max(lines, key=len)).simplify(RASTER_M)
    if line.coords[0][1] < line.coords[-1][1]:  # start at the upstream (north) end
        line = line.reverse()
    return line


def georgiana_centreline(sub: dict, ext) -> LineString:
    """The shared boundary of Andrus Island with Walnut Grove and Tyler Island, from the
    Sacramento downstream (the slough's centre-line), within ``ext``."""
    a, others = GEORGIANA_BANKS
    parts = []
    for other in others:
        inter = sub[a].boundary.intersection(sub[other].boundary)
        parts += [p for p in shapely.get_parts(inter) if p.geom_type == "LineString"]
    merged = linemerge(unary_union(parts))
    lines = list(shapely.get_parts(merged))
    line = max(lines, key=lambda g: g.length)  # the slough, not a stray fragment
    if line.coords[0][1] < line.coords[-1][1]:  # start at the Sacramento (north) end
        line = line.reverse()
    return line.intersection(ext) if not line.within(ext) else line


def _joined(*lines) -> LineString:
    """One line through the vertices of ``lines`` in order (the gaps become straight segments)."""
    return LineString([c for line in lines for c in line.coords])


def _component_touching(geom, probe):
    parts = [p for p in shapely.get_parts(geom) if p.intersects(probe)]
    return unary_union(parts)


def build_layers() -> dict[str, gpd.GeoDataFrame]:
    sub = subareas()
    ext = box(*BOUNDS).buffer(DERIVE_MARGIN_M, join_style="mitre")
    sac = sacramento_centreline(sub, ext)
    georgiana = georgiana_centreline(sub, ext)
    if georgiana.geom_type != "LineString":
        georgiana = max(shapely.get_parts(georgiana), key=lambda g: g.length)
    half = SACRAMENTO_WIDTH_M / 2
    sac_strip = sac.buffer(half, cap_style="flat")
    g_strip = georgiana.buffer(GEORGIANA_WIDTH_M / 2, cap_style="flat")
    channels = sub[CHANNELS].intersection(ext)
    wet = unary_union([channels, sac_strip, g_strip]).intersection(ext)
    # the closed Delta Cross Channel: keep its first DCC_GATE_FROM_SAC_M beyond the Sacramento
    side = wet.difference(sac_strip.buffer(1.0)).difference(g_strip.buffer(1.0))
    dcc = [p for p in shapely.get_parts(side) if p.area > 5000 and not p.intersects(georgiana)]
    reach = sac_strip.buffer(DCC_GATE_FROM_SAC_M, cap_style="flat")
    gate = unary_union([p.difference(reach) for p in dcc if p.intersects(reach)])
    wet = wet.difference(gate)
    # the water connected to the Sacramento (drops the Mokelumne loop at the south-east corner)
    wet = _component_touching(wet, sac)
    water = wet.buffer(JUNCTION_ROUNDING_M, quad_segs=16).buffer(-2 * JUNCTION_ROUNDING_M, quad_segs=16) \
               .buffer(JUNCTION_ROUNDING_M, quad_segs=16)  # round convex and concave corners alike
    water = _component_touching(water.intersection(ext), sac)
    land = ext.difference(water)

    # lanes: arc positions along the Sacramento centre-line (m from its upstream end)
    s_fork = sac.project(Point(georgiana.coords[0]))
    s_lane = s_fork - LANE_START_M
    s_mouth = s_fork + GEORGIANA_WIDTH_M / 2 + 2 * JUNCTION_ROUNDING_M
    band = sac.buffer(half + 40.0, cap_style="flat")
    sac_water = water.intersection(band)
    up = sac_water.intersection(substring(sac, 0.0, s_lane).buffer(half + 40.0, cap_style="flat"))
    lane_zone = sac_water.intersection(substring(sac, s_lane, s_mouth).buffer(half + 40.0, cap_style="flat")).difference(up)
    down = sac_water.difference(up).difference(lane_zone)
    mid = substring(sac, s_lane, s_mouth)
    left = lane_zone.intersection(mid.buffer(half + 40.0, cap_style="flat", single_sided=True))
    right = lane_zone.difference(left)
    mouth = Point(georgiana.coords[0])
    east_half, west_half = (left, right) if left.distance(mouth) < right.distance(mouth) else (right, left)
    slough = _component_touching(water.difference(band), georgiana)
    west_lane = unary_union([west_half, down])
    east_lane = unary_union([east_half, slough])

    r6 = up.intersection(substring(sac, 0.0, s_lane).buffer(15.0, cap_style="flat"))
    # the centre strips are each ONE continuous line: the middle of its half of the river from the
    # lane start to JOIN_M before the fork, then straight on to the strip below the fork (the
    # Sacramento's centre-line JOIN_M past the slough mouth; the Georgiana's JOIN_M into it). A
    # strip that breaks at the fork leaves cells whose bearing points back upstream.
    west_side = 1.0 if left is west_half else -1.0
    to_fork = substring(sac, s_lane, s_fork - JOIN_M)
    r3_line = _joined(to_fork.offset_curve(west_side * half / 2), substring(sac, s_mouth + JOIN_M, sac.length))
    r5_line = _joined(to_fork.offset_curve(-west_side * half / 2), substring(georgiana, JOIN_M, georgiana.length))
    r3 = west_lane.intersection(r3_line.buffer(R3_WIDTH_M / 2, cap_style="flat"))
    r5 = east_lane.intersection(r5_line.buffer(R5_WIDTH_M / 2, cap_style="flat"))
    r2 = west_lane.difference(r3)
    r4 = east_lane.difference(r5)

    def layer(role, feats):
        return gpd.GeoDataFrame(
            {"name": [f[0] for f in feats], "description": [f[1] for f in feats],
             "role": [role] * len(feats), "stylised": [False] * len(feats)},
            geometry=[f[2] for f in feats], crs=CRS)

    return {
        "water": layer("water", [("water", "Sacramento River, Georgiana Slough and the closed Delta Cross Channel's mouth", water)]),
        "R1": layer("obstacle", [("land", "islands and tracts (DETAW subareas) beyond the banks", land),
                                 ("dcc_gate", "closed Delta Cross Channel gates", gate.intersection(ext))]),
        "R2": layer("lane", [("R2", "west lane margin (down the Sacramento)", r2)]),
        "R3": layer("lane", [("R3", "west lane centre strip (30 m)", r3)]),
        "R4": layer("lane", [("R4", "east lane margin (into the Georgiana Slough)", r4)]),
        "R5": layer("lane", [("R5", "east lane centre strip (20 m)", r5)]),
        "R6": layer("lane", [("R6", "mid-channel centre strip upstream of the lanes (30 m)", r6)]),
    }, {"sacramento": sac, "georgiana": georgiana, "s_fork": s_fork}


def open_sections(lines: dict) -> dict:
    """Where the channels cross the region edge: {name: (x, y)} (for the region config)."""
    edge = box(*BOUNDS).exterior
    out = {}
    for name, line in (("sacramento_upstream", substring(lines["sacramento"], 0, lines["s_fork"])),
                       ("sacramento_downstream", substring(lines["sacramento"], lines["s_fork"], lines["sacramento"].length)),
                       ("georgiana_slough", lines["georgiana"])):
        p = line.intersection(edge)
        p = list(shapely.get_parts(p))[0]
        out[name] = (round(p.x, 1), round(p.y, 1))
    return out


def write(path: Path) -> Path:
    """Write all layers to ``path`` atomically (temp file in the same folder, then rename)."""
    return write_layers(path, build_layers()[0], title="Walnut Grove fork", note=NOTE, prefix="walnut_grove")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default=str(HERE / "walnut_grove.gpkg"))
    ap.add_argument("--from-sdist", help="unpacked deltacd-0.9.2 sdist: re-derive the clipped subareas first")
    a = ap.parse_args()
    if a.from_sdist:
        print("clipped subareas:", clip_from_sdist(Path(a.from_sdist)))
    out = write(Path(a.out))
    print(out, "open sections:", json.dumps(open_sections(build_layers()[1])))
