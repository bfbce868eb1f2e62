"""The Delta's channel network as one region (tasks/ingest/data/make_delta.py, delta.yaml) and its
network-wide synthetic forecast (tasks/ingest/synthetic.py, ``flow: potential``).

Truths: the area of DWR's channel polygon as the issue measured it on the published geojson
(55.5 km²); the region box's edges; the DSM2 8.2 channel nodes (an independent model's network);
for the flow, conservation — every water cell's face discharges sum to zero, no flow through a
bank face, each open section carries its configured discharge, the sections' discharges sum to
zero (rigid lid) — and two constructed cases with analytic answers (a straight channel: uniform
flow; a symmetric island: equal split)."""

from __future__ import annotations

from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import shapely
from shapely.geometry import box

from tasks.grid import Grid
from tasks.ingest import synthetic as S
from tasks.ingest.data import make_delta as M
from tasks.ingest.region import OpenSection, RegionConfig

DATA = Path(M.__file__).resolve().parent
CONFIG = DATA / "delta.yaml"
ISSUE_AREA_KM2 = 55.5  # issue 25: 92_UNDESIGNATED_AREA measured on the deltacd 0.9.2 geojson


@pytest.fixture(scope="module")
def region():
    return RegionConfig.load(CONFIG)


@pytest.fixture(scope="module")
def water():
    return gpd.read_file(DATA / "delta.gpkg", layer="water").geometry.iloc[0]


def test_source_polygon_is_the_issue_s_and_water_comes_from_it(water):
    src = M.channels()
    assert src.area / 1e6 == pytest.approx(ISSUE_AREA_KM2, abs=0.05)
    w, h = src.bounds[2] - src.bounds[0], src.bounds[3] - src.bounds[1]
    assert 31_000 < w < 33_000 and 31_000 < h < 33_000  # "a ~32 x 32 km box"
    assert water.difference(src).area < 1.0  # nothing added
    # what the cuts drop (the DCC, Snodgrass Slough and the Mokelumne's north fork beyond the
    # closed gates, and the open ends' tips) is at most 1.5 % of the polygon
    assert water.area / 1e6 == pytest.approx(ISSUE_AREA_KM2, rel=0.015)
    assert water.geom_type == "Polygon"  # one connected network


def test_land_is_the_complement_and_the_gate_is_closed(region, water):
    r1 = gpd.read_file(DATA / "delta.gpkg", layer="R1")
    land = r1.loc[r1.name == "land"].geometry.iloc[0]
    gate = r1.loc[r1.name == "dcc_gate"].geometry.iloc[0]
    bx = box(*region.bounds)
    assert land.union(water).symmetric_difference(bx).area < 1.0
    assert land.intersection(water).area < 1.0
    assert gate.area > 0 and gate.distance(water) < 1.0  # the gates shut the DCC where it leaves the network
    assert gate.centroid.x > 630_400 and gate.centroid.y > 4_233_800  # at the DCC's mouth by Walnut Grove


def test_sections_on_the_box_edge_match_the_config(region, water):
    secs = gpd.read_file(DATA / "delta.gpkg", layer="sections").set_index("name")
    cfg = {s.name: s for s in region.synthetic.sections}
    assert set(secs.index) == set(cfg)
    edge = box(*region.bounds).exterior
    for name in ("sacramento_north", "suisun_west", "mokelumne_east"):
        line = secs.geometry[name]
        assert line.distance(edge) < 1.0 and line.hausdorff_distance(line.intersection(edge.buffer(1.0))) < 1.0, name
        assert line.length == pytest.approx(cfg[name].width_m, abs=0.5)
        assert shapely.Point(cfg[name].at).distance(line) < 1.0
        assert water.buffer(1.0).contains(line)
    # the San Joaquin joins on the bend's bank inside the box
    sj = shapely.Point(cfg["san_joaquin"].at)
    assert water.exterior.distance(sj) < 1.0 and sj.distance(edge) > 1000.0
    assert sum(s.outflow_share for s in cfg.values()) == pytest.approx(0.0, abs=1e-12)
    assert cfg["suisun_west"].outflow_share > 0 and all(
        cfg[n].outflow_share < 0 for n in ("sacramento_north", "san_joaquin", "mokelumne_east"))


def test_dsm2_nodes_on_the_polygon_s_channels_lie_in_the_water(region, water):
    nodes = M.dsm2_nodes()
    nodes = nodes[nodes.within(box(*region.bounds))]
    near_src = nodes[nodes.distance(M.channels()) <= region.resolution_m]
    assert len(near_src) >= 30  # the polygon carries that many of DSM2's nodes
    cell = region.resolution_m
    gate_x = M.CUTS["dcc_gate"][0]
    for r in near_src.itertuples():
        p = r.geometry
        if p.x > gate_x and p.y > 4_231_500:  # beyond the closed DCC gates: not in the network
            assert p.distance(water) > 100.0
            continue
        assert p.distance(water) <= cell, f"DSM2 node {r.id} at ({p.x:.0f}, {p.y:.0f}) is {p.distance(water):.0f} m off the water"


@pytest.fixture(scope="module")
def coarse(region):
    g = S.model_grid(region, 50.0)
    w = S.model_water(region, g)
    Fx, Fy = S.potential_faces(w, g, region.synthetic.sections)
    return g, w, Fx, Fy


def test_network_forecast_conserves_discharge(region, coarse):
    g, w, Fx, Fy = coarse
    div = Fx[:, 1:] - Fx[:, :-1] + Fy[1:, :] - Fy[:-1, :]  # discharge out of each cell, per unit Q_total
    assert np.abs(div[w]).max() < 1e-9
    faces, sx, sy = S.section_faces(w, g, region.synthetic.sections)
    open_x = np.zeros(sx.shape, bool)
    open_y = np.zeros(sy.shape, bool)
    total = 0.0
    for s in region.synthetic.sections:
        fx, fy = faces[s.name]
        q = (Fx[fx] * sx[fx]).sum() + (Fy[fy] * sy[fy]).sum()  # outward discharge through its faces
        assert q == pytest.approx(s.outflow_share, abs=1e-9), s.name
        total += q
        open_x |= fx
        open_y |= fy
    assert total == pytest.approx(0.0, abs=1e-9)  # volume balance: what enters leaves
    # no flow through any bank face, nor between water and land anywhere else
    assert np.abs(Fx[(sx != 0) & ~open_x]).max() == 0.0 and np.abs(Fy[(sy != 0) & ~open_y]).max() == 0.0
    # internal cross-sections carry the right discharge: every x-face column crossing the Rio
    # Vista reach's cut between the inflows and Sherman Lake carries inflow toward the bay
    # (integrate the flux over a closed curve: the box west of x carries the west outflow)
    for x in (605_000.0, 610_000.0):
        i = int(round((x - g.x0) / g.dx))
        assert -Fx[:, i].sum() == pytest.approx(1.0, abs=1e-9)  # only the suisun_west section lies west


def test_forecast_times_and_speeds(region):
    g, w, times, u, v = S.simulate(region, "2026-06-03", resolution=50.0, hours=(0, 3), step_s=3600)
    q = S.discharge(region.synthetic, times)
    assert np.isfinite(u[:, w]).all() and np.isnan(u[:, ~w]).all()
    u1, v1 = S.potential_velocity(w, g, region.synthetic.sections, region.synthetic.depth_m)
    np.testing.assert_allclose(u, q[:, None, None] * u1, rtol=0, atol=1e-12)
    # the mean speed across the west section is its discharge / (depth x width)
    sp = np.hypot(u[0], v[0])
    assert np.nanmax(sp) < region.forecast.max_speed_m_s


def test_a_coarse_grid_that_cuts_a_section_off_says_so(region):
    g = S.model_grid(region, 100.0)
    with pytest.raises(ValueError, match="synthetic.model_resolution_m"):
        S.potential_faces(S.model_water(region, g), g, region.synthetic.sections)


def _grid(nx, ny, d=10.0):
    return Grid("EPSG:32610", 0.0, 0.0, d, d, nx, ny)


def test_potential_straight_channel_is_uniform_flow():
    # a channel 6 cells wide, 40 long, closed everywhere but its two ends (interior sections:
    # land beyond both ends, as at the Delta's open ends)
    g = _grid(44, 10)
    w = np.zeros((10, 44), bool)
    w[2:8, 2:42] = True
    secs = (OpenSection("in", (20.0, 50.0), -1.0, 60.0), OpenSection("out", (420.0, 50.0), 1.0, 60.0))
    Fx, Fy = S.potential_faces(w, g, secs)
    # every cross-section beyond the open faces (width/2 + one cell = 40 m of bank at each end)
    # carries Q = 1 m³/s exactly
    np.testing.assert_allclose(Fx[:, 6:39].sum(axis=0), 1.0, rtol=0, atol=1e-12)
    # the open faces take in a width/2 + one cell of bank at each end (a rounded end), so the
    # flow is uniform only away from the ends: 1 m³/s through 60 m x 2 m = 1/120 m/s, the
    # end's disturbance decaying like exp(-pi x / width) (< 0.2 % two widths in)
    u, v = S.potential_velocity(w, g, secs, 2.0)
    mid = np.zeros_like(w)
    mid[2:8, 14:30] = True
    np.testing.assert_allclose(u[mid], 1.0 / 120.0, rtol=2e-3)
    assert np.abs(v[mid]).max() < 2e-3 / 120.0


def test_potential_island_splits_flow_by_symmetry():
    g = _grid(40, 21)
    w = np.zeros((21, 40), bool)
    w[2:19, 1:39] = True
    w[7:14, 15:25] = False  # an island in the middle, symmetric about row 10
    secs = (OpenSection("in", (10.0, 105.0), -1.0, 170.0), OpenSection("out", (390.0, 105.0), 1.0, 170.0))
    Fx, Fy = S.potential_faces(w, g, secs)
    north = Fx[14:19, 20].sum()
    south = Fx[2:7, 20].sum()
    assert north == pytest.approx(0.5, abs=1e-9) and south == pytest.approx(0.5, abs=1e-9)


def test_potential_needs_widths(region):
    g = _grid(10, 10)
    w = np.ones((10, 10), bool)
    with pytest.raises(ValueError, match="width_m"):
        S.section_faces(w, g, (OpenSection("a", (0.0, 50.0), -1.0), OpenSection("b", (100.0, 50.0), 1.0)))


def test_the_script_reproduces_the_committed_layers(water):
    layers, info = M.build()
    assert layers["water"].geometry.iloc[0].symmetric_difference(water).area < 1.0
    assert tuple(info["bounds"]) == RegionConfig.load(CONFIG).bounds


def test_sub_network_sections_and_forecast():
    sub = RegionConfig.load(DATA / "delta_north.yaml")
    ops = M.openings(sub.bounds)
    cfg = sorted(sub.synthetic.sections, key=lambda s: s.at)
    got = sorted(ops.values(), key=lambda o: o["at"])
    assert len(got) == len(cfg) == 3
    for s, o in zip(cfg, got):
        assert list(s.at) == o["at"] and s.width_m == o["width_m"]
    g = S.model_grid(sub)
    w = S.model_water(sub, g)
    assert 5_000 < w.sum() < 20_000  # "a few-km sub-network at 20 m"
    Fx, Fy = S.potential_faces(w, g, sub.synthetic.sections)
    div = Fx[:, 1:] - Fx[:, :-1] + Fy[1:, :] - Fy[:-1, :]
    assert np.abs(div[w]).max() < 1e-10
    # a cross-section 300 m above the south edge (beyond the south section's open faces, which
    # reach width/2 + one cell from its point): all that leaves by rio_vista_south crosses it
    j = int(round((sub.bounds[1] + 300.0 - g.y0) / g.dy))
    assert -Fy[j, :].sum() == pytest.approx(1.0, abs=1e-9)
