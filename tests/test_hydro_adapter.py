"""Ingest reads an ANUGA ``.sww`` (tasks/ingest/adapters/anuga.py): detected by its layout,
momentum turned into velocity, coordinates made absolute, the CRS recorded by the hydro run (or
configured), dry nodes left out. The file is a real model run of a channel in UTM 10N whose
truth is known: Manning's uniform flow."""

from __future__ import annotations

import math

import netCDF4
import numpy as np
import pytest
from shapely.geometry import box

from tasks.grid import Grid
from tasks.ingest.adapters import ForecastError, detect_format, get_regridder, load_netcdf, open_forecast
from tasks.ingest.adapters.anuga import DRY_DEPTH_M, sww_mesh
from tasks.ingest.hydro.mesh import domain_polygon
from tasks.ingest.hydro.model import evolve_to_sww, make_domain, set_forcing
from tasks.ingest.region import OpenSection

X0, Y0 = 629000.0, 4233000.0  # the channel's west end (m, EPSG:32610)
L, W, S, N, Q = 1500.0, 100.0, 1e-4, 0.03, 200.0
BAY = (600.0, 1000.0, W, W + 80.0)  # a dry side bay north of the channel (x0, x1, y0, y1 m from its corner)
T0 = 1_780_000_000.0  # model clock (s since 1970 UTC)
MESH_M = 35.0  # mean triangle edge (m): ~3 triangles across the 100 m channel, Manning's velocity within 2 %


@pytest.fixture(scope="module")
def sww(tmp_path_factory):
    h_n = (Q / W * N / math.sqrt(S)) ** 0.6
    out_stage = -5.0 - S * L + h_n

    def depth(x, y):
        bed = -5.0 - S * (x - X0)
        return np.where(y - Y0 > W + 1.0, -(out_stage + 1.0), -bed)  # the bay's floor is 1 m above water

    water = box(X0 - 10, Y0, X0 + L + 10, Y0 + W).union(box(X0 + BAY[0], Y0 + BAY[2] - 1, X0 + BAY[1], Y0 + BAY[3]))
    dp = domain_polygon(water, (X0, Y0 - 10, X0 + L, Y0 + BAY[3] + 10),
                        [OpenSection("up", (X0, Y0 + 40), -1.0), OpenSection("down", (X0 + L, Y0 + 40), 1.0)],
                        mesh_m=MESH_M)
    dom = make_domain(dp, depth, mesh_m=MESH_M, friction_n=N, initial_stage=out_stage, t0=T0)
    set_forcing(dom, inflow={"up": lambda t: Q}, stage={"down": lambda t: out_stage}, ramp=(T0, T0 + 600))
    path = tmp_path_factory.mktemp("sww") / "chan.sww"
    evolve_to_sww(dom, path, t_start=T0 + 1800, t_end=T0 + 2400, output_step_s=300.0,
                  attrs={"driftnav_crs": "EPSG:32610"})
    return path, h_n


def _grid():
    return Grid("EPSG:32610", X0 - 50, Y0 - 50, 10.0, 10.0, int((L + 100) / 10), int((BAY[3] + 100) / 10))


def test_sww_is_detected_and_regridded_to_velocity_with_crs_and_times(sww):
    path, h_n = sww
    ds = load_netcdf(path)
    assert detect_format(ds) == "anuga"
    assert float(ds.attrs["xllcorner"]) > 0 and ds["x"].values.max() < L + 1  # relative coordinates
    g = _grid()
    out = open_forecast(path, grid=g)
    assert out.attrs["source_format"] == "anuga"
    assert out["u"].attrs["units"] == "m s-1"
    times = out["time"].values.astype("datetime64[s]").astype(np.int64)
    assert times.tolist() == [int(T0 + 1800), int(T0 + 2100), int(T0 + 2400)]
    X, Y = np.meshgrid(g.x, g.y)
    mid = (X > X0 + 200) & (X < X0 + 500) & (Y > Y0 + 15) & (Y < Y0 + 85)  # away from the bay
    u, v = out["u"].values[-1], out["v"].values[-1]
    # velocity (not momentum): Manning's normal velocity of the wet strip
    assert np.nanmean(u[mid]) == pytest.approx(Q / W / h_n, rel=0.02)
    assert np.sqrt(np.nanmean(v[mid] ** 2)) < 0.05  # along the channel (the bar edge turns it a little)
    # in a triangle whose nodes are all dry (depth <= DRY_DEPTH_M): NaN; in a triangle with a
    # wet node: the wet nodes' value (dry ones leave the stencil); outside the mesh within one
    # median edge of a node: that node's value; farther: NaN
    mesh = sww_mesh(ds, None, str(path))
    rg = get_regridder(mesh, g)
    edges = np.hypot(*(np.stack([mesh.node_x, mesh.node_y])[:, mesh.faces]
                       - np.stack([mesh.node_x, mesh.node_y])[:, np.roll(mesh.faces, 1, axis=1)]))
    limit = np.median(edges)
    d = np.hypot(X.ravel()[:, None] - mesh.node_x[None, :], Y.ravel()[:, None] - mesh.node_y[None, :])
    nearest, dist = d.argmin(axis=1), d.min(axis=1)
    out_far = (~rg.located & (dist > limit)).reshape(g.shape)
    out_near = (~rg.located & (dist <= limit)).reshape(g.shape)
    assert out_far.sum() > 100 and np.isnan(u[out_far]).all()
    below = out_near & (Y < Y0) & (X > X0 + 200) & (X < X0 + 500)  # under the south bank, by the wet channel
    assert below.sum() >= 10
    with np.errstate(invalid="ignore", divide="ignore"):  # dry nodes: 0 / 0
        node_u = ds["xmomentum"].values[-1] / (ds["stage"].values[-1] - ds["elevation"].values)
    assert np.allclose(u[below], node_u[nearest.reshape(g.shape)[below]])
    dry_node = (ds["stage"].values[-1] - ds["elevation"].values) <= DRY_DEPTH_M
    face = rg.face_of_cell.reshape(g.shape)
    inside = face >= 0
    all_dry = inside & dry_node[mesh.faces[np.where(inside, face, 0)]].all(axis=-1)
    assert all_dry.sum() > 50 and (all_dry & (Y < Y0 + W)).sum() == 0
    assert np.isnan(u[all_dry]).all()
    assert np.isfinite(u[inside & ~all_dry]).all()


def test_format_mismatch_and_missing_crs_are_one_line_errors(sww, tmp_path):
    path, _ = sww
    with pytest.raises(ForecastError, match="forecast.format is 'ugrid' but the file holds an ANUGA .sww"):
        open_forecast(path, grid=_grid(), format="ugrid")
    bare = tmp_path / "bare.sww"
    bare.write_bytes(path.read_bytes())
    with netCDF4.Dataset(bare, "a") as nc:
        nc.delncattr("driftnav_crs")
    with pytest.raises(ForecastError, match="no CRS.*forecast.crs"):
        open_forecast(bare, grid=_grid())
    out = open_forecast(bare, grid=_grid(), assume_crs="EPSG:32610")
    assert np.isfinite(out["u"].values).any()
    with pytest.raises(ForecastError, match="forecast.variables"):
        open_forecast(bare, grid=_grid(), assume_crs="EPSG:32610", variables=("a", "b"))
