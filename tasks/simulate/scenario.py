"""The scenario layer: the one place a simulated run's world is put together.

A run needs the same few steps whoever asks for it (``driftnav simulate``, the paper's
experiments, the assimilation twin): the day's policy datasets signed the way a deployment would
sign them (here with a throw-away key, so the drifters verify real signatures), the truth flow the
drifters move in, a release, and the fleet run on its assignment (drifter -> path variant). Each
of those is a function here; callers compose them instead of writing the sequence again.

Conventions: metres in the region's CRS, m/s, seconds, UTC datetimes; wind "from" bearings are
meteorological (compass degrees the wind comes from).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from datetime import datetime, timedelta
from pathlib import Path
from typing import Mapping, Sequence

import yaml
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from catalog.atomic import atomic_output
from catalog.hashing import sha256_file
from hardware.policy_file import encode
from tasks.grid import Grid
from tasks.ingest.hydro.run import cache_key, parse_wind, run_path, run_region, run_settings
from tasks.simulate.hil import fly_hil
from tasks.simulate.sim import Flow, SimConfig, SimResult, default_release, load_flow, simulate
from tasks.solve.policy import policy_attrs, read_policy

DEFAULT_RELEASE_RADIUS_M = 20.0
HYDRO_KEYS = {"mesh_m", "hours", "wind", "friction", "tide_lag_min", "discharge_scale"}  # run_region's settings
# CPU minutes for a 28-hour day (29 model hours with the spin-up) at 20 m triangles, and how the
# cost grows as the triangles shrink (cost ~ mesh_m^-HYDRO_COST_EXPONENT): the hydro model v2's
# 20 m day run whole on the quiet machine (2026-12-24, 2 OpenMP threads: 839 CPU-s, 8.5 min wall,
# 279,403 steps) and the 80 m day run whole (42.4 CPU-s, one thread): 4^2.2 = 21 ~ their ratio 20
# (docs/benchmarks.md, "Hydro model", model v2).
# Only for the one-line notice before a run; the run's own stats say what it cost.
HYDRO_CPU_MIN_20M_DAY = 14.0
HYDRO_COST_EXPONENT = 2.2


@dataclass(frozen=True)
class World:
    """What the simulated drifters meet, kept apart from what the shore side knows (SPEC §9).

    ``truth``: the flow they move in — ``"hydro"`` (the default: the region's 2-D shallow-water
    run of the day, :mod:`tasks.ingest.hydro`, at the region's ``hydro`` settings unless ``hydro``
    here overrides them; an independent model, not the forecast), ``"forecast"`` (the very
    forecast the policies were solved for: truth = forecast, the old behaviour), or a path to any
    file ingest reads. The wind they meet: ``wind_m_s`` from ``wind_from_deg``
    (meteorological, compass degrees; None for either: the experiment's or the command's own), gusts of rms
    ``wind_gust_m_s`` over ``wind_gust_tau_s``; the wind the shore knows: ``wind_forecast_m_s`` /
    ``wind_forecast_from_deg`` (None: the true wind). ``leeway`` (fraction of the wind speed),
    GPS noise (m rms) with its correlation time (s), the thrust's lag (s) and a compass error
    (deg rms per drifter), the drifter's inertia (s). Everything the controller, the thresholds
    and the tide windows use comes from the forecast side, never from here."""

    truth: str = "hydro"
    wind_m_s: float | None = None
    wind_from_deg: float | None = None
    wind_forecast_m_s: float | None = None
    wind_forecast_from_deg: float | None = None
    wind_gust_m_s: float = 0.0
    wind_gust_tau_s: float = 60.0
    leeway: float = 0.03
    gps_noise_m: float = 3.0
    gps_correlation_s: float = 0.0
    thrust_lag_s: float = 0.0
    heading_error_deg: float = 0.0
    inertia_tau_s: float = 0.0
    hydro: dict = field(default_factory=dict)

    @classmethod
    def from_mapping(cls, d: Mapping | None, *, source: str = "scenario") -> "World":
        """A World from a mapping (a YAML ``scenario:`` section); an unknown key or a bad value is
        one ``ValueError`` naming it."""
        d = dict(d or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"{source}: unknown key(s) {unknown}; known: {sorted(known)}")
        try:
            w = cls(**d)
            for f in fields(cls):
                v = getattr(w, f.name)
                if f.name not in ("truth", "hydro") and v is not None and not (isinstance(v, (int, float)) and v >= 0):
                    raise ValueError(f"{f.name} must be a number >= 0, got {v!r}")
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{source}: {exc}") from None
        if not isinstance(w.hydro, Mapping):
            raise ValueError(f"{source}: hydro must be a mapping of the hydro run's settings, got {w.hydro!r}")
        bad = sorted(set(w.hydro) - HYDRO_KEYS)
        if bad:
            raise ValueError(f"{source}: unknown hydro setting(s) {bad}; known: {sorted(HYDRO_KEYS)}")
        return w

    @classmethod
    def load(cls, path) -> "World":
        """A World from a YAML file: its ``scenario:`` section, or the whole file."""
        try:
            raw = yaml.safe_load(Path(path).read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f"cannot read the scenario {path}: {exc} (--scenario)") from None
        if not isinstance(raw, Mapping):
            raise ValueError(f"scenario {path}: expected a mapping of world settings (--scenario)")
        return cls.from_mapping(raw.get("scenario", raw), source=f"scenario {path}")

    def forecast_wind(self, wind_m_s: float, wind_from_deg: float) -> tuple[float, float]:
        """(speed m/s, from deg) of the wind the shore side knows, given the true one."""
        speed = wind_m_s if self.wind_forecast_m_s is None else self.wind_forecast_m_s
        frm = wind_from_deg if self.wind_forecast_from_deg is None else self.wind_forecast_from_deg
        return float(speed), float(frm)

    def wind_error(self, wind_m_s: float, wind_from_deg: float) -> tuple[float, float]:
        """(true - forecast speed m/s, true - forecast direction deg in [-180, 180))."""
        speed, frm = self.forecast_wind(wind_m_s, wind_from_deg)
        return wind_m_s - speed, (wind_from_deg - frm + 180.0) % 360.0 - 180.0

    def sim_fields(self) -> dict:
        """The :class:`~tasks.simulate.sim.SimConfig` fields this world sets besides the wind's speed
        and direction, which the caller resolves (its own default where the world leaves them)."""
        return dict(leeway=self.leeway, gps_noise_m=self.gps_noise_m, wind_gust_m_s=self.wind_gust_m_s,
                    wind_gust_tau_s=self.wind_gust_tau_s, gps_correlation_s=self.gps_correlation_s,
                    thrust_lag_s=self.thrust_lag_s, heading_error_deg=self.heading_error_deg,
                    inertia_tau_s=self.inertia_tau_s)


def hydro_settings(world: World) -> dict:
    """The world's ``hydro`` settings as :func:`tasks.ingest.hydro.run.run_region` takes them: the
    wind on the water is the world's true wind (speed m/s from compass degrees) unless
    ``hydro.wind`` (``"SPEED@FROM_DEG"``) names one; a true wind without a direction is refused
    (the drifters would meet each experiment's own direction, the water another)."""
    settings = dict(world.hydro)
    if "wind" not in settings and world.wind_m_s:
        if world.wind_from_deg is None:
            raise ValueError("scenario: wind_m_s without wind_from_deg: the hydro truth's water needs the wind's "
                             "direction (scenario key wind_from_deg, or hydro.wind: SPEED@FROM_DEG)")
        settings["wind"] = (float(world.wind_m_s), float(world.wind_from_deg))
    elif "wind" in settings and isinstance(settings["wind"], str):
        settings["wind"] = parse_wind(settings["wind"])
    return settings


def hydro_minutes(settings: Mapping, spinup_s: float) -> float:
    """Rough CPU minutes of one core for a hydro run with resolved ``settings``
    (:func:`tasks.ingest.hydro.run.run_settings`: ``mesh_m`` metres, ``hours``) and the region's
    spin-up (s): the measured 20 m day scaled by model time and by mesh_m^-HYDRO_COST_EXPONENT
    (triangles ~ mesh_m^-2, and the time step shrinks with the smallest triangle)."""
    model_h = float(settings["hours"]) + float(spinup_s) / 3600.0
    return HYDRO_CPU_MIN_20M_DAY * model_h / 29.0 * (20.0 / float(settings["mesh_m"])) ** HYDRO_COST_EXPONENT


def hydro_truth(world: World, region, date: str, *, out_dir, echo=None) -> Path:
    """The ``.sww`` of the region's 2-D shallow-water run for local day ``date`` with the world's
    ``hydro`` settings (:func:`hydro_settings`), run once and cached by its inputs under
    ``out_dir`` (:func:`tasks.ingest.hydro.run.run_region`). ``echo``: called with one line before
    the model has to run (not when the run is cached), so a caller can say why it waits."""
    settings = hydro_settings(world)
    if echo is not None:
        resolved = run_settings(region, **settings)
        if not run_path(out_dir, region.region_id, date, cache_key(region, date, resolved)).is_file():
            minutes = hydro_minutes(resolved, region.hydro.spinup_s)
            echo(f"running the hydro truth for {region.region_id} {date} at {resolved['mesh_m']:g} m, "
                 f"~{max(1, round(minutes))} min, cached for later runs")
    return Path(run_region(region, date, out_dir=out_dir, **settings)["path"])


def world_fields(world: World, *, truth_name: str, forecast_name: str, wind_m_s: float, wind_from_deg: float) -> str:
    """The fields every experiment line ends with: ``truth=… forecast=… wind_error=S@DEG`` (the
    true wind minus the one the shore knew, m/s and degrees)."""
    ds, dd = world.wind_error(wind_m_s, wind_from_deg)
    return f"truth={truth_name} forecast={forecast_name} wind_error={ds:g}@{dd:g}"


@dataclass(frozen=True)
class Signed:
    """The signed policy files of a run, per path variant (one file per tide phase), and the
    public key the drifters trust."""

    files: dict
    public_key: Ed25519PublicKey


def throwaway_key() -> Ed25519PrivateKey:
    """A fresh Ed25519 key for one run: never written anywhere."""
    return Ed25519PrivateKey.generate()


def sign(datasets: Mapping[str, Sequence], *, created: datetime, expires: datetime,
         key: Ed25519PrivateKey | None = None, v_shore_threshold_s: float | None = None,
         v_center_threshold_s: float | None = None, version: int = 1) -> Signed:
    """variant -> policy datasets (``tasks.solve.policy.read_policy``) packed into signed policy
    files, ``created``/``expires`` UTC. Thresholds (seconds) given here are re-stamped on the
    datasets before signing: the V maps do not depend on them (SPEC §6 only classifies L and D
    with them), so a threshold study needs no new solve; the header then carries the thresholds
    the controller uses."""
    key = key or throwaway_key()
    files = {}
    for variant, dss in datasets.items():
        out = []
        for ds in dss:
            if v_shore_threshold_s is not None:
                ds.attrs["v_shore_threshold_s"] = float(v_shore_threshold_s)
            if v_center_threshold_s is not None:
                ds.attrs["v_center_threshold_s"] = float(v_center_threshold_s)
            out.append(encode(ds, signing_key=key, policy_version=version, expires=expires, created=created))
        files[variant] = out
    return Signed(files, key.public_key())


def truth(path, region, *, resolution: float | None = None) -> Flow:
    """The flow the simulated drifters move in, read from any format ingest reads (a forecast,
    an analysis, a model run) onto the region's grid (see :func:`tasks.simulate.sim.load_flow`)."""
    return load_flow(path, region=region, resolution=resolution)


def release(region, grid: Grid, point: tuple[float, float] | None = None,
            radius_m: float | None = None) -> tuple[tuple[float, float], float]:
    """((x, y), radius) of the release disk in metres: ``point`` if given, else mid-channel
    upstream of the lanes (:func:`tasks.simulate.sim.default_release`); radius default 20 m."""
    xy = point if point is not None else default_release(region, grid)
    return (float(xy[0]), float(xy[1])), DEFAULT_RELEASE_RADIUS_M if radius_m is None else float(radius_m)


def fly(flow: Flow, signed: Signed, assignment: Mapping[str, str], config: SimConfig, *, log_dir,
        region_id: str) -> SimResult:
    """Run the fleet: every drifter of ``assignment`` (drifter id -> path variant) carries its
    variant's signed files, trusts ``signed.public_key`` and runs the real on-board code in
    ``flow`` for ``config.hours``; logs under ``log_dir/<drifter>/``."""
    ids = list(assignment)
    if config.drifters != len(ids):
        raise ValueError(f"SimConfig.drifters ({config.drifters}) differs from the assignment's {len(ids)} drifters")
    return simulate(flow, {i: signed.files[assignment[i]] for i in ids}, config, trusted_keys=[signed.public_key],
                    log_dir=Path(log_dir), ids=ids, region_id=region_id)


def validity(start: datetime, hours: float, *, before: timedelta = timedelta(hours=1),
             after: timedelta = timedelta(days=1)) -> tuple[datetime, datetime]:
    """(created, expires) UTC for the files of a run from ``start`` for ``hours``: created
    ``before`` the start, expiring ``after`` its end, so any day works (nothing fixed in time)."""
    return start - before, start + timedelta(hours=hours) + after


def day_policy_files(policy_dir, region_id: str, variant: str, resolution: float) -> list[Path]:
    """The day's policy netCDFs of one variant at ``resolution`` metres in ``policy_dir``: one per
    tide phase (the newest where a phase was solved more than once, e.g. with other thresholds)."""
    best: dict[str, Path] = {}
    for p in sorted(Path(policy_dir).glob(f"policy_{region_id}_{variant}_*.nc"), key=lambda q: q.stat().st_mtime):
        try:
            attrs = policy_attrs(read_policy(p))
        except ValueError:
            continue
        if abs(attrs.grid.dx - resolution) > 1e-9 or attrs.variant != variant:
            continue
        best[attrs.phase] = p
    return [best[k] for k in sorted(best)]


def lineage_truth(policy_paths: Sequence[Path], cache_dir) -> Path | None:
    """The forecast file the policies were built from: the file under ``cache_dir`` whose
    SHA-256 is the policies' ``provenance.forecast_sha256`` (forecast cache index first, then
    the synthetic and assimilated files), or None when it is not there any more."""
    shas = {json.loads(read_policy(p).attrs.get("provenance", "{}")).get("forecast_sha256") for p in policy_paths}
    shas.discard(None)
    shas.discard("")
    if len(shas) != 1:
        return None
    (want,) = shas
    cache = Path(cache_dir)
    index = cache / "forecasts" / "index.json"
    if index.is_file():
        for entry in json.loads(index.read_text()).values():
            p = Path(entry.get("path", ""))
            p = p if p.is_absolute() else cache / "forecasts" / p
            if entry.get("sha256") == want and p.is_file():
                return p
    for p in sorted(cache.rglob("*.nc")):
        if sha256_file(p) == want:
            return p
    return None


def run_day(region, policy_paths: Mapping[str, Sequence[Path]], assignment: Mapping[str, str], truth_path, out, *,
            hours: float, start: datetime | None = None, point=None, radius_m: float | None = None,
            wind_m_s: float = 0.0, wind_from_deg: float = 0.0, passive: bool = False, seed: int = 0,
            world: World | None = None, thrust_m_s: float | None = None, hil_rate: float | None = None) -> dict:
    """``driftnav simulate``'s run: sign the day's policies (variant -> netCDF paths), read the
    truth, release the fleet (default: mid-channel upstream of the lanes) at ``start`` (default:
    the first policy window), fly it for ``hours``, and write ``out/tracks.parquet``,
    ``out/summary.json`` and the logs ``out/logs/<drifter>/``; ``world``: GPS, gusts, thrust lag,
    compass error, inertia of the drifters (:class:`World`; its wind and truth are the caller's to
    resolve); ``thrust_m_s``: the motors' real speed (m/s; None: what the policies command);
    ``hil_rate``: fly real ``driftnav onboard`` processes instead, their clocks this many times
    faster than real time (:mod:`tasks.simulate.hil`; state folders and logs in ``out/hil/``).
    Returns the summary dict."""
    datasets = {v: [read_policy(p) for p in fs] for v, fs in policy_paths.items()}
    every = [policy_attrs(ds) for dss in datasets.values() for ds in dss]
    t0 = start or min(w[0] for a in every for w in a.windows)
    (rx, ry), rr = release(region, Grid.from_attrs(next(iter(datasets.values()))[0].attrs), point, radius_m)
    created, expires = validity(t0, hours)
    signed = sign(datasets, created=created, expires=expires)
    flow = truth(truth_path, region)
    conf = SimConfig(start=t0, hours=hours, drifters=len(assignment), release=(rx, ry), release_radius_m=rr,
                     wind_speed_m_s=wind_m_s, wind_from_deg=wind_from_deg, passive=passive, seed=seed,
                     thrust_m_s=thrust_m_s, **(world or World()).sim_fields())
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if hil_rate is None:
        result = fly(flow, signed, assignment, conf, log_dir=out / "logs", region_id=region.region_id)
    else:
        result = fly_hil(flow, signed, assignment, conf, out=out, region_id=region.region_id, rate=hil_rate)
    with atomic_output(out / "tracks.parquet") as tmp:
        result.tracks.to_parquet(tmp, index=False)
    variants = sorted(set(assignment.values()))
    s = {**result.summary, "start": t0.isoformat(), "release": [rx, ry], "wind": [wind_m_s, wind_from_deg],
         "passive": passive, "seed": seed, "thrust_m_s": thrust_m_s,
         "variants": {v: sum(1 for a in assignment.values() if a == v) for v in variants},
         "policies": {v: [str(p) for p in fs] for v, fs in policy_paths.items()}, "truth": str(truth_path)}
    with atomic_output(out / "summary.json") as tmp:
        Path(tmp).write_text(json.dumps(s, indent=1, sort_keys=True, default=str))
    return result.summary
