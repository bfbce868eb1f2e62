"""``run_region``: one ANUGA run of a region's day, cached by its inputs.

The world it builds (units: m, m/s, m³/s, s; times UTC):
- domain: the water layer within the region bounds (``mesh``), triangles of about ``mesh_m``;
- bed: the region's ``hydro.reaches`` cross sections (``settings``, ``bathymetry``);
- inflow sections (``synthetic.sections`` with ``outflow_share`` < 0): the discharge
  −share · scale · Q_total(t − lag) of ``tasks.ingest.synthetic.discharge`` (river plus its M2/S2
  tide, which reverses it), through :class:`forcing.DischargeBoundary`;
- outflow sections (share > 0): the harmonic stage ``hydro.tide`` at t − lag plus the friction
  head of each channel's continuation beyond the region (``hydro.continuation_m``,
  :class:`forcing.TideBoundary`). The share of each outflow is NOT imposed: the split at a fork
  is what the channels' conveyance makes of it, which is why the reaches' depths are calibrated
  to the configured share (docs/hydro.md);
- gates: the region's water polygon ends at a closed gate (Walnut Grove: the Delta Cross
  Channel), which is a wall of the mesh like every bank;
- wind: uniform, steady, ``(speed, from_deg)`` compass bearing it blows FROM.

The file is ``<out_dir>/hydro/<region_id>/<date>/hydro-<key>.sww`` where ``key`` hashes every
input (region config and layers by content, the day, span, settings, HYDRO_VERSION and ANUGA's version):
a second call with the same inputs returns the file without running.
"""

from __future__ import annotations

import hashlib
import json
import math
from datetime import datetime, timezone
from importlib.metadata import version
from pathlib import Path

from catalog.hashing import sha256_file
from tasks.ingest.hydro.bathymetry import depth_at
from tasks.ingest.hydro.mesh import domain_polygon
from tasks.ingest.layers import read_layer
from tasks.ingest.synthetic import discharge
from tasks.ingest.tides import day_window

HYDRO_VERSION = "2"  # 2: mean edge = mesh_m (mesh.MAX_AREA_PER_MESH_M2); bump when the model built from the same inputs changes
START_OFFSET_H = -2.0  # the run starts 2 h before local midnight, like the synthetic forecast


def wind_vector(speed_m_s: float, from_deg: float) -> tuple[float, float]:
    """(east, north) m/s toward which a wind of ``speed_m_s`` from compass bearing ``from_deg``
    blows."""
    to = math.radians(from_deg + 180.0)
    return speed_m_s * math.sin(to), speed_m_s * math.cos(to)


def parse_wind(spec: str | None) -> tuple[float, float] | None:
    """``"SPEED@FROM_DEG"`` (m/s, compass degrees the wind blows from) -> (speed, from_deg)."""
    if spec in (None, ""):
        return None
    try:
        speed, frm = (float(p) for p in str(spec).split("@"))
    except ValueError:
        raise ValueError(f"--wind must be SPEED@FROM_DEG (m/s @ compass degrees), got {spec!r}") from None
    if not (math.isfinite(speed) and speed >= 0 and math.isfinite(frm)):
        raise ValueError(f"--wind must be SPEED@FROM_DEG with SPEED >= 0, got {spec!r}")
    return speed, frm % 360.0


def run_settings(region, *, mesh_m=None, hours=28.0, wind=None, friction=None,
                 tide_lag_min=0.0, discharge_scale=1.0) -> dict:
    """The settings of one run: the region's ``hydro`` defaults with the given overrides,
    validated (ValueError names the flag)."""
    hs = region.hydro
    if hs is None:
        raise ValueError(f"region {region.region_id!r} has no 'hydro' section (cross sections, tide): "
                         "add one to the region config (see docs/hydro.md)")
    if region.synthetic is None:
        raise ValueError(f"region {region.region_id!r} has no 'synthetic' section: its sections and "
                         "river discharge drive the hydro model (region config key 'synthetic')")
    if region.bounds is None:
        raise ValueError(f"region {region.region_id!r} has no 'bounds': the model domain is the water "
                         "within them (region config key 'bounds')")
    checks = (("--mesh-m", mesh_m if mesh_m is not None else hs.mesh_m, lambda v: v > 0),
              ("--hours", hours, lambda v: v > 0),
              ("--friction", friction if friction is not None else hs.friction_n, lambda v: v > 0),
              ("--tide-lag", tide_lag_min, lambda v: True),
              ("--discharge-scale", discharge_scale, lambda v: v >= 0))
    for flag, v, ok in checks:
        if not (isinstance(v, (int, float)) and math.isfinite(v) and ok(v)):
            raise ValueError(f"{flag} must be a {'finite number' if flag == '--tide-lag' else 'positive number'}, got {v!r}")
    speed, frm = wind if wind is not None else (0.0, 0.0)
    return {"mesh_m": float(mesh_m if mesh_m is not None else hs.mesh_m), "hours": float(hours),
            "friction_n": float(friction if friction is not None else hs.friction_n),
            "wind_speed_m_s": float(speed), "wind_from_deg": float(frm),
            "tide_lag_min": float(tide_lag_min), "discharge_scale": float(discharge_scale)}


def cache_key(region, date: str, settings: dict) -> str:
    """sha256 of every input of the run (region config and layers by content)."""
    payload = {"hydro_version": HYDRO_VERSION, "anuga": version("anuga"), "date": str(date),
               "region_config": sha256_file(region.source_path) if region.source_path else repr(region),
               "layers": sha256_file(region.layers_path), "settings": settings}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def run_path(out_dir, region_id: str, date: str, key: str) -> Path:
    return Path(out_dir) / "hydro" / region_id / str(date) / f"hydro-{key[:16]}.sww"


def _iso(t: float) -> str:
    return datetime.fromtimestamp(t, timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def run_region(region, date: str, *, out_dir, threads: int | None = None, **overrides) -> dict:
    """Run (or find in the cache) the hydro model of ``region`` for local day ``date``.

    ``overrides``: ``mesh_m``, ``hours``, ``wind`` ((speed m/s, from_deg) or None),
    ``friction``, ``tide_lag_min``, ``discharge_scale`` (see :func:`run_settings`). Returns
    {"path", "key", "cached", "settings", "time_start", "time_end" (UTC ISO), and, when it ran,
    "stats" ({"steps", "wall_s", "n_triangles", "volume_m3"})}."""
    from tasks.ingest.hydro import model  # ANUGA (compiled, ~1 s import): only when a run is needed

    settings = run_settings(region, **overrides)
    key = cache_key(region, date, settings)
    path = run_path(out_dir, region.region_id, date, key)
    start, _ = day_window(date, region.timezone)
    t_start = start.timestamp() + START_OFFSET_H * 3600.0
    t_end = t_start + settings["hours"] * 3600.0
    result = {"path": str(path), "key": key, "settings": settings, "time_start": _iso(t_start),
              "time_end": _iso(t_end)}
    if path.is_file():
        return {**result, "cached": True}
    domain, dp = build_model(region, settings, t_start, threads=threads)
    stats = model.evolve_to_sww(domain, path, t_start=t_start, t_end=t_end,
                                output_step_s=region.hydro.output_step_s,
                                attrs={"driftnav_crs": region.crs, "driftnav_region": region.region_id,
                                       "driftnav_date": str(date), "driftnav_cache_key": key,
                                       "driftnav_settings": settings, "driftnav_hydro_version": HYDRO_VERSION})
    return {**result, "cached": False, "stats": stats}


def build_model(region, settings: dict, t_start: float, *, threads: int | None = None):
    """The region's ANUGA domain for ``settings`` (:func:`run_settings`), its clock at the start
    of the spin-up before ``t_start`` (s since 1970 UTC), forcing attached; and its
    :class:`mesh.DomainPolygon`. Shared by :func:`run_region`, the tests and the benchmark."""
    from tasks.ingest.hydro import model  # ANUGA (compiled, ~1 s import): only when a model is built

    hs, syn = region.hydro, region.synthetic
    water = read_layer(region.layers_path, region.water_layer, region.crs).union_all()
    dp = domain_polygon(water, region.bounds, syn.sections, mesh_m=settings["mesh_m"])
    lag = settings["tide_lag_min"] * 60.0
    scale = settings["discharge_scale"]
    inflow = {n: (lambda t, f=-share: f * scale * float(discharge(syn, [t - lag])[0]))
              for n, share in dp.sections.items() if share < 0}
    stage = {n: (lambda t: hs.stage(t - lag)) for n, share in dp.sections.items() if share > 0}
    if not inflow or not stage:
        raise ValueError("the hydro model needs at least one inflow (outflow_share < 0) and one outflow "
                         "section (region config key 'synthetic.sections')")
    model.set_threads(threads)
    t0 = t_start - hs.spinup_s
    domain = model.make_domain(dp, lambda x, y: depth_at(x, y, dp.banks, hs.reaches) - hs.mean_stage_m,
                               mesh_m=settings["mesh_m"], friction_n=settings["friction_n"],
                               initial_stage=hs.stage(t0 - lag), t0=t0)
    unknown = sorted(set(dict(hs.continuation_m)) - set(stage))
    if unknown:
        raise ValueError(f"region config key 'hydro.continuation_m': {unknown} are not outflow sections "
                         f"(have {sorted(stage)})")
    model.set_forcing(domain, inflow=inflow, stage=stage,
                      wind=wind_vector(settings["wind_speed_m_s"], settings["wind_from_deg"]),
                      ramp=(t0, t_start) if hs.spinup_s > 0 else None,
                      continuation=dict(hs.continuation_m), friction_n=settings["friction_n"])
    return domain, dp


def register_run(cat, region, result: dict, *, flow_run_id: str | None = None) -> str:
    """Register the run's ``.sww`` as kind ``hydro_run`` with lineage to the region config and
    layers, in one catalog transaction; return its id. ``cat``: a ``catalog.Catalog``."""
    from tasks.lineage import code_version  # imports the solver package (numba, ~2 s): only to register

    common = {"region": region.region_id, "crs": region.crs, "flow_run_id": flow_run_id,
              "code_version": code_version()}
    with cat.batch() as batch:
        cfg = batch.register(region.source_path, "config", **common, properties={"what": "region config"})
        layers = batch.register(region.layers_path, "layers", bbox=region.bounds, **common,
                                properties={"what": "GIS layers (GeoPackage)"})
        return batch.register(result["path"], "hydro_run", bbox=region.bounds,
                              time_start=result["time_start"], time_end=result["time_end"], **common,
                              derived_from=[cfg, layers],
                              properties={"cache_key": result["key"], **result["settings"],
                                          "model": f"anuga {version('anuga')}"})
