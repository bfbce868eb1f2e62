"""The size of per-drifter reach files (tasks/deploy/reach.py; issue 25 item 4: <= 1 MB per phase
for a 5 km reach at 2 m).

    PYTHONPATH=. .venv/bin/python benchmarks/reach_files.py --policy P.nc --inputs I.nc
        [--variant V] [--length-m 5000] [--half-width-m 300] [--tile 256 128] [--refine 10]
        [--project-cells 437000]

``P.nc``/``I.nc``: one policy and the inputs it was solved from (``driftnav daily``'s work folder).
The route: the variant's centre lane (``mask_centre_<variant>``; the embedded region, which has
none: its ``t_center_<variant>``) from its far end, ordered by
steps along the lane and cut at ``--length-m``. Rows 1: the reach file of the policy itself (its
resolution, the level-set solve) for each ``--tile``. Rows 2 (``--refine R``): the reach's window
of the inputs refined R times by nearest neighbour (the 20 m channel outline and flow, 1/R the
cell), V_shore and V_center solved there with the stationary solver (``method="sweep"``) and cut
to the reach the same way: a real solve at the fine cell, on the coarse ingest's geometry, not
the fine ingest. Each row: kept tiles, stored (water) cells, file bytes, bytes per stored cell.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from shapely.geometry import LineString

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hardware.policy_file import encode  # noqa: E402
from tasks.deploy.reach import lane_route, reach_policy  # noqa: E402
from tasks.grid import Grid  # noqa: E402
from tasks.ingest.inputs import read_inputs  # noqa: E402
from tasks.solve.bearing import bearing  # noqa: E402
from tasks.solve.mttr import mttr  # noqa: E402
from tasks.solve.policy import assemble_policy, policy_attrs, read_policy  # noqa: E402
from tasks.vocab import PolicyParams, TidePhase  # noqa: E402

KEY = Ed25519PrivateKey.from_private_bytes(bytes(range(32)))
CREATED = datetime(2026, 1, 1, tzinfo=timezone.utc)
EXPIRES = datetime(2027, 1, 1, tzinfo=timezone.utc)


PROJECT = []  # --project-cells: the stored cells a row's bytes per cell is projected to


def row(label, ds, route, hw, tile):
    t0 = time.perf_counter()
    cut = reach_policy(ds, route, hw, tile=tile)
    data = encode(cut, signing_key=KEY, policy_version=1, expires=EXPIRES, created=CREATED)
    stored = int((~cut["avoid"].values.astype(bool)).sum())
    tiles = len(json.loads(cut.attrs["reach_tiles"]))
    g = policy_attrs(ds).grid
    print(f"| {label} | {g.dx:g} | {tile} | {tiles} | {stored:,} | {len(data):,} | {len(data) / stored:.2f} | "
          f"{time.perf_counter() - t0:.1f} |", flush=True)
    for n in PROJECT:
        print(f"  projected to {n:,} stored cells: {len(data) / stored * n / 1e6:.3f} MB", flush=True)
    return len(data)


def refined(p, inputs, variant, route, hw, r, margin_m):
    """The reach's window (the route's buffer + ``margin_m``) of the inputs refined r times, solved
    with the stationary solver at the fine cell (see the module docstring)."""
    a = policy_attrs(p)
    g = Grid.from_attrs(inputs.attrs)
    x0, y0, x1, y1 = LineString(route).buffer(hw + margin_m).bounds
    ix0, ix1 = max(0, int((x0 - g.x0) // g.dx)), min(g.nx, int(np.ceil((x1 - g.x0) / g.dx)))
    iy0, iy1 = max(0, int((y0 - g.y0) // g.dy)), min(g.ny, int(np.ceil((y1 - g.y0) / g.dy)))
    win = (slice(iy0, iy1), slice(ix0, ix1))

    def up(x):
        return np.repeat(np.repeat(np.asarray(x)[win], r, axis=0), r, axis=1)
    ph = str(a.phase)
    k = list(inputs["phase"].values).index(ph)
    u, v = up(inputs["u"].values[k]), up(inputs["v"].values[k])
    t_shore = up(inputs[f"t_shore_{variant}"].values).astype(bool)
    t_center = up(inputs[f"t_center_{variant}"].values).astype(bool)
    avoid = up(inputs[f"avoid_{variant}"].values).astype(bool)
    fg = Grid(g.crs, g.x0 + ix0 * g.dx, g.y0 + iy0 * g.dy, g.dx / r, g.dy / r, (ix1 - ix0) * r, (iy1 - iy0) * r)
    t0 = time.perf_counter()
    vs = mttr(t_shore, (u, v), spacing=fg.spacing, control=float(p.attrs["a_shore_bound_m_s"]), disturbance=0.0,
              horizon=float(p.attrs["horizon_shore_s"]), method="sweep")
    vc = mttr(t_center, (u, v), spacing=fg.spacing, control=a.a_center, disturbance=float(p.attrs["b_center_bound_m_s"]),
              horizon=float(p.attrs["horizon_center_s"]), avoid=avoid, method="sweep")
    print(f"(refined x{r}: {fg.ny} x {fg.nx} cells, {int((~avoid).sum()):,} water; two sweep solves "
          f"{time.perf_counter() - t0:.1f} s)", flush=True)
    params = PolicyParams(**{f: p.attrs[f] for f in ("a_shore", "a_center", "b_center", "v_center_threshold_s",
                                                     "v_shore_threshold_s", "horizon_shore_s", "horizon_center_s",
                                                     "accuracy")})
    tp = TidePhase(ph, a.tide_time, a.windows[0][0], a.windows[0][1], tuple(a.windows))
    return assemble_policy(grid=fg, v_shore=vs, v_center=vc, bearing_deg=bearing(vc, fg.spacing), t_shore=t_shore,
                           t_center=t_center, avoid=avoid, params=params, tide_phase=tp, path_variant=a.variant,
                           region_id=a.region_id)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", required=True)
    ap.add_argument("--inputs", required=True)
    ap.add_argument("--variant")
    ap.add_argument("--length-m", type=float, default=5000.0)
    ap.add_argument("--half-width-m", type=float, default=300.0)
    ap.add_argument("--tile", type=int, nargs="+", default=[256, 128])
    ap.add_argument("--refine", type=int, default=0)
    ap.add_argument("--margin-m", type=float, default=100.0, help="refined window: the reach buffer + this (m)")
    ap.add_argument("--project-cells", type=int, nargs="*", default=[],
                    help="print each row's bytes per stored cell times these cell counts (e.g. a 5 km 2 m reach)")
    a = ap.parse_args()
    PROJECT.extend(a.project_cells)
    p = read_policy(a.policy)
    inputs = read_inputs(a.inputs)
    variant = a.variant or str(p.attrs["path_variant"])
    name = f"mask_centre_{variant}" if f"mask_centre_{variant}" in inputs else f"t_center_{variant}"
    lane = inputs[name].values.astype(bool)  # the derived centre lane, else the path's target (embedded region)
    route = lane_route(lane, Grid.from_attrs(inputs.attrs), a.length_m)
    whole = encode(p, signing_key=KEY, policy_version=1, expires=EXPIRES, created=CREATED)
    print(f"route {LineString(route).length:.0f} m along centre_{variant}, half-width {a.half_width_m:g} m; "
          f"whole policy file {len(whole):,} bytes, {int((~p['avoid'].values.astype(bool)).sum()):,} water cells")
    print("| policy | cell (m) | tile | tiles | stored cells | file bytes | bytes/cell | s |\n|---|---|---|---|---|---|---|---|")
    sizes = [row("level-set", p, route, a.half_width_m, t) for t in a.tile]
    if a.refine > 1:
        fine = refined(p, inputs, variant, route, a.half_width_m, a.refine, a.margin_m)
        sizes += [row(f"sweep, inputs x{a.refine}", fine, route, a.half_width_m, t) for t in a.tile]
    print(f"reach_m={LineString(route).length:.0f} max_file_bytes={max(sizes)}")


if __name__ == "__main__":
    main()
