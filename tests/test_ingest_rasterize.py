"""Rasterising: areas within one cell ring of the polygons, orientation, GeoTIFF round trip."""

import geopandas as gpd
import numpy as np
import pytest
import rasterio
from shapely.geometry import Polygon, box
from shapely.ops import unary_union

from tasks.grid import Grid
from tasks.ingest.layers import read_layer
from tasks.ingest.rasterize import rasterize_gdf, rasterize_layers, write_geotiff
from tasks.ingest.region import RegionConfig, default_region_path, region_grid

CRS = "EPSG:32610"


@pytest.fixture(scope="module")
def region():
    return RegionConfig.load(default_region_path())


@pytest.mark.parametrize("res", [10.0, 20.0])
@pytest.mark.parametrize("layer", ["water", "R1", "R2", "R3", "R4", "R5", "R6"])
def test_area_within_one_cell_ring(region, res, layer):
    grid = region_grid(region, res)
    gdf = read_layer(region.layers_path, layer, grid.crs)
    poly = unary_union(list(gdf.geometry)).intersection(box(*grid.bounds))
    all_touched = layer in region.obstacle_layers
    mask = rasterize_gdf(gdf, grid, all_touched=all_touched)
    area_raster = mask.sum() * grid.dx * grid.dy
    # the grid edge is not a polygon boundary inside the clip: only count the true perimeter
    perimeter = poly.boundary.difference(box(*grid.bounds).exterior.buffer(1e-6)).length
    assert abs(area_raster - poly.area) <= perimeter * res, (layer, area_raster, poly.area, perimeter)
    if all_touched:
        assert area_raster >= poly.area        # conservative: never smaller than the obstacle
        assert mask.sum() >= rasterize_gdf(gdf, grid, all_touched=False).sum()


def test_cell_aligned_box_gives_exact_cells():
    grid = Grid(CRS, 1000.0, 2000.0, 10.0, 10.0, 8, 6)
    gdf = gpd.GeoDataFrame(geometry=[box(1020.0, 2010.0, 1050.0, 2040.0)], crs=CRS)
    m = rasterize_gdf(gdf, grid, all_touched=False)
    expect = np.zeros(grid.shape, bool)
    expect[1:4, 2:5] = True          # iy 1..3 (y 2010..2040), ix 2..4 (x 1020..1050)
    np.testing.assert_array_equal(m, expect)


def test_orientation_north_polygon_in_high_rows_east_in_high_columns():
    grid = Grid(CRS, 0.0, 0.0, 10.0, 10.0, 20, 30)
    north_east = gpd.GeoDataFrame(geometry=[Polygon([(150, 220), (195, 220), (195, 295)])], crs=CRS)
    m = rasterize_gdf(north_east, grid, all_touched=False)
    iy, ix = np.nonzero(m)
    assert iy.min() >= 22 and ix.min() >= 15
    # the triangle is wide at its south edge (y=220) and narrow up north
    assert m[22].sum() > m[28].sum()
    y_c, x_c = grid.y[iy].mean(), grid.x[ix].mean()
    cx, cy = north_east.geometry[0].centroid.coords[0]
    assert abs(y_c - cy) < 10 and abs(x_c - cx) < 10


def test_wrong_crs_rejected():
    grid = Grid(CRS, 0.0, 0.0, 10.0, 10.0, 4, 4)
    gdf = gpd.GeoDataFrame(geometry=[box(0, 0, 1, 1)], crs="EPSG:4326")
    with pytest.raises(ValueError, match="reproject"):
        rasterize_gdf(gdf, grid, all_touched=False)


def test_rasterize_layers_semantics(region):
    grid = region_grid(region, 20.0)
    masks = rasterize_layers(region, grid)
    assert set(masks) == set(region.layer_names)
    water, land = masks["water"], masks["R1"]
    assert all(m.shape == grid.shape and m.dtype == bool for m in masks.values())
    assert np.all(water | land)                          # nothing is neither water nor land
    # land is all-touched: where it overlaps water the cell is on the bank (a land neighbour)
    both = water & land
    assert both.any()
    cc_land = ~water
    near = np.zeros_like(cc_land)
    near[1:] |= cc_land[:-1]; near[:-1] |= cc_land[1:]; near[:, 1:] |= cc_land[:, :-1]; near[:, :-1] |= cc_land[:, 1:]
    near[1:, 1:] |= cc_land[:-1, :-1]; near[:-1, :-1] |= cc_land[1:, 1:]
    near[1:, :-1] |= cc_land[:-1, 1:]; near[:-1, 1:] |= cc_land[1:, :-1]
    assert np.all(near[both])
    lanes = [masks[n] for n in region.lane_layers]
    for i, a in enumerate(lanes):
        assert not np.any(a & ~water)
        for b in lanes[i + 1:]:
            assert not np.any(a & b)


def test_geotiff_round_trip(tmp_path):
    grid = Grid(CRS, 629000.0, 4231000.0, 20.0, 20.0, 13, 9)
    mask = np.zeros(grid.shape, bool)
    mask[7, 2] = True     # near the north edge
    mask[0, 11] = True    # south-east
    out = write_geotiff(mask, grid, tmp_path / "m.tif")
    assert [p.name for p in tmp_path.iterdir()] == ["m.tif"]
    with rasterio.open(out) as src:
        assert src.crs.to_epsg() == 32610
        assert src.transform == grid.transform
        data = src.read(1)
        # row 1 from the top of the file is iy = 7 (north-up)
        assert data[1, 2] == 1 and data[8, 11] == 1 and data.sum() == 2
        x, y = src.xy(1, 2)
    assert grid.index_of(x, y) == (7, 2)
    np.testing.assert_array_equal(grid.from_raster(data).astype(bool), mask)
