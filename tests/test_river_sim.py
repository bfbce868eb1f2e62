"""Controlled drifters against passive ones on regions of our own making, in the simulator
(tasks/simulate/sim.py): on each region whose checks pass, a cross-channel wind that drives
passive drifters ashore grounds no controlled one (the fast river's drifters, controlled or
passive, leave the reach in minutes with either: not a test of the controller).

The truth here is the region's own synthetic flow (the forecast the policies came from) plus
a wind the policies did not assume beyond a_shore, GPS noise and a disturbance: a check of the
controller and the lanes on new geometry, not of forecast error (SPEC §9's independent world
is the experiments' job)."""

from __future__ import annotations

from datetime import datetime, timezone

import pytest

from hardware.policy_file import encode
from tasks.grid import Grid
from tasks.ingest.region import RegionConfig
from tasks.simulate.sim import SimConfig, default_release, flow_bearing, load_flow, simulate
from tasks.solve.policy import read_policy
from tests import hw_support as S
from tests import rivers
from tests.test_river_regions import pipeline

START = datetime(2026, 6, 3, 10, 0, tzinfo=timezone.utc)


@pytest.mark.parametrize("build, navigable", [
    (lambda d: rivers.straight_reach(d), True),
    (lambda d: rivers.derived(d, "meander"), True),
    (lambda d: rivers.fork(d), True),
], ids=["reach", "derived-meander", "fork"])
def test_controlled_ground_no_more_than_passive_and_none_where_the_checks_pass(tmp_path, build, navigable):
    region_path = build(tmp_path / "r")
    out, paths, warnings = pipeline(region_path, tmp_path)
    warned = [w for w in warnings if "cannot reach the centre" in w or "danger region D" in w]
    assert bool(warned) == (not navigable)
    region = RegionConfig.load(region_path)
    files = [encode(read_policy(p), signing_key=S.signing_key(), policy_version=1, expires=S.EXPIRES,
                    created=S.CREATED) for p in paths]
    flow = load_flow(out["forecast_path"] if "forecast_path" in out else _forecast(tmp_path), region=region)
    grid = Grid.from_attrs(read_policy(paths[0]).attrs)
    release = default_release(region, grid)
    wind_from = (flow_bearing(flow, *release, START) + 90.0) % 360.0      # across the channel
    runs = {}
    for passive in (False, True):
        cfg = SimConfig(start=START, hours=0.5, drifters=3, release=release, release_radius_m=5.0,
                        wind_speed_m_s=4.0, wind_from_deg=wind_from, seed=3, passive=passive)
        runs[passive] = simulate(flow, files, cfg, trusted_keys=[S.signing_key()],
                                 log_dir=tmp_path / ("pas" if passive else "ctl"), region_id=region.region_id).summary
    print(region.region_id, {k: (v["grounded"], round(v["motor_on"], 3)) for k, v in runs.items()})
    assert runs[False]["grounded"] <= runs[True]["grounded"]
    if navigable:
        assert runs[True]["grounded"] >= 1                    # the wind does put passive drifters ashore
        assert runs[False]["grounded"] == 0


def _forecast(tmp_path):
    return next((tmp_path / "cache").rglob("*.nc"))
