"""Registration of a run's products in the catalog, with lineage: what each product was derived
from (policy <- regrid + mask <- forecast + layers + config; figure <- policy). Called by the
flow process only (the catalog's single writer), after every stage has succeeded, so a failed
run registers nothing and a rerun registers the same content-addressed ids. Plain functions:
``cat`` is a ``catalog.Catalog`` (passed in, so ``tasks`` does not import ``catalog``) and
``built`` the small dict of ``flows.policies.build_policies`` (paths, phases, parameters)."""

from __future__ import annotations

from importlib.metadata import version
from pathlib import Path

from catalog.atomic import atomic_output
from tasks.solve import SOLVER_VERSION


def code_version() -> str:
    """The code that made a product: package and solver versions (recorded with each asset)."""
    return f"driftnav {version('driftnav')} solver {SOLVER_VERSION}"


def register_policies(cat, built: dict, *, flow_run_id: str | None) -> dict:
    """Register forecast, layers, config, regrid, masks, policies and figures in one catalog
    transaction (a reader sees the whole run or none of it); return their ids."""
    with cat.batch() as batch:
        return _register(batch, built, flow_run_id=flow_run_id)


def register_mission(cat, mission, record_path, built: dict, ids: dict, *, date: str,
                     flow_run_id: str | None) -> tuple[str, dict]:
    """Write the mission's record (``mission``: a ``tasks.mission.Mission``; its assignment and
    the policy ids per variant and phase) atomically at ``record_path`` and register it (kind
    ``mission``, derived from its policies); return (mission id, {variant: {phase: policy id}})."""
    policies: dict = {}
    for p in ids["policies"]:
        policies.setdefault(p["variant"], {})[p["phase"]] = p["policy"]
    record = Path(record_path)
    with atomic_output(record, ".json.part") as tmp:
        Path(tmp).write_text(mission.to_json(policies))
    inputs = built["inputs"]
    phases = inputs["phases"]
    mission_id = cat.register(str(record), "mission", region=built["region_id"], crs=inputs["crs"],
                              bbox=tuple(inputs["bbox"]), time_start=phases[0]["valid_from"],
                              time_end=phases[-1]["valid_to"], mission=mission.name, flow_run_id=flow_run_id,
                              code_version=code_version(), properties={"counts": mission.counts(), "date": date},
                              derived_from=[p["policy"] for p in ids["policies"]])
    return mission_id, policies


def _register(cat, built: dict, *, flow_run_id: str | None) -> dict:
    inputs, forecast = built["inputs"], built["forecast"]
    region, crs, bbox = built["region_id"], inputs["crs"], tuple(inputs["bbox"])
    common = {"region": region, "crs": crs, "flow_run_id": flow_run_id, "code_version": code_version()}
    phases = inputs["phases"]
    day = (phases[0]["valid_from"], phases[-1]["valid_to"])
    ids: dict = {}
    ids["config"] = cat.register(built["region_path"], "config", **common,
                                 properties={"what": "region config"})
    ids["layers"] = cat.register(inputs["layers_path"], "layers", bbox=bbox, **common,
                                 properties={"what": "GIS layers (GeoPackage)"})
    # a corrected forecast derives from the analysis that corrected it (tasks.assimilate.feedback)
    ids["forecast"] = cat.register(forecast["path"], "forecast", time_start=day[0], time_end=day[1],
                                   **common, properties={"source": forecast["source"]},
                                   derived_from=[(c["analysis_id"], "correction")
                                                 for c in forecast.get("corrections") or []])
    ids["regrid"] = cat.register(inputs["inputs_path"], "regrid", bbox=bbox, time_start=day[0],
                                 time_end=day[1], **common,
                                 derived_from=[ids["forecast"], ids["layers"], ids["config"]],
                                 properties={"phases": [p["name"] for p in phases], "date": built["date"]})
    ids["mask"] = cat.register(inputs["masks_path"], "mask", bbox=bbox, **common,
                               derived_from=[ids["layers"], ids["config"]],
                               properties={"variants": built["variants"]})
    by_phase = {p["name"]: p for p in phases}
    ids["policies"] = []
    for r in built["policies"]:
        ph = by_phase[r["phase"]]
        pid = cat.register(r["path"], "policy", bbox=bbox, time_start=ph["valid_from"], time_end=ph["valid_to"],
                           tide_phase=r["phase"], path_variant=r["variant"], **common,
                           derived_from=[ids["regrid"], ids["mask"]],
                           properties={"cache_key": r["key"], "date": built["date"], **{
                               k: built["params"][k] for k in ("v_shore_threshold_s", "v_center_threshold_s",
                                                               "a_shore", "a_center", "b_center")}})
        fid = cat.register(r["figure"], "figure", bbox=bbox, time_start=ph["valid_from"], time_end=ph["valid_to"],
                           tide_phase=r["phase"], path_variant=r["variant"], **common, derived_from=[pid],
                           properties={"what": "policy plot"})
        ids["policies"].append({"phase": r["phase"], "variant": r["variant"], "policy": pid, "figure": fid})
    return ids
