"""The analysis as a forecast file, and how the next daily run applies the latest correction.

An analysis file is a CF-gridded forecast exactly as ``tasks.ingest.synthetic.write_forecast``
writes one (dims (time, y, x), y descending, u/v float32 m s-1, NaN on land, a ``crs``
variable), so ingest reads it like any model output (``--forecast-url file://analysis.nc``
re-runs that day on the analysis). It also carries what the next day needs to correct *its*
forecast: ``correction_chi`` (the velocity streamfunction per unit flow scale, m²/s, on cell
corners ``(y_corner, x_corner)``, y ascending), ``reference_u``/``reference_v`` (the pattern the
flow scale s(t) is measured against) and ``correction_scale`` (s at each step). None of those
has a CF velocity standard name, so readers do not mistake them for the flow.

:func:`apply_corrections` is what ``obtain_forecast`` calls when the region config says
``forecast: {assimilate: true}`` or ``driftnav daily --assimilate``: the latest ``analysis``
asset of the region from an earlier day corrects today's forecast on the same model grid
(``analysis.corrected``), written next to the forecast cache; the returned dict says which
correction was applied (or why none was).

Units: metres, m/s, m²/s, seconds since 1970 UTC.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
from pathlib import Path

import numpy as np
import xarray as xr

from catalog import Catalog
from catalog.atomic import atomic_output
from catalog.ncio import NETCDF_LOCK
from tasks.assimilate import gate
from tasks.assimilate.analysis import corrected
from tasks.grid import Grid
from tasks.ingest import adapters
from tasks.ingest.region import region_grid
from tasks.ingest.sources import sha256_file
from tasks.ingest.synthetic import model_grid

CORRECTION_VERSION = "1"


def write_cf_grid(path, grid: Grid, times_s: np.ndarray, u: np.ndarray, v: np.ndarray, *, attrs: dict,
                  extra: dict | None = None) -> Path:
    """u/v (time, iy, ix) y up, m/s, NaN on land -> a cf_grid forecast file (atomic). ``extra``:
    name -> (dims, array, attrs) written alongside (corner dims ``y_corner``/``x_corner``)."""
    ny, nx = grid.shape
    time = xr.DataArray(np.asarray(times_s, dtype=np.int64), dims="time", attrs={
        "standard_name": "time", "long_name": "time", "axis": "T",
        "units": "seconds since 1970-01-01T00:00:00Z", "calendar": "standard"})
    common = {"units": "m s-1", "grid_mapping": "crs"}
    x = xr.DataArray(grid.x, dims="x", attrs={"standard_name": "projection_x_coordinate", "units": "m", "axis": "X"})
    y = xr.DataArray(grid.y[::-1], dims="y", attrs={"standard_name": "projection_y_coordinate", "units": "m", "axis": "Y"})
    data = {"u": (("time", "y", "x"), grid.to_raster(np.asarray(u)).astype(np.float32),
                  {**common, "standard_name": "eastward_sea_water_velocity", "long_name": "depth-averaged eastward velocity"}),
            "v": (("time", "y", "x"), grid.to_raster(np.asarray(v)).astype(np.float32),
                  {**common, "standard_name": "northward_sea_water_velocity", "long_name": "depth-averaged northward velocity"}),
            "crs": grid.crs_variable()}
    coords = {"time": time, "y": y, "x": x}
    for name, (dims, arr, a) in (extra or {}).items():
        data[name] = (dims, np.asarray(arr), a)
    if extra and any("y_corner" in d for d, _, _ in extra.values()):
        coords["y_corner"] = ("y_corner", grid.y0 + grid.dy * np.arange(ny + 1), {"units": "m", "long_name": "corner y (ascending)"})
        coords["x_corner"] = ("x_corner", grid.x0 + grid.dx * np.arange(nx + 1), {"units": "m", "long_name": "corner x"})
    ds = xr.Dataset(data, coords=coords, attrs={"Conventions": "CF-1.8", **attrs})
    enc = {name: {"_FillValue": np.float32(np.nan), "zlib": True, "complevel": 4} for name in ("u", "v")}
    enc["time"] = {"dtype": "int64", "_FillValue": None}
    for c in ("x", "y", "y_corner", "x_corner"):
        if c in ds.variables:
            enc[c] = {"_FillValue": None}
    for name in (extra or {}):
        enc[name] = {"zlib": True, "complevel": 4, "_FillValue": None}
    path = Path(path)
    with atomic_output(path, ".nc.part") as tmp, NETCDF_LOCK:
        ds.to_netcdf(tmp, engine="netcdf4", format="NETCDF4", encoding=enc)
    return path


def model_grid_of(region) -> Grid:
    """The grid analyses live on: the synthetic model's grid (the forecast's own), else the
    region grid at its resolution."""
    if region.synthetic is not None:
        return model_grid(region)
    return region_grid(region, region.resolution_m)


def read_forecast_arrays(path, region, grid: Grid | None = None):
    """(grid, times datetime64[ns], u, v) of a forecast file on the model grid (y up, NaN on
    land), through the same adapters ingest uses."""
    grid = grid or model_grid_of(region)
    ds = adapters.open_forecast(path, grid=grid, format=region.forecast.format)
    u = np.asarray(ds["u"].transpose("time", "y", "x").values, dtype=np.float64)
    v = np.asarray(ds["v"].transpose("time", "y", "x").values, dtype=np.float64)
    return grid, ds["time"].values.astype("datetime64[ns]"), u, v


def write_analysis(path, an, u_b, v_b, grid: Grid, *, region_id: str, date: str, attrs: dict | None = None) -> Path:
    """The analysis of day ``date``: forecast + correction at every forecast step, plus the
    correction itself (see the module docstring)."""
    u, v, s = corrected(u_b, v_b, an.chi, an.ref_u, an.ref_v, grid, times=an.times, time_shift_s=an.time_shift_s)
    times_s = an.times.astype("datetime64[s]").astype(np.int64)
    meta = {"title": f"driftnav analysis (forecast + passive-drifter correction), {region_id} {date}",
            "source": "driftnav tasks.assimilate (3D-Var on a velocity streamfunction)",
            "region_id": region_id, "forecast_date": str(date), "analysis_date": str(date),
            "correction_version": CORRECTION_VERSION,
            "assimilation": json.dumps(an.info, sort_keys=True, default=str), **(attrs or {})}
    extra = {
        "correction_chi": (("y_corner", "x_corner"), an.chi.astype(np.float64),
                           {"units": "m2 s-1", "long_name": "velocity streamfunction of the correction per unit flow scale"}),
        "reference_u": (("y", "x"), grid.to_raster(np.where(np.isfinite(an.ref_u), an.ref_u, 0.0)),
                        {"units": "m s-1", "long_name": "reference flow pattern (x) for the flow scale"}),
        "reference_v": (("y", "x"), grid.to_raster(np.where(np.isfinite(an.ref_v), an.ref_v, 0.0)),
                        {"units": "m s-1", "long_name": "reference flow pattern (y) for the flow scale"}),
        "correction_scale": (("time",), s, {"units": "1", "long_name": "flow scale s(t) applied to the correction"}),
    }
    return write_cf_grid(path, grid, times_s, u, v, attrs=meta, extra=extra)


def read_correction(path) -> dict:
    """chi (corners, y up), reference_u/v (``[iy, ix]`` y up), attrs of an analysis file."""
    with NETCDF_LOCK, xr.open_dataset(path, engine="netcdf4") as ds:
        if "correction_chi" not in ds:
            raise ValueError(f"{path}: not a driftnav analysis (no correction_chi variable)")
        chi = ds["correction_chi"].values.astype(np.float64)
        ru = ds["reference_u"].values[::-1].astype(np.float64)
        rv = ds["reference_v"].values[::-1].astype(np.float64)
        attrs = dict(ds.attrs)
    return {"chi": chi, "ref_u": ru, "ref_v": rv, "attrs": attrs}


def day_gate(n_obs: int, analysis_path=None) -> dict:
    """Whether a day's analysis corrects the next day's forecast: ``{"applied": bool, "reason":
    one line}``. An analysis without observations is the forecast again and is never applied;
    otherwise the scored quality gate decides on the analysis's held-out drifters
    (:func:`tasks.assimilate.gate.decide`)."""
    n = int(n_obs or 0)
    if n <= 0:
        return {"applied": False, "reason": "not applied: the analysis assimilated no observations"}
    if analysis_path is None:
        return {"applied": True, "reason": f"applied: {n} observations assimilated"}
    d = gate.decide(analysis_path)
    return {"applied": bool(d.applied), "reason": d.reason}


def latest_analysis(catalog_root, region_id: str, before_date: str, tz: str = "UTC"):
    """The catalog row of the newest ``analysis`` of ``region_id`` from a day before
    ``before_date`` (local operational day) with observations (:func:`day_gate`; the scored gate
    is applied to it in :func:`apply_corrections`), or None."""
    cat = Catalog(catalog_root)
    try:
        rows = cat.search(kind="analysis", region=region_id)
    except Exception as exc:  # a catalog that does not exist yet has no analyses
        if "does not exist" in str(exc) or "no catalog" in str(exc).lower():
            return None
        raise
    if rows is None or len(rows) == 0:
        return None
    props = rows["properties"].map(lambda p: p if isinstance(p, dict) else json.loads(p) if isinstance(p, str) and p else {})
    day = props.map(lambda p: p.get("analysis_date"))
    passes = props.map(lambda p: day_gate(p.get("n_obs", 0))["applied"])
    rows = rows.assign(_day=day)
    rows = rows[rows["_day"].notna() & (rows["_day"] < str(before_date)) & passes]
    if rows.empty:
        return None
    return rows.sort_values(["_day", "created"]).iloc[-1]


def apply_corrections(forecast_path, *, region, date: str, catalog_root, out_dir) -> dict:
    """Today's forecast + the latest earlier analysis's correction -> a corrected forecast file.

    Returns ``{"path", "sha256", "applied": [{"analysis_id", "analysis_date", "n_obs", ...}]}``
    or, with nothing to apply, the forecast unchanged and ``applied: []`` with a ``note``."""
    row = latest_analysis(catalog_root, region.region_id, date)
    if row is None:
        return {"path": str(forecast_path), "sha256": sha256_file(forecast_path), "applied": [],
                "note": f"assimilate: no applicable analysis of region {region.region_id!r} before {date} in "
                        "the catalog; forecast used as it is"}
    cat = Catalog(catalog_root)
    an_path = _asset_path(cat, row)
    decision = gate.decide(an_path)
    if not decision.applied:
        return {"path": str(forecast_path), "sha256": sha256_file(forecast_path), "applied": [],
                "note": f"assimilate: analysis {row['id']} (day {row['_day']}) {decision.reason}; forecast used as it is"}
    corr = read_correction(an_path)
    info = json.loads(corr["attrs"].get("assimilation", "{}"))
    grid, times, u_b, v_b = read_forecast_arrays(forecast_path, region)
    u, v, s = corrected(u_b, v_b, corr["chi"], corr["ref_u"], corr["ref_v"], grid, times=times,
                        time_shift_s=float(info.get("time_shift_s", 0.0)))
    key = hashlib.sha256(f"{sha256_file(forecast_path)}|{row['sha256']}|{CORRECTION_VERSION}".encode()).hexdigest()[:16]
    out = Path(out_dir) / f"forecast_{region.region_id}_{date}_corrected_{key}.nc"
    applied = {"analysis_id": str(row["id"]), "analysis_date": str(row["_day"]), "n_obs": int(info.get("n_obs_used", 0)),
               "bank_values_background": info.get("bank_values_background"),
               "bank_values_analysis": info.get("bank_values_analysis"),
               "scale_range": [float(np.min(s)), float(np.max(s))]}
    if not out.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
        times_s = times.astype("datetime64[s]").astype(np.int64)
        write_cf_grid(out, grid, times_s, u, v, attrs={
            "title": f"forecast {region.region_id} {date} corrected by analysis {row['id']}",
            "source": "driftnav tasks.assimilate.feedback", "region_id": region.region_id, "forecast_date": str(date),
            "corrections": json.dumps([applied], sort_keys=True)})
    return {"path": str(out), "sha256": sha256_file(out), "applied": [applied],
            "note": f"assimilate: corrected by {row['id']} (day {row['_day']}, {applied['n_obs']} observations)"}


def _asset_path(cat, row) -> Path:
    """A local path of an asset's bytes (a local store's object, else a verified temp copy)."""
    uri = str(row["uri"])
    if cat.store.is_local:
        return Path(cat.store.location(uri))

    tmp = Path(tempfile.mkdtemp(prefix="driftnav-analysis-")) / "analysis.nc"
    tmp.write_bytes(cat.store.read_verified(uri, str(row["sha256"]), what=str(row["id"])))
    return tmp


def corrected_forecast(forecast: dict, *, region, date: str, catalog_root, cache_dir) -> dict:
    """``obtain_forecast``'s result with the latest correction applied (``assimilate``): the
    path/sha256 of the corrected file, ``source`` naming the analysis, ``corrections`` (what
    was applied) and ``assimilation`` (one line for the summary); unchanged, with the reason,
    when there is nothing to apply. ``catalog_root``: the catalog to look in (the caller's
    workspace resolves it; this module reads no environment)."""
    if not catalog_root:
        raise ValueError("assimilate: no catalog to find an analysis in (the flow passes its workspace's catalog)")
    out = apply_corrections(forecast["path"], region=region, date=date, catalog_root=catalog_root,
                            out_dir=Path(cache_dir) / "corrected")
    res = {**forecast, "corrections": out["applied"], "assimilation": out["note"]}
    if out["applied"]:
        res.update(path=out["path"], sha256=out["sha256"], uncorrected=forecast,
                   source=f"{forecast['source']} + correction {out['applied'][0]['analysis_id']}")
    return res
