"""Numbers an operator reads about one policy: how much of the water is danger / target region
under the controller's thresholds (SPEC §6), and how much of it can reach the centre at all."""

from __future__ import annotations

import numpy as np
import xarray as xr


def controller_regions(ds: xr.Dataset) -> tuple[np.ndarray, np.ndarray]:
    """(L, D) boolean ``[iy, ix]`` masks of a policy dataset (SPEC §6):
    L = {V_center <= v_center_threshold_s} ∩ C,  D = {V_shore <= v_shore_threshold_s} \\ L."""
    vc, vs = ds["v_center"].values, ds["v_shore"].values
    center = ds["t_center"].values.astype(bool)
    target = (vc <= float(ds.attrs["v_center_threshold_s"])) & center
    danger = (vs <= float(ds.attrs["v_shore_threshold_s"])) & ~target
    return target, danger


def policy_summary(ds: xr.Dataset) -> dict:
    """Fractions of water cells (not in the avoid set) in D and L, with finite V_center, and
    with a defined bearing; also the range of V_center over water (seconds)."""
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
    }
