"""A forecast and a truth that differ in the split at the stylised fork (the side branches
take 0.1 more and 0.1 less of the flow), on a 20 m model grid: the analysis tests' world."""

from __future__ import annotations

from dataclasses import replace

from tasks.ingest import synthetic
from tasks.ingest.region import RegionConfig, stylised_region_path


def split_world(date: str):
    """(region, grid, water, times as datetime64[ns], forecast (u, v), truth (u, v)); arrays
    (time, iy, ix), m/s."""
    region = RegionConfig.load(stylised_region_path())
    region = replace(region, synthetic=replace(region.synthetic, model_resolution_m=20.0))
    grid, water, times, ub, vb = synthetic.simulate(region, date)
    s = region.synthetic
    names = [x.name for x in s.sections]
    shares = {names[1]: s.sections[1].outflow_share - 0.1, names[2]: s.sections[2].outflow_share + 0.1}
    truth = replace(region, synthetic=replace(s, sections=tuple(replace(x, outflow_share=shares.get(x.name, x.outflow_share))
                                                                  for x in s.sections)))
    _, _, _, ut, vt = synthetic.simulate(truth, date)
    tt = (times * 1_000_000_000).astype("datetime64[ns]")
    return region, grid, water, tt, (ub, vb), (ut, vt)
