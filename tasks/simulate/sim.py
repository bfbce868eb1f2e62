"""Drifter simulator: N drifters in a "truth" flow, each running the real on-board code.

Physics (vectorised over drifters, Heun steps of ``dt_s``): dx/dt = w(x, t) + leeway·wind +
thrust·(sin h, cos h) + b(t), with w bilinear in space (cell centres of the truth grid) and
linear in time between the truth's frames, b a bounded random disturbance (Ornstein-Uhlenbeck,
time scale ``disturbance_tau_s``, clipped to |b| <= ``disturbance_m_s``), thrust ā along the
commanded heading h while the controller actuates. A drifter whose true position falls on a
land cell of the truth grid (the region's water mask at the forecast resolution, not the solve
cells) is stranded there and counted as grounded; one that leaves the grid through an open
section is "exited" and stops.

On board (per drifter, the field's code path): every ``period_s`` a GPS fix = true position +
Gaussian noise (``gps_noise_m`` horizontal rms), occasional dropouts (no fix: the unit's idle
path, hence the stale-fix failsafe after 2 missed) and outliers (a jump of 30-100 m); the fix is
converted to lat/lon (:mod:`hardware.geodesy`) and handed to :class:`hardware.onboard.OnboardUnit`
with the real :class:`hardware.controller.Controller` on the real decoded policy files, which
writes the fix log in the :mod:`hardware.fixlog` format.

API (see also docs/interfaces.md, "Hardware"):

- :func:`load_flow` (truth file in any format ingest reads -> :class:`Flow`), or build a
  :class:`Flow` from arrays;
- :class:`SimConfig` (release, N, hours, wind, seed, noise, thrust, passive ...);
- :class:`Simulation` (``step(dt)`` advances all drifters by dt seconds, ``install(drifter,
  files)`` swaps a drifter's policy set as an agent would, ``units``/``controllers``/
  ``log_paths``, ``tracks()`` and ``summary()``);
- :func:`simulate` runs it to the end and returns a :class:`SimResult`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from hardware.controller import Command, Controller, ControllerConfig
from hardware.geodesy import from_utm, utm_zone
from hardware.gps import GpsFix
from hardware.interfaces import ManualClock, RecordingMotors
from hardware.onboard import FixLogWriter, OnboardUnit
from hardware.policy_file import decode
from tasks.ingest import adapters, qc
from tasks.ingest.expressions import evaluate
from tasks.ingest.rasterize import rasterize_layers
from tasks.ingest.region import region_grid
from tasks.ingest.synthetic import model_water


@dataclass(frozen=True, eq=False)
class Flow:
    """A truth flow on a regular grid: west/south edges x0/y0 and cell sizes dx/dy (metres,
    ``epsg`` projected CRS), ``times_s`` (float64 s since 1970 UTC, ascending), u/v (m/s,
    east/north, ``[t, iy, ix]`` with y up; 0 on land), ``water`` (bool ``[iy, ix]``)."""

    x0: float
    y0: float
    dx: float
    dy: float
    times_s: np.ndarray
    u: np.ndarray
    v: np.ndarray
    water: np.ndarray
    epsg: int

    def __post_init__(self):
        # (t, iy, ix, 2): one gather per corner fetches both components
        object.__setattr__(self, "_uv", np.ascontiguousarray(np.stack([self.u, self.v], axis=-1)))

    @property
    def shape(self) -> tuple[int, int]:
        return self.water.shape

    def velocity(self, x, y, ts: float):
        """(u, v) m/s at points x, y (metres, arrays) and time ``ts`` (s since 1970 UTC):
        bilinear between cell centres (clamped at the grid edge), linear between frames
        (clamped outside the file's time span)."""
        nt = len(self.times_s)
        j = int(np.clip(np.searchsorted(self.times_s, ts) - 1, 0, max(nt - 2, 0)))
        a = float(np.clip((ts - self.times_s[j]) / (self.times_s[j + 1] - self.times_s[j]), 0.0, 1.0)) if nt > 1 else 0.0
        ny, nx = self.shape
        fx = np.clip((x - self.x0) / self.dx - 0.5, 0, nx - 1)
        fy = np.clip((y - self.y0) / self.dy - 0.5, 0, ny - 1)
        i0 = np.minimum(fx.astype(int), max(nx - 2, 0))
        j0 = np.minimum(fy.astype(int), max(ny - 2, 0))
        tx, ty = fx - i0, fy - j0
        i1, j1 = np.minimum(i0 + 1, nx - 1), np.minimum(j0 + 1, ny - 1)
        out = None
        for k, wt in ((j, 1.0 - a), (min(j + 1, nt - 1), a)):
            if wt == 0.0:
                continue
            g = self._uv[k]
            val = ((1 - ty) * (1 - tx))[:, None] * g[j0, i0] + ((1 - ty) * tx)[:, None] * g[j0, i1] \
                + (ty * (1 - tx))[:, None] * g[j1, i0] + (ty * tx)[:, None] * g[j1, i1]
            out = wt * val if out is None else out + wt * val
        return out[:, 0], out[:, 1]


def load_flow(path, *, region, resolution: float | None = None) -> Flow:
    """Read a forecast/truth file (any format ``tasks.ingest.adapters.open_forecast`` reads) onto
    the region grid at ``resolution`` metres (default: the synthetic model's resolution, else the
    region's), with the region's forecast keys (``forecast.crs``, ``units``, ``variables``,
    ``format``, screening) as ingest reads it, in m/s. Water = the region's water layer on that
    grid (cell centres) where the flow is finite at every time. Runs on shore (xarray)."""
    res = resolution or (region.synthetic.model_resolution_m if region.synthetic else region.resolution_m)
    grid = region_grid(region, res)
    ds = qc.standardize(adapters.open_forecast(path, grid=grid, **qc.open_options(region.forecast)))
    u = np.asarray(ds["u"].transpose("time", "y", "x").values, dtype=np.float64)
    v = np.asarray(ds["v"].transpose("time", "y", "x").values, dtype=np.float64)
    times = ds["time"].values.astype("datetime64[ns]").astype(np.int64) / 1e9
    water = model_water(region, grid) & np.all(np.isfinite(u), axis=0) & np.all(np.isfinite(v), axis=0)
    u = np.where(water, np.nan_to_num(u), 0.0)
    v = np.where(water, np.nan_to_num(v), 0.0)
    return Flow(grid.x0, grid.y0, grid.dx, grid.dy, times, u, v, water, grid.epsg)


@dataclass(frozen=True)
class SimConfig:
    """start: UTC start; hours: duration; drifters: N; release: (x, y) metres and
    release_radius_m (uniform in a disk); wind_speed_m_s / wind_from_deg (meteorological: the
    direction the wind comes from, compass degrees) and leeway (fraction of the wind speed the
    drifter moves with); disturbance_m_s / disturbance_tau_s (bound and time scale of b);
    gps_noise_m (horizontal rms), dropout (probability a fix is missing), outlier (probability of
    a 30-100 m jump); thrust_m_s: the motors' real speed ā (None: the commanded thrust);
    passive: motors never run (the controller still logs); period_s: GPS period; dt_s: physics
    step (divides period_s); seed: everything random; fsync_every: log lines per fsync."""

    start: datetime
    hours: float
    drifters: int
    release: tuple[float, float]
    release_radius_m: float = 20.0
    wind_speed_m_s: float = 0.0
    wind_from_deg: float = 0.0
    leeway: float = 0.03
    disturbance_m_s: float = 0.02
    disturbance_tau_s: float = 120.0
    gps_noise_m: float = 3.0
    dropout: float = 0.01
    outlier: float = 0.002
    thrust_m_s: float | None = None
    passive: bool = False
    period_s: float = 2.0
    dt_s: float = 2.0
    seed: int = 0
    fsync_every: int = 1800  # log lines per fsync (the field default is 30; a simulated hour is 1800 fixes)
    # the world's imperfections (scenario.World; 0 = off, the draws above unchanged when off)
    wind_gust_m_s: float = 0.0       # rms of the wind speed's gusts (Ornstein-Uhlenbeck)
    wind_gust_tau_s: float = 60.0    # their time scale
    gps_correlation_s: float = 0.0   # time scale of the GPS error (AR(1) between fixes; 0 = white)
    thrust_lag_s: float = 0.0        # the thrust vector reaches the command with this time constant
    heading_error_deg: float = 0.0   # rms of each drifter's constant compass error
    inertia_tau_s: float = 0.0       # the drifter's velocity relaxes to its forcing with this time constant
    return_v_center_s: float | None = None  # the controller's return level (ControllerConfig; None: SPEC §6)
    controller: str | None = None    # the controller's automaton (ControllerConfig.automaton; None: its default)

    def __post_init__(self):
        if self.start.tzinfo is None:
            raise ValueError("SimConfig.start must be timezone-aware (UTC)")
        if not self.drifters >= 1:
            raise ValueError(f"drifters must be >= 1, got {self.drifters}")
        if not self.hours > 0:
            raise ValueError(f"hours must be > 0, got {self.hours}")
        k = self.period_s / self.dt_s
        if not (self.dt_s > 0 and abs(k - round(k)) < 1e-9):
            raise ValueError(f"dt_s ({self.dt_s}) must divide period_s ({self.period_s})")
        for name in ("wind_gust_m_s", "gps_correlation_s", "thrust_lag_s", "heading_error_deg", "inertia_tau_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not self.wind_gust_tau_s > 0:
            raise ValueError(f"wind_gust_tau_s must be > 0, got {self.wind_gust_tau_s}")

    @property
    def wind_push(self) -> tuple[float, float]:
        """(east, north) m/s the wind adds: leeway x speed, toward (from + 180°)."""
        to = math.radians(self.wind_from_deg + 180.0)
        s = self.leeway * self.wind_speed_m_s
        return s * math.sin(to), s * math.cos(to)


@dataclass
class SimResult:
    tracks: object  # pandas.DataFrame, one row per drifter per GPS period
    summary: dict
    log_paths: dict = field(default_factory=dict)


def drifter_ids(n: int) -> list[str]:
    """``fsn-01``, ``fsn-02``, ... (the mission numbering of tasks.mission)."""
    return [f"fsn-{k:02d}" for k in range(1, n + 1)]


class Simulation:
    """N drifters stepped together (see module docstring).

    policies: encoded policy files (bytes) — one sequence for every drifter, or a mapping
    drifter id -> sequence (e.g. per path variant of a mission); trusted_keys: the Ed25519
    public key(s) the drifters trust (as for ``decode``); log_dir: the logs go to
    ``<log_dir>/<drifter>/<drifter>-<boot>.jsonl`` (or ``log_dirs[drifter]`` if given)."""

    def __init__(self, flow: Flow, policies, config: SimConfig, *, trusted_keys, log_dir=None,
                 log_dirs: Mapping[str, Path] | None = None, ids: Sequence[str] | None = None,
                 region_id: str | None = None, controller_config: ControllerConfig | None = None):
        self.flow, self.config = flow, config
        self.trusted_keys, self.region_id = trusted_keys, region_id
        self.ids = list(ids) if ids is not None else drifter_ids(config.drifters)
        if len(self.ids) != config.drifters:
            raise ValueError(f"{len(self.ids)} drifter ids for {config.drifters} drifters")
        n = config.drifters
        self.rng = np.random.default_rng(config.seed)
        self.zone = utm_zone(flow.epsg)
        r = config.release_radius_m * np.sqrt(self.rng.uniform(size=n))
        a = self.rng.uniform(0, 2 * np.pi, size=n)
        self.x = config.release[0] + r * np.cos(a)
        self.y = config.release[1] + r * np.sin(a)
        if not np.all(self._in_water(self.x, self.y)):
            raise ValueError(f"release {config.release} (radius {config.release_radius_m} m) is not all in the "
                             f"water of the truth grid; choose --release X,Y[:R] mid-channel")
        self.b = np.zeros((2, n))
        self.heading = np.zeros(n)
        self.thrust = np.zeros(n)
        # the world's imperfections draw from a stream of their own, so the base run's noise is the
        # same with them on or off
        self.world_rng = np.random.default_rng([config.seed, 1])
        self.heading_bias = (config.heading_error_deg * self.world_rng.standard_normal(n)
                             if config.heading_error_deg > 0 else np.zeros(n))
        self.gust = np.zeros(n)                 # m/s added to the wind speed
        self.gps_err = np.zeros((2, n))         # m, the fix error carried between fixes
        self.thrust_vec = np.zeros((2, n))      # m/s east, north actually delivered (thrust lag)
        self.vel = None                         # m/s east, north of the drifter (inertia), set at first step
        self.grounded = np.zeros(n, dtype=bool)
        self.exited = np.zeros(n, dtype=bool)
        self.t = 0.0  # seconds since start
        self.t0 = config.start.astimezone(timezone.utc)
        self._t0_s = self.t0.timestamp()
        self.clock = ManualClock(self.t0, 0.0)
        cc = controller_config or ControllerConfig(period_s=config.period_s, return_v_center_s=config.return_v_center_s,
                                                   **({"automaton": config.controller} if config.controller else {}))
        if config.passive:
            cc = replace(cc, motors_enabled=False)
        self.units: dict[str, OnboardUnit] = {}
        for i in self.ids:
            files = policies[i] if isinstance(policies, Mapping) else policies
            d = Path(log_dirs[i]) if log_dirs else Path(log_dir) / i
            ctl = Controller(self._decode(files), config=cc)
            self.units[i] = OnboardUnit(ctl, RecordingMotors(), self.clock,
                                        FixLogWriter(d, i, fsync_every=config.fsync_every))
        self._rows: list[tuple] = []
        self._closed = False

    # -- policies ---------------------------------------------------------------------------
    def _decode(self, files):
        return [decode(f, trusted_keys=self.trusted_keys, region_id=self.region_id, now=self.t0)
                for f in files]

    def install(self, drifter: str, files) -> None:
        """Replace a drifter's policy set with these encoded files (verified as on board)."""
        self.units[drifter].controller.install(self._decode(files))

    @property
    def controllers(self) -> dict[str, Controller]:
        return {i: u.controller for i, u in self.units.items()}

    @property
    def log_paths(self) -> dict[str, Path]:
        return {i: u.log.path for i, u in self.units.items()}

    @property
    def now(self) -> datetime:
        return self.t0 + timedelta(seconds=self.t)

    # -- physics ----------------------------------------------------------------------------
    def _in_water(self, x, y):
        f = self.flow
        ix = np.floor((x - f.x0) / f.dx).astype(int)
        iy = np.floor((y - f.y0) / f.dy).astype(int)
        ny, nx = f.shape
        inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        out = np.zeros(x.shape, dtype=bool)
        out[inside] = f.water[iy[inside], ix[inside]]
        return out

    def _outside(self, x, y):
        f = self.flow
        ny, nx = f.shape
        return (x < f.x0) | (x >= f.x0 + nx * f.dx) | (y < f.y0) | (y >= f.y0 + ny * f.dy)

    def _w(self, x, y, t):
        return self.flow.velocity(x, y, self._t0_s + t)

    def _velocity(self, x, y, t):
        """The forcing (m/s east, north): water + leeway x wind (gusts included) + thrust + b."""
        u, v = self._w(x, y, t)
        c = self.config
        we, wn = c.wind_push
        if c.wind_gust_m_s > 0:
            to = math.radians(c.wind_from_deg + 180.0)
            we, wn = we + c.leeway * self.gust * math.sin(to), wn + c.leeway * self.gust * math.cos(to)
        if c.thrust_lag_s > 0:
            te, tn = self.thrust_vec
        else:
            h = np.radians(self.heading + self.heading_bias)
            te, tn = self.thrust * np.sin(h), self.thrust * np.cos(h)
        return u + we + te + self.b[0], v + wn + tn + self.b[1]

    def _world(self, dt: float) -> None:
        """Advance the gusts (OU, rms ``wind_gust_m_s``) and the delivered thrust (first order,
        ``thrust_lag_s``) by ``dt`` seconds."""
        c = self.config
        if c.wind_gust_m_s > 0:
            k = math.exp(-dt / c.wind_gust_tau_s)
            self.gust = k * self.gust + c.wind_gust_m_s * math.sqrt(1 - k * k) * self.world_rng.standard_normal(self.gust.shape)
        if c.thrust_lag_s > 0:
            h = np.radians(self.heading + self.heading_bias)
            target = np.vstack([self.thrust * np.sin(h), self.thrust * np.cos(h)])
            self.thrust_vec = target + (self.thrust_vec - target) * math.exp(-dt / c.thrust_lag_s)

    def _physics(self, dt: float) -> None:
        c = self.config
        # bounded OU disturbance
        if c.disturbance_m_s > 0:
            k = math.exp(-dt / c.disturbance_tau_s)
            sd = c.disturbance_m_s * math.sqrt(1 - k * k) / math.sqrt(2.0)
            self.b = k * self.b + sd * self.rng.standard_normal(self.b.shape)
            norm = np.hypot(self.b[0], self.b[1])
            over = norm > c.disturbance_m_s
            self.b[:, over] *= c.disturbance_m_s / norm[over]
        self._world(dt)
        live = ~(self.grounded | self.exited)
        if not live.any():
            self.t += dt
            return
        x, y = self.x[live], self.y[live]
        per_drifter = ("heading", "thrust", "heading_bias", "gust")
        keep = {k: getattr(self, k) for k in per_drifter} | {"b": self.b, "thrust_vec": self.thrust_vec}
        for k in per_drifter:
            setattr(self, k, keep[k][live])
        self.b, self.thrust_vec = self.b[:, live], self.thrust_vec[:, live]
        try:
            u1, v1 = self._velocity(x, y, self.t)
            if c.inertia_tau_s > 0:
                # the drifter's own velocity relaxes to the forcing (exact for a forcing held over dt)
                if self.vel is None:
                    self.vel = np.zeros((2, len(self.ids)))
                    self.vel[:, live] = u1, v1
                k = math.exp(-dt / c.inertia_tau_s)
                old = self.vel[:, live]
                new = np.vstack([u1, v1]) + (old - np.vstack([u1, v1])) * k
                self.vel[:, live] = new
                nxp, nyp = x + 0.5 * dt * (old[0] + new[0]), y + 0.5 * dt * (old[1] + new[1])
            else:
                u2, v2 = self._velocity(x + dt * u1, y + dt * v1, self.t + dt)
                nxp, nyp = x + 0.5 * dt * (u1 + u2), y + 0.5 * dt * (v1 + v2)
        finally:
            for k in per_drifter:
                setattr(self, k, keep[k])
            self.b, self.thrust_vec = keep["b"], keep["thrust_vec"]
        out = self._outside(nxp, nyp)
        dry = ~out & ~self._in_water(nxp, nyp)
        idx = np.flatnonzero(live)
        self.exited[idx[out]] = True
        self.grounded[idx[dry]] = True
        self.x[idx], self.y[idx] = nxp, nyp
        self.t += dt

    # -- on board -------------------------------------------------------------------------------
    def _fixes(self) -> None:
        c = self.config
        n = len(self.ids)
        sd = c.gps_noise_m / math.sqrt(2.0)
        e = sd * self.rng.standard_normal((2, n))
        if c.gps_correlation_s > 0:   # AR(1): the same rms, errors correlated over gps_correlation_s
            rho = math.exp(-c.period_s / c.gps_correlation_s)
            e = rho * self.gps_err + math.sqrt(1 - rho * rho) * e
        self.gps_err = e
        fx = self.x + e[0]
        fy = self.y + e[1]
        jump = self.rng.uniform(size=n) < c.outlier
        if jump.any():
            r = self.rng.uniform(30.0, 100.0, size=int(jump.sum()))
            a = self.rng.uniform(0, 2 * np.pi, size=int(jump.sum()))
            fx[jump] += r * np.cos(a)
            fy[jump] += r * np.sin(a)
        drop = self.rng.uniform(size=n) < c.dropout
        hdop = np.round(self.rng.uniform(0.6, 1.4, size=n), 1)
        sats = self.rng.integers(7, 13, size=n)
        lat, lon = from_utm(fx, fy, self.zone)
        now = self.now
        for k, i in enumerate(self.ids):
            if self.exited[k]:
                continue
            unit = self.units[i]
            if drop[k]:
                cmd = unit.on_idle()
                fix_xy = (np.nan, np.nan)
            else:
                cmd = unit.on_fix(GpsFix(now, float(lat[k]), float(lon[k]), 1, int(sats[k]), float(hdop[k])))
                fix_xy = (fx[k], fy[k])
            if cmd is not None:
                self._command(k, cmd)
            self._rows.append((i, self.t, self.x[k], self.y[k], fix_xy[0], fix_xy[1], unit.controller.mode,
                               self.heading[k] if self.thrust[k] > 0 else np.nan, self.thrust[k],
                               bool(self.grounded[k])))

    def _command(self, k: int, cmd: Command) -> None:
        if cmd.mode == "actuate" and cmd.heading_deg is not None and cmd.thrust > 0:
            self.heading[k] = cmd.heading_deg
            self.thrust[k] = cmd.thrust if self.config.thrust_m_s is None else self.config.thrust_m_s
        else:
            self.thrust[k] = 0.0

    def step(self, dt: float | None = None) -> None:
        """Advance every drifter by ``dt`` seconds (default one GPS period): physics in ``dt_s``
        steps, a GPS fix (and a controller decision) at every multiple of ``period_s``."""
        c = self.config
        dt = c.period_s if dt is None else float(dt)
        end = self.t + dt
        while self.t < end - 1e-9:
            self._physics(min(c.dt_s, end - self.t))
            k = self.t / c.period_s
            if abs(k - round(k)) < 1e-9:
                self.clock.advance(self.t - self.clock.monotonic())
                self._fixes()

    def close(self) -> None:
        """Flush and close every drifter's log (fsync)."""
        if not self._closed:
            for u in self.units.values():
                u.log.close()
            self._closed = True

    def tracks(self):
        """pandas DataFrame: drifter, t_s (s since start), x, y (true, m), fix_x, fix_y (the GPS
        fix, NaN when dropped), mode, heading (deg, NaN unless thrusting), thrust (m/s), grounded."""
        return pd.DataFrame(self._rows, columns=["drifter", "t_s", "x", "y", "fix_x", "fix_y", "mode",
                                                 "heading", "thrust", "grounded"])

    def summary(self) -> dict:
        """Counts over the run: drifters, grounded, exited, fixes (log lines), motor_on (fraction of
        log lines with thrust), failsafe (log lines in failsafe), cycles (drift->actuate switches) and
        switches_per_h (cycles per drifter-hour, over the periods the drifters were in the run)."""
        lines = sum(u.log.seq for u in self.units.values())
        modes = [r[6] for r in self._rows]
        thrusting = sum(1 for r in self._rows if r[8] > 0)
        failsafe = sum(1 for m in modes if m == "failsafe")
        cycles = 0
        prev: dict[str, str] = {}
        for r in self._rows:
            if r[6] == "actuate" and prev.get(r[0]) == "drift":
                cycles += 1
            if r[6] != "failsafe":
                prev[r[0]] = r[6]
        drifter_hours = len(self._rows) * self.config.period_s / 3600.0
        return {"drifters": len(self.ids), "grounded": int(self.grounded.sum()), "exited": int(self.exited.sum()),
                "fixes": int(lines), "motor_on": thrusting / max(1, len(self._rows)), "failsafe": failsafe,
                "cycles": cycles, "switches_per_h": cycles / drifter_hours if drifter_hours else 0.0,
                "hours": self.t / 3600.0}


def default_release(region, grid) -> tuple[float, float]:
    """Mid-channel upstream of the lanes: among the cells every path variant's T_center shares
    (R6 at Walnut Grove; else the first variant's T_center), the one nearest their centroid
    (a cell of the set, so in the water even where the channel bends). Metres, region CRS."""
    layers = rasterize_layers(region, grid)
    masks = [evaluate(v.t_center, layers) for v in region.path_variants.values()]
    common = np.logical_and.reduce(masks)
    m = common if common.any() else masks[0]
    iy, ix = np.nonzero(m)
    cx, cy = grid.x[ix], grid.y[iy]
    k = int(np.argmin((cx - cx.mean()) ** 2 + (cy - cy.mean()) ** 2))
    return float(cx[k]), float(cy[k])


def flow_bearing(flow: Flow, x: float, y: float, when: datetime) -> float:
    """Compass bearing (degrees clockwise from grid north) of the truth flow at (x, y) metres at
    UTC ``when`` — e.g. to set a wind across the channel: ``wind_from_deg = bearing + 90``
    blows toward the left bank, looking downstream."""
    u, v = flow.velocity(np.array([x], dtype=float), np.array([y], dtype=float), when.timestamp())
    return float(np.degrees(np.arctan2(u[0], v[0])) % 360.0)


def summary_line(s: dict) -> str:
    """The CLI's summary line: ``drifters=N grounded=G motor_on=F% fixes=K failsafe=S``."""
    return (f"drifters={s['drifters']} grounded={s['grounded']} motor_on={100 * s['motor_on']:.1f}% "
            f"fixes={s['fixes']} failsafe={s['failsafe']}")


def simulate(flow: Flow, policies, config: SimConfig, *, trusted_keys, log_dir, **kw) -> SimResult:
    """Run a :class:`Simulation` for ``config.hours`` and close the logs."""
    sim = Simulation(flow, policies, config, trusted_keys=trusted_keys, log_dir=log_dir, **kw)
    steps = int(round(config.hours * 3600.0 / config.period_s))
    try:
        for _ in range(steps):
            sim.step()
    finally:
        sim.close()
    return SimResult(sim.tracks(), sim.summary(), sim.log_paths)
