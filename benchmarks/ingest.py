"""Ingest benchmark: rasterise a realistic polygon set onto a 1000 x 1000 grid and regrid a
~100k-node mixed triangle/quad mesh with 24 time steps onto it (goal < 10 s on 2 cores).

    .venv/bin/python benchmarks/ingest.py [--repeat 3] [--n 1000] [--nodes 100000] [--xugrid]

Prints one table row per stage: wall seconds, median (and min/max) of ``--repeat`` runs, after
one untimed warm-up run (numba compilation is cached on disk, not benchmarked). Geometry: a
5 km meandering river (150 m wide) with a 50 m slough branching off, islands, lane polygons and
300 small bank obstacles in UTM 10N; the mesh is a curvilinear channel mesh that follows the
river (every other cell split into two triangles), written as a SCHISM-style out2d file and
read through the production path ``open_forecast`` (load + mesh parse + weights + 24 steps),
without and with the plausibility screening of ``tasks.ingest.qc`` (QARTOD gross range and
the spatial spike test on the mesh nodes), and the one SHA-256 of the forecast file.
``--xugrid``: the same mesh through xugrid (topology parse, CentroidLocatorRegridder of face
data) when it is installed, for the record of why the reader does not use it.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tasks.grid import Grid  # noqa: E402

X0, Y0 = 620_000.0, 4_230_000.0
EXTENT = 5_000.0


def centreline(n: int, amplitude: float = 700.0, wavelength: float = 2_500.0):
    """Meander x(y) across the domain; returns points and unit normals."""
    y = np.linspace(Y0 - 100.0, Y0 + EXTENT + 100.0, n)
    x = X0 + EXTENT / 2 + amplitude * np.sin(2 * np.pi * (y - Y0) / wavelength)
    dx = np.gradient(x)
    dy = np.gradient(y)
    norm = np.hypot(dx, dy)
    return x, y, dy / norm, -dx / norm  # normal points to the right of the flow direction


def polygons():
    """The layer set: water (river + slough), islands, lanes, obstacles (shapely)."""
    import geopandas as gpd
    from shapely.geometry import LineString, Point
    from shapely.ops import unary_union

    cx, cy, _, _ = centreline(400)
    river_line = LineString(np.column_stack([cx, cy]))
    river = river_line.buffer(75.0, cap_style="flat")
    t = np.linspace(0, 1, 200)
    sx = X0 + EXTENT / 2 + 700 * np.sin(2 * np.pi * 0.3) + 2300 * t
    sy = Y0 + 0.3 * 2500 - 1500 * t + 150 * np.sin(6 * t)
    slough = LineString(np.column_stack([sx, sy])).buffer(25.0)
    water = unary_union([river, slough])
    islands = [Point(river_line.interpolate(f, normalized=True)).buffer(18.0) for f in
               np.linspace(0.1, 0.9, 9)]
    water = water.difference(unary_union(islands))
    rng = np.random.default_rng(0)
    obstacles = []
    for f in rng.uniform(0, 1, 300):
        p = river_line.interpolate(f, normalized=True)
        side = rng.choice([-1, 1])
        obstacles.append(Point(p.x + side * 70 * rng.uniform(0.8, 1.1), p.y).buffer(
            rng.uniform(2, 8), quad_segs=4))
    lanes = [river_line.offset_curve(o).buffer(w) for o, w in
             ((-45, 20), (-20, 10), (0, 25), (20, 10), (45, 20))]
    layer = {"water": [water], "islands": islands, "obstacles": obstacles, "lanes": lanes,
             "land": [water.envelope.buffer(500).difference(water)]}
    return {k: gpd.GeoDataFrame(geometry=v, crs="EPSG:32610") for k, v in layer.items()}


def channel_mesh(n_nodes: int, across: int = 50):
    """Curvilinear river mesh of about ``n_nodes`` nodes: ``across`` nodes per section,
    cells alternating quad / two triangles. Returns x, y, faces (n, 4) 0-based, -1 fill."""
    along = n_nodes // across
    cx, cy, nx_, ny_ = centreline(along)
    s = np.linspace(-74.0, 74.0, across)
    x = (cx[:, None] + s[None, :] * nx_[:, None]).ravel()
    y = (cy[:, None] + s[None, :] * ny_[:, None]).ravel()
    nid = np.arange(along * across).reshape(along, across)
    a, b = nid[:-1, :-1].ravel(), nid[:-1, 1:].ravel()
    c, d = nid[1:, 1:].ravel(), nid[1:, :-1].ravel()
    quad = ((np.arange(along - 1)[:, None] + np.arange(across - 1)[None, :]) % 2 == 0).ravel()
    fill = np.full(a.shape, -1)
    quads = np.column_stack([a, b, c, d])[quad]
    tri1 = np.column_stack([a, b, c, fill])[~quad]
    tri2 = np.column_stack([a, c, d, fill])[~quad]
    return x, y, np.concatenate([quads, tri1, tri2])


def domain_mesh(n_nodes: int, seed: int = 0):
    """Worst case: a jittered lattice mesh of about ``n_nodes`` nodes over the WHOLE domain
    (every grid cell is located in a face), cells alternating quad / two triangles."""
    m = int(round(np.sqrt(n_nodes)))
    h = (EXTENT + 10.0) / (m - 1)
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(X0 - 5.0 + h * np.arange(m), Y0 - 5.0 + h * np.arange(m))
    inner = np.zeros(gx.shape, bool)
    inner[1:-1, 1:-1] = True
    gx = gx + np.where(inner, rng.uniform(-0.1, 0.1, gx.shape) * h, 0.0)
    gy = gy + np.where(inner, rng.uniform(-0.1, 0.1, gy.shape) * h, 0.0)
    nid = np.arange(m * m).reshape(m, m)
    a, b = nid[:-1, :-1].ravel(), nid[:-1, 1:].ravel()
    c, d = nid[1:, 1:].ravel(), nid[1:, :-1].ravel()
    quad = ((np.arange(m - 1)[:, None] + np.arange(m - 1)[None, :]) % 2 == 0).ravel()
    fill = np.full(a.shape, -1)
    faces = np.concatenate([np.column_stack([a, b, c, d])[quad],
                            np.column_stack([a, b, c, fill])[~quad],
                            np.column_stack([a, c, d, fill])[~quad]])
    return gx.ravel(), gy.ravel(), faces


def write_mesh_forecast(path: Path, x, y, faces, steps: int = 24) -> Path:
    import pandas as pd
    import xarray as xr
    from pyproj import CRS

    times = pd.date_range("2026-06-01", periods=steps, freq="1h")
    phase = np.cos(2 * np.pi * np.arange(steps) / 12.42)[:, None]
    u = (0.2 + 1e-5 * (x - X0))[None, :] * phase
    v = (0.8 - 1e-5 * (y - Y0))[None, :] * phase
    crs = CRS.from_epsg(32610).to_cf()
    crs["epsg_code"] = "EPSG:32610"
    ds = xr.Dataset(
        {"SCHISM_hgrid": ((), np.int32(0), {
            "cf_role": "mesh_topology", "topology_dimension": 2,
            "node_coordinates": "SCHISM_hgrid_node_x SCHISM_hgrid_node_y",
            "face_node_connectivity": "SCHISM_hgrid_face_nodes"}),
         "SCHISM_hgrid_node_x": ("nSCHISM_hgrid_node", x),
         "SCHISM_hgrid_node_y": ("nSCHISM_hgrid_node", y),
         "SCHISM_hgrid_face_nodes": (("nSCHISM_hgrid_face", "nMaxSCHISM_hgrid_face_nodes"),
                                     np.where(faces >= 0, faces + 1, -1).astype(np.int32),
                                     {"start_index": 1}),
         "crs": ((), np.int32(0), crs),
         "depthAverageVelX": (("time", "nSCHISM_hgrid_node"), u.astype(np.float32),
                              {"units": "m/s", "location": "node", "grid_mapping": "crs"}),
         "depthAverageVelY": (("time", "nSCHISM_hgrid_node"), v.astype(np.float32),
                              {"units": "m/s", "location": "node", "grid_mapping": "crs"})},
        coords={"time": times})
    ds.to_netcdf(path, encoding={"SCHISM_hgrid_face_nodes": {"_FillValue": np.int32(-1)}})
    return path


def write_cf_forecast(path: Path, grid: Grid, n: int = 500, steps: int = 24) -> Path:
    """A lon/lat (EPSG:4326) CF raster of n x n points over the grid, north-up, NaN on a
    land half-plane: exercises reprojection, masked bilinear and the vector rotation."""
    import pandas as pd
    import xarray as xr

    lon0, lat0, lon1, lat1 = grid.bbox_lonlat()
    lons = np.linspace(lon0 - 0.001, lon1 + 0.001, n)
    lats = np.linspace(lat1 + 0.001, lat0 - 0.001, n)
    LON, LAT = np.meshgrid(lons, lats)
    phase = np.cos(2 * np.pi * np.arange(steps) / 12.42)[:, None, None]
    land = (LON - lon0) > 0.8 * (lon1 - lon0)
    u = np.where(land, np.nan, 0.3 + 0 * LON)[None] * phase
    v = np.where(land, np.nan, 0.9 + 0 * LAT)[None] * phase
    times = pd.date_range("2026-06-01", periods=steps, freq="1h")
    ds = xr.Dataset(
        {"u": (("time", "lat", "lon"), u.astype(np.float32),
               {"units": "m s-1", "standard_name": "eastward_sea_water_velocity"}),
         "v": (("time", "lat", "lon"), v.astype(np.float32),
               {"units": "m s-1", "standard_name": "northward_sea_water_velocity"})},
        coords={"time": times,
                "lon": ("lon", lons, {"standard_name": "longitude", "units": "degrees_east"}),
                "lat": ("lat", lats, {"standard_name": "latitude", "units": "degrees_north"})})
    ds.to_netcdf(path)
    return path


def xugrid_stages(path: Path, grid: Grid):
    """xugrid on the same file: topology parse, and face-data regridding onto the grid."""
    import xarray as xr
    import xugrid as xu

    ds = xr.open_dataset(path).load()
    ug = xu.UgridDataset(ds)
    topo = ug.grid
    fx = topo.face_x
    uda = xu.UgridDataArray(xr.DataArray(np.stack([0.5 + 1e-4 * (fx - X0)] * 24),
                                         dims=("time", topo.face_dimension)), topo)
    target = xu.Ugrid2d.from_structured(xr.DataArray(np.zeros(grid.shape),
                                                     coords={"y": grid.y, "x": grid.x},
                                                     dims=("y", "x")))
    rg = xu.CentroidLocatorRegridder(source=uda, target=target)
    return [("xugrid: UgridDataset topology parse", lambda: xu.UgridDataset(ds)),
            ("xugrid: CentroidLocatorRegridder build (faces)",
             lambda: xu.CentroidLocatorRegridder(source=uda, target=target)),
            ("xugrid: regrid 24 steps of face data", lambda: rg.regrid(uda))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--n", type=int, default=1000, help="grid cells per side")
    ap.add_argument("--nodes", type=int, default=100_000, help="mesh nodes (about)")
    ap.add_argument("--xugrid", action="store_true", help="also time xugrid on the same mesh")
    args = ap.parse_args(argv)

    from tasks.ingest.adapters import open_forecast, read_mesh
    from tasks.ingest.adapters import ugrid as ugrid_mod
    from tasks.ingest.rasterize import rasterize_gdf
    import xarray as xr

    grid = Grid("EPSG:32610", X0, Y0, EXTENT / args.n, EXTENT / args.n, args.n, args.n)
    layers = polygons()
    x, y, faces = channel_mesh(args.nodes)
    tmp = Path(tempfile.mkdtemp(prefix="driftnav-bench-"))
    path = write_mesh_forecast(tmp / "out2d_1.nc", x, y, faces)
    mesh_ds = xr.open_dataset(path).load()
    mesh = read_mesh(mesh_ds)

    def rasterise():
        return {k: rasterize_gdf(g, grid, all_touched=k in ("obstacles", "land"))
                for k, g in layers.items()}

    def weights():
        return ugrid_mod.UgridRegridder(mesh, grid)

    rg = weights()
    vals = xr.open_dataset(path)["depthAverageVelX"].values.astype(np.float64)

    def apply24():
        return rg.apply(vals, "node")

    from pyproj import CRS

    dx_, dy_, dfaces = domain_mesh(args.nodes)
    dmesh = ugrid_mod.Mesh(dx_, dy_, dfaces, CRS.from_epsg(32610), "node", "face")
    drg = ugrid_mod.UgridRegridder(dmesh, grid)
    dvals = np.random.default_rng(1).random((24, dmesh.n_node))

    def weights_full():
        return ugrid_mod.UgridRegridder(dmesh, grid)

    def apply24_full():
        return drg.apply(dvals, "node")

    def open_end_to_end():
        ugrid_mod._CACHE.clear()  # include the weight build, as on a new mesh
        return open_forecast(path, grid=grid)

    cf_path = write_cf_forecast(tmp / "cf_lonlat.nc", grid)

    def open_cf():
        return open_forecast(cf_path, grid=grid)

    from catalog.hashing import sha256_file
    from tasks.ingest.qc import Screen

    def open_screened():
        ugrid_mod._CACHE.clear()
        return open_forecast(path, grid=grid, screen=Screen(), sha256="0" * 64)

    def hash_once():
        return sha256_file(path)

    stages = [("rasterise 5 layers (1000x1000)", rasterise),
              ("ugrid weights (locate + barycentric, CSR)", weights),
              ("ugrid apply, 24 steps, one component", apply24),
              ("open_forecast ugrid end-to-end (u+v, 24 steps)", open_end_to_end),
              ("worst case: weights, mesh over the whole grid", weights_full),
              ("worst case: apply 24 steps, whole grid", apply24_full),
              ("open_forecast CF lon/lat 500x500 -> grid, 24 steps", open_cf),
              ("open_forecast ugrid + QC screening (no re-hash)", open_screened),
              ("sha256 of the forecast file (once per run)", hash_once),
              ("read_mesh topology parse (ours)", lambda: read_mesh(mesh_ds))]
    if args.xugrid:
        stages += xugrid_stages(path, grid)
    times = {}
    for name, fn in stages:
        fn()  # warm-up (numba/pyproj caches)
        runs = []
        for _ in range(args.repeat):
            t = time.perf_counter()
            fn()
            runs.append(time.perf_counter() - t)
        times[name] = runs
    masks = rasterise()
    out = open_end_to_end()
    wet = np.isfinite(out["u"].values[0])
    total = statistics.median(times[stages[0][0]]) + statistics.median(times[stages[3][0]])

    print(f"grid {args.n}x{args.n} at {grid.dx:g} m; mesh {mesh.n_node} nodes, {mesh.n_face} faces "
          f"({int((faces[:, 3] >= 0).sum())} quads); water cells {int(masks['water'].sum())}, "
          f"regridded wet cells {int(wet.sum())}")
    print(f"{'stage':<50} {'median s':>9} {'min s':>7} {'max s':>7}")
    for name, runs in times.items():
        print(f"{name:<50} {statistics.median(runs):>9.3f} {min(runs):>7.3f} {max(runs):>7.3f}")
    worst = (statistics.median(times[stages[0][0]]) + statistics.median(times[stages[4][0]])
             + 2 * statistics.median(times[stages[5][0]]))
    print(f"{'TOTAL rasterise + open_forecast (goal < 10 s)':<50} {total:>9.3f}")
    print(f"{'TOTAL worst case: rasterise + weights + 2 x apply':<50} {worst:>9.3f}")
    print(f"worst-case mesh: {dmesh.n_node} nodes, {dmesh.n_face} faces, "
          f"{int(drg.located.sum())} of {grid.nx * grid.ny} cells located")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
