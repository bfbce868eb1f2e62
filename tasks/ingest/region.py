"""A region: its GIS layers, CRS, grid, path variants, tide phases, forecast source, policy and
synthetic-forecast settings, loaded from one YAML file. Nothing downstream knows which region
it is: a second region is a second GeoPackage and a second YAML file.

Units: metres (projected CRS), m/s, m³/s, seconds; times UTC (``timezone`` only fixes the
operational day and schedules).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

import yaml
from pyproj import CRS

from hardware.geodesy import utm_zone
from tasks.assimilate.windage import parse_wind
from tasks.grid import Grid
from tasks.ingest import expressions
from tasks.ingest.hydro.settings import HydroSettings, parse_hydro
from tasks.ingest.lanes import derived_layer_names, derived_variant_expressions
from tasks.ingest.layers import list_layers
from tasks.ingest.tides import parse_time_spec
from tasks.ingest.units import speed_unit_factor
from tasks.vocab import PathVariant, PolicyParams

DATA_DIR = Path(__file__).with_name("data")


def default_region_path() -> Path:
    """The embedded Walnut Grove fork region config: the real junction (channel course from
    DWR's DETAW subareas; see ``data/make_walnut_grove.py``)."""
    return DATA_DIR / "walnut_grove.yaml"


def stylised_region_path() -> Path:
    """The stylised Walnut Grove fork (straight reaches, constant widths): the small test region
    whose simple geometry tests can reason about by hand."""
    return DATA_DIR / "walnut_grove_stylised.yaml"


@dataclass(frozen=True)
class ForecastSettings:
    """Where the flow forecast comes from (``url`` None -> the synthetic generator), what to
    assume where a model file is silent (``crs``, ``units``, ``variables`` = (u, v) names), and
    its quality control (``tasks.ingest.qc``): plausible maximum speed and spike size (m/s),
    whether NaN cells and implausible values may be repaired, whether a forecast covering part
    of the day builds the phases it covers. Add a key: a field here and a line in
    :func:`_forecast`."""

    url: str | None = None
    format: str = "auto"
    allow_nan_repair: bool = False
    sha256: str | None = None
    crs: str | None = None
    units: str | None = None
    variables: tuple[str, str] | None = None
    max_speed_m_s: float = 5.0
    spike_m_s: float | None = 2.0
    allow_speed_repair: bool = False
    refuse_spikes: bool = False   # QARTOD: a spatial spike is "suspect" (warned); true: refused like a gross-range fail
    allow_partial_day: bool = False
    max_repair_fraction: float = 0.01
    assimilate: bool = False  # correct the forecast with the latest analysis (tasks.assimilate.feedback)


@dataclass(frozen=True)
class TidePhaseSettings:
    """Either ``count`` equal windows over the day, or explicit ``times`` (local ``HH:MM`` or
    ISO datetimes with offset) with optional ``names``.

    With ``count``, ``rule`` says how the windows are made: ``clock`` (equal windows) or
    ``tide`` (stages of the along-channel flow at ``section``: a ``synthetic.sections`` name or
    a point (x, y) or a line ((x1, y1), (x2, y2)) across the channel in the region CRS; default
    the synthetic main inflow section; see
    tasks/ingest/tides.py). ``flood_bearing_deg``: compass bearing of flood at the section
    (default: against the mean flow). A tide phase whose headway ā − b̄ − δ is at most
    ``min_headway_m_s`` (m/s) is halved, up to ``max_splits`` times."""

    count: int | None = None
    times: tuple[str, ...] | None = None
    names: tuple[str, ...] | None = None
    rule: str = "clock"
    section: str | tuple | None = None
    flood_bearing_deg: float | None = None
    min_headway_m_s: float = 0.05
    max_splits: int = 3


@dataclass(frozen=True)
class TidalConstituent:
    amplitude_m3s: float
    phase_deg: float


@dataclass(frozen=True)
class OpenSection:
    """An open boundary section of the water; ``at`` (x, y) m is a point on/near it;
    ``outflow_share``: the fraction of Q_total leaving (+) or entering (−). On the grid edge
    for ``flow: streamfunction``; anywhere on the water's boundary for ``flow: potential``,
    where ``width_m`` (m) is its length: the boundary faces within width_m / 2 + one model cell
    of ``at`` are its open faces."""

    name: str
    at: tuple[float, float]
    outflow_share: float
    width_m: float | None = None


@dataclass(frozen=True)
class SyntheticSettings:
    """Settings of the synthetic REALM stand-in (tasks/ingest/synthetic.py)."""

    river_discharge_m3s: float
    m2: TidalConstituent
    s2: TidalConstituent
    depth_m: float
    model_resolution_m: float
    sections: tuple[OpenSection, ...]
    flow: str = "streamfunction"  # streamfunction (sections on the grid edge) | potential (a network)


@dataclass(frozen=True)
class LaneSettings:
    """Lanes derived from the water (``lanes`` in the region config; tasks/ingest/lanes.py):
    ``branches`` variant -> the open sections it travels between, ``sections`` name -> (x, y)
    m (default: ``synthetic.sections``' points), centre strip and bank band widths (m)."""

    branches: dict
    sections: dict
    centre_width_m: float = 20.0
    bank_width_m: float = 15.0


@dataclass(frozen=True)
class TileSettings:
    """``policy.tiles`` in the region config: the daily and mission flows solve the region's
    policies in water-only tiles (docs/tiles.md) of ``tile`` × ``tile`` cells with a ``halo`` of
    cells around each, instead of one whole grid. For a network region, whose bounding raster
    is mostly land; a junction-sized region solves faster whole (docs/tiles.md, Cost)."""

    tile: int = 128
    halo: int = 72

    def to_dict(self) -> dict:
        return {"tile": self.tile, "halo": self.halo}


@dataclass(frozen=True)
class CheckSettings:
    """Shares (0..1) of a path's water above which a policy is warned about before it ships
    (``checks`` in the region config; tasks/solve/checks.py): ``max_unreachable_share`` of the
    water from which the centre cannot be reached (V_center = inf), ``max_danger_share`` of the
    water inside the danger region D."""

    max_unreachable_share: float = 0.10  # Walnut Grove: at most 3 % of its path water at 20 m cells
    max_danger_share: float = 0.90       # Walnut Grove: 61-73 % of its path water in D at 20 m cells

    def to_dict(self) -> dict:
        return {"max_unreachable_share": self.max_unreachable_share, "max_danger_share": self.max_danger_share}


@dataclass(frozen=True)
class RegionConfig:
    region_id: str
    name: str
    crs: str
    layers_path: Path
    water_layer: str
    obstacle_layers: tuple[str, ...]
    lane_layers: tuple[str, ...]
    resolution_m: float
    bounds: tuple[float, float, float, float] | None
    bounds_margin_m: float
    path_variants: dict[str, PathVariant]
    tide_phases: TidePhaseSettings
    timezone: str
    forecast: ForecastSettings
    policy: PolicyParams
    synthetic: SyntheticSettings | None
    checks: CheckSettings = field(default_factory=CheckSettings)
    lanes: LaneSettings | None = None
    branch_sections: dict | None = None   # variant -> the open section its branch leaves by
    hydro: HydroSettings | None = None  # the ANUGA truth model's assumptions (tasks/ingest/hydro)
    source_path: Path | None = field(default=None, compare=False)
    wind_forecast: tuple[float, float] | None = None  # policy.wind_forecast: (m/s, from compass deg); None: calm
    tiles: TileSettings | None = None  # policy.tiles: the flows' tiled path (None: whole grids)

    @property
    def layer_names(self) -> tuple[str, ...]:
        """Every layer the region uses: water, obstacles, lanes."""
        return (self.water_layer, *self.obstacle_layers, *self.lane_layers)

    @classmethod
    def load(cls, path: str | Path) -> "RegionConfig":
        """Load and validate a region YAML; relative paths resolve against its folder.
        ValueError names the bad key."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"region config {str(path)!r} does not exist")
        try:
            data = yaml.safe_load(path.read_text())
        except yaml.YAMLError as exc:
            raise ValueError(f"region config {str(path)!r} is not valid YAML: {exc}") from None
        return cls.from_dict(data, base_dir=path.parent, source_path=path.resolve())

    @classmethod
    def from_dict(cls, data: dict, *, base_dir: str | Path = ".", source_path: Path | None = None) -> "RegionConfig":
        """Validate a parsed config mapping (see :meth:`load`)."""
        if not isinstance(data, dict):
            raise ValueError("region config must be a mapping of keys to values")
        known = {f.name for f in fields(cls)} - {"source_path", "wind_forecast", "tiles"}   # both under policy
        _no_unknown(data, known, "region config")
        for key in ("region_id", "crs", "layers_path", "water_layer"):
            if key not in data:
                raise ValueError(f"region config: missing required key {key!r}")
        region_id = _str(data, "region_id", "region config")
        if not region_id.replace("_", "").replace("-", "").isalnum():
            raise ValueError(f"region config key 'region_id' must be letters, digits, '_' or '-', got {region_id!r}")
        crs = _crs(data["crs"])
        layers_path = Path(_str(data, "layers_path", "region config"))
        if not layers_path.is_absolute():
            layers_path = (Path(base_dir) / layers_path).resolve()

        try:
            available = list_layers(layers_path)
        except ValueError as exc:
            raise ValueError(f"region config key 'layers_path': {exc}") from None
        water = _str(data, "water_layer", "region config")
        obstacles = _str_list(data.get("obstacle_layers", []), "obstacle_layers")
        if "lane_layers" in data:
            lanes = _str_list(data["lane_layers"], "lane_layers")
        else:
            lanes = tuple(n for n in available if n != water and n not in obstacles)
        for key, names in (("water_layer", (water,)), ("obstacle_layers", obstacles), ("lane_layers", lanes)):
            for n in names:
                if n not in available:
                    raise ValueError(f"region config key {key!r}: layer {n!r} not in {str(layers_path)!r} (have {available})")
        all_layers = (water, *obstacles, *lanes)
        if len(set(all_layers)) != len(all_layers):
            raise ValueError(f"region config: a layer is listed twice among water/obstacle/lane layers: {all_layers}")
        synthetic = _synthetic(data["synthetic"]) if data.get("synthetic") is not None else None
        derived = _lanes(data["lanes"], synthetic) if data.get("lanes") is not None else None
        if derived is not None:
            if data.get("path_variants"):
                raise ValueError("region config: give either 'lanes' (derived from the water) or "
                                 "'path_variants' (drawn lanes), not both")
            data = {**data, "path_variants": derived_variant_expressions(derived.branches)}
            all_layers = (*all_layers, *derived_layer_names(derived.branches))
        resolution = _pos(data.get("resolution_m", 10.0), "resolution_m")
        bounds = None
        if data.get("bounds") is not None:
            b = data["bounds"]
            if not (isinstance(b, (list, tuple)) and len(b) == 4 and all(_is_num(v) for v in b)):
                raise ValueError(f"region config key 'bounds' must be [xmin, ymin, xmax, ymax] in metres, got {b!r}")
            bounds = tuple(float(v) for v in b)
            if not (bounds[2] > bounds[0] and bounds[3] > bounds[1]):
                raise ValueError(f"region config key 'bounds' needs xmax > xmin and ymax > ymin, got {bounds}")
        margin = float(data.get("bounds_margin_m", 100.0))
        if not (_is_num(data.get("bounds_margin_m", 100.0)) and margin >= 0):
            raise ValueError(f"region config key 'bounds_margin_m' must be a number >= 0, got {data.get('bounds_margin_m')!r}")
        tz = data.get("timezone", "UTC")
        try:
            ZoneInfo(str(tz))
        except (ZoneInfoNotFoundError, ValueError):
            raise ValueError(f"region config key 'timezone': unknown time zone {tz!r}") from None
        return cls(
            region_id=region_id,
            name=str(data.get("name", region_id)),
            crs=crs,
            layers_path=layers_path,
            water_layer=water,
            obstacle_layers=obstacles,
            lane_layers=lanes,
            resolution_m=resolution,
            bounds=bounds,
            bounds_margin_m=margin,
            path_variants=_variants(data.get("path_variants", {}), all_layers, obstacles),
            tide_phases=_tide_phases(data.get("tide_phases", {"count": 12})),
            timezone=str(tz),
            forecast=_forecast(data.get("forecast") or {}),
            policy=_policy(data.get("policy") or {}),
            wind_forecast=_wind_forecast(data.get("policy") or {}),
            tiles=_tiles(data.get("policy") or {}),
            synthetic=synthetic,
            checks=_checks(data.get("checks") or {}),
            lanes=derived,
            branch_sections=_branch_sections(data.get("branch_sections"), derived, synthetic),
            hydro=parse_hydro(data.get("hydro")),
            source_path=source_path,
        )


def region_grid(region: RegionConfig, resolution: float | None = None) -> Grid:
    """The solve grid of ``region`` at ``resolution`` metres (default ``region.resolution_m``):
    the largest grid inside the configured bounds (the extent the forecast covers, so no cell
    lies outside it at any resolution: :meth:`Grid.inside_bounds`), else the smallest grid
    covering the water layer's bounds plus ``bounds_margin_m``; the origin is snapped to a
    multiple of the cell size so grids of one region line up."""
    res = region.resolution_m if resolution is None else resolution
    if not (isinstance(res, (int, float)) and not isinstance(res, bool) and math.isfinite(res)
            and res > 0):
        raise ValueError(f"resolution must be a positive number of metres (--resolution or the "
                         f"region config key 'resolution_m'), got {res!r}")
    if region.bounds is not None:
        try:
            return Grid.inside_bounds(region.bounds, res, region.crs)
        except ValueError as exc:
            raise ValueError(f"region {region.region_id!r}: {exc} (--resolution or the region "
                             "config key 'resolution_m')") from None
    else:
        from tasks.ingest.layers import read_layer  # heavy (geopandas): only when the bounds come from the water layer

        water = read_layer(region.layers_path, region.water_layer, region.crs)
        if water.empty:
            raise ValueError(f"region {region.region_id!r}: water layer {region.water_layer!r} is empty")
        xmin, ymin, xmax, ymax = (float(v) for v in water.total_bounds)
        m = region.bounds_margin_m
        bounds = (xmin - m, ymin - m, xmax + m, ymax + m)
    return Grid.from_bounds(bounds, res, region.crs)


# --- validation helpers ----------------------------------------------------------------------
def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _no_unknown(d: dict, known: set[str], where: str) -> None:
    for k in d:
        if k not in known:
            raise ValueError(f"{where}: unknown key {k!r} (expected one of {sorted(known)})")


def _str(d: dict, key: str, where: str) -> str:
    v = d[key]
    if not isinstance(v, str) or not v:
        raise ValueError(f"{where} key {key!r} must be a non-empty string, got {v!r}")
    return v


def _str_list(v, key: str) -> tuple[str, ...]:
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, (list, tuple)) or not all(isinstance(s, str) and s for s in v):
        raise ValueError(f"region config key {key!r} must be a list of layer names, got {v!r}")
    return tuple(v)


def _pos(v, key: str) -> float:
    if not _is_num(v) or not v > 0:
        raise ValueError(f"region config key {key!r} must be a positive number, got {v!r}")
    return float(v)


def _crs(v) -> str:
    try:
        crs = CRS.from_user_input(v)
    except Exception:
        raise ValueError(f"region config key 'crs': cannot parse CRS {v!r}") from None
    epsg = crs.to_epsg()
    if epsg is None:
        raise ValueError(f"region config key 'crs': {v!r} has no EPSG code")
    if not crs.is_projected or crs.axis_info[0].unit_name not in ("metre", "meter"):
        raise ValueError(f"region config key 'crs': {v!r} must be a projected CRS in metres")
    try:
        utm_zone(epsg)                      # the drifter's rule (hardware/geodesy.py), as policy verify applies it
    except ValueError:
        raise ValueError(f"region config key 'crs': EPSG:{epsg} is not a WGS84 UTM zone, and the drifter "
                         f"projects its GPS fixes on board with UTM only; use a UTM zone (e.g. crs: {_utm_for(crs)}, "
                         f"the zone at the centre of EPSG:{epsg}'s area) — layers and forecast are reprojected "
                         f"from their own CRS") from None
    return f"EPSG:{epsg}"


def _utm_for(crs) -> str:
    """The WGS84 UTM zone (EPSG code) at the centre of ``crs``'s area of use."""
    a = crs.area_of_use
    if a is None:
        return "EPSG:326NN"
    lon, lat = 0.5 * (a.west + a.east), 0.5 * (a.south + a.north)
    zone = min(60, max(1, int((lon + 180.0) // 6) + 1))
    return f"EPSG:{(32600 if lat >= 0 else 32700) + zone}"


def _variants(d, layers: tuple[str, ...], obstacles: tuple[str, ...]) -> dict[str, PathVariant]:
    if not isinstance(d, dict) or not d:
        raise ValueError("region config key 'path_variants' must map variant names to {t_shore, t_center, avoid}")
    out = {}
    for name, spec in d.items():
        where = f"region config key 'path_variants.{name}"
        if not isinstance(spec, dict):
            raise ValueError(f"{where}' must be a mapping with t_shore, t_center, avoid")
        _no_unknown(spec, {"t_shore", "t_center", "avoid"}, where + "'")
        for key in ("t_shore", "t_center"):
            if key not in spec:
                raise ValueError(f"{where}': missing key {key!r}")
        if "avoid" not in spec:
            if not obstacles:
                raise ValueError(f"{where}': no 'avoid' expression and no obstacle_layers to default to")
            spec = {**spec, "avoid": " | ".join(obstacles)}  # default: every obstacle is land
        for key in ("t_shore", "t_center", "avoid"):
            try:
                used = expressions.names(spec[key])
            except ValueError as exc:
                raise ValueError(f"{where}.{key}': {exc}") from None
            for n in used:
                if n not in layers:
                    raise ValueError(f"{where}.{key}': unknown layer {n!r} in {spec[key]!r} (known: {list(layers)})")
        out[str(name)] = PathVariant(str(name), spec["t_shore"], spec["t_center"], spec["avoid"])
    return out


def _tide_phases(d) -> TidePhaseSettings:
    where = "region config key 'tide_phases'"
    if not isinstance(d, dict):
        raise ValueError(f"{where} must be {{count: N}} or {{times: [...]}}")
    _no_unknown(d, {"count", "times", "rule", "section", "flood_bearing_deg", "min_headway_m_s", "max_splits"}, where)
    if ("count" in d) == ("times" in d):
        raise ValueError(f"{where} needs exactly one of 'count' or 'times'")
    if "count" in d:
        c = d["count"]
        if not isinstance(c, int) or isinstance(c, bool) or c < 1:
            raise ValueError(f"region config key 'tide_phases.count' must be a positive integer, got {c!r}")
        rule = d.get("rule", "clock")
        if rule not in ("clock", "tide"):
            raise ValueError(f"region config key 'tide_phases.rule' must be 'clock' or 'tide', got {rule!r}")
        sec = d.get("section")
        point = lambda v: isinstance(v, (list, tuple)) and len(v) == 2 and all(_is_num(c) for c in v)  # noqa: E731
        line = isinstance(sec, (list, tuple)) and len(sec) == 2 and all(point(v) for v in sec) and sec[0] != sec[1]
        if sec is not None and not (isinstance(sec, str) and sec) and not point(sec) and not line:
            raise ValueError("region config key 'tide_phases.section' must be a section name, a point [x, y] or a "
                             f"line [[x1, y1], [x2, y2]] across the channel, in metres, got {sec!r}")
        if line:
            sec = tuple(tuple(float(c) for c in v) for v in sec)
        fb = d.get("flood_bearing_deg")
        if fb is not None and not _is_num(fb):
            raise ValueError(f"region config key 'tide_phases.flood_bearing_deg' must be a compass bearing in degrees, got {fb!r}")
        mh = d.get("min_headway_m_s", 0.05)
        if not _is_num(mh) or mh < 0:
            raise ValueError(f"region config key 'tide_phases.min_headway_m_s' must be a number >= 0 (m/s), got {mh!r}")
        ms = d.get("max_splits", 3)
        if not isinstance(ms, int) or isinstance(ms, bool) or not 0 <= ms <= 6:
            raise ValueError(f"region config key 'tide_phases.max_splits' must be an integer 0..6, got {ms!r}")
        return TidePhaseSettings(count=c, rule=rule,
                                 section=tuple(float(v) for v in sec) if point(sec) else sec,
                                 flood_bearing_deg=None if fb is None else float(fb),
                                 min_headway_m_s=float(mh), max_splits=ms)
    extra = sorted(set(d) - {"times"})
    if extra:
        raise ValueError(f"{where}: {extra} apply only with 'count' (explicit 'times' are clock times)")
    t = d["times"]
    if isinstance(t, dict):
        names, times = tuple(str(k) for k in t), tuple(str(v) for v in t.values())
    elif isinstance(t, list) and t:
        names, times = None, tuple(str(v) for v in t)
    else:
        raise ValueError(f"region config key 'tide_phases.times' must be a non-empty list or name->time mapping, got {t!r}")

    for s in times:
        try:
            parse_time_spec(s)
        except ValueError as exc:
            raise ValueError(f"region config key 'tide_phases.times': {exc}") from None
    return TidePhaseSettings(times=times, names=names)


def _forecast(d) -> ForecastSettings:
    where = "region config key 'forecast'"
    known = {f.name for f in fields(ForecastSettings)}
    if not isinstance(d, dict):
        raise ValueError(f"{where} must be a mapping ({', '.join(sorted(known))})")
    _no_unknown(d, known, where)
    key = "region config key 'forecast.{}'".format
    url = d.get("url")
    if url is not None and (not isinstance(url, str) or not url):
        raise ValueError(f"{key('url')} must be a URL string or null, got {url!r}")
    fmt = d.get("format", "auto")
    if fmt not in ("auto", "cf_grid", "ugrid", "anuga"):
        raise ValueError(f"{key('format')} must be auto, cf_grid, ugrid or anuga, got {fmt!r}")
    flags = {}
    for name in ("allow_nan_repair", "allow_speed_repair", "allow_partial_day", "assimilate", "refuse_spikes"):
        flags[name] = d.get(name, False)
        if not isinstance(flags[name], bool):
            raise ValueError(f"{key(name)} must be true/false, got {flags[name]!r}")
    sha = d.get("sha256")
    if sha is not None and not (isinstance(sha, str) and len(sha) == 64):
        raise ValueError(f"{key('sha256')} must be a 64-hex-digit string, got {sha!r}")
    crs = d.get("crs")
    if crs is not None:
        try:
            crs = CRS.from_user_input(crs).to_string()
        except Exception:
            raise ValueError(f"{key('crs')}: cannot parse CRS {crs!r} (e.g. EPSG:32610)") from None
    units = d.get("units")
    if units is not None:
        try:
            speed_unit_factor(units)
        except ValueError:
            raise ValueError(f"{key('units')} must be a speed unit such as 'm s-1', 'cm/s' or "
                             f"'knots', got {units!r}") from None
    variables = d.get("variables")
    if variables is not None:
        if not (isinstance(variables, dict) and set(variables) == {"u", "v"}
                and all(isinstance(n, str) and n for n in variables.values())):
            raise ValueError(f"{key('variables')} must be {{u: NAME, v: NAME}}, got {variables!r}")
        variables = (variables["u"], variables["v"])
    max_speed = d.get("max_speed_m_s", 5.0)
    if not _is_num(max_speed) or not max_speed > 0:
        raise ValueError(f"{key('max_speed_m_s')} must be a positive number (m/s), got {max_speed!r}")
    spike = d.get("spike_m_s", 2.0)
    if spike is not None and (not _is_num(spike) or not spike > 0):
        raise ValueError(f"{key('spike_m_s')} must be a positive number (m/s) or null (no spike "
                         f"test), got {spike!r}")
    frac = d.get("max_repair_fraction", 0.01)
    if not _is_num(frac) or not 0 < frac <= 0.5:
        raise ValueError(f"{key('max_repair_fraction')} must be a number in (0, 0.5] (the share of "
                         f"water cells allow_nan_repair may fill), got {frac!r}")
    return ForecastSettings(url=url, format=fmt, sha256=sha, crs=crs, units=units,
                            max_repair_fraction=float(frac),
                            variables=variables, max_speed_m_s=float(max_speed),
                            spike_m_s=None if spike is None else float(spike), **flags)


def _branch_sections(d, lanes, synthetic) -> dict | None:
    """``branch_sections`` (variant -> section name where its branch leaves the region), else
    the last section of each derived branch (``lanes.branches``), else None."""
    if d is None:
        return {v: names[-1] for v, names in lanes.branches.items()} if lanes is not None else None
    known = {s.name for s in synthetic.sections} if synthetic is not None else set()
    if lanes is not None:
        known |= set(lanes.sections)
    if not (isinstance(d, dict) and d and all(isinstance(s, str) for s in d.values())):
        raise ValueError(f"region config key 'branch_sections' must map path variants to section names, got {d!r}")
    unknown = sorted(set(d.values()) - known)
    if unknown:
        raise ValueError(f"region config key 'branch_sections': unknown section(s) {unknown} (have {sorted(known)})")
    return {str(k): str(v) for k, v in d.items()}


def _lanes(d, synthetic) -> LaneSettings:
    where = "region config key 'lanes'"
    if not isinstance(d, dict):
        raise ValueError(f"{where} must be a mapping (branches, sections, centre_width_m, bank_width_m)")
    _no_unknown(d, {f.name for f in fields(LaneSettings)}, where)
    secs = d.get("sections")
    if secs is None:
        if synthetic is None:
            raise ValueError(f"{where}: no 'sections' and no synthetic.sections to take them from "
                             "(lanes.sections: {name: [x, y]})")
        secs = {s.name: list(s.at) for s in synthetic.sections}
    if not (isinstance(secs, dict) and all(isinstance(p, (list, tuple)) and len(p) == 2 and all(map(_is_num, p))
                                           for p in secs.values())):
        raise ValueError(f"{where}.sections must map section names to [x, y] (metres), got {secs!r}")
    br = d.get("branches")
    if not (isinstance(br, dict) and br and all(isinstance(v, list) and len(v) >= 2 for v in br.values())):
        raise ValueError(f"{where}.branches must map variant names to the >= 2 sections they join, got {br!r}")
    for v, names in br.items():
        unknown = [n for n in names if n not in secs]
        if unknown:
            raise ValueError(f"{where}.branches.{v}: unknown section(s) {unknown} (have {sorted(secs)})")
    widths = {}
    for k in ("centre_width_m", "bank_width_m"):
        if k in d:
            if not (_is_num(d[k]) and d[k] > 0):
                raise ValueError(f"{where}.{k} must be a positive number of metres, got {d[k]!r}")
            widths[k] = float(d[k])
    return LaneSettings({str(k): [str(n) for n in v] for k, v in br.items()},
                        {str(k): (float(p[0]), float(p[1])) for k, p in secs.items()}, **widths)


def _checks(d) -> CheckSettings:
    if not isinstance(d, dict):
        raise ValueError("region config key 'checks' must be a mapping (max_unreachable_share, max_danger_share)")
    _no_unknown(d, {f.name for f in fields(CheckSettings)}, "region config key 'checks'")
    out = {}
    for k, v in d.items():
        if not (_is_num(v) and 0 <= float(v) <= 1):
            raise ValueError(f"region config key 'checks.{k}' must be a share between 0 and 1, got {v!r}")
        out[k] = float(v)
    return CheckSettings(**out)


POLICY_EXTRA_KEYS = ("wind_forecast", "tiles")   # keys of 'policy' that are not PolicyParams (not in the solve's key)


def _policy(d) -> PolicyParams:
    if not isinstance(d, dict):
        raise ValueError("region config key 'policy' must be a mapping of PolicyParams fields")
    _no_unknown(d, {f.name for f in fields(PolicyParams)} | set(POLICY_EXTRA_KEYS), "region config key 'policy'")
    try:
        return PolicyParams(**{k: v for k, v in d.items() if k not in POLICY_EXTRA_KEYS})
    except (TypeError, ValueError) as exc:
        raise ValueError(f"region config key 'policy': {exc}") from None


def _wind_forecast(d) -> tuple[float, float] | None:
    """``policy.wind_forecast: "SPEED@FROM_DEG"`` (m/s @ compass degrees it blows from): the wind
    the shore expects over the day, whose leeway push the policies' drift-time map includes;
    absent or null: calm."""
    spec = d.get("wind_forecast")
    if spec is None:
        return None
    try:
        w = parse_wind(str(spec))
    except ValueError as exc:
        raise ValueError(f"region config key 'policy.wind_forecast': {exc}") from None
    return float(w.speed_m_s), float(w.from_deg)


def _tiles(d) -> TileSettings | None:
    """``policy.tiles: {tile: CELLS, halo: CELLS}`` (either may be left out: 128, 72): the flows
    solve this region tile by tile; absent or null: whole grids."""
    spec = d.get("tiles")
    if spec is None:
        return None
    where = "region config key 'policy.tiles'"
    if not isinstance(spec, dict):
        raise ValueError(f"{where} must be a mapping {{tile: CELLS, halo: CELLS}}, got {spec!r}")
    _no_unknown(spec, {"tile", "halo"}, where)
    out = {}
    for k, least in (("tile", 16), ("halo", 9)):
        if k in spec:
            v = spec[k]
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= least):
                raise ValueError(f"{where[:-1]}.{k}' must be an integer number of cells >= {least}, got {v!r}")
            out[k] = v
    return TileSettings(**out)


def _synthetic(d) -> SyntheticSettings:
    where = "region config key 'synthetic'"
    if not isinstance(d, dict):
        raise ValueError(f"{where} must be a mapping")
    req = ("river_discharge_m3s", "m2", "s2", "depth_m", "model_resolution_m", "sections")
    _no_unknown(d, {*req, "flow"}, where)
    flow = d.get("flow", "streamfunction")
    if flow not in ("streamfunction", "potential"):
        raise ValueError(f"region config key 'synthetic.flow' must be 'streamfunction' or 'potential', got {flow!r}")
    for k in req:
        if k not in d:
            raise ValueError(f"{where}: missing key {k!r}")
    if not _is_num(d["river_discharge_m3s"]):
        raise ValueError(f"region config key 'synthetic.river_discharge_m3s' must be a number (m3/s), got {d['river_discharge_m3s']!r}")

    def constituent(key):
        c = d[key]
        if not isinstance(c, dict):
            raise ValueError(f"region config key 'synthetic.{key}' must be {{amplitude_m3s, phase_deg}}")
        _no_unknown(c, {"amplitude_m3s", "phase_deg"}, f"region config key 'synthetic.{key}'")
        a, p = c.get("amplitude_m3s"), c.get("phase_deg", 0.0)
        if not _is_num(a) or a < 0:
            raise ValueError(f"region config key 'synthetic.{key}.amplitude_m3s' must be a number >= 0, got {a!r}")
        if not _is_num(p):
            raise ValueError(f"region config key 'synthetic.{key}.phase_deg' must be a number, got {p!r}")
        return TidalConstituent(float(a), float(p))

    secs = d["sections"]
    if not isinstance(secs, dict) or len(secs) < 2:
        raise ValueError(f"region config key 'synthetic.sections' must map at least two section names to {{at, outflow_share}}")
    sections = []
    for name, s in secs.items():
        w = f"region config key 'synthetic.sections.{name}'"
        if not isinstance(s, dict):
            raise ValueError(f"{w} must be {{at: [x, y], outflow_share: f}}")
        _no_unknown(s, {"at", "outflow_share", "width_m"}, w)
        at, share, width = s.get("at"), s.get("outflow_share"), s.get("width_m")
        if not (isinstance(at, (list, tuple)) and len(at) == 2 and all(_is_num(v) for v in at)):
            raise ValueError(f"{w}.at must be [x, y] in metres, got {at!r}")
        if not _is_num(share):
            raise ValueError(f"{w}.outflow_share must be a number, got {share!r}")
        if width is not None and not (_is_num(width) and width > 0):
            raise ValueError(f"{w}.width_m must be a number > 0 (metres), got {width!r}")
        if flow == "potential" and width is None:
            raise ValueError(f"{w}.width_m is required with synthetic.flow: potential (the section's length, m)")
        sections.append(OpenSection(str(name), (float(at[0]), float(at[1])), float(share),
                                    None if width is None else float(width)))
    total = sum(s.outflow_share for s in sections)
    if abs(total) > 1e-9:
        raise ValueError(f"region config key 'synthetic.sections': outflow shares must sum to 0 (mass conservation), got {total:g}")
    return SyntheticSettings(float(d["river_discharge_m3s"]), constituent("m2"), constituent("s2"),
                             _pos(d["depth_m"], "synthetic.depth_m"),
                             _pos(d["model_resolution_m"], "synthetic.model_resolution_m"), tuple(sections), flow)
