"""End to end on loopback: gateway + 20 simulated drifters (tasks.simulate.sim, the real controller
and fix log) with real agents over links that drop requests and lose replies, deploy of real
policies and collect into the catalog (one collect crashing half-way, rerun): every fix
produced is collected exactly once."""

from __future__ import annotations

import hw_support as hw


def test_twenty_drifters_every_fix_collected_exactly_once(tmp_path):
    from tasks.simulate.loopback import run_loopback

    # the first two tide phases cover the 6 simulated minutes; fewer files, fewer downloads
    res = run_loopback(tmp_path, policy_paths=list(hw.policy_paths("west"))[:2], forecast_path=hw.forecast_path(),
                       region=hw.region(), date=hw.DATE, drifters=20, minutes=6.0, upload_every_s=90.0,
                       p_drop=0.25, p_lost_reply=0.15, seed=3)
    assert res.produced >= 0.9 * 20 * 6 * 30  # lines in the drifters' logs (a stranded drifter stops logging)
    assert res.dropped_requests > 20  # the links really dropped
    assert (res.collected, res.duplicates, res.lost) == (res.produced - res.quarantined, 0, 0)
    assert res.quarantined == 0
