"""The solver's inputs for one region, day and grid: masks and flow per tide phase.

One ``xarray.Dataset`` on the solve grid (``y``/``x`` cell centres in metres, y ascending, so
arrays are ``[iy, ix]`` with y up): every layer as ``mask_<layer>``, ``water``, per path variant
``t_shore_<v>``/``t_center_<v>``/``avoid_<v>`` (uint8), and ``u``/``v`` (m/s, float64) on
(``phase``, ``y``, ``x``) with the phase times and validity windows (UTC) as coordinates.
The flow is read through ``tasks.ingest.adapters`` (the same path as real model output),
validated, interpolated linearly in time to each phase's representative time, and set to 0
outside the water. Same inputs -> same bytes on disk.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import xarray as xr

from catalog.atomic import atomic_output
from catalog.hashing import sha256_file
from catalog.ncio import NETCDF_LOCK
from tasks.grid import Grid
from tasks.ingest import adapters, qc
from tasks.ingest.deviation import window_deviation
from tasks.ingest.expressions import variant_masks
from tasks.ingest.rasterize import rasterize_layers
from tasks.ingest.region import region_grid
from tasks.ingest.tides import PhaseSet, day_window, forecast_phases, region_phases

TIME_UNITS = "seconds since 1970-01-01"  # CF: UTC when no offset is given


def _utc64(t) -> np.datetime64:
    return np.datetime64(t.replace(tzinfo=None), "ns")


def interpolate_in_time(times: np.ndarray, field: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``field`` (time, ...) given at ``times`` (datetime64, increasing)
    to ``at`` (datetime64); ValueError outside the range. An exact time hit returns that step
    bit-for-bit (no NaN pollution from the unused neighbour)."""
    t = times.astype("datetime64[ns]").astype(np.int64)
    q = np.asarray(at).astype("datetime64[ns]").astype(np.int64)
    if t.size == 0 or np.any(np.diff(t) <= 0):
        raise ValueError("forecast times must be non-empty and strictly increasing")
    out = np.empty((q.size,) + field.shape[1:], dtype=np.float64)
    for k, tq in enumerate(q):
        if not t[0] <= tq <= t[-1]:
            raise ValueError(f"phase time {np.datetime64(int(tq), 'ns')} outside the forecast times "
                             f"{times[0]} .. {times[-1]}")
        j = int(np.searchsorted(t, tq, side="right")) - 1
        if t[j] == tq:
            out[k] = field[j]
        else:
            a = (tq - t[j]) / (t[j + 1] - t[j])
            out[k] = (1.0 - a) * field[j] + a * field[j + 1]
    return out


def build_inputs(region, forecast_path, date, *, resolution: float | None = None,
                 n_phases: int | None = None, allow_partial: bool | None = None,
                 forecast_sha256: str | None = None, forecast_source: str | None = None) -> xr.Dataset:
    """Masks and per-phase flow of ``region`` for local day ``date`` (YYYY-MM-DD, region time
    zone) on the region grid at ``resolution`` metres (default: the config's). ``n_phases``
    overrides the config's tide phases with that many equal windows. The forecast is read with
    the config's ``forecast.crs/units/variables`` fallbacks and screened
    (``tasks.ingest.qc``); only the steps the phases use are checked. A forecast that covers
    part of the day is refused, naming the uncovered windows, unless ``allow_partial`` (default
    the config's ``forecast.allow_partial_day``): then the clock phases it covers are built and
    the others listed in the report (``forecast_repair`` attr, key ``uncovered``).
    ``forecast_sha256``: the file's digest when the caller has it (not hashed again);
    ``forecast_source``: its URL, named in error messages instead of the cached path."""
    forecast_path = Path(forecast_path)
    grid = region_grid(region, resolution)
    layers = rasterize_layers(region, grid)
    water = layers[region.water_layer]
    start, end = day_window(date, region.timezone)

    forecast_sha256 = forecast_sha256 or sha256_file(forecast_path)
    fc = adapters.open_forecast(forecast_path, grid=grid, sha256=forecast_sha256,
                                source=forecast_source, **qc.open_options(region.forecast))
    fc = qc.standardize(fc, water_shape=water.shape)
    partial_ok = region.forecast.allow_partial_day if allow_partial is None else bool(allow_partial)
    ftimes = fc["time"].values.astype("datetime64[ns]")
    covered, uncovered = None, []
    if ftimes.size and qc.covers_window(ftimes, start, end):
        # the phases' windows tile the day and δ reads every step inside them
        needed = qc.times_needed_window(ftimes, start, end)
    else:  # part of the day: the configured clock phases it covers (the tide rule needs the day)
        covered, uncovered = qc.covered_phases(region_phases(region, date, n_phases), ftimes,
                                               allow_partial=partial_ok,
                                               source=f"forecast {forecast_source or forecast_path}",
                                               tz=region.timezone)
        needed = qc.times_needed(covered, ftimes)
    fc, report = qc.validate_forecast(fc, water=water, times_needed=needed,
                                      **qc.validate_options(region.forecast))
    report["uncovered"] = uncovered
    u_src = np.asarray(fc["u"].transpose("time", "y", "x").values, dtype=np.float64)
    v_src = np.asarray(fc["v"].transpose("time", "y", "x").values, dtype=np.float64)
    if u_src.shape[1:] != grid.shape or v_src.shape[1:] != grid.shape:
        raise ValueError(f"forecast on grid {u_src.shape[1:]} does not match the solve grid {grid.shape}")
    if "y" in fc.coords and not np.allclose(fc["y"].values, grid.y):
        raise ValueError("forecast y coordinates differ from the solve grid's (expected ascending cell centres)")
    if "x" in fc.coords and not np.allclose(fc["x"].values, grid.x):
        raise ValueError("forecast x coordinates differ from the solve grid's")
    times = fc["time"].values.astype("datetime64[ns]")
    # tide phases from the forecast's own along-channel signal, and each phase's window deviation δ
    if covered is None:
        pset = forecast_phases(region, date, grid=grid, water=water, n_phases=n_phases,
                               times_s=times.astype("datetime64[ns]").astype(np.int64) / 1e9, u=u_src, v=v_src)
    else:
        rule = "times" if n_phases is None and region.tide_phases.count is None else "clock"
        pset = _partial_phase_set(covered, uncovered, times, u_src, v_src, water, rule,
                                  forced=n_phases is not None)
    phases = pset.phases
    at = np.array([_utc64(p.time) for p in phases])
    u = interpolate_in_time(times, u_src, at)
    v = interpolate_in_time(times, v_src, at)
    if np.any(~np.isfinite(u[:, water])) or np.any(~np.isfinite(v[:, water])):
        raise ValueError("forecast flow is not finite inside the water after validation")
    u[:, ~water] = 0.0
    v[:, ~water] = 0.0

    coords = grid.coords()
    coords.update({
        "phase": ("phase", np.array([p.name for p in phases], dtype=object), {"long_name": "tide phase"}),
        "phase_time": ("phase", at, {"long_name": "representative time of the phase's flow field (UTC)"}),
        "valid_from": ("phase", np.array([_utc64(p.valid_from) for p in phases]), {"long_name": "start of validity (UTC)"}),
        "valid_to": ("phase", np.array([_utc64(p.valid_to) for p in phases]), {"long_name": "end of validity, exclusive (UTC)"}),
    })
    mask_attrs = lambda desc: {"long_name": desc, "flag_values": np.array([0, 1], dtype=np.uint8),  # noqa: E731
                               "flag_meanings": "outside inside", "grid_mapping": "crs"}
    data = {}
    for name, m in layers.items():
        data[f"mask_{name}"] = (("y", "x"), m.astype(np.uint8), mask_attrs(f"layer {name} rasterised"))
    data["water"] = (("y", "x"), water.astype(np.uint8), mask_attrs(f"water (layer {region.water_layer})"))
    for vname, variant in region.path_variants.items():
        t_shore, t_center, avoid = variant_masks(variant, layers)
        data[f"t_shore_{vname}"] = (("y", "x"), t_shore.astype(np.uint8), mask_attrs(f"T_shore = {variant.t_shore}"))
        data[f"t_center_{vname}"] = (("y", "x"), t_center.astype(np.uint8), mask_attrs(f"T_center = {variant.t_center}"))
        data[f"avoid_{vname}"] = (("y", "x"), avoid.astype(np.uint8), mask_attrs(f"avoid = {variant.avoid}"))
    flow = {"units": "m s-1", "grid_mapping": "crs"}
    data["u"] = (("phase", "y", "x"), u, {**flow, "standard_name": "eastward_sea_water_velocity"})
    data["v"] = (("phase", "y", "x"), v, {**flow, "standard_name": "northward_sea_water_velocity"})
    data.update(phase_deviation_vars(pset))
    data["crs"] = grid.crs_variable()
    attrs = {
        "Conventions": "CF-1.8",
        "title": f"driftnav solver inputs, {region.name}",
        "region_id": region.region_id,
        "region_name": region.name,
        "date": str(date),
        "timezone": region.timezone,
        **grid.to_attrs(),
        "forecast_sha256": forecast_sha256,
        "forecast_format": str(fc.attrs.get("source_format", region.forecast.format)),
        "forecast_repair": json.dumps(report, sort_keys=True, default=str),
        "tide_phases": json.dumps([p.to_dict() for p in phases]),
        **phase_rule_attrs(pset),
        "path_variants": json.dumps({k: {"t_shore": p.t_shore, "t_center": p.t_center, "avoid": p.avoid}
                                     for k, p in region.path_variants.items()}, sort_keys=True),
        "layers": json.dumps(list(region.layer_names)),
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


def variant_masks_at(region, cell_m: float) -> dict[str, np.ndarray]:
    """``water`` and every path variant's ``t_shore_<v>``, ``t_center_<v>``, ``avoid_<v>`` (bool
    ``[iy, ix]``) of ``region`` rasterised at ``cell_m`` metres: what the path-width advice is
    checked on (tasks/ingest/path_width.py) before it suggests that resolution."""
    grid = region_grid(region, cell_m)
    layers = rasterize_layers(region, grid)
    out = {"water": layers[region.water_layer]}
    for vname, variant in region.path_variants.items():
        out[f"t_shore_{vname}"], out[f"t_center_{vname}"], out[f"avoid_{vname}"] = variant_masks(variant, layers)
    return out


def _partial_phase_set(covered, uncovered, times, u, v, water, rule: str, *, forced: bool = False) -> PhaseSet:
    """The covered clock (or explicit-time) phases of a partial forecast with their δ, and a
    note naming the rest."""
    t_s = times.astype("datetime64[ns]").astype(np.int64) / 1e9
    devs = [window_deviation(t_s, u, v, water, p.time.timestamp(),
                             [(a.timestamp(), b.timestamp()) for a, b in p.windows]) for p in covered]
    note = (f"partial forecast: built the {rule} phases it covers; uncovered: "
            + ", ".join(x["phase"] for x in uncovered))
    return PhaseSet(covered, devs, rule, note, None, {}, forced=forced)


def phase_deviation_vars(pset) -> dict:
    """δ per phase (tasks.ingest.deviation): the field on (phase, y, x) and its water-wide max
    and p95 on (phase,), m/s; plus the along-channel signal the tide rule used (+ = flood)."""
    out = {
        "delta": (("phase", "y", "x"), np.stack([d.field for d in pset.deviations]), {
            "long_name": "max over the phase's windows of |w(t) - w(t_phase)|", "units": "m s-1",
            "grid_mapping": "crs"}),
        "delta_max": (("phase",), np.array([d.max_m_s for d in pset.deviations]),
                      {"long_name": "water-wide max of delta", "units": "m s-1"}),
        "delta_p95": (("phase",), np.array([d.p95_m_s for d in pset.deviations]),
                      {"long_name": "water-wide 95th percentile of delta", "units": "m s-1"}),
    }
    if pset.signal is not None:
        sig = pset.signal
        out["tide_signal"] = (("signal_time",), np.asarray(sig.flow, dtype=np.float64), {
            "long_name": f"along-channel flow at section {sig.name} (+ = flood, bearing {sig.flood_bearing_deg:.1f} deg)",
            "units": "m s-1"})
        out["signal_time"] = (("signal_time",), (np.round(sig.times_s).astype(np.int64) * 1_000_000_000).astype("datetime64[ns]"),
                              {"long_name": "forecast step times of tide_signal (UTC)"})
    return out


def phase_rule_attrs(pset) -> dict:
    """Which rule made the phases, and the note the summary shows (fallback, subdivision)."""
    attrs = {"phase_rule": pset.rule, "phase_note": pset.note}
    if getattr(pset, "forced", False):
        attrs["phases_forced"] = 1       # --phases N: the solve uses the paper's fixed bounds
    if pset.signal is not None:
        sig = pset.signal
        attrs["tide_section"] = json.dumps({"name": sig.name, "at": list(sig.at), "cells": sig.cells,
                                            "flood_bearing_deg": round(sig.flood_bearing_deg, 3)})
    return attrs


# zlib level of the fields and masks, the float fields without the byte shuffle. Why: the fields
# are ~90 % exact zeros (land) at the junction, and at level 1 without shuffle a field writes in
# ~0.35 s and reads in ~0.11 s against 0.6 / 0.26 s at level 4 with shuffle (2 m junction, 11.9 MB
# a field, busy machine), 16 % larger; each policy job reads its phase's u and v and its masks
# (docs/benchmarks.md, "jday2"). The same values either way.
FIELD_COMPLEVEL = 1

PHASE_CHUNK_CELLS = 1 << 21  # at most this many cells a chunk of a per-phase field (16 MB in float64)


def phase_chunks(shape) -> tuple[int, ...]:
    """HDF5 chunk shape of a ``(phase, y, x)`` field: one phase a chunk, whole rows up to
    PHASE_CHUNK_CELLS cells. Why: a policy job reads one phase; netCDF's default chunks held 4
    phases, so each job decompressed 4 times the flow it read (junction 2 m: 0.94 s for u and v
    of one phase, ~0.25 s with one-phase chunks; docs/benchmarks.md, "jday")."""
    rows = max(1, min(shape[1], PHASE_CHUNK_CELLS // max(shape[2], 1)))
    return (1, rows, shape[2])


def write_inputs(ds: xr.Dataset, path) -> Path:
    """Write ``ds`` as CF netCDF-4, atomically (temp file in the same folder, then rename);
    times as int64 seconds since 1970 UTC; ``(phase, y, x)`` fields chunked one phase a chunk
    (:func:`phase_chunks`), zlib level :data:`FIELD_COMPLEVEL`. Deterministic: no wall-clock time in the file."""
    path = Path(path)
    enc = {}
    for name, var in ds.variables.items():
        if np.issubdtype(var.dtype, np.datetime64):
            ns = var.values.astype("datetime64[ns]").astype(np.int64)
            # whole seconds as seconds; otherwise (e.g. 24 h / 7 windows) exact microseconds
            units = TIME_UNITS if np.all(ns % 1_000_000_000 == 0) else TIME_UNITS.replace("seconds", "microseconds")
            enc[name] = {"units": units, "calendar": "standard", "dtype": "int64", "_FillValue": None}
        elif var.dtype.kind == "f":
            enc[name] = ({"zlib": True, "complevel": FIELD_COMPLEVEL, "shuffle": False, "_FillValue": None}
                         if var.ndim else {"_FillValue": None})
            if var.dims[:1] == ("phase",) and var.ndim == 3 and var.size:
                enc[name]["chunksizes"] = phase_chunks(var.shape)
        elif var.dtype.kind in "ui" and var.ndim >= 2:
            enc[name] = {"zlib": True, "complevel": FIELD_COMPLEVEL}
    with atomic_output(path, ".nc.part") as tmp, NETCDF_LOCK:
        ds.to_netcdf(tmp, engine="netcdf4", format="NETCDF4", encoding=enc)
    return path


def read_inputs(path) -> xr.Dataset:
    """Read an inputs file fully into memory (the file is closed on return); ValueError if it
    is not one (no grid description)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"inputs file {str(path)!r} does not exist")
    with NETCDF_LOCK, xr.open_dataset(path, engine="netcdf4") as ds:
        ds = ds.load()
    Grid.from_attrs(ds.attrs)
    return ds
