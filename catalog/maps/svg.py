"""SVG layers of a policy map. Written by hand rather than by matplotlib's SVG backend (or
folium/leaflet, which need tiles and a CDN) because every layer must be one addressable
``<g id/class>`` that a checkbox can switch and a test can find; :mod:`catalog.maps.geometry`
computes the geometry.

Geometry arrives in map metres (projected CRS, y up) and is written in **local metres from the
frame's north-west corner** (SVG y runs down, so y_svg = y_top − y): small numbers keep browsers'
single-precision SVG geometry good to about a millimetre. Bearings are compass degrees.
"""

from __future__ import annotations

import html

import numpy as np

from .geometry import axes, bearing_arrows, mask_rings, policy_regions

# Colours: every filled region its own hue, so land and D never read alike (a field engineer
# reads D as "keep out", land as "not water"): water light blue, land/avoid neutral grey, D red,
# L green; the two target masks are outlines only (dashed), so they never tint what lies under them.
LAYER_STYLE = {
    "water": "fill:#cfe8ff;stroke:#6aa9e0;",
    "mask-t_shore": "fill:none;stroke:#e07b00;stroke-dasharray:4 3;",
    "mask-t_center": "fill:none;stroke:#2f8f2f;stroke-dasharray:2 3;",
    "mask-avoid": "fill:#8f8f8f;stroke:#5a5a5a;",  # opaque: the D under the land does not tint it
    "danger": "fill:#e31a1c;fill-opacity:0.85;stroke:#b00000;",
    "target": "fill:#1a9641;fill-opacity:0.85;stroke:#0b5e27;",
    "bearing": "stroke:#1d3557;",
    "tracks": "fill:none;stroke:#7b2cbf;",
}
MAP_BACKGROUND = "#f4f1ea"  # off the water: paper
LAYER_LABEL = {
    "water": "water",
    "mask-t_shore": "T_shore (shore target)",
    "mask-t_center": "T_center (centre target)",
    "mask-avoid": "avoid (land / unselected branch)",
    "danger": "danger D: V_shore ≤ threshold, outside L",
    "target": "target L: V_center ≤ threshold, in C",
    "bearing": "bearing arrows",
    "tracks": "drifter tracks",
}


class Frame:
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


def layer(layer_type: str, prefix: str, body: str, extra: str = "") -> str:
    lid = f"{prefix}{layer_type}"
    return (f'<g id="{lid}" class="layer {layer_type}" data-layer="{layer_type}" '
            f'style="{LAYER_STYLE[layer_type]}"{extra}>{body}</g>')


def attr(ds, name, default=None):
    v = ds.attrs.get(name, default)
    if isinstance(v, np.generic):
        v = v.item()
    return v


def _var(ds, name):
    if name not in ds:
        raise ValueError(f"policy dataset has no variable {name!r} (see docs/interfaces.md)")
    return np.asarray(ds[name].values)


def policy_layers(ds, frame: Frame, prefix: str) -> tuple[list[str], dict]:
    """SVG layer groups of one policy and a summary (for the legend and tests)."""
    x, y = axes(ds)
    arrays = {n: _var(ds, n) for n in ("v_shore", "v_center", "bearing", "t_shore", "t_center", "avoid")}
    for name, a in arrays.items():
        if a.shape != (len(y), len(x)):
            raise ValueError(f"policy variable {name} has shape {a.shape}, expected (y, x) = ({len(y)}, {len(x)})")
    try:
        thr_shore = float(attr(ds, "v_shore_threshold_s"))
        thr_center = float(attr(ds, "v_center_threshold_s"))
    except (TypeError, ValueError):
        raise ValueError("policy dataset needs attributes v_shore_threshold_s and v_center_threshold_s (seconds)") from None
    avoid = arrays["avoid"].astype(bool)
    water = np.asarray(ds["water"].values).astype(bool) if "water" in ds else ~avoid

    layers = [layer("water", prefix, f'<path d="{frame.path(mask_rings(water, x, y))}" fill-rule="evenodd"/>')]
    regions = policy_regions(ds, water, v_shore_threshold_s=thr_shore, v_center_threshold_s=thr_center)
    danger, target = mask_rings(regions.danger, x, y), mask_rings(regions.target, x, y)
    layers.append(layer("danger", prefix, f'<path d="{frame.path(danger)}" fill-rule="evenodd"/>',
                        f' data-threshold-s="{thr_shore:g}" data-cells="{int(regions.danger.sum())}"'))
    layers.append(layer("target", prefix, f'<path d="{frame.path(target)}" fill-rule="evenodd"/>',
                        f' data-threshold-s="{thr_center:g}" data-cells="{int(regions.target.sum())}"'))
    # the masks over D and L: the controller's D holds the land too (V_shore = 0 there), and
    # land must read as land (grey), not as danger; the target masks are outlines on top
    for mname in ("avoid", "t_shore", "t_center"):
        rings = mask_rings(arrays[mname].astype(bool), x, y)
        layers.append(layer(f"mask-{mname}", prefix, f'<path d="{frame.path(rings)}" fill-rule="evenodd"/>'))
    arr = bearing_arrows(arrays["bearing"].astype(float), water & ~avoid, x, y)
    x0, y0 = frame.xy(arr.x0, arr.y0)
    x1, y1 = frame.xy(arr.x1, arr.y1)
    lines = "".join(f'<line class="bearing-arrow" x1="{a:.2f}" y1="{b:.2f}" x2="{c:.2f}" y2="{d:.2f}" '
                    'marker-end="url(#arrowhead)"/>' for a, b, c, d in zip(x0, y0, x1, y1))
    layers.append(layer("bearing", prefix, lines, f' data-count="{len(arr.x0)}" data-length-m="{arr.length_m:.1f}"'))
    summary = {
        "region_id": attr(ds, "region_id"), "tide_phase": attr(ds, "tide_phase"),
        "valid_from": attr(ds, "valid_from"), "valid_to": attr(ds, "valid_to"),
        "path_variant": attr(ds, "path_variant"), "v_shore_threshold_s": thr_shore,
        "v_center_threshold_s": thr_center, "crs": attr(ds, "grid_crs"),
        "resolution_m": float(x[1] - x[0]), "solver_version": attr(ds, "solver_version"),
        "arrows": len(arr.x0), "arrow_length_m": round(arr.length_m, 1),
        "danger_rings": len(danger), "target_rings": len(target),
    }
    return layers, summary


def tracks_layer(tracks, frame: Frame, prefix: str = "") -> str:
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
    return layer("tracks", prefix, "".join(lines), f' data-count="{len(lines)}"')
