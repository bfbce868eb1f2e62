"""The analysis: forecast (background) + passive velocities -> a physical correction of the flow.

What is corrected, and why this estimator (docs/assimilation.md has the long version):

The correction is a *velocity streamfunction* chi (m²/s, on cell corners; the synthetic
forecast's volume streamfunction psi over depth) and the corrected flow is
``u = u_b + s(t) * mu_x delta_y chi``, ``v = v_b - s(t) * mu_y delta_x chi`` — the forecast
generator's own corner stencil. So, by construction and whatever the data:

- divergence-free: the corner-box divergence of that stencil is identically zero;
- no flow through banks: chi is one constant along every bank (each land component);
- within water: the correction lives on corners touching water, cell values are NaN on land.

chi = chi_smooth + sum_b beta_b phi_b: phi_b is the potential flow with chi = 1 on bank b and 0
on the other banks (the branch split / discharge between banks — the synthetic generator's
degrees of freedom), and chi_smooth is 0 on every bank (eddies, a shifted jet, an along-channel
perturbation). Prior: beta_b ~ N(0, (sigma_split * F)^2), F = the background's largest bank
value, and chi_smooth Gaussian with the Matérn precision tau (kappa² + K)² where K is the graph
Laplacian of the water corners (the SPDE form of a Matérn field, Lindgren et al. 2011): a
diffusion on the water mask, so the covariance follows the channels and nothing correlates
across land. kappa = sqrt(8) / length_m; tau so that the prior velocity std is sigma_u_ms.
3D-Var with that B is a sparse linear solve (B^-1 + H^T R^-1 H) x = H^T R^-1 d: ~10^4 unknowns
in well under a second, no ensemble to tune, and the answer is the optimal interpolation.

Time: the model error of a tidal forecast scales with its flow (a wrong split moves a share of
whatever discharge there is, and reverses with it), so one chi per day is estimated with
s(t) = <u_b(t), u_ref> / <u_ref, u_ref>, u_ref = the background at its strongest flow; the
analysis at every forecast step (and so at each tide phase) is u_b(t) + s(t) curl chi, and the
next day's forecast is corrected with its own s(t) against the same u_ref.

What the drifters measure that is not water, and what the forecast gets wrong in time: the
leeway l = alpha W_f + delta (:mod:`tasks.assimilate.windage`, W_f the shore's wind forecast) is
three more unknowns of the same solve; a tide timing error (no chi represents it: it is in
quadrature with s(t)) is a shift Δ of the background, u_b(t - Δ). Δ and the prior's length,
velocity std and representativeness error are chosen by maximum (type-II) likelihood of the
data, from the same sparse factorisations. :func:`kfold_scores` scores the analysis on drifters
it did not fit (k-fold by drifter), the input of the quality gate (:mod:`tasks.assimilate.gate`).

Units: metres (region CRS), m/s, seconds, UTC; arrays ``[iy, ix]`` with y up, corners
``[J, I]`` at (x0 + I dx, y0 + J dy).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import numpy as np
import pandas as pd
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy import ndimage

from tasks.assimilate import gate, windage
from tasks.assimilate.windage import LeewaySettings, WindForecast
from tasks.grid import Grid


@dataclass(frozen=True)
class AnalysisSettings:
    """Prior, observation-error, leeway, timing and scoring settings (units in the names).

    ``sigma_repr_ms``: error of a superobservation as a point value of the gridded flow (sub-grid
    eddies, turbulence). With ``tune`` the prior's ``length_m`` and ``sigma_u_ms``, ``sigma_repr_ms``
    and the forecast's time shift are chosen by maximum (type-II) likelihood of the observations,
    coordinate-wise over the grids below (the values above are the starting point); without it
    they are used as given, with the shift ``time_shift_min``. ``wind``/``leeway``: the shore's
    wind forecast and the leeway priors (:mod:`tasks.assimilate.windage`); ``estimate_leeway``
    False removes ``leeway.alpha0`` x the forecast wind instead of estimating it. ``folds``: k of
    the k-fold by drifter that scores the analysis on drifters it did not fit (the gate's input),
    on along-track means over ``heldout_block_s``.

    ``sigma_u_by``: how the prior velocity std is chosen with ``tune``: ``"space_cv"`` (default)
    by the held-out skill on blocks of channel the fit did not see (:meth:`_Problem.space_score`,
    ``space_block_m`` square tiles dealt into 4 folds like a chequerboard), ``"likelihood"`` by
    maximum likelihood like the others. Why not the likelihood: drifters sample a few lines of the
    channel, revisited by the next release; the likelihood (and a score that holds out drifters
    only) rewards structure along those lines that does not hold a few tens of metres across the
    channel, where the correction is applied too (docs/benchmarks.md, twin in the 80 m ANUGA
    world: sigma_u 0.1 m/s by likelihood made the day-1 field worse than the forecast near the
    tracks while halving the error on them)."""

    length_m: float = 600.0
    sigma_u_ms: float = 0.25
    sigma_split: float = 0.5
    sigma_repr_ms: float = 0.03
    prior_samples: int = 6
    seed: int = 0
    wind: WindForecast = field(default_factory=WindForecast)
    leeway: LeewaySettings = field(default_factory=LeewaySettings)
    estimate_leeway: bool = True
    tune: bool = True
    time_shift_min: float = 0.0
    shift_grid_min: tuple = (-60.0, -40.0, -20.0, 0.0, 20.0, 40.0, 60.0)
    length_grid_m: tuple = (300.0, 600.0, 1200.0, 2400.0, 4800.0, 9600.0)
    sigma_u_grid_ms: tuple = (0.0125, 0.025, 0.05, 0.1, 0.2, 0.4)
    sigma_repr_grid_ms: tuple = (0.0, 0.005, 0.01, 0.02, 0.04, 0.08)
    folds: int = 5
    heldout_block_s: float = 300.0
    sigma_u_by: str = "space_cv"
    space_block_m: float = 300.0


@dataclass
class Basis:
    """The correction's degrees of freedom on one grid and water mask (see module docstring)."""

    grid: Grid
    water: np.ndarray  # [iy, ix] bool
    free: np.ndarray  # flat corner indices of chi_smooth's unknowns
    banks: list  # land component labels with a beta (all but the gauge bank)
    gauge: int
    phi: np.ndarray  # (n_corners, n_banks) potential-flow basis
    K_free: sp.csr_matrix  # Laplacian on free corners (Dirichlet 0 on banks), 1/m²
    Su: sp.csr_matrix  # (n_cells, n_corners): cell-centre u of a corner field
    Sv: sp.csr_matrix
    corner_shape: tuple = field(default=(0, 0))


def _stencils(grid: Grid):
    """Sparse cell-centre curl stencils: u = (c[J+1,I] + c[J+1,I+1] - c[J,I] - c[J,I+1]) / 2dy,
    v = -(c[J,I+1] + c[J+1,I+1] - c[J,I] - c[J+1,I]) / 2dx (synthetic.unit_velocity)."""
    ny, nx = grid.shape
    nc = (ny + 1) * (nx + 1)
    iy, ix = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    cell = (iy * nx + ix).ravel()
    c = lambda J, I: ((J) * (nx + 1) + (I)).ravel()  # noqa: E731
    sw, se, nw, ne = c(iy, ix), c(iy, ix + 1), c(iy + 1, ix), c(iy + 1, ix + 1)
    rows = np.concatenate([cell] * 4)
    ku = 1.0 / (2.0 * grid.dy)
    kv = 1.0 / (2.0 * grid.dx)
    Su = sp.csr_matrix((np.concatenate([np.full(cell.size, ku)] * 2 + [np.full(cell.size, -ku)] * 2),
                        (rows, np.concatenate([nw, ne, sw, se]))), shape=(ny * nx, nc))
    Sv = sp.csr_matrix((np.concatenate([np.full(cell.size, -kv)] * 2 + [np.full(cell.size, kv)] * 2),
                        (rows, np.concatenate([se, ne, sw, nw]))), shape=(ny * nx, nc))
    return Su, Sv


def build_basis(water: np.ndarray, grid: Grid) -> Basis:
    """Corner graph of the water, its banks, the potential-flow basis phi_b and the stencils."""
    water = np.asarray(water, dtype=bool)
    ny, nx = water.shape
    if water.sum() < 4:
        raise ValueError("the forecast has fewer than 4 water cells: nothing to correct")
    labels, _ = ndimage.label(~water, structure=np.ones((3, 3), dtype=int))
    pad = np.full((ny + 2, nx + 2), -1, dtype=np.int64)
    pad[1:-1, 1:-1] = labels
    around = np.stack([pad[:-1, :-1], pad[:-1, 1:], pad[1:, :-1], pad[1:, 1:]])
    touches = (around == 0).any(axis=0)
    comp = np.where(touches, around.max(axis=0), 0)  # land label of a bank corner, 0 = free
    comp[comp < 0] = 0
    flat_comp = comp.ravel()
    active = touches.ravel()
    bank = active & (flat_comp > 0)
    freeflag = active & ~bank
    nc = (ny + 1) * (nx + 1)
    # graph Laplacian over corner edges bordering water (weights as synthetic.streamfunction)
    wet = np.pad(water, 1).astype(np.float64)
    wx = 0.5 * (wet[:-1, 1:-1] + wet[1:, 1:-1]) * (grid.dy / grid.dx)  # (ny+1, nx)
    wy = 0.5 * (wet[1:-1, :-1] + wet[1:-1, 1:]) * (grid.dx / grid.dy)  # (ny, nx+1)
    J, I = np.meshgrid(np.arange(ny + 1), np.arange(nx), indexing="ij")
    a1, b1 = (J * (nx + 1) + I).ravel(), (J * (nx + 1) + I + 1).ravel()
    J, I = np.meshgrid(np.arange(ny), np.arange(nx + 1), indexing="ij")
    a2, b2 = (J * (nx + 1) + I).ravel(), ((J + 1) * (nx + 1) + I).ravel()
    a, b, w = np.concatenate([a1, a2]), np.concatenate([b1, b2]), np.concatenate([wx.ravel(), wy.ravel()])
    use = w > 0
    a, b, w = a[use], b[use], w[use] / (grid.dx * grid.dy)
    W = sp.coo_matrix((np.concatenate([w, w]), (np.concatenate([a, b]), np.concatenate([b, a]))), shape=(nc, nc)).tocsr()
    K = sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W  # Laplacian (positive semi-definite)
    free = np.flatnonzero(freeflag)
    K_ff = K[free][:, free].tocsc()
    comps, counts = np.unique(flat_comp[bank], return_counts=True)
    gauge = int(comps[np.argmax(counts)])
    banks = [int(c) for c in comps if c != gauge]
    phi = np.zeros((nc, len(banks)))
    if banks:
        K_fb = K[free]
        lu = spla.splu(K_ff)
        for k, c in enumerate(banks):
            fixed = (bank & (flat_comp == c)).astype(np.float64)
            phi[:, k] = fixed
            phi[free, k] = lu.solve(-(K_fb @ fixed))
    Su, Sv = _stencils(grid)
    return Basis(grid, water, free, banks, gauge, phi, K_ff.tocsr(), Su, Sv, (ny + 1, nx + 1))


def curl_cells(chi_flat: np.ndarray, basis: Basis):
    """Cell-centre (u, v) m/s of a corner field chi (m²/s), NaN on land, ``[iy, ix]``."""
    ny, nx = basis.grid.shape
    u = (basis.Su @ chi_flat).reshape(ny, nx)
    v = (basis.Sv @ chi_flat).reshape(ny, nx)
    u[~basis.water] = np.nan
    v[~basis.water] = np.nan
    return u, v


def point_weights(grid: Grid, water: np.ndarray, x, y) -> tuple[sp.csr_matrix, np.ndarray]:
    """(n_points, n_cells) bilinear weights between cell centres, renormalised over water
    cells (the ingest reader's rule); ``ok`` = points with a water neighbour."""
    ny, nx = grid.shape
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    fx = (x - grid.x[0]) / grid.dx
    fy = (y - grid.y[0]) / grid.dy
    i0 = np.floor(fx).astype(np.int64)
    j0 = np.floor(fy).astype(np.int64)
    ax, ay = fx - i0, fy - j0
    rows, cols, vals = [], [], []
    n = x.size
    for dj, di, wgt in ((0, 0, (1 - ax) * (1 - ay)), (0, 1, ax * (1 - ay)), (1, 0, (1 - ax) * ay), (1, 1, ax * ay)):
        jj, ii = j0 + dj, i0 + di
        inside = (jj >= 0) & (jj < ny) & (ii >= 0) & (ii < nx) & np.isfinite(wgt)
        wet = np.zeros(n, dtype=bool)
        wet[inside] = water[jj[inside], ii[inside]]
        m = wet & (wgt > 0)
        rows.append(np.flatnonzero(m)); cols.append((jj * nx + ii)[m]); vals.append(wgt[m])
    Wm = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, ny * nx))
    tot = np.asarray(Wm.sum(axis=1)).ravel()
    ok = tot > 1e-9
    Wm = sp.diags(np.where(ok, 1.0 / np.where(ok, tot, 1.0), 0.0)) @ Wm
    return Wm.tocsr(), ok


def flow_scale(u_b: np.ndarray, v_b: np.ndarray, ref_u: np.ndarray, ref_v: np.ndarray) -> np.ndarray:
    """s(t) = <u_b(t), u_ref> / <u_ref, u_ref> over water cells (dimensionless, signed)."""
    m = np.isfinite(ref_u) & np.isfinite(ref_v)
    den = float(np.sum(ref_u[m] ** 2 + ref_v[m] ** 2))
    if den <= 0:
        raise ValueError("the reference flow is zero everywhere: cannot scale a correction")
    ub = np.where(np.isfinite(u_b), u_b, 0.0)
    vb = np.where(np.isfinite(v_b), v_b, 0.0)
    return (ub[:, m] @ ref_u[m] + vb[:, m] @ ref_v[m]) / den


def reference_flow(u_b: np.ndarray, v_b: np.ndarray):
    """The background at its strongest time step (largest mean squared speed over water)."""
    sp2 = np.nanmean(np.where(np.isfinite(u_b), u_b, 0.0) ** 2 + np.where(np.isfinite(v_b), v_b, 0.0) ** 2, axis=(1, 2))
    k = int(np.argmax(sp2))
    return u_b[k].copy(), v_b[k].copy()


@dataclass
class Analysis:
    """One day's correction: ``chi`` per unit flow scale (corners, m²/s, 0 off water),
    ``ref_u``/``ref_v`` (the reference pattern s is measured against), the scale at the
    forecast times, ``time_shift_s`` (the forecast is read ``time_shift_s`` late: the analysis
    is u_b(t - shift) + s curl chi), ``leeway`` (alpha, delta_e m/s, delta_n m/s) and a
    JSON-able ``info`` (what was used, bank values before/after, held-out scores, the gate)."""

    chi: np.ndarray  # (ny+1, nx+1)
    ref_u: np.ndarray
    ref_v: np.ndarray
    times: np.ndarray  # datetime64[ns] forecast times
    scale: np.ndarray
    info: dict
    time_shift_s: float = 0.0
    leeway: tuple = (0.0, 0.0, 0.0)


def _interp_time(times_ns: np.ndarray, values: np.ndarray, at_ns: np.ndarray) -> np.ndarray:
    return np.interp(at_ns.astype(np.float64), times_ns.astype(np.float64), values)


def background_at(u_b, v_b, times, Wm, obs_times) -> tuple[np.ndarray, np.ndarray]:
    """Background (u, v) at observation points: masked bilinear in space, linear in time."""
    t = np.asarray(times).astype("datetime64[ns]").astype(np.int64)
    q = np.asarray(obs_times).astype("datetime64[ns]").astype(np.int64)
    nt = u_b.shape[0]
    U = np.where(np.isfinite(u_b), u_b, 0.0).reshape(nt, -1)
    V = np.where(np.isfinite(v_b), v_b, 0.0).reshape(nt, -1)
    k = np.clip(np.searchsorted(t, q, side="right") - 1, 0, max(nt - 2, 0))
    if nt == 1:
        a = np.zeros(q.size)
        k1 = k
    else:
        a = np.clip((q - t[k]) / (t[k + 1] - t[k]), 0.0, 1.0)
        k1 = k + 1
    # per observation: two time steps, four cells (Wm rows)
    Wc = Wm.tocoo()
    r, c, w = Wc.row, Wc.col, Wc.data
    ub = np.bincount(r, w * ((1 - a[r]) * U[k[r], c] + a[r] * U[k1[r], c]), minlength=q.size).astype(np.float64)
    vb = np.bincount(r, w * ((1 - a[r]) * V[k[r], c] + a[r] * V[k1[r], c]), minlength=q.size).astype(np.float64)
    return ub, vb


def _unit_prior_variance(A: sp.csc_matrix, basis: Basis, settings: AnalysisSettings) -> float:
    """Mean velocity variance per component over water (m²/s² per unit 1/tau) of chi_smooth ~
    N(0, (A A)^-1): a few samples chi = A^-1 w, w white. tau = this / sigma_u² then gives the
    prior velocity std sigma_u."""
    rng = np.random.default_rng(settings.seed)
    lu = spla.splu(A)
    nc = basis.corner_shape[0] * basis.corner_shape[1]
    acc = []
    for _ in range(max(1, settings.prior_samples)):
        chi = np.zeros(nc)
        chi[basis.free] = lu.solve(rng.standard_normal(A.shape[0]))
        u, v = curl_cells(chi, basis)
        acc.append(float(np.nanmean(u ** 2 + v ** 2) / 2.0))
    return float(np.mean(acc))


def _logdet(lu) -> float:
    """log |det| of a SuperLU factorisation (L has a unit diagonal)."""
    return float(np.sum(np.log(np.abs(lu.U.diagonal()))))


class _Problem:
    """One day's 3D-Var pieces that do not depend on the hyperparameters: the observations
    (rows u then v), the flow operator and innovation per time shift, the leeway columns, and
    per prior length the Matérn operator, its log-determinant and its unit variance."""

    def __init__(self, u_b, v_b, times, basis, Wm, obs_ns, uo, vo, meas2, drifters, settings, F, obs_xy=None):
        self.u_b, self.v_b, self.basis, self.s = u_b, v_b, basis, settings
        self.obs_xy = None if obs_xy is None else np.asarray(obs_xy, dtype=float)  # (n, 2) metres
        self.t_ns = np.asarray(times).astype("datetime64[ns]").astype(np.int64)
        self.ref_u, self.ref_v = reference_flow(u_b, v_b)
        self.scale_f = flow_scale(u_b, v_b, self.ref_u, self.ref_v)
        self.Wm, self.obs_ns, self.uo, self.vo, self.meas2 = Wm, obs_ns, uo, vo, meas2
        self.drifters = drifters
        self.n = len(uo)
        t_s = obs_ns / 1e9
        self.m_lee, self.sd_lee = windage.prior(settings.wind, settings.leeway)
        self.H_lee = windage.columns(t_s, settings.wind)
        self.lee_prior_push = self.H_lee @ self.m_lee  # (2n,) alpha0 x wind forecast
        self.sig_b = settings.sigma_split * F
        self._ops: dict = {}
        self._priors: dict = {}

    def operator(self, shift_s: float):
        """(H (2n, n_corners) sparse, d (2n,)): flow correction -> observations and the
        innovation obs - background, the background read ``shift_s`` late."""
        key = round(float(shift_s), 3)
        if key not in self._ops:
            sh = int(round(shift_s * 1e9))
            tt = (self.t_ns + sh).astype("datetime64[ns]")
            ub, vb = background_at(self.u_b, self.v_b, tt, self.Wm, self.obs_ns.astype("datetime64[ns]"))
            # the scale s moves with the background's own time steps: s(t - shift)
            st = np.interp(self.obs_ns.astype(np.float64), (self.t_ns + sh).astype(np.float64), self.scale_f)
            b = self.basis
            H = sp.vstack([sp.diags(st) @ self.Wm @ b.Su, sp.diags(st) @ self.Wm @ b.Sv]).tocsr()
            self._ops[key] = (H, np.concatenate([self.uo - ub, self.vo - vb]))
        return self._ops[key]

    def prior(self, length_m: float):
        """(A, log det A, unit variance) of the Matérn operator kappa² + K for ``length_m``."""
        key = float(length_m)
        if key not in self._priors:
            A = (sp.identity(len(self.basis.free)) * (8.0 / length_m ** 2) + self.basis.K_free).tocsc()
            self._priors[key] = (A, _logdet(spla.splu(A)), _unit_prior_variance(A, self.basis, self.s))
        return self._priors[key]

    def fit(self, shift_s: float, hyper: tuple, rows: np.ndarray) -> dict:
        """Posterior mean of (chi_smooth, beta, leeway) from observation ``rows`` with
        hyperparameters (length_m, sigma_u_ms, sigma_repr_ms), and the log marginal likelihood
        of those rows (up to the constant): one sparse factorisation."""
        length_m, sigma_u, sigma_repr = hyper
        b = self.basis
        H, d = self.operator(shift_s)
        r2 = np.concatenate([rows, self.n + rows])
        Hr = H[r2]
        dr = d[r2]
        r = self.meas2[r2] + sigma_repr ** 2
        Rinv = sp.diags(1.0 / r)
        Hs = Hr[:, b.free]
        cols = [Hr @ b.phi] if b.banks else []
        prec = [np.full(len(b.banks), 1.0 / self.sig_b ** 2)] if b.banks else []
        if self.s.estimate_leeway:
            cols.append(self.H_lee[r2])
            prec.append(1.0 / self.sd_lee ** 2)
        dprime = dr - self.lee_prior_push[r2]  # innovation less the prior leeway
        A, logdetA, unit_var = self.prior(length_m)
        tau = unit_var / sigma_u ** 2
        Qs = tau * (A @ A)
        top = (Qs + Hs.T @ Rinv @ Hs).tocsc()
        rhs_s = Hs.T @ (dprime / r)
        lu = spla.splu(top)
        nf = len(b.free)
        x1 = lu.solve(rhs_s)
        logdetM = _logdet(lu)
        quad = float(rhs_s @ x1)
        if cols:
            # the few dense unknowns (bank values, leeway) by a Schur complement: the sparse
            # block is factorised once, without the fill dense columns would cause
            Hd = np.hstack(cols)
            Pd = np.concatenate(prec)
            O = np.asarray(Hs.T @ (Hd / r[:, None]))
            X = lu.solve(O)
            S = np.diag(Pd) + Hd.T @ (Hd / r[:, None]) - O.T @ X
            rhs_d = Hd.T @ (dprime / r)
            x2 = np.linalg.solve(S, rhs_d - O.T @ x1)
            x1 = x1 - X @ x2
            logdetM += float(np.linalg.slogdet(S)[1])
            quad = float(rhs_s @ x1 + rhs_d @ x2)
            x = np.concatenate([x1, x2])
        else:
            Pd = np.zeros(0)
            x = x1
        logdetP = nf * np.log(tau) + 2.0 * logdetA + float(np.sum(np.log(Pd)))
        ll = -0.5 * (float(dprime @ (dprime / r)) - quad + float(np.sum(np.log(r))) + logdetM - logdetP)
        nc = b.corner_shape[0] * b.corner_shape[1]
        chi = np.zeros(nc)
        chi[b.free] = x[:nf]
        nb = len(b.banks)
        beta = x[nf:nf + nb]
        if nb:
            chi = chi + b.phi @ beta
        lee = self.m_lee + (x[nf + nb:nf + nb + 3] if self.s.estimate_leeway else 0.0)
        return {"chi": chi, "beta": beta, "leeway": np.asarray(lee, dtype=float), "loglik": ll,
                "shift_s": float(shift_s), "hyper": tuple(float(h) for h in hyper), "tau": float(tau)}

    def predict(self, fit: dict, rows: np.ndarray) -> np.ndarray:
        """(2m,) analysis innovations obs - (background(t - shift) + s curl chi + leeway) at rows."""
        H, d = self.operator(fit["shift_s"])
        r2 = np.concatenate([rows, self.n + rows])
        return d[r2] - H[r2] @ fit["chi"] - self.H_lee[r2] @ fit["leeway"]

    def forecast_innovations(self, rows: np.ndarray) -> np.ndarray:
        """(2m,) obs - (forecast as it is + the prior leeway alpha0 x wind forecast) at rows."""
        _, d = self.operator(0.0)
        r2 = np.concatenate([rows, self.n + rows])
        return d[r2] - self.lee_prior_push[r2]

    def space_folds(self, rows: np.ndarray) -> np.ndarray:
        """Fold (0-3) of each of ``rows``: ``space_block_m`` square tiles of the region CRS dealt
        like a chequerboard, so every held-out tile is surrounded by fitted ones."""
        b = float(self.s.space_block_m)
        ix = np.floor(self.obs_xy[rows, 0] / b).astype(np.int64)
        iy = np.floor(self.obs_xy[rows, 1] / b).astype(np.int64)
        return (ix % 2) + 2 * (iy % 2)

    def space_score(self, shift_s: float, hyper: tuple, rows: np.ndarray) -> dict:
        """Held-out skill in space: for each chequerboard fold (:meth:`space_folds`) of ``rows``
        the analysis with these hyperparameters is fitted on the other folds and predicts this
        one; analysis and forecast innovations (the forecast with the prior leeway) compared as
        along-track means over ``heldout_block_s`` within a tile fold, as :func:`kfold_scores`.
        Returns rms of both (m/s), their ratio and the folds used; ``folds`` 0 when fewer than two
        folds hold observations (no position, one tile)."""
        rows = np.asarray(rows)
        if self.obs_xy is None or not len(rows):
            return {"folds": 0, "reason": "no observation positions"}
        fold = self.space_folds(rows)
        used = [f for f in range(4) if np.any(fold == f)]
        if len(used) < 2:
            return {"folds": 0, "reason": f"all observations in one {self.s.space_block_m:g} m tile fold"}
        ra = np.full(2 * len(rows), np.nan)
        rf = np.full(2 * len(rows), np.nan)
        m = len(rows)
        for f in used:
            te = np.flatnonzero(fold == f)
            fit = self.fit(shift_s, tuple(hyper), rows[fold != f])
            ra[np.concatenate([te, m + te])] = self.predict(fit, rows[te])
            rf[np.concatenate([te, m + te])] = self.forecast_innovations(rows[te])
        block = np.floor(self.obs_ns[rows] / (self.s.heldout_block_s * 1e9)).astype(np.int64)
        who = pd.factorize(self.drifters[rows])[0] if self.drifters is not None else np.zeros(m, dtype=np.int64)
        ba, bf, g = block_means(ra, rf, np.stack([who, block, fold], axis=1))
        a, fc = float(np.sqrt(np.mean(ba ** 2))), float(np.sqrt(np.mean(bf ** 2)))
        return {"folds": len(used), "block_m": float(self.s.space_block_m), "n_obs": int(m), "blocks": int(g.max()) + 1,
                "rms_analysis_ms": a, "rms_forecast_ms": fc, "ratio": a / fc if fc > 0 else float("inf"),
                "sigma_u_ms": float(hyper[1])}

    def tuned_fit(self, rows: np.ndarray) -> dict:
        """:meth:`fit` with the hyperparameters and the time shift chosen by maximum likelihood
        of ``rows`` (coordinate ascent: shift, length, sigma_u, sigma_repr, shift again), or as
        configured without ``tune``."""
        s = self.s
        hyper = [s.length_m, s.sigma_u_ms, s.sigma_repr_ms]
        shift = 60.0 * s.time_shift_min
        if not s.tune:
            return self.fit(shift, tuple(hyper), rows)
        shifts = [60.0 * m for m in s.shift_grid_min] or [shift]
        best = None

        def consider(sh, hy):
            nonlocal best
            f = self.fit(sh, tuple(hy), rows)
            if best is None or f["loglik"] > best["loglik"]:
                best = f
            return f

        for sh in shifts:
            consider(sh, hyper)
        by_space = s.sigma_u_by == "space_cv" and self.obs_xy is not None
        space = None
        for k, grid_k in ((0, s.length_grid_m), (1, s.sigma_u_grid_ms), (2, s.sigma_repr_grid_ms)):
            base = list(best["hyper"])
            if k == 1 and by_space:
                # sigma_u by held-out skill in space (see AnalysisSettings); ties to the smaller
                cand = [self.space_score(best["shift_s"], base[:1] + [val] + base[2:], rows) for val in sorted(grid_k)]
                if all(c.get("folds") for c in cand):
                    space = min(cand, key=lambda c: c["ratio"])
                    best = self.fit(best["shift_s"], tuple(base[:1] + [space["sigma_u_ms"]] + base[2:]), rows)
                    continue
            for val in grid_k:
                consider(best["shift_s"], base[:k] + [val] + base[k + 1:])
        for sh in shifts:
            consider(sh, best["hyper"])
        if len(shifts) > 1:  # refine between the grid's steps around the best shift
            step = float(np.min(np.diff(sorted(shifts))))
            for sh in (best["shift_s"] - step / 2, best["shift_s"] + step / 2):
                if min(shifts) <= sh <= max(shifts):
                    consider(sh, best["hyper"])
        if space is not None:
            best["sigma_u_space_cv"] = space
        return best


def release_groups(drifters: np.ndarray, obs_ns: np.ndarray, gap_s: float = 600.0) -> list[list[str]]:
    """Drifters released together (first observations less than ``gap_s`` apart, chained),
    in order of their first observation: they travel as a cluster, so one of them predicts
    another too well to count as held out."""
    first = pd.Series(obs_ns).groupby(np.asarray(drifters)).min().sort_values()
    groups: list[list[str]] = []
    last = None
    for d, t0 in first.items():
        if last is None or (t0 - last) / 1e9 > gap_s:
            groups.append([])
        groups[-1].append(str(d))
        last = t0
    return groups


def block_means(res_a: np.ndarray, res_f: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Along-track block means of two residual vectors (m/s; the u rows of the n observations
    then their v rows) over the groups of equal ``keys`` rows ((n, k) ints, e.g. drifter and time
    block): (analysis means, forecast means, each u groups then v groups; the group of each
    observation). Shared by the drifter and the space hold-outs, which differ only in the keys."""
    n = keys.shape[0]
    _, g = np.unique(keys, axis=0, return_inverse=True)
    g = np.ravel(g)
    ng = int(g.max()) + 1
    cnt = np.bincount(g, minlength=ng)
    mean = lambda res, half: np.bincount(g, res[half * n:(half + 1) * n], minlength=ng) / cnt  # noqa: E731
    return (np.concatenate([mean(res_a, 0), mean(res_a, 1)]), np.concatenate([mean(res_f, 0), mean(res_f, 1)]), g)


def kfold_scores(problem: _Problem, folds: int, block_s: float = 300.0, release_gap_s: float = 600.0) -> dict:
    """Held-out innovations, k-fold by drifter: the drifters are dealt into k folds, drifters
    released together (:func:`release_groups`) always into the same fold; for each fold the
    analysis (its maximum-likelihood tuning included) is fitted on the other folds only and
    predicts this fold's observations; the forecast's innovations at the same observations are
    the baseline. A drifter is never scored by a fit that used any of its observations, nor any
    of its release companions'.

    Innovations are compared as along-track means over ``block_s`` seconds per drifter: the
    observation noise (the same for both) averages down there while a flow error, correlated
    along a track, does not — so the ratio shows the flow error instead of the noise floor.
    Returns rms (m/s, over u and v components) of both, their ratio, per-drifter rms, folds."""
    drifters = problem.drifters
    ids = sorted(set(drifters.tolist())) if drifters is not None else []
    groups = release_groups(drifters, problem.obs_ns, release_gap_s) if ids else []
    if len(groups) < 2:  # all released together: hold out single drifters
        groups = [[d] for d in ids]
    k = min(int(folds), len(groups))
    if k < 2:
        return {"folds": 0, "drifters": len(ids), "reason": f"{len(ids)} drifter(s) with observations: no drifter to hold out"}
    fold_of = {d: i % k for i, grp in enumerate(groups) for d in grp}
    fold = np.array([fold_of[d] for d in drifters])
    res_a = np.full(2 * problem.n, np.nan)
    res_f = np.full(2 * problem.n, np.nan)
    per_fold = []
    for f in range(k):
        test = np.flatnonzero(fold == f)
        train = np.flatnonzero(fold != f)
        fit = problem.tuned_fit(train)
        r2 = np.concatenate([test, problem.n + test])
        res_a[r2] = problem.predict(fit, test)
        res_f[r2] = problem.forecast_innovations(test)
        per_fold.append({"fold": f, "drifters": sorted(d for d in ids if fold_of[d] == f), "n_obs": int(len(test)),
                         "time_shift_s": fit["shift_s"], "hyper": list(fit["hyper"]),
                         "leeway": [float(x) for x in fit["leeway"]]})
    # along-track block means: (drifter, time block) groups, u and v rows alike
    block = np.floor(problem.obs_ns / (block_s * 1e9)).astype(np.int64)
    ba, bf, g = block_means(res_a, res_f, np.stack([pd.factorize(drifters)[0], block], axis=1))
    ng = int(g.max()) + 1
    g_drifter = np.empty(ng, dtype=object)
    g_drifter[g] = drifters
    per_drifter = {}
    gd = np.concatenate([g_drifter, g_drifter])
    for d in ids:
        m = gd == d
        per_drifter[str(d)] = {"rms_analysis_ms": float(np.sqrt(np.mean(ba[m] ** 2))),
                               "rms_forecast_ms": float(np.sqrt(np.mean(bf[m] ** 2))), "blocks": int(m.sum() // 2)}
    ra, rf = float(np.sqrt(np.mean(ba ** 2))), float(np.sqrt(np.mean(bf ** 2)))
    better = sum(1 for v in per_drifter.values() if v["rms_analysis_ms"] < v["rms_forecast_ms"])
    return {"folds": k, "drifters": len(ids), "release_groups": len(groups), "n_obs": int(problem.n),
            "block_s": float(block_s), "blocks": ng,
            "rms_analysis_ms": ra, "rms_forecast_ms": rf, "ratio": ra / rf if rf > 0 else float("inf"),
            "drifters_better": better,
            "rms_analysis_superobs_ms": float(np.sqrt(np.mean(res_a ** 2))),
            "rms_forecast_superobs_ms": float(np.sqrt(np.mean(res_f ** 2))),
            "per_drifter": per_drifter, "per_fold": per_fold}


def _settings_dict(s: AnalysisSettings) -> dict:
    return json.loads(json.dumps(asdict(s), default=str))


def analyse(u_b: np.ndarray, v_b: np.ndarray, times: np.ndarray, grid: Grid, obs: pd.DataFrame, *,
            settings: AnalysisSettings | None = None, basis: Basis | None = None) -> Analysis:
    """3D-Var of one day: background ``u_b``/``v_b`` (time, iy, ix) m/s with NaN on land at
    ``times`` (datetime64, UTC), observations ``obs`` (time, x, y, u, v, u_err, v_err: metres,
    m/s; superobservations; a ``drifter`` column enables the held-out scores) ->
    :class:`Analysis`. The leeway (alpha, delta) is estimated jointly with the flow correction,
    the prior's parameters and the forecast's time shift by maximum likelihood; the held-out
    scores (k-fold by drifter) and the quality gate's decision go into ``info``. No
    observation: chi = 0 (the forecast)."""
    s = settings or AnalysisSettings()
    water = np.all(np.isfinite(u_b) & np.isfinite(v_b), axis=0)
    basis = basis or build_basis(water, grid)
    ref_u, ref_v = reference_flow(u_b, v_b)
    scale_f = flow_scale(u_b, v_b, ref_u, ref_v)
    info: dict = {"n_obs_given": int(len(obs)), "settings": _settings_dict(s)}

    # background bank values: least-squares fit of u_ref on the potential-flow basis
    if basis.banks:
        cols_u = basis.Su @ basis.phi
        cols_v = basis.Sv @ basis.phi
        m = basis.water.ravel()
        G = np.vstack([cols_u[m], cols_v[m]])
        c_bg, *_ = np.linalg.lstsq(G, np.concatenate([ref_u.ravel()[m], ref_v.ravel()[m]]), rcond=None)
    else:
        c_bg = np.zeros(0)
    F = float(np.max(np.abs(c_bg))) if len(c_bg) else 1.0
    info["bank_values_background"] = {str(b): float(c) for b, c in zip(basis.banks, c_bg)}
    info["gauge_bank"] = basis.gauge

    obs = obs.reset_index(drop=True)
    if len(obs):
        ot = obs["time"].dt.tz_convert("UTC").dt.tz_localize(None).to_numpy().astype("datetime64[ns]")
        Wm, ok = point_weights(grid, basis.water, obs["x"].to_numpy(), obs["y"].to_numpy())
        t_ns = np.asarray(times).astype("datetime64[ns]").astype(np.int64)
        inside = ok & (ot.astype(np.int64) >= t_ns[0]) & (ot.astype(np.int64) <= t_ns[-1])
        good = inside & np.isfinite(obs["u"].to_numpy()) & np.isfinite(obs["v"].to_numpy())
    else:
        good = np.zeros(0, dtype=bool)
    info["n_obs_off_water_or_time"] = int(np.count_nonzero(~good))
    n_used = int(np.count_nonzero(good))
    info["n_obs_used"] = n_used
    if n_used == 0:
        info["beta"] = {str(b): 0.0 for b in basis.banks}
        info["bank_values_analysis"] = info["bank_values_background"]
        info["heldout"] = {"folds": 0, "drifters": 0, "reason": "no observation"}
        info["gate"] = gate.decide_scores(info["heldout"])._asdict()
        return Analysis(np.zeros(basis.corner_shape), ref_u, ref_v, np.asarray(times), scale_f, info)

    o = obs[good]
    meas2 = np.concatenate([o["u_err"].to_numpy(), o["v_err"].to_numpy()]).astype(float) ** 2
    drifters = o["drifter"].astype(str).to_numpy() if "drifter" in o else None
    prob = _Problem(u_b, v_b, times, basis, Wm[np.flatnonzero(good)], ot[good].astype(np.int64),
                    o["u"].to_numpy(dtype=float), o["v"].to_numpy(dtype=float), meas2, drifters, s, F,
                    obs_xy=o[["x", "y"]].to_numpy(dtype=float))
    best = prob.tuned_fit(np.arange(n_used))
    chi = best["chi"]
    beta = best["beta"]
    resid_a = prob.predict(best, np.arange(n_used))
    info.update({
        "beta": {str(b): float(x) for b, x in zip(basis.banks, beta)},
        "bank_values_analysis": {str(b): float(c + x) for b, c, x in zip(basis.banks, c_bg, beta)},
        "innovation_rms_ms": float(np.sqrt(np.mean(prob.forecast_innovations(np.arange(n_used)) ** 2))),
        "residual_rms_ms": float(np.sqrt(np.mean(resid_a ** 2))),
        "tau": best["tau"], "sigma_beta": float(prob.sig_b),
        "tuned": {"length_m": best["hyper"][0], "sigma_u_ms": best["hyper"][1], "sigma_repr_ms": best["hyper"][2],
                  "time_shift_s": best["shift_s"], "loglik": best["loglik"],
                  "sigma_u_by": "space_cv" if "sigma_u_space_cv" in best else "likelihood",
                  "sigma_u_space_cv_ratio": best.get("sigma_u_space_cv", {}).get("ratio")},
        "time_shift_s": best["shift_s"],
        "leeway": {"alpha": float(best["leeway"][0]), "delta_e_ms": float(best["leeway"][1]),
                   "delta_n_ms": float(best["leeway"][2]), "estimated": bool(s.estimate_leeway),
                   "wind_forecast": [float(w) for w in s.wind.at([ot[good].astype(np.int64).mean() / 1e9])[0]]},
        "obs_time_start": str(pd.Timestamp(ot[good].min())) + "Z", "obs_time_end": str(pd.Timestamp(ot[good].max())) + "Z",
    })
    info["heldout"] = kfold_scores(prob, s.folds, s.heldout_block_s)
    if s.folds:
        info["heldout"]["space"] = prob.space_score(best["shift_s"], best["hyper"], np.arange(n_used))
    info["gate"] = gate.decide_scores(info["heldout"])._asdict()
    return Analysis(chi.reshape(basis.corner_shape), ref_u, ref_v, np.asarray(times), scale_f, info,
                    time_shift_s=best["shift_s"], leeway=tuple(float(x) for x in best["leeway"]))


def shift_in_time(u: np.ndarray, times, shift_s: float) -> np.ndarray:
    """The field (time, ...) read ``shift_s`` seconds late: value at t_k - shift, linear in time
    between steps and held at the ends."""
    if not shift_s:
        return u
    t = np.asarray(times).astype("datetime64[ns]").astype(np.int64).astype(np.float64) / 1e9
    q = np.clip(t - shift_s, t[0], t[-1])
    k = np.clip(np.searchsorted(t, q, side="right") - 1, 0, len(t) - 2)
    a = ((q - t[k]) / (t[k + 1] - t[k])).reshape((-1,) + (1,) * (u.ndim - 1))
    return (1 - a) * u[k] + a * u[k + 1]


def corrected(u_b: np.ndarray, v_b: np.ndarray, chi: np.ndarray, ref_u: np.ndarray, ref_v: np.ndarray,
              grid: Grid, *, times=None, time_shift_s: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v, s): the background (time, iy, ix) read ``time_shift_s`` late (needs ``times``,
    datetime64) plus s(t) curl chi, s measured against the stored reference; NaN on land stays
    NaN. Works for any day's forecast on the same grid (a tide timing error persists)."""
    ny, nx = grid.shape
    if chi.shape != (ny + 1, nx + 1) or u_b.shape[1:] != (ny, nx) or ref_u.shape != (ny, nx):
        raise ValueError(f"correction on corners {chi.shape} does not fit the forecast grid {grid.shape} "
                         "(the analysis and the forecast must share the model grid)")
    if time_shift_s:
        if times is None:
            raise ValueError("a correction with a time shift needs the forecast's times")
        u_b = shift_in_time(u_b, times, time_shift_s)
        v_b = shift_in_time(v_b, times, time_shift_s)
    Su, Sv = _stencils(grid)
    du = (Su @ chi.ravel()).reshape(ny, nx)
    dv = (Sv @ chi.ravel()).reshape(ny, nx)
    s = flow_scale(u_b, v_b, ref_u, ref_v)
    u = u_b + s[:, None, None] * du
    v = v_b + s[:, None, None] * dv
    return u, v, s
