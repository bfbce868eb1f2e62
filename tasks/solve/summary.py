"""Numbers an operator reads about one policy: how much of the water is danger / target region
under the controller's thresholds (SPEC §6), how much of it can reach the centre at all, and the
bounds the policy was solved with over its tide-phase window (SPEC §2)."""

from __future__ import annotations

import json

import numpy as np
import xarray as xr

from hardware.regions import controller_masks, path_water


def controller_regions(ds: xr.Dataset) -> tuple[np.ndarray, np.ndarray]:
    """(L, D) boolean ``[iy, ix]`` masks of a policy dataset: a thin wrapper over the one
    definition, ``hardware.regions`` (SPEC §6): C = water outside T_shore and the avoid set,
    L = {V_center <= v_center_threshold_s} ∩ C, D = {V_shore <= v_shore_threshold_s} \\ L."""
    c = path_water(ds["t_shore"].values.astype(bool), ds["avoid"].values.astype(bool))
    r = controller_masks(ds["v_shore"].values, ds["v_center"].values, c,
                         v_shore_threshold_s=float(ds.attrs["v_shore_threshold_s"]),
                         v_center_threshold_s=float(ds.attrs["v_center_threshold_s"]))
    return r.target, r.danger


def _attr_float(attrs: dict, key: str, default: float) -> float:
    v = attrs.get(key)
    return default if v is None else float(v)


def attribute_summary(a: dict) -> dict:
    """From a policy's attributes (a whole policy's ``attrs``, a tiled one's parent ``attrs``):
    the rule that made its tide phase, δ over its windows and the bounds used (m/s)."""
    a_center = _attr_float(a, "a_center", float("nan"))
    b_center = _attr_float(a, "b_center", float("nan"))
    dmax = _attr_float(a, "delta_max_m_s", 0.0)
    windows = json.loads(a["windows"]) if "windows" in a else [[a.get("valid_from", ""), a.get("valid_to", "")]]
    return {
        "phase_rule": str(a.get("phase_rule", "clock")),
        "phase_note": str(a.get("phase_note", "")),
        "windows": windows,
        "delta_p95_m_s": _attr_float(a, "delta_p95_m_s", 0.0),
        "delta_max_m_s": dmax,
        "s_worst_m_s": _attr_float(a, "s_worst_m_s", a_center - b_center - dmax),
        "a_shore_bound_m_s": _attr_float(a, "a_shore_bound_m_s", _attr_float(a, "a_shore", float("nan"))),
        "b_center_bound_m_s": _attr_float(a, "b_center_bound_m_s", b_center),
        "bounds_rule": str(a.get("bounds_rule", "off")),
    }


def policy_summary(ds: xr.Dataset) -> dict:
    """Fractions of water cells (not in the avoid set) in D and L, with finite V_center, and
    with a defined bearing; the range of V_center over water (seconds); and, from the policy's
    attributes, the rule that made its tide phase, δ over its windows and the bounds used (m/s).
    A policy written before δ existed reads as δ = 0 with the fixed bounds."""
    water = ~ds["avoid"].values.astype(bool)
    n = max(int(water.sum()), 1)
    target, danger = controller_regions(ds)
    vc = ds["v_center"].values[water]
    finite = np.isfinite(vc)
    return {
        "water_cells": int(water.sum()),
        "danger_frac": float((danger & water).sum() / n),
        "target_frac": float((target & water).sum() / n),
        "reach_center_frac": float(finite.sum() / n),
        "bearing_frac": float(np.isfinite(ds["bearing"].values[water]).sum() / n),
        "v_center_max_s": float(vc[finite].max()) if finite.any() else float("inf"),
        **attribute_summary(ds.attrs),
    }
