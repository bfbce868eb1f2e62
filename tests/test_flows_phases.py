"""``--phases N`` (the flows' ``n_phases``) asks for N phases that follow the tide, by the region
config's own rule; ``--clock-windows N`` for N equal clock windows. Checked on the embedded
region's synthetic forecast (its tide rule) at a coarse grid, against the two definitions:
tide-following phases carry the stage names and rule ``tide``; clock windows are N equal spans
that tile the day."""

from __future__ import annotations

import json

import numpy as np
import pytest


@pytest.fixture(scope="module")
def day(tmp_path_factory):
    from tasks.ingest.region import default_region_path
    from tasks.ingest.stage import as_region, obtain_forecast

    tmp = tmp_path_factory.mktemp("phases")
    region = as_region(default_region_path())
    fc = obtain_forecast(region, "2026-06-03", None, str(tmp / "cache"))
    return region, fc, tmp


def test_phase_count_follows_the_tide_and_clock_windows_do_not(day):
    from tasks.ingest.inputs import read_inputs
    from tasks.ingest.stage import prepare_inputs

    region, fc, tmp = day
    assert region.tide_phases.rule == "tide" and region.tide_phases.count != 4
    tide = prepare_inputs(region, fc["path"], "2026-06-03", 40.0, None, str(tmp / "a"), phase_count=4)
    clock = prepare_inputs(region, fc["path"], "2026-06-03", 40.0, 4, str(tmp / "b"))
    ds_t, ds_c = read_inputs(tide["inputs_path"]), read_inputs(clock["inputs_path"])
    assert ds_t.attrs["phase_rule"] == "tide"
    stages = {p["name"].split("-")[0].rstrip("0123456789") for p in json.loads(ds_t.attrs["tide_phases"])}
    assert stages <= {"flood", "hwslack", "ebb", "lwslack"} and len(stages) == 4   # 4 stages of the tide
    assert ds_c.attrs["phase_rule"] == "clock" and [p["name"] for p in clock["phases"]] == ["p00", "p01", "p02", "p03"]
    edges = [np.datetime64(p["valid_from"][:19]) for p in clock["phases"]] + [np.datetime64(clock["phases"][-1]["valid_to"][:19])]
    assert set(np.diff(edges)) == {np.timedelta64(6, "h")}                         # equal windows over 24 h
    assert tide["inputs_path"] != clock["inputs_path"]                              # keyed apart
    # an explicit count is part of the inputs' key: never the file of the config's own count
    default = prepare_inputs(region, fc["path"], "2026-06-03", 40.0, None, str(tmp / "a"))
    assert default["inputs_path"] != tide["inputs_path"]
