"""One ANUGA run of a tagged domain polygon to a ``.sww`` file: the generic core that the region
run (``run``) and the tests' analytic channels share.

Units: metres, m/s, m³/s, seconds; times are seconds since 1970-01-01 UTC (the model clock is
absolute: ``domain.starttime`` = the start of the spin-up, and the ``.sww``'s ``starttime``
attribute plus its ``time`` variable give UTC epoch seconds of each stored step).

Numerics: ANUGA's DE0 scheme (second order in space, first-order Euler in time with a
CFL-limited step; wetting and drying), Manning bed friction. The spin-up (from rest at the
initial stage, inflows ramped linearly from 0) is not stored: the file starts at ``t_start``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import time
from pathlib import Path

import anuga  # the model itself; only this package's run path imports this module
import netCDF4
import numpy as np
from shapely.geometry import LineString

from catalog.atomic import atomic_output
from catalog.ncio import NETCDF_LOCK
from tasks.ingest.hydro.forcing import DischargeBoundary, TideBoundary, WindStress
from tasks.ingest.hydro.mesh import BANK, DomainPolygon, build_domain


def make_domain(dp: DomainPolygon, depth_fn, *, mesh_m: float, friction_n: float,
                initial_stage: float, t0: float):
    """The meshed domain with bed ``mean − depth_fn(x, y)`` (``depth_fn`` takes absolute region
    coordinates, returns depth below stage 0, m), Manning ``friction_n``, water at rest at
    ``initial_stage`` (m), clock at ``t0`` (s since 1970 UTC)."""
    domain = build_domain(dp, mesh_m)
    domain.set_flow_algorithm("DE0")
    domain.set_store(False)  # nothing is written until evolve_to_sww names the file
    domain.set_starttime(float(t0))
    gr = domain.geo_reference
    x0, y0 = gr.get_xllcorner(), gr.get_yllcorner()
    domain.set_quantity("elevation", function=lambda x, y: -depth_fn(x + x0, y + y0), location="vertices")
    domain.set_quantity("friction", float(friction_n), location="centroids")
    elev = domain.quantities["elevation"].vertex_values
    domain.set_quantity("stage", np.maximum(elev, float(initial_stage)), location="vertices")
    return domain


def set_forcing(domain, *, inflow: dict, stage: dict, wind=(0.0, 0.0), ramp=None,
                continuation: dict | None = None, friction_n: float = 0.025) -> dict:
    """Walls on ``bank``; ``inflow`` {tag: q(t) m³/s into the domain}; ``stage`` {tag: η(t) m}
    with ``continuation`` {tag: metres of channel beyond the section} (Manning ``friction_n``;
    see :class:`forcing.TideBoundary`); returns the boundaries {tag: object};
    ``wind`` (east, north) m/s toward; ``ramp`` (t_a, t_b): inflows grow linearly from 0 at t_a
    to full at t_b (a start from rest without a bore)."""
    def ramped(q):
        if ramp is None:
            return q
        a, b = ramp
        # a smooth (half-cosine) ramp: a start over several seiche periods excites none
        return lambda t: q(t) * 0.5 * (1.0 - math.cos(math.pi * min(1.0, max(0.0, (t - a) / (b - a)))))

    bmap = {BANK: anuga.Reflective_boundary(domain)}
    for tag, q in inflow.items():
        bmap[tag] = DischargeBoundary(domain, ramped(q))
    for tag, eta in stage.items():
        bmap[tag] = TideBoundary(domain, eta, continuation_m=(continuation or {}).get(tag, 0.0),
                                 friction_n=friction_n)
    domain.set_boundary(bmap)
    if any(wind):
        WindStress(domain, float(wind[0]), float(wind[1]))
    return bmap


def evolve_to_sww(domain, out_path, *, t_start: float, t_end: float, output_step_s: float,
                  attrs: dict | None = None) -> dict:
    """Run ``domain`` (its clock before or at ``t_start``) to ``t_end``, storing every
    ``output_step_s`` from ``t_start`` into ``out_path`` (written atomically; ``attrs`` are added
    as global attributes). Returns {"steps", "wall_s", "n_triangles", "volume_m3"}."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=".hydro-", dir=out_path.parent))
    wall = time.perf_counter()
    steps = 0
    try:
        domain.set_name("run")
        domain.set_datadir(str(work))
        if domain.get_time() < t_start:
            domain.set_store(False)
            for _ in domain.evolve(yieldstep=t_start - domain.get_time(), finaltime=t_start):
                steps += int(domain.number_of_steps)  # ANUGA counts the steps since the last yield
        domain.set_store(True)
        domain.initialise_storage()
        domain.store_timestep()  # the state at t_start (evolve stores only the steps after it)
        for _ in domain.evolve(yieldstep=output_step_s, finaltime=t_end):
            steps += int(domain.number_of_steps)
        sww = work / "run.sww"
        with NETCDF_LOCK, netCDF4.Dataset(sww, "a") as nc:
            for k, v in (attrs or {}).items():
                nc.setncattr(k, v if isinstance(v, (str, int, float)) else json.dumps(v, sort_keys=True))
        with atomic_output(out_path, ".sww.part") as tmp:
            shutil.move(str(sww), tmp)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {"steps": steps, "wall_s": time.perf_counter() - wall,
            "n_triangles": int(domain.number_of_elements),
            "volume_m3": float(domain.get_water_volume())}


def set_threads(n: int | None) -> int:
    """ANUGA's OpenMP threads for this process (None: ``OMP_NUM_THREADS``, else 1)."""
    if n is None:
        n = int(os.environ.get("OMP_NUM_THREADS") or 1)
    return int(anuga.set_omp_num_threads(int(n), verbose=False))


def section_discharge(domain, line, n: int = 200) -> float:
    """Discharge (m³/s) through the polyline ``line`` ((x, y) absolute points) of the current
    state, positive to the right of the line's direction: the normal momentum (m²/s, centroid
    value of the triangle holding each of ``n`` sample points per segment) times length."""
    from numba_celltree import CellTree2d  # numba (~1 s to import): only when a transect is measured

    nodes = np.asarray(domain.get_nodes(absolute=True), dtype=np.float64)
    tree = CellTree2d(nodes, np.asarray(domain.get_triangles(), dtype=np.int64), -1)
    xm = domain.quantities["xmomentum"].centroid_values
    ym = domain.quantities["ymomentum"].centroid_values
    total = 0.0
    for (ax, ay), (bx, by) in zip(line[:-1], line[1:]):
        s = (np.arange(n) + 0.5) / n
        tri = tree.locate_points(np.column_stack([ax + s * (bx - ax), ay + s * (by - ay)]))
        if (tri < 0).any():
            raise ValueError(f"section line {line} leaves the mesh")
        length = float(np.hypot(bx - ax, by - ay))
        nx_, ny_ = (by - ay) / length, -(bx - ax) / length  # right-hand normal
        total += float(np.sum(xm[tri] * nx_ + ym[tri] * ny_)) * length / n
    return total


def transect(polygon, a, b, inset_m: float = 0.5) -> list[tuple[float, float]]:
    """The longest piece of segment ``a``–``b`` ((x, y) m) inside ``polygon``, pulled in by
    ``inset_m`` at both ends (points exactly on a wall have no triangle to sample)."""
    piece = LineString([a, b]).intersection(polygon)
    parts = [g for g in getattr(piece, "geoms", [piece]) if g.geom_type == "LineString" and g.length > 2 * inset_m]
    if not parts:
        raise ValueError(f"the transect {a}–{b} does not cross the water")
    line = max(parts, key=lambda g: g.length)
    (x0, y0), (x1, y1) = line.coords[0], line.coords[-1]
    f = inset_m / line.length
    return [(x0 + f * (x1 - x0), y0 + f * (y1 - y0)), (x1 - f * (x1 - x0), y1 - f * (y1 - y0))]
