"""Offline HTML maps of policies and missions: one self-contained file, no tile server, no CDN.

A field engineer opens the file on a laptop in the field before a deployment. Everything is
inline: an SVG drawing, a small stylesheet, a few lines of JavaScript for the layer toggles.
The SVG is written by hand rather than by matplotlib's SVG backend (or folium/leaflet, which
need tiles and a CDN) because every layer must be one addressable ``<g id/class>`` that a
checkbox can switch and a test can find; contourpy and rasterio compute the geometry.

Drawing conventions: geometry is computed in map coordinates (metres, the policy's projected
CRS, y up) and written into the SVG in **local metres from the grid's north-west corner** (SVG y
runs down, so y_svg = y_top − y). Keeping the numbers small keeps browsers' single-precision
SVG geometry good to about a millimetre; strokes use ``vector-effect: non-scaling-stroke`` so line
widths stay in screen pixels. Bearings are compass degrees (0 = north, 90 = east).

Layers (``<g>`` with ``class="layer <type>"``; ids ``<type>`` in a policy map and
``p<i>-<type>`` per policy in a mission map): ``water``; region outlines ``mask-t_shore``,
``mask-t_center``, ``mask-avoid`` (cell-exact, from the masks); ``danger`` = {V_shore ≤
v_shore_threshold_s} (red); ``target`` = {V_center ≤ v_center_threshold_s} ∩ C (green);
``bearing`` arrows (subsampled); optional ``tracks``. Checkboxes toggle layer types (and, in a
mission map, whole policies); a URL fragment ``#hide=danger,bearing`` opens with those off.
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path

import numpy as np
from tasks.atomic import atomic_output

MAX_ARROWS_PER_AXIS = 28
SVG_WIDTH_PX = 960
_BIG = 1e30  # stands in for V = +inf (unreachable) so contours close around reachable sets

LAYER_STYLE = {
    "water": "fill:#cfe8ff;stroke:#6aa9e0;",
    "mask-t_shore": "fill:#f2a65a;fill-opacity:0.25;stroke:#c7661b;stroke-dasharray:4 3;",
    "mask-t_center": "fill:#7ad17a;fill-opacity:0.15;stroke:#2f8f2f;stroke-dasharray:2 3;",
    "mask-avoid": "fill:#b9a58c;fill-opacity:0.55;stroke:#7d6a50;",
    "danger": "fill:#e0211b;fill-opacity:0.35;stroke:#c00000;",
    "target": "fill:#17b31b;fill-opacity:0.45;stroke:#087a0b;",
    "bearing": "stroke:#1d3557;",
    "tracks": "fill:none;stroke:#7b2cbf;",
}
LAYER_LABEL = {
    "water": "water",
    "mask-t_shore": "T_shore (shore target)",
    "mask-t_center": "T_center = C (centre target)",
    "mask-avoid": "avoid (land / unselected branch)",
    "danger": "danger: V_shore ≤ threshold",
    "target": "target: V_center ≤ threshold, in C",
    "bearing": "bearing arrows",
    "tracks": "drifter tracks",
}


# --- geometry --------------------------------------------------------------------------------
def _axes(ds):
    x = np.asarray(ds["x"].values, dtype=float)
    y = np.asarray(ds["y"].values, dtype=float)
    if x.ndim != 1 or y.ndim != 1 or len(x) < 2 or len(y) < 2:
        raise ValueError("policy dataset needs 1-D x and y coordinates with at least 2 cells each")
    if not (np.all(np.diff(x) > 0) and np.all(np.diff(y) > 0)):
        raise ValueError("policy dataset x and y must be ascending (cartesian [iy, ix], y up)")
    return x, y


def _edges(x, y):
    """Cell-edge bounds (xmin, ymin, xmax, ymax) from centre coordinates, metres."""
    dx, dy = x[1] - x[0], y[1] - y[0]
    return x[0] - dx / 2, y[0] - dy / 2, x[-1] + dx / 2, y[-1] + dy / 2


def mask_rings(mask: np.ndarray, x: np.ndarray, y: np.ndarray) -> list[np.ndarray]:
    """Boundary rings (N×2 arrays of map x, y metres) of the cells where ``mask`` is true,
    along cell faces (a mask cell is a whole square, SPEC §3). rasterio's polygoniser does the
    tracing; the affine maps array index [iy, ix] (y up) to map metres."""
    from rasterio.features import shapes
    from rasterio.transform import Affine

    m = np.asarray(mask).astype(bool)
    if m.shape != (len(y), len(x)):
        raise ValueError(f"mask of shape {m.shape} does not match the grid ({len(y)}, {len(x)})")
    if not m.any():
        return []
    dx, dy = x[1] - x[0], y[1] - y[0]
    transform = Affine(dx, 0.0, x[0] - dx / 2, 0.0, dy, y[0] - dy / 2)
    rings = []
    for geom, value in shapes(m.astype(np.uint8), mask=m, transform=transform):
        if value:
            rings.extend(np.asarray(r, dtype=float) for r in geom["coordinates"])
    return rings


def contour_rings(x: np.ndarray, y: np.ndarray, z: np.ndarray, upper: float) -> list[np.ndarray]:
    """Rings (map metres) bounding {z ≤ upper}, by contourpy on cell centres; +inf and NaN
    count as 'above' (unreachable), so the set is closed where V becomes infinite."""
    import contourpy

    zz = np.where(np.isfinite(z), z, _BIG).astype(float)
    if not (zz <= upper).any():
        return []
    lower = min(float(np.min(zz)), 0.0) - 1.0
    gen = contourpy.contour_generator(x, y, zz, fill_type=contourpy.FillType.OuterOffset)
    points, offsets = gen.filled(lower, float(upper))
    rings = []
    for pts, off in zip(points, offsets):
        for a, b in zip(off[:-1], off[1:]):
            rings.append(np.asarray(pts[a:b], dtype=float))
    return rings


def arrow_cells(bearing: np.ndarray, keep: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """(iy, ix, stride) of the subsampled cells that get a bearing arrow: every ``stride``-th
    cell in both directions (at most ``MAX_ARROWS_PER_AXIS`` per axis), where the bearing is
    finite (and ``keep`` is true)."""
    ny, nx = bearing.shape
    stride = max(1, int(math.ceil(max(ny, nx) / MAX_ARROWS_PER_AXIS)))
    iy, ix = np.meshgrid(np.arange(stride // 2, ny, stride), np.arange(stride // 2, nx, stride), indexing="ij")
    iy, ix = iy.ravel(), ix.ravel()
    ok = np.isfinite(bearing[iy, ix])
    if keep is not None:
        ok &= np.asarray(keep, dtype=bool)[iy, ix]
    return iy[ok], ix[ok], stride


# --- SVG -------------------------------------------------------------------------------------
class _Frame:
    """Map metres -> local SVG metres (origin at the north-west corner, y down)."""

    def __init__(self, bounds):
        self.xmin, self.ymin, self.xmax, self.ymax = (float(b) for b in bounds)
        self.width = self.xmax - self.xmin
        self.height = self.ymax - self.ymin

    def path(self, rings) -> str:
        parts = []
        for r in rings:
            if len(r) < 2:
                continue
            sx = r[:, 0] - self.xmin
            sy = self.ymax - r[:, 1]
            pts = " ".join(f"{a:.2f},{b:.2f}" for a, b in zip(sx, sy))
            parts.append(f"M{pts}Z")
        return "".join(parts)

    def xy(self, x, y):
        return x - self.xmin, self.ymax - y


def _layer(layer_type: str, prefix: str, body: str, extra: str = "") -> str:
    lid = f"{prefix}{layer_type}"
    return (f'<g id="{lid}" class="layer {layer_type}" data-layer="{layer_type}" '
            f'style="{LAYER_STYLE[layer_type]}"{extra}>{body}</g>')


def _attr(ds, name, default=None):
    v = ds.attrs.get(name, default)
    if isinstance(v, np.generic):
        v = v.item()
    return v


def _var(ds, name):
    if name not in ds:
        raise ValueError(f"policy dataset has no variable {name!r} (see docs/interfaces.md)")
    return np.asarray(ds[name].values)


def _policy_layers(ds, frame: _Frame, prefix: str) -> tuple[list[str], dict]:
    """SVG layer groups of one policy and a summary (for the legend and tests)."""
    x, y = _axes(ds)
    v_shore = _var(ds, "v_shore").astype(float)
    v_center = _var(ds, "v_center").astype(float)
    bearing = _var(ds, "bearing").astype(float)
    t_shore = _var(ds, "t_shore").astype(bool)
    t_center = _var(ds, "t_center").astype(bool)
    avoid = _var(ds, "avoid").astype(bool)
    for name, a in (("v_shore", v_shore), ("v_center", v_center), ("bearing", bearing)):
        if a.shape != (len(y), len(x)):
            raise ValueError(f"policy variable {name} has shape {a.shape}, expected (y, x) = ({len(y)}, {len(x)})")
    try:
        thr_shore = float(_attr(ds, "v_shore_threshold_s"))
        thr_center = float(_attr(ds, "v_center_threshold_s"))
    except (TypeError, ValueError):
        raise ValueError("policy dataset needs attributes v_shore_threshold_s and v_center_threshold_s (seconds)") from None
    water = np.asarray(ds["water"].values).astype(bool) if "water" in ds else ~avoid

    layers = [
        _layer("water", prefix, f'<path d="{frame.path(mask_rings(water, x, y))}" fill-rule="evenodd"/>'),
    ]
    for mname, m in (("t_shore", t_shore), ("t_center", t_center), ("avoid", avoid)):
        layers.append(_layer(f"mask-{mname}", prefix,
                             f'<path d="{frame.path(mask_rings(m, x, y))}" fill-rule="evenodd"/>'))
    danger = contour_rings(x, y, v_shore, thr_shore)
    target = contour_rings(x, y, np.where(t_center, v_center, np.inf), thr_center)
    layers.append(_layer("danger", prefix, f'<path d="{frame.path(danger)}" fill-rule="evenodd"/>',
                         f' data-threshold-s="{thr_shore:g}"'))
    layers.append(_layer("target", prefix, f'<path d="{frame.path(target)}" fill-rule="evenodd"/>',
                         f' data-threshold-s="{thr_center:g}"'))
    iy, ix, stride = arrow_cells(bearing, keep=water)
    length = 0.8 * stride * min(x[1] - x[0], y[1] - y[0])
    arrows = []
    for j, i in zip(iy, ix):
        th = math.radians(bearing[j, i])
        x0, y0 = frame.xy(x[i], y[j])
        ex, ey = 0.5 * length * math.sin(th), -0.5 * length * math.cos(th)  # SVG y is down
        arrows.append(f'<line class="bearing-arrow" x1="{x0 - ex:.2f}" y1="{y0 - ey:.2f}" '
                      f'x2="{x0 + ex:.2f}" y2="{y0 + ey:.2f}" marker-end="url(#arrowhead)"/>')
    layers.append(_layer("bearing", prefix, "".join(arrows), f' data-count="{len(arrows)}"'))
    summary = {
        "region_id": _attr(ds, "region_id"), "tide_phase": _attr(ds, "tide_phase"),
        "valid_from": _attr(ds, "valid_from"), "valid_to": _attr(ds, "valid_to"),
        "path_variant": _attr(ds, "path_variant"), "v_shore_threshold_s": thr_shore,
        "v_center_threshold_s": thr_center, "crs": _attr(ds, "grid_crs"),
        "resolution_m": float(x[1] - x[0]), "solver_version": _attr(ds, "solver_version"),
        "arrows": len(arrows), "danger_rings": len(danger), "target_rings": len(target),
    }
    return layers, summary


def _tracks_layer(tracks, frame: _Frame, prefix: str = "") -> str:
    """Polylines per drifter from a frame with ``drifter``, ``x``, ``y`` (metres), in time order."""
    for c in ("drifter", "x", "y"):
        if c not in tracks.columns:
            raise ValueError(f"tracks: missing column {c!r} (need drifter, x, y in metres[, time])")
    t = tracks.sort_values("time") if "time" in tracks.columns else tracks
    lines = []
    for drifter, g in t.groupby("drifter", sort=True):
        sx, sy = frame.xy(g["x"].to_numpy(float), g["y"].to_numpy(float))
        pts = " ".join(f"{a:.2f},{b:.2f}" for a, b in zip(sx, sy) if np.isfinite(a) and np.isfinite(b))
        lines.append(f'<polyline class="track" data-drifter="{html.escape(str(drifter))}" points="{pts}"/>')
    return _layer("tracks", prefix, "".join(lines), f' data-count="{len(lines)}"')


# --- HTML ------------------------------------------------------------------------------------
_CSS = """
body{font:14px/1.4 system-ui,-apple-system,'Segoe UI',sans-serif;margin:0;display:flex;gap:16px;padding:12px;color:#222}
#map{border:1px solid #999;background:#f4f1ea;flex:0 0 auto}
#map .layer *{vector-effect:non-scaling-stroke}
#map .layer path,#map .layer polyline{stroke-width:1.2px}
#map .bearing line{stroke-width:1.4px}
#map .tracks polyline{stroke-width:2px}
aside{max-width:360px}
table.meta td{padding:1px 6px;vertical-align:top}
table.meta td:first-child{color:#555}
.swatch{display:inline-block;width:14px;height:10px;border:1px solid #555;margin-right:4px;vertical-align:middle}
label{display:block;cursor:pointer}
h1{font-size:18px;margin:0 0 8px}
h2{font-size:15px;margin:12px 0 4px}
"""

_JS = """
(function () {
  function apply(cb) {
    document.querySelectorAll(cb.getAttribute('data-target')).forEach(function (el) {
      el.style.display = cb.checked ? '' : 'none';
    });
  }
  // "#hide=danger,bearing" in the URL starts with those layer types switched off
  var m = /hide=([^&]*)/.exec(window.location.hash || '');
  var hidden = m ? decodeURIComponent(m[1]).split(',') : [];
  document.querySelectorAll('input[data-target]').forEach(function (cb) {
    if (hidden.indexOf(cb.getAttribute('data-layer-type')) >= 0) { cb.checked = false; }
    cb.addEventListener('change', function () { apply(cb); });
    apply(cb);
  });
  var n = document.querySelectorAll('#map .bearing-arrow').length;
  document.getElementById('arrow-count').textContent = String(n);
  document.body.setAttribute('data-map-ready', '1');
})();
"""


def _fmt(v) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _legend_table(summary: dict) -> str:
    rows = [
        ("region", summary["region_id"]), ("tide phase", summary["tide_phase"]),
        ("valid from (UTC)", summary["valid_from"]), ("valid to (UTC)", summary["valid_to"]),
        ("path variant", summary["path_variant"]),
        ("V_shore threshold", f"{summary['v_shore_threshold_s']:g} s"),
        ("V_center threshold", f"{summary['v_center_threshold_s']:g} s"),
        ("CRS", summary["crs"]), ("cell size", f"{summary['resolution_m']:g} m"),
        ("solver", summary["solver_version"]),
    ]
    return '<table class="meta">' + "".join(
        f"<tr><td>{html.escape(k)}</td><td>{html.escape(_fmt(v))}</td></tr>" for k, v in rows) + "</table>"


def _checkbox(label: str, target: str, swatch_style: str = "", layer_type: str = "") -> str:
    sw = f'<span class="swatch" style="{swatch_style}"></span>' if swatch_style else ""
    return (f'<label><input type="checkbox" checked data-target="{html.escape(target)}" '
            f'data-layer-type="{html.escape(layer_type)}"> {sw}{html.escape(label)}</label>')


def _swatch(layer_type: str) -> str:
    st = LAYER_STYLE[layer_type]
    fill = next((p.split(":")[1] for p in st.split(";") if p.startswith("fill:")), "none")
    stroke = next((p.split(":")[1] for p in st.split(";") if p.startswith("stroke:")), "#000")
    return f"background:{fill if fill != 'none' else '#fff'};border-color:{stroke}"


def _document(title: str, svg_layers: list[str], frame: _Frame, legend: str, meta: dict) -> str:
    height_px = SVG_WIDTH_PX * frame.height / frame.width
    if height_px > 900:  # keep tall domains on screen
        width_px, height_px = SVG_WIDTH_PX * 900 / height_px, 900.0
    else:
        width_px = SVG_WIDTH_PX
    svg = (
        f'<svg id="map" xmlns="http://www.w3.org/2000/svg" width="{width_px:.0f}" height="{height_px:.0f}" '
        f'viewBox="0 0 {frame.width:.2f} {frame.height:.2f}" preserveAspectRatio="xMidYMid meet" '
        f'data-xmin="{frame.xmin:.3f}" data-ymin="{frame.ymin:.3f}" data-xmax="{frame.xmax:.3f}" '
        f'data-ymax="{frame.ymax:.3f}" data-crs="{html.escape(_fmt(meta.get("crs")))}">'
        '<defs><marker id="arrowhead" viewBox="0 0 10 10" refX="9" refY="5" markerWidth="5" '
        'markerHeight="5" orient="auto-start-reverse"><path d="M0,0L10,5L0,10z" fill="#1d3557"/></marker></defs>'
        + "".join(svg_layers) + "</svg>"
    )
    meta_json = html.escape(json.dumps(meta, default=str, sort_keys=True))
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head>"
        f'<body data-map-meta="{meta_json}">{svg}<aside><h1>{html.escape(title)}</h1>{legend}'
        '<p>bearing arrows shown: <span id="arrow-count">?</span> '
        "(compass headings of the optimal control, from V_center)</p></aside>"
        f"<script>{_JS}</script></body></html>\n"
    )


def _write_atomic(text: str, out_html) -> Path:
    out = Path(out_html)
    with atomic_output(out, ".html") as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    return out


def policy_map(ds, out_html, *, title=None, tracks=None) -> Path:
    """Write a self-contained HTML map of one policy dataset (docs/interfaces.md format: v_shore,
    v_center (s), bearing (compass deg), t_shore, t_center, avoid on y/x ascending, thresholds
    and tide-phase attributes) to ``out_html``, atomically; returns the path. ``tracks``: an
    optional frame of drifter, x, y (metres, same CRS)[, time]."""
    x, y = _axes(ds)
    frame = _Frame(_edges(x, y))
    layers, summary = _policy_layers(ds, frame, prefix="")
    if tracks is not None:
        layers.append(_tracks_layer(tracks, frame))
    title = title or f"policy {summary['region_id'] or ''} {summary['tide_phase'] or ''} {summary['path_variant'] or ''}".strip()
    toggles = [_checkbox(LAYER_LABEL[t], f"#map .layer.{t}", _swatch(t), t)
               for t in LAYER_STYLE if t != "tracks" or tracks is not None]
    legend = _legend_table(summary) + "<h2>layers</h2>" + "".join(toggles)
    return _write_atomic(_document(title, layers, frame, legend, {"policies": [summary], "crs": summary["crs"]}), out_html)


def mission_map(policies, out_html, *, title=None, tracks=None) -> Path:
    """Write a self-contained HTML map of several policies of one mission (e.g. one per tide
    phase or path variant) on a common frame: one toggle per policy and per layer type. All
    policies must share a CRS. ``tracks`` as in :func:`policy_map`."""
    policies = list(policies)
    if not policies:
        raise ValueError("mission_map: policies is empty; need at least one policy dataset")
    crss = {str(p.attrs.get("grid_crs")) for p in policies}
    if len(crss) > 1:
        raise ValueError(f"mission_map: policies are in different CRSs {sorted(crss)}; draw them separately")
    bounds = np.array([_edges(*_axes(p)) for p in policies])
    frame = _Frame((bounds[:, 0].min(), bounds[:, 1].min(), bounds[:, 2].max(), bounds[:, 3].max()))
    layers, summaries = [], []
    for i, ds in enumerate(policies):
        lay, summary = _policy_layers(ds, frame, prefix=f"p{i}-")
        layers.append(f'<g id="policy-{i}" class="policy" data-tide-phase="{html.escape(_fmt(summary["tide_phase"]))}">'
                      + "".join(lay) + "</g>")
        summaries.append(summary)
    if tracks is not None:
        layers.append(_tracks_layer(tracks, frame))
    title = title or f"mission map: {len(policies)} policies"
    parts = ["<h2>policies</h2>"]
    for i, s in enumerate(summaries):
        parts.append(_checkbox(f"policy {i}: {_fmt(s['tide_phase'])} / {_fmt(s['path_variant'])}", f"#policy-{i}"))
        parts.append(_legend_table(s))
    parts.append("<h2>layers</h2>")
    parts += [_checkbox(LAYER_LABEL[t], f"#map .layer.{t}", _swatch(t), t)
              for t in LAYER_STYLE if t != "tracks" or tracks is not None]
    return _write_atomic(_document(title, layers, frame, "".join(parts),
                                   {"policies": summaries, "crs": summaries[0]["crs"]}), out_html)
