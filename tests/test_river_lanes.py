"""Lanes derived from the water (tasks/ingest/lanes.py) on regions that give only their water
polygon and open sections: the bank band is the water within bank_width_m of the shore (by
shapely's distance to the polygon's boundary, an independent measure), the centre strip keeps
off every bank, each variant's corridor holds its own branch and not the other, and the whole
pipeline ships without a refusal — where the drawn centre lane of the same meander runs into
its island and is refused (tests/test_river_regions.py)."""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import pytest
import shapely

from hardware.regions import path_water
from tasks.ingest.inputs import variant_masks_at
from tasks.ingest.rasterize import rasterize_layers
from tasks.ingest.region import RegionConfig, region_grid
from tasks.solve.checks import lane_refusals
from tests import rivers
from tests.test_river_regions import pipeline


@pytest.fixture(scope="module")
def fork(tmp_path_factory):
    path = rivers.derived(tmp_path_factory.mktemp("df"), "fork")
    region = RegionConfig.load(path)
    grid = region_grid(region)
    return path, region, grid, rasterize_layers(region, grid)


def test_bank_band_is_the_water_within_its_width_of_the_shore(fork):
    path, region, grid, layers = fork
    water_poly = gpd.read_file(region.layers_path, layer="water").geometry.iloc[0]
    shore = water_poly.boundary.difference(shapely.box(*region.bounds).exterior.buffer(1.0))   # not the open ends
    X, Y = np.meshgrid(grid.x, grid.y)
    d = shapely.distance(shapely.points(X.ravel(), Y.ravel()), shore).reshape(X.shape)
    water, bank = layers["water"], layers["bank"]
    half = 0.5 * grid.dx
    x0, y0, x1, y1 = grid.bounds                  # the raster sees no shore beyond the grid: compare inside
    inner = (X - x0 > 2 * rivers.BANK_M) & (x1 - X > 2 * rivers.BANK_M) & (Y - y0 > 2 * rivers.BANK_M) & (
        y1 - Y > 2 * rivers.BANK_M)
    assert not (bank & (d > rivers.BANK_M + half)).any()                    # no band cell farther than the width
    assert not (inner & water & ~bank & (d < rivers.BANK_M - half)).any()   # no nearer water cell left out
    assert (bank & inner).sum() > 0.25 * (water & inner).sum()
    assert region.path_variants["west"].t_shore == "land | bank | (water - corridor_west)"


def test_centre_strips_keep_off_the_banks_and_corridors_hold_their_branch(fork):
    path, region, grid, layers = fork
    X, Y = np.meshgrid(grid.x - rivers.X0, grid.y - rivers.Y0)
    above = Y > 350.0                                          # beyond the junction (arms only)
    for v, side in (("west", X < 300.0), ("east", X > 300.0)):
        corridor, centre = layers[f"corridor_{v}"], layers[f"centre_{v}"]
        assert (corridor & above & side).sum() > 0 and not (corridor & above & ~side).any()
        assert (centre & above & side).any() and (centre & (Y < 200.0)).any()    # trunk and its arm
    masks = variant_masks_at(region, grid.dx)
    for v in ("west", "east"):
        assert lane_refusals(masks[f"t_shore_{v}"], masks[f"t_center_{v}"], masks[f"avoid_{v}"], masks["water"],
                             variant=v, x=grid.x, y=grid.y) == []
        c = path_water(masks[f"t_shore_{v}"], masks[f"avoid_{v}"], masks["water"])
        assert not (masks[f"t_center_{v}"] & ~c).any()


def test_the_meander_with_its_island_ships_with_derived_lanes(tmp_path):
    out, paths, warnings = pipeline(rivers.derived(tmp_path / "m", "meander"), tmp_path)
    assert len(paths) == 2 and out["lanes_figure"].endswith(".png")
    assert __import__("pathlib").Path(out["lanes_figure"]).stat().st_size > 1000
    assert not [w for w in warnings if "cannot reach the centre" in w]


def test_the_lanes_plot_draws_each_variant(fork, tmp_path):
    from matplotlib.image import imread

    from tasks.ingest.lane_plot import plot_lanes

    path, region, grid, layers = fork
    masks = variant_masks_at(region, grid.dx)
    png = plot_lanes(masks, ["west", "east"], grid.x, grid.y, tmp_path / "lanes.png", title="derived fork")
    img = imread(png)
    green = (np.abs(img[..., 0] - 0.20) < 0.02) & (np.abs(img[..., 1] - 0.60) < 0.02)
    assert img.shape[1] > img.shape[0] and green.sum() > 100       # two panels, centre strips drawn


def test_branch_sections_come_from_the_config_or_the_derived_branches(fork, tmp_path):
    import yaml

    from tasks.simulate.experiments import region_branch_sections

    path, region, grid, layers = fork
    assert region_branch_sections(region) == {"west": "northwest", "east": "northeast"}
    drawn = RegionConfig.load(rivers.fork(tmp_path / "drawn"))
    with pytest.raises(ValueError, match=r"region 'fork'.*set branch_sections: \{VARIANT: SECTION\}"):
        region_branch_sections(drawn)
    data = yaml.safe_load(drawn.source_path.read_text())
    data["branch_sections"] = {"west": "northwest", "east": "northeast"}
    drawn.source_path.write_text(yaml.safe_dump(data))
    assert region_branch_sections(RegionConfig.load(drawn.source_path)) == {"west": "northwest", "east": "northeast"}
    data["branch_sections"] = {"west": "nowhere"}
    drawn.source_path.write_text(yaml.safe_dump(data))
    with pytest.raises(ValueError, match="branch_sections': unknown section"):
        RegionConfig.load(drawn.source_path)
