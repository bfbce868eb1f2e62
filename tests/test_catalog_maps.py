"""Offline policy/mission maps: geometry against analytic fields, rendering in headless Chromium."""

from __future__ import annotations

import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from catalog.maps import arrow_cells, contour_rings, mask_rings, mission_map, policy_map
from tasks.grid import Grid

CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None)

A_SHORE = 0.5  # m/s
S_CENTER = 0.5  # m/s
THR_SHORE = 310.0  # s -> danger band edge 155 m from the shore, between cell centres
THR_CENTER = 8.0  # s


def analytic_policy(path_variant="west", tide="ebb-1", shift=0.0) -> xr.Dataset:
    """A 2 km x 1 km channel (20 m cells): land (= shore target = avoid) for y < 100 m and
    y > 900 m, centre target |y - 500 - shift| < 100 m. V_shore = distance to land / a_shore,
    V_center = distance to the centre band / s, bearing due north below the centre, south above."""
    g = Grid("EPSG:32610", 620000.0, 4230000.0, 20.0, 20.0, 100, 50)
    yy = np.broadcast_to((g.y - g.y0)[:, None], g.shape)
    land = (yy < 100) | (yy > 900)
    d_shore = np.where(land, 0.0, np.minimum(yy - 100, 900 - yy))
    centre = np.abs(yy - 500 - shift) < 100
    d_center = np.where(centre, 0.0, np.abs(yy - 500 - shift) - 100)
    bearing = np.where(centre | land, np.nan, np.where(yy < 500 + shift, 0.0, 180.0))
    ds = xr.Dataset(
        {
            "v_shore": (("y", "x"), d_shore / A_SHORE, {"units": "s"}),
            "v_center": (("y", "x"), np.where(land, np.inf, d_center / S_CENTER), {"units": "s"}),
            "bearing": (("y", "x"), bearing, {"units": "degree"}),
            "t_shore": (("y", "x"), land.astype(np.uint8)),
            "t_center": (("y", "x"), centre.astype(np.uint8)),
            "avoid": (("y", "x"), land.astype(np.uint8)),
        },
        coords=g.coords(),
        attrs={**g.to_attrs(), "v_shore_threshold_s": THR_SHORE, "v_center_threshold_s": THR_CENTER,
               "tide_phase": tide, "valid_from": "2026-06-03T10:00:00+00:00",
               "valid_to": "2026-06-03T16:00:00+00:00", "path_variant": path_variant,
               "region_id": "walnut_grove", "solver_version": "analytic"},
    )
    return ds


def test_danger_contour_lies_at_the_threshold_distance():
    ds = analytic_policy()
    x, y = ds.x.values, ds.y.values
    rings = contour_rings(x, y, ds.v_shore.values, THR_SHORE)
    assert len(rings) == 2  # one band along each bank
    pts = np.concatenate(rings)
    rel = pts[:, 1] - 4230000.0
    interior = (pts[:, 0] > x[0] + 1e-6) & (pts[:, 0] < x[-1] - 1e-6)
    # interior vertices are on the analytic level set: 155 m from the land edge (y=100, y=900)
    edge_y = np.minimum(np.abs(rel - 255.0), np.abs(rel - 745.0))
    on_domain_edge = (np.abs(rel - (y[0] - 4230000.0)) < 1e-6) | (np.abs(rel - (y[-1] - 4230000.0)) < 1e-6)
    assert np.all((edge_y[interior] < 1e-6) | on_domain_edge[interior])
    assert np.any(np.abs(rel - 255.0) < 1e-6) and np.any(np.abs(rel - 745.0) < 1e-6)


def test_mask_outline_follows_cell_faces():
    ds = analytic_policy()
    rings = mask_rings(ds.t_center.values.astype(bool), ds.x.values, ds.y.values)
    assert len(rings) == 1
    r = rings[0]
    # centre band: y in (400, 600) -> cells with centres 410..590 -> faces at 400 and 600
    assert set(np.round(r[:, 1] - 4230000.0, 6)) == {400.0, 600.0}
    assert set(np.round(r[:, 0] - 620000.0, 6)) == {0.0, 2000.0}


def expected_arrows(ds) -> int:
    """Brute force: every 4th cell (100 columns / 28 per axis -> stride 4) starting at 2,
    kept where the bearing is defined and the cell is water."""
    b = ds.bearing.values
    water = ds.avoid.values == 0
    stride = math.ceil(max(b.shape) / 28)
    n = 0
    for iy in range(stride // 2, b.shape[0], stride):
        for ix in range(stride // 2, b.shape[1], stride):
            n += bool(np.isfinite(b[iy, ix]) and water[iy, ix])
    return n


def test_arrow_subsampling_count():
    ds = analytic_policy()
    iy, ix, stride = arrow_cells(ds.bearing.values, keep=ds.avoid.values == 0)
    assert stride == 4
    assert len(iy) == expected_arrows(ds) == 25 * 8


def test_policy_map_html_is_self_contained(tmp_path):
    ds = analytic_policy()
    out = policy_map(ds, tmp_path / "p.html", title="check")
    text = out.read_text()
    for lid in ("water", "mask-t_shore", "mask-t_center", "mask-avoid", "danger", "target", "bearing"):
        assert f'id="{lid}"' in text
    assert text.count('class="bearing-arrow"') == expected_arrows(ds)
    assert "ebb-1" in text and "west" in text and "310 s" in text and "8 s" in text
    assert "2026-06-03T10:00:00+00:00" in text
    # offline: no external resource of any kind
    assert not re.search(r'(src|href)\s*=\s*"(https?:)?//', text)
    assert "http://" not in text.replace("http://www.w3.org/2000/svg", "")
    assert "https://" not in text


def test_bad_policy_dataset_is_rejected(tmp_path):
    ds = analytic_policy().drop_vars("v_shore")
    with pytest.raises(ValueError, match="v_shore"):
        policy_map(ds, tmp_path / "p.html")
    ds = analytic_policy()
    del ds.attrs["v_center_threshold_s"]
    with pytest.raises(ValueError, match="threshold"):
        policy_map(ds, tmp_path / "p.html")
    other = analytic_policy()
    other.attrs["grid_crs"] = "EPSG:32611"
    with pytest.raises(ValueError, match="different CRS"):
        mission_map([analytic_policy(), other], tmp_path / "m.html")


def _chromium(args, tmp_path):
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--disable-dev-shm-usage", f"--user-data-dir={tmp_path / 'chrome-profile'}", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=90)


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (make chromium installs Debian's package)")
def test_policy_and_mission_maps_render_in_headless_chromium(tmp_path):
    import matplotlib.image as mpimg

    ds = analytic_policy()
    tracks = pd.DataFrame({"drifter": ["17"] * 5 + ["18"] * 5,
                           "x": np.r_[np.linspace(620100, 621900, 5), np.linspace(620100, 621900, 5)],
                           "y": np.r_[np.full(5, 4230450.0), np.full(5, 4230550.0)]})
    pm = policy_map(ds, tmp_path / "policy.html")
    east = analytic_policy("east", "flood-1", shift=100.0)
    mm = mission_map([ds, east], tmp_path / "mission.html", tracks=tracks)

    dom = _chromium(["--dump-dom", pm.as_uri()], tmp_path).stdout
    assert 'data-map-ready="1"' in dom, "inline script did not run"
    for lid in ("water", "mask-t_shore", "mask-t_center", "mask-avoid", "danger", "target", "bearing"):
        assert f'id="{lid}"' in dom
    m = re.search(r'id="arrow-count">(\d+)<', dom)
    assert m and int(m.group(1)) == expected_arrows(ds)

    # the toggle script: layers named in #hide= are switched off, the others stay visible
    dom = _chromium(["--dump-dom", pm.as_uri() + "#hide=danger,bearing"], tmp_path).stdout
    assert re.search(r'<g id="danger"[^>]*style="[^"]*display: none', dom)
    assert re.search(r'<g id="bearing"[^>]*style="[^"]*display: none', dom)
    assert not re.search(r'<g id="target"[^>]*style="[^"]*display: none', dom)

    dom = _chromium(["--dump-dom", mm.as_uri()], tmp_path).stdout
    assert 'data-map-ready="1"' in dom
    for i in (0, 1):
        for layer in ("danger", "target", "bearing", "mask-avoid"):
            assert f'id="p{i}-{layer}"' in dom
    assert dom.count('class="track"') == 2
    m = re.search(r'id="arrow-count">(\d+)<', dom)
    assert m and int(m.group(1)) == expected_arrows(ds) + expected_arrows(east)

    png = tmp_path / "policy.png"
    _chromium([f"--screenshot={png}", "--window-size=1400,700", "--hide-scrollbars", pm.as_uri()], tmp_path)
    assert png.exists(), "chromium wrote no screenshot"
    img = mpimg.imread(png)[..., :3]
    assert img.std() > 0.05, "screenshot is blank"
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    assert ((r > 0.7) & (g < 0.6) & (b < 0.6)).sum() > 500, "no red danger band visible"
    assert ((g > 0.5) & (r < 0.5) & (b < 0.5)).sum() > 500, "no green target band visible"
