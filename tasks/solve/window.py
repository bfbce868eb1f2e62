"""Bounds that keep a policy safe over its whole tide-phase window (SPEC §2, §4).

Inside a window the real flow is w(x, t) = w_rep(x) + Δw(x, t) with |Δw| ≤ δ(x) (tasks/ingest/
deviation.py). For V_shore the extra flow is one more push toward the bank, for V_center one more
disturbance against the propulsion, so

    V_shore:  push ā_shore = a_shore + δ̂,    V_center:  b̄ = b_center + δ̂

with δ̂ a scalar, because ``tasks.solve.mttr`` takes scalar control and disturbance bounds. With
``window_bounds: max`` δ̂ = max over water of δ(x) ≥ δ(x) everywhere, so both bounds dominate
the true ones at every cell: strictly conservative (a field bound would be tighter near slow
banks, which the solver cannot take). ``p95`` uses the 95th percentile: tighter bands, but the
fastest 5 % of the water (the thalweg at the fork) can see more than the bound — not strictly
conservative; offered for comparison, not the default. ``off`` keeps the paper's fixed a_shore
and b̄.

If b_center + δ̂ ≥ a_center the drifter cannot make headway (s = ā − b̄ − δ̂ ≤ 0) and V_center
would be inf everywhere. The tide rule subdivides such phases at ingest; a window that still has
no headway (the splits ran out) is refused
(:class:`tasks.solve.checks.PolicyRefused`, one line naming the phase and what to change). It
is never solved with δ dropped: that made conservatism run backwards (a larger δ gave a
*smaller* danger region), while with the bounds above D only grows with δ. Configured clock
and explicit-time windows are cut into pieces like the tide rule's (tasks/ingest/tides.py);
N equal windows forced for a quick run (``--phases N``) are the paper's behaviour and get its
fixed bounds, every phase alike and said so. Speeds m/s.
"""

from __future__ import annotations

from typing import NamedTuple

from tasks.solve.checks import PolicyRefused
from tasks.vocab import PolicyParams


FORCED_RULE = "off: --phases N equal clock windows, the paper's fixed bounds"


class WindowBounds(NamedTuple):
    """The bounds one policy is solved with, and the δ they come from (m/s)."""

    a_shore_m_s: float            # push of V_shore
    b_center_m_s: float           # disturbance of V_center
    delta_max_m_s: float
    delta_p95_m_s: float
    s_worst_m_s: float            # a_center − b_center − delta_max: the headway at the worst cell
    bounds_rule: str              # "max", "p95", "off" or FORCED_RULE
    phase_rule: str = "clock"
    phase_note: str = ""

    def to_dict(self) -> dict:
        return {k: (round(v, 9) if isinstance(v, float) else v) for k, v in self._asdict().items()}


def window_bounds(params: PolicyParams, delta_max_m_s: float = 0.0, delta_p95_m_s: float = 0.0, *,
                  phase_rule: str = "clock", phase_note: str = "", phase: str = "",
                  forced: bool = False) -> WindowBounds:
    """The V_shore push and V_center disturbance of a phase with window deviation δ (max, p95
    over water, m/s) under ``params.window_bounds``; :class:`PolicyRefused` when the window
    leaves no headway (b_center + δ̂ ≥ a_center). ``phase``: its name, for that message.
    ``forced``: the windows are N equal clock windows forced for a quick run (``--phases N``):
    every phase of the run gets the paper's fixed bounds, said in ``bounds_rule`` (and by a
    ``warning:`` line, tasks/solve/checks.py), so D does not depend on δ at all within the run."""
    dmax, d95 = float(delta_max_m_s), float(delta_p95_m_s)
    if not (dmax >= 0 and d95 >= 0):
        raise ValueError(f"window deviation must be >= 0 m/s, got max {dmax!r}, p95 {d95!r}")
    s_worst = params.a_center - params.b_center - dmax
    mode = params.window_bounds
    if mode == "off" or forced:
        rule = "off" if mode == "off" else FORCED_RULE
        return WindowBounds(params.a_shore, params.b_center, dmax, d95, s_worst, rule, phase_rule, phase_note)
    d = dmax if mode == "max" else d95
    if params.b_center + d >= params.a_center:
        name = f"tide phase {phase!r}" if phase else "a tide phase"
        raise PolicyRefused(
            f"{name}: no headway in its window (b_center + delta_{mode} = {params.b_center + d:.3f} m/s "
            f">= a_center = {params.a_center:g} m/s: the flow changes more within the window than the "
            f"drifter can out-run); use shorter windows (tide_phases.rule: tide subdivides them, or a "
            f"larger tide_phases.count / --phases), or a faster drifter (policy.a_center)")
    return WindowBounds(params.a_shore + d, params.b_center + d, dmax, d95, s_worst, mode, phase_rule, phase_note)
