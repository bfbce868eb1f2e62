"""The ``hydro:`` section of a region config: what the ANUGA truth model assumes where the region
has no survey (cross-section per reach, friction, tide stage), validated into plain dataclasses.

Units: metres, m/s, s, Manning n in s m^-1/3, phases in degrees of the constituent's own cycle
(t in seconds since 1970-01-01 UTC, like ``tasks.ingest.synthetic.discharge``). No ANUGA import
here: a region is validated without the model installed.

Cross section (one per reach, the reach chosen by the first ``polygon`` that holds the point,
else the reach named ``default``): depth below the mean stage
``d(x) = bank + (thalweg - bank) * s * (2 - s)``, ``s = min(1, distance to bank / half_width)``:
a parabola from the bank depth at the bank to the thalweg depth at ``half_width_m`` from it, flat
beyond (wider pools and the junction keep the thalweg depth).

``continuation_m``: per outflow section, the length of channel beyond the region whose Manning
head loss raises the outlet's stage (``forcing.TideBoundary``): what sets a fork's split.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

M2_PERIOD_S = 12.4206 * 3600.0
S2_PERIOD_S = 12.0 * 3600.0


@dataclass(frozen=True)
class Reach:
    """A cross-section assumption: bank and thalweg depth (m below the mean stage), the
    distance from the bank at which the thalweg depth is reached (m), and the area it applies to
    (polygon vertices (x, y) in the region CRS; None = the default reach)."""

    name: str
    thalweg_depth_m: float
    bank_depth_m: float
    half_width_m: float
    polygon: tuple[tuple[float, float], ...] | None = None


@dataclass(frozen=True)
class StageConstituent:
    amplitude_m: float
    phase_deg: float


@dataclass(frozen=True)
class HydroSettings:
    """Defaults of ``driftnav hydro run`` for one region (each CLI flag overrides one field)."""

    mesh_m: float = 20.0
    friction_n: float = 0.025
    mean_stage_m: float = 0.0
    m2: StageConstituent = StageConstituent(0.0, 0.0)
    s2: StageConstituent = StageConstituent(0.0, 0.0)
    spinup_s: float = 3600.0
    output_step_s: float = 600.0
    reaches: tuple[Reach, ...] = ()
    continuation_m: tuple[tuple[str, float], ...] = ()  # (outflow section, metres of channel beyond it)

    def stage(self, t_s: float) -> float:
        """Tide stage (m) at the outflow sections at ``t_s`` (s since 1970 UTC)."""
        eta = self.mean_stage_m
        for c, period in ((self.m2, M2_PERIOD_S), (self.s2, S2_PERIOD_S)):
            eta += c.amplitude_m * math.cos(2 * math.pi / period * math.fmod(t_s, period)
                                            - math.radians(c.phase_deg))
        return eta


def _num(v, key: str, *, positive: bool = False, nonneg: bool = False) -> float:
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    if not ok or (positive and v <= 0) or (nonneg and v < 0):
        want = "a positive number" if positive else "a number >= 0" if nonneg else "a number"
        raise ValueError(f"region config key 'hydro.{key}' must be {want}, got {v!r}")
    return float(v)


def parse_hydro(d) -> HydroSettings | None:
    """Validate a region config's ``hydro`` mapping (None -> None); ValueError names the key."""
    if d is None:
        return None
    if not isinstance(d, dict):
        raise ValueError("region config key 'hydro' must be a mapping (mesh_m, friction_n, tide, reaches, ...)")
    known = {"mesh_m", "friction_n", "mean_stage_m", "tide", "spinup_s", "output_step_s", "reaches",
             "continuation_m"}
    extra = sorted(set(d) - known)
    if extra:
        raise ValueError(f"region config key 'hydro': unknown key {extra[0]!r} (expected one of {sorted(known)})")
    tide = d.get("tide") or {}
    if not isinstance(tide, dict) or set(tide) - {"m2", "s2"}:
        raise ValueError("region config key 'hydro.tide' must map m2/s2 to {amplitude_m, phase_deg}")
    consts = {}
    for name in ("m2", "s2"):
        c = tide.get(name) or {}
        if not isinstance(c, dict) or set(c) - {"amplitude_m", "phase_deg"}:
            raise ValueError(f"region config key 'hydro.tide.{name}' must be {{amplitude_m, phase_deg}}")
        consts[name] = StageConstituent(_num(c.get("amplitude_m", 0.0), f"tide.{name}.amplitude_m", nonneg=True),
                                        _num(c.get("phase_deg", 0.0), f"tide.{name}.phase_deg"))
    reaches = []
    raw = d.get("reaches")
    if not isinstance(raw, dict) or "default" not in raw:
        raise ValueError("region config key 'hydro.reaches' must map reach names to "
                         "{thalweg_depth_m, bank_depth_m, half_width_m[, polygon]} and include 'default'")
    for name, r in raw.items():
        w = f"reaches.{name}"
        if not isinstance(r, dict) or set(r) - {"thalweg_depth_m", "bank_depth_m", "half_width_m", "polygon"}:
            raise ValueError(f"region config key 'hydro.{w}' must be {{thalweg_depth_m, bank_depth_m, "
                             "half_width_m[, polygon]}")
        poly = r.get("polygon")
        if name == "default" and poly is not None:
            raise ValueError("region config key 'hydro.reaches.default' applies where no other reach "
                             "does: it takes no polygon")
        if name != "default":
            if not (isinstance(poly, (list, tuple)) and len(poly) >= 3 and all(
                    isinstance(p, (list, tuple)) and len(p) == 2 and all(
                        isinstance(c, (int, float)) and not isinstance(c, bool) for c in p) for p in poly)):
                raise ValueError(f"region config key 'hydro.{w}.polygon' must be >= 3 [x, y] points in "
                                 f"metres (region CRS), got {poly!r}")
            poly = tuple((float(x), float(y)) for x, y in poly)
        thalweg = _num(r.get("thalweg_depth_m"), f"{w}.thalweg_depth_m", positive=True)
        bank = _num(r.get("bank_depth_m", 1.0), f"{w}.bank_depth_m", nonneg=True)
        if bank > thalweg:
            raise ValueError(f"region config key 'hydro.{w}.bank_depth_m' ({bank:g}) exceeds "
                             f"thalweg_depth_m ({thalweg:g})")
        reaches.append(Reach(str(name), thalweg, bank, _num(r.get("half_width_m"), f"{w}.half_width_m",
                                                            positive=True), poly))
    reaches.sort(key=lambda r: r.name == "default")  # polygons first, the default last
    cont = d.get("continuation_m") or {}
    if not isinstance(cont, dict):
        raise ValueError("region config key 'hydro.continuation_m' must map outflow section names to "
                         "metres of channel beyond the region")
    cont = tuple((str(k), _num(v, f"continuation_m.{k}", nonneg=True)) for k, v in cont.items())
    return HydroSettings(
        mesh_m=_num(d.get("mesh_m", 20.0), "mesh_m", positive=True),
        friction_n=_num(d.get("friction_n", 0.025), "friction_n", positive=True),
        mean_stage_m=_num(d.get("mean_stage_m", 0.0), "mean_stage_m"),
        m2=consts["m2"], s2=consts["s2"],
        spinup_s=_num(d.get("spinup_s", 3600.0), "spinup_s", nonneg=True),
        output_step_s=_num(d.get("output_step_s", 600.0), "output_step_s", positive=True),
        reaches=tuple(reaches), continuation_m=cont)
