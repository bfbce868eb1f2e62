"""Navigation policy of one tide phase and path variant: V_shore, V_center, bearing (SPEC §4).

The policy is an ``xarray.Dataset`` on the solve grid (``[y, x]``, y ascending = north,
metres in ``grid.crs``), written as CF-1.8 netCDF. It carries everything needed to use and to
reproduce it (grid, tide-phase window, parameters, solver version, provenance) and nothing that
changes from run to run (no wall-clock times, no run ids): the same inputs give the same bytes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import xarray as xr

from catalog.atomic import atomic_output
from catalog.ncio import NETCDF_LOCK
from hardware.policy_attrs import PolicyAttrs, read_attrs
from tasks.grid import Grid
from tasks.solve import SOLVER_VERSION
from tasks.solve.bearing import bearing
from tasks.solve.checks import refuse_lanes
from tasks.solve.drift import DEFAULT_HORIZON_S, drift_target, drift_time
from tasks.solve.mttr import mttr
from tasks.solve.window import WindowBounds, window_bounds
from tasks.vocab import PolicyParams, TidePhase

POLICY_VARIABLES = ("v_shore", "v_center", "bearing", "t_shore", "t_center", "avoid")
OPTIONAL_VARIABLES = ("v_drift",)   # present only where the shore knew the wind to expect
# zlib level of a policy's maps. Why 1, not 4: the same values in 8 % more bytes (2 m junction:
# 2.36 against 2.18 MB a policy) for about half the compression time (0.43 against 0.77 s a
# policy, the write holding the netCDF lock; docs/benchmarks.md, "jday2"). The tiles' files use 1 too.
POLICY_COMPLEVEL = 1


def policy_attrs(ds) -> PolicyAttrs:
    """The typed attributes of a policy dataset (windows, phase, variant, grid, CRS, bounds in
    m/s, thresholds in s): the one reader (:mod:`hardware.policy_attrs`, shared with the file the
    drifter verifies)."""
    return read_attrs(ds.attrs)


def _mask(name: str, m, grid: Grid) -> np.ndarray:
    a = np.asarray(m)
    if a.shape != grid.shape:
        raise ValueError(f"{name} has shape {a.shape}, expected the grid shape {grid.shape} ([iy, ix])")
    return a.astype(bool)


def build_policy(*, grid: Grid, u, v, t_shore, t_center, avoid, params: PolicyParams,
                 tide_phase: TidePhase, path_variant: str, region_id: str, provenance=None,
                 progress=False, parallel="auto", bounds: WindowBounds | None = None) -> xr.Dataset:
    """Solve V_shore and V_center and assemble the policy Dataset.

    u, v: flow (m/s, east/north, ``[iy, ix]`` with y up); t_shore, t_center, avoid: bool masks
    on ``grid``. V_shore: MTTR to t_shore with ā = params.a_shore, b̄ = 0, no avoid set (the time
    a worst push needs to put the drifter ashore). V_center: MTTR to t_center with
    ā = a_center, b̄ = b_center, through water only (avoid) unless ``params.paper_mode``.
    bearing: compass degrees of the optimal heading from V_center. ``parallel``: as
    :func:`tasks.solve.mttr.mttr` ("auto": prange kernels on the free cores, else serial);
    ``False`` = the serial nogil kernel (required when several threads solve at once).
    ``params.method`` picks the solver of both maps ("levelset" or "sweep", as ``mttr``).

    ``bounds`` (tasks/solve/window.py): the push of V_shore and the disturbance of V_center that
    cover the phase's window deviation δ; default: no δ known, the fixed a_shore and b_center.
    Lanes that cannot give a safe policy (:func:`tasks.solve.checks.lane_refusals`) raise
    :class:`tasks.solve.checks.PolicyRefused` before anything is solved.
    """
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    for name, a in (("u", u), ("v", v)):
        if a.shape != grid.shape:
            raise ValueError(f"flow {name} has shape {a.shape}, expected the grid shape {grid.shape}")
    t_shore = _mask("t_shore", t_shore, grid)
    t_center = _mask("t_center", t_center, grid)
    avoid = _mask("avoid", avoid, grid)
    refuse_lanes(t_shore, t_center, avoid, ~avoid, variant=path_variant, x=grid.x, y=grid.y)  # before solving
    spacing = grid.spacing
    if bounds is None:
        bounds = window_bounds(params)
    solved = {name: mttr(target, (u, v), spacing=spacing, accuracy=params.accuracy, parallel=parallel,
                         progress=progress, method=params.method, **kw)
              for name, (target, kw) in map_problems(t_shore=t_shore, t_center=t_center, avoid=avoid,
                                                     params=params, bounds=bounds).items()}
    v_shore, v_center = solved["v_shore"], solved["v_center"]
    brg = bearing(v_center, spacing)
    return assemble_policy(grid=grid, v_shore=v_shore, v_center=v_center, bearing_deg=brg,
                           t_shore=t_shore, t_center=t_center, avoid=avoid, params=params,
                           tide_phase=tide_phase, path_variant=path_variant, region_id=region_id,
                           provenance=provenance, bounds=bounds)


def map_problems(*, t_shore, t_center, avoid, params: PolicyParams, bounds: WindowBounds) -> dict:
    """``{"v_shore": (target, kw), "v_center": (target, kw)}``: each map's minimum-time problem as
    :func:`tasks.solve.mttr.mttr` takes it (``kw``: control ā and disturbance b̄ in m/s, horizon in
    s, avoid), the one place that says which push each map gets. V_shore: ā = the window bound of
    a_shore, b̄ = 0, no avoid set; V_center: ā = a_center, b̄ = the window bound of b_center,
    through water only (``avoid``) unless ``params.paper_mode``. The masks are passed through as
    given: bool ``[iy, ix]`` arrays (mttr), or their variables' names in a tile folder (TiledMap)."""
    return {"v_shore": (t_shore, dict(control=bounds.a_shore_m_s, disturbance=0.0,
                                      horizon=params.horizon_shore_s, avoid=None)),
            "v_center": (t_center, dict(control=params.a_center, disturbance=bounds.b_center_m_s,
                                        horizon=params.horizon_center_s,
                                        avoid=None if params.paper_mode else avoid))}


def assemble_policy(*, grid, v_shore, v_center, bearing_deg, t_shore, t_center, avoid, params,
                    tide_phase, path_variant, region_id, provenance=None, bounds=None) -> xr.Dataset:
    """The policy Dataset from already solved arrays (no solving; see :func:`build_policy`).

    Attributes: the phase's window (``valid_from``/``valid_to``: its first window, ISO UTC) and
    ``windows`` (JSON list of [from, to] ISO pairs, every window it serves), ``phase_rule``,
    ``phase_note``, the δ summary and the bounds used (``a_shore_bound_m_s``,
    ``b_center_bound_m_s``, ``delta_max_m_s``, ``delta_p95_m_s``, ``s_worst_m_s``, ``bounds_rule``)."""
    dims = ("y", "x")
    gm = {"grid_mapping": "crs"}

    def mask_var(m, long_name):
        return xr.Variable(dims, np.asarray(m, dtype=np.uint8),
                           {"long_name": long_name, "flag_values": np.array([0, 1], dtype=np.uint8),
                            "flag_meanings": "outside inside", **gm})

    data = {
        "v_shore": xr.Variable(dims, np.asarray(v_shore, dtype=np.float64), {
            "long_name": "minimum time for a worst-case push to reach the shore target",
            "units": "s", "comment": "inf: not reached within horizon_shore_s", **gm}),
        "v_center": xr.Variable(dims, np.asarray(v_center, dtype=np.float64), {
            "long_name": "minimum time to reach the centre target under the worst disturbance",
            "units": "s", "comment": "inf: not reached within horizon_center_s", **gm}),
        "bearing": xr.Variable(dims, np.asarray(bearing_deg, dtype=np.float64), {
            "long_name": "optimal heading toward the centre target, clockwise from grid north",
            "units": "degree", "comment": "NaN where v_center is 0, inf or its gradient vanishes",
            **gm}),
        "t_shore": mask_var(t_shore, "shore target set"),
        "t_center": mask_var(t_center, "centre target set"),
        "avoid": mask_var(avoid, "avoid set of v_center (land)"),
        "crs": grid.crs_variable(),
    }
    attrs = policy_attributes(params=params, tide_phase=tide_phase, path_variant=path_variant,
                              region_id=region_id, bounds=bounds)
    attrs.update(grid.to_attrs())
    attrs["provenance"] = json.dumps(provenance or {}, sort_keys=True, default=str)
    return xr.Dataset(data, coords=grid.coords(), attrs=attrs)


def policy_attributes(*, params, tide_phase, path_variant, region_id, bounds=None) -> dict:
    """The attributes of a policy (no grid, no provenance): its phase window, variant, region,
    the bounds used, the parameters (thresholds in s, bounds m/s) and the solver version. Shared
    by a whole policy (:func:`assemble_policy`) and a tiled one's parent (tasks/solve/tiled_policy.py)."""
    attrs = {
        "Conventions": "CF-1.8",
        "title": f"driftnav navigation policy {region_id} / {path_variant} / {tide_phase.name}",
        "region_id": str(region_id),
        "path_variant": str(path_variant),
        "tide_phase": tide_phase.name,
        "tide_time": tide_phase.time.isoformat(),
        "valid_from": tide_phase.valid_from.isoformat(),
        "valid_to": tide_phase.valid_to.isoformat(),
        "windows": json.dumps([[a.isoformat(), b.isoformat()] for a, b in tide_phase.windows]),
    }
    b = bounds if bounds is not None else window_bounds(params)
    attrs.update({"phase_rule": b.phase_rule, "phase_note": b.phase_note,
                  "a_shore_bound_m_s": float(b.a_shore_m_s), "b_center_bound_m_s": float(b.b_center_m_s),
                  "delta_max_m_s": float(b.delta_max_m_s), "delta_p95_m_s": float(b.delta_p95_m_s),
                  "s_worst_m_s": float(b.s_worst_m_s), "bounds_rule": b.bounds_rule})
    for k, val in params.to_dict().items():
        attrs[k] = int(val) if isinstance(val, bool) else val

    attrs["solver_version"] = SOLVER_VERSION
    return attrs


def add_drift_time(ds: xr.Dataset, u, v, *, push: tuple[float, float], margin_m_s: float = 0.0,
                   horizon_s: float = DEFAULT_HORIZON_S) -> xr.Dataset:
    """The policy with ``v_drift`` added (a copy): the passive drift time (s) to T_shore ∪ land
    under the phase's forecast flow ``u, v`` (m/s, ``[iy, ix]``) plus ``push`` (m/s east, north:
    leeway x the forecast wind) and any further push of at most ``margin_m_s`` (m/s: the error
    the shore cannot know), :func:`tasks.solve.drift.drift_time`. Optional: a policy
    without it is read and used as before (the controllers that need it fall back to SPEC §6).
    Why apart from the solve: the V maps do not depend on the wind forecast; the daily's job
    (:func:`tasks.solve.jobs.solve_policy_job` with ``drift``) calls this right after the solve.
    Cost: ~0.3-1.3 s a policy with the margin for Walnut Grove at 10 m on the busy 2-core machine
    (docs/benchmarks.md, "The daily writes v_drift"), about a quarter of the 10 m day."""
    grid = Grid.from_attrs(ds.attrs)
    target = drift_target(ds["t_shore"].values, ds["avoid"].values)
    t = drift_time(u, v, target, spacing=grid.spacing, push=push, margin_m_s=margin_m_s, horizon_s=horizon_s)
    out = ds.copy()
    out["v_drift"] = xr.Variable(("y", "x"), t, {
        "long_name": "passive drift time to the shore target or land under the forecast flow and wind push",
        "units": "s", "comment": "inf: not reached within horizon_s or leaves the grid first",
        "push_east_m_s": float(push[0]), "push_north_m_s": float(push[1]), "margin_m_s": float(margin_m_s),
        "horizon_s": float(horizon_s),
        "grid_mapping": "crs"})
    return out


def write_policy(ds: xr.Dataset, path) -> Path:
    """Write a policy as netCDF4 atomically (temp file in the same directory, then os.replace).

    Encoding is fixed (zlib level :data:`POLICY_COMPLEVEL` with shuffle, no _FillValue on data,
    no time stamps), so identical datasets give identical bytes."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    enc = {}
    for name in ds.data_vars:
        if ds[name].ndim == 2:
            enc[name] = {"zlib": True, "complevel": POLICY_COMPLEVEL, "shuffle": True, "_FillValue": None}
        else:
            enc[name] = {"_FillValue": None}
    for name in ds.coords:
        enc[name] = {"_FillValue": None}
    with atomic_output(path, ".tmp") as tmp, NETCDF_LOCK:  # HDF5 is not thread-safe (catalog.ncio)
        ds.to_netcdf(tmp, format="NETCDF4", engine="netcdf4", encoding=enc)
    return path


def read_policy(path) -> xr.Dataset:
    """Load a policy file into memory (file closed afterwards); ValueError if it is not one."""
    path = Path(path)
    try:
        with NETCDF_LOCK, xr.open_dataset(path, engine="netcdf4") as src:
            ds = src.load()
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path} is not a readable netCDF policy file: {exc}") from None
    missing = [n for n in POLICY_VARIABLES if n not in ds]
    if missing or "solver_version" not in ds.attrs:
        raise ValueError(f"{path} is not a driftnav policy file (missing {missing or ['solver_version']})")
    return ds
