"""Twin experiment pieces: a "truth" flow that differs from the forecast, drifter logs in it,
and the skill scores of the issue (shared by ``benchmarks/twin.py`` and the tests).

Truth (``--truth synthetic``, :func:`synthetic_truth`): an independently parameterised model
of the same channels, not the forecast plus a perturbation in the analysis's basis: friction-
dominated flow over a bed that shoals toward the banks (shear the potential-flow forecast does
not have), another branch split, a tide timing error and a discharge error (:class:`TruthSpec`).
Or any truth file ingest reads (``--truth hydro``: an ANUGA run), :func:`truth_file_flow`.

Tracks: :func:`sim_logs` runs ``tasks.simulate.sim`` (the real controller on the real signed policy
files that :func:`build_policies` solves from the forecast with the daily stages) in releases
spread over the day; :func:`standin_logs` is a clearly labelled stand-in (the twin benchmark's
``--standin``, and tests that need no controller): drifters integrate the truth flow (Heun,
1 s), a simple bank-avoidance rule actuates them (0.6 m/s toward deeper water when closer than
``bank_m`` to land, until twice that), GPS fixes every 2 s with 3 m noise, 1 % dropouts and
0.2 % outliers, written with ``hardware.fixlog.format_record``.

Units: metres (region CRS), m/s, seconds, UTC; arrays ``[t, iy, ix]`` y up.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from datetime import datetime, timedelta, timezone
from pathlib import Path

import netCDF4
import numpy as np
import pandas as pd
from pyproj import Transformer
from scipy import ndimage
from scipy.spatial import cKDTree

from catalog.atomic import atomic_output
from hardware import fixlog
from tasks.assimilate.analysis import background_at, point_weights
from tasks.assimilate.feedback import model_grid_of
from tasks.grid import Grid
from tasks.ingest import adapters, synthetic
from tasks.ingest.inputs import interpolate_in_time
from tasks.ingest.region import RegionConfig
from tasks.ingest.stage import prepare_inputs
from tasks.ingest.synthetic import unit_velocity
from tasks.ingest.tides import region_phases
from tasks.simulate import scenario
from tasks.simulate.sim import SimConfig
from tasks.solve.jobs import solve_policy_job
from tasks.solve.policy import read_policy


@dataclass(frozen=True)
class TruthSpec:
    """The synthetic truth's own parameters (``--truth synthetic``). Not the forecast generator
    plus a perturbation in the analysis's basis: another physical model of the same channels.

    The forecast is potential flow at one depth (``synthetic``); the truth is friction-dominated
    flow over a bed that shoals toward the banks: depth h(d) = ``bank_depth_m`` + (thalweg - bank)
    (1 - exp(-d / ``bank_slope_m``)), thalweg = ``thalweg_factor`` x the configured depth, d the
    distance to the nearest bank; Manning's law gives a unit-width discharge q = -T grad(eta)
    with T ∝ h^(5/3), so the volume streamfunction solves div(T^-1 grad psi) = 0 (fast
    mid-channel, slow at the banks, shear the forecast does not have). The fork's outflow
    ``shares`` differ from the forecast's, the tide arrives ``tide_lag_min`` late (a timing
    error), and the discharge is ``discharge_scale`` x the forecast's; on day ``k`` the river
    discharge is also ``river_factor[k]`` x (the truth changes in ways day 1 cannot know)."""

    shares: tuple = (("sacramento_downstream", 0.67), ("georgiana_slough", 0.33))
    bank_depth_m: float = 1.5
    thalweg_factor: float = 1.4
    bank_slope_m: float = 25.0
    tide_lag_min: float = 0.0
    discharge_scale: float = 1.0
    river_factor: tuple = (1.0, 1.05)


def truth_region(region, spec: TruthSpec, day: int = 0):
    """The region with the truth's outflow shares and river discharge of ``day`` (0 = the
    assimilated day) in its synthetic settings."""
    s = region.synthetic
    if s is None:
        raise ValueError(f"region {region.region_id!r} has no synthetic settings: the twin needs the generator")
    shares = dict(spec.shares)
    unknown = set(shares) - {x.name for x in s.sections}
    if unknown:
        raise ValueError(f"twin truth shares name unknown sections {sorted(unknown)}")
    secs = tuple(replace(x, outflow_share=shares.get(x.name, x.outflow_share)) for x in s.sections)
    f = spec.river_factor[min(day, len(spec.river_factor) - 1)]
    return replace(region, synthetic=replace(s, sections=secs, river_discharge_m3s=s.river_discharge_m3s * f))


def truth_depth(water: np.ndarray, grid, spec: TruthSpec, depth_m: float) -> np.ndarray:
    """Bed depth (m) of the truth per water cell ``[iy, ix]`` (see :class:`TruthSpec`)."""
    d = ndimage.distance_transform_edt(water) * grid.dx
    h_max = spec.thalweg_factor * depth_m
    return np.where(water, spec.bank_depth_m + (h_max - spec.bank_depth_m) * (1.0 - np.exp(-d / spec.bank_slope_m)), np.nan)


def friction_streamfunction(water: np.ndarray, grid, sections, depth: np.ndarray) -> np.ndarray:
    """Volume streamfunction (m³/s per unit discharge, corners) of friction-dominated flow:
    div(T^-1 grad psi) = 0 on the water corners with T = depth^(5/3) per cell (m), psi fixed on
    the banks to the values the outflow shares give, natural at open sections: the generator's
    own solve (:func:`tasks.ingest.synthetic.streamfunction`) with every corner edge weighted by
    the resistance of the two cells beside it."""
    return synthetic.streamfunction(water, grid, sections,
                                    cell_weight=1.0 / np.where(water, depth, 1.0) ** (5.0 / 3.0))


def synthetic_truth(region, date, spec: TruthSpec = TruthSpec(), *, day: int = 0, step_s: int = 3600):
    """(grid, water, times_s, u, v) of the truth of local day ``date`` (see :class:`TruthSpec`):
    the forecast's grid, water and times, (time, iy, ix) m/s, NaN on land."""
    treg = truth_region(region, spec, day)
    s = treg.synthetic
    grid = synthetic.model_grid(region)
    water = synthetic.model_water(region, grid)
    h = truth_depth(water, grid, spec, s.depth_m)
    psi = friction_streamfunction(water, grid, s.sections, h)
    u1, v1 = unit_velocity(psi, grid, 1.0, water)
    u1, v1 = u1 / h, v1 / h
    times = synthetic.forecast_times(region, date, step_s=step_s)
    q = spec.discharge_scale * synthetic.discharge(s, times - 60.0 * spec.tide_lag_min)[:, None, None]
    return grid, water, times, q * u1, q * v1


def flows(region, date, spec: TruthSpec = TruthSpec(), *, day: int = 0, step_s: int = 3600):
    """(grid, water, times_s, forecast (u, v), truth (u, v)) for local day ``date`` (``day``:
    0 = the assimilated day, 1 = the next): arrays (time, iy, ix) m/s, NaN on land, on the
    synthetic model grid; the truth from :func:`synthetic_truth`."""
    grid, water, times, ub, vb = synthetic.simulate(region, date, step_s=step_s)
    _, _, _, ut, vt = synthetic_truth(region, date, spec, day=day, step_s=step_s)
    return grid, water, times, (ub, vb), (ut, vt)


def truth_file_flow(path, region, times_s):
    """(u, v) (time, iy, ix) m/s, NaN on land, of a truth file in any format ingest reads
    (e.g. an ANUGA ``.sww``), on the forecast's model grid at ``times_s`` (linear in time); NaN
    at times outside the file's span (a :func:`lagged_copy` lacks ``|lag|`` at one end of the
    forecast's span, which reaches 2 h beyond the local day: no score or drifter needs them)."""
    grid = model_grid_of(region)
    ds = adapters.open_forecast(path, grid=grid)
    u = np.asarray(ds["u"].transpose("time", "y", "x").values, dtype=np.float64)
    v = np.asarray(ds["v"].transpose("time", "y", "x").values, dtype=np.float64)
    at = (np.asarray(times_s, dtype=np.int64) * 1_000_000_000).astype("datetime64[ns]")
    tt = ds["time"].values.astype("datetime64[ns]")
    inside = (at >= tt[0]) & (at <= tt[-1])
    out_u, out_v = (np.full((at.size,) + f.shape[1:], np.nan) for f in (u, v))
    out_u[inside], out_v[inside] = interpolate_in_time(tt, u, at[inside]), interpolate_in_time(tt, v, at[inside])
    return out_u, out_v


def lagged_copy(path, lag_min: float, out) -> Path:
    """A copy at ``out`` of an ANUGA ``.sww`` (``driftnav hydro run``'s) whose clock is moved
    ``lag_min`` minutes later (attribute ``starttime``): the region's run with its tide
    ``lag_min`` late (negative: early), without running the model again.

    Why a copy is that run: the hydro run's forcings (the outflow stage and the inflow discharge,
    :func:`tasks.ingest.hydro.run.build_model`) all take ``t - lag`` and nothing else in it
    depends on time (the wind is steady), so once the spin-up's transient has gone the lagged run
    is the unlagged one shifted by the lag (``tests/test_twin_lag.py``: against the lagged run at
    80 m, rms momentum within 1 % and stage within 5 mm from the first stored hour on). The first
    ``|lag|`` of the day (lag > 0) or its last (lag < 0) is not in the copy."""
    src, out = Path(path), Path(out)
    with netCDF4.Dataset(src) as ds:
        if "starttime" not in ds.ncattrs() or "xmomentum" not in ds.variables:
            raise ValueError(f"{src}: not an ANUGA .sww (no 'starttime' / 'xmomentum'); a timing error shifts "
                             "only hydro runs (--truth-files)")
    with atomic_output(out) as tmp:
        Path(tmp).write_bytes(src.read_bytes())
        with netCDF4.Dataset(tmp, "a") as ds:
            ds.setncattr("starttime", float(ds.getncattr("starttime")) + 60.0 * float(lag_min))
            ds.setncattr("driftnav_tide_lag_shift_min", float(lag_min))
    return out


def sample(u, v, times_s, grid, water, t_s, x, y):
    """Flow (u, v) at points (x, y) and times ``t_s`` (s since 1970): masked bilinear in space,
    linear in time."""
    Wm, ok = point_weights(grid, water, x, y)
    tt = (np.asarray(times_s, dtype=np.int64) * 1_000_000_000).astype("datetime64[ns]")
    q = (np.asarray(t_s, dtype=np.float64) * 1e9).astype(np.int64).astype("datetime64[ns]")
    a, b = background_at(u, v, tt, Wm, q)
    a[~ok] = np.nan
    b[~ok] = np.nan
    return a, b


def standin_logs(grid, water, times_s, u, v, *, start: datetime, hours: float, drifters: int,
                 release, release_every_s: float = 1800.0, bank_m: float = 25.0, thrust_ms: float = 0.6,
                 gps_noise_m: float = 3.0, dropout: float = 0.01, outlier: float = 0.002, seed: int = 0,
                 period_s: float = 2.0, max_track_s: float = 4 * 3600.0) -> dict[str, bytes]:
    """Stand-in drifter logs (see the module docstring): drifter id -> fix-log bytes. Drifter k
    is released at ``start + k * release_every_s`` near ``release`` (x, y) m and runs until it
    leaves the grid, grounds, ``max_track_s`` passes or ``start + hours``."""
    rng = np.random.default_rng(seed)
    inv = Transformer.from_crs(grid.crs, "EPSG:4326", always_xy=True)
    dist = ndimage.distance_transform_edt(water) * grid.dx
    gy, gx = np.gradient(dist, grid.dy, grid.dx)
    t0 = start.timestamp()
    end = t0 + hours * 3600.0
    n = drifters
    rel_t = t0 + np.arange(n) * release_every_s
    pos = np.stack([release[0] + rng.uniform(-15, 15, n), release[1] + rng.uniform(-15, 15, n)], axis=1)
    alive = np.zeros(n, dtype=bool)
    done = np.zeros(n, dtype=bool)
    actuating = np.zeros(n, dtype=bool)
    ids = [f"fsn-{k + 1:02d}" for k in range(n)]
    boots = {d: f"{rng.integers(0, 2**63):016x}{rng.integers(0, 2**63):016x}" for d in ids}
    seq = np.zeros(n, dtype=np.int64)
    lines: dict[str, list[str]] = {d: [] for d in ids}
    dt = period_s  # one Heun step per fix, as tasks.simulate.sim
    steps_per_fix = int(round(period_s / dt))
    ny, nx = grid.shape

    def cell(p):
        ix = np.floor((p[:, 0] - grid.x0) / grid.dx).astype(int)
        iy = np.floor((p[:, 1] - grid.y0) / grid.dy).astype(int)
        inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        return np.clip(iy, 0, ny - 1), np.clip(ix, 0, nx - 1), inside

    U = np.nan_to_num(u)
    V = np.nan_to_num(v)
    ts = np.asarray(times_s, dtype=np.float64)
    wet = water.astype(np.float64)

    def bilinear(F, k, p):
        fx = (p[:, 0] - grid.x[0]) / grid.dx
        fy = (p[:, 1] - grid.y[0]) / grid.dy
        i0 = np.clip(np.floor(fx).astype(int), 0, nx - 2)
        j0 = np.clip(np.floor(fy).astype(int), 0, ny - 2)
        ax = np.clip(fx - i0, 0, 1)
        ay = np.clip(fy - j0, 0, 1)
        out = np.zeros(len(p))
        tot = np.zeros(len(p))
        for dj, di, w in ((0, 0, (1 - ax) * (1 - ay)), (0, 1, ax * (1 - ay)), (1, 0, (1 - ax) * ay), (1, 1, ax * ay)):
            ww = w * wet[j0 + dj, i0 + di]
            out += ww * F[k, j0 + dj, i0 + di]
            tot += ww
        return out / np.maximum(tot, 1e-12)

    def vel(p, t):
        k = int(np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 2))
        a_t = (t - ts[k]) / (ts[k + 1] - ts[k])
        a = (1 - a_t) * bilinear(U, k, p) + a_t * bilinear(U, k + 1, p)
        b = (1 - a_t) * bilinear(V, k, p) + a_t * bilinear(V, k + 1, p)
        iy, ix, _ = cell(p)
        g = np.stack([gx[iy, ix], gy[iy, ix]], axis=1)
        g /= np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-9)
        th = np.where(actuating[:, None], thrust_ms * g, 0.0)
        return np.nan_to_num(np.stack([a, b], axis=1)) + th

    t = t0
    k = 0
    while t < end and not done.all():
        alive |= (rel_t <= t) & ~done
        if not alive.any():  # nobody in the water: jump to the next release
            t = float(max(t, rel_t[~done].min()))
            k = 0
            continue
        if k % steps_per_fix == 0:
            iy, ix, inside = cell(pos)
            d = dist[iy, ix]
            actuating = np.where(actuating, d < 2 * bank_m, d < bank_m) & alive
            for i in np.flatnonzero(alive):
                rec = {"drifter": ids[i], "boot": boots[ids[i]], "seq": int(seq[i]),
                       "t": datetime.fromtimestamp(round(t, 3), tz=timezone.utc), "mode": "actuate" if actuating[i] else "drift",
                       "thrust": thrust_ms if actuating[i] else 0.0, "policy": "standin", "fix": 1, "sats": 9, "hdop": 0.9}
                if actuating[i]:
                    rec["heading"] = float(np.degrees(np.arctan2(gx[iy[i], ix[i]], gy[iy[i], ix[i]])) % 360.0)
                if rng.random() >= dropout:
                    p = pos[i] + rng.normal(0, gps_noise_m / np.sqrt(2), 2)
                    if rng.random() < outlier:
                        ang = rng.uniform(0, 2 * np.pi)
                        p = p + rng.uniform(30, 100) * np.array([np.cos(ang), np.sin(ang)])
                    lon, lat = inv.transform(p[0], p[1])
                    rec.update({"lat": float(lat), "lon": float(lon), "x": float(p[0]), "y": float(p[1])})
                else:
                    rec.update({"fix": 0, "sats": 0})
                lines[ids[i]].append(fixlog.format_record(rec))
                seq[i] += 1
        # Heun step
        k1 = vel(pos, t)
        k2 = vel(pos + dt * k1, t + dt)
        new = pos + 0.5 * dt * (k1 + k2)
        pos = np.where(alive[:, None], new, pos)
        t += dt
        k += 1
        iy, ix, inside = cell(pos)
        gone = alive & (~inside | ~water[iy, ix] | (t - rel_t > max_track_s))
        done |= gone
        alive &= ~gone
    return {d: ("\n".join(ls) + "\n").encode() if ls else b"" for d, ls in lines.items()}


def seconds(times) -> np.ndarray:
    """float64 seconds since 1970 of a tz-aware datetime Series/Index (any unit)."""
    t = pd.to_datetime(times, utc=True)
    t = t.dt.tz_localize(None) if isinstance(t, pd.Series) else t.tz_localize(None)
    return np.asarray(t).astype("datetime64[ns]").astype(np.int64) / 1e9


def velocity_calibration(vel: pd.DataFrame, u, v, times_s, grid, water) -> dict:
    """Estimated velocities vs the truth at their points: rmse (m/s), median error estimate,
    and the fraction of components within 1 sigma (~0.68 if the errors are calibrated)."""
    if vel.empty:
        return {"n": 0, "rmse_ms": float("nan"), "median_sigma_ms": float("nan"), "within_1sigma": float("nan")}
    tu, tv = sample(u, v, times_s, grid, water, seconds(vel["time"]), vel["x"].to_numpy(), vel["y"].to_numpy())
    eu = vel["u"].to_numpy() - tu
    ev = vel["v"].to_numpy() - tv
    z = np.abs(np.concatenate([eu / vel["u_err"].to_numpy(), ev / vel["v_err"].to_numpy()]))
    ok = np.isfinite(z)
    return {"n": int(len(vel)), "rmse_ms": float(np.sqrt(np.nanmean(np.concatenate([eu, ev]) ** 2))),
            "median_sigma_ms": float(np.median(vel["u_err"])), "within_1sigma": float(np.mean(z[ok] < 1.0)),
            "within_2sigma": float(np.mean(z[ok] < 2.0))}


def phase_fields(u, v, times_s, region, date):
    """The flow at the region's tide-phase times of ``date`` (linear in time): (phase, iy, ix)."""
    phases = region_phases(region, date, None)
    at = np.array([np.datetime64(p.time.replace(tzinfo=None), "ns") for p in phases])
    tt = (np.asarray(times_s, dtype=np.int64) * 1_000_000_000).astype("datetime64[ns]")
    return interpolate_in_time(tt, u, at), interpolate_in_time(tt, v, at)


def near_obs_mask(grid, water, x, y, radius_m: float = 100.0) -> np.ndarray:
    """Water cells whose centre is within ``radius_m`` of any observation point."""
    iy, ix = np.nonzero(water)
    pts = np.stack([grid.x[ix], grid.y[iy]], axis=1)
    obs = np.stack([np.asarray(x, float), np.asarray(y, float)], axis=1)
    obs = obs[np.all(np.isfinite(obs), axis=1)]
    m = np.zeros(water.shape, dtype=bool)
    if len(obs):
        d, _ = cKDTree(obs).query(pts, k=1)
        m[iy[d <= radius_m], ix[d <= radius_m]] = True
    return m


def rmse(u, v, ut, vt, mask) -> float:
    """Vector RMSE (m/s) over ``mask`` cells and all leading (time) entries."""
    du = (u - ut)[:, mask]
    dv = (v - vt)[:, mask]
    return float(np.sqrt(np.mean(du ** 2 + dv ** 2)))


def build_policies(region_path, forecast_path, ws, date, *, resolution, n_phases, variant):
    """Solve the day's policies of one variant from the forecast (the daily stages, no Prefect)."""
    region = RegionConfig.load(region_path)
    run_dir = Path(ws) / "work" / region.region_id / date
    inputs = prepare_inputs(str(region_path), str(forecast_path), date, resolution, n_phases, str(run_dir))
    out = []
    for p in inputs["phases"]:
        r = solve_policy_job(inputs["inputs_path"], p["name"], variant, region.policy, run_dir / "policies")
        out.append(read_policy(r["path"]))
    return out


def sim_logs(region, truth_path, policies, ws, *, batches, drifters, hours, seed, start, span_h: float = 22.0,
             wind_m_s: float = 0.0, wind_from_deg: float = 0.0):
    """Run tasks.simulate.sim in ``batches`` releases spread over ``span_h`` hours from ``start`` + 1 h
    (UTC), ``drifters`` each for ``hours``, in the true wind ``wind_m_s`` from ``wind_from_deg``
    (compass; the simulator's leeway moves the drifters with it); returns (log folder, the sim
    summaries)."""
    signed = scenario.sign({"all": policies}, created=start - timedelta(hours=2), expires=start + timedelta(days=3))
    flow = scenario.truth(truth_path, region)
    release, radius = scenario.release(region, Grid.from_attrs(policies[0].attrs), radius_m=30.0)
    log_dir = Path(ws) / "logs"
    span = span_h - hours
    summaries = []
    for b in range(batches):
        t0 = start + timedelta(hours=1 + b * span / max(batches - 1, 1))
        conf = SimConfig(start=t0, hours=hours, drifters=drifters, release=release, release_radius_m=radius, seed=seed + b,
                         wind_speed_m_s=wind_m_s, wind_from_deg=wind_from_deg)
        assignment = {f"tw{b:02d}-{i:02d}": "all" for i in range(drifters)}
        res = scenario.fly(flow, signed, assignment, conf, log_dir=log_dir, region_id=region.region_id)
        summaries.append(res.summary)
    return log_dir, summaries
