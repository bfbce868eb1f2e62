"""The model domain: the region's water polygon within its bounds, cleaned for meshing, with every
boundary segment tagged ``bank`` (a wall) or by the open section it belongs to.

Units: metres in the region CRS. Open sections are where the water meets the bounds box (the
region's layers reach beyond it, see ``make_walnut_grove.py``); each must match one configured
section (``synthetic.sections``: ``at`` point and the sign of ``outflow_share``, − = inflow).

Why the cleaning: clipping at the box leaves centimetre segments where a bank meets the edge, and
the digitised banks carry sub-metre vertices; ANUGA's time step follows the smallest inscribed
radius of its triangles, so one 1 cm segment sets the step of the whole run. Vertices closer than
``min_segment_m`` to the previous kept one are dropped (never a corner where a bank meets the
box), after a Douglas–Peucker simplification at ``simplify_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import LineString, MultiLineString, Point, Polygon, box

BANK = "bank"
RELAX_PASSES = 100  # mesh smoothing, converged: the smallest inscribed radius at 20 m 3.07 m (4 passes) -> 3.90 m (the step)
# The mesher's area bound per mesh_m²: Triangle's quality mesh under a bound A has triangles of
# mean edge sqrt(A / 0.63) on a channel polygon (measured on the embedded junction: 0.997·mesh_m
# at 10, 20 and 40 m, 0.96 at 80 m where the 55 m Georgiana limits it), so ``mesh_m`` is what it
# says, the triangles' mean edge. The earlier bound mesh_m²/2 gave 0.89·mesh_m edges (4,639
# triangles at "20 m" where 3,708 are 20 m ones) and cost a day 1.6x the time.
MAX_AREA_PER_MESH_M2 = 0.63


@dataclass(frozen=True)
class DomainPolygon:
    """``points`` (n, 2) ring vertices (counter-clockwise, not closed), ``tags`` {tag: [segment
    index]} (segment i joins point i and i+1 mod n), ``holes`` (islands, walls), ``sections``
    {name: outflow share} of the open tags, ``banks`` the wall lines (for distances)."""

    points: np.ndarray
    tags: dict
    holes: tuple
    sections: dict
    banks: MultiLineString

    @property
    def polygon(self) -> Polygon:
        return Polygon(self.points, [h for h in self.holes])


def _on_box(p, bounds, tol=1e-6) -> str | None:
    xmin, ymin, xmax, ymax = bounds
    x, y = p
    for side, hit in (("W", abs(x - xmin) < tol), ("E", abs(x - xmax) < tol),
                      ("S", abs(y - ymin) < tol), ("N", abs(y - ymax) < tol)):
        if hit:
            return side
    return None


def _clean_ring(coords, bounds, min_seg):
    """Drop ring vertices within ``min_seg`` of the previous kept one, keeping every vertex on the
    box (the section end corners); drop collinear interior box vertices."""
    pts = [tuple(c) for c in coords[:-1]]
    on = [_on_box(p, bounds) for p in pts]
    start = next((i for i, s in enumerate(on) if s), 0)  # start on a protected vertex
    pts, on = pts[start:] + pts[:start], on[start:] + on[:start]
    kept, kept_on = [pts[0]], [on[0]]
    for p, s in zip(pts[1:], on[1:]):
        if s is None and math.dist(p, kept[-1]) < min_seg:
            continue
        if s is None and math.dist(p, pts[0]) < min_seg:
            continue
        if s is not None and kept_on[-1] is None and math.dist(p, kept[-1]) < min_seg and len(kept) > 1:
            kept.pop(); kept_on.pop()  # the box corner wins over a bank vertex next to it
        kept.append(p); kept_on.append(s)
    # a box vertex between two box vertices of the same side is collinear: drop it
    n = len(kept)
    keep = [not (kept_on[i] and kept_on[i] == kept_on[i - 1] == kept_on[(i + 1) % n]) for i in range(n)]
    return [p for p, k in zip(kept, keep) if k], [s for s, k in zip(kept_on, keep) if k]


def domain_polygon(water, bounds, sections, *, mesh_m: float) -> DomainPolygon:
    """The tagged domain of ``water`` (a shapely (Multi)Polygon, region CRS) within ``bounds``
    (xmin, ymin, xmax, ymax), for triangles of about ``mesh_m`` metres. ``sections``: the
    region's ``synthetic.sections`` (name, at, outflow_share). ValueError when the water does
    not meet the box in exactly one run per configured section."""
    clip = shapely.make_valid(water).intersection(box(*bounds))
    parts = [g for g in shapely.get_parts(clip) if g.geom_type == "Polygon" and g.area > 0]
    if not parts:
        raise ValueError("the water layer does not overlap the region bounds (region config key 'bounds')")
    poly = max(parts, key=lambda g: g.area)
    poly = shapely.geometry.polygon.orient(poly.simplify(min(2.0, mesh_m / 10), preserve_topology=True), 1.0)
    min_seg = mesh_m / 3
    pts, on = _clean_ring(list(poly.exterior.coords), bounds, min_seg)
    n = len(pts)
    runs, cur = [], []  # open runs: segment indices whose both ends lie on the same box side
    for i in range(n):
        a, b = on[i], on[(i + 1) % n]
        if a and a == b:
            cur.append(i)
        elif cur:
            runs.append(cur); cur = []
    if cur:
        if runs and runs[0][0] == 0:
            runs[0] = cur + runs[0]
        else:
            runs.append(cur)
    if len(runs) != len(sections):
        raise ValueError(f"the water meets the region bounds in {len(runs)} open sections but "
                         f"{len(sections)} are configured (region config key 'synthetic.sections': "
                         f"{[s.name for s in sections]})")
    lines = [LineString([pts[i] for i in r] + [pts[(r[-1] + 1) % n]]) for r in runs]
    tags: dict[str, list[int]] = {}
    shares = {}
    for s in sections:
        d = [ln.distance(Point(s.at)) for ln in lines]
        k = int(np.argmin(d))
        if d[k] > max(5 * mesh_m, 100.0):
            raise ValueError(f"open section {s.name!r} at {s.at}: no open water on the bounds within "
                             f"{max(5 * mesh_m, 100.0):g} m (region config key 'synthetic.sections.{s.name}.at')")
        if any(tags.get(o) == runs[k] for o in tags):
            raise ValueError(f"open sections {s.name!r} and another match the same opening "
                             "(region config key 'synthetic.sections')")
        tags[s.name] = list(runs[k])
        shares[s.name] = s.outflow_share
    open_idx = {i for r in runs for i in r}
    tags[BANK] = [i for i in range(n) if i not in open_idx]
    bank_lines = [LineString([pts[i], pts[(i + 1) % n]]) for i in tags[BANK]]
    holes = tuple(np.asarray(h.coords[:-1]) for h in poly.interiors)
    bank_lines += [LineString(h.coords) for h in poly.interiors]
    return DomainPolygon(np.asarray(pts), tags, holes, shares, MultiLineString(bank_lines))


def build_domain(dp: DomainPolygon, mesh_m: float):
    """An ANUGA domain meshed from ``dp`` with triangles of mean edge ``mesh_m`` metres (an area
    bound of ``MAX_AREA_PER_MESH_M2 · mesh_m²`` m²; the convention docs/hydro.md uses). The
    coordinates are stored relative to the mesh's lower-left corner (``domain.geo_reference``)."""
    import anuga  # heavy (compiled extensions, ~1 s import): only when a model is built

    holes = [list(map(tuple, h)) for h in dp.holes] or None
    return anuga.create_domain_from_regions(
        [tuple(p) for p in dp.points], boundary_tags=dp.tags, maximum_triangle_area=MAX_AREA_PER_MESH_M2 * mesh_m ** 2,
        interior_holes=holes, hole_tags=[{BANK: list(range(len(h)))} for h in dp.holes] or None,
        relax_passes=RELAX_PASSES, use_cache=False, verbose=False)
