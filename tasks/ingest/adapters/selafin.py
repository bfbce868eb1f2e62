"""Telemac results in Selafin (Serafin) format, read with ``xarray-selafin`` and handed to the
UGRID reader as the mesh they are.

A Selafin file is a sequence of big-endian Fortran records (a 4-byte record length, 80 for
the title record, before and after each record), not netCDF: it is recognised by that first
record (:func:`is_selafin`). ``xarray-selafin`` (the oceanmodeling project's xarray backend,
on ``python-serafin``) reads nodes, the 1-based IKLE connectivity, times (from the header's
start date, UTC) and the variables; :func:`selafin_as_ugrid` rebuilds a UGRID Dataset of the
same mesh so that regridding, screening and CRS handling are the UGRID reader's own. Selafin
carries no CRS: ``forecast.crs`` names it. Velocities are Telemac's ``U``/``V`` (VELOCITY U/V,
M/S); where a water depth ``H`` is written, nodes with H <= ``DRY_DEPTH_M`` are dry (NaN),
as Telemac writes zero velocity there.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
import xarray as xr

from tasks.ingest.errors import ForecastError

DRY_DEPTH_M = 0.001
_VELOCITY = (("U", "V"), ("VELOCITY U", "VELOCITY V"))


def is_selafin(path: str | os.PathLike) -> bool:
    """Whether ``path`` starts with a Selafin title record (length 80, big- or little-endian)."""
    try:
        with open(path, "rb") as f:
            head = f.read(88)
    except OSError:
        return False
    if len(head) < 88:
        return False
    for order in (">", "<"):
        (n,) = struct.unpack(order + "i", head[:4])
        (m,) = struct.unpack(order + "i", head[84:88])
        if n == 80 and m == 80:
            return True
    return False


def selafin_as_ugrid(path: str | os.PathLike, *, source: str | None = None) -> xr.Dataset:
    """The Selafin file at ``path`` as an in-memory UGRID Dataset: ``mesh2d`` topology, node
    coordinates ``mesh2d_node_x/y`` (file units, metres of the configured CRS), 0-based
    ``mesh2d_face_nodes``, and ``U``/``V`` (time, node) with their units. ForecastError naming
    ``source`` (its URL, else the path) if it cannot be read or has no velocity."""
    import xarray_selafin.xarray_backend  # noqa: F401  only for Selafin files: registers engine "selafin" and an accessor

    where = source or str(path)
    try:
        with xr.open_dataset(Path(path), engine="selafin", lazy_loading=False) as slf:
            slf = slf.load()
    except Exception as exc:  # noqa: BLE001 - the reader raises whatever a bad record gives
        raise ForecastError(f"forecast {where}: a Selafin file that cannot be read: {exc}") from None
    names = {k: v for k, v in slf.attrs.get("variables", {}).items()}
    pick = None
    for ids in _VELOCITY:
        found = [k for k in slf.data_vars if k in ids or names.get(k, ("",))[0].strip().upper() in ids]
        if len(found) == 2:
            pick = sorted(found, key=lambda k: (k not in ("U", "VELOCITY U"), names.get(k, (k,))[0]))
            break
    if pick is None:
        raise ForecastError(f"forecast {where}: Selafin file without VELOCITY U/V "
                            f"(has {sorted(map(str, slf.data_vars))})")
    if "plan" in slf.dims:
        raise ForecastError(f"forecast {where}: a 3-D Selafin file (Telemac-3D planes); export the "
                            "depth-averaged or surface 2-D result")
    uname, vname = pick
    u = slf[uname].values.astype(np.float64)
    v = slf[vname].values.astype(np.float64)
    if "H" in slf.data_vars:
        dry = slf["H"].values <= DRY_DEPTH_M
        u[dry] = np.nan
        v[dry] = np.nan
    ikle = np.asarray(slf.attrs["ikle2"], dtype=np.int64)
    units = {n: names.get(n, (n, None))[1] for n in pick}
    times = np.asarray(slf["time"].values).astype("datetime64[ns]")
    ds = xr.Dataset(
        {"mesh2d": ((), 0, {"cf_role": "mesh_topology", "topology_dimension": 2,
                            "node_coordinates": "mesh2d_node_x mesh2d_node_y",
                            "face_node_connectivity": "mesh2d_face_nodes"}),
         "mesh2d_face_nodes": (("nMesh2d_face", "nMax_face_nodes"), ikle,
                               {"cf_role": "face_node_connectivity", "start_index": 1}),
         "U": (("time", "nMesh2d_node"), u, {"mesh": "mesh2d", "location": "node",
                                             **({"units": units[uname]} if units[uname] else {})}),
         "V": (("time", "nMesh2d_node"), v, {"mesh": "mesh2d", "location": "node",
                                             **({"units": units[vname]} if units[vname] else {})})},
        coords={"mesh2d_node_x": ("nMesh2d_node", slf["x"].values.astype(np.float64)),
                "mesh2d_node_y": ("nMesh2d_node", slf["y"].values.astype(np.float64)),
                "time": ("time", times)},
        attrs={"title": str(slf.attrs.get("title", "")), "source_file_format": "selafin"})
    return ds
