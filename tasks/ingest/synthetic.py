"""Synthetic tidal flow forecast: a stand-in for REALM, written as an upstream model would.

Physics: depth-averaged, incompressible, irrotational flow through the water polygon. The
volume-flux streamfunction ψ (m³/s) lives on cell *corners*; it is constant along each bank
(each connected land component), jumps across every open section on the grid edge by the
discharge through it, and is harmonic in the water (finite-volume Laplacian solved with
scipy.sparse; zero normal derivative across open sections). Walking the grid edge
counter-clockwise, ψ after an open section minus ψ before it is the discharge *leaving*
through it, which fixes every bank value from the configured shares (at the Walnut Grove fork:
west bank 0, island (1 − f)·Q, east bank Q). Land components that do not reach the grid edge
(islands) are single unknowns of the linear system (one node, zero net circulation).

Velocities at cell centres (m/s) are the curl of ψ over depth with the corner stencil
``u = μx δy ψ / h``, ``v = −μy δx ψ / h``, so the corner-box divergence
``μy δx u + μx δy v`` is exactly zero and the face fluxes through banks vanish.

Tides: Q_total(t) = Q_river + A_M2 cos(ω_M2 t − φ_M2) + A_S2 cos(ω_S2 t − φ_S2), t in seconds
since 1970-01-01 UTC, periods 12.4206 h and 12.0 h; with a fixed branch split the whole field
scales with Q_total, so Q_total < 0 reverses the flow (northward on the Sacramento).

A channel NETWORK (``synthetic.flow: potential``, e.g. the Delta, ``docs/delta.md``) has open
ends inside the grid (where the channel polygon ends or a river joins it), which the
streamfunction's walk along the grid edge cannot place. There the same irrotational,
incompressible flow is solved as a velocity potential φ on the WATER CELLS ONLY (one unknown per
water cell, a sparse 5-point finite-volume Laplacian, no bounding raster in the system): face
discharge ``F = T·(φ_a − φ_b)``, ``T = weight·(face length / cell spacing)``; every bank face
carries no flow; each open section's faces (the water's boundary faces within ``width_m / 2``
+ one cell of its point) carry its discharge ``outflow_share·Q_total`` spread over their length;
the cell balances ``Σ F = 0`` hold to the direct solver's rounding. A potential has zero
circulation round every island (φ is single-valued): the same assumption as the streamfunction's
one unknown per island — in a real network friction and the tide's phase drive a circulation
round each island, which this stand-in does not represent (the hydro model does,
docs/hydro.md). Rigid lid: no storage in the region, so the tide at the outflow reaches every
inflow section with the same split as the river (the shares); the sections' discharges sum to
zero at every time (volume balance).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import xarray as xr
from scipy import ndimage

from catalog.atomic import atomic_output
from catalog.ncio import NETCDF_LOCK
from tasks.grid import Grid
from tasks.ingest.layers import read_layer
from tasks.ingest.rasterize import rasterize_gdf
from tasks.ingest.region import region_grid
from tasks.ingest.tides import day_window

M2_PERIOD_S = 12.4206 * 3600.0
S2_PERIOD_S = 12.0 * 3600.0
SOURCE = "driftnav synthetic REALM stand-in"
GENERATOR_VERSION = "2"  # bump when the generated content changes (part of cache keys)


def discharge(settings, times_s) -> np.ndarray:
    """Q_total (m³/s, positive = downstream as configured) at ``times_s`` (s since 1970 UTC)."""
    t = np.asarray(times_s, dtype=np.float64)
    q = np.full(t.shape, settings.river_discharge_m3s, dtype=np.float64)
    for c, period in ((settings.m2, M2_PERIOD_S), (settings.s2, S2_PERIOD_S)):
        omega = 2.0 * math.pi / period
        # reduce t modulo the period first so that large epoch times keep full precision
        q += c.amplitude_m3s * np.cos(omega * np.mod(t, period) - math.radians(c.phase_deg))
    return q


def _ring(ny: int, nx: int) -> list[tuple[int, int]]:
    """Grid-edge cells (iy, ix) in counter-clockwise order (y up), starting at the SW corner."""
    ring = [(0, ix) for ix in range(nx)]
    ring += [(iy, nx - 1) for iy in range(1, ny)]
    ring += [(ny - 1, ix) for ix in range(nx - 2, -1, -1)]
    ring += [(iy, 0) for iy in range(ny - 2, 0, -1)]
    return ring


def bank_values(water: np.ndarray, grid: Grid, sections) -> tuple[np.ndarray, dict[int, float], dict[str, list]]:
    """Land component labels (8-connected, 0 = water), ψ per edge-touching component for unit
    Q_total, and the grid-edge cells of each matched open section."""
    ny, nx = water.shape
    if ny < 3 or nx < 3:
        raise ValueError(f"grid {grid.shape} too small for a flow solve (need at least 3 x 3 cells)")
    labels, _ = ndimage.label(~water, structure=np.ones((3, 3), dtype=int))
    ring = _ring(ny, nx)
    lab = [int(labels[c]) for c in ring]
    if all(v == 0 for v in lab):
        raise ValueError("the water covers the whole grid edge: no bank to anchor the streamfunction")
    k0 = next(k for k, v in enumerate(lab) if v != 0)
    ring, lab = ring[k0:] + ring[:k0], lab[k0:] + lab[:k0]
    runs = []  # [is_water, [cells]]
    for cell, v in zip(ring, lab):
        w = v == 0
        if runs and runs[-1][0] == w and (w or labels[runs[-1][1][-1]] == v):
            runs[-1][1].append(cell)
        else:
            runs.append([w, [cell]])
    openings = [r[1] for r in runs if r[0]]
    if len(openings) != len(sections):
        raise ValueError(f"the water meets the grid edge in {len(openings)} open sections but "
                         f"{len(sections)} are configured ({[s.name for s in sections]})")
    xs, ys = grid.x, grid.y
    tol = max(5 * max(grid.dx, grid.dy), 100.0)
    matched: dict[str, list] = {}
    share_of_run = {}
    for s in sections:
        d = [min(math.hypot(xs[ix] - s.at[0], ys[iy] - s.at[1]) for iy, ix in cells) for cells in openings]
        k = int(np.argmin(d))
        if d[k] > tol:
            raise ValueError(f"open section {s.name!r} at {s.at}: no water on the grid edge within {tol:g} m")
        if k in share_of_run:
            raise ValueError(f"open sections {share_of_run[k][0]!r} and {s.name!r} match the same opening")
        share_of_run[k] = (s.name, s.outflow_share)
        matched[s.name] = openings[k]
    psi: dict[int, float] = {}
    current, k_open = 0.0, 0
    for is_water, cells in runs:
        if is_water:
            current += share_of_run[k_open][1]
            k_open += 1
            continue
        comp = int(labels[cells[0]])
        if comp in psi and abs(psi[comp] - current) > 1e-9:
            raise ValueError(f"bank component {comp} gets two streamfunction values ({psi[comp]:g}, {current:g}): "
                             "the open-section shares are inconsistent with the geometry, or a channel only one "
                             "cell wide lets two banks touch diagonally (use a finer model resolution)")
        psi[comp] = current
    return labels, psi, matched


def streamfunction(water: np.ndarray, grid: Grid, sections, *, cell_weight: np.ndarray | None = None) -> np.ndarray:
    """ψ on cell corners, shape (ny+1, nx+1) (corner (J, I) at x0 + I·dx, y0 + J·dy), for
    Q_total = 1 m³/s; NaN at corners touching no water. ``cell_weight`` (``[iy, ix]``, default 1
    on water): each corner edge's weight is the mean of the two cells beside it, i.e. solving
    div(weight · grad ψ) = 0 — e.g. depth^(-5/3) for friction-dominated flow (the twin's truth)."""
    water = np.asarray(water, dtype=bool)
    ny, nx = water.shape
    labels, ring_psi, _ = bank_values(water, grid, sections)
    pad_lab = np.full((ny + 2, nx + 2), -1, dtype=np.int64)  # -1 = outside the grid
    pad_lab[1:-1, 1:-1] = labels
    # the four cells around corner (J, I): (J-1, I-1), (J-1, I), (J, I-1), (J, I) -> padded +1
    around = np.stack([pad_lab[:-1, :-1], pad_lab[:-1, 1:], pad_lab[1:, :-1], pad_lab[1:, 1:]])
    touches_water = (around == 0).any(axis=0)
    land_max = around.max(axis=0)
    land_min = np.where(around > 0, around, np.iinfo(np.int64).max).min(axis=0)
    bank = land_max > 0
    if np.any(bank & touches_water & (land_min != land_max)):
        J, I = np.argwhere(bank & touches_water & (land_min != land_max))[0]
        raise ValueError(f"two banks meet at corner ({grid.x0 + I * grid.dx:g}, {grid.y0 + J * grid.dy:g}) m: "
                         "a channel narrower than one cell; use a finer model resolution")
    comp = np.where(bank, land_max, 0)
    islands = sorted(set(np.unique(comp[bank & touches_water]).tolist()) - set(ring_psi))
    idx = np.full(comp.shape, -1, dtype=np.int64)
    free = touches_water & ~bank
    n_free = int(free.sum())
    idx[free] = np.arange(n_free)
    for k, c in enumerate(islands):
        idx[comp == c] = n_free + k
    n = n_free + len(islands)
    fixed = np.zeros(comp.shape)
    for c, val in ring_psi.items():
        fixed[comp == c] = val
    is_fixed = bank & np.isin(comp, list(ring_psi))

    rows, cols, vals = [], [], []
    rhs = np.zeros(n)
    w_cell = water if cell_weight is None else np.where(water, cell_weight, 0.0)
    wet = np.pad(w_cell, 1).astype(np.float64)  # padded: outside the grid is dry
    # x-edges (J, I)-(J, I+1) border cells (J-1, I) and (J, I): padded wet[J, I+1], wet[J+1, I+1]
    wx = 0.5 * (wet[:-1, 1:-1] + wet[1:, 1:-1]) * (grid.dy / grid.dx)  # shape (ny+1, nx)
    # y-edges (J, I)-(J+1, I) border cells (J, I-1) and (J, I): padded wet[J+1, I], wet[J+1, I+1]
    wy = 0.5 * (wet[1:-1, :-1] + wet[1:-1, 1:]) * (grid.dx / grid.dy)  # shape (ny, nx+1)
    for w, a_sl, b_sl in ((wx, (slice(None), slice(0, nx)), (slice(None), slice(1, nx + 1))),
                          (wy, (slice(0, ny), slice(None)), (slice(1, ny + 1), slice(None)))):
        ia, ib = idx[a_sl].ravel(), idx[b_sl].ravel()
        fa, fb = is_fixed[a_sl].ravel(), is_fixed[b_sl].ravel()
        va, vb = fixed[a_sl].ravel(), fixed[b_sl].ravel()
        ww = w.ravel()
        use = (ww > 0) & ~(ia == ib)  # skip dry edges and edges inside one island node
        for (i_u, i_o, f_o, v_o) in ((ia, ib, fb, vb), (ib, ia, fa, va)):
            m = use & (i_u >= 0)
            rows.append(i_u[m]); cols.append(i_u[m]); vals.append(ww[m])
            mo = m & (i_o >= 0)
            rows.append(i_u[mo]); cols.append(i_o[mo]); vals.append(-ww[mo])
            md = m & (i_o < 0) & f_o
            np.add.at(rhs, i_u[md], ww[md] * v_o[md])
    A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    sol = spla.spsolve(A.tocsc(), rhs) if n else np.zeros(0)
    psi = np.where(is_fixed, fixed, np.nan)
    psi[idx >= 0] = sol[idx[idx >= 0]]
    psi[~touches_water] = np.nan
    return psi


def unit_velocity(psi: np.ndarray, grid: Grid, depth_m: float, water: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cell-centre (u, v) in m/s per unit Q_total, ``[iy, ix]`` y up, NaN on land."""
    p = np.nan_to_num(psi)
    u = (p[1:, :-1] + p[1:, 1:] - p[:-1, :-1] - p[:-1, 1:]) / (2.0 * grid.dy * depth_m)
    v = -(p[:-1, 1:] + p[1:, 1:] - p[:-1, :-1] - p[1:, :-1]) / (2.0 * grid.dx * depth_m)
    u[~water] = np.nan
    v[~water] = np.nan
    return u, v


def face_velocity(psi: np.ndarray, grid: Grid, depth_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Staggered face velocities per unit Q_total (m/s): U (ny, nx+1) normal to x-faces,
    V (ny+1, nx) normal to y-faces; the cell-centre field is their two-face average."""
    p = np.nan_to_num(psi)
    U = (p[1:, :] - p[:-1, :]) / (grid.dy * depth_m)
    V = -(p[:, 1:] - p[:, :-1]) / (grid.dx * depth_m)
    return U, V


def section_faces(water: np.ndarray, grid: Grid, sections) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], np.ndarray, np.ndarray]:
    """The open faces of each section on the water's boundary (faces with water on one side
    only; the grid edge counts as dry): ``{name: (fx, fy)}`` with ``fx`` bool (ny, nx+1) over the
    x-faces (between cells [iy, I-1] and [iy, I]) and ``fy`` bool (ny+1, nx) over the y-faces
    (between [J-1, ix] and [J, ix]); plus the outward sign of every boundary face (+1 when the
    water is on its west/south side, −1 east/north, 0 not a boundary face) for the x- and
    y-faces. A face is open for a section when its midpoint lies within ``width_m / 2`` + one
    cell of the section's ``at`` (m). ValueError naming ``synthetic.sections`` when a section
    finds no face or two sections share one."""
    water = np.asarray(water, dtype=bool)
    ny, nx = water.shape
    wx = np.zeros((ny, nx + 2), dtype=bool)
    wx[:, 1:-1] = water
    wy = np.zeros((ny + 2, nx), dtype=bool)
    wy[1:-1, :] = water
    # x-face I has cell I-1 on its west (padded index I) and cell I on its east (padded I+1)
    sx = wx[:, :-1].astype(np.int8) - wx[:, 1:].astype(np.int8)   # +1: water west, outflow east
    sy = wy[:-1, :].astype(np.int8) - wy[1:, :].astype(np.int8)   # +1: water south, outflow north
    xf = grid.x0 + np.arange(nx + 1) * grid.dx   # x-face midpoints: (xf[I], yc[iy])
    yf = grid.y0 + np.arange(ny + 1) * grid.dy
    xc, yc = grid.x, grid.y
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    taken_x = np.zeros(sx.shape, dtype=bool)
    taken_y = np.zeros(sy.shape, dtype=bool)
    cell = max(grid.dx, grid.dy)
    for s in sections:
        if s.width_m is None:
            raise ValueError(f"synthetic.sections.{s.name}: width_m is required with synthetic.flow: potential")
        r = s.width_m / 2 + cell
        # only the faces in a box around the section (the grid can be large)
        i0, i1 = np.searchsorted(xf, [s.at[0] - r, s.at[0] + r])
        j0, j1 = np.searchsorted(yf, [s.at[1] - r, s.at[1] + r])
        fx = np.zeros(sx.shape, dtype=bool)
        fy = np.zeros(sy.shape, dtype=bool)
        jc0, jc1 = np.searchsorted(yc, [s.at[1] - r, s.at[1] + r])
        ic0, ic1 = np.searchsorted(xc, [s.at[0] - r, s.at[0] + r])
        dxm = np.hypot(xf[None, i0:i1] - s.at[0], yc[jc0:jc1, None] - s.at[1]) <= r
        fx[jc0:jc1, i0:i1] = dxm & (sx[jc0:jc1, i0:i1] != 0)
        dym = np.hypot(xc[None, ic0:ic1] - s.at[0], yf[j0:j1, None] - s.at[1]) <= r
        fy[j0:j1, ic0:ic1] = dym & (sy[j0:j1, ic0:ic1] != 0)
        if not (fx.any() or fy.any()):
            raise ValueError(f"synthetic.sections.{s.name}: no water boundary within {r:g} m of {list(s.at)} "
                             "(move 'at' onto the end of the channel or widen width_m)")
        if (fx & taken_x).any() or (fy & taken_y).any():
            raise ValueError(f"synthetic.sections.{s.name}: shares open faces with another section (narrow width_m)")
        taken_x |= fx
        taken_y |= fy
        out[s.name] = (fx, fy)
    return out, sx, sy


def potential_faces(water: np.ndarray, grid: Grid, sections, *, cell_weight: np.ndarray | None = None):
    """Face discharges (m³/s per unit Q_total) of the network's potential flow (module
    docstring): ``Fx`` (ny, nx+1) eastward through the x-faces, ``Fy`` (ny+1, nx) northward
    through the y-faces, zero on every bank face and on the water not joined to a section.
    ``cell_weight`` ``[iy, ix]`` (default 1 on water): a face's conductance is the harmonic mean
    of its two cells' (e.g. depth for a depth-weighted flow). Sparse: one unknown per water
    cell joined to a section (scipy's direct solver; why direct: the cell balances then hold to
    rounding, which an iterative solver gives only to its tolerance)."""
    water = np.asarray(water, dtype=bool)
    ny, nx = water.shape
    faces, sx, sy = section_faces(water, grid, sections)
    w = np.where(water, 1.0 if cell_weight is None else cell_weight, 0.0).astype(np.float64)
    labels, _ = ndimage.label(water)  # 4-connected: the stencil's connectivity
    # boundary inflow per face: outflow_share spread over the section's face length
    bx = np.zeros(sx.shape)
    by = np.zeros(sy.shape)
    net: dict[int, float] = {}
    for s in sections:
        fx, fy = faces[s.name]
        length = fx.sum() * grid.dy + fy.sum() * grid.dx
        bx[fx] = s.outflow_share * grid.dy / length * sx[fx]   # eastward discharge through the face
        by[fy] = s.outflow_share * grid.dx / length * sy[fy]
        jj, ii = np.nonzero(fx)
        cells = set(labels[jj, np.where(sx[fx] > 0, ii - 1, ii)].tolist())
        jj, ii = np.nonzero(fy)
        cells |= set(labels[np.where(sy[fy] > 0, jj - 1, jj), ii].tolist())
        if len(cells) != 1:
            raise ValueError(f"synthetic.sections.{s.name}: its open faces border {len(cells)} separate waters "
                             "(a finer synthetic.model_resolution_m joins them)")
        c = cells.pop()
        net[c] = net.get(c, 0.0) + s.outflow_share
    for c, q in net.items():
        if abs(q) > 1e-9:
            raise ValueError(f"synthetic.sections: the shares of the sections on one connected water sum to {q:g}, "
                             "not 0 (a section is cut off from the others at this synthetic.model_resolution_m)")
    active = np.isin(labels, list(net))
    idx = np.full(water.shape, -1, dtype=np.int64)
    n = int(active.sum())
    idx[active] = np.arange(n)
    # interior faces between two active cells: conductance = harmonic mean weight × length / spacing
    ax = active[:, :-1] & active[:, 1:]
    ay = active[:-1, :] & active[1:, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(ax, 2 * w[:, :-1] * w[:, 1:] / (w[:, :-1] + w[:, 1:]), 0.0) * (grid.dy / grid.dx)
        ty = np.where(ay, 2 * w[:-1, :] * w[1:, :] / (w[:-1, :] + w[1:, :]), 0.0) * (grid.dx / grid.dy)
    ia, ib = idx[:, :-1][ax], idx[:, 1:][ax]
    ja, jb = idx[:-1, :][ay], idx[1:, :][ay]
    t_x, t_y = tx[ax], ty[ay]
    a_i = np.concatenate([ia, ib, ia, ib, ja, jb, ja, jb])
    a_j = np.concatenate([ia, ib, ib, ia, ja, jb, jb, ja])
    a_v = np.concatenate([t_x, t_x, -t_x, -t_x, t_y, t_y, -t_y, -t_y])
    # cell balance: Σ_faces (discharge out) = 0; out through an interior face = T (φ_c − φ_n)
    rhs = np.zeros(n)
    # a boundary face's eastward discharge leaves the cell west of it (+) or enters the one east (−)
    jj, ii = np.nonzero(bx)
    west = sx[jj, ii] > 0
    cells = np.where(west, idx[jj, ii - 1], idx[jj, np.minimum(ii, nx - 1)])
    np.add.at(rhs, cells, -np.where(west, bx[jj, ii], -bx[jj, ii]))
    jj, ii = np.nonzero(by)
    south = sy[jj, ii] > 0
    cells = np.where(south, idx[jj - 1, ii], idx[np.minimum(jj, ny - 1), ii])
    np.add.at(rhs, cells, -np.where(south, by[jj, ii], -by[jj, ii]))
    A = sp.csr_matrix((a_v, (a_i, a_j)), shape=(n, n))
    # φ is fixed up to a constant per connected water: pin one cell of each (its row is implied
    # by the others, since the shares on that water sum to zero)
    pins = np.array([idx[tuple(np.argwhere(labels == c)[0])] for c in net], dtype=np.int64)
    keep = np.ones(n, dtype=bool)
    keep[pins] = False
    phi = np.zeros(n)
    if keep.any():
        Ak = A[keep][:, keep].tocsc()
        phi[keep] = spla.spsolve(Ak, rhs[keep])
    pf = np.zeros(water.shape)
    pf[active] = phi[idx[active]]
    Fx = bx.copy()
    Fy = by.copy()
    Fx[:, 1:-1] += np.where(ax, tx * (pf[:, :-1] - pf[:, 1:]), 0.0)
    Fy[1:-1, :] += np.where(ay, ty * (pf[:-1, :] - pf[1:, :]), 0.0)
    return Fx, Fy


def potential_velocity(water: np.ndarray, grid: Grid, sections, depth_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Cell-centre (u, v) in m/s per unit Q_total of the network's potential flow, ``[iy, ix]``
    y up, NaN on land, 0 on water joined to no section: the mean of each cell's two face
    velocities (face discharge / (depth · face length)), as :func:`face_velocity`'s field."""
    Fx, Fy = potential_faces(water, grid, sections)
    U = Fx / (grid.dy * depth_m)
    V = Fy / (grid.dx * depth_m)
    u = 0.5 * (U[:, :-1] + U[:, 1:])
    v = 0.5 * (V[:-1, :] + V[1:, :])
    u[~water] = np.nan
    v[~water] = np.nan
    return u, v


def model_grid(region, resolution: float | None = None) -> Grid:
    """The synthetic model's grid at the model resolution: the region's bounds plus one model
    cell on every side. Why the margin: like a real model, the domain is larger than the region
    it serves, so a solve cell in the region's outermost half model cell still has wet model
    cells on both sides to interpolate from (without it, a fine cell at a bank corner of an open
    section had only dry model neighbours: NaN at 2 and 2.5 m on the real junction)."""
    res = resolution if resolution is not None else region.synthetic.model_resolution_m
    if region.bounds is None:
        return region_grid(region, res)
    xmin, ymin, xmax, ymax = region.bounds
    return Grid.from_bounds((xmin - res, ymin - res, xmax + res, ymax + res), res, region.crs)


def model_water(region, grid: Grid) -> np.ndarray:
    """Water cells of the model (cell-centre semantics), ``[iy, ix]`` y up."""
    return rasterize_gdf(read_layer(region.layers_path, region.water_layer, grid.crs), grid, all_touched=False)


def forecast_times(region, date, hours=(-2, 26), step_s: int = 3600) -> np.ndarray:
    """Output times (int64 s since 1970 UTC): local day start + hours[0] .. + hours[1], every step_s."""
    if not (isinstance(step_s, int) and step_s > 0):
        raise ValueError(f"step_s must be a positive integer number of seconds, got {step_s!r}")
    h0, h1 = hours
    if not h1 > h0:
        raise ValueError(f"hours must be (start, end) with end > start, got {hours!r}")
    start, _ = day_window(date, region.timezone)
    t0 = int(start.timestamp()) + int(round(h0 * 3600))
    t1 = int(start.timestamp()) + int(round(h1 * 3600))
    return np.arange(t0, t1 + 1, step_s, dtype=np.int64)


def unit_field(region, date, *, resolution=None, hours=(-2, 26), step_s=3600):
    """(grid, water, times_s, q, u1, v1): Q_total (m³/s) at the output times and the field per
    unit Q_total (m/s, ``[iy, ix]`` y up, NaN on land); the forecast is ``q[k] · (u1, v1)``."""
    if region.synthetic is None:
        raise ValueError(f"region {region.region_id!r} has no 'synthetic' settings; cannot generate a forecast")
    s = region.synthetic
    grid = model_grid(region, resolution)
    water = model_water(region, grid)
    if s.flow == "potential":
        u1, v1 = potential_velocity(water, grid, s.sections, s.depth_m)
    else:
        psi = streamfunction(water, grid, s.sections)
        u1, v1 = unit_velocity(psi, grid, s.depth_m, water)
    times = forecast_times(region, date, hours, step_s)
    return grid, water, times, discharge(s, times), u1, v1


def simulate(region, date, *, resolution=None, hours=(-2, 26), step_s=3600):
    """(grid, water, times_s, u, v): u, v float64 (time, iy, ix) y up, m/s, NaN on land."""
    grid, water, times, q, u1, v1 = unit_field(region, date, resolution=resolution, hours=hours, step_s=step_s)
    q = q[:, None, None]
    return grid, water, times, q * u1, q * v1


def _scaled_float32(q, field) -> np.ndarray:
    """``q[k] · field`` as float32 (time, iy, ix), one time at a time: the same numbers as
    casting the float64 product, without holding the float64 stack (0.6 GB per component
    for a day of the Delta network at 20 m)."""
    out = np.empty((len(q), *field.shape), dtype=np.float32)
    for k, qk in enumerate(q):
        out[k] = qk * field
    return out


def write_forecast(region, date, path, *, resolution=None, hours=(-2, 26), step_s=3600,
                   format: str = "cf_grid") -> Path:
    """Write the synthetic forecast for local day ``date`` to ``path`` (atomic) and return it.

    ``cf_grid``: dims (time, y, x), **y descending** (north-up), x/y in metres, time in
    "seconds since 1970-01-01T00:00:00Z", u/v float32 m s-1 with NaN fill on land, a ``crs``
    grid-mapping variable. ``ugrid``: the same water cells as a UGRID quad mesh (u/v on faces).
    Content depends only on the inputs (no wall-clock time)."""
    if format not in ("cf_grid", "ugrid"):
        raise ValueError(f"format must be 'cf_grid' or 'ugrid', got {format!r}")
    grid, water, times, q, u1, v1 = unit_field(region, date, resolution=resolution, hours=hours, step_s=step_s)
    s = region.synthetic
    time = xr.DataArray(times, dims="time", attrs={
        "standard_name": "time", "long_name": "time", "axis": "T",
        "units": "seconds since 1970-01-01T00:00:00Z", "calendar": "standard"})
    common = {"units": "m s-1", "grid_mapping": "crs"}
    gattrs = {
        "Conventions": "CF-1.8" + (" UGRID-1.0" if format == "ugrid" else ""),
        "title": f"Synthetic depth-averaged tidal flow, {region.name}",
        "source": SOURCE,
        "institution": "driftnav (synthetic; stands in for the REALM Delta model)",
        "references": "Weekly et al., IEEE Trans. Robotics 2014 (REALM flow fields)",
        "synthetic": "true",
        "comment": "streamfunction flow through the region's water polygon, M2+S2 tidal modulation",
        "region_id": region.region_id,
        "forecast_date": str(date),
        "depth_m": float(s.depth_m),
        "river_discharge_m3s": float(s.river_discharge_m3s),
        "section_outflow_shares": ", ".join(f"{x.name}={x.outflow_share:g}" for x in s.sections),
    }
    crs = grid.crs_variable()
    if format == "cf_grid":
        x = xr.DataArray(grid.x, dims="x", attrs={"standard_name": "projection_x_coordinate", "units": "m", "axis": "X"})
        y = xr.DataArray(grid.y[::-1], dims="y", attrs={"standard_name": "projection_y_coordinate", "units": "m", "axis": "Y"})
        ds = xr.Dataset(
            {"u": (("time", "y", "x"), _scaled_float32(q, grid.to_raster(u1)),
                   {**common, "standard_name": "eastward_sea_water_velocity", "long_name": "depth-averaged eastward velocity"}),
             "v": (("time", "y", "x"), _scaled_float32(q, grid.to_raster(v1)),
                   {**common, "standard_name": "northward_sea_water_velocity", "long_name": "depth-averaged northward velocity"}),
             "crs": crs},
            coords={"time": time, "y": y, "x": x}, attrs=gattrs)
    else:
        jj, ii = np.nonzero(water)
        ds = _ugrid_dataset(grid, water, _scaled_float32(q, u1[jj, ii]), _scaled_float32(q, v1[jj, ii]),
                            time, crs, gattrs, common)
    enc = {name: {"_FillValue": np.float32(np.nan), "zlib": True, "complevel": 4} for name in ("u", "v")}
    enc["time"] = {"dtype": "int64", "_FillValue": None}
    for c in ("x", "y", "node_x", "node_y", "face_x", "face_y"):
        if c in ds.variables:
            enc[c] = {"_FillValue": None}
    return _atomic_netcdf(ds, Path(path), enc)


def _ugrid_dataset(grid, water, u, v, time, crs, gattrs, common):
    """The UGRID quad mesh of the water cells; ``u``, ``v`` float32 (time, face) in the order of
    ``np.nonzero(water)``."""
    ny, nx = grid.shape
    jj, ii = np.nonzero(water)
    corner_id = np.full((ny + 1, nx + 1), -1, dtype=np.int64)
    used = np.zeros((ny + 1, nx + 1), dtype=bool)
    for dj, di in ((0, 0), (0, 1), (1, 1), (1, 0)):
        used[jj + dj, ii + di] = True
    J, I = np.nonzero(used)
    corner_id[J, I] = np.arange(J.size)
    faces = np.stack([corner_id[jj, ii], corner_id[jj, ii + 1], corner_id[jj + 1, ii + 1], corner_id[jj + 1, ii]], axis=1)
    attrs_u = {**common, "mesh": "mesh", "location": "face", "coordinates": "face_x face_y"}
    return xr.Dataset(
        {"mesh": ((), np.int32(0), {"cf_role": "mesh_topology", "topology_dimension": 2,
                                    "node_coordinates": "node_x node_y", "face_node_connectivity": "face_nodes",
                                    "face_coordinates": "face_x face_y", "face_dimension": "nMesh_face"}),
         "face_nodes": (("nMesh_face", "nMax_face_nodes"), faces.astype(np.int32),
                        {"cf_role": "face_node_connectivity", "start_index": np.int32(0)}),
         "u": (("time", "nMesh_face"), u, {**attrs_u, "standard_name": "eastward_sea_water_velocity"}),
         "v": (("time", "nMesh_face"), v,
               {**attrs_u, "standard_name": "northward_sea_water_velocity"}),
         "crs": crs},
        coords={"time": time,
                "node_x": ("nMesh_node", grid.x0 + I * grid.dx, {"standard_name": "projection_x_coordinate", "units": "m"}),
                "node_y": ("nMesh_node", grid.y0 + J * grid.dy, {"standard_name": "projection_y_coordinate", "units": "m"}),
                "face_x": ("nMesh_face", grid.x[ii], {"standard_name": "projection_x_coordinate", "units": "m"}),
                "face_y": ("nMesh_face", grid.y[jj], {"standard_name": "projection_y_coordinate", "units": "m"})},
        attrs=gattrs)


def _atomic_netcdf(ds, path: Path, encoding: dict) -> Path:
    with atomic_output(path, ".nc.part") as tmp, NETCDF_LOCK:
        ds.to_netcdf(tmp, engine="netcdf4", format="NETCDF4", encoding=encoding)
    return path
