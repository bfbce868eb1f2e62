"""The passive drift time map (tasks/solve/drift.py) against analytic truths in a straight
channel of uniform flow: time = distance to the target's face / speed; a trajectory that leaves
the grid first is +inf; with a margin m, the worst steady push along the flow gives distance /
(speed + m). And the optional ``v_drift`` of a policy through the signed file: present, it
round-trips within the code step; absent, the file decodes as before (v_drift None, same id)."""

from __future__ import annotations

import json
from datetime import datetime, timedelta, timezone

import numpy as np
import pytest

from hardware import policy_file as pf
from tasks.grid import Grid
from tasks.solve.drift import drift_time, passive_drift_time, wind_push
from tasks.solve.policy import add_drift_time, assemble_policy
from tasks.vocab import PolicyParams, TidePhase
from tests import hw_support as S

DX = 10.0


def test_uniform_flow_reaches_a_downstream_target_in_distance_over_speed():
    ny, nx, speed = 3, 40, 0.5
    target = np.zeros((ny, nx), dtype=bool)
    target[:, 30:] = True
    u, v = np.full((ny, nx), speed), np.zeros((ny, nx))
    t = passive_drift_time(u, v, target, spacing=(DX, DX), max_step_s=1.0)
    cols = np.arange(30)
    truth = (29.5 - cols) * DX / speed           # from the cell centre to the target square's face
    assert np.allclose(t[1, :30], truth, atol=1.0)  # one step of 1 s
    assert np.all(t[:, 30:] == 0.0)
    # a margin of 0.1 m/s: the worst steady push is along the flow
    tm = drift_time(u, v, target, spacing=(DX, DX), margin_m_s=0.1)
    assert np.allclose(tm[1, :30], (29.5 - cols) * DX / (speed + 0.1), atol=10.0 + 1e-9)  # steps of <= 10 s
    assert np.all(tm[1, :30] <= t[1, :30] + 1e-9)


def test_a_cross_push_reaches_the_bank_or_leaves_the_grid_first():
    """Flow 0.3 m/s east along the channel, the wind's push 0.1 m/s south toward the bank row 0:
    from row r the bank's face is (r - 0.5) cells away, (r - 0.5) x 100 s; a drift that reaches
    the east edge of the grid before that is +inf (no bank of this map ahead)."""
    ny, nx = 7, 60
    target = np.zeros((ny, nx), dtype=bool)
    target[0, :] = True
    u, v = np.full((ny, nx), 0.3), np.zeros((ny, nx))
    push = wind_push(0.05, 2.0, 0.0)           # 2 m/s from the north, leeway 0.05: 0.1 m/s south
    assert push == pytest.approx((0.0, -0.1))
    t = passive_drift_time(u, v, target, spacing=(DX, DX), push=push, max_step_s=1.0)
    rows, cols = np.mgrid[1:ny, 0:nx]
    to_bank = (rows - 0.5) * DX / 0.1
    to_edge = (nx - 0.5 - cols) * DX / 0.3
    clear = np.abs(to_bank - to_edge) > 2.0      # away from the corner where both happen in the same step
    reached = to_bank < to_edge
    got = t[1:, :]
    assert np.allclose(got[clear & reached], to_bank[clear & reached], atol=1.0)
    assert np.all(np.isinf(got[clear & ~reached]))


def test_bad_input_is_refused_naming_the_argument():
    z = np.zeros((2, 2))
    with pytest.raises(ValueError, match="margin_m_s"):
        drift_time(z, z, z.astype(bool), spacing=(DX, DX), margin_m_s=-1.0)
    with pytest.raises(ValueError, match="grid shape"):
        passive_drift_time(z, z, np.zeros((3, 2), dtype=bool), spacing=(DX, DX))


def _policy_ds():
    ny, nx = 4, 12
    t0 = datetime(2026, 6, 3, 7, 0, tzinfo=timezone.utc)
    ix = np.broadcast_to(np.arange(nx), (ny, nx)).astype(float)
    avoid = (ix == 0) | (ix == nx - 1)
    v_shore = 100.0 * np.minimum(ix, nx - 1 - ix)
    t_center = (ix >= 5) & (ix <= 6)
    v_center = np.where(t_center, 0.0, np.where(avoid, np.inf, 4.0 * np.abs(ix - 5.5)))
    bearing = np.where(t_center | avoid, np.nan, np.where(ix < 5.5, 90.0, 270.0))
    grid = Grid("EPSG:32610", 629000.0, 4232000.0, DX, DX, nx, ny)
    ds = assemble_policy(grid=grid, v_shore=v_shore, v_center=v_center, bearing_deg=bearing, t_shore=avoid.copy(),
                         t_center=t_center, avoid=avoid, params=PolicyParams(),
                         tide_phase=TidePhase("p0", t0, t0, t0 + timedelta(hours=2)), path_variant="west",
                         region_id="test")
    ds.attrs["windows"] = json.dumps([[t0.isoformat(), (t0 + timedelta(hours=2)).isoformat()]])
    return ds, t0


def test_v_drift_travels_in_the_signed_file_and_is_optional():
    ds, t0 = _policy_ds()
    u, v = np.zeros(ds["avoid"].shape), np.zeros(ds["avoid"].shape)
    with_d = add_drift_time(ds, u, v, push=(0.1, 0.0), horizon_s=1200.0)   # 0.1 m/s east: to the east bank
    vd = with_d["v_drift"].values
    ix = np.arange(12)
    assert np.allclose(vd[2, 1:11], (10.5 - ix[1:11]) * DX / 0.1, atol=10.0)   # steps <= 10 s
    key = S.signing_key()
    plain = pf.decode(pf.encode(ds, signing_key=key, policy_version=1, expires=S.EXPIRES, created=S.CREATED),
                      trusted_keys=[key], now=t0)
    got = pf.decode(pf.encode(with_d, signing_key=key, policy_version=1, expires=S.EXPIRES, created=S.CREATED),
                    trusted_keys=[key], now=t0)
    assert plain.v_drift is None
    water = ~plain.avoid
    assert np.allclose(got.v_drift[water], vd[water], atol=got.header["arrays"][-1]["step"] / 2 + 1e-9)
    assert np.all(np.isnan(got.v_drift[~water]))
    assert plain.policy_id == pf.policy_id(ds) != got.policy_id   # the map is part of what is signed
