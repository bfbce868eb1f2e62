"""Catalog registration of the solve stage's products, with lineage: each policy (derived from
the regridded inputs and the masks it was solved on; its thresholds and bounds as properties)
and its figure (derived from the policy). The stage's one registration module;
``tasks.lineage.register_policies`` calls it inside the run's one catalog transaction. ``cat``
is a catalog batch passed in; ``built`` the small dict of ``flows.policies.build_policies``;
``ingest_ids`` what ``tasks.ingest.register.register_ingest`` returned.

Units: bbox metres in the region CRS; thresholds seconds, bounds m/s; times UTC ISO strings.
"""

from __future__ import annotations

POLICY_PROPERTIES = ("v_shore_threshold_s", "v_center_threshold_s", "a_shore", "a_center", "b_center")


def register_solved(cat, built: dict, ingest_ids: dict, common: dict) -> list[dict]:
    """Register every policy of ``built`` and its figure; returns ``[{"phase", "variant",
    "policy", "figure"}]`` in the order of ``built["policies"]``."""
    inputs = built["inputs"]
    bbox = tuple(inputs["bbox"])
    by_phase = {p["name"]: p for p in inputs["phases"]}
    out = []
    for r in built["policies"]:
        ph = by_phase[r["phase"]]
        pid = cat.register(r["path"], "policy", bbox=bbox, time_start=ph["valid_from"], time_end=ph["valid_to"],
                           tide_phase=r["phase"], path_variant=r["variant"], **common,
                           derived_from=[ingest_ids["regrid"], ingest_ids["mask"]],
                           properties={"cache_key": r["key"], "date": built["date"],
                                       **{k: built["params"][k] for k in POLICY_PROPERTIES}})
        fid = cat.register(r["figure"], "figure", bbox=bbox, time_start=ph["valid_from"], time_end=ph["valid_to"],
                           tide_phase=r["phase"], path_variant=r["variant"], **common, derived_from=[pid],
                           properties={"what": "policy plot"})
        out.append({"phase": r["phase"], "variant": r["variant"], "policy": pid, "figure": fid})
    return out
