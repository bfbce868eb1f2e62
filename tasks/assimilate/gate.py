"""The quality gate: an analysis is applied to the next day only where it beat the forecast on
drifters it did not fit.

Assimilation must never make tomorrow's policies worse (SPEC §7). The only evidence the shore
has is the day's own data, so the analysis is scored on it the honest way: k-fold by drifter
(``analysis.kfold_scores``), each drifter's observations predicted by a fit that never saw that
drifter. The forecast's innovations at the same observations are the baseline. The gate
applies the analysis when

- at least ``min_drifters`` drifters were held out (fewer cannot tell skill from luck),
- the held-out rms of the analysis is at most ``max_ratio`` times the forecast's, and
- at least ``min_better_fraction`` of the held-out drifters are better off individually
  (one long track cannot carry the verdict alone), and
- held out in space too (key ``space``: chequerboard tiles of channel predicted by a fit that
  saw none of their observations, ``analysis._Problem.space_score``) its rms is at most
  ``max_ratio`` times the forecast's. Why both: every release of drifters follows nearly the same
  lines, so a fit that never saw a drifter has still seen its path; a correction is applied to
  the whole channel, and only a score on water the fit did not see says whether it holds there;

otherwise the next day uses the forecast, and :class:`Decision` says why in one line.

:func:`decide` reads the scores the analysis recorded in its file (attribute ``assimilation``,
key ``heldout``) and applies the rules of today, so a stricter gate also holds back older
analyses. Units: m/s.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import xarray as xr

from catalog.ncio import NETCDF_LOCK


class Decision(NamedTuple):
    """``applied``: the analysis corrects the next day; ``reason``: one line saying why (or why
    not), with the held-out numbers."""

    applied: bool
    reason: str


@dataclass(frozen=True)
class GateSettings:
    """Thresholds of the gate (see the module docstring)."""

    min_drifters: int = 3
    max_ratio: float = 0.95
    min_better_fraction: float = 0.5


def decide_scores(heldout: dict, settings: GateSettings | None = None) -> Decision:
    """The gate on held-out scores (``analysis.kfold_scores``'s dict)."""
    g = settings or GateSettings()
    if not heldout or not heldout.get("folds"):
        why = (heldout or {}).get("reason", "no held-out scores")
        return Decision(False, f"not applied: no held-out drifters to score it on ({why})")
    n = int(heldout.get("drifters", 0))
    ra, rf = float(heldout["rms_analysis_ms"]), float(heldout["rms_forecast_ms"])
    ratio = float(heldout.get("ratio", ra / rf if rf > 0 else float("inf")))
    better = int(heldout.get("drifters_better", 0))
    nums = (f"held-out rms {ra:.4f} m/s vs forecast {rf:.4f} m/s (ratio {ratio:.3f}), "
            f"{better}/{n} drifters better, {heldout['folds']}-fold by drifter")
    if n < g.min_drifters:
        return Decision(False, f"not applied: only {n} drifters held out (need {g.min_drifters}); {nums}")
    if not ratio <= g.max_ratio:
        return Decision(False, f"not applied: it does not beat the forecast on held-out drifters (ratio > {g.max_ratio:g}); {nums}")
    if better < g.min_better_fraction * n:
        return Decision(False, f"not applied: fewer than {g.min_better_fraction:.0%} of held-out drifters better; {nums}")
    sp = heldout.get("space")
    if sp is not None:
        if not sp.get("folds"):
            return Decision(False, f"not applied: no held-out tiles of channel to score it on ({sp.get('reason', '')}); {nums}")
        sratio = float(sp["ratio"])
        nums += (f"; held out in space ({sp['folds']} tile folds of {sp['block_m']:g} m) {sp['rms_analysis_ms']:.4f} "
                 f"vs {sp['rms_forecast_ms']:.4f} m/s (ratio {sratio:.3f})")
        if not sratio <= g.max_ratio:
            return Decision(False, f"not applied: it does not beat the forecast on water the fit did not see "
                                   f"(space ratio > {g.max_ratio:g}); {nums}")
    return Decision(True, f"applied: {nums}")


def heldout_of(analysis_path) -> dict:
    """The held-out scores an analysis file recorded (``{}`` if it has none)."""
    with NETCDF_LOCK, xr.open_dataset(analysis_path, engine="netcdf4") as ds:
        raw = ds.attrs.get("assimilation")
    if raw is None:
        raise ValueError(f"{analysis_path}: not a driftnav analysis (no 'assimilation' attribute)")
    return json.loads(raw).get("heldout") or {}


def decide(analysis_path, settings: GateSettings | None = None) -> Decision:
    """Apply the gate to an analysis file (path): its recorded held-out scores against
    ``settings``' rules."""
    return decide_scores(heldout_of(Path(analysis_path)), settings)


def gate_attrs(info: dict) -> dict:
    """netCDF attributes of an analysis's gate decision (``analysis.analyse``'s ``info["gate"]``):
    ``gate_applied`` ("yes"/"no") and ``gate_reason`` (one line), for the flows to report."""
    g = info.get("gate") or decide_scores(info.get("heldout") or {})._asdict()
    return {"gate_applied": "yes" if g["applied"] else "no", "gate_reason": str(g["reason"])}
