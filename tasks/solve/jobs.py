"""One policy solve as a self-contained job: an inputs file in, a policy file out.

The job is keyed by the *content* of what it reads (flow of its tide phase, the masks of its path
variant, the grid, the parameters, the solver version), so a rerun finds an existing policy and
solves nothing, and a rerun after a crash redoes only what is missing. Policy files are written
atomically by ``write_policy``; a file that exists is complete. Orchestrators (``flows/``) call
this with paths and small parameters, never with arrays.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from pathlib import Path

import numpy as np
import xarray as xr

from catalog.ncio import NETCDF_LOCK
from tasks.assimilate.windage import LeewaySettings
from tasks.grid import Grid
from tasks.solve import SOLVER_VERSION
from tasks.solve.checks import policy_facts
from tasks.solve.drift import DEFAULT_HORIZON_S, DRIFT_MAP_MIN_SPACING_M, DRIFT_MARGIN_M_S, expected_push
from tasks.solve.plot import plot_policy
from tasks.solve.policy import add_drift_time, build_policy, read_policy, write_policy
from tasks.solve.summary import policy_summary
from tasks.solve.window import window_bounds
from tasks.vocab import PolicyParams, TidePhase

log = logging.getLogger(__name__)


def tide_phase_of(inputs: xr.Dataset, phase: str) -> TidePhase:
    """The tide phase ``phase`` of an inputs file (its time, validity and windows, UTC ISO), as the
    policy solve stamps it; a phase the file does not hold is refused in one line."""
    if phase not in list(inputs["phase"].values):
        raise ValueError(f"tide phase {phase!r} is not in the inputs (have {list(inputs['phase'].values)})")
    sel = inputs.sel(phase=phase)
    iso = lambda v: np.datetime_as_string(np.datetime64(v.values, "us"), unit="us") + "+00:00"  # noqa: E731
    listed = {d["name"]: d for d in json.loads(inputs.attrs.get("tide_phases", "[]"))}
    windows = tuple(map(tuple, listed.get(phase, {}).get("windows", ())))
    return TidePhase(phase, iso(sel["phase_time"]), iso(sel["valid_from"]), iso(sel["valid_to"]), windows)


def phase_bounds(inputs: xr.Dataset, phase: str, params: PolicyParams):
    """The window bounds (tasks/solve/window.py) of ``phase``: from its δ in the inputs (none
    recorded: δ = 0, the fixed bounds), under ``params.window_bounds``."""
    sel = inputs.sel(phase=phase)
    dmax = float(sel["delta_max"].values) if "delta_max" in inputs else 0.0
    d95 = float(sel["delta_p95"].values) if "delta_p95" in inputs else 0.0
    return window_bounds(params, dmax, d95, phase_rule=str(inputs.attrs.get("phase_rule", "clock")),
                         phase_note=str(inputs.attrs.get("phase_note", "")), phase=phase,
                         forced=bool(int(inputs.attrs.get("phases_forced", 0))))


def _variant_masks(inputs: xr.Dataset, variant: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    names = [f"t_shore_{variant}", f"t_center_{variant}", f"avoid_{variant}"]
    missing = [n for n in names if n not in inputs]
    if missing:
        raise ValueError(f"path variant {variant!r} has no masks in the inputs (missing {missing})")
    return tuple(np.ascontiguousarray(inputs[n].values.astype(bool)) for n in names)  # type: ignore[return-value]


def read_phase_inputs(inputs_path: str | Path, phase: str, variant: str) -> xr.Dataset:
    """The slice of an inputs file one job needs: flow (m/s, ``[iy, ix]``) of ``phase``, its
    window, and the masks of ``variant`` — not every phase (at 2 m cells the whole file is
    ~0.2 GB, read once per job under the netCDF lock)."""
    names = ["u", "v", "phase_time", "valid_from", "valid_to",
             f"t_shore_{variant}", f"t_center_{variant}", f"avoid_{variant}"]
    with NETCDF_LOCK, xr.open_dataset(inputs_path, engine="netcdf4") as ds:
        Grid.from_attrs(ds.attrs)
        if phase not in list(ds["phase"].values):
            raise ValueError(f"tide phase {phase!r} is not in the inputs (have {list(ds['phase'].values)})")
        missing = [n for n in names[5:] if n not in ds]
        if missing:
            raise ValueError(f"path variant {variant!r} has no masks in the inputs (missing {missing})")
        names += [n for n in ("delta_max", "delta_p95") if n in ds]   # δ summary (older inputs: none)
        return ds[names].sel(phase=[phase]).load()


def phase_flow(inputs: xr.Dataset, phase: str, variant: str):
    """``(grid, u, v, t_shore, t_center, avoid)`` of one (tide phase, path variant) of an inputs
    Dataset (:func:`read_phase_inputs`): the flow in m/s (east, north) as C-contiguous float64 and
    the variant's bool masks, all ``[iy, ix]`` on ``grid`` — what a solve of the phase starts from."""
    grid = Grid.from_attrs(inputs.attrs)
    t_shore, t_center, avoid = _variant_masks(inputs, variant)
    sel = inputs.sel(phase=phase)
    u = np.ascontiguousarray(sel["u"].values, dtype=np.float64)
    v = np.ascontiguousarray(sel["v"].values, dtype=np.float64)
    return grid, u, v, t_shore, t_center, avoid


def drift_settings(push: tuple[float, float] | None, margin_m_s: float = DRIFT_MARGIN_M_S) -> dict | None:
    """The passive drift time map's settings as a job takes them (None: no map): the push (m/s
    east, north: leeway x the forecast wind), the margin (m/s) and the horizon (s)."""
    if push is None:
        return None
    return {"push_east_m_s": float(push[0]), "push_north_m_s": float(push[1]), "margin_m_s": float(margin_m_s),
            "horizon_s": DEFAULT_HORIZON_S}


def region_drift_settings(region, spacing_m: float | None = None) -> dict | None:
    """The drift map of a region's daily policies (:func:`drift_settings`): the push of leeway x
    the region config's ``policy.wind_forecast`` (calm when it names none; the leeway is the
    shore's, the assimilation's prior ``LeewaySettings().alpha0``) and the margin
    :data:`~tasks.solve.drift.DRIFT_MARGIN_M_S`. None (no map) on cells of ``spacing_m`` metres
    finer than :data:`~tasks.solve.drift.DRIFT_MAP_MIN_SPACING_M` (its cost there)."""
    if spacing_m is not None and spacing_m < DRIFT_MAP_MIN_SPACING_M:
        return None
    return drift_settings(expected_push(region.wind_forecast, LeewaySettings().alpha0))


def policy_cache_key(inputs: xr.Dataset, phase: str, variant: str, params: PolicyParams,
                     drift: dict | None = None) -> str:
    """SHA-256 over everything that determines the policy of (phase, variant): flow (m/s, [iy, ix])
    of that phase, the variant's masks, grid, parameters, tide-phase window, region, solver version,
    and the drift map's settings (:func:`drift_settings`) when it has one (a policy without one
    keeps the key it always had)."""
    h = hashlib.sha256()
    meta = {
        "solver_version": SOLVER_VERSION,
        "region_id": str(inputs.attrs.get("region_id", "")),
        "grid": Grid.from_attrs(inputs.attrs).to_attrs(),
        "params": params.to_dict(),
        "tide_phase": tide_phase_of(inputs, phase).to_dict(),
        "variant": variant,
        "bounds": phase_bounds(inputs, phase, params).to_dict(),
    }
    if drift is not None:
        meta["drift"] = drift
    h.update(json.dumps(meta, sort_keys=True).encode())
    sel = inputs.sel(phase=phase)
    for name in ("u", "v"):
        h.update(np.ascontiguousarray(sel[name].values, dtype=np.float64).tobytes())
    for m in _variant_masks(inputs, variant):
        h.update(np.packbits(m).tobytes())
    return h.hexdigest()


def cache_entry_problem(path: Path, key: str) -> str | None:
    """Why the cached policy at ``path`` cannot stand for content key ``key`` (unreadable,
    truncated, not a policy, or made for another key), or None when it is sound. Any failure
    to read counts: netCDF reports a damaged HDF5 file as RuntimeError, not OSError."""
    try:
        ds = read_policy(path)
        stored = json.loads(ds.attrs.get("provenance", "{}")).get("cache_key")
    except Exception as exc:  # noqa: BLE001 - whatever the reader raises, the entry is a miss
        first = (str(exc).splitlines() or [""])[0][:200]
        return f"{type(exc).__name__}: {first}" if first else type(exc).__name__
    if stored != key:
        return f"its cache key {str(stored)[:16]}... is not the inputs' {key[:16]}..."
    return None


def policy_path(out_dir: str | Path, region_id: str, variant: str, phase: str, key: str) -> Path:
    """Where the policy of this content key lives: the name says what it is, the key makes it unique."""
    return Path(out_dir) / f"policy_{region_id}_{variant}_{phase}_{key[:16]}.nc"


def solve_policy_job(
    inputs_path: str | Path,
    phase: str,
    variant: str,
    params: PolicyParams,
    out_dir: str | Path,
    *,
    parallel: bool = False,
    progress: bool = False,
    drift: dict | None = None,
    figure: bool = False,
) -> dict:
    """Solve V_shore, V_center and bearing for one (tide phase, path variant), or reuse the file.

    Returns a small dict (path, cache key, whether it was cached, solve seconds, drift-map
    seconds; for a policy solved here ``checks``, its :func:`tasks.solve.checks.policy_facts`
    for the run's warnings, and ``summary``, its :func:`tasks.solve.summary.policy_summary` for
    the report, both from the dataset in memory) — the only thing an orchestrator needs to hand
    on. ``parallel=False`` uses the
    serial ``nogil`` kernels, which is what several dask threads running solves at once need.
    ``drift`` (:func:`drift_settings`): add the passive drift time ``v_drift`` of the phase's
    forecast flow (:func:`tasks.solve.policy.add_drift_time`), the map the drifters' default
    automaton uses; computed here, in the job's own thread, beside the other jobs' solves.
    ``figure``: a policy solved here also gets its PNG beside the file (``.png``,
    :func:`tasks.solve.plot.plot_policy`), drawn from the dataset in memory rather than read
    back from the file (0.25-0.4 s a policy at 2 m); a cached one is left to the caller.
    """
    inputs = read_phase_inputs(inputs_path, phase, variant)
    key = policy_cache_key(inputs, phase, variant, params, drift)
    region_id = str(inputs.attrs.get("region_id", "region"))
    path = policy_path(out_dir, region_id, variant, phase, key)
    if path.exists():
        why = cache_entry_problem(path, key)
        if why is None:
            return {"path": str(path), "key": key, "cached": True, "seconds": 0.0, "drift_seconds": 0.0,
                    "phase": phase, "variant": variant}
        log.warning(f"cached policy {path} is damaged ({why}); solving it again")
        path.unlink(missing_ok=True)
    grid, u, v, t_shore, t_center, avoid = phase_flow(inputs, phase, variant)
    t0 = time.perf_counter()
    ds = build_policy(
        grid=grid,
        u=u,
        v=v,
        t_shore=t_shore,
        t_center=t_center,
        avoid=avoid,
        params=params,
        tide_phase=tide_phase_of(inputs, phase),
        bounds=phase_bounds(inputs, phase, params),
        path_variant=variant,
        region_id=region_id,
        provenance={
            "cache_key": key,
            "forecast_sha256": str(inputs.attrs.get("forecast_sha256", "")),
            "layers_sha256": str(inputs.attrs.get("layers_sha256", "")),
        },
        progress=progress,
        parallel=parallel,
    )
    seconds = time.perf_counter() - t0
    t0 = time.perf_counter()
    if drift is not None:
        ds = add_drift_time(ds, u, v, push=(drift["push_east_m_s"], drift["push_north_m_s"]),
                            margin_m_s=drift["margin_m_s"], horizon_s=drift["horizon_s"])
    drift_seconds = time.perf_counter() - t0
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    write_policy(ds, path)
    if figure:
        plot_policy(ds, path.with_suffix(".png"))
    return {"path": str(path), "key": key, "cached": False, "seconds": seconds, "drift_seconds": drift_seconds,
            "phase": phase, "variant": variant, "checks": policy_facts(ds), "summary": policy_summary(ds)}
