"""Catalog registration of what deploy made: each signed policy file (kind ``policy_file``,
derived from the policy it packs) and the publication (kind ``deployment``, derived from the
files). The deploy stage's one registration module; ``cat`` is a ``catalog.Catalog`` passed in
(``tasks`` does not import ``catalog``), written in one transaction so a reader sees the whole
publication or none of it.

Times: UTC ISO strings, as the packed files carry them.
"""

from __future__ import annotations

from tasks.lineage import code_version


def register_deployment(cat, res: dict, *, region_id: str, gateway_url: str, mission: str | None = None,
                        flow_run_id: str | None = None, policy_ids: list[str] | None = None) -> dict:
    """Register ``res`` (what ``tasks.deploy.publish.deploy`` returned: ``files``,
    ``reach_files``, ``sources`` = [variant, phase] of the policy paths it packed, in order,
    ``set``, ``version``); return ``{"policy_files": [ids],
    "deployment": id}`` (policy_files: the whole files', then ``reach_files``'). ``policy_ids``:
    the catalog ids of those policies, same order (the flows registered them just before), each
    file's parent (and each reach file's: the policy of its variant and phase)."""
    # the policies deploy packed, in order: [variant, phase] each (res["sources"]; older results: the files)
    sources = [tuple(s) for s in res.get("sources") or [(f["variant"], f["phase"]) for f in res["files"]]]
    parents = list(policy_ids) if policy_ids is not None else [None] * len(sources)
    if len(parents) != len(sources):
        raise ValueError(f"{len(parents)} policy ids for {len(sources)} packed policies")
    # every file, whole or reach (res["reach_files"]), derives from the policy of its variant and phase
    of = dict(zip(sources, parents))
    reach = list(res.get("reach_files") or ())
    with cat.batch() as b:
        def one(f, pid):
            props = {"policy_id": f["policy_id"], "policy_version": f["policy_version"], "expires": f["expires"]}
            if f.get("drifter"):
                props["drifter"] = f["drifter"]
            return b.register(f["path"], "policy_file", region=region_id, tide_phase=f["phase"],
                              path_variant=f["variant"], time_start=f["valid_from"], time_end=f["valid_to"],
                              flow_run_id=flow_run_id, code_version=code_version(),
                              derived_from=[pid] if pid else (), properties=props)
        file_ids = [one(f, of.get((f["variant"], f["phase"]))) for f in res["files"] + reach]
        dep = b.register_bytes({"gateway": gateway_url, "set": res["set"], "version": res["version"],
                                "files": [f["sha256"] for f in res["files"] + reach], "mission": mission},
                               "deployment", region=region_id, mission=mission, flow_run_id=flow_run_id,
                               code_version=code_version(), derived_from=file_ids)
    return {"policy_files": file_ids, "deployment": dep}

