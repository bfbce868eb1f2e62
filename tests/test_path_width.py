"""The narrowest width of a path variant's water (tasks/ingest/path_width.py) against strips of
known width, and its warning through the pipeline on the embedded Walnut Grove junction: at
20 m cells the Georgiana's path water is 1 cell across (the robustness sweep grounds drifters
there), at 10 m more than 3."""

from __future__ import annotations

import numpy as np
import pytest

import xarray as xr
from scipy import ndimage
from scipy.spatial import cKDTree

from hardware.regions import path_water
from tasks.ingest.path_width import narrowest_cells, path_width_warnings


def bottleneck_oracle(c, t_center) -> float:
    """The narrowest width (cells) of the widest route through C between the pieces of T_center
    on the grid's edge, by another road than the code's: every sub-cell of C refined 2 x 2 gets
    its distance to the nearest sub-cell outside C by a k-d tree (nothing beyond the grid's edge
    counts as outside), then sub-cells join a union-find in order of decreasing distance until one
    set holds a sub-cell of every end; that set's last distance is the width."""
    fine = np.kron(c, np.ones((2, 2), dtype=bool))
    iy, ix = np.nonzero(fine)
    oy, ox = np.nonzero(~fine)
    depth, _ = cKDTree(np.c_[oy, ox]).query(np.c_[iy, ix])
    edge = np.zeros_like(c)
    edge[0, :] = edge[-1, :] = edge[:, 0] = edge[:, -1] = True
    lab, n = ndimage.label(t_center & edge & c, structure=np.ones((3, 3)))
    end_of = np.kron(lab, np.ones((2, 2), dtype=int))[iy, ix]
    index = {(y, x): k for k, (y, x) in enumerate(zip(iy, ix))}
    parent = list(range(len(iy)))
    ends = [set() for _ in range(len(iy))]

    def root(k):
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k
    done = np.zeros(len(iy), dtype=bool)
    for k in np.argsort(-depth, kind="stable"):
        done[k] = True
        if end_of[k]:
            ends[k].add(int(end_of[k]))
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                j = index.get((iy[k] + dy, ix[k] + dx))
                if j is not None and done[j] and root(j) != root(k):
                    a, b = root(j), root(k)
                    parent[a] = b
                    ends[b] |= ends[a]
        if len(ends[root(k)]) == n:
            return float(depth[k])
    return 0.0


def lane(width: int, *, ny: int = 40, nx: int = 20, pinch: tuple[int, int, int] | None = None):
    """C: a strip of ``width`` cells along the columns, through the whole grid (its ends on the
    top and bottom edges), its centre column T_center; ``pinch`` (row0, row1, width) narrows
    rows row0..row1-1."""
    c = np.zeros((ny, nx), dtype=bool)
    x0 = (nx - width) // 2
    c[:, x0:x0 + width] = True
    if pinch:
        r0, r1, w = pinch
        c[r0:r1] = False
        p0 = (nx - w) // 2
        c[r0:r1, p0:p0 + w] = True
    tc = np.zeros_like(c)
    tc[:, x0 + width // 2] = True
    return c, tc & c


@pytest.mark.parametrize("width", [1, 2, 3, 4, 5, 8])
def test_a_straight_strip_is_its_width_both_ways(width):
    c, tc = lane(width)
    assert narrowest_cells(c, tc) == pytest.approx(width)
    assert narrowest_cells(c.T, tc.T) == pytest.approx(width)             # along the rows


def test_a_pinch_sets_the_width_and_a_wide_side_pool_does_not():
    c, tc = lane(6, pinch=(18, 22, 2))
    assert narrowest_cells(c, tc) == pytest.approx(2.0)
    c2, tc2 = lane(3)
    c2[10:20, 12:19] = True                                     # a wide bay beside the path
    assert narrowest_cells(c2, tc2) == pytest.approx(3.0)
    assert narrowest_cells(c, tc, enough=3) < 3 and narrowest_cells(c2, tc2, enough=3) == 3.0


def test_no_through_path_is_zero_and_one_end_is_none():
    c, tc = lane(4)
    cut = c.copy()
    cut[20] = False
    assert narrowest_cells(cut, tc & cut) == 0.0
    one = tc.copy()
    one[20:] = False                                            # T_center leaves the grid at the top only
    assert narrowest_cells(c, one) is None


def test_warning_line_names_the_variant_the_width_and_the_fix():
    c, tc = lane(6, pinch=(18, 22, 2))
    masks = {"water": c | ~c, "t_shore_east": ~c, "t_center_east": tc, "avoid_east": np.zeros_like(c),
             "t_shore_west": ~lane(5)[0], "t_center_west": lane(5)[1], "avoid_west": np.zeros_like(c)}
    w = path_width_warnings(masks, ["east", "west"], 20.0)
    assert w == ["path variant 'east': its water narrows to 2.0 cells (40 m) at 20 m cells; paths under 3 cells "
                 "wide ground drifters in simulation (driftnav experiment sweep) — solve finer (--resolution / "
                 "resolution_m, e.g. 10)"]


@pytest.fixture(scope="module")
def forecast(tmp_path_factory):
    from tasks.ingest.region import default_region_path
    from tasks.ingest.stage import obtain_forecast

    cache = tmp_path_factory.mktemp("cache")
    return str(default_region_path()), obtain_forecast(str(default_region_path()), "2026-06-03", None, str(cache))["path"]


@pytest.mark.parametrize("resolution, warned", [(20.0, True), (10.0, False)])
def test_the_pipeline_warns_for_the_embedded_junction_at_20_m_only(forecast, tmp_path, resolution, warned):
    from tasks.ingest.stage import prepare_inputs

    region_path, fc = forecast
    out = prepare_inputs(region_path, fc, "2026-06-03", resolution, 2, str(tmp_path))
    print(out["warnings"])
    if not warned:
        assert out["warnings"] == []
        return
    lines = {v: [w for w in out["warnings"] if w.startswith(f"path variant {v!r}")] for v in ("east", "west")}
    assert len(lines["east"]) == 1 and len(lines["west"]) == 1 and len(out["warnings"]) == 2
    with xr.open_dataset(out["inputs_path"]) as ds:
        masks = {k: ds[k].values.astype(bool) for k in ds.data_vars if ds[k].dims == ("y", "x")}
    for v, (line,) in lines.items():
        c = path_water(masks[f"t_shore_{v}"], masks[f"avoid_{v}"], masks["water"])
        expect = bottleneck_oracle(c, masks[f"t_center_{v}"])
        assert 0 < expect < 3
        assert f"narrows to {expect:.1f} cells ({expect * 20.0:.0f} m) at 20 m cells" in line


def test_summary_and_cli_carry_the_warnings(tmp_path, capsys):
    from flows.tables import print_summary
    from tasks.report import summary_markdown

    line = "path variant 'east': its water narrows to 1.0 cells (20 m) at 20 m cells; ..."
    built = {"timings": {}, "forecast": {"source": "s", "sha256": "1" * 64}, "region_id": "r", "date": "d",
             "inputs": {"warnings": [line]}}
    assert f"**Warning:** {line}" in summary_markdown("t", built, [])
    print_summary({"rows": [], "timings": {"pull": 1.0}, "warnings": [line]}, "t")
    assert f"warning: {line}\n" in capsys.readouterr().err
