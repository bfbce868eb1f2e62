"""Catalog registration of the ingest stage's products, with lineage: the region config, the GIS
layers, the forecast (derived from the analysis that corrected it, if one did), the regridded
inputs (derived from forecast + layers + config) and the masks (derived from layers + config).
The stage's one registration module; ``tasks.lineage.register_policies`` calls it inside the
run's one catalog transaction. ``cat`` is a catalog batch passed in (``tasks`` does not import
``catalog``); ``built`` the small dict of ``flows.policies.build_policies``.

Units: bbox metres in the region CRS; times UTC ISO strings.
"""

from __future__ import annotations


def register_ingest(cat, built: dict, common: dict) -> dict:
    """Register what ingest made for ``built``; ``common``: region, crs, flow run, code
    version. Returns ``{"config", "layers", "forecast", "regrid", "mask"}`` ids."""
    inputs, forecast = built["inputs"], built["forecast"]
    bbox = tuple(inputs["bbox"])
    phases = inputs["phases"]
    day = (phases[0]["valid_from"], phases[-1]["valid_to"])
    ids: dict = {}
    ids["config"] = cat.register(built["region_path"], "config", **common, properties={"what": "region config"})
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
    return ids
