"""The ANUGA model (tasks/ingest/hydro) against independent truths, on small constructed
channels: Manning's steady uniform flow, conservation of volume (and the discharge the inflow
boundary delivers), the analytic wind set-up of a closed basin, and the conveyance split of a
fork of two parallel branches. Coarse meshes and short runs: each case takes seconds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from tasks.ingest.hydro import forcing
from tasks.ingest.hydro.mesh import build_domain, domain_polygon
from tasks.ingest.layers import read_layer
from tasks.ingest.hydro.model import (
    evolve_to_sww,
    make_domain,
    section_discharge,
    set_forcing,
)
from tasks.ingest.region import OpenSection, RegionConfig, default_region_path


def _centroids(dom):
    c = dom.centroid_coordinates
    return c[:, 0] + dom.geo_reference.get_xllcorner(), c[:, 1] + dom.geo_reference.get_yllcorner()


def test_manning_uniform_flow_in_a_straight_channel(tmp_path):
    """Steady uniform flow: q = h^(5/3) S^(1/2) / n per unit width (bed friction only, as in a
    depth-averaged model), so h = (q n / √S)^(3/5) and u = q / h, from rest."""
    L, W, S, n, Q = 2000.0, 100.0, 1e-4, 0.03, 200.0
    h_n = (Q / W * n / math.sqrt(S)) ** 0.6
    out_stage = -5.0 - S * L + h_n  # bed at −5 − S x; the outlet holds the normal depth
    dp = domain_polygon(box(-10, 0, L + 10, W), (0, -10, L, W + 10),
                        [OpenSection("up", (0, 50), -1.0), OpenSection("down", (L, 50), 1.0)], mesh_m=50.0)
    assert sorted(dp.tags) == ["bank", "down", "up"]
    dom = make_domain(dp, lambda x, y: 5.0 + S * x, mesh_m=50.0, friction_n=n,
                      initial_stage=out_stage, t0=0.0)
    set_forcing(dom, inflow={"up": lambda t: Q}, stage={"down": lambda t: out_stage}, ramp=(0.0, 600.0))
    evolve_to_sww(dom, tmp_path / "chan.sww", t_start=1800.0, t_end=2400.0, output_step_s=300.0)
    x, _ = _centroids(dom)
    mid = (x > 500) & (x < 1500)
    h = dom.quantities["stage"].centroid_values - dom.quantities["elevation"].centroid_values
    u = dom.quantities["xmomentum"].centroid_values / h
    assert h[mid].mean() == pytest.approx(h_n, rel=0.01)
    assert u[mid].mean() == pytest.approx(Q / W / h_n, rel=0.01)
    for xs in (300.0, 1000.0, 1700.0):  # the inflow boundary delivers Q, and it reaches the outlet
        assert -section_discharge(dom, [(xs, W - 0.5), (xs, 0.5)]) == pytest.approx(Q, rel=0.015)
    assert (tmp_path / "chan.sww").is_file()


def test_volume_conservation_closed_basin_filled_by_the_inflow():
    """Walls everywhere but one inflow section: the volume grows by exactly ∫Q dt (over a
    bumpy bed, so that the reconstruction is exercised)."""
    L, W, Q = 1000.0, 80.0, 40.0
    dp = domain_polygon(box(-10, 0, L, W), (0, -10, L + 10, W + 10),
                        [OpenSection("up", (0, 40), -1.0)], mesh_m=40.0)
    dom = make_domain(dp, lambda x, y: 3.0 + 0.5 * np.sin(x / 70.0) * np.cos(y / 25.0), mesh_m=40.0,
                      friction_n=0.03, initial_stage=0.0, t0=0.0)
    set_forcing(dom, inflow={"up": lambda t: Q}, stage={})
    v0 = dom.get_water_volume()
    for _ in dom.evolve(yieldstep=300.0, finaltime=900.0):
        pass
    assert dom.get_water_volume() - v0 == pytest.approx(Q * 900.0, rel=0.01)


def test_wind_setup_of_a_closed_basin_and_volume_to_rounding():
    """A steady wind over a closed basin of depth h tilts the surface by dη/dx = τ/(ρ g h);
    the surface oscillates about that slope (a seiche), so its time mean over whole periods is
    the set-up. The volume of a closed basin stays what it was (rounding only)."""
    L, W, depth, wind = 2000.0, 200.0, 2.0, 15.0
    dp = domain_polygon(box(0, 0, L, W), (-10, -10, L + 10, W + 10), [], mesh_m=50.0)
    dom = make_domain(dp, lambda x, y: depth + 0 * x, mesh_m=50.0, friction_n=0.03,
                      initial_stage=0.0, t0=0.0)
    set_forcing(dom, inflow={}, stage={}, wind=(wind, 0.0))  # toward the east
    tau, _ = forcing.wind_stress(wind, 0.0)
    expected = tau / (forcing.RHO_WATER * forcing.G * depth)
    v0 = dom.get_water_volume()
    x, _ = _centroids(dom)
    period = 2 * L / math.sqrt(forcing.G * depth)
    slopes = []
    for t in dom.evolve(yieldstep=20.0, finaltime=5 * period):
        if t >= period:
            slopes.append(np.polyfit(x, dom.quantities["stage"].centroid_values, 1)[0])
    assert np.mean(slopes) == pytest.approx(expected, rel=0.05)
    assert dom.get_water_volume() == pytest.approx(v0, rel=1e-10)


def test_split_of_a_fork_follows_the_conveyance_of_its_branches():
    """A trunk forking round an island into two branches of equal length and depth, 200 m and
    100 m wide, each continuing 10 km beyond its outlet (same section; the tide boundary's
    friction head) to one sea level: Q_i = W_i h^(5/3) S^(1/2) / n with the same S, so the
    narrow branch takes W_n / (W_n + W_w) = 1/3."""
    Q, n, depth = 300.0, 0.03, 4.0
    water = box(-10, 0, 700, 350).union(box(600, 0, 2010, 200)).union(box(600, 250, 2010, 350))
    secs = [OpenSection("up", (0, 175), -1.0), OpenSection("wide", (2000, 100), 2 / 3),
            OpenSection("narrow", (2000, 300), 1 / 3)]
    dp = domain_polygon(water, (0, -10, 2000, 360), secs, mesh_m=50.0)
    dom = make_domain(dp, lambda x, y: depth + 0 * x, mesh_m=50.0, friction_n=n, initial_stage=0.0, t0=0.0)
    bmap = set_forcing(dom, inflow={"up": lambda t: Q}, stage={"wide": lambda t: 0.0, "narrow": lambda t: 0.0},
                       continuation={"wide": 10000.0, "narrow": 10000.0}, friction_n=n, ramp=(0.0, 900.0))
    for _ in dom.evolve(yieldstep=300.0, finaltime=2700.0):
        pass
    q_wide = -section_discharge(dom, [(1500, 199.5), (1500, 0.5)])
    q_narrow = -section_discharge(dom, [(1500, 349.5), (1500, 250.5)])
    assert q_wide + q_narrow == pytest.approx(Q, rel=0.02)
    assert q_narrow / (q_wide + q_narrow) == pytest.approx(1 / 3, abs=0.02)
    # the boundaries' own discharge agrees with the transects
    assert bmap["narrow"].last_discharge == pytest.approx(q_narrow, rel=0.02)


def test_domain_polygon_tags_sections_and_rejects_a_miscount():
    water = Polygon([(-5, 0), (505, 0), (505, 40), (-5, 40)])
    secs = [OpenSection("a", (0, 20), -1.0), OpenSection("b", (500, 20), 1.0)]
    dp = domain_polygon(water, (0, -5, 500, 45), secs, mesh_m=20.0)
    pts = dp.points
    for name, x in (("a", 0.0), ("b", 500.0)):
        for i in dp.tags[name]:
            a, b = pts[i], pts[(i + 1) % len(pts)]
            assert a[0] == pytest.approx(x) and b[0] == pytest.approx(x)
    assert dp.sections == {"a": -1.0, "b": 1.0}
    with pytest.raises(ValueError, match=r"2 open sections but 1 are configured.*synthetic.sections"):
        domain_polygon(water, (0, -5, 500, 45), secs[:1], mesh_m=20.0)


def test_a_reversing_discharge_passes_through_the_open_boundary():
    """A tidal river reverses: the inflow boundary carries Q(t) = Q0 sin(2πt/T) out of the domain
    as well as in. In a short channel the storage between the boundary and a transect is small
    (the surface moves centimetres), so the transect's discharge follows Q(t) (continuity), and
    the speed stays that of the flow, Q/(W h) — nothing like the 9 m/s ``Inlet_operator`` drove
    behind its wall."""
    L, W, depth, Q0, T = 1000.0, 100.0, 5.0, 200.0, 3600.0
    dp = domain_polygon(box(-10, 0, L + 10, W), (0, -10, L, W + 10),
                        [OpenSection("up", (0, 50), -1.0), OpenSection("down", (L, 50), 1.0)], mesh_m=50.0)
    dom = make_domain(dp, lambda x, y: depth + 0 * x, mesh_m=50.0, friction_n=0.03, initial_stage=0.0, t0=0.0)
    q_in = lambda t: Q0 * math.sin(2 * math.pi * t / T) * 0.5 * (1 - math.cos(math.pi * min(1.0, t / 900.0)))  # noqa: E731
    set_forcing(dom, inflow={"up": q_in}, stage={"down": lambda t: 0.0})
    seen = []
    for t in dom.evolve(yieldstep=150.0, finaltime=1.5 * T):
        if t >= 0.5 * T:  # the start's seiche (period 4 L / sqrt(g h) = 570 s) has died down
            q_mid = -section_discharge(dom, [(L / 2, W - 0.5), (L / 2, 0.5)])
            seen.append((q_mid, q_in(t)))
            h = dom.quantities["stage"].centroid_values - dom.quantities["elevation"].centroid_values
            speed = np.hypot(dom.quantities["xmomentum"].centroid_values, dom.quantities["ymomentum"].centroid_values) / h
            assert speed.max() < 2 * Q0 / (W * depth)
    q_mid, q_in = np.array(seen).T
    assert (q_in < -0.9 * Q0).any() and (q_in > 0.9 * Q0).any()  # both directions at full strength
    assert np.abs(q_mid - q_in).max() < 0.05 * Q0


@pytest.mark.parametrize("mesh_m", [20.0, 40.0])
def test_mesh_m_is_the_mean_edge_of_the_triangles(mesh_m):
    """``--mesh-m M`` means triangles of mean edge M metres (the issue's "20 m triangles"),
    measured on the embedded junction's cleaned polygon from the vertices themselves."""
    cfg = RegionConfig.load(default_region_path())
    water = read_layer(cfg.layers_path, cfg.water_layer, cfg.crs).union_all()
    dp = domain_polygon(water, cfg.bounds, cfg.synthetic.sections, mesh_m=mesh_m)
    dom = build_domain(dp, mesh_m)
    v = dom.get_vertex_coordinates().reshape(-1, 3, 2)
    edges = np.concatenate([np.hypot(*(v[:, i] - v[:, (i + 1) % 3]).T) for i in range(3)])
    assert edges.mean() == pytest.approx(mesh_m, rel=0.05)
    # and the mesh covers the water polygon it was built from (no triangle lost or added)
    assert dom.areas.sum() == pytest.approx(dp.polygon.area, rel=1e-6)
