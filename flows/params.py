"""The flows' parameters as typed, described pydantic fields: what the Prefect UI and API show
for each served deployment (``driftnav serve``, ``prefect.yaml``), one definition per name,
shared by ``daily``, ``mission`` and ``assimilate``. Ranges are not pydantic constraints: the
flows check them (``flows.arguments.check_flow_params``) so that a bad value is the same one-line
message naming the parameter as on the command line.

Units: metres, seconds; dates are the region's local operational day (YYYY-MM-DD).
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

Region = Annotated[str | None, Field(description="Region config YAML path; null = the embedded Walnut Grove region.")]
Date = Annotated[str | None, Field(description="Operational day YYYY-MM-DD in the region's time zone; null = today "
                                               "(the day the run starts, in the region's time zone).")]
Phases = Annotated[int | None, Field(description="Number of tide phases following the tide, by the region "
                                                       "config's rule (tide_phases.rule; a phase without headway is "
                                                       "halved); null = the config's tide_phases.count.")]
ClockWindows = Annotated[int | None, Field(description="N equal clock windows instead of tide phases (quick "
                                                             "runs, the paper's behaviour); null = tide phases.")]
Resolution = Annotated[float | None, Field(description="Grid cell size in metres; null = the config's resolution_m.")]
Variants = Annotated[list[str] | None, Field(description="Path variants to solve, e.g. [\"west\"]; null = all of "
                                                         "the region config's path_variants.")]
Thresholds = Annotated[dict | None, Field(description="Overrides of the policy parameters, e.g. "
                                                      "{\"v_shore_threshold_s\": 300}; seconds, m/s.")]
Workspace = Annotated[str | None, Field(description="Workspace folder (catalog, cache, work files); null = "
                                                    "$DRIFTNAV_HOME of the process running the flow, else "
                                                    "./driftnav-data.")]
OutAlias = Annotated[str | None, Field(description="Old name of workspace (kept for existing deployments).")]
ForecastUrl = Annotated[str | None, Field(description="Forecast URL (file://, http(s)://, s3://) or file; null = the "
                                                      "region config's forecast.url (none: the synthetic forecast).")]
Progress = Annotated[bool | None, Field(description="Progress bar on stderr; null = only on a terminal.")]
AllowPartial = Annotated[bool | None, Field(description="Build the tide phases a forecast covering part of the day "
                                                        "covers; null = the config's forecast.allow_partial_day.")]
Assimilate = Annotated[bool | None, Field(description="Correct the forecast with the latest earlier analysis of "
                                                      "drifter data; null = the config's forecast.assimilate.")]
Deploy = Annotated[bool | None, Field(description="Publish the policies on the gateway: null = when "
                                                  "DRIFTNAV_GATEWAY_URL is set; false = never. A past day is never "
                                                  "deployed.")]
Tiled = Annotated[bool | None, Field(description="Solve in water-only tiles over dask.distributed (a network "
                                                "region, docs/tiles.md): true = tiled, false = one whole grid; "
                                                "null = tiled when the region config sets policy.tiles.")]
MissionName = Annotated[str, Field(description="Embedded mission name (e.g. walnut-grove-split), a mission YAML "
                                               "path, or a new name with assignments.")]
Assignments = Annotated[dict | None, Field(description="Drifters per path variant, e.g. {\"east\": 10, \"west\": "
                                                       "\"fsn-11..fsn-30\"}; null = the mission file's.")]
Logs = Annotated[list[str] | None, Field(description="Log files or folders of *.jsonl; null = the catalog's collected "
                                                     "log chunks.")]
Forecast = Annotated[str | None, Field(description="Background forecast file; null = the day's, pulled or generated "
                                                   "as the daily run gets it.")]
Drifters = Annotated[list[str] | None, Field(description="Known drifter ids: lines of any other drifter are "
                                                         "quarantined; null = accept every drifter.")]
Collect = Annotated[bool | None, Field(description="Collect the gateway's new log chunks first: null = when "
                                                   "DRIFTNAV_GATEWAY_URL is set; false = use what the catalog has.")]
