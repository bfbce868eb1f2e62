"""Issue 18's headline outcomes at small size (tasks/simulate/experiments.py): on the embedded
Walnut Grove junction, 10 m policies from the pipeline's stage functions, a handful of drifters
released upstream of the fork at the day's strongest ebb in a moderate (3 m/s) westerly:

- controlled drifters (the real controller on signed policy files) ground 0 times and each
  leaves the region through the open section of the branch it was assigned;
- passive drifters in the same wind, flow and seed ground or follow the main branch (the
  Sacramento);
- the derived V_shore threshold is the formula's number, and the threshold choice follows its
  rule on hand-made sweep points.

The branch oracle is geometric and independent of the controller: the open section nearest to
a drifter's last true position (the model's section points), within 250 m.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tasks.simulate import bound as B, experiments as X, thresholds as T
from tasks.simulate.scenario import World


HOURS = 1.25


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """10 m policies of the phases that serve the run (the module's cost: their solves)."""
    from datetime import timedelta

    work = tmp_path_factory.mktemp("exp")
    world = World(truth="forecast")   # the controller in the world it was planned for (no hydro day here)
    bare = X.prepare(work, resolution=10.0, variants=[], world=world)
    start, _ = X.path_start(bare, 1.0)
    return X.prepare(work, resolution=10.0, window=(start, start + timedelta(hours=HOURS)), world=world)


@pytest.fixture(scope="module")
def runs(setup, tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    start, rel = X.path_start(setup, 1.0)
    assign = X.mission_assignment(2, 2)
    spec = X.RunSpec(assignment=assign, hours=HOURS, start=start, release=rel, wind_m_s=3.0,
                     wind_from_deg=X.PATH_WIND_FROM_DEG, seed=3)
    ctl = X.run(setup, spec, d / "ctl")
    from dataclasses import replace

    pas = X.run(setup, replace(spec, passive=True, hours=0.5), d / "pas")
    return assign, ctl, pas


def test_release_is_upstream_of_the_fork_in_an_ebb(setup):
    start, rel = X.path_start(setup, 1.0)
    import numpy as np

    u, v = setup.flow.velocity(np.array([rel[0]]), np.array([rel[1]]), start.timestamp())
    assert v[0] < -0.3           # the ebb runs south toward the fork there, > 0.3 m/s
    secs = {s.name: s.at for s in setup.region.synthetic.sections}
    assert rel[1] > secs["sacramento_downstream"][1] + 1000 and rel[1] > secs["georgiana_slough"][1] + 1000


def test_controlled_drifters_never_ground_nor_take_the_other_branch(setup, runs):
    assign, ctl, _ = runs
    print({k: ctl[k] for k in ("grounded", "motor_on", "cycles", "assigned")}, ctl["branches"])
    assert ctl["grounded"] == 0
    assert all(ctl["branches"][d] in (v, None) for d, v in assign.items())   # never the other branch
    assert ctl["assigned"] >= len(assign) - 1
    assert all(ctl["branches"][d] == "west" for d, v in assign.items() if v == "west")
    # motor time read back from the tracks (rows with thrust), and bounded below by what the push
    # across the channel demands (the lateral-balance bound, checked on analytic tracks in
    # tests/test_thresholds_bound.py): the motors ran at least that much and only while actuating
    t = ctl["tracks"]
    assert ctl["motor_on"] == pytest.approx(float((t["thrust"] > 0).mean()))
    assert set(t.loc[t["thrust"] > 0, "mode"]) == {"actuate"}
    per = B.motor_time_bound(setup.flow, t, geometry=B.channel_geometry(setup.flow),
                             thrust_m_s=float(setup.region.policy.a_center))["per_drifter"]
    demanded = sum(v[0] for v in per.values()) / (HOURS * 3600.0 * len(per))
    assert 0.0 < demanded <= ctl["motor_on"]
    assert ctl["drift_fixes"] > 0.5           # most fixes are passive data


def test_every_controlled_drifter_takes_its_branch(runs):
    assign, ctl, _ = runs
    assert ctl["branches"] == assign          # every one through its own branch's open section


def test_passive_drifters_ground_or_follow_the_main_branch(runs):
    assign, _, pas = runs
    print(pas["grounded"], pas["branches"])
    assert pas["motor_on"] == 0.0
    for d in assign:
        assert pas["branches"][d] in (None, "west")   # never the Georgiana by themselves
    assert pas["grounded"] + pas["main_branch"] == len(assign)
    assert pas["assigned"] < len(assign)


def test_the_motor_time_bound_never_exceeds_a_real_runs_motor_time(setup, runs):
    """Experiment 4's bound on the controlled run's own tracks (the simulator's wind, current,
    disturbance and GPS noise; the real controller): for every drifter, bank to bank, inside its
    path's water C and inside C from its release, at most its motor time — and not trivially
    0: in this wind each one is pushed 140-270 m toward the east across its 1.25 h."""
    assign, ctl, _ = runs
    flow = setup.flow
    g = B.channel_geometry(flow)
    corr = {d: X.policy_corridor(setup, v, flow, g) for d, v in assign.items()}
    kw = dict(geometry=g, thrust_m_s=float(setup.region.policy.a_center))
    forms = {"banks": B.motor_time_bound(flow, ctl["tracks"], **kw),
             "in C": B.motor_time_bound(flow, ctl["tracks"], **kw, corridors=corr),
             "in C from the release": B.motor_time_bound(flow, ctl["tracks"], **kw, corridors=corr, from_release=True)}
    for name, b in forms.items():
        for d, (bound_s, _t, push_m, motor_s) in b["per_drifter"].items():
            print(name, d, assign[d], round(bound_s), round(motor_s), round(push_m))
            assert bound_s <= motor_s + 1e-6, (name, d)
    rel = forms["in C from the release"]["per_drifter"]
    assert all(v[0] >= 0.3 * v[3] for v in rel.values())            # most of the motor time is the push
    assert all(rel[d][0] >= forms["banks"]["per_drifter"][d][0] - 1e-6 for d in rel)   # C is inside the banks


def test_branch_oracle_reads_the_last_position():
    import pandas as pd

    from tasks.ingest.region import RegionConfig, default_region_path

    region = RegionConfig.load(default_region_path())
    secs = {s.name: s.at for s in region.synthetic.sections}
    g, w = secs["georgiana_slough"], secs["sacramento_downstream"]
    tr = pd.DataFrame({"drifter": ["a", "a", "b", "c", "d"], "x": [0.0, g[0] + 5, w[0] + 100, w[0] + 400, g[0]],
                       "y": [0.0, g[1] + 5, w[1], w[1], g[1]], "grounded": [False, False, False, False, True]})
    assert X.branch_outcome(region, tr) == {"a": "east", "b": "west", "c": None, "d": None}


def test_derived_threshold_and_choice_rule():
    from tasks.vocab import PolicyParams

    p = PolicyParams(a_shore=0.1)
    assert T.derived_v_shore_threshold(p) == pytest.approx(3 * 2.0 + 3 * 3.0 / 0.1)
    assert T.derived_v_shore_threshold(p, gps_noise_m=6.0, period_s=1.0) == pytest.approx(3.0 + 180.0)
    P = X.SweepPoint
    pts = [P("baseline", 0, "paper", 10, 10, 0, 0.20, 5, 0.8), P("wind_m_s", 7, "paper", 10, 9, 1, 0.30, 5, 0.7),
           P("baseline", 0, "a", 10, 10, 0, 0.10, 5, 0.9), P("wind_m_s", 7, "a", 10, 9, 1, 0.25, 5, 0.7),
           P("baseline", 0, "b", 10, 10, 1, 0.05, 5, 0.9), P("wind_m_s", 7, "b", 10, 9, 1, 0.10, 5, 0.7),
           P("baseline", 0, "c", 10, 10, 0, 0.19, 5, 0.9), P("wind_m_s", 7, "c", 10, 9, 0, 0.29, 5, 0.7)]
    ch = T.choose_thresholds(pts)
    t = ch["table"]
    assert t["a"]["cut"] == pytest.approx(1 - 0.175 / 0.25) and t["a"]["holds"]
    assert not t["b"]["holds"]                     # grounds where the paper's thresholds do not
    assert t["c"]["holds"] and t["c"]["cut"] < 0.30
    assert ch["chosen"] == "a"
    assert math.isclose(t["paper"]["cut"], 0.0)


def test_daily_artifact_section_embeds_the_experiment_figures(tmp_path):
    import base64
    import io
    import re

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    from tasks.report import THUMB_PX, experiment_figures_markdown

    assert experiment_figures_markdown([]) == ""
    paths = []
    for name in ("fig6-obstacle-track", "sweep"):
        fig, ax = plt.subplots(figsize=(8, 4))
        ax.plot([0, 1], [0, 1])
        fig.savefig(tmp_path / f"{name}.png")
        plt.close(fig)
        paths.append(tmp_path / f"{name}.png")
    md = experiment_figures_markdown(paths)
    data = re.findall(r"!\[([\w-]+)\]\(data:image/png;base64,([A-Za-z0-9+/=]+)\)", md)
    assert [d[0] for d in data] == ["fig6-obstacle-track", "sweep"] and str(tmp_path) not in md
    assert Image.open(io.BytesIO(base64.b64decode(data[0][1]))).width == THUMB_PX


def test_wind_aware_rule_and_the_bound_fields_of_the_last_line():
    from tasks.vocab import PolicyParams

    p = PolicyParams(a_shore=0.1, b_center=0.1)
    rule = T.wind_aware_threshold(p, calm_v_shore_threshold_s=24.0)
    assert rule["calm_push_m_s"] == pytest.approx(0.1)            # min(a_shore, b_center)
    assert rule["v_shore_threshold_s"] == round(T.derived_v_shore_threshold(p))
    # leeway 0.03: 3 m/s pushes 0.09 m/s (within the maps' bounds), 5 m/s 0.15 (beyond)
    assert T.rule_thresholds(rule, push_m_s=0.03 * 3.0)["v_shore_threshold_s"] == 24.0
    assert T.rule_thresholds(rule, push_m_s=0.03 * 5.0)["v_shore_threshold_s"] == rule["v_shore_threshold_s"]
    assert T.rule_thresholds({"v_shore_threshold_s": 300.0, "v_center_threshold_s": 8.0}, push_m_s=1.0) == \
        {"v_shore_threshold_s": 300.0, "v_center_threshold_s": 8.0}
    P = X.SweepPoint
    pts = [P("baseline", 0, "paper", 10, 10, 0, 0.20, 5, 0.8, 0.02, 0.10, 1.0, 0.12),
           P("wind_m_s", 7, "paper", 10, 10, 0, 0.30, 5, 0.7, 0.15, 0.20, 1.0, 0.24),
           P("baseline", 0, "a", 10, 10, 0, 0.15, 5, 0.9), P("wind_m_s", 7, "a", 10, 10, 0, 0.28, 5, 0.7)]
    ch = T.choose_thresholds(pts)
    assert ch["bound"]["thresholds"]["cut"] == pytest.approx(1 - 0.15 / 0.25)
    assert ch["bound"]["thresholds_release"]["cut"] == pytest.approx(1 - 0.18 / 0.25)
    assert ch["bound"]["any"]["cut"] == pytest.approx(1 - 0.085 / 0.25)
    line = T.thresholds_line(ch, {"paper": {}, "a": {}})
    assert line.startswith("experiment=thresholds chosen=none best_holding=a cut=14%")
    assert line.endswith("bound_cut=40% release_bound_cut=28% any_controller_cut=66%")


def test_an_experiment_run_in_the_loop_flies_like_the_in_process_one(setup, tmp_path):
    """``--hil``: the same run with the controlled drifter a real ``driftnav onboard`` process on
    pseudo-terminals (its clock 20x real time): the summary says ``hil=1``, the track follows the
    in-process one within a few metres (the motor protocol carries bearings to 0.1°) and the
    controller's modes agree at almost every fix."""
    import dataclasses

    import numpy as np

    start, rel = X.path_start(setup, 1.0)
    spec = X.RunSpec(assignment={"fsn-01": "west"}, hours=0.05, start=start, release=rel, wind_m_s=3.0,
                     wind_from_deg=X.PATH_WIND_FROM_DEG, seed=3)
    inproc = X.run(setup, spec, tmp_path / "in")
    loop = X.run(dataclasses.replace(setup, hil_rate=20.0), spec, tmp_path / "hil")
    assert loop["hil"] == 1 and "hil" not in inproc and X.hil_field(loop) == " hil=1"
    a, b = inproc["tracks"], loop["tracks"]
    assert len(a) == len(b) == 90
    assert np.max(np.hypot(a["x"].to_numpy() - b["x"].to_numpy(), a["y"].to_numpy() - b["y"].to_numpy())) < 5.0
    assert (a["mode"].to_numpy() == b["mode"].to_numpy()).mean() >= 0.95
    assert loop["grounded"] == inproc["grounded"] == 0


def test_the_sweeps_forecast_error_scales_the_friction_truths_discharge(setup):
    """The sweep's ``forecast_error`` e is a truth carrying (1 + e) times the discharge: the
    friction truth's streamfunction solve is linear in its boundary discharges, so every water
    cell's velocity is exactly (1 + e) times the e = 0 truth's (the oracle: linearity, not a
    printed number); a negative error is refused naming the key."""
    base, more = X.truth_flow(setup, 0.0), X.truth_flow(setup, 0.3)
    w = base.water
    assert (more.water == w).all() and w.any()
    for a, b in ((base.u, more.u), (base.v, more.v)):
        assert np.max(np.abs(b[:, w] - 1.3 * a[:, w])) <= 1e-12 * max(1.0, np.max(np.abs(a[:, w])))
    assert np.max(np.abs(base.u[:, w])) > 0.1   # a real flow, not zeros scaled
    with pytest.raises(ValueError, match="forecast_error"):
        X.truth_flow(setup, -0.1)
