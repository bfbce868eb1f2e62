"""The one typed reader of a policy dataset's attributes (docs/interfaces.md, "Policy datasets").

A policy netCDF (``tasks.solve.policy``) carries its metadata as flat attributes: where it holds
(region, CRS, grid), when (tide phase, its representative time and validity windows), for which
path (variant), with which bounds (ā, b̄, a_shore in m/s) and thresholds (seconds). Every reader
used to re-parse them, each with its own copy of rules such as "``windows``, else
``[valid_from, valid_to]``"; :func:`read_attrs` is that rule written once.

It lives in ``hardware/`` beside the policy file because the shore packs these same attributes
into the signed header the drifter verifies (:func:`hardware.policy_file.encode`), and this room
imports no other project package; ``tasks.solve.policy.policy_attrs`` is the shore's entry point.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import datetime, timezone

REQUIRED = ("region_id", "path_variant", "tide_phase", "tide_time", "valid_from", "valid_to",
            "grid_crs", "grid_x0", "grid_y0", "grid_dx", "grid_dy", "grid_nx", "grid_ny",
            "v_shore_threshold_s", "v_center_threshold_s", "a_center", "b_center", "a_shore", "solver_version")


def utc(t) -> datetime:
    """A timezone-aware UTC datetime from an ISO 8601 string (``Z`` or an offset) or datetime."""
    if isinstance(t, str):
        t = datetime.fromisoformat(t.replace("Z", "+00:00"))
    if not isinstance(t, datetime) or t.tzinfo is None:
        raise ValueError(f"time {t!r} must be a timezone-aware datetime (UTC)")
    return t.astimezone(timezone.utc)


@dataclass(frozen=True)
class GridSpec:
    """The policy grid (metres, projected CRS): west/south edges x0/y0, cell sizes dx/dy,
    columns nx, rows ny; arrays are ``[iy, ix]`` with y increasing with the row index."""

    x0: float
    y0: float
    dx: float
    dy: float
    nx: int
    ny: int

    @property
    def shape(self) -> tuple[int, int]:
        return (self.ny, self.nx)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the cell edges, metres."""
        return (self.x0, self.y0, self.x0 + self.nx * self.dx, self.y0 + self.ny * self.dy)

    def cell(self, x: float, y: float) -> tuple[int, int] | None:
        """(iy, ix) of the cell holding point (x, y) metres, or None outside the grid."""
        fx = (x - self.x0) / self.dx
        fy = (y - self.y0) / self.dy
        if not (0.0 <= fx < self.nx and 0.0 <= fy < self.ny):
            return None
        return int(fy), int(fx)


def grid_attrs(attrs) -> tuple[str, GridSpec]:
    """(crs as given, :class:`GridSpec`) from a dataset's flat ``grid_*`` attributes (policies,
    inputs, analyses: docs/interfaces.md); a missing one raises ``ValueError`` naming it."""
    try:
        return str(attrs["grid_crs"]), GridSpec(float(attrs["grid_x0"]), float(attrs["grid_y0"]), float(attrs["grid_dx"]),
                                                float(attrs["grid_dy"]), int(attrs["grid_nx"]), int(attrs["grid_ny"]))
    except KeyError as exc:
        raise ValueError(f"dataset has no grid description: missing attribute {exc}") from None


def windows(attrs) -> tuple[tuple[datetime, datetime], ...]:
    """The validity windows (UTC, half-open [from, to), sorted): attribute ``windows`` (a JSON
    list of [from, to] pairs, or the list itself) when present and not empty, else the single
    window ``[valid_from, valid_to]``. An empty window is an error."""
    raw = attrs.get("windows")
    pairs = json.loads(raw) if isinstance(raw, str) else raw
    if not pairs:
        pairs = [[attrs["valid_from"], attrs["valid_to"]]]
    out = []
    for pair in pairs:
        a, b = utc(pair[0]), utc(pair[1])
        if not a < b:
            raise ValueError(f"policy window {list(pair)} is empty (from must be before to)")
        out.append((a, b))
    return tuple(sorted(out))


@dataclass(frozen=True)
class PolicyAttrs:
    """A policy's attributes, typed: ``region_id``, ``variant`` (path variant), ``phase`` (tide
    phase name), ``tide_time`` and ``windows`` (UTC), ``crs`` ("EPSG:nnnn"), ``grid``
    (:class:`GridSpec`, metres), ``v_shore_threshold_s``/``v_center_threshold_s`` (s),
    ``a_center``/``b_center``/``a_shore`` (m/s), ``solver_version``."""

    region_id: str
    variant: str
    phase: str
    tide_time: datetime
    windows: tuple
    crs: str
    grid: GridSpec
    v_shore_threshold_s: float
    v_center_threshold_s: float
    a_center: float
    b_center: float
    a_shore: float
    solver_version: str

    @property
    def epsg(self) -> int:
        return int(self.crs.split(":")[1])

    @property
    def start(self) -> datetime:
        """The start of the policy's first window (UTC)."""
        return self.windows[0][0]


def read_attrs(attrs) -> PolicyAttrs:
    """Typed :class:`PolicyAttrs` of a policy dataset's attribute mapping (``ds.attrs``); a
    missing attribute or a CRS that is not an EPSG code raises ``ValueError`` naming it."""
    missing = [k for k in REQUIRED if k not in attrs]
    if missing:
        raise ValueError(f"not a driftnav policy: missing attribute(s) {missing}")
    crs = str(attrs["grid_crs"]).upper()
    if not crs.startswith("EPSG:"):
        raise ValueError(f"policy grid_crs {crs!r} is not an EPSG code")
    grid = grid_attrs(attrs)[1]
    return PolicyAttrs(region_id=str(attrs["region_id"]), variant=str(attrs["path_variant"]),
                       phase=str(attrs["tide_phase"]), tide_time=utc(attrs["tide_time"]), windows=windows(attrs),
                       crs=crs, grid=grid, v_shore_threshold_s=float(attrs["v_shore_threshold_s"]),
                       v_center_threshold_s=float(attrs["v_center_threshold_s"]),
                       a_center=float(attrs["a_center"]), b_center=float(attrs["b_center"]),
                       a_shore=float(attrs["a_shore"]), solver_version=str(attrs["solver_version"]))
