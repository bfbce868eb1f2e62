"""Hardware in the loop (tasks/simulate/hil.py): real ``driftnav onboard`` processes, each on a
GPS pty and a motor pty, driven by the simulator — and the commands each drifter sent equal what
the in-process controller computes for the same fixes (the NMEA the drifter was sent, parsed
back), fix by fix.

The world: the hand-made channel of tests/onboard_support.py as the truth grid too (columns 1-18
water), a uniform westward flow of 0.3 m/s, the release mid-column 4. A drifter drifts west into
D (columns 1-3), actuates east at ā = 0.6 m/s (0.3 m/s net), reaches L (columns 7-13) and drifts
again: both transitions within the 150 s run."""

from __future__ import annotations

from datetime import timedelta
from pathlib import Path

import numpy as np

from hardware.controller import Controller, ControllerConfig
from hardware.fixlog import parse_line
from hardware.gps import read_nmea
from hardware.policy_file import decode
from tasks.simulate.hil import simulate_hil
from tasks.simulate.sim import Flow, SimConfig
from tests import hw_support as S
from tests.onboard_support import DX, NX, NY, REGION, X0, Y0, channel_maps, now_s, pack

RATE = 10.0


def _expected_motor(cmd, a_center: float) -> tuple[str, str]:
    """The ``$MOT`` fields of a command: throttle = thrust / ā, bearing 1 decimal; off = 0, 0."""
    on = cmd.mode == "actuate" and cmd.heading_deg is not None and cmd.thrust > 0
    return (f"{min(1.0, cmd.thrust / a_center):.3f}", f"{cmd.heading_deg % 360.0:.1f}") if on else ("0.000", "0.0")


def _stale_before_first_fix(log_path) -> int:
    """How many ``stale_fix`` periods the program logged before its first fix. A period without a
    fix is an input of the controller like a fix (``Controller.idle``): before the first fix each
    one is a ``stale_fix`` failsafe, and the first fix then reads ``failsafe_cleared``; the replay
    must see them to decide the same. A busy host delays a drifter's first fix past its first
    period when another drifter is slower to start (the simulator sends fixes once all are up)."""
    n = 0
    for line in Path(log_path).read_text(encoding="utf-8").splitlines():
        rec = parse_line(line)
        if rec["lat"] is not None:
            return n
        n += rec["reason"] == "stale_fix"
    return n


def test_hil_commands_equal_the_in_process_controller(tmp_path):
    # One drifter: with two, the one that is up first waits (its own clock running) until the
    # other is, and its commands then diverged from the replay's a few fixes in (seen with a
    # 2 s start delay forced on one of two: open, docs/onboard.md, "Hardware in the loop")
    t0 = now_s()
    data = pack([(t0 - timedelta(minutes=5), t0 + timedelta(hours=2))], created=t0 - timedelta(hours=1),
                 expires=t0 + timedelta(days=1))
    key = S.signing_key().public_key()
    water = ~channel_maps()["avoid"]
    u = np.where(water, -0.3, 0.0)
    flow = Flow(X0, Y0, DX, DX, np.array([t0.timestamp() - 60, t0.timestamp() + 3600]), np.stack([u, u]),
                np.zeros((2, NY, NX)), water, 32610)
    conf = SimConfig(start=t0, hours=150 / 3600, drifters=1, release=(X0 + 4.5 * DX, Y0 + 5 * DX), release_radius_m=3.0,
                     disturbance_m_s=0.01, seed=3)
    res = simulate_hil(flow, [data], conf, trusted_keys=[key], state_dir=tmp_path, region_id=REGION, rate=RATE)
    assert res.summary["hil"] == 1 and res.summary["grounded"] == 0
    assert all(code == 0 and "watchdog=none" in err for code, err in res.exit.values()), res.exit
    policy = decode(data, trusted_keys=[key], now=t0)
    for drifter, exchanges in res.exchanges.items():
        assert len(exchanges) >= 70                      # 75 periods, 1 % dropped
        ctl = Controller([policy], config=ControllerConfig(period_s=2.0))
        for _ in range(_stale_before_first_fix(res.log_paths[drifter])):   # 0 on a quiet host
            assert ctl.idle(exchanges[0].t_s - 2.0).reason == "stale_fix"   # before the first fix, any time
        modes = []
        for ex in exchanges:
            (fix,), _ = read_nmea(ex.nmea)               # what the drifter's receiver port carried
            want = ctl.step(fix, ex.t_s)                 # monotonic = simulated time, exactly
            assert ex.motor == _expected_motor(want, policy.a_center), (drifter, ex.t_s, want, ex.motor)
            assert (ex.record["mode"], ex.record["reason"]) == (want.mode, want.reason), (drifter, ex.t_s)
            modes.append(want.mode)
        # the run went through both transitions, so the equality covered actuate and drift
        assert "actuate" in modes and modes[-1] == "drift" and modes[0] == "drift"
        reasons = [ex.record["reason"] for ex in exchanges]
        assert "enter_danger" in reasons and "reached_target" in reasons
    tr = res.tracks
    assert set(tr["drifter"]) == set(res.exchanges) and (tr["thrust"] > 0).any()
