"""The on-board hybrid automaton (SPEC §6, paper §III-D, Fig. 5): drift, actuate, failsafe.

    drift   -> actuate  when the fix is in D = {V_shore <= 300 s} \\ L
    actuate -> drift    when the fix is in L = {V_center <= 8 s} ∩ C     (automaton "spec")
    any     -> failsafe (motors off) while a cause below holds; back to the remembered
                        drift/actuate mode by itself when it clears

Three automata share D, the failsafes and the bank rule; they differ in where an actuation
ends and ("dwell") where in D it begins (``ControllerConfig.automaton``; the default is "dwell":
at least as safe, as successful and richer in passive data than SPEC §6 in every run measured,
docs/benchmarks.md; on a policy without V_drift it flies SPEC §6 exactly):

- ``"spec"``: SPEC §6 as written, the actuation ends on entering L (or, with
  ``return_v_center_s``, deeper inside it).
- ``"cross"``: the actuation that began in D flies the policy's bearing into L as SPEC §6 does,
  then holds one heading across the channel — the return's last bearing (or, with
  ``cross_heading="track"``, square to the track of the drift that ended in D; not the default:
  not yet measured in the hydro truth) — and crosses the drift-safe water (C outside D: L and
  the core beyond it) to its far edge: it ends where the point ``cross_lookahead_m`` ahead
  leaves that water (the second hysteresis level), or after ``cross_max_s``. Why: a drifter
  enters D on the side the push (wind, cross-current) carries it to, so the far edge is the
  upwind one, and the drift back across the whole drift-safe water lasts longer than the seconds
  SPEC §6 leaves between L's edge and D (measured: docs/benchmarks.md, the "cross" automaton).
  Safety is SPEC §6's: the motors stop only outside D, D still triggers an actuation from any
  drift, and a crossing that meets D (an overshoot, the unselected
  branch's lane) flies the policy's bearing back to L and ends there like SPEC §6.

- ``"dwell"``: uses the policy's passive drift time V_drift (s; the shore's forecast flow plus
  leeway x the forecast wind, :mod:`tasks.solve.drift`). Danger is SPEC §6's D narrowed to
  where V_drift <= ``dwell_enter_s``: a cell of D from which the motors-off drift does not
  reach T_shore or land for that long needs no thrust yet (T_shore itself, V_drift = 0, is
  always danger, and so is the lane of the branch not taken: it is part of T_shore). Once it
  must actuate it returns to L on the policy's bearing as SPEC §6 does, then climbs V_drift
  (the heading up its gradient) until V_drift >= ``dwell_exit_s`` — the second hysteresis
  level: a drift that starts there lasts about that long before it needs the motors again —
  or until the point ``dwell_lookahead_m`` ahead leaves C or has a smaller V_drift (the ridge),
  or after ``dwell_max_s``. A climb that meets the (narrowed) danger flies the policy back to L
  and climbs once more from there (``DWELL_CLIMBS``), then ends at L as SPEC §6 does. Why: in a steady cross-push the 300 s band covers C \\ L, so any stop at L
  re-enters D within seconds (docs/benchmarks.md, "A deeper return"); the time the drift
  really has is what decides when thrust is needed. A policy without V_drift: SPEC §6.

L and D come from :func:`hardware.regions.controller_masks` (the one definition; applied to the
whole map once when a policy is installed, then looked up), at the cell holding the fix (nearest-cell semantics: a mask cell belongs to its set as a whole square,
as in the solver). The thresholds, ā and C come from the policy file. Because L and D are
disjoint and a mode changes only on entering the *other* set, the automaton has hysteresis by
construction: a fix dithering at the edge of D does not toggle the motors.

Heading: the bearing map is interpolated bilinearly between the four cell centres around the fix
as unit vectors (sin b, cos b) — never as numbers, so 359° and 1° average to 0°, not 180° — with
NaN neighbours left out; if the neighbours cancel out (|mean vector| < 0.5, a ridge of V) the
fix's own cell's bearing is used. No thrust without a finite bearing at the fix's own cell.

Failsafe causes (``Command.reason``; checked in this order): ``no_fix`` (no position, quality
0, too few satellites), ``bad_hdop``, ``clock_jump`` (GPS time between two fixes differs from
the monotonic clock's by more than ``max_clock_jump_s``, or goes back), ``stale_fix`` (no new fix
for more than ``missed_periods`` GPS periods, reported by :meth:`Controller.idle`),
``no_policy`` (no installed policy serves the fix's UTC time or it has expired),
``outside_grid``, ``on_land`` (the policy's avoid set, farther than ``bank_cells`` from its
water), ``nan_at_cell`` (V_shore or V_center NaN at the cell), ``no_bearing`` (actuation
needed but the bearing is undefined there).

Near the bank (SPEC §6): a fix on land within ``bank_cells`` cells of the water is most likely
GPS noise at the bank, and switching the motors off there lets the current finish the job (a
flood river grounded every drifter that way). The drifter instead drives away from the bank
at full thrust toward the nearest water cell (``leave_bank``, mode actuate, so the data is not
taken for passive drift) and stays in actuate until it reaches L, as after ``enter_danger``.
The nearest water cell of every land cell of that band is found once per policy when it is
installed, from the decoded masks (no shore code, no projection library). Motors-off stays the
answer to a doubt about the policy itself (missing, corrupt, foreign, NaN) and to a fix deep
inland.

Plain Python + numpy (runs on the drifter); positions are projected with :mod:`hardware.geodesy`.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from datetime import datetime
from typing import Iterable, NamedTuple

import numpy as np

from hardware.geodesy import to_utm, utm_zone
from hardware.regions import controller_masks

FAILSAFE_REASONS = ("no_fix", "bad_hdop", "clock_jump", "stale_fix", "no_policy", "outside_grid", "on_land",
                    "nan_at_cell", "no_bearing")
AUTOMATA = ("spec", "cross", "dwell")   # ControllerConfig.automaton: where an actuation ends (module docstring)
DWELL_CLIMBS = 2   # "dwell": climbs per actuation (a climb that meets danger returns to L and may climb once more)


class Command(NamedTuple):
    """What the motors do after a fix: mode ("drift" | "actuate" | "failsafe"), heading (compass
    degrees clockwise from grid north, None unless actuating), thrust (m/s; 0 = motors off), and
    reason (why the mode changed at this fix, or why failsafe holds; None otherwise)."""

    mode: str
    heading_deg: float | None
    thrust: float
    reason: str | None


@dataclass(frozen=True)
class ControllerConfig:
    """period_s: GPS fix period (s); missed_periods: fixes that may be missed before stale_fix;
    min_fix_quality / min_sats / max_hdop: fix acceptance; max_clock_jump_s: tolerated
    disagreement (s) between GPS time and the monotonic clock from one fix to the next;
    motors_enabled=False: a passive drifter (the automaton stays in drift; failsafes still log);
    bank_cells: width (cells) of the land band next to the water where a fix means "drive back
    to the water" rather than motors off (0: always motors off on land);
    automaton: "dwell" (the default: actuate where the forecast drift meets the bank within
    ``dwell_enter_s``, climb V_drift after L; SPEC §6 on a policy without V_drift), "spec"
    (SPEC §6 as written: stop on entering L) or "cross" (stop on the far side of the path's
    water), module docstring;
    return_v_center_s: a deeper return level (s): the return leg that began in D
    ends only where V_center <= this (0: inside T_center itself) within C, deeper than L's edge;
    None keeps SPEC §6's automaton as written (the actuation ends on entering L);
    cross_lookahead_m ("cross"): the crossing ends where the point this far ahead (m) along its
    heading leaves the drift-safe water (in D, outside C or the grid) — the second hysteresis
    level: the drift starts at the far edge of the water outside D, not at L's near edge;
    cross_max_s: the longest crossing (s, monotonic clock) before the motors stop anyway
    (outside D: a crossing in D is a return); cross_heading: "track" — square to the track of
    the drift before (m: at least ``cross_track_min_m`` long, and at most
    ``cross_track_max_turn_deg`` from the return's bearing, else that bearing) — or "bearing"
    (the return's last bearing); dwell_enter_s / dwell_exit_s / dwell_lookahead_m /
    dwell_max_s ("dwell", module docstring): the passive drift time (s) below which D triggers
    an actuation, the one the climb after L goes up to, the look-ahead (m) and the longest
    climb (s)."""

    period_s: float = 2.0
    missed_periods: int = 2
    min_fix_quality: int = 1
    min_sats: int = 4
    max_hdop: float = 5.0
    max_clock_jump_s: float = 1.0
    motors_enabled: bool = True  # False: a passive drifter (thrusters disabled): never actuates
    bank_cells: int = 3          # land within this many cells of the water: drive back (leave_bank)
    automaton: str = "dwell"     # "dwell" (default), "spec" (SPEC §6: stop on entering L), "cross" (far side)
    return_v_center_s: float | None = None  # "spec": None stops on entering L; else deeper (see step)
    cross_lookahead_m: float = 15.0  # "cross": end where the point this far ahead leaves the water outside D
    cross_max_s: float = 240.0       # "cross": the longest crossing (s)
    cross_heading: str = "bearing"   # "cross": "bearing" (the return's) or "track" (square to the last drift)
    cross_track_min_m: float = 20.0  # "cross": a shorter drift gives no track
    cross_track_max_turn_deg: float = 60.0  # "cross": the square may turn this far from the return's bearing
    dwell_enter_s: float = 60.0      # "dwell": in D, actuate only where V_drift <= this (s)
    dwell_exit_s: float = 900.0      # "dwell": after L, climb V_drift until it is >= this (s)
    dwell_lookahead_m: float = 15.0  # "dwell": end the climb where the point this far ahead leaves C or is lower
    dwell_max_s: float = 300.0       # "dwell": the longest climb (s)

    def __post_init__(self):
        if self.automaton not in AUTOMATA:
            raise ValueError(f"unknown controller automaton {self.automaton!r}; choose one of "
                             f"{', '.join(AUTOMATA)} (ControllerConfig.automaton)")
        if self.cross_heading not in ("track", "bearing"):
            raise ValueError(f"unknown crossing heading {self.cross_heading!r}; choose track or bearing "
                             "(ControllerConfig.cross_heading)")
        for name in ("cross_lookahead_m", "cross_max_s", "cross_track_min_m", "cross_track_max_turn_deg",
                     "dwell_enter_s", "dwell_exit_s", "dwell_lookahead_m", "dwell_max_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"ControllerConfig.{name} must be a finite number >= 0, got {v}")

    @property
    def stale_after_s(self) -> float:
        """More than ``missed_periods`` missed: no fix for (missed_periods + 1) periods, plus a
        quarter period of jitter."""
        return (self.missed_periods + 1.25) * self.period_s


class Decision(NamedTuple):
    """The controller's view of one fix, for the log: position (m, policy CRS), policy id."""

    command: Command
    x: float | None
    y: float | None
    policy_id: str | None


def nearest_water(avoid: np.ndarray, band: int) -> tuple[np.ndarray, np.ndarray]:
    """For each land cell (``avoid``, bool ``[iy, ix]``) within ``band`` cells of the water, the
    row and column of its nearest water cell by distance between cell centres (-1 elsewhere).

    Exact within the band: candidate offsets are tried nearest first, and a cell keeps the
    first water cell it finds. Plain numpy (runs on the drifter; scipy's distance transform
    would do the same but is not an on-board dependency)."""
    avoid = np.asarray(avoid, dtype=bool)
    ny, nx = avoid.shape
    row = np.full((ny, nx), -1, dtype=np.int32)
    col = np.full((ny, nx), -1, dtype=np.int32)
    if band <= 0:
        return row, col
    offsets = sorted(((dy, dx) for dy in range(-band, band + 1) for dx in range(-band, band + 1)
                      if 0 < dy * dy + dx * dx <= band * band), key=lambda o: (o[0] ** 2 + o[1] ** 2, o))
    jj, ii = np.indices((ny, nx))
    for dy, dx in offsets:
        sj, si = jj + dy, ii + dx
        inside = (sj >= 0) & (sj < ny) & (si >= 0) & (si < nx)
        hit = np.zeros((ny, nx), dtype=bool)
        hit[inside] = ~avoid[sj[inside], si[inside]]
        new = avoid & hit & (row < 0)
        row[new], col[new] = sj[new], si[new]
    return row, col


def climb_bearing(v_drift: np.ndarray, avoid: np.ndarray, spacing: tuple[float, float],
                  cap_s: float) -> np.ndarray:
    """Compass bearing (deg, ``[iy, ix]``; spacing (dy, dx) m) up the gradient of the passive drift time, NaN on land
    or where it is flat. V_drift is capped at ``cap_s`` (inf: "long enough") and land counts as
    0 s (the bank), so the gradient points away from the banks the drift would meet."""
    t = np.where(np.asarray(avoid, dtype=bool), 0.0, np.minimum(np.nan_to_num(v_drift, nan=0.0), cap_s))
    gy, gx = np.gradient(t, float(spacing[0]), float(spacing[1]))
    out = np.degrees(np.arctan2(gx, gy)) % 360.0
    out[(np.hypot(gx, gy) == 0.0) | np.asarray(avoid, dtype=bool)] = np.nan
    return out


def _compass(dx: float, dy: float) -> float:
    """Compass bearing (degrees clockwise from grid north) of the step (dx east, dy north) m."""
    return math.degrees(math.atan2(dx, dy)) % 360.0


def _heading(policy, x: float, y: float, iy: int, ix: int, bearings=None) -> float | None:
    """Bearing at (x, y) m: bilinear on unit vectors over the 4 surrounding cell centres of the
    policy's bearing map (or ``bearings``, compass degrees ``[iy, ix]`` on the policy's grid)."""
    b = policy.bearing if bearings is None else bearings
    own = b[iy, ix]
    if not math.isfinite(own):
        return None
    g = policy.grid
    fx = (x - g.x0) / g.dx - 0.5
    fy = (y - g.y0) / g.dy - 0.5
    i0, j0 = math.floor(fx), math.floor(fy)
    tx, ty = fx - i0, fy - j0
    se = sn = wsum = 0.0
    for dj, wy in ((0, 1.0 - ty), (1, ty)):
        j = j0 + dj
        if not 0 <= j < g.ny:
            continue
        for di, wx in ((0, 1.0 - tx), (1, tx)):
            i = i0 + di
            w = wx * wy
            if w <= 0.0 or not 0 <= i < g.nx:
                continue
            v = b[j, i]
            if not math.isfinite(v):
                continue
            r = math.radians(v)
            se += w * math.sin(r)
            sn += w * math.cos(r)
            wsum += w
    if wsum <= 0.0 or math.hypot(se, sn) < 0.5 * wsum:
        return float(own) % 360.0
    return math.degrees(math.atan2(se, sn)) % 360.0


class Controller:
    """One drifter's hybrid automaton over a set of installed policies (decoded policy files).

    ``step(fix, now)`` takes a :class:`hardware.gps.GpsFix` and the monotonic clock (s) at its
    arrival and returns a :class:`Command`; ``idle(now)`` is called when no fix came in a period
    and returns the stale-fix failsafe once the fix is too old (else None). ``last`` holds the
    :class:`Decision` of the latest call (position and policy id for the log)."""

    def __init__(self, policies: Iterable = (), *, config: ControllerConfig | None = None):
        self.config = config or ControllerConfig()
        self.policies: tuple = ()
        self._zones: dict[int, object] = {}
        self.install(policies)
        self._base = "drift"       # the drift/actuate mode the automaton is in (kept through failsafe)
        self._leg = "return"       # within actuate: "return" (policy bearing, to L), "cross" (held heading), "climb"
        self._may_cross = False    # this actuation may still cross ("cross" automaton, no overshoot yet)
        self._climbs = 0           # "dwell": climbs of this actuation that met danger
        self._held: float | None = None  # the last policy bearing flown on the return (compass degrees)
        self._cross_t0 = 0.0       # monotonic s at the start of the crossing
        self._drift_from: tuple[float, float] | None = None  # first fix (m) of the current drift
        self._drift_to: tuple[float, float] | None = None    # its latest fix
        self._track: tuple[float, float] | None = None       # the last drift's displacement (m east, north)
        self._mode = "drift"       # the mode last commanded
        self._last_fix_t: datetime | None = None
        self._last_fix_mono: float | None = None
        self._last_policy: str | None = None
        self.last: Decision | None = None

    @property
    def mode(self) -> str:
        return self._mode

    def install(self, policies: Iterable) -> None:
        """Replace the installed set (the agent's atomic switch); the mode is kept."""
        pols = tuple(policies)
        for p in pols:
            if p.epsg not in self._zones:
                self._zones[p.epsg] = utm_zone(p.epsg)
        self.policies = pols
        # L and D of each policy, classified once per map by the one definition (elementwise)
        self._regions = {id(p): controller_masks(p.v_shore, p.v_center, p.path_water,
                                                 v_shore_threshold_s=p.v_shore_threshold_s,
                                                 v_center_threshold_s=p.v_center_threshold_s) for p in pols}
        # the nearest water cell of each land cell near the bank (leave_bank), once per map
        self._shore = {id(p): nearest_water(p.avoid, self.config.bank_cells) for p in pols}
        # "dwell": D narrowed to a short passive drift, and the climb's bearing map (None: SPEC §6)
        dw = self.config.automaton == "dwell"
        self._dwell = {id(p): ((self._regions[id(p)].danger & ~(p.v_drift > self.config.dwell_enter_s)),
                               climb_bearing(p.v_drift, p.avoid, (p.grid.dy, p.grid.dx), 2.0 * self.config.dwell_exit_s))
                       if dw and getattr(p, "v_drift", None) is not None else None for p in pols}
        # where an actuation ends: L (SPEC §6), or the deeper return level when configured
        r = self.config.return_v_center_s
        self._returns = {id(p): (self._regions[id(p)].target if r is None else
                                 controller_masks(p.v_shore, p.v_center, p.path_water,
                                                  v_shore_threshold_s=p.v_shore_threshold_s,
                                                  v_center_threshold_s=min(float(r), p.v_center_threshold_s)).target)
                         for p in pols}
        # the choice of policy changes only at a window edge or an expiry: cache it in between
        edges = {e for p in pols for w in p.windows for e in w} | {p.expires for p in pols}
        self._edges = sorted(edges)
        self._cached = None  # (from, to, policy)

    def policy_at(self, t: datetime):
        """The installed policy that serves UTC time ``t``: its window holds t and it has not
        expired; among several, the highest policy_version, then the latest created."""
        c = self._cached
        if c is not None and c[0] <= t < c[1]:
            return c[2]

        k = bisect.bisect_right(self._edges, t)
        lo = self._edges[k - 1] if k > 0 else datetime.min.replace(tzinfo=t.tzinfo)
        hi = self._edges[k] if k < len(self._edges) else datetime.max.replace(tzinfo=t.tzinfo)
        best = None
        for p in self.policies:
            if t < p.expires and p.serves(t):
                if best is None or (p.policy_version, p.created) > (best.policy_version, best.created):
                    best = p
        self._cached = (lo, hi, best)
        return best

    def _failsafe(self, reason: str, x=None, y=None, policy_id=None) -> Command:
        cmd = Command("failsafe", None, 0.0, reason)
        self._mode = "failsafe"
        self.last = Decision(cmd, x, y, policy_id)
        return cmd

    def idle(self, now: float) -> Command | None:
        """No fix arrived: the stale-fix failsafe when the last fix is older than allowed."""
        if self._last_fix_mono is None or now - self._last_fix_mono > self.config.stale_after_s:
            return self._failsafe("stale_fix")
        return None

    def _start_return(self) -> None:
        """A new actuation: the return leg first; it may cross when the automaton says so. The
        drift that just ended gives the track the crossing goes square to."""
        self._leg, self._held = "return", None
        self._may_cross = self.config.automaton in ("cross", "dwell")
        self._climbs = 0
        self._track = None
        if self._drift_from is not None and self._drift_to is not None:
            dx, dy = self._drift_to[0] - self._drift_from[0], self._drift_to[1] - self._drift_from[1]
            if math.hypot(dx, dy) >= self.config.cross_track_min_m:
                self._track = (dx, dy)
        self._drift_from = self._drift_to = None

    def _cross_heading(self) -> float:
        """The crossing's heading (compass degrees): square to the last drift's track (the
        current's direction there: across the channel is the shortest way and the one the push
        works against), on the side of the return's bearing; the return's bearing itself when
        there is no such track or the square is more than ``cross_track_max_turn_deg`` from it
        (slack water: the track was the push itself, not the current)."""
        held = self._held
        if self._track is None or self.config.cross_heading != "track":
            return held
        dx, dy = self._track
        best = min((_compass(dy, -dx), _compass(-dy, dx)), key=lambda h: abs((h - held + 180.0) % 360.0 - 180.0))
        return best if abs((best - held + 180.0) % 360.0 - 180.0) <= self.config.cross_track_max_turn_deg else held

    def _crossing(self, pol, in_danger: bool, x: float, y: float, now: float) -> str | None:
        """One fix of the crossing at (x, y) m: the reason when it ends (back on the return leg
        at D, or drift at the far edge), else None. The far edge: the point ``cross_lookahead_m``
        ahead along the held heading is in D, outside C or outside the grid."""
        cfg = self.config
        if in_danger:   # overshoot or the unselected branch's lane: fly the policy back to L, then stop
            self._leg, self._may_cross = "return", False
            return "enter_danger"
        r = math.radians(self._held)
        ahead = pol.grid.cell(x + cfg.cross_lookahead_m * math.sin(r), y + cfg.cross_lookahead_m * math.cos(r))
        regions = self._regions[id(pol)]
        edge = ahead is None or regions.danger[ahead] or not pol.path_water[ahead]
        if edge or now - self._cross_t0 >= cfg.cross_max_s:
            self._base, self._leg = "drift", "return"
            return "reached_far_side"
        return None

    def _climbing(self, pol, in_danger: bool, x: float, y: float, iy: int, ix: int, now: float) -> str | None:
        """One fix of the "dwell" climb at (x, y) m: the reason when it ends (back on the return
        leg in danger; drift at V_drift >= dwell_exit_s, at the ridge or C's edge ahead, after
        dwell_max_s, or where the climb has no bearing), else None. Sets the held heading."""
        cfg = self.config
        if in_danger:   # back to L on the policy's bearing; one more climb from there, then SPEC §6
            self._climbs += 1
            self._leg, self._may_cross = "return", self._climbs < DWELL_CLIMBS
            return "enter_danger"
        vd = pol.v_drift
        here = vd[iy, ix]
        heading = _heading(pol, x, y, iy, ix, self._dwell[id(pol)][1])
        stop = heading is None or not here < cfg.dwell_exit_s or now - self._cross_t0 >= cfg.dwell_max_s
        if not stop:
            r = math.radians(heading)
            ahead = pol.grid.cell(x + cfg.dwell_lookahead_m * math.sin(r), y + cfg.dwell_lookahead_m * math.cos(r))
            stop = ahead is None or not pol.path_water[ahead] or vd[ahead] < here
        if stop:
            self._base, self._leg = "drift", "return"
            return "reached_dwell"
        self._held = heading
        return None

    def step(self, fix, now: float) -> Command:
        """The command for one fix (``now``: monotonic clock at its arrival, seconds)."""
        cfg = self.config
        prev_t, prev_mono = self._last_fix_t, self._last_fix_mono
        self._last_fix_t, self._last_fix_mono = fix.t, now
        if (fix.lat is None or fix.lon is None or (fix.fix or 0) < cfg.min_fix_quality
                or (fix.sats is not None and fix.sats < cfg.min_sats)):
            return self._failsafe("no_fix")
        if fix.hdop is None or not fix.hdop <= cfg.max_hdop:
            return self._failsafe("bad_hdop")
        if prev_t is not None and fix.t is not None:
            dgps = (fix.t - prev_t).total_seconds()
            if dgps <= 0 or abs(dgps - (now - prev_mono)) > cfg.max_clock_jump_s:
                return self._failsafe("clock_jump")
        pol = self.policy_at(fix.t)
        if pol is None:
            return self._failsafe("no_policy")
        x, y = to_utm(fix.lat, fix.lon, self._zones[pol.epsg])
        cell = pol.grid.cell(x, y)
        if cell is None:
            return self._failsafe("outside_grid", x, y, pol.policy_id)
        iy, ix = cell
        if pol.avoid[iy, ix]:
            rows, cols = self._shore[id(pol)]
            if not cfg.motors_enabled or rows[iy, ix] < 0:
                return self._failsafe("on_land", x, y, pol.policy_id)
            g = pol.grid
            wx, wy = g.x0 + (cols[iy, ix] + 0.5) * g.dx, g.y0 + (rows[iy, ix] + 0.5) * g.dy
            self._base = "actuate"          # back in the water it is in D or near it: on to L
            self._start_return()
            cmd = Command("actuate", _compass(wx - x, wy - y), float(pol.a_center), "leave_bank")
            self._mode, self._last_policy = cmd.mode, pol.policy_id
            self.last = Decision(cmd, x, y, pol.policy_id)
            return cmd
        vs, vc = float(pol.v_shore[iy, ix]), float(pol.v_center[iy, ix])
        if math.isnan(vs) or math.isnan(vc):
            return self._failsafe("nan_at_cell", x, y, pol.policy_id)
        regions = self._regions[id(pol)]
        dwell = self._dwell.get(id(pol))
        danger = regions.danger if dwell is None else dwell[0]
        reason = None
        if not cfg.motors_enabled:
            pass
        elif self._base == "drift" and danger[iy, ix]:
            self._base, reason = "actuate", "enter_danger"
            self._start_return()
        elif self._base == "actuate" and self._leg == "cross":
            reason = self._crossing(pol, regions.danger[iy, ix], x, y, now)
        elif self._base == "actuate" and self._leg == "climb":
            reason = self._climbing(pol, danger[iy, ix], x, y, iy, ix, now)
        elif self._base == "actuate" and self._returns[id(pol)][iy, ix]:
            if self._may_cross and dwell is not None:
                self._leg, reason = "climb", "climbing"       # up V_drift (module docstring)
                self._cross_t0 = now
                reason = self._climbing(pol, False, x, y, iy, ix, now) or reason
            elif self._may_cross and cfg.automaton == "cross" and self._held is not None:
                self._leg, reason = "cross", "crossing"       # on across the channel (module docstring)
                self._cross_t0, self._held = now, self._cross_heading()
                reason = self._crossing(pol, False, x, y, now) or reason   # no room to cross: stop here
            else:
                self._base, reason = "drift", "reached_target"
        if self._base == "actuate" and self._leg in ("cross", "climb"):
            cmd = Command("actuate", self._held, float(pol.a_center), reason)
        elif self._base == "actuate":
            heading = _heading(pol, x, y, iy, ix)
            if heading is None or not math.isfinite(vc):
                return self._failsafe("no_bearing", x, y, pol.policy_id)
            self._held = heading
            cmd = Command("actuate", heading, float(pol.a_center), reason)
        else:
            cmd = Command("drift", None, 0.0, reason)
            if self._drift_from is None:
                self._drift_from = (x, y)
            self._drift_to = (x, y)
        if reason is None and self._mode == "failsafe":
            cmd = cmd._replace(reason="failsafe_cleared")
        elif reason is None and self._last_policy is not None and pol.policy_id != self._last_policy:
            cmd = cmd._replace(reason="policy_switch")
        self._last_policy = pol.policy_id
        self._mode = cmd.mode
        self.last = Decision(cmd, x, y, pol.policy_id)
        return cmd
