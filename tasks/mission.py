"""A mission: which drifter takes which path variant, on which region and day.

A mission file (YAML) names the region config, the day and the assignment, e.g. the paper's
Walnut Grove path-selection test: 10 drifters down the Georgiana Slough (``east``), 20 down the
Sacramento (``west``). Assignments are counts (drifters numbered ``fsn-01``, ``fsn-02``, ... in
order) or explicit drifter ids.

Optional ``reaches:`` give a drifter a *reach* (issue 25, 4): ``{drifter: {route: [[x, y], ...],
half_width_m: m, tile: cells}}``, the route a polyline in metres of the policy CRS ((x, y) =
(east, north)) or ``lane`` (the centre lane of the drifter's path variant, followed on each of
its policies), the reach the water of the ``tile × tile``-cell tiles (optional; default 256, a
tiled policy's own cut) within ``half_width_m`` of it. Such a drifter is sent policy files cut to
the tiles of its reach (tasks.deploy.reach), the others the whole files.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import yaml

EMBEDDED_MISSIONS = Path(__file__).parent / "ingest" / "data" / "missions"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


@dataclass(frozen=True)
class Mission:
    name: str
    region_path: str | None
    date: str | None
    assignment: dict[str, str] = field(default_factory=dict)  # drifter id -> path variant
    # drifter id -> {"route": [[x, y], ...] (m, policy CRS), "half_width_m": m}: see the module docstring
    reaches: dict[str, dict] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not _NAME.match(self.name):
            raise ValueError(f"mission name {self.name!r} must be letters, digits, '.', '_' or '-'")
        if not self.assignment:
            raise ValueError(f"mission {self.name!r} assigns no drifter to any path variant")
        object.__setattr__(self, "reaches", parse_reaches(self.reaches, self.assignment))

    @property
    def variants(self) -> list[str]:
        return sorted(set(self.assignment.values()))

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for v in self.assignment.values():
            out[v] = out.get(v, 0) + 1
        return dict(sorted(out.items()))

    def to_json(self, policies: dict) -> str:
        """The mission record as it is stored in the catalog (deterministic: sorted keys)."""
        rec = {"name": self.name, "date": self.date, "assignment": self.assignment, "counts": self.counts(),
               "policies": policies}
        if self.reaches:  # only then: a mission without reaches keeps its record byte for byte
            rec["reaches"] = self.reaches
        return json.dumps(rec, sort_keys=True, indent=1)


def reach_points(route, half_width_m, key: str = "reach") -> tuple[list[tuple[float, float]], float]:
    """A reach's route as (x, y) points (metres) and its half-width (metres), checked: at least
    two finite points, a positive length, a positive finite half-width; else ValueError naming
    ``<key>.route`` or ``<key>.half_width_m``."""
    try:
        pts = [(float(x), float(y)) for x, y in route]
    except (TypeError, ValueError):
        raise ValueError(f"{key}.route must be a list of [x, y] points in metres (or lane), got {route!r}") from None
    if len(pts) < 2 or not all(math.isfinite(c) for p in pts for c in p):
        raise ValueError(f"{key}.route needs at least two finite [x, y] points (metres), got {route!r}")
    if all(p == pts[0] for p in pts):
        raise ValueError(f"{key}.route has zero length: give two distinct points (metres)")
    return pts, half_width(half_width_m, key)


def half_width(half_width_m, key: str = "reach") -> float:
    """A reach's half-width (metres), checked positive and finite; else ValueError naming
    ``<key>.half_width_m``."""
    if isinstance(half_width_m, bool) or not isinstance(half_width_m, (int, float)) \
            or not math.isfinite(half_width_m) or half_width_m <= 0:
        raise ValueError(f"{key}.half_width_m must be a positive number of metres, got {half_width_m!r}")
    return float(half_width_m)


def parse_reaches(spec, assignment: dict[str, str]) -> dict[str, dict]:
    """``reaches:`` of a mission -> ``{drifter: {"route": [[x, y], ...], "half_width_m": m[,
    "tile": cells]}}`` (floats, metres), each drifter one the assignment names; a bad entry raises one line naming
    its key (``reaches.<drifter>.route``)."""
    if spec is None:
        return {}
    if not isinstance(spec, dict):
        raise ValueError(f"reaches must map drifter ids to {{route, half_width_m}}, got {spec!r}")
    out = {}
    for drifter, r in spec.items():
        key = f"reaches.{drifter}"
        if str(drifter) not in assignment:
            raise ValueError(f"{key}: drifter {drifter!r} is not in the mission's assignments")
        if not isinstance(r, dict):
            raise ValueError(f"{key} must be {{route: [[x, y], ...], half_width_m: m}}, got {r!r}")
        unknown = sorted(set(r) - {"route", "half_width_m", "tile", "start", "length_m", "toward"})
        if unknown:
            raise ValueError(f"{key}: unknown key(s) {unknown} (a reach has route, half_width_m and optional tile; "
                             f"a lane also start, length_m and toward)")
        if ("start" in r or "length_m" in r) and r.get("route") != "lane":
            raise ValueError(f"{key}.start/length_m go with route: lane only (a route of points is its own reach)")
        if "toward" in r and "start" not in r:
            raise ValueError(f"{key}.toward says which way to follow the lane from start: give start: [x, y] too")
        if "route" not in r:
            raise ValueError(f"{key}.route is missing: a list of [x, y] points in metres (policy CRS)")
        if "half_width_m" not in r:
            raise ValueError(f"{key}.half_width_m is missing: metres of water either side of the route")
        if r["route"] == "lane":  # the drifter's variant's centre lane, resolved on each policy
            out[str(drifter)] = {"route": "lane", "half_width_m": half_width(r["half_width_m"], key)}
            for name in ("start", "toward"):
                if name in r:
                    st = r[name]
                    try:
                        x, y = (float(c) for c in st)
                    except (TypeError, ValueError):
                        x = y = math.nan
                    if isinstance(st, (str, bytes)) or not (math.isfinite(x) and math.isfinite(y)):
                        raise ValueError(f"{key}.{name} must be one [x, y] point in metres (policy CRS), got {st!r}")
                    out[str(drifter)][name] = [x, y]
            if "length_m" in r:
                n = r["length_m"]
                if isinstance(n, bool) or not isinstance(n, (int, float)) or not math.isfinite(n) or n <= 0:
                    raise ValueError(f"{key}.length_m must be a positive number of metres, got {n!r}")
                out[str(drifter)]["length_m"] = float(n)
        else:
            pts, hw = reach_points(r["route"], r["half_width_m"], key)
            out[str(drifter)] = {"route": [[x, y] for x, y in pts], "half_width_m": hw}
        if "tile" in r:
            t = r["tile"]
            if isinstance(t, bool) or not isinstance(t, int) or t < 1:
                raise ValueError(f"{key}.tile must be a positive whole number of cells, got {t!r}")
            out[str(drifter)]["tile"] = t
    return out


def parse_assignments(spec: dict) -> dict[str, str]:
    """``{variant: count | [drifter ids] | "fsn-11..fsn-30"}`` -> ``{drifter id: variant}``."""
    out: dict[str, str] = {}
    next_no = 1
    for variant, who in spec.items():
        if isinstance(who, str) and who.strip().isdigit():
            who = int(who)
        if isinstance(who, int):
            if who < 1:
                raise ValueError(f"assignment {variant}: drifter count must be >= 1, got {who}")
            ids = []
            for _ in range(who):
                while f"fsn-{next_no:02d}" in out:
                    next_no += 1
                ids.append(f"fsn-{next_no:02d}")
                next_no += 1
        elif isinstance(who, str) and ".." in who:
            m = re.fullmatch(r"([A-Za-z-]*)(\d+)\.\.([A-Za-z-]*)(\d+)", who.strip())
            if not m or m.group(1) != m.group(3):
                raise ValueError(f"assignment {variant}: cannot read drifter range {who!r} (e.g. fsn-11..fsn-30)")
            width = len(m.group(2))
            ids = [f"{m.group(1)}{i:0{width}d}" for i in range(int(m.group(2)), int(m.group(4)) + 1)]
        elif isinstance(who, (list, tuple)):
            ids = [str(w) for w in who]
        else:
            raise ValueError(f"assignment {variant}: expected a count, a list of drifter ids or a range, got {who!r}")
        for d in ids:
            if d in out:
                raise ValueError(f"drifter {d} is assigned twice ({out[d]} and {variant})")
            out[d] = str(variant)
    return out


def load_mission(name_or_path: str) -> Mission:
    """A mission from a YAML file path, or by name from the embedded missions."""
    path = Path(name_or_path)
    if not path.exists():
        path = EMBEDDED_MISSIONS / f"{name_or_path}.yaml"
        if not path.exists():
            known = sorted(p.stem for p in EMBEDDED_MISSIONS.glob("*.yaml"))
            raise ValueError(f"no mission file {name_or_path!r} (embedded missions: {known})")
    doc = yaml.safe_load(path.read_text()) or {}
    if "assignments" not in doc:
        raise ValueError(f"mission file {path} has no 'assignments' section")
    region = doc.get("region")
    if region and not Path(region).is_absolute() and (path.parent / region).exists():
        region = str((path.parent / region).resolve())
    return Mission(name=str(doc.get("name", path.stem)), region_path=region,
                   date=str(doc["date"]) if doc.get("date") else None,
                   assignment=parse_assignments(doc["assignments"]), reaches=doc.get("reaches") or {})
