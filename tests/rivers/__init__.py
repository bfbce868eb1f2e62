"""Test regions of our own making: a GeoPackage of layers and a region YAML each, built from
shapely geometry in UTM 10N (EPSG:32610, metres) in a folder the test gives, small enough that
the whole pipeline (synthetic forecast, rasterising, phases, solve) runs in seconds.

- :func:`straight_reach`: a straight channel, centre strip and bank bands along it.
- :func:`meander_with_island`: a bend whose channel an island splits; the config draws the
  centre lane along the channel's centreline, straight through the island (the mistake issue
  reports of real users make), or, with ``lane="around"``, only up- and downstream of it with
  the island left out of T_shore.
- :func:`fork`: a trunk from the south that splits into a north-west and a north-east branch
  (not Walnut Grove: a symmetric Y), with a path variant per branch.
- :func:`fast_river`: a straight reach whose current exceeds the drifter's thrust.
- :func:`derived`: the fork or the meander given as water and open sections only, their lanes
  derived from the medial axis.

Layers: ``water``; ``R1`` land (the bounds minus the water, obstacle layer); ``bank`` the water
within ``bank_m`` of land; ``centre`` the centre strip; the fork adds ``west_arm``/``east_arm``
(the branches' water beyond the junction). Geometry constants are module-level so tests can
derive their expected values from them.
"""

from __future__ import annotations

from pathlib import Path

import geopandas as gpd
import yaml
from shapely.geometry import LineString, Point, box
from shapely.ops import unary_union

CRS = "EPSG:32610"
X0, Y0 = 600000.0, 4200000.0          # south-west corner of every region's bounds
DATE = "2026-06-03"
M = 30.0                              # water runs this far past the bounds (the model grid has a margin)


def _write(folder: Path, name: str, layers: dict, config: dict) -> Path:
    """Write ``layers`` (name -> shapely geometry) to ``folder/name.gpkg`` and the config
    (layers_path filled in) to ``folder/name.yaml``; return the YAML's path."""
    folder.mkdir(parents=True, exist_ok=True)
    gpkg = folder / f"{name}.gpkg"
    for lname, geom in layers.items():
        gpd.GeoDataFrame({"name": [lname]}, geometry=[geom], crs=CRS).to_file(gpkg, layer=lname, driver="GPKG")
    config = {"region_id": name, "crs": CRS, "layers_path": gpkg.name, "water_layer": "water",
              "obstacle_layers": ["R1"], "timezone": "UTC", **config}
    if "lanes" in config:
        config.pop("obstacle_layers")
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    return path


def _synthetic(q: float, tide: float, sections: dict, depth: float = 4.0, res: float = 10.0) -> dict:
    return {"river_discharge_m3s": q, "m2": {"amplitude_m3s": tide, "phase_deg": 0.0},
            "s2": {"amplitude_m3s": 0.0, "phase_deg": 0.0}, "depth_m": depth, "model_resolution_m": res,
            "sections": sections}


REACH_L, REACH_W, BANK_M, CENTRE_M = 600.0, 80.0, 15.0, 20.0   # metres


def straight_reach(folder: Path, *, q: float = 40.0, tide: float = 0.0, name: str = "reach",
                   a_center: float = 0.6, width: float = REACH_W, strip_end: float | None = None,
                   weir_at: float | None = None, accuracy: str = "low") -> Path:
    """A channel ``width`` m wide along x over the whole bounds (REACH_L long), land 40 m
    either side, bank bands BANK_M and a centre strip CENTRE_M wide; flow from west to east
    (inflow section on the west edge). ``strip_end``: the centre strip stops this many metres
    downstream of the west edge (default: it runs through); ``weir_at``: a 20 m bank band
    drawn across the channel there (the lanes close the path)."""
    bounds = (X0, Y0, X0 + REACH_L, Y0 + width + 80.0)
    yc = Y0 + 40.0 + width / 2
    water = box(X0 - M, yc - width / 2, X0 + REACH_L + M, yc + width / 2)
    land = box(*bounds).difference(water)
    bank = water.difference(water.buffer(-BANK_M))
    end = X0 + REACH_L + M if strip_end is None else X0 + strip_end
    centre = box(X0 - M, yc - CENTRE_M / 2, end, yc + CENTRE_M / 2)
    if weir_at is not None:
        bank = bank.union(water.intersection(box(X0 + weir_at - 10.0, Y0, X0 + weir_at + 10.0, Y0 + width + 80.0)))
    return _write(folder, name, {"water": water, "R1": land, "bank": bank, "centre": centre}, {
        "lane_layers": ["bank", "centre"], "resolution_m": 10.0, "bounds": list(bounds),
        "path_variants": {"main": {"t_shore": "R1 | bank", "t_center": "centre", "avoid": "R1"}},
        "tide_phases": {"count": 4, "rule": "clock"},
        "policy": {"a_center": a_center, "b_center": 0.1, "a_shore": 0.1, "accuracy": accuracy,
                   "horizon_center_s": 600.0, "horizon_shore_s": 600.0},
        "synthetic": _synthetic(q, tide, {"upstream": {"at": [X0, yc], "outflow_share": -1.0},
                                          "downstream": {"at": [X0 + REACH_L, yc], "outflow_share": 1.0}})})


FAST_W, FAST_STRIP_END = 160.0, 400.0


def fast_river(folder: Path, *, u_m_s: float = 2.0) -> Path:
    """A straight reach FAST_W wide carrying ``u_m_s`` (steady, no tide): with depth 4 m the
    discharge is u · 4 m · FAST_W, and the irrotational flow of a straight channel is uniform,
    so the current exceeds the drifter's thrust everywhere. The centre strip ends FAST_STRIP_END
    m down the reach: below that end, and close above it away from the strip, the centre is out
    of reach (tests/test_river_regions.py derives that share)."""
    return straight_reach(folder, q=u_m_s * 4.0 * FAST_W, tide=0.0, name="fast_river", width=FAST_W,
                          strip_end=FAST_STRIP_END, accuracy="high")   # "low" smears V: +7 % unreachable


ISLAND = (X0 + 260.0, X0 + 340.0)    # x extent of the island (m); it sits in the channel's middle


def meander_with_island(folder: Path, *, lane: str = "through", island_shore: bool = False, q: float = 40.0) -> Path:
    """A channel 100 m wide along a gentle bend (a buffered arc), an island 80 m x 30 m in its
    middle. T_shore is the land outside the channel and the bank bands along it, not the
    island (a user's first config); the island is land (R1), so in the avoid set. ``lane``:
    "through" — the centre lane is the buffered centreline, through the island; "around" — the
    lane only up- and downstream of the island. ``island_shore``: the island and the water
    within BANK_M of it join T_shore (the config a user should write; region
    ``meander_<lane>_shore``); ``q`` the river's discharge (m3/s)."""
    bounds = (X0, Y0, X0 + 600.0, Y0 + 300.0)
    line = LineString([(X0 - M, Y0 + 110.0), (X0 + 200.0, Y0 + 150.0), (X0 + 400.0, Y0 + 150.0),
                       (X0 + 600.0 + M, Y0 + 110.0)])
    channel = line.buffer(50.0, cap_style="flat")
    island = box(ISLAND[0], Y0 + 135.0, ISLAND[1], Y0 + 165.0)
    water = channel.difference(island)
    land = box(*bounds).difference(water)
    bank = water.difference(channel.buffer(-BANK_M))          # bands along the outer banks only
    centre = line.buffer(CENTRE_M / 2, cap_style="flat")
    if lane == "around":
        centre = centre.difference(box(ISLAND[0] - 60.0, Y0, ISLAND[1] + 60.0, Y0 + 300.0))
    variants = {"main": {"t_shore": "bank | outer" + (" | isle" if island_shore else ""), "t_center": "centre",
                         "avoid": "R1"}}
    outer = box(*bounds).difference(channel)                   # land outside the channel (not the island)
    layers = {"water": water, "R1": land, "outer": outer, "bank": bank, "centre": centre}
    if island_shore:
        layers["isle"] = island.buffer(BANK_M, join_style="mitre")
    return _write(folder, f"meander_{lane}" + ("_shore" if island_shore else ""), layers, {
        "lane_layers": list(layers)[2:], "resolution_m": 10.0, "bounds": list(bounds),
        "path_variants": variants, "tide_phases": {"count": 2, "rule": "clock"},
        "policy": {"accuracy": "low", "horizon_center_s": 600.0, "horizon_shore_s": 600.0},
        "synthetic": _synthetic(q, 0.0, {"upstream": {"at": [X0, Y0 + 110.0], "outflow_share": -1.0},
                                            "downstream": {"at": [X0 + 600.0, Y0 + 110.0], "outflow_share": 1.0}})})


def derived(folder: Path, kind: str, *, q: float | None = None) -> Path:
    """A region that gives only its water polygon and open sections: the lanes are derived
    (tasks/ingest/lanes.py). ``kind``: "fork" (branches west/east from the trunk) or "meander"
    (the island's channel, one variant from upstream to downstream); ``q``: the river's
    discharge (m3/s; default the source region's)."""
    kw = {} if q is None else {"q": q}
    if kind == "fork":
        src = yaml.safe_load(fork(folder / "src", **kw).read_text())
        branches = {"west": ["trunk", "northwest"], "east": ["trunk", "northeast"]}
        water = gpd.read_file(folder / "src" / "fork.gpkg", layer="water").geometry.iloc[0]
    elif kind == "meander":
        src = yaml.safe_load(meander_with_island(folder / "src", lane="through", **kw).read_text())
        branches = {"main": ["upstream", "downstream"]}
        water = gpd.read_file(folder / "src" / "meander_through.gpkg", layer="water").geometry.iloc[0]
    else:
        raise ValueError(kind)
    config = {k: src[k] for k in ("resolution_m", "bounds", "tide_phases", "policy", "synthetic")}
    config.update(obstacle_layers=[], lane_layers=[],
                  lanes={"branches": branches, "centre_width_m": CENTRE_M, "bank_width_m": BANK_M})
    return _write(folder, f"derived_{kind}", {"water": water}, config)


FORK_J = (X0 + 300.0, Y0 + 250.0)     # the fork's junction (m)
FORK_ARM_FROM = 40.0                  # the arms' own water (west_arm / east_arm) starts this far north of it


def fork(folder: Path, *, q: float = 60.0, branch_sections: bool = False) -> Path:
    """A Y: a 90 m trunk from the south edge to a junction at FORK_J = (300, 250) m, arms 70 m
    wide to the north edge at x = 100 m and 500 m; variants ``west``/``east`` take one arm, the
    other arm's water is T_shore (an obstacle), as SPEC §5 does at Walnut Grove. ``q``: the
    river's discharge (m3/s, half down each arm); ``branch_sections``: the config says which
    section each variant leaves by (west: northwest, east: northeast), as path selection needs."""
    bounds = (X0, Y0, X0 + 600.0, Y0 + 500.0)
    j = FORK_J
    trunk = LineString([(j[0], Y0 - M), j]).buffer(45.0, cap_style="flat")
    west = LineString([j, (X0 + 100.0, Y0 + 500.0 + M)]).buffer(35.0, cap_style="flat")
    east = LineString([j, (X0 + 500.0, Y0 + 500.0 + M)]).buffer(35.0, cap_style="flat")
    hub = Point(j).buffer(45.0)
    water = unary_union([trunk, west, east, hub])
    land = box(*bounds).difference(water)
    bank = water.difference(water.buffer(-BANK_M))
    beyond = box(X0, j[1] + FORK_ARM_FROM, X0 + 600.0, Y0 + 500.0)
    west_arm = water.intersection(beyond).intersection(box(X0, Y0, j[0], Y0 + 500.0))
    east_arm = water.intersection(beyond).intersection(box(j[0], Y0, X0 + 600.0, Y0 + 500.0))
    centre = unary_union([LineString([(j[0], Y0 - M), j]).buffer(10.0, cap_style="flat"),
                          LineString([j, (X0 + 100.0, Y0 + 500.0 + M)]).buffer(10.0, cap_style="flat"),
                          LineString([j, (X0 + 500.0, Y0 + 500.0 + M)]).buffer(10.0, cap_style="flat")])
    variants = {"west": {"t_shore": "R1 | bank | east_arm", "t_center": "centre - east_arm", "avoid": "R1"},
                "east": {"t_shore": "R1 | bank | west_arm", "t_center": "centre - west_arm", "avoid": "R1"}}
    return _write(folder, "fork", {"water": water, "R1": land, "bank": bank, "centre": centre,
                                   "west_arm": west_arm, "east_arm": east_arm}, {
        "lane_layers": ["bank", "centre", "west_arm", "east_arm"], "resolution_m": 10.0, "bounds": list(bounds),
        "path_variants": variants, "tide_phases": {"count": 2, "rule": "clock"},
        "policy": {"accuracy": "low", "horizon_center_s": 600.0, "horizon_shore_s": 600.0},
        **({"branch_sections": {"west": "northwest", "east": "northeast"}} if branch_sections else {}),
        "synthetic": _synthetic(q, 0.0, {"trunk": {"at": [j[0], Y0], "outflow_share": -1.0},
                                         "northwest": {"at": [X0 + 100.0, Y0 + 500.0], "outflow_share": 0.5},
                                         "northeast": {"at": [X0 + 500.0, Y0 + 500.0], "outflow_share": 0.5}})})
