"""Numba kernels of the level-set scheme for dφ/dτ = min(0, Ĥ) (SPEC §3).

Hand-written rather than taken from a library: hj_reachability (JAX) and the MATLAB toolbox
evaluate whole arrays per operation; here one fused pass per RK stage computes, for each
*active* cell only, the upwind derivatives, the local Lax–Friedrichs numerical Hamiltonian and
the stage update, which is what makes a mostly-land river raster cheap.

Arrays are padded by ``GHOST`` = 3 cells on every side (WENO5's reach); the ghost layers are
refilled before every stage by extrapolating away from zero (as hj_reachability's default), so
no front enters through the domain edge. Padded index (j, i) = (iy + 3, ix + 3).

Scheme codes: 1 first-order upwind, 2 ENO2, 3 WENO3, 5 WENO5 (Osher & Fedkiw §3.4, ε relative).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

GHOST = 3


@njit(cache=True, inline="always")
def _weno5(v1, v2, v3, v4, v5):
    p1 = v1 / 3.0 - 7.0 * v2 / 6.0 + 11.0 * v3 / 6.0
    p2 = -v2 / 6.0 + 5.0 * v3 / 6.0 + v4 / 3.0
    p3 = v3 / 3.0 + 5.0 * v4 / 6.0 - v5 / 6.0
    s1 = 13.0 / 12.0 * (v1 - 2.0 * v2 + v3) ** 2 + 0.25 * (v1 - 4.0 * v2 + 3.0 * v3) ** 2
    s2 = 13.0 / 12.0 * (v2 - 2.0 * v3 + v4) ** 2 + 0.25 * (v2 - v4) ** 2
    s3 = 13.0 / 12.0 * (v3 - 2.0 * v4 + v5) ** 2 + 0.25 * (3.0 * v3 - 4.0 * v4 + v5) ** 2
    m = max(v1 * v1, v2 * v2, v3 * v3, v4 * v4, v5 * v5)
    eps = 1e-6 * m + 1e-99
    a1 = 0.1 / (s1 + eps) ** 2
    a2 = 0.6 / (s2 + eps) ** 2
    a3 = 0.3 / (s3 + eps) ** 2
    return (a1 * p1 + a2 * p2 + a3 * p3) / (a1 + a2 + a3)


@njit(cache=True, inline="always")
def _weno3(v1, v2, v3):
    q0 = 0.5 * (3.0 * v2 - v1)
    q1 = 0.5 * (v2 + v3)
    m = max(v1 * v1, v2 * v2, v3 * v3)
    eps = 1e-6 * m + 1e-99
    a0 = (1.0 / 3.0) / ((v2 - v1) ** 2 + eps) ** 2
    a1 = (2.0 / 3.0) / ((v3 - v2) ** 2 + eps) ** 2
    return (a0 * q0 + a1 * q1) / (a0 + a1)


@njit(cache=True, inline="always")
def _eno2(d, a, b):
    c = a if abs(a) <= abs(b) else b
    return d, c


@njit(cache=True, inline="always")
def upwind_pair(scheme, fm3, fm2, fm1, f0, fp1, fp2, fp3, inv_h):
    """Left/right one-sided derivatives (p⁻, p⁺) at the centre of a 7-point line stencil."""
    if scheme == 5:
        pm = _weno5(fm2 - fm3, fm1 - fm2, f0 - fm1, fp1 - f0, fp2 - fp1)
        pp = _weno5(fp3 - fp2, fp2 - fp1, fp1 - f0, f0 - fm1, fm1 - fm2)
    elif scheme == 3:
        pm = _weno3(fm1 - fm2, f0 - fm1, fp1 - f0)
        pp = _weno3(fp2 - fp1, fp1 - f0, f0 - fm1)
    elif scheme == 2:
        d, c = _eno2(f0 - fm1, f0 - 2.0 * fm1 + fm2, fp1 - 2.0 * f0 + fm1)
        pm = d + 0.5 * c
        d, c = _eno2(fp1 - f0, fp1 - 2.0 * f0 + fm1, fp2 - 2.0 * fp1 + f0)
        pp = d - 0.5 * c
    else:
        pm = f0 - fm1
        pp = fp1 - f0
    return pm * inv_h, pp * inv_h


@njit(cache=True, inline="always")
def _rate(scheme, src, j, i, wxv, wyv, s, inv_dx, inv_dy):
    """min(0, Ĥ) at padded cell (j, i): LLF numerical Hamiltonian, dissipation included."""
    pxm, pxp = upwind_pair(scheme, src[j, i - 3], src[j, i - 2], src[j, i - 1], src[j, i],
                           src[j, i + 1], src[j, i + 2], src[j, i + 3], inv_dx)
    pym, pyp = upwind_pair(scheme, src[j - 3, i], src[j - 2, i], src[j - 1, i], src[j, i],
                           src[j + 1, i], src[j + 2, i], src[j + 3, i], inv_dy)
    px = 0.5 * (pxm + pxp)
    py = 0.5 * (pym + pyp)
    h = px * wxv + py * wyv - s * np.sqrt(px * px + py * py)
    h += 0.5 * (abs(wxv) + s) * (pxp - pxm) + 0.5 * (abs(wyv) + s) * (pyp - pym)
    return min(0.0, h)


@njit(cache=True, nogil=True)
def fill_ghosts(a):
    """Extrapolate away from zero into the 3 ghost layers of padded ``a`` (in place)."""
    nyp, nxp = a.shape
    g = GHOST
    for j in range(g, nyp - g):
        x0 = a[j, g]
        d0 = abs(a[j, g + 1] - x0)
        s0 = 1.0 if x0 > 0 else (-1.0 if x0 < 0 else 0.0)
        x1 = a[j, nxp - g - 1]
        d1 = abs(x1 - a[j, nxp - g - 2])
        s1 = 1.0 if x1 > 0 else (-1.0 if x1 < 0 else 0.0)
        for k in range(1, g + 1):
            a[j, g - k] = x0 + s0 * d0 * k
            a[j, nxp - g - 1 + k] = x1 + s1 * d1 * k
    for i in range(g, nxp - g):
        x0 = a[g, i]
        d0 = abs(a[g + 1, i] - x0)
        s0 = 1.0 if x0 > 0 else (-1.0 if x0 < 0 else 0.0)
        x1 = a[nyp - g - 1, i]
        d1 = abs(x1 - a[nyp - g - 2, i])
        s1 = 1.0 if x1 > 0 else (-1.0 if x1 < 0 else 0.0)
        for k in range(1, g + 1):
            a[g - k, i] = x0 + s0 * d0 * k
            a[nyp - g - 1 + k, i] = x1 + s1 * d1 * k


@njit(cache=True, inline="always")
def _cell_stage(scheme, src, dst, base, ca, cb, g, has_g, wx, wy, s, inv_dx, inv_dy, dt,
                final, V, t, iy, ix):
    """One stage at one cell: dst = ca·base + cb·(src + dt·min(0, Ĥ(src))), then max(·, g).

    On the ``final`` stage dst is base (pointwise in-place is safe: only base[j, i] is read);
    returns the decrease of φ over the step and records the zero crossing time in V.
    """
    j = iy + GHOST
    i = ix + GHOST
    old = base[j, i]
    r = _rate(scheme, src, j, i, wx[iy, ix], wy[iy, ix], s, inv_dx, inv_dy)
    new = ca * old + cb * (src[j, i] + dt * r)
    if has_g:
        gv = g[iy, ix]
        if new < gv:
            new = gv
    dst[j, i] = new
    if final:
        if old > 0.0 and new <= 0.0:
            V[iy, ix] = t + dt * old / (old - new)
        return old - new
    return 0.0


@njit(cache=True, nogil=True)
def stage_serial(scheme, src, dst, base, ca, cb, g, has_g, wx, wy, s, inv_dx, inv_dy, dt,
                 final, V, t, act_y, act_x, n):
    """Serial ``nogil`` stage over the first ``n`` active cells; returns max φ decrease."""
    fill_ghosts(src)
    dmax = 0.0
    for k in range(n):
        d = _cell_stage(scheme, src, dst, base, ca, cb, g, has_g, wx, wy, s, inv_dx, inv_dy,
                        dt, final, V, t, act_y[k], act_x[k])
        if d > dmax:
            dmax = d
    return dmax


@njit(cache=True, parallel=True)
def stage_parallel(scheme, src, dst, base, ca, cb, g, has_g, wx, wy, s, inv_dx, inv_dy, dt,
                   final, V, t, act_y, act_x, n, nchunk):
    """Same as :func:`stage_serial`, the active list split into ``nchunk`` prange chunks."""
    fill_ghosts(src)
    part = np.zeros(nchunk)
    size = (n + nchunk - 1) // nchunk
    for c in prange(nchunk):
        lo = c * size
        hi = min(n, lo + size)
        dmax = 0.0
        for k in range(lo, hi):
            d = _cell_stage(scheme, src, dst, base, ca, cb, g, has_g, wx, wy, s, inv_dx, inv_dy,
                            dt, final, V, t, act_y[k], act_x[k])
            if d > dmax:
                dmax = d
        part[c] = dmax
    return part.max() if nchunk > 0 else 0.0


@njit(cache=True, nogil=True)
def compact_active(phi, phi_a, phi_b, g, has_g, band, V, act_y, act_x, n):
    """Drop cells that can no longer influence V from the active list (in place, order kept).

    A cell freezes when it lies more than ``band`` metres behind the front (φ < −band) or when
    the avoid constraint holds it (φ == g: min(0, ·) ≤ 0 then keeps it at g exactly). Its value
    is copied into the stage buffers so neighbours read the same number in every stage.
    Returns (new n, number of active cells not reached yet).
    """
    m = 0
    unreached = 0
    for k in range(n):
        iy = act_y[k]
        ix = act_x[k]
        j = iy + GHOST
        i = ix + GHOST
        v = phi[j, i]
        frozen = v < -band
        if has_g and v == g[iy, ix]:
            frozen = True
        if frozen:
            phi_a[j, i] = v
            phi_b[j, i] = v
        else:
            act_y[m] = iy
            act_x[m] = ix
            m += 1
            if V[iy, ix] == np.inf:
                unreached += 1
    return m, unreached
