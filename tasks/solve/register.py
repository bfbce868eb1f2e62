"""Catalog registration of the solve stage's products, with lineage: each policy (derived from
the regridded inputs and the masks it was solved on; its thresholds and bounds as properties)
and its figure (derived from the policy); and a tiled solve's products (:func:`register_tiled`).
The stage's one registration module;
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


def tile_bbox(grid: dict, core) -> tuple[float, float, float, float]:
    """The box (xmin, ymin, xmax, ymax, metres of the region CRS) of a core (iy0, iy1, ix0, ix1)
    of the grid ``grid`` (``grid_*`` attributes): its cells' outer edges."""
    iy0, iy1, ix0, ix1 = core
    x0, y0, dx, dy = (float(grid[k]) for k in ("grid_x0", "grid_y0", "grid_dx", "grid_dy"))
    return x0 + ix0 * dx, y0 + iy0 * dy, x0 + ix1 * dx, y0 + iy1 * dy


def register_tiled(cat, *, inputs_path, tiles_dir, policies_dir, parents: list[dict], common: dict,
                   date: str | None = None) -> dict:
    """Register a tiled solve (``driftnav tiles solve``) in one batch ``cat``: the inputs (kind
    ``regrid``), the tile index (``tile_index``, derived from them), every tile file of every
    policy (``policy_tile``: one per tile x phase x map, bbox its core's, derived from the tile
    index and the inputs) and per policy its ``policy.json`` (``tiled_policy``, bbox the grid's,
    derived from its tiles with relation ``tile``). ``parents``: what solve_tiled_policy
    returned; ``common``: region, crs, flow_run_id, code_version. Content-addressed, so a rerun
    with the same results registers nothing new. Returns {"regrid", "tile_index", "policies":
    [{"variant", "phase", "policy", "tiles": {map: {tile id: asset id}}}]}."""
    grid = parents[0]["grid"] if parents else None
    gbox = tile_bbox(grid, (0, int(grid["grid_ny"]), 0, int(grid["grid_nx"]))) if grid else None
    ids = {"regrid": cat.register(inputs_path, "regrid", bbox=gbox, **common,
                                  properties={"what": "tiled solve inputs", "date": date})}
    ids["tile_index"] = cat.register(f"{tiles_dir}/tiles.json", "tile_index", bbox=gbox, **common,
                                     derived_from=[(ids["regrid"], "inputs")],
                                     properties={"tiles": len(parents[0]["tiles"]) if parents else 0,
                                                 "tile": parents[0]["tile"] if parents else None,
                                                 "halo": parents[0]["halo"] if parents else None})
    ids["policies"] = []
    for p in parents:
        v, ph = p["path_variant"], p["tide_phase"]
        attrs = p.get("attrs", {})
        when = {"time_start": attrs.get("valid_from"), "time_end": attrs.get("valid_to")}
        base = f"{policies_dir}/{v}/{ph}"
        tiles: dict = {}
        for m in p["maps"]:
            for tid in p["tiles"]:
                core = p["cores"][tid]
                tiles.setdefault(m, {})[tid] = cat.register(
                    f"{base}/{m}/tile_{tid}.nc", "policy_tile", bbox=tile_bbox(p["grid"], core), tide_phase=ph,
                    path_variant=v, **when, **common,
                    derived_from=[(ids["tile_index"], "tile index"), (ids["regrid"], "inputs")],
                    properties={"tile_id": tid, "map": m, "core": list(core)})
        pid = cat.register(f"{base}/policy.json", "tiled_policy", bbox=gbox, tide_phase=ph, path_variant=v,
                           **when, **common, derived_from={a: "tile" for t in tiles.values() for a in t.values()},
                           properties={"date": date, "maps": list(p["maps"]), "tiles": len(p["tiles"]),
                                       "tile": p["tile"], "halo": p["halo"],
                                       **{k: attrs[k] for k in POLICY_PROPERTIES if k in attrs}})
        ids["policies"].append({"variant": v, "phase": ph, "policy": pid, "tiles": tiles})
    return ids
