"""The drifters' default automaton is "dwell" (issue 27 item 4), and the shore's push for its map.

- On a policy without V_drift the default flies SPEC §6 fix for fix: the simulator on the
  hand-made channel of tests/test_controller_cross.py (D = columns 1..3 and 26..28, L = 12..17)
  with a steady push toward the east bank, run twice from the same seed, once with the default
  and once with automaton="spec": the tracks (positions, modes, headings, thrust) and every
  fix-log line's command are the same bits.
- On a policy with V_drift the default is dwell: the channel's V_drift = 50 s x (29 - column)
  (tests/test_controller_dwell.py), so at the default dwell_enter_s = 60 s only column 28 is
  danger: column 26 (in SPEC §6's D, 150 s of drift left) is drift, and the return that reaches
  L climbs on instead of stopping.
- ``driftnav onboard --controller`` refuses an unknown automaton in one line.
- The region config's ``policy.wind_forecast`` gives the daily's push: leeway 0.03 x 4 m/s from
  270° = 0.12 m/s toward the east (none: calm); a bad value is one line naming the key.
"""

from __future__ import annotations

import json
from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest
import typer
import yaml
from typer.testing import CliRunner

from flows import cmd_drifter

from hardware.controller import Controller, ControllerConfig
from hardware.fixlog import parse_line
from tasks.ingest.region import RegionConfig, default_region_path
from tasks.simulate.sim import Flow, SimConfig, simulate
from tasks.solve.drift import DRIFT_MAP_MIN_SPACING_M, DRIFT_MARGIN_M_S
from tasks.solve.jobs import region_drift_settings
from tests import hw_support as S
from tests import test_controller_cross as CH
from tests.test_controller_dwell import _with_drift

START = CH.T0


def _channel_flow() -> Flow:
    """Still water on the channel's grid (land columns 0 and 29): the push is the wind's alone."""
    water = np.broadcast_to(~((np.arange(CH.NX) == 0) | (np.arange(CH.NX) == CH.NX - 1)), (CH.NY, CH.NX)).copy()
    times = np.array([START.timestamp() - 3600.0, START.timestamp() + 4 * 3600.0])
    zero = np.zeros((2, CH.NY, CH.NX))
    return Flow(CH.X0, CH.Y0, CH.DX, CH.DX, times, zero, zero.copy(), water, 32610)


def _commands(log_paths) -> list:
    out = []
    for d in sorted(log_paths):
        for line in Path(log_paths[d]).read_text().splitlines():
            rec = parse_line(line)
            out.append((d, rec["seq"], rec.get("x"), rec.get("y"), rec["mode"], rec.get("reason"), rec.get("heading"),
                        rec.get("thrust")))
    return out


def test_the_default_flies_spec_6_fix_for_fix_on_a_policy_without_v_drift(tmp_path):
    files = [S.pack_maps(CH._maps(), x0=CH.X0, y0=CH.Y0, dx=CH.DX, windows=[(START, START + timedelta(hours=2))])]
    # 5 m/s from the west at 6 % leeway: 0.3 m/s toward the east bank (D from column 26), GPS noise
    # and b on (seeded); released at column 20: D after ~3 min, back in L (column 17) ~4.5 min later
    base = dict(start=START, hours=0.25, drifters=2, release=(CH.X0 + 205.0, CH.Y0 + 55.0), release_radius_m=10.0,
                wind_speed_m_s=5.0, wind_from_deg=270.0, leeway=0.06, seed=7)
    runs = {}
    for name, controller in (("default", None), ("spec", "spec")):
        runs[name] = simulate(_channel_flow(), files, SimConfig(**base, controller=controller),
                              trusted_keys=[S.signing_key()], log_dir=tmp_path / name)
    a, b = runs["default"], runs["spec"]
    assert a.tracks.equals(b.tracks)
    ca, cb = _commands(a.log_paths), _commands(b.log_paths)
    assert len(ca) == a.summary["fixes"] > 0 and ca == cb
    # a run that exercises the automaton: several returns from D into L, none grounded
    reasons = [c[5] for c in ca]
    assert reasons.count("enter_danger") >= 3 and reasons.count("reached_target") >= 2
    assert a.summary["grounded"] == 0 and a.summary["cycles"] >= 3


def test_the_default_on_a_policy_with_v_drift_is_dwell():
    assert ControllerConfig().automaton == "dwell"
    policy = _with_drift(CH._policy())
    default = CH.Walk(Controller([policy]))
    spec = CH.Walk(Controller([policy], config=ControllerConfig(automaton="spec")))
    assert spec.fix(26.5).reason == "enter_danger"           # SPEC §6's D
    assert spec.fix(17.5).reason == "reached_target"
    for col in (24.5, 26.5, 27.5):                           # V_drift 150 s and 100 s > 60 s: no thrust yet
        assert default.fix(col).mode == "drift", col
    c = default.fix(28.5)                                    # 50 s from the bank
    assert (c.mode, c.reason, c.heading_deg) == ("actuate", "enter_danger", 270.0)
    c = default.fix(17.5)                                    # L, V_drift 600 s < 900 s: climb on
    assert (c.mode, c.reason) == ("actuate", "climbing")


def test_onboard_refuses_an_unknown_controller_in_one_line(tmp_path):
    """``driftnav onboard --controller`` keeps SPEC §6 selectable on a drifter; a name not in
    AUTOMATA is refused before any port opens."""
    app = typer.Typer()
    cmd_drifter.register(app)
    app.command("noop")(lambda: None)    # two commands: typer keeps the command name
    r = CliRunner().invoke(app, ["onboard", "--gps", "/dev/null", "--motor", "/dev/null", "--motor-protocol", "line",
                                 "--state", str(tmp_path), "--drifter", "fsn-01", "--controller", "upwind"])
    assert r.exit_code == 2 and "--controller" in r.output and len(r.output.strip().splitlines()) == 1, r.output


def _region_with(tmp_path, policy_extra: dict) -> Path:
    src = default_region_path()
    data = yaml.safe_load(src.read_text())
    data["layers_path"] = str((src.parent / data["layers_path"]).resolve())
    data["policy"] = {**data["policy"], **policy_extra}
    out = tmp_path / "region.yaml"
    out.write_text(yaml.safe_dump(data))
    return out


def test_the_configured_wind_forecast_is_the_daily_push(tmp_path):
    region = RegionConfig.load(_region_with(tmp_path, {"wind_forecast": "4@270"}))
    assert region.wind_forecast == (4.0, 270.0)
    d = region_drift_settings(region)
    assert d["push_east_m_s"] == pytest.approx(0.03 * 4.0) and d["push_north_m_s"] == pytest.approx(0.0, abs=1e-12)
    assert d["margin_m_s"] == DRIFT_MARGIN_M_S
    calm = region_drift_settings(RegionConfig.load(default_region_path()))
    assert (calm["push_east_m_s"], calm["push_north_m_s"]) == (0.0, 0.0)
    assert json.dumps(calm) == json.dumps(region_drift_settings(RegionConfig.load(default_region_path())))
    with pytest.raises(ValueError, match=r"policy\.wind_forecast") as exc:
        RegionConfig.load(_region_with(tmp_path, {"wind_forecast": "fast@west"}))
    assert len(str(exc.value).splitlines()) == 1


def test_no_drift_map_on_cells_finer_than_its_minimum():
    """The map's cost grows as spacing^-3 (199 s a 2 m policy against a 13.5 s solve): the daily
    gives it to policies of DRIFT_MAP_MIN_SPACING_M (5 m) cells and coarser only."""
    region = RegionConfig.load(default_region_path())
    assert region_drift_settings(region, 2.0) is None
    assert region_drift_settings(region, DRIFT_MAP_MIN_SPACING_M) == region_drift_settings(region)
    assert region_drift_settings(region, 10.0) == region_drift_settings(region) is not None
