"""A run's registration as one catalog transaction, and the record every product carries: each
stage registers its own products (``tasks.ingest.register``: config, layers, forecast, regrid,
mask; ``tasks.solve.register``: policies and figures; ``tasks.deploy.register``;
``tasks.assimilate.register``), and :func:`register_policies` puts the first two in one
transaction with their lineage (policy <- regrid + mask <- forecast + layers + config; figure <-
policy). Called by the flow process only (the catalog's single writer), after every stage has
succeeded, so a failed run registers nothing and a rerun registers the same content-addressed
ids. ``cat`` is a ``catalog.Catalog`` passed in; ``built`` the small dict of
``flows.policies.build_policies`` (paths, phases, parameters). Also the mission's record."""

from __future__ import annotations

from importlib.metadata import version
from pathlib import Path

from catalog.atomic import atomic_output
from tasks.ingest.register import register_ingest
from tasks.solve import SOLVER_VERSION
from tasks.solve.register import register_solved
from tasks.solve.tiled_run import register_tiled_day


def code_version() -> str:
    """The code that made a product: package and solver versions (recorded with each asset)."""
    return f"driftnav {version('driftnav')} solver {SOLVER_VERSION}"


def register_policies(cat, built: dict, *, flow_run_id: str | None) -> dict:
    """Register forecast, layers, config, regrid, masks, policies and figures in one catalog
    transaction (a reader sees the whole run or none of it); return their ids. A tiled run
    (``built["tiled"]``, flows.policies.build_tiled) registers its phase grid's ingest the same
    way and its policies as ``driftnav tiles solve`` does (tasks.solve.tiled_run.register_tiled_day:
    tile index, a ``policy_tile`` per tile x phase x map, a ``tiled_policy`` per policy); its
    ``policies`` ids are then the ``tiled_policy`` parents (``tiles``: their tiles' ids)."""
    common = {"region": built["region_id"], "crs": str(built["inputs"]["crs"]), "flow_run_id": flow_run_id,
              "code_version": code_version()}
    with cat.batch() as batch:
        ids = register_ingest(batch, built, common)
        if built.get("tiled"):
            t = register_tiled_day(batch, built["tiled"], common=common, date=built["date"])
            ids["tile_index"], ids["policies"] = t["tile_index"], t["policies"]
        else:
            ids["policies"] = register_solved(batch, built, ids, common)
    return ids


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
