"""Open boundaries and wind stress of the ANUGA model, written here where ANUGA's own fall short.

- :class:`DischargeBoundary`: a river discharge Q(t) (m³/s, + = into the domain, may reverse)
  through one open section. Why not ANUGA's: ``Inflow_boundary`` is marked work in progress in
  its source, and ``Inlet_operator`` adds the water inside the domain behind a wall, which with a
  reversing (tidal) discharge drove 9 m/s in the strip behind it. Here the section is a real open
  boundary: the ghost state carries the prescribed normal velocity, shared across the section in
  proportion to the Manning conveyance of each edge (h^{5/3}: shallow margins carry less), and
  its depth follows from the Riemann invariant leaving the domain (u_n + 2√(gh) of the interior),
  so the condition is well posed for inflow and outflow alike (subcritical: one characteristic
  is imposed, the other leaves).
- :class:`TideBoundary`: the harmonic stage plus the friction head of the channel's continuation
  beyond the region (normal momentum from the interior, no tangential momentum).
- :class:`WindStress`: τ = ρ_a C_d |W| W on the water (Wu 1982 drag, C_d = (0.8 + 0.065 |W|)·10⁻³).
  Why not ``anuga.Wind_stress_operator``: its constant uses ρ_a = 1.2e-3 (g/cm³) against
  ρ_w = 1023 (kg/m³), so its stress is ~1000× too weak (docs/hydro.md has the measured set-up).

Units: m, m/s, m³/s, s; the wind is given as the vector it blows TOWARD (east, north) in m/s.

The two boundaries' ghost states are numba kernels (``_discharge_ghost``, ``_tide_ghost``): ANUGA
calls a Python boundary every step, and the same formulas in numpy on a section's ~30 edges were
~20 small-array calls per boundary, 21 % of a 20 m day's wall time (serial, so it also capped
what OpenMP's second thread gave).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# ANUGA (compiled, ~1 s): this module is the model's forcing, imported only where a model runs
from anuga.abstract_2d_finite_volumes.generic_boundary_conditions import Boundary
from anuga.operators.base_operator import Operator

G = 9.81  # m/s², ANUGA's gravity
RHO_AIR = 1.2  # kg/m³
RHO_WATER = 1000.0  # kg/m³ (fresh river water)
H_DRY = 0.01  # m: thinner water takes no forcing


def drag_coefficient(speed_m_s: float) -> float:
    """Wind drag coefficient at 10 m (Wu 1982), dimensionless."""
    return (0.8 + 0.065 * speed_m_s) * 1e-3


def wind_stress(wind_east: float, wind_north: float) -> tuple[float, float]:
    """Surface stress (Pa) of a 10 m wind blowing toward (east, north) m/s."""
    w = math.hypot(wind_east, wind_north)
    c = RHO_AIR * drag_coefficient(w) * w
    return c * wind_east, c * wind_north


def _segment_geometry(boundary, domain, segment_edges):
    """(ids, triangle, edge, normal x, normal y, edge length) of a boundary segment, computed on
    the first call and kept (the mesh does not move; this is most of a Python boundary's cost)."""
    geom = getattr(boundary, "_geom", None)
    if geom is None or geom[0] is not segment_edges:
        ids = np.asarray(segment_edges)
        vol, edge = domain.boundary_cells[ids], domain.boundary_edges[ids]
        geom = (segment_edges, ids, vol, edge, domain.normals[vol, 2 * edge].copy(),
                domain.normals[vol, 2 * edge + 1].copy(), domain.edgelengths[vol, edge].copy())
        boundary._geom = geom
    return geom[1:]


class SegmentBoundary(Boundary):
    """An open boundary applied to its whole segment of edges at once (``evaluate_segment``:
    the section's edges share one discharge or one stage); ANUGA calls that form whenever a
    boundary defines it, so the per-edge ``evaluate`` never runs."""

    def __init__(self, domain):
        Boundary.__init__(self)
        self.domain = domain

    def __repr__(self):
        return type(self).__name__

    def evaluate(self, vol_id=None, edge_id=None):  # pragma: no cover - ANUGA calls the segment form
        raise NotImplementedError(f"{type(self).__name__} is applied per segment (evaluate_segment)")


class DischargeBoundary(SegmentBoundary):
    """Prescribed discharge ``q_of_t(t)`` (m³/s into the domain; t = model time, s) through the
    boundary edges tagged for one section (see the module docstring)."""

    def __init__(self, domain, q_of_t):
        super().__init__(domain)
        self.q_of_t = q_of_t

    def evaluate_segment(self, domain, segment_edges):
        if segment_edges is None or len(segment_edges) == 0:
            return
        ids, vol, edge, n1, n2, length = _segment_geometry(self, domain, segment_edges)
        q = domain.quantities
        _discharge_ghost(q["stage"].edge_values, q["elevation"].edge_values, q["xmomentum"].edge_values,
                         q["ymomentum"].edge_values, vol, edge, n1, n2, length,
                         float(self.q_of_t(domain.get_time())), ids, q["stage"].boundary_values,
                         q["xmomentum"].boundary_values, q["ymomentum"].boundary_values)


@njit(cache=True)
def _discharge_ghost(stage_e, elev_e, xmom_e, ymom_e, vol, edge, n1, n2, length, q_in, ids,
                     stage_b, xmom_b, ymom_b):
    """DischargeBoundary's ghost state, in place: ``q_in`` m³/s into the domain shared by the
    Manning conveyance h^{5/3}·dl of each edge; the ghost depth from the interior's outgoing
    invariant u_n + 2√(gh); no tangential momentum on inflow (module docstring)."""
    n = vol.size
    h, conv = np.empty(n), np.empty(n)
    total = 0.0
    for k in range(n):
        h[k] = max(stage_e[vol[k], edge[k]] - elev_e[vol[k], edge[k]], 0.0)
        conv[k] = h[k] ** (5.0 / 3.0)
        total += conv[k] * length[k]
    for k in range(n):
        z = elev_e[vol[k], edge[k]]
        qx, qy = xmom_e[vol[k], edge[k]], ymom_e[vol[k], edge[k]]
        un_i = ut_i = un_b = 0.0
        if h[k] > H_DRY:
            un_i = (n1[k] * qx + n2[k] * qy) / h[k]  # interior outward normal velocity
            ut_i = (-n2[k] * qx + n1[k] * qy) / h[k]
            q_edge = q_in * conv[k] / total if total > 0 else 0.0  # m²/s inward
            un_b = -q_edge / h[k]
        r_out = un_i + 2.0 * math.sqrt(G * h[k])  # the invariant leaving through the boundary
        h_b = max((r_out - un_b) / 2.0, 0.0) ** 2 / G
        ut_b = 0.0 if un_b < 0.0 else ut_i  # inflow brings no tangential momentum
        stage_b[ids[k]] = z + h_b
        xmom_b[ids[k]] = h_b * (un_b * n1[k] - ut_b * n2[k])
        ymom_b[ids[k]] = h_b * (un_b * n2[k] + ut_b * n1[k])


class TideBoundary(SegmentBoundary):
    """Stage at an outflow section: the tide ``stage_of_t(t)`` (m; t = model time, s) plus the
    friction head of the channel's continuation beyond the region, ``r · Q|Q|`` with
    ``r = n² L / (A² R^{4/3})`` (Manning over ``continuation_m`` = L metres of the section's own
    shape: A = Σ h·dl, R = A / Σ dl from the boundary edges, Q the discharge leaving through
    them). Normal momentum comes from the interior, tangential momentum is zero.

    Why the continuation: a fork's split is set by the channels downstream, not by the few
    hundred metres inside the region (with both outlets at one stage the short reaches' head
    losses are millimetres, junction losses win and the Georgiana took ~5 % instead of 25 %);
    and a stage that yields to the discharge absorbs the seiches a fixed stage would reflect.
    ``continuation_m = 0`` is a plain stage boundary (ANUGA's
    ``Transmissive_n_momentum_zero_t_momentum_set_stage_boundary``)."""

    def __init__(self, domain, stage_of_t, *, continuation_m: float = 0.0, friction_n: float = 0.025):
        super().__init__(domain)
        self.stage_of_t = stage_of_t
        self.length = float(continuation_m)
        self.n = float(friction_n)
        self.last_discharge = 0.0


    def evaluate_segment(self, domain, segment_edges):
        if segment_edges is None or len(segment_edges) == 0:
            return
        ids, vol, edge, n1, n2, length = _segment_geometry(self, domain, segment_edges)
        q = domain.quantities
        self.last_discharge = _tide_ghost(
            q["stage"].edge_values, q["elevation"].edge_values, q["xmomentum"].edge_values,
            q["ymomentum"].edge_values, vol, edge, n1, n2, length, float(self.stage_of_t(domain.get_time())),
            self.n, self.length, ids, q["stage"].boundary_values, q["xmomentum"].boundary_values,
            q["ymomentum"].boundary_values)


@njit(cache=True)
def _tide_ghost(stage_e, elev_e, xmom_e, ymom_e, vol, edge, n1, n2, length, eta_tide, friction_n,
                continuation_m, ids, stage_b, xmom_b, ymom_b):
    """TideBoundary's ghost state, in place: stage = the tide ``eta_tide`` (m) plus the
    continuation's friction head r·Q|Q|, interior normal momentum (scaled down where the ghost is
    shallower), no tangential momentum. Returns Q, the discharge leaving (m³/s; 0 without a
    continuation)."""
    n = vol.size
    h, qn = np.empty(n), np.empty(n)
    area = q = dl = 0.0
    for k in range(n):
        h[k] = max(stage_e[vol[k], edge[k]] - elev_e[vol[k], edge[k]], 0.0)
        qn[k] = n1[k] * xmom_e[vol[k], edge[k]] + n2[k] * ymom_e[vol[k], edge[k]]  # outward m²/s
        area += h[k] * length[k]
        q += qn[k] * length[k]
        dl += length[k]
    eta = eta_tide
    if continuation_m > 0:
        if area > 0:
            radius = area / dl
            eta += friction_n ** 2 * continuation_m * q * abs(q) / (area ** 2 * radius ** (4.0 / 3.0))
    else:
        q = 0.0
    for k in range(n):
        h_b = max(eta - elev_e[vol[k], edge[k]], 0.0)
        scale = min(h_b / h[k], 1.0) if h[k] > H_DRY else 0.0
        stage_b[ids[k]] = eta
        xmom_b[ids[k]] = qn[k] * scale * n1[k]
        ymom_b[ids[k]] = qn[k] * scale * n2[k]
    return q


class WindStress(Operator):
    """Adds τ/ρ_w · dt (m²/s) to the momentum of every wet triangle each step; ``wind`` =
    (east, north) m/s it blows toward, uniform and steady over the domain."""

    def __init__(self, domain, wind_east: float, wind_north: float):
        Operator.__init__(self, domain, description="wind stress (driftnav)")
        tx, ty = wind_stress(wind_east, wind_north)
        self.ax, self.ay = tx / RHO_WATER, ty / RHO_WATER  # m²/s²
        self.xmom = domain.quantities["xmomentum"].centroid_values
        self.ymom = domain.quantities["ymomentum"].centroid_values

    def __call__(self):
        dt = self.domain.get_timestep()
        wet = self.height_c > H_DRY
        self.xmom[wet] += dt * self.ax
        self.ymom[wet] += dt * self.ay

    def parallel_safe(self):
        return True

    def statistics(self):
        return f"WindStress: {self.ax * RHO_WATER:.4g}, {self.ay * RHO_WATER:.4g} Pa"

    def timestepping_statistics(self):
        return self.statistics()
