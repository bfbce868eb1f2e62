"""``driftnav simulate``'s world on a region of our own: the truth defaults to the forecast the
policies were built from (their lineage), ``--truth`` is read with the region's forecast keys
(a file with no CRS and velocities in cm/s, as a SCHISM or HEC-RAS export may be), and
``--thrust`` sets the drifters' real propulsion."""

from __future__ import annotations

import numpy as np
import xarray as xr
import yaml

from catalog.hashing import sha256_file
from tasks.ingest.region import RegionConfig
from tasks.simulate.scenario import lineage_truth
from tasks.simulate.sim import load_flow
from tests import rivers
from tests.test_river_regions import pipeline


def test_the_truth_is_the_forecast_the_policies_came_from(tmp_path):
    out, paths, _ = pipeline(rivers.straight_reach(tmp_path / "r"), tmp_path)
    found = lineage_truth([__import__("pathlib").Path(p) for p in paths], tmp_path / "cache")
    ds = xr.open_dataset(out["inputs_path"])
    assert found is not None and sha256_file(found) == ds.attrs["forecast_sha256"]


def test_truth_files_are_read_with_the_region_forecast_keys(tmp_path):
    region_path = rivers.straight_reach(tmp_path / "r")
    out, paths, _ = pipeline(region_path, tmp_path)
    src = lineage_truth([__import__("pathlib").Path(p) for p in paths], tmp_path / "cache")
    region = RegionConfig.load(region_path)
    ref = load_flow(src, region=region)
    with xr.open_dataset(src) as f:                     # the same flow, in cm/s and without its CRS
        ds = f.load()
    for n in ("u", "v"):
        ds[n] = ds[n] * 100.0
        ds[n].attrs = {k: v for k, v in ds[n].attrs.items() if k not in ("units", "grid_mapping")}
    ds = ds.drop_vars([v for v in ds.variables if v in ("crs",)])
    bare = tmp_path / "bare.nc"
    ds.to_netcdf(bare)
    data = yaml.safe_load(region_path.read_text())
    data["forecast"] = {"crs": "EPSG:32610", "units": "cm/s"}
    region_path.write_text(yaml.safe_dump(data))
    flow = load_flow(bare, region=RegionConfig.load(region_path))
    np.testing.assert_allclose(flow.u, ref.u, atol=1e-6)
    np.testing.assert_allclose(flow.v, ref.v, atol=1e-6)
