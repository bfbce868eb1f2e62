"""Reproduce ``walnut_grove_stylised.gpkg``: the stylised Sacramento River / Georgiana Slough fork.

The geometry is **stylised** (straight reaches, constant widths), placed at the real fork near
Walnut Grove, CA (~38.24 N, 121.52 W), in UTM 10N (EPSG:32610, metres). The fork point is the
pyproj projection of that position rounded to 100 m. Layers (one named GeoPackage layer each,
attributes ``name``, ``description``, ``role``, ``stylised``):

- ``water``: the Sacramento (180 m wide, north -> south) and the Georgiana Slough (50 m wide,
  leaving the east bank to the south-east, then south), minus a pier and a vegetation patch;
- ``R1``: land and bank obstacles = the complement of the water around the region (features
  ``land``, ``pier``, ``vegetation``);
- ``R6``: 30 m mid-channel centre strip of the Sacramento upstream of the lanes;
- ``R2``/``R3``: margin / 30 m centre strip of the WEST lane (west half of the river from the lane
  start to the fork, then all Sacramento water below it);
- ``R4``/``R5``: margin / 20 m centre strip of the EAST lane (east half of the river from the lane
  start to the slough mouth, then all slough water).

So R2|R3 = west lane, R4|R5 = east lane, and the SPEC §5 unions T_shore = R1|R4|R5,
T_center = R6|R3 (west) and T_shore = R1|R2|R3, T_center = R6|R5 (east) hold. Reaches run 100 m
beyond the region bounds in ``walnut_grove_stylised.yaml`` so that the open river sections lie on the
grid edge for any resolution.

Run: ``python -m tasks.ingest.data.make_walnut_grove_stylised [out.gpkg]`` (default: next to this file).
"""

from __future__ import annotations

import sys
from pathlib import Path

import geopandas as gpd
from pyproj import Transformer
from shapely.geometry import LineString, Point, box
from shapely.ops import unary_union

from tasks.ingest.layers import write_layers

LAT, LON = 38.24, -121.52
HALF_SAC = 90.0  # half width of the Sacramento, m
HALF_SLOUGH = 25.0  # half width of the Georgiana Slough, m
REACH = 2100.0  # reaches run +-2100 m north/south of the fork (region bounds: +-2000 m)
LANE_START = 700.0
JUNCTION_ROUNDING = 30.0  # m, radius of the rounded bank corners at the fork  # lanes start 700 m upstream (north) of the fork
CRS = "EPSG:32610"
STYLISED_NOTE = "stylised geometry (straight reaches, constant widths); not a survey"


def fork_point() -> tuple[float, float]:
    """UTM 10N position (m) of the fork, rounded to 100 m."""
    x, y = Transformer.from_crs("EPSG:4326", CRS, always_xy=True).transform(LON, LAT)
    return round(x / 100.0) * 100.0, round(y / 100.0) * 100.0


def build_layers() -> dict[str, gpd.GeoDataFrame]:
    fx, fy = fork_point()

    def P(x, y):  # local (m from the fork) -> UTM
        return (fx + x, fy + y)

    sac = box(*P(-HALF_SAC, -REACH), *P(HALF_SAC, REACH))
    slough_line = LineString([P(40, 30), P(250, -150), P(450, -500), P(560, -1000),
                              P(580, -1400), P(580, -REACH)])
    slough = slough_line.buffer(HALF_SLOUGH, cap_style="flat", join_style="round")
    # round the land corners at the junction (closing by 30 m): banks are not knife edges, and a
    # sharp wedge makes a potential-flow speed singularity at its tip
    channels = unary_union([sac, slough]).buffer(JUNCTION_ROUNDING, quad_segs=16).buffer(-JUNCTION_ROUNDING, quad_segs=16)
    pier = box(*P(-HALF_SAC, 1200), *P(-HALF_SAC + 40, 1230))
    vegetation = Point(P(HALF_SAC, -900)).buffer(25.0).intersection(channels)
    water = channels.difference(pier).difference(vegetation)
    land = box(*P(-600, -REACH - 200), *P(1100, REACH + 200)).difference(channels)

    # The slough mouth on the east bank: the east lane occupies the river down to its lower end.
    slough_out = channels.difference(sac)  # all water east of the Sacramento (fillets included)
    mouth = slough_out.intersection(LineString([P(HALF_SAC, -500), P(HALF_SAC, 500)]))
    y_split = mouth.bounds[1] - fy
    west_lane = water.intersection(unary_union([
        box(*P(-HALF_SAC, y_split), *P(0, LANE_START)), box(*P(-HALF_SAC, -REACH), *P(HALF_SAC, y_split))]))
    east_lane = water.intersection(unary_union([box(*P(0, y_split), *P(HALF_SAC, LANE_START)), slough_out]))
    upstream = water.intersection(box(*P(-HALF_SAC, LANE_START), *P(HALF_SAC, REACH)))
    r6 = upstream.intersection(box(*P(-15, LANE_START), *P(15, REACH)))
    r3 = west_lane.intersection(LineString([P(-45, LANE_START), P(-45, 100), P(0, -500), P(0, -REACH)])
                                .buffer(15.0, cap_style="flat"))
    r5 = east_lane.intersection(LineString([P(45, LANE_START), P(45, 120), P(HALF_SAC, -13)] + list(slough_line.coords)[1:])
                                .buffer(10.0, cap_style="flat"))
    r2 = west_lane.difference(r3)
    r4 = east_lane.difference(r5)

    def layer(role, feats):
        return gpd.GeoDataFrame(
            {"name": [f[0] for f in feats], "description": [f[1] for f in feats],
             "role": [role] * len(feats), "stylised": [True] * len(feats)},
            geometry=[f[2] for f in feats], crs=CRS)

    return {
        "water": layer("water", [("water", "Sacramento River and Georgiana Slough water surface", water)]),
        "R1": layer("obstacle", [("land", "land beyond the banks (complement of the channels)", land),
                                 ("pier", "pier on the west bank of the Sacramento", pier.intersection(channels)),
                                 ("vegetation", "vegetation patch on the east bank below the fork", vegetation)]),
        "R2": layer("lane", [("R2", "west lane margin (down the Sacramento)", r2)]),
        "R3": layer("lane", [("R3", "west lane centre line strip (30 m)", r3)]),
        "R4": layer("lane", [("R4", "east lane margin (into the Georgiana Slough)", r4)]),
        "R5": layer("lane", [("R5", "east lane centre line strip (20 m)", r5)]),
        "R6": layer("lane", [("R6", "mid-channel centre strip upstream of the lanes (30 m)", r6)]),
    }


def write(path: Path) -> Path:
    """Write all layers to ``path`` atomically (temp file in the same folder, then rename)."""
    return write_layers(path, build_layers(), title="Walnut Grove fork", note=STYLISED_NOTE, prefix="walnut_grove")


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("walnut_grove_stylised.gpkg")
    print(write(out), "fork at", fork_point())
