"""Leeway: the part of a passive drifter's velocity that is wind, not water.

A drifter's hull and mast stand above the water, so it moves at w(x, t) + l(t) with l the
leeway (SPEC §7); read as water, l looks like a change of discharge or of the branch split. The
shore knows only a wind *forecast* W_f(t) (east, north m/s; the wind's "from" bearing is
meteorological), so the leeway is modelled as

    l(t) = alpha * W_f(t) + delta

with alpha the leeway coefficient (prior ``alpha0``, e.g. 0.03 for a drifter like the
simulator's) and delta a constant 2-vector for what the forecast gets wrong (speed and
direction error of the wind forecast, times alpha). Both are linear unknowns, so the analysis
estimates them jointly with the flow correction (three more columns of H, Gaussian priors);
:func:`estimate` is the same estimate alone, for a flow that is known (tests, diagnostics).

Why these priors: alpha is a property of the hull (a few per cent of the wind speed for
surface drifters), so its prior is centred on the configured value; delta's std is the leeway
a wind forecast error of ``sigma_wind_m_s`` would cause. A tide-reversing flow error and a
leeway are separable because the correction reverses with the tide and the leeway does not.

Units: m/s (east, north), seconds, UTC; wind "from" bearings in compass degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class WindForecast:
    """The wind the shore expects: constant ``speed_m_s`` blowing from ``from_deg`` (compass
    degrees, meteorological), or a time series ``times_s`` (s since 1970 UTC) with ``speeds``
    and ``froms`` (linear in time between them, east/north components interpolated)."""

    speed_m_s: float = 0.0
    from_deg: float = 0.0
    times_s: tuple = ()
    speeds: tuple = ()
    froms: tuple = ()

    def at(self, t_s) -> np.ndarray:
        """(n, 2) east/north wind (m/s, the direction it blows *toward*) at ``t_s``."""
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        if not self.times_s:
            e, n = wind_vector(self.speed_m_s, self.from_deg)
            return np.tile([e, n], (t.size, 1))
        comps = np.array([wind_vector(s, f) for s, f in zip(self.speeds, self.froms)])
        ts = np.asarray(self.times_s, dtype=np.float64)
        return np.stack([np.interp(t, ts, comps[:, 0]), np.interp(t, ts, comps[:, 1])], axis=1)


def wind_vector(speed_m_s: float, from_deg: float) -> tuple[float, float]:
    """(east, north) m/s of a wind of ``speed_m_s`` blowing from compass ``from_deg``."""
    to = math.radians(from_deg + 180.0)
    return speed_m_s * math.sin(to), speed_m_s * math.cos(to)


def parse_wind(spec: str) -> WindForecast:
    """``SPEED@FROM_DEG`` (m/s @ compass degrees the wind comes from) -> :class:`WindForecast`."""
    try:
        s, f = spec.split("@")
        speed, frm = float(s), float(f)
    except ValueError:
        raise ValueError(f"wind {spec!r} must be SPEED@FROM_DEG (m/s @ compass degrees the wind comes from), e.g. 3@270") from None
    if not (np.isfinite(speed) and speed >= 0 and np.isfinite(frm)):
        raise ValueError(f"wind {spec!r}: speed must be >= 0 m/s and the direction finite (SPEED@FROM_DEG)")
    return WindForecast(speed, frm % 360.0)


@dataclass(frozen=True)
class LeewaySettings:
    """Priors of l = alpha W_f + delta: ``alpha0`` +- ``sigma_alpha`` (fraction of the wind
    speed), delta ~ N(0, (alpha0 * sigma_wind_m_s)² + floor_m_s²) per component."""

    alpha0: float = 0.03
    sigma_alpha: float = 0.02
    sigma_wind_m_s: float = 2.0
    floor_m_s: float = 0.01

    @property
    def sigma_delta(self) -> float:
        return math.hypot(self.alpha0 * self.sigma_wind_m_s, self.floor_m_s)


def columns(t_s, wind: WindForecast) -> np.ndarray:
    """Observation operator of the leeway unknowns (alpha, delta_e, delta_n) for ``n`` velocity
    observations at ``t_s``: a (2n, 3) array, rows ordered (all u, then all v) as the analysis
    stacks them."""
    W = wind.at(t_s)
    n = W.shape[0]
    H = np.zeros((2 * n, 3))
    H[:n, 0] = W[:, 0]
    H[n:, 0] = W[:, 1]
    H[:n, 1] = 1.0
    H[n:, 2] = 1.0
    return H


def prior(wind: WindForecast, settings: LeewaySettings) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) of (alpha, delta_e, delta_n)."""
    return (np.array([settings.alpha0, 0.0, 0.0]),
            np.array([settings.sigma_alpha, settings.sigma_delta, settings.sigma_delta]))


def leeway(params, t_s, wind: WindForecast) -> np.ndarray:
    """(n, 2) leeway velocity (m/s east, north) of parameters (alpha, delta_e, delta_n)."""
    a, de, dn = (float(p) for p in params)
    return a * wind.at(t_s) + np.array([de, dn])


def estimate(t_s, u_obs, v_obs, u_water, v_water, err_ms, wind: WindForecast,
             settings: LeewaySettings | None = None) -> dict:
    """Leeway parameters from velocities observed where the water velocity is known: the
    Gaussian posterior mean of (alpha, delta) given obs - water = l + noise(err_ms), m/s.
    Returns alpha, delta_e, delta_n and their posterior std."""
    s = settings or LeewaySettings()
    d = np.concatenate([np.asarray(u_obs, float) - u_water, np.asarray(v_obs, float) - v_water])
    H = columns(t_s, wind)
    r = np.concatenate([np.broadcast_to(np.asarray(err_ms, float), np.shape(u_obs))] * 2) ** 2
    m0, s0 = prior(wind, s)
    P = H.T @ (H / r[:, None]) + np.diag(1.0 / s0 ** 2)
    x = np.linalg.solve(P, H.T @ (d / r) + m0 / s0 ** 2)
    sd = np.sqrt(np.diag(np.linalg.inv(P)))
    return {"alpha": float(x[0]), "delta_e": float(x[1]), "delta_n": float(x[2]),
            "alpha_std": float(sd[0]), "delta_std": float(sd[1])}
