"""The HTML page of an offline map: one self-contained file (inline SVG, the stylesheet and script
of ``templates/``), written atomically. A policy map shows one policy; a mission map holds all the
mission's policies on a common frame and shows one at a time, picked with a selector.
"""

from __future__ import annotations

import html
import json
from importlib import resources
from pathlib import Path

import numpy as np

from catalog.atomic import atomic_output

from . import furniture
from .geometry import axes, edges
from .svg import LAYER_LABEL, LAYER_STYLE, MAP_BACKGROUND, Frame, policy_layers, tracks_layer


def _template(name: str) -> str:
    return resources.files("catalog.maps").joinpath("templates", name).read_text(encoding="utf-8")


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
        ("arrow length", f"{summary['arrow_length_m']:g} m (direction only; shorter near land)"),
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


def _layer_toggles(with_tracks: bool) -> str:
    return "<h2>layers</h2>" + "".join(_checkbox(LAYER_LABEL[t], f"#map .layer.{t}", _swatch(t), t)
                                       for t in LAYER_STYLE if t != "tracks" or with_tracks)


def _coordinates_legend(frame: Frame, crs) -> str:
    """Legend rows: the frame's corners in lon/lat and the cursor's position (filled by map.js)."""
    rows = ""
    if crs:
        c = furniture.corners_lonlat(str(crs), (frame.xmin, frame.ymin, frame.xmax, frame.ymax))
        rows = (f"<tr><td>south-west corner</td><td>{furniture.fmt_lonlat(*c['sw'])}</td></tr>"
                f"<tr><td>north-east corner</td><td>{furniture.fmt_lonlat(*c['ne'])}</td></tr>")
    return ('<h2>coordinates</h2><table class="meta">' + rows +
            '<tr><td>cursor</td><td id="cursor-readout">move over the map</td></tr></table>')


def _document(title: str, svg_layers: list[str], frame: Frame, legend: str, meta: dict) -> str:
    """The page; the SVG scales with the window (width of the main column, at most the window's
    height, aspect kept by the viewBox) instead of a fixed pixel size. Around the layers: the
    frame's paper, coordinate ticks in the margin, a scale bar and a north arrow
    (:mod:`catalog.maps.furniture`)."""
    crs = meta.get("crs")
    left, top, right, bottom = furniture.margins(frame)
    extra, fit = [], ""
    if crs:
        clon, clat, err = furniture.lonlat_fit(str(crs), (frame.xmin, frame.ymin, frame.xmax, frame.ymax))
        fit = (f' data-lon-fit="{",".join(f"{c:.12g}" for c in clon)}" data-lat-fit="{",".join(f"{c:.12g}" for c in clat)}"'
               f' data-lonlat-error-m="{err:.3f}"')
        extra.append(furniture.north_arrow(frame, str(crs)))
    svg = (
        f'<svg id="map" xmlns="http://www.w3.org/2000/svg" '
        f'viewBox="{-left:.2f} {-top:.2f} {frame.width + left + right:.2f} {frame.height + top + bottom:.2f}" '
        'preserveAspectRatio="xMidYMid meet" '
        f'data-xmin="{frame.xmin:.3f}" data-ymin="{frame.ymin:.3f}" data-xmax="{frame.xmax:.3f}" '
        f'data-ymax="{frame.ymax:.3f}" data-crs="{html.escape(_fmt(crs))}"{fit}>'
        '<defs><marker id="arrowhead" viewBox="0 0 10 10" refX="9" refY="5" markerWidth="5" '
        'markerHeight="5" orient="auto-start-reverse"><path d="M0,0L10,5L0,10z" fill="#1d3557"/></marker></defs>'
        f'<rect id="paper" x="0" y="0" width="{frame.width:.2f}" height="{frame.height:.2f}" fill="{MAP_BACKGROUND}"/>'
        + "".join(svg_layers)
        + furniture.coordinate_ticks(frame) + furniture.scale_bar(frame) + "".join(extra)
        + f'<rect id="neatline" x="0" y="0" width="{frame.width:.2f}" height="{frame.height:.2f}" fill="none" '
        'stroke="#555" vector-effect="non-scaling-stroke"/></svg>'
    )
    legend = legend + _coordinates_legend(frame, crs)
    meta_json = html.escape(json.dumps(meta, default=str, sort_keys=True))
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{html.escape(title)}</title><style>{_template('map.css')}</style></head>"
        f'<body data-map-meta="{meta_json}"><main>{svg}</main><aside><h1>{html.escape(title)}</h1>{legend}'
        '<p>bearing arrows shown: <span id="arrow-count">?</span> '
        "(compass headings of the optimal control, from V_center)</p></aside>"
        f"<script>{_template('map.js')}</script></body></html>\n"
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
    x, y = axes(ds)
    frame = Frame(edges(x, y))
    layers, summary = policy_layers(ds, frame, prefix="")
    if tracks is not None:
        layers.append(tracks_layer(tracks, frame))
    title = title or f"policy {summary['region_id'] or ''} {summary['tide_phase'] or ''} {summary['path_variant'] or ''}".strip()
    legend = _legend_table(summary) + _layer_toggles(tracks is not None)
    return _write_atomic(_document(title, layers, frame, legend, {"policies": [summary], "crs": summary["crs"]}), out_html)


def mission_map(policies, out_html, *, title=None, tracks=None) -> Path:
    """Write a self-contained HTML map of several policies of one mission (e.g. one per tide
    phase and path variant) on a common frame, atomically: a selector shows one policy at a
    time (``#policy=<i>`` in the URL opens policy i), checkboxes switch layer types. All
    policies must share a CRS. ``tracks`` as in :func:`policy_map`."""
    policies = list(policies)
    if not policies:
        raise ValueError("mission_map: policies is empty; need at least one policy dataset")
    crss = {str(p.attrs.get("grid_crs")) for p in policies}
    if len(crss) > 1:
        raise ValueError(f"mission_map: policies are in different CRSs {sorted(crss)}; draw them separately")
    bounds = np.array([edges(*axes(p)) for p in policies])
    frame = Frame((bounds[:, 0].min(), bounds[:, 1].min(), bounds[:, 2].max(), bounds[:, 3].max()))
    layers, summaries = [], []
    for i, ds in enumerate(policies):
        lay, summary = policy_layers(ds, frame, prefix=f"p{i}-")
        layers.append(f'<g id="policy-{i}" class="policy" data-index="{i}" '
                      f'data-tide-phase="{html.escape(_fmt(summary["tide_phase"]))}">' + "".join(lay) + "</g>")
        summaries.append(summary)
    if tracks is not None:
        layers.append(tracks_layer(tracks, frame))
    title = title or f"mission map: {len(policies)} policies"
    options = "".join(
        f'<option value="{i}">{i + 1}. {html.escape(_fmt(s["tide_phase"]))} / {html.escape(_fmt(s["path_variant"]))}'
        f' ({html.escape(_fmt(s["valid_from"]))[11:16]}–{html.escape(_fmt(s["valid_to"]))[11:16]} UTC)</option>'
        for i, s in enumerate(summaries))
    parts = [f'<h2>policy</h2><select id="policy-select" aria-label="policy shown">{options}</select>']
    parts += [f'<div class="policy-legend" data-index="{i}">{_legend_table(s)}</div>' for i, s in enumerate(summaries)]
    parts.append(_layer_toggles(tracks is not None))
    return _write_atomic(_document(title, layers, frame, "".join(parts),
                                   {"policies": summaries, "crs": summaries[0]["crs"]}), out_html)
