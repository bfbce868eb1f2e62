"""ON-OFF threshold rules for the SPEC §6 automaton (V_shore / V_center thresholds, seconds):
rules derived from the drifter's own parameters, wind-aware rules, the candidates the threshold
experiment searches, and the choice of a setting against the paper's over a sweep
(:mod:`tasks.simulate.experiments`), read against the motor-time bound (:mod:`tasks.simulate.bound`)."""

from __future__ import annotations

import numpy as np


def derived_v_shore_threshold(params, *, period_s: float = 2.0, missed_periods: int = 2, gps_noise_m: float = 3.0,
                              k_sigma: float = 3.0) -> float:
    """A V_shore threshold from the disturbance bound and the fix period instead of the paper's
    300 s: the controller must see D before the worst push can take the drifter ashore. It
    decides at most (missed_periods + 1) periods late (the stale-fix failsafe takes over after
    that), and a fix may lie k·σ of GPS noise on the safe side, which the push a_shore (the
    bound V_shore was solved with, m/s) covers in k·σ/a_shore seconds; thrust ā > a_shore then
    stops the approach at once (no inertia at these speeds). Seconds."""
    return float((missed_periods + 1) * period_s + k_sigma * gps_noise_m / float(params.a_shore))


def rule_thresholds(rule: dict, *, push_m_s: float) -> dict:
    """The thresholds a setting gives for a day whose forecast wind pushes a drifter at
    ``push_m_s`` (m/s, leeway x wind speed): a fixed setting ({v_shore_threshold_s,
    v_center_threshold_s}) as it is; a wind-aware one also carries ``calm_v_shore_threshold_s``
    and ``calm_push_m_s`` and uses the calm threshold while the push is at most ``calm_push_m_s``."""
    th = {k: float(rule[k]) for k in ("v_shore_threshold_s", "v_center_threshold_s") if k in rule}
    if "calm_v_shore_threshold_s" in rule and push_m_s <= float(rule["calm_push_m_s"]) + 1e-12:
        th["v_shore_threshold_s"] = float(rule["calm_v_shore_threshold_s"])
    return th


def wind_aware_threshold(params, *, calm_v_shore_threshold_s: float) -> dict:
    """A wind-aware V_shore threshold from the bounds the maps were solved with: V_shore's time
    is a worst case only while the real push toward the bank is at most a_shore, and V_center's
    way back (the bearing the motors follow) is guaranteed only while the disturbance is at most
    b̄ = b_center. On a day whose forecast wind pushes less than both (leeway x speed <=
    min(a_shore, b_center)), the controller may wait until ``calm_v_shore_threshold_s``; above
    it the disturbance-bound threshold of :func:`derived_v_shore_threshold` holds. Seconds."""
    return {"v_shore_threshold_s": float(round(derived_v_shore_threshold(params))), "v_center_threshold_s": 8.0,
            "calm_v_shore_threshold_s": float(calm_v_shore_threshold_s),
            "calm_push_m_s": float(min(params.a_shore, params.b_center))}


def threshold_candidates(params) -> dict:
    """label -> thresholds: the paper's (300 s, 8 s), the derived V_shore threshold τ, a search
    below it (τ/2, τ/4, 3τ/4: how much of the margin is needed), τ with a wider L (12 s), and
    wind-aware settings (:func:`wind_aware_threshold`: τ/4 or τ/2 on days whose forecast push is
    within the maps' bounds, τ above; τ/8 there grounds drifters at 3 m/s, docs/benchmarks-history.md).
    A wider L alone (30 s) was tried and grounds drifters: the motors stop before the drifter is
    back in the centre strip; a narrower one (4 s) and 150 s cut less (docs/benchmarks-history.md)."""
    tau = round(derived_v_shore_threshold(params))
    c = {"paper": {"v_shore_threshold_s": 300.0, "v_center_threshold_s": 8.0}}
    for vs in (tau, round(tau / 2), round(tau / 4), round(0.75 * tau)):
        c[f"vs{vs:g}-vc8"] = {"v_shore_threshold_s": float(vs), "v_center_threshold_s": 8.0}
    c[f"vs{tau:g}-vc12"] = {"v_shore_threshold_s": float(tau), "v_center_threshold_s": 12.0}
    for calm in (round(tau / 4), round(tau / 2)):
        c[f"wind{calm:g}-{tau:g}"] = wind_aware_threshold(params, calm_v_shore_threshold_s=float(calm))
    return c


def choose_thresholds(pts: list, *, baseline: str = "paper", cut: float = 0.30) -> dict:
    """Per candidate: mean motor-on over the sweep, its cut relative to ``baseline``, whether it
    holds: 0 groundings at every point where the baseline has 0 (a point where the paper's
    thresholds ground too, e.g. too coarse a policy grid, is reported, not held against a
    candidate that grounds no more there) and success >= the baseline's at every point. The
    chosen one: the largest cut among those that hold, if it is >= ``cut``; else None.
    ``bound``: the mean over the baseline's points of the motor-time bounds (on its own tracks:
    what those drifters could have saved on the paths they took, an estimate for another
    setting, whose drifters meet a slightly different push) and the cut they would give —
    "thresholds" (inside C, where any ON-OFF setting keeps them), "thresholds_release" (the same
    from the release points) and "any" (bank to bank: any controller)."""
    labs = sorted({p.thresholds for p in pts})
    base = {(p.factor, p.value): p for p in pts if p.thresholds == baseline}
    base_motor = float(np.mean([p.motor_on for p in base.values()]))
    table = {}
    for lab in labs:
        mine = [p for p in pts if p.thresholds == lab]
        m = float(np.mean([p.motor_on for p in mine]))
        holds = all((p.grounded == 0 if base[(p.factor, p.value)].grounded == 0 else
                     p.grounded <= base[(p.factor, p.value)].grounded)
                    and p.assigned >= base[(p.factor, p.value)].assigned for p in mine)
        table[lab] = {"motor_on": m, "cut": 1.0 - m / base_motor if base_motor > 0 else 0.0, "holds": holds,
                      "grounded": sum(p.grounded for p in mine), "success": sum(p.assigned for p in mine),
                      "drifters": sum(p.drifters for p in mine),
                      "unsafe_points": [f"{p.factor}={p.value:g}" for p in mine if p.grounded]}
    ok = [lab for lab in labs if lab != baseline and table[lab]["holds"] and table[lab]["cut"] >= cut]
    best = max(ok, key=lambda lab: table[lab]["cut"]) if ok else None
    bound = {}
    for key, name in (("bound_r_motor", "thresholds_release"), ("bound_c_motor", "thresholds"),
                      ("bound_motor", "any")):
        vals = [getattr(p, key) for p in base.values()]
        if vals and all(np.isfinite(vals)):
            m = float(np.mean(vals))
            bound[name] = {"motor_on": m, "cut": 1.0 - m / base_motor if base_motor > 0 else 0.0}
    return {"table": table, "chosen": best, "baseline": baseline, "bound": bound}


def _bound_fields(choice: dict) -> str:
    b = choice.get("bound", {})
    return "".join(f" {k}={100 * b[n]['cut']:.0f}%" for k, n in (("bound_cut", "thresholds"),
                                                                  ("release_bound_cut", "thresholds_release"),
                                                                  ("any_controller_cut", "any")) if n in b)


def thresholds_line(choice: dict, candidates: dict, world: str = "") -> str:
    """The experiment's last line; ``bound_cut`` / ``release_bound_cut`` / ``any_controller_cut``:
    the cut the motor-time bounds on the paper runs' tracks would give inside C / inside C from
    the releases / bank to bank (:func:`choose_thresholds`); ``world``: the scenario's fields
    (:func:`tasks.simulate.scenario.world_fields`)."""
    return _thresholds_line(choice, candidates) + _bound_fields(choice) + (f" {world}" if world else "")


def _thresholds_line(choice: dict, candidates: dict) -> str:
    b = choice["chosen"]
    if b is None:
        tab = choice["table"]
        others = [k for k in tab if k != choice["baseline"]]
        holding = [k for k in others if tab[k]["holds"]]
        s = "experiment=thresholds chosen=none"
        if holding:
            h = max(holding, key=lambda k: tab[k]["cut"])
            s += f" best_holding={h} cut={100 * tab[h]['cut']:.0f}% grounded={tab[h]['grounded']}"
        best = max(others, key=lambda k: tab[k]["cut"])
        return s + (f" largest_cut={best} cut={100 * tab[best]['cut']:.0f}% holds={tab[best]['holds']} "
                    f"grounded={tab[best]['grounded']}")
    t = choice["table"][b]
    th = candidates[b]
    calm = (f" calm_v_shore={th['calm_v_shore_threshold_s']:g}s calm_push={th['calm_push_m_s']:g}m/s"
            if "calm_v_shore_threshold_s" in th else "")
    return (f"experiment=thresholds chosen={b} v_shore={th['v_shore_threshold_s']:g}s v_center={th['v_center_threshold_s']:g}s{calm} "
            f"cut={100 * t['cut']:.0f}% grounded={t['grounded']} success={t['success']}/{t['drifters']} "
            f"baseline_success={choice['table'][choice['baseline']]['success']}/{t['drifters']}")
