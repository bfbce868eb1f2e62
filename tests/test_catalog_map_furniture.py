"""The offline map's furniture and colours, against truths built here: the scale bar's length in
SVG units (1 unit = 1 m) equals its label and is the longest 1-2-5 length within a quarter of
the frame; the north arrow turns by UTM's meridian convergence (the textbook formula, not
pyproj); ticks sit at whole metres; the cursor's lon/lat agrees with pyproj; land, water, D and
L get colours far apart, in the HTML and on the screen (headless Chromium)."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from catalog.maps import policy_map
from catalog.maps.furniture import fit_terms, lonlat_fit, scale_bar_length, tick_values, true_north_deg

from test_catalog_maps import CHROMIUM, _chromium, analytic_policy  # noqa: E402 (tests/ on sys.path)

CRS = "EPSG:32610"


def _group(text: str, gid: str) -> str:
    m = re.search(rf'<g id="{gid}"(.*?)</g>(?=<g id=|<rect id=|</svg>)', text, re.S)
    assert m, gid
    return m.group(0)


def test_scale_bar_is_exact_and_round(tmp_path):
    for width, want in ((2000.0, 500.0), (1790.0, 200.0), (30_000.0, 5000.0), (95.0, 20.0), (10_000.0, 2000.0)):
        assert scale_bar_length(width) == want, width  # by hand: the largest of 1, 2, 5 x 10^k <= width / 4
    text = policy_map(analytic_policy(), tmp_path / "p.html").read_text()  # a 2000 m x 1000 m frame
    bar = _group(text, "scale-bar")
    assert 'data-length-m="500"' in bar and ">500 m</text>" in bar
    widths = [float(w) for w in re.findall(r'<rect class="bar" x="[^"]+" y="[^"]+" width="([^"]+)"', bar)]
    assert sum(widths) == pytest.approx(500.0, abs=0.02)  # SVG units are metres on the ground


def test_north_arrow_turns_by_the_meridian_convergence(tmp_path):
    """UTM zone 10 (central meridian 123°W): γ = atan(tan(λ - λ0) sin φ), true north lies γ west
    of grid north east of the central meridian (Snyder 1987, eq. 8-15 to first order)."""
    from pyproj import Transformer

    ds = analytic_policy()
    text = policy_map(ds, tmp_path / "p.html").read_text()
    got = float(re.search(r'<g id="north-arrow" data-bearing-deg="([-0-9.]+)"', text).group(1))
    cx, cy = 620000.0 + 1000.0, 4230000.0 + 500.0  # the frame's centre
    lon, lat = Transformer.from_crs(CRS, "EPSG:4326", always_xy=True).transform(cx, cy)
    gamma = math.degrees(math.atan(math.tan(math.radians(lon + 123.0)) * math.sin(math.radians(lat))))
    assert gamma == pytest.approx(0.9, abs=0.1)  # Walnut Grove: about 1.4° east of the meridian at 38.2°N
    assert got == pytest.approx(-gamma, abs=0.01)
    assert f"rotate({got:.4f})" in _group(text, "north-arrow")
    assert true_north_deg("EPSG:32610", 500000.0, 4230000.0) == pytest.approx(0.0, abs=1e-6)  # on the meridian


def test_coordinate_ticks_are_whole_metres_where_they_say(tmp_path):
    assert tick_values(620000.0, 622000.0, 150.0) == [620200.0 + 200 * k for k in range(9)]  # 150 -> a 200 m step
    assert tick_values(620000.0, 622000.0, 201.0) == [620500.0, 621000.0, 621500.0]  # 201 -> 500
    assert tick_values(0.5, 3.7, 0.2) == [1.0, 2.0, 3.0]  # never below 1 m steps
    text = policy_map(analytic_policy(), tmp_path / "p.html").read_text()
    ticks = _group(text, "coordinates")
    east = re.findall(r'data-easting="(\d+)"><line x1="([0-9.]+)"', ticks)
    north = re.findall(r'data-northing="(\d+)"><line x1="[-0-9.]+" y1="([0-9.]+)"', ticks)
    for got, lo, hi in (([int(e) for e, _ in east], 620000, 622000), ([int(n) for n, _ in north], 4230000, 4231000)):
        steps = set(np.diff(got))
        assert len(got) >= 2 and len(steps) == 1, got  # evenly spaced …
        step = steps.pop()
        assert str(step).strip("0") in ("1", "2", "5") and all(v % step == 0 for v in got)  # … by a 1-2-5 step
        assert got[0] - step <= lo < got[0] and got[-1] < hi <= got[-1] + step  # every tick inside, none missing
    for e, sx in east:  # SVG x = easting - xmin
        assert float(sx) == pytest.approx(int(e) - 620000.0, abs=0.01)
    for n, sy in north:  # SVG y = ymax - northing
        assert float(sy) == pytest.approx(4231000.0 - int(n), abs=0.01)
    assert "4,230,400</text>" in ticks and "easting / northing, m" in ticks and "e+" not in ticks


def test_cursor_lonlat_fit_agrees_with_pyproj():
    from pyproj import Transformer

    t = Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
    rng = np.random.default_rng(3)
    for bounds in ((620000.0, 4230000.0, 622000.0, 4231000.0), (560000.0, 4190000.0, 640000.0, 4290000.0)):
        clon, clat, err = lonlat_fit(CRS, bounds)
        u, v = rng.uniform(0, 1, 200), rng.uniform(0, 1, 200)
        x = bounds[0] + u * (bounds[2] - bounds[0])
        y = bounds[1] + v * (bounds[3] - bounds[1])
        lon, lat = t.transform(x, y)
        a = fit_terms(u, v)
        d = np.hypot((a @ clon - lon) * 111_320 * np.cos(np.radians(lat)), (a @ clat - lat) * 111_320)
        assert d.max() < 1.0 and err < 1.0, (bounds, d.max(), err)  # under a metre, even for an 80 km x 100 km frame


def _rgb(hex6: str) -> np.ndarray:
    return np.array([int(hex6[i:i + 2], 16) for i in (1, 3, 5)], float) / 255


def _fill(text: str, gid: str) -> np.ndarray:
    """The colour a layer shows: its fill at its opacity over what lies under it (water for D and
    L, the map's paper for land), from the style attributes of the HTML itself."""
    style = re.search(rf'<g id="{gid}"[^>]*style="([^"]*)"', text).group(1)
    props = dict(p.split(":", 1) for p in style.split(";") if p)
    under = {"danger": "water", "target": "water"}.get(gid)
    base = _fill(text, under) if under else _rgb(re.search(r'<rect id="paper"[^>]*fill="(#[0-9a-f]{6})"', text).group(1))
    alpha = float(props.get("fill-opacity", 1))
    return alpha * _rgb(props["fill"]) + (1 - alpha) * base


def test_land_water_danger_and_target_have_distinct_colours(tmp_path):
    text = policy_map(analytic_policy(), tmp_path / "p.html").read_text()
    shown = {gid: _fill(text, gid) for gid in ("water", "mask-avoid", "danger", "target")}
    for a in shown:
        for b in shown:
            if a < b:
                assert np.linalg.norm(shown[a] - shown[b]) > 0.35, (a, b, shown[a], shown[b])  # of 1.73 (black-white)
    land = shown["mask-avoid"]
    assert np.ptp(land) < 0.05  # land is grey (no hue) …
    r, g, b = shown["danger"]
    assert r > g + 0.3 and r > b + 0.3  # … D is red
    r, g, b = shown["target"]
    assert g > r + 0.2 and g > b + 0.2  # L green
    # the land is drawn over D (the controller's D contains the land): grey wins there
    order = [m.group(1) for m in re.finditer(r'<g id="(water|danger|target|mask-avoid|mask-t_shore|mask-t_center)"', text)]
    assert order.index("mask-avoid") > order.index("danger")
    for outline in ("mask-t_shore", "mask-t_center"):
        assert re.search(rf'<g id="{outline}"[^>]*style="fill:none;', text)


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (make chromium installs Debian's package)")
def test_the_screen_shows_grey_land_red_danger_and_the_cursor_position(tmp_path):
    import matplotlib.image as mpimg
    from pyproj import Transformer

    pm = policy_map(analytic_policy(), tmp_path / "p.html")
    png = tmp_path / "p.png"
    _chromium([f"--screenshot={png}", "--window-size=1400,700", "--hide-scrollbars", pm.as_uri()], tmp_path)
    img = mpimg.imread(png)[..., :3]
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    grey = (np.abs(r - g) < 0.03) & (np.abs(g - b) < 0.03) & (r > 0.45) & (r < 0.65)
    red = (r > 0.7) & (g < 0.45) & (b < 0.45)
    green = (g > 0.5) & (r < 0.45) & (b < 0.5)
    # the analytic channel: land 2 x 100 m, D 2 x 160 m of water, L 200 m, across a 2 km frame
    assert grey.sum() > 5000 and red.sum() > 5000 and green.sum() > 5000, (grey.sum(), red.sum(), green.sum())
    # the browser's own layout: no coordinate labels overlap, the scale bar and the north arrow stay
    # inside the frame, for the wide frame here and a tall narrow one (a 400 m x 4 km channel)
    from test_catalog_maps import channel_policy

    tall = policy_map(channel_policy(400.0, nx=30, ny=200), tmp_path / "tall.html")
    for url, size in ((tall.as_uri(), "1200,1400"), (tall.as_uri(), "700,500"), (pm.as_uri() + "#where=1000,250", "1400,700")):
        dom = _chromium([f"--window-size={size}", "--dump-dom", url], tmp_path).stdout
        assert 'data-label-overlaps="0"' in dom and 'data-furniture-outside="0"' in dom, (url, size)
    # (the last page) the cursor readout of a point, by the page's script: SVG (1000, 250) = E 621000, N 4230750
    readout = re.search(r'id="cursor-readout">([^<]*)<', dom).group(1)
    lon, lat = Transformer.from_crs(CRS, "EPSG:4326", always_xy=True).transform(621000.0, 4230750.0)
    assert readout == f"E 621,000 m, N 4,230,750 m ({lat:.5f}°N {-lon:.5f}°W)"
