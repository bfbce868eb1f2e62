"""The drifter works in the CRS the config allows (UTM zones of WGS84, what hardware/geodesy
projects on board), or the config is refused at load, and `policy verify` applies the same
rule as the drifter: a policy in another projected CRS (EPSG:26916, NAD83 / UTM 16N — metres,
projected, and yet not what the drifter projects) is rejected, not "ok"."""

from __future__ import annotations

from datetime import timedelta

import numpy as np
import pytest
import yaml

from hardware import policy_file as pf
from hardware.controller import Controller
from tasks.grid import Grid
from tasks.ingest.region import RegionConfig, default_region_path
from tasks.solve.policy import assemble_policy
from tasks.vocab import PolicyParams, TidePhase
from tests import hw_support as S


@pytest.mark.parametrize("crs, zone", [("EPSG:26916", "EPSG:32616"), ("EPSG:2056", "EPSG:32632")])
def test_a_projected_crs_the_drifter_cannot_project_is_refused_at_load(tmp_path, crs, zone):
    data = yaml.safe_load(default_region_path().read_text())
    data["crs"] = crs
    with pytest.raises(ValueError, match=rf"region config key 'crs': {crs} is not a WGS84 UTM zone.*e\.g\. crs: {zone}"):
        RegionConfig.from_dict(data, base_dir=default_region_path().parent)


def _encoded(epsg: str) -> bytes:
    grid = Grid(epsg, 500000.0, 4200000.0, 10.0, 10.0, 6, 4)
    z = np.zeros(grid.shape)
    land = np.zeros(grid.shape, dtype=bool)
    land[0] = True
    t0 = S.CREATED + timedelta(days=1)
    ds = assemble_policy(grid=grid, v_shore=z + 100.0, v_center=z + 4.0, bearing_deg=z + 90.0, t_shore=land,
                         t_center=~land, avoid=land, params=PolicyParams(),
                         tide_phase=TidePhase("p0", t0, t0, t0 + timedelta(hours=1)), path_variant="main",
                         region_id="r")
    return pf.encode(ds, signing_key=S.signing_key(), policy_version=1, expires=S.EXPIRES, created=S.CREATED)


def test_verify_rejects_what_the_drifter_cannot_fly_and_accepts_utm():
    key = S.signing_key().public_key()
    with pytest.raises(pf.PolicyRejected) as err:
        pf.decode(_encoded("EPSG:26916"), trusted_keys=[key], now=S.CREATED)
    assert err.value.reason == "wrong_crs" and "EPSG:26916 is not a WGS84 UTM zone" in str(err.value)
    ok = pf.decode(_encoded("EPSG:32616"), trusted_keys=[key], now=S.CREATED)
    Controller([ok])                                     # installs: the on-board projection has a zone
