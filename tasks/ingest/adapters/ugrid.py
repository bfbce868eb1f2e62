"""Reader for UGRID unstructured-mesh netCDF (SCHISM ``out2d``, Delft3D-FM ``*_map.nc`` style).

Regridding uses the mesh's OWN faces: every solve-grid cell centre is located in the face that
contains it (numba_celltree ``CellTree2d``), node data is interpolated with that face's
barycentric weights (Wachspress coordinates: the usual barycentric weights on triangles, their
generalisation on convex quads -- both reproduce linear fields exactly), face data takes the
face's value, and points inside no face are NaN. The mesh is never re-triangulated: a Delaunay
triangulation of the nodes would create triangles across levees and islands and mix the
currents of separate channels.

The weights are built ONCE per (mesh, grid) as scipy.sparse CSR matrices (target cells x nodes,
target cells x faces) and applied to all time steps; :func:`get_regridder` keeps them per mesh
digest for the life of the process. Like the CF reader the application is masked: dry (NaN)
nodes drop out of the stencil and the remaining weights are renormalised.

Why not xugrid (the field's UGRID library; measured, benchmarks/ingest.py --xugrid): it has no
regridder for node-located data (SCHISM ``depthAverageVelX/Y``, HEC-RAS node exports; its
BarycentricInterpolator interpolates between *face* values over their centroidal Voronoi
cells), and for face data its CentroidLocatorRegridder gives exactly our values but its topology
parse took 1.18 s against 0.059 s for :func:`read_mesh` on the benchmark's 100k-node mesh (busy
2-core machine, medians of 3), plus about 2 s of import. It locates points with numba_celltree,
which this reader uses directly.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import xarray as xr
from pyproj import CRS, Transformer

from tasks.grid import Grid
from tasks.ingest.adapters.base import (
    ForecastError,
    apply_masked,
    component_angle,
    crs_from_attrs,
    is_lonlat,
    pick_velocity,
    reader,
    reconcile_crs,
    rotate,
    velocity_units,
    wrap_output,
)
from tasks.ingest.adapters.cf_grid import find_velocity, velocity_basis
from tasks.ingest.qc import mesh_neighbours, screen_source

_UGRID_COMMON = [("mesh2d_ucx", "mesh2d_ucy"), ("depthAverageVelX", "depthAverageVelY"),
                 ("horizontalVelX", "horizontalVelY"), ("ucx", "ucy"), ("mesh2d_u1", "mesh2d_u2"),
                 ("u", "v"), ("U", "V")]


@dataclass(frozen=True, eq=False)
class Mesh:
    """A 2-D unstructured mesh: node coordinates (CRS units), 0-based ``faces`` (n_face,
    max_nodes) padded with -1, the CRS (pyproj), and the dimension names in the file."""

    node_x: np.ndarray
    node_y: np.ndarray
    faces: np.ndarray
    crs: object
    node_dim: str
    face_dim: str
    name: str = "mesh"
    digest: str = field(default="", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "crs", CRS.from_user_input(self.crs))
        h = hashlib.sha256()
        for a in (self.node_x, self.node_y, self.faces):
            h.update(np.ascontiguousarray(a).tobytes())
            h.update(str(a.shape).encode())
        h.update(self.crs.to_wkt().encode())
        object.__setattr__(self, "digest", h.hexdigest())

    @property
    def n_node(self) -> int:
        return self.node_x.size

    @property
    def n_face(self) -> int:
        return self.faces.shape[0]


def read_mesh(ds: xr.Dataset, assume_crs: str | None = None) -> Mesh:
    """Parse the 2-D mesh topology variable (``cf_role = "mesh_topology"``) of ``ds``.

    Handles ``start_index`` 0/1, fill values (``_FillValue``, -1, or NaN after xarray's
    masking) for mixed triangle/quad meshes, and a transposed connectivity
    (``face_dimension``). CRS from a grid_mapping (on the topology or a data variable), a
    conventional CRS variable, or CF lon/lat node coordinates (WGS 84); else ``assume_crs``.
    """
    topo = [n for n, v in ds.variables.items() if v.attrs.get("cf_role") == "mesh_topology"]
    topo = [n for n in topo if int(ds[n].attrs.get("topology_dimension", 2)) == 2] or topo
    if not topo:
        raise ForecastError("no UGRID mesh topology variable (cf_role = 'mesh_topology')")
    t = ds[topo[0]]
    coords = str(t.attrs.get("node_coordinates", "")).split()
    if len(coords) != 2 or any(c not in ds.variables for c in coords):
        raise ForecastError(f"mesh {t.name!r}: node_coordinates {coords} missing from the file")
    cx, cy = ds[coords[0]], ds[coords[1]]
    if is_lonlat(cx) == "lat" or str(cx.attrs.get("standard_name", "")).endswith("y_coordinate"):
        cx, cy = cy, cx
    conn_name = t.attrs.get("face_node_connectivity")
    if not conn_name or conn_name not in ds.variables:
        raise ForecastError(f"mesh {t.name!r}: face_node_connectivity {conn_name!r} is missing")
    conn = ds[conn_name]
    face_dim = str(t.attrs.get("face_dimension", conn.dims[0]))
    if conn.dims[0] != face_dim:
        conn = conn.transpose(face_dim, ...)
    raw = np.asarray(conn.values)
    fill = conn.encoding.get("_FillValue", conn.attrs.get("_FillValue"))
    start = int(conn.attrs.get("start_index", 0))
    n_node = cx.size
    if np.issubdtype(raw.dtype, np.floating):
        bad = ~np.isfinite(raw)
        raw = np.where(bad, -1, raw)
    else:
        bad = np.zeros(raw.shape, dtype=bool)
    if fill is not None and np.isfinite(fill):
        bad |= raw == fill
    faces = raw.astype(np.int64) - start
    bad |= (faces < 0) | (faces >= n_node)
    faces[bad] = -1
    # a fill slot may only follow the real nodes: shift real nodes to the front
    order = np.argsort(bad, axis=1, kind="stable")
    faces = np.take_along_axis(faces, order, axis=1)
    n_vert = (faces >= 0).sum(axis=1)
    if (n_vert < 3).any():
        k = int(np.argmax(n_vert < 3))
        raise ForecastError(f"mesh {t.name!r}: face {k} has {n_vert[k]} valid nodes (< 3); "
                            f"check start_index ({start}) and the fill value ({fill})")
    crs = _mesh_crs(ds, t, cx, cy, assume_crs)
    return Mesh(cx.values.astype(np.float64), cy.values.astype(np.float64), faces, crs,
                node_dim=cx.dims[0], face_dim=face_dim, name=str(t.name))


def _mesh_crs(ds, topo, cx, cy, assume_crs=None):
    names = [topo.attrs.get("grid_mapping")]
    names += [v.attrs.get("grid_mapping") for v in ds.data_vars.values()]
    names += ["crs", "projected_coordinate_system", "wgs84", "spatial_ref"]
    seen = set()
    for n in names:
        if not n:
            continue
        n = str(n).split(":")[0].split()[0]
        if n in seen or n not in ds.variables:
            continue
        seen.add(n)
        crs = crs_from_attrs(ds[n].attrs)
        if crs is not None:
            return reconcile_crs(crs, assume_crs, f"mesh {topo.name!r}")
    found = None
    if is_lonlat(cx) == "lon" and is_lonlat(cy) == "lat":
        found = CRS.from_epsg(4326)
    return reconcile_crs(found, assume_crs, f"mesh {topo.name!r}")


class UgridRegridder:
    """Sparse interpolation weights from a mesh onto the solve grid, built once.

    ``UgridRegridder(mesh, grid)`` (mesh: :class:`Mesh` or a UGRID Dataset) locates every
    cell centre of ``grid`` in the mesh; ``node_weights`` (n_cells x n_node) and
    ``face_weights`` (n_cells x n_face) are CSR matrices with cells in ``[iy, ix]`` (y up)
    flattened order; ``apply(values, location)`` maps (..., n) arrays to (..., ny, nx).
    ``UgridRegridder.builds`` counts weight builds in this process.
    """

    builds = 0

    def __init__(self, mesh: Mesh | xr.Dataset, grid: Grid) -> None:
        from numba_celltree import CellTree2d  # numba-compiled: loaded only when a mesh is regridded

        if isinstance(mesh, xr.Dataset):
            mesh = read_mesh(mesh)
        self.mesh, self.grid = mesh, grid
        X, Y = np.meshgrid(grid.x, grid.y)
        to_mesh = Transformer.from_crs(grid.crs, mesh.crs, always_xy=True)
        qx, qy = (np.asarray(a, dtype=np.float64).ravel() for a in to_mesh.transform(X, Y))
        self.qx, self.qy = qx, qy
        n = qx.size
        cand = (np.isfinite(qx) & np.isfinite(qy)
                & (qx >= mesh.node_x.min()) & (qx <= mesh.node_x.max())
                & (qy >= mesh.node_y.min()) & (qy <= mesh.node_y.max()))
        rows = np.nonzero(cand)[0]
        tree = CellTree2d(np.column_stack([mesh.node_x, mesh.node_y]), mesh.faces, -1)
        face, bary = tree.compute_barycentric_weights(np.column_stack([qx[rows], qy[rows]]))
        hit = face >= 0
        rows, face, bary = rows[hit], face[hit], bary[hit]
        nodes = mesh.faces[face]
        keep = (nodes >= 0) & (bary > 0)
        r = np.broadcast_to(rows[:, None], nodes.shape)[keep]
        self.node_weights = sp.csr_matrix((bary[keep], (r, nodes[keep])),
                                          shape=(n, mesh.n_node))
        self.face_weights = sp.csr_matrix((np.ones(rows.size), (rows, face)),
                                          shape=(n, mesh.n_face))
        self.located = np.zeros(n, dtype=bool)
        self.located[rows] = True
        self.face_of_cell = np.full(n, -1, dtype=np.int64)
        self.face_of_cell[rows] = face
        type(self).builds += 1

    def apply(self, values: np.ndarray, location: str = "node") -> np.ndarray:
        """(..., n_node or n_face) -> (..., ny, nx) on the grid; NaN outside the mesh."""
        w = {"node": self.node_weights, "face": self.face_weights}.get(location)
        if w is None:
            raise ValueError(f"location must be 'node' or 'face', got {location!r}")
        values = np.asarray(values)
        if values.shape[-1] != w.shape[1]:
            raise ValueError(f"values have {values.shape[-1]} entries on the last axis, the mesh "
                             f"has {w.shape[1]} {location}s")
        out = apply_masked(w, values)
        return out.reshape(*values.shape[:-1], *self.grid.shape)


_CACHE: dict[tuple[str, Grid], UgridRegridder] = {}
_CACHE_MAX = 8


def get_regridder(mesh: Mesh, grid: Grid) -> UgridRegridder:
    """The regridder of (mesh, grid), built on first use and kept per mesh digest."""
    key = (mesh.digest, grid)
    if key not in _CACHE:
        if len(_CACHE) >= _CACHE_MAX:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = UgridRegridder(mesh, grid)
    return _CACHE[key]


def _location(var: xr.DataArray, mesh: Mesh) -> str:
    loc = var.attrs.get("location")
    if loc in ("node", "face"):
        return loc
    if loc == "edge":
        raise ForecastError(f"velocity {var.name!r} lives on mesh edges; only node or face "
                            "data is supported")
    if mesh.node_dim in var.dims:
        return "node"
    if mesh.face_dim in var.dims:
        return "face"
    raise ForecastError(f"velocity {var.name!r} (dims {var.dims}) is on neither the mesh's "
                        f"nodes ({mesh.node_dim}) nor faces ({mesh.face_dim})")


_DRY_FLAGS = {"node": ("dryFlagNode",), "face": ("dryFlagElement",)}  # SCHISM out2d: 1 = dry


def dry_mask(ds: xr.Dataset, loc: str, tdim: str, sdim: str) -> tuple[np.ndarray | None, str]:
    """(time, n) bool of the model's own dry flags at ``loc`` (SCHISM ``dryFlagNode`` /
    ``dryFlagElement``, 1 = dry), and the variable's name; (None, "") when the file has none.
    Why: SCHISM writes velocity 0, not NaN, on dry nodes; taken literally, a dry node would
    drag the interpolated current toward zero instead of dropping out of the stencil."""
    for name in _DRY_FLAGS.get(loc, ()):
        if name in ds.variables and set(ds[name].dims) == {tdim, sdim}:
            flags = ds[name].transpose(tdim, sdim).values
            return np.asarray(np.nan_to_num(flags, nan=1.0) > 0.5), name
    return None, ""


@reader("ugrid")
def read_ugrid(ds: xr.Dataset, grid: Grid, *, path: str, assume_crs: str | None = None,
               assume_units: str | None = None, variables=None, screen=None) -> xr.Dataset:
    """UGRID ``ds`` -> u, v on the solve grid (see module docstring and ``base.open_forecast``
    for the configured fallbacks and ``screen``). 3-D velocities (a layer dimension) take the
    top layer (the drifters sit at the surface); recorded in attrs. SCHISM's dry flags make
    the flagged values NaN (:func:`dry_mask`)."""
    try:
        mesh = read_mesh(ds, assume_crs)
        picked = pick_velocity(ds, variables, path)
        uname, vname, basis = (*picked, None) if picked else find_velocity(
            ds, common=_UGRID_COMMON, geographic_source=False)
    except ForecastError as exc:
        raise ForecastError(exc if str(exc).startswith(path) else f"{path}: {exc}") from None
    basis = velocity_basis(mesh.crs)
    u, v = ds[uname], ds[vname]
    loc = _location(u, mesh)
    sdim = mesh.node_dim if loc == "node" else mesh.face_dim
    tdims = [d for d in u.dims if d in u.coords and np.issubdtype(u[d].dtype, np.datetime64)]
    if not tdims:
        raise ForecastError(f"{path}: velocity {uname!r} has no CF-decodable time dimension")
    tdim = tdims[0]
    layer_note = ""
    for d in [d for d in u.dims if d not in (tdim, sdim)]:
        if u.sizes[d] > 1:
            layer_note = f"top layer of {d} (index {u.sizes[d] - 1})"
        u, v = u.isel({d: -1}), v.isel({d: -1})
    if sdim not in u.dims:
        raise ForecastError(f"{path}: {uname} dims {u.dims} lack the mesh dimension {sdim!r}")
    uvals = u.transpose(tdim, sdim).values.astype(np.float64)
    vvals = v.transpose(tdim, sdim).values.astype(np.float64)
    dry, dry_name = dry_mask(ds, loc, tdim, sdim)
    if dry is not None:
        uvals[dry] = np.nan
        vvals[dry] = np.nan
    units = velocity_units(ds, uname, vname, assume_units, path)
    rg = get_regridder(mesh, grid)
    w = rg.node_weights if loc == "node" else rg.face_weights
    if loc == "node":
        px, py = mesh.node_x, mesh.node_y
    else:
        px, py = _face_centres(mesh)
    try:
        uvals, vvals, findings = screen_source(
            uvals, vvals, screen, units=units,
            neighbours=(mesh_neighbours(mesh.faces, mesh.n_node, loc)
                        if screen is not None else None),
            x=px, y=py, times=ds[tdim].values, what=loc,
            used=np.unique(w.indices) if screen is not None else None)
    except ForecastError as exc:
        raise ForecastError(f"{path}: {exc}") from None
    uo = rg.apply(uvals, loc).reshape(uvals.shape[0], -1)
    vo = rg.apply(vvals, loc).reshape(vvals.shape[0], -1)
    angle = component_angle(grid, mesh.crs, basis, rg.qx, rg.qy, rg.located)
    uo, vo = rotate(uo, vo, angle)
    nt = uvals.shape[0]
    return wrap_output(uo.reshape(nt, *grid.shape), vo.reshape(nt, *grid.shape),
                       ds[tdim].values, grid, units=units, source_crs=mesh.crs,
                       extra_attrs={"source_velocity_basis": basis,
                                    "source_variables": f"{uname},{vname}",
                                    "source_location": loc, "source_mesh_sha256": mesh.digest,
                                    "source_qc": json.dumps(findings, sort_keys=True),
                                    **({"source_dry_flags": dry_name} if dry_name else {}),
                                    **({"source_layer": layer_note} if layer_note else {})})


def _face_centres(mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    """Mean of each face's nodes (CRS units): where a face value is reported in QC messages."""
    ok = mesh.faces >= 0
    idx = np.where(ok, mesh.faces, 0)
    n = ok.sum(axis=1)
    return ((mesh.node_x[idx] * ok).sum(axis=1) / n, (mesh.node_y[idx] * ok).sum(axis=1) / n)
