"""UGRID adapter: mixed triangle/quad meshes (SCHISM / Delft3D-FM style files built here with
numpy), analytic fields, a levee between two channels, weights built once."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from matplotlib.path import Path as MplPath
from pyproj import CRS

from tasks.grid import Grid
from tasks.ingest.adapters import ForecastError, UgridRegridder, open_forecast, read_mesh

X0, Y0 = 628_000.0, 4_233_000.0


def lattice_mesh(nx: int, ny: int, x0: float, y0: float, h: float, *, jitter: float = 0.15,
                 seed: int = 0):
    """Mixed mesh on a jittered lattice: checkerboard of quads and cells split into two
    triangles (alternating diagonals). Returns node x, y and faces (n, 4) 0-based, -1 fill."""
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(x0 + h * np.arange(nx), y0 + h * np.arange(ny))
    gx = gx + rng.uniform(-jitter, jitter, gx.shape) * h  # convex quads stay convex
    gy = gy + rng.uniform(-jitter, jitter, gy.shape) * h
    nid = np.arange(nx * ny).reshape(ny, nx)
    faces = []
    for j in range(ny - 1):
        for i in range(nx - 1):
            a, b, c, d = nid[j, i], nid[j, i + 1], nid[j + 1, i + 1], nid[j + 1, i]
            if (i + j) % 2 == 0:
                faces.append([a, b, c, d])
            elif (i + 2 * j) % 3 == 0:
                faces += [[a, b, c, -1], [a, c, d, -1]]
            else:
                faces += [[a, b, d, -1], [b, c, d, -1]]
    return gx.ravel(), gy.ravel(), np.array(faces, dtype=np.int64)


def schism_out2d(path: Path, x, y, faces, u, v, times, *, location="node") -> Path:
    """SCHISM out2d-like file: start_index 1, _FillValue -1, depthAverageVelX/Y on nodes."""
    conn = np.where(faces >= 0, faces + 1, -1).astype(np.int32)
    crs = CRS.from_epsg(32610).to_cf()
    crs["epsg_code"] = "EPSG:32610"
    ds = xr.Dataset(
        {
            "SCHISM_hgrid": ((), np.int32(0), {
                "cf_role": "mesh_topology", "topology_dimension": 2,
                "node_coordinates": "SCHISM_hgrid_node_x SCHISM_hgrid_node_y",
                "face_node_connectivity": "SCHISM_hgrid_face_nodes"}),
            "SCHISM_hgrid_node_x": ("nSCHISM_hgrid_node", x, {"units": "m"}),
            "SCHISM_hgrid_node_y": ("nSCHISM_hgrid_node", y, {"units": "m"}),
            "SCHISM_hgrid_face_nodes": (("nSCHISM_hgrid_face", "nMaxSCHISM_hgrid_face_nodes"),
                                        conn, {"start_index": 1}),
            "crs": ((), np.int32(0), crs),
        },
        coords={"time": times},
    )
    dim = "nSCHISM_hgrid_node" if location == "node" else "nSCHISM_hgrid_face"
    for name, val in (("depthAverageVelX", u), ("depthAverageVelY", v)):
        ds[name] = (("time", dim), val, {"units": "m/s", "location": location,
                                          "mesh": "SCHISM_hgrid", "grid_mapping": "crs"})
    ds.to_netcdf(path, encoding={"SCHISM_hgrid_face_nodes": {"_FillValue": np.int32(-1)}})
    return path


def delft3d_map(path: Path, x, y, faces, ucx, ucy, times) -> Path:
    """Delft3D-FM map-like file: start_index 0, _FillValue -999, mesh2d_ucx/ucy on faces."""
    conn = np.where(faces >= 0, faces, -999).astype(np.int32)
    ds = xr.Dataset(
        {
            "mesh2d": ((), np.int32(0), {
                "cf_role": "mesh_topology", "topology_dimension": 2,
                "node_coordinates": "mesh2d_node_x mesh2d_node_y",
                "face_node_connectivity": "mesh2d_face_nodes", "face_dimension": "mesh2d_nFaces"}),
            "mesh2d_node_x": ("mesh2d_nNodes", x, {"standard_name": "projection_x_coordinate"}),
            "mesh2d_node_y": ("mesh2d_nNodes", y, {"standard_name": "projection_y_coordinate"}),
            "mesh2d_face_nodes": (("mesh2d_nFaces", "mesh2d_nMax_face_nodes"), conn,
                                  {"start_index": 0}),
            "projected_coordinate_system": ((), np.int32(0), {"epsg": np.int32(32610)}),
            "mesh2d_ucx": (("time", "mesh2d_nFaces"), ucx, {"units": "m s-1", "location": "face",
                                                            "mesh": "mesh2d"}),
            "mesh2d_ucy": (("time", "mesh2d_nFaces"), ucy, {"units": "m s-1", "location": "face",
                                                            "mesh": "mesh2d"}),
        },
        coords={"time": times},
    )
    ds.to_netcdf(path, encoding={"mesh2d_face_nodes": {"_FillValue": np.int32(-999)}})
    return path


def field(x, y, k):
    a, b, c = 0.4 + 0.05 * k, 1.5e-3, -0.1
    return a + b * (x - X0), c - b * (y - Y0)


TIMES = pd.date_range("2026-06-01", periods=24, freq="1h")


def _oracle_faces(x, y, faces, px, py):
    """Brute force: index of the face containing each point (-1: none), by polygon test."""
    out = np.full(px.size, -1)
    pts = np.column_stack([px, py])
    for f, nodes in enumerate(faces):
        nodes = nodes[nodes >= 0]
        inside = MplPath(np.column_stack([x[nodes], y[nodes]])).contains_points(pts, radius=1e-9)
        out[(out < 0) & inside] = f
    return out


def test_node_field_on_mixed_mesh_is_exact_for_linear_fields(tmp_path):
    x, y, faces = lattice_mesh(16, 12, X0, Y0, 25.0)
    assert (faces[:, 3] < 0).any() and (faces[:, 3] >= 0).any()  # really mixed
    u, v = map(np.stack, zip(*(field(x, y, k) for k in range(3))))
    path = schism_out2d(tmp_path / "out2d_1.nc", x, y, faces, u, v, TIMES[:3])
    grid = Grid("EPSG:32610", X0 - 40, Y0 - 40, 7.0, 7.0, 70, 50)
    out = open_forecast(path, grid=grid)
    assert out.attrs["source_format"] == "ugrid" and out.attrs["source_location"] == "node"
    X, Y = np.meshgrid(grid.x, grid.y)
    inside = _oracle_faces(x, y, faces, X.ravel(), Y.ravel()).reshape(X.shape) >= 0
    assert inside.sum() > 0.5 * inside.size and (~inside).sum() > 0
    for k in range(3):
        ue, ve = field(X, Y, k)
        np.testing.assert_allclose(out["u"].values[k][inside], ue[inside], rtol=0, atol=1e-9)
        np.testing.assert_allclose(out["v"].values[k][inside], ve[inside], rtol=0, atol=1e-9)
    # outside every face (the jittered outer boundary is not the bbox): NaN
    np.testing.assert_array_equal(np.isfinite(out["u"].values[0]), inside)


def test_face_data_takes_the_containing_face_value(tmp_path):
    x, y, faces = lattice_mesh(10, 8, X0, Y0, 30.0, seed=2)
    nf = faces.shape[0]
    val = np.arange(nf, dtype=float)[None, :] + np.arange(2)[:, None] * 1000.0
    path = delft3d_map(tmp_path / "fm_map.nc", x, y, faces, val, -val, TIMES[:2])
    grid = Grid("EPSG:32610", X0 - 20, Y0 - 20, 9.0, 9.0, 35, 28)
    out = open_forecast(path, grid=grid)
    X, Y = np.meshgrid(grid.x, grid.y)
    oracle = _oracle_faces(x, y, faces, X.ravel(), Y.ravel()).reshape(X.shape)
    got = out["u"].values[0]
    inside = oracle >= 0
    np.testing.assert_array_equal(np.isfinite(got), inside)
    # a point on a shared edge may be attributed to either face; those are measure-zero here
    np.testing.assert_array_equal(got[inside], oracle[inside].astype(float))
    np.testing.assert_array_equal(out["v"].values[1][inside], -(oracle[inside] + 1000.0))


def test_levee_between_two_channels_keeps_them_apart(tmp_path):
    """Two channels (separate meshes in one file) with a 40 m land strip without faces: cells
    on the levee are NaN, and every cell's weights use only nodes of its own channel."""
    xa, ya, fa = lattice_mesh(20, 5, X0, Y0, 25.0, jitter=0.1, seed=3)         # y 0..100
    xb, yb, fb = lattice_mesh(20, 5, X0, Y0 + 140.0, 25.0, jitter=0.1, seed=4)  # y 140..240
    x, y = np.concatenate([xa, xb]), np.concatenate([ya, yb])
    faces = np.concatenate([fa, np.where(fb >= 0, fb + xa.size, -1)])
    chan = np.r_[np.zeros(xa.size, int), np.ones(xb.size, int)]
    # opposite currents in the two channels: any mixing would show
    u = np.where(chan == 0, 1.0, -1.0)[None, :].repeat(2, 0)
    path = schism_out2d(tmp_path / "levee.nc", x, y, faces, u, 0 * u, TIMES[:2])
    grid = Grid("EPSG:32610", X0, Y0 - 10, 5.0, 5.0, 90, 52)
    out = open_forecast(path, grid=grid)
    U = out["u"].values[0]
    levee = (grid.y > Y0 + 100 + 25 * 0.1) & (grid.y < Y0 + 140 - 25 * 0.1)
    assert levee.sum() >= 6 and np.isnan(U[levee]).all()
    rg = UgridRegridder(read_mesh(xr.open_dataset(path)), grid)
    W = rg.node_weights
    cell_chan = np.full(grid.shape, -1)
    cell_chan[grid.y < Y0 + 120] = 0
    cell_chan[grid.y >= Y0 + 120] = 1
    cell_chan = cell_chan.ravel()
    for row in np.nonzero(np.diff(W.indptr) > 0)[0]:
        cols = W.indices[W.indptr[row]:W.indptr[row + 1]]
        assert np.all(chan[cols] == cell_chan[row])
    finite = np.isfinite(U)
    np.testing.assert_allclose(U[finite], np.where(cell_chan.reshape(grid.shape) == 0, 1.0,
                                                   -1.0)[finite], rtol=0, atol=1e-12)
    # for contrast: a Delaunay triangulation of the same nodes spans the levee
    from scipy.spatial import Delaunay

    tri = Delaunay(np.column_stack([x, y])).simplices
    assert (chan[tri].min(axis=1) != chan[tri].max(axis=1)).any()


def test_weights_built_once_for_24_steps_and_cached(tmp_path):
    x, y, faces = lattice_mesh(12, 9, X0, Y0, 20.0, seed=5)
    u, v = map(np.stack, zip(*(field(x, y, k) for k in range(24))))
    path = schism_out2d(tmp_path / "day.nc", x, y, faces, u, v, TIMES)
    grid = Grid("EPSG:32610", X0, Y0, 6.0, 6.0, 30, 25)
    before = UgridRegridder.builds
    out = open_forecast(path, grid=grid)
    assert UgridRegridder.builds == before + 1 and out.sizes["time"] == 24
    open_forecast(path, grid=grid)  # same mesh, same grid: cached weights
    assert UgridRegridder.builds == before + 1
    X, Y = np.meshgrid(grid.x, grid.y)
    ok = np.isfinite(out["u"].values[0])
    for k in (0, 23):
        np.testing.assert_allclose(out["u"].values[k][ok], field(X, Y, k)[0][ok], atol=1e-9)


def test_dry_nodes_drop_out_and_bad_meshes_are_clear_errors(tmp_path):
    x, y, faces = lattice_mesh(8, 6, X0, Y0, 25.0, seed=6)
    u = np.ones((1, x.size))
    u[0, :8] = np.nan  # bottom row of nodes dry
    path = schism_out2d(tmp_path / "dry.nc", x, y, faces, u, 0 * u, TIMES[:1])
    grid = Grid("EPSG:32610", X0, Y0, 5.0, 5.0, 30, 20)
    U = open_forecast(path, grid=grid)["u"].values[0]
    np.testing.assert_allclose(U[np.isfinite(U)], 1.0, atol=1e-12)  # renormalised, no bleed
    ds = xr.open_dataset(path).load()
    ds["SCHISM_hgrid"].attrs["face_node_connectivity"] = "nope"
    with pytest.raises(ForecastError, match="face_node_connectivity"):
        open_forecast(ds, grid=grid)
    ds = xr.open_dataset(path).load().drop_vars("crs")
    for n in ("depthAverageVelX", "depthAverageVelY"):
        ds[n].attrs.pop("grid_mapping")
    with pytest.raises(ForecastError, match="has no CRS"):
        open_forecast(ds, grid=grid)


def test_3d_velocity_takes_top_layer_and_configured_crs(tmp_path):
    """SCHISM 3-D horizontalVelX/Y (time, node, layer): the surface (last) layer is used; a
    mesh file without CRS works with the configured one."""
    x, y, faces = lattice_mesh(8, 6, X0, Y0, 25.0, seed=7)
    path = schism_out2d(tmp_path / "out3d.nc", x, y, faces, np.zeros((2, x.size)),
                        np.zeros((2, x.size)), TIMES[:2])
    ds = xr.open_dataset(path).load().drop_vars(["depthAverageVelX", "depthAverageVelY", "crs"])
    layers = np.array([0.0, 0.5, 1.0])  # bottom -> surface
    for name, k in (("horizontalVelX", 0), ("horizontalVelY", 1)):
        f = np.stack([field(x, y, t)[k] for t in range(2)])
        ds[name] = (("time", "nSCHISM_hgrid_node", "nSCHISM_vgrid_layers"),
                    f[:, :, None] * layers[None, None, :], {"units": "m/s", "location": "node"})
    grid = Grid("EPSG:32610", X0, Y0, 5.0, 5.0, 30, 20)
    out = open_forecast(ds, grid=grid, assume_crs="EPSG:32610")
    assert "top layer of nSCHISM_vgrid_layers" in out.attrs["source_layer"]
    X, Y = np.meshgrid(grid.x, grid.y)
    ok = np.isfinite(out["u"].values[1])
    assert ok.sum() > 100
    np.testing.assert_allclose(out["u"].values[1][ok], field(X, Y, 1)[0][ok], atol=1e-9)
    np.testing.assert_allclose(out["v"].values[1][ok], field(X, Y, 1)[1][ok], atol=1e-9)
