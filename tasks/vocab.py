"""Shared vocabulary of the pipeline: tide phases, path variants, policy parameters.

One definition each, imported by ingest, solve, flows and (later) deploy and hardware.
Times are timezone-aware UTC ``datetime`` objects; speeds m/s; durations seconds.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from datetime import datetime, timezone


def _utc(t: datetime | str) -> datetime:
    if isinstance(t, str):
        t = datetime.fromisoformat(t.replace("Z", "+00:00"))
    if t.tzinfo is None:
        raise ValueError(f"time {t!r} has no timezone; driftnav stores UTC-aware times")
    return t.astimezone(timezone.utc)


@dataclass(frozen=True)
class TidePhase:
    """A tide phase: a name, the representative time of its flow field, and the window
    [valid_from, valid_to) during which a drifter uses the policy built from it (UTC).

    ``windows``: every [from, to) interval of the day the phase serves (a tidal stage recurs:
    two floods a day), sorted, disjoint; ``valid_from``/``valid_to`` are the first of them.
    Default: the single window (valid_from, valid_to). ``time`` lies in one of the windows."""

    name: str
    time: datetime
    valid_from: datetime
    valid_to: datetime
    windows: tuple = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "time", _utc(self.time))
        object.__setattr__(self, "valid_from", _utc(self.valid_from))
        object.__setattr__(self, "valid_to", _utc(self.valid_to))
        wins = tuple((_utc(a), _utc(b)) for a, b in self.windows) or ((self.valid_from, self.valid_to),)
        object.__setattr__(self, "windows", wins)
        if wins[0] != (self.valid_from, self.valid_to):
            raise ValueError(f"tide phase {self.name!r}: valid_from/valid_to must be its first window "
                             f"{wins[0][0]} .. {wins[0][1]}")
        for (a, b), (c, _) in zip(wins, wins[1:] + ((None, None),)):
            if not a < b or (c is not None and not b <= c):
                raise ValueError(f"tide phase {self.name!r}: windows must be non-empty, sorted and disjoint")
        if not any(a <= self.time < b for a, b in wins):
            raise ValueError(
                f"tide phase {self.name!r}: time {self.time} outside its validity window(s) "
                f"[{self.valid_from}, {self.valid_to})"
            )

    def to_dict(self) -> dict:
        d = {
            "name": self.name,
            "time": self.time.isoformat(),
            "valid_from": self.valid_from.isoformat(),
            "valid_to": self.valid_to.isoformat(),
        }
        if len(self.windows) > 1:
            d["windows"] = [[a.isoformat(), b.isoformat()] for a, b in self.windows]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TidePhase":
        return cls(d["name"], d["time"], d["valid_from"], d["valid_to"], tuple(map(tuple, d.get("windows", ()))))


@dataclass(frozen=True)
class PathVariant:
    """A path choice at a fork: region expressions over named GIS layers (SPEC §5)
    for the shore target, the centre target and the avoid (land) set of V_center."""

    name: str
    t_shore: str
    t_center: str
    avoid: str = "R1"


@dataclass(frozen=True)
class PolicyParams:
    """Controller and solver parameters of one policy (SPEC §4, §6).

    a_shore: worst push toward the bank used for V_shore (m/s, with b̄ = 0);
    a_center: drifter propulsion ā for V_center (m/s); b_center: disturbance b̄ (m/s);
    v_center_threshold_s / v_shore_threshold_s: the controller's 8 s / 300 s thresholds;
    horizon_*_s: solve horizons (s), V = inf beyond; accuracy: solver accuracy level;
    paper_mode: V_center without the avoid set, as in the paper, for comparison;
    window_bounds: how the tide phase's window deviation δ enters the bounds (a_shore + δ,
    b_center + δ): "max" (water-wide max, conservative), "p95", or "off" (the paper's fixed
    a_shore and b̄, for comparison) — see tasks/solve/window.py;
    method: the MTTR solver of both maps, "levelset" (default, time-stepped φ) or "sweep" (the
    stationary solver, tasks/solve/sweep.py: several times cheaper, V not yet within the level
    set's agreement bar, so never the default) — see :func:`tasks.solve.mttr.mttr`.
    """

    a_shore: float = 0.1
    a_center: float = 0.6
    b_center: float = 0.1
    v_center_threshold_s: float = 8.0
    v_shore_threshold_s: float = 300.0
    horizon_shore_s: float = 600.0
    horizon_center_s: float = 900.0
    accuracy: str = "high"
    paper_mode: bool = False
    window_bounds: str = "max"
    method: str = "levelset"

    def __post_init__(self) -> None:
        for k in ("a_shore", "a_center", "v_center_threshold_s", "v_shore_threshold_s",
                  "horizon_shore_s", "horizon_center_s"):
            if not getattr(self, k) > 0:
                raise ValueError(f"policy parameter {k} must be positive, got {getattr(self, k)}")
        if self.window_bounds not in ("max", "p95", "off"):
            raise ValueError(f"policy parameter window_bounds must be 'max', 'p95' or 'off', got {self.window_bounds!r}")
        if self.method not in ("levelset", "sweep"):
            raise ValueError(f"policy parameter method must be 'levelset' or 'sweep', got {self.method!r}")
        if not 0 <= self.b_center < self.a_center:
            raise ValueError(
                f"policy parameter b_center (disturbance {self.b_center} m/s) must be >= 0 and "
                f"smaller than a_center (propulsion {self.a_center} m/s)"
            )

    def to_dict(self) -> dict:
        return asdict(self)
