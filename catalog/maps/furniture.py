"""Map furniture of the offline map: scale bar, north arrow, coordinate ticks and the lon/lat of
the cursor. Geometry in map metres (projected CRS, y up) and compass degrees; the SVG drawing
uses :class:`catalog.maps.svg.Frame`'s local metres (origin at the north-west corner, y down),
so one SVG unit is one metre on the ground and the scale bar is exact at any zoom.

- Scale bar: the longest 1-2-5 length (10, 20, 50, 100, 200, 500 m, 1 km, ...) not above a
  quarter of the frame's width.
- North arrow: *true* north, which in a projected CRS is turned from the grid's y axis by the
  meridian convergence (about 0.9° west at Walnut Grove in UTM 10N): found with pyproj by
  stepping north in latitude from the frame's centre, rather than from a formula per projection.
- Coordinates: easting / northing ticks along the frame edges in whole metres (1-2-5 steps), and
  a cubic fit of lon/lat over the frame (pyproj at 9×9 points) that the page's script
  evaluates under the cursor; its worst error at the fit points is recorded on the SVG
  (``data-lonlat-error-m``).
"""

from __future__ import annotations

import functools
import math

import numpy as np

NICE = (1.0, 2.0, 5.0)
SVG_NS_TEXT = 'font-family="system-ui,sans-serif"'


def nice_step(span: float, parts: int) -> float:
    """The largest 1-2-5 number (metres) not above ``span / parts``; ``span`` > 0."""
    raw = span / parts
    base = 10.0 ** math.floor(math.log10(raw))
    return max(b * base for b in NICE if b * base <= raw * (1 + 1e-12))


def scale_bar_length(width_m: float) -> float:
    """The scale bar's length in metres: the longest 1-2-5 length <= a quarter of the width."""
    return nice_step(width_m, 4)


def step_at_least(min_step: float) -> float:
    """The smallest 1-2-5 number (metres, at least 1) not below ``min_step``."""
    if min_step <= 1.0:
        return 1.0
    base = 10.0 ** math.floor(math.log10(min_step))
    return min(b * base for b in (1.0, 2.0, 5.0, 10.0) if b * base >= min_step * (1 - 1e-12))


def tick_values(lo: float, hi: float, min_step: float) -> list[float]:
    """Whole-metre multiples of the 1-2-5 step :func:`step_at_least` ``min_step`` (metres)
    strictly inside (lo, hi): ticks far enough apart for their labels."""
    step = step_at_least(min_step)
    first = math.floor(lo / step + 1) * step
    return [float(v) for v in np.arange(first, hi, step) if lo < v < hi]


def label_width(text: str, fs: float) -> float:
    """Estimated width of ``text`` at font size ``fs`` (SVG metres): 0.6 em a character, a
    generous average for digits and separators of a sans-serif face."""
    return 0.6 * fs * len(text)


@functools.lru_cache(maxsize=16)
def _transformer(crs: str):
    from pyproj import Transformer  # heavy (PROJ database): imported when a map is first drawn

    return Transformer.from_crs(crs, "EPSG:4326", always_xy=True)


@functools.lru_cache(maxsize=16)
def _inverse(crs: str):
    from pyproj import Transformer  # heavy: see _transformer

    return Transformer.from_crs("EPSG:4326", crs, always_xy=True)


def true_north_deg(crs: str, x: float, y: float) -> float:
    """Compass bearing of true north on the grid at map point (x, y) metres: degrees clockwise
    from the grid's +y axis (negative = true north lies west of grid north)."""
    lon, lat = _transformer(crs).transform(x, y)
    x2, y2 = _inverse(crs).transform(lon, min(lat + 0.01, 89.999))
    return math.degrees(math.atan2(x2 - x, y2 - y))


def fit_terms(u, v) -> np.ndarray:
    """The cubic's terms of unit coordinates (u, v): 1, u, v, u², uv, v², u³, u²v, uv², v³
    (map.js evaluates the same, in this order)."""
    u, v = np.asarray(u, float), np.asarray(v, float)
    return np.column_stack([np.ones_like(u), u, v, u * u, u * v, v * v, u ** 3, u * u * v, u * v * v, v ** 3])


def lonlat_fit(crs: str, bounds) -> tuple[list[float], list[float], float]:
    """Coefficients of lon and lat (degrees) as cubics (:func:`fit_terms`) of the frame's unit
    coordinates u = (x - xmin) / W, v = (y - ymin) / H, least squares on 9×9 pyproj points,
    and the worst error at those points in metres. A cubic rather than pyproj in the page: the
    map stays one offline file with no projection library (a quadratic was 1.3 m off over an
    80 km frame)."""
    xmin, ymin, xmax, ymax = bounds
    u, v = np.meshgrid(np.linspace(0, 1, 9), np.linspace(0, 1, 9))
    u, v = u.ravel(), v.ravel()
    lon, lat = _transformer(crs).transform(xmin + u * (xmax - xmin), ymin + v * (ymax - ymin))
    a = fit_terms(u, v)
    clon = np.linalg.lstsq(a, lon, rcond=None)[0]
    clat = np.linalg.lstsq(a, lat, rcond=None)[0]
    dlat = (a @ clat - lat) * 111_320.0
    dlon = (a @ clon - lon) * 111_320.0 * np.cos(np.radians(lat))
    return [float(c) for c in clon], [float(c) for c in clat], float(np.max(np.hypot(dlon, dlat)))


def corners_lonlat(crs: str, bounds) -> dict:
    """Lon/lat (degrees) of the frame's south-west and north-east corners."""
    t = _transformer(crs)
    sw = t.transform(bounds[0], bounds[1])
    ne = t.transform(bounds[2], bounds[3])
    return {"sw": (float(sw[0]), float(sw[1])), "ne": (float(ne[0]), float(ne[1]))}


def fmt_lonlat(lon: float, lat: float) -> str:
    return f"{abs(lat):.5f}°{'N' if lat >= 0 else 'S'} {abs(lon):.5f}°{'E' if lon >= 0 else 'W'}"


def font_size(frame) -> float:
    """Text height of the furniture, SVG metres (it scales with the drawing)."""
    return 0.018 * max(frame.width, frame.height)


def margins(frame) -> tuple[float, float, float, float]:
    """Room (left, top, right, bottom), SVG metres, around the frame for the tick labels: the
    northing labels (7 digits and separators) on the left, the eastings and unit below."""
    fs = font_size(frame)
    return 6.4 * fs, 0.8 * fs, 0.8 * fs, 3.2 * fs


def scale_bar(frame) -> str:
    """``<g id="scale-bar">``: a two-segment bar of :func:`scale_bar_length` metres at the
    frame's lower left, its length written right of it, on a white backing."""
    length = scale_bar_length(frame.width)
    fs = font_size(frame)
    x0, y0 = 0.8 * fs, frame.height - 0.8 * fs  # lower left corner of the bar
    h = fs * 0.5
    label = f"{length / 1000:g} km" if length >= 1000 else f"{length:g} m"
    half = length / 2
    pad = 0.4 * fs
    width = length + pad + label_width(label, fs)
    return (
        f'<g id="scale-bar" data-length-m="{length:g}" {SVG_NS_TEXT} font-size="{fs:.2f}">'
        f'<rect class="backing" x="{x0 - pad:.2f}" y="{y0 - h - 0.6 * fs:.2f}" width="{width + 2 * pad:.2f}" '
        f'height="{h + 1.2 * fs:.2f}" fill="#ffffff" fill-opacity="0.85" stroke="none"/>'
        f'<rect class="bar" x="{x0:.2f}" y="{y0 - h:.2f}" width="{half:.2f}" height="{h:.2f}" fill="#111" stroke="#111"/>'
        f'<rect class="bar" x="{x0 + half:.2f}" y="{y0 - h:.2f}" width="{half:.2f}" height="{h:.2f}" fill="#fff" stroke="#111"/>'
        f'<text class="scale-label" x="{x0 + length + pad:.2f}" y="{y0:.2f}" text-anchor="start">{label}</text>'
        "</g>"
    )


def north_arrow(frame, crs: str) -> str:
    """``<g id="north-arrow">``: an arrow to true north at the frame's upper right, turned by
    :func:`true_north_deg` at the frame's centre (``data-bearing-deg``)."""
    cx, cy = (frame.xmin + frame.xmax) / 2, (frame.ymin + frame.ymax) / 2
    bearing = true_north_deg(crs, cx, cy)
    fs = font_size(frame)
    size = fs * 3.0
    px, py = frame.width - 0.9 * size, 1.0 * size  # the disc (radius 0.75 size) and the N above it inside the frame
    w = size * 0.32
    return (
        f'<g id="north-arrow" data-bearing-deg="{bearing:.4f}" transform="translate({px:.2f},{py:.2f}) '
        f'rotate({bearing:.4f})" {SVG_NS_TEXT} font-size="{fs * 1.1:.2f}">'
        f'<circle r="{size * 0.75:.2f}" fill="#ffffff" fill-opacity="0.85" stroke="none"/>'
        f'<path d="M0,{-size * 0.55:.2f} L{w:.2f},{size * 0.4:.2f} L0,{size * 0.2:.2f} Z" fill="#111"/>'
        f'<path d="M0,{-size * 0.55:.2f} L{-w:.2f},{size * 0.4:.2f} L0,{size * 0.2:.2f} Z" fill="#fff" stroke="#111" '
        f'stroke-width="{fs * 0.08:.2f}"/>'
        f'<text x="0" y="{-size * 0.62:.2f}" text-anchor="middle" font-weight="bold">N</text>'
        "</g>"
    )


def coordinate_ticks(frame) -> str:
    """``<g id="coordinates">``: easting ticks under the frame and northing ticks left of it,
    labelled in whole metres of the CRS (``data-easting`` / ``data-northing`` on each)."""
    fs = font_size(frame)
    tick = fs * 0.5
    parts = [f'<g id="coordinates" {SVG_NS_TEXT} font-size="{fs:.2f}" fill="#333" stroke="none">']
    widest = label_width(f"{max(abs(frame.xmin), abs(frame.xmax)):,.0f}", fs)
    for e in tick_values(frame.xmin, frame.xmax, 1.5 * widest):  # labels at least half a label apart
        sx = e - frame.xmin
        parts.append(f'<g class="tick easting" data-easting="{e:.0f}">'
                     f'<line x1="{sx:.2f}" y1="{frame.height:.2f}" x2="{sx:.2f}" y2="{frame.height + tick:.2f}" stroke="#333"/>'
                     f'<text x="{sx:.2f}" y="{frame.height + tick + fs:.2f}" text-anchor="middle">{e:,.0f}</text></g>')
    for n in tick_values(frame.ymin, frame.ymax, 3.0 * fs):
        sy = frame.ymax - n
        parts.append(f'<g class="tick northing" data-northing="{n:.0f}">'
                     f'<line x1="{-tick:.2f}" y1="{sy:.2f}" x2="0" y2="{sy:.2f}" stroke="#333"/>'
                     f'<text x="{-tick * 1.4:.2f}" y="{sy + fs * 0.35:.2f}" text-anchor="end">{n:,.0f}</text></g>')
    parts.append(f'<text class="axis-unit" x="{frame.width:.2f}" y="{frame.height + tick + 2.2 * fs:.2f}" '
                 f'text-anchor="end">easting / northing, m</text>')
    parts.append("</g>")
    return "".join(parts)
