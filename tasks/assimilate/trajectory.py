"""CF trajectory export of a fixes table: a contiguous ragged array, ``featureType = "trajectory"``.

CF-1.8 §H.4.3: all fixes on one ``obs`` dimension, ordered by trajectory; ``rowSize(traj)``
(``sample_dimension = "obs"``) says how many belong to each trajectory; one trajectory per
continuous fix series (drifter, boot id), ``trajectory`` holds "drifter/boot" with ``cf_role =
trajectory_id``. Written with xarray by hand because clouddrift (whose ``RaggedArray`` writes
this layout) is not installed; the layout is small enough that a dependency is not worth it.

Variables per fix: time (UTC), lat/lon (degrees), x/y (metres, region CRS), mode, qc_flag
(QARTOD, with flag_values/flag_meanings), seq.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from catalog.atomic import atomic_output
from catalog.ncio import NETCDF_LOCK


def write_trajectories(fixes: pd.DataFrame, path, *, crs: str, attrs: dict | None = None) -> Path:
    """Write ``fixes`` (rows grouped by drifter, boot in seq order) as a CF contiguous ragged
    array trajectory file at ``path`` (atomic); returns the path."""
    import xarray as xr

    f = fixes.reset_index(drop=True)
    key = (f["drifter"].astype(str) + "/" + f["boot_id"].astype(str)).to_numpy()
    if len(key):
        change = np.concatenate([[True], key[1:] != key[:-1]])
        starts = np.flatnonzero(change)
        if len(np.unique(key)) != len(starts):
            raise ValueError("write_trajectories: rows must be grouped by (drifter, boot_id)")
        sizes = np.diff(np.concatenate([starts, [len(key)]]))
        names = key[starts]
    else:
        sizes, names = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=object)
    t = f["time"].dt.tz_convert("UTC").dt.tz_localize(None).to_numpy().astype("datetime64[us]").astype(np.int64)
    ds = xr.Dataset(
        {
            "trajectory": (("traj",), names.astype(str), {"cf_role": "trajectory_id", "long_name": "drifter/boot id"}),
            "rowSize": (("traj",), sizes.astype(np.int32), {"sample_dimension": "obs", "long_name": "fixes in each trajectory"}),
            "time": (("obs",), t, {"standard_name": "time", "units": "microseconds since 1970-01-01T00:00:00Z",
                                   "calendar": "standard"}),
            "lat": (("obs",), f["lat"].to_numpy(float), {"standard_name": "latitude", "units": "degrees_north"}),
            "lon": (("obs",), f["lon"].to_numpy(float), {"standard_name": "longitude", "units": "degrees_east"}),
            "x": (("obs",), f["x"].to_numpy(float), {"standard_name": "projection_x_coordinate", "units": "m"}),
            "y": (("obs",), f["y"].to_numpy(float), {"standard_name": "projection_y_coordinate", "units": "m"}),
            "seq": (("obs",), f["seq"].to_numpy(np.int64), {"long_name": "fix sequence number within the boot"}),
            "mode": (("obs",), f["mode"].astype(str).to_numpy(), {"long_name": "controller mode (drift, actuate, failsafe)"}),
            "qc_flag": (("obs",), f["qc_flag"].to_numpy(np.uint8),
                        {"long_name": "QARTOD aggregate flag", "flag_values": np.array([1, 2, 3, 4, 9], dtype=np.uint8),
                         "flag_meanings": "pass not_evaluated suspect fail missing"}),
        },
        attrs={"Conventions": "CF-1.8", "featureType": "trajectory", "crs_xy": crs,
               "title": "driftnav drifter fixes", **(attrs or {})},
    )
    for c in ("lat", "lon", "x", "y"):
        ds[c].attrs["coordinates"] = "time lat lon"
    enc = {"time": {"dtype": "int64", "_FillValue": None}}
    for c in ("lat", "lon", "x", "y"):
        enc[c] = {"_FillValue": np.nan, "zlib": True}
    path = Path(path)
    with atomic_output(path, ".nc.part") as tmp, NETCDF_LOCK:
        ds.to_netcdf(tmp, engine="netcdf4", format="NETCDF4", encoding=enc)
    return path


def read_trajectories(path) -> pd.DataFrame:
    """The inverse: one row per fix with drifter, boot_id (from ``trajectory``), time (UTC)..."""
    import xarray as xr

    with NETCDF_LOCK, xr.open_dataset(path, engine="netcdf4", decode_times=False) as ds:
        ds = ds.load()
    names = np.repeat(ds["trajectory"].values.astype(str), ds["rowSize"].values.astype(np.int64))
    drifter = [n.split("/", 1)[0] for n in names]
    boot = [n.split("/", 1)[1] for n in names]
    return pd.DataFrame({"drifter": drifter, "boot_id": boot, "seq": ds["seq"].values,
                         "time": pd.to_datetime(ds["time"].values.astype(np.int64), unit="us", utc=True),
                         "x": ds["x"].values, "y": ds["y"].values, "lon": ds["lon"].values, "lat": ds["lat"].values,
                         "mode": ds["mode"].values.astype(str), "qc_flag": ds["qc_flag"].values})
