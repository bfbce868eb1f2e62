"""``driftnav experiment`` on regions of our own making (tests/rivers): the obstacle test on a
straight reach, on a meander whose derived lane goes round its island, and on a fast river; path
selection on a fork that is not Walnut Grove; a centre lane through an island refused before
anything flies. The fast river and the refusal go through the real CLI (``flows.cli.main``, in
this process), whose stderr carries the checks' ``warning:`` lines and the one-line refusal; the
three runs that must not ground call what the CLI calls (:func:`tasks.simulate.experiments.prepare_run`,
``policy_warnings``, ``obstacle`` / ``path_selection``) without its figures and, for path
selection, without the gateway round trip that tests/test_experiments.py covers at Walnut Grove.

The oracles are geometric and independent of the experiment's own counting: the drifters' true
positions (the simulator's tracks) or their logged GPS fixes against the rivers module's
constants — a controlled drifter stays in the channel and never on the island, and one sent down
a branch ends in that arm's water past the junction. Short runs at 10 m cells with 2-3 drifters.

The world is named: truth = forecast (``World(truth="forecast")``, ``--scenario`` with
``truth: forecast``), the drifters in the very flow the policies were solved for — these tests
check the checks and the controller on each river's geometry, not the forecast's error (a hydro
day per river would cost minutes).
"""

from __future__ import annotations

import contextlib
import io
import re

from flows.cli import main
from tasks.simulate import experiments as X
from tasks.simulate.scenario import World
from tests import rivers

class _Stream(io.StringIO):
    """One of the command's two streams, also written in order into a shared list."""

    def __init__(self, both: list):
        super().__init__()
        self.both = both

    def write(self, s):
        s = s.decode() if isinstance(s, bytes) else s
        self.both.append(s)
        return super().write(s)


def experiment(name: str, region, ws, *args) -> tuple[int, dict, str, str, str]:
    """(exit code, the last line's fields, stdout, stderr, both in the order written) of
    ``driftnav experiment NAME --region`` in the world truth = forecast."""
    world = ws.parent / f"{ws.name}-world.yaml"
    world.write_text("scenario:\n  truth: forecast\n")
    both: list = []
    out, err = _Stream(both), _Stream(both)
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["experiment", name, "--region", str(region), "--workspace", str(ws), "--scenario", str(world),
                     *args])
    lines = out.getvalue().strip().splitlines()
    fields = dict(kv.split("=", 1) for kv in lines[-1].split()) if lines and lines[-1].startswith("experiment=") else {}
    return code, fields, out.getvalue(), err.getvalue(), "".join(both)


def ratio(v: str) -> tuple[int, int]:
    a, b = v.split("/")
    return int(a), int(b)


def check_obstacle_fields(f: dict) -> tuple[int, int, int, int]:
    """The obstacle line's fields parse; (grounded, drifters, passive grounded, passive drifters)."""
    assert f["experiment"] == "obstacle"
    assert re.fullmatch(r"\d+\.\d%", f["motor_on"]) and re.fullmatch(r"\d+%", f["passive_fixes"])
    int(f["cycles"]), float(f["switches_per_h"])
    return (*ratio(f["grounded"]), *ratio(f["passive_grounded"]))


def forecast_run(region, name: str, work, *, hours: float, wind_m_s: float | None = None):
    """(setup, the checks' warnings) of one run of ``name`` on ``region`` in truth = forecast."""
    world = World(truth="forecast", wind_m_s=wind_m_s)
    setup, _ = X.prepare_run(name, work, hours=hours, region_path=str(region), world=world)
    return setup, X.policy_warnings(setup)


def test_obstacle_on_a_straight_reach_keeps_the_controlled_drifters_in_the_channel(tmp_path):
    setup, warnings = forecast_run(rivers.straight_reach(tmp_path / "r"), "obstacle", tmp_path / "w", hours=0.2)
    assert warnings == []                                            # the checks pass on this reach ...
    r = X.obstacle(setup, tmp_path / "run", drifters=2, hours=0.2)
    c, p = r["controlled"], r["passive"]
    assert (c["drifters"], p["drifters"]) == (2, 2) and c["grounded"] == 0 <= p["grounded"]   # ... so none grounds
    yc = rivers.Y0 + 40.0 + rivers.REACH_W / 2
    for d, tr in c["tracks"].groupby("drifter"):
        assert (abs(tr["y"] - yc) < rivers.REACH_W / 2).all(), d     # never on a bank (true positions)
        assert tr["x"].iloc[-1] > tr["x"].iloc[0] + 60.0, d          # carried downstream (0.125 m/s, west to east)


def test_obstacle_on_the_meander_passes_its_island_on_the_lane_around_it(tmp_path):
    """The meander's lanes derived from its water: the centre lane goes round the island on one
    side. Safety only: no controlled drifter grounds or touches the island. (Whether they get
    past it is not asserted: released on the dividing streamline, they hold station at the
    island's upstream tip, shore avoidance against the flow — docs/benchmarks.md, "Experiments
    on any region".)"""
    setup, warnings = forecast_run(rivers.derived(tmp_path / "m", "meander", q=120.0), "obstacle", tmp_path / "w",
                                   hours=0.3)
    assert warnings == []
    r = X.obstacle(setup, tmp_path / "run", drifters=2, hours=0.3)
    c, p = r["controlled"], r["passive"]
    assert c["drifters"] == 2 and c["grounded"] == 0 <= p["grounded"]
    x0, x1 = rivers.ISLAND
    for d, tr in c["tracks"].groupby("drifter"):
        assert tr["x"].iloc[0] < x0 - 60.0, d                        # released upstream of the island
        on = (tr["x"] > x0) & (tr["x"] < x1) & (tr["y"] > rivers.Y0 + 135.0) & (tr["y"] < rivers.Y0 + 165.0)
        assert not on.any(), d


def test_path_selection_on_a_fork_sends_each_drifter_down_its_branch(tmp_path):
    """In calm air, so the branches taken are the controller's doing, not the wind's (the
    default 3 m/s westerly, an hour, 6 + 6 drifters: docs/benchmarks.md, "Experiments on any
    region")."""
    setup, warnings = forecast_run(rivers.derived(tmp_path / "f", "fork", q=100.0), "path-selection", tmp_path / "w",
                                   hours=0.3, wind_m_s=0.0)
    assert warnings == []
    assert X.fork_variants(setup.region) == ("east", "west")   # equal shares: the variant names' order
    r = X.path_selection(setup, tmp_path / "run", east=1, west=2, hours=0.3)
    c, p = r["controlled"], r["passive"]
    assert c["drifters"] == p["drifters"] == 3 and c["grounded"] == 0 <= p["grounded"]
    # the mission's split: fsn-01 (the side branch's third) west, the rest east (main)
    want = {"fsn-01": "west", "fsn-02": "east", "fsn-03": "east"}
    jx, jy = rivers.FORK_J
    ended = {}
    for d, tr in c["tracks"].groupby("drifter"):
        x, y = tr["x"].iloc[-1], tr["y"].iloc[-1]
        ended[d] = "west" if (x < jx and y > jy + rivers.FORK_ARM_FROM) else \
            "east" if (x > jx and y > jy + rivers.FORK_ARM_FROM) else None
    assert ended == want
    assert c["assigned"] == 3


def test_a_fast_river_is_warned_about_before_its_drifters_fly_and_none_grounds_more_for_control(tmp_path):
    region = rivers.fast_river(tmp_path / "f", u_m_s=2.0)
    code, f, out, err, both = experiment("obstacle", region, tmp_path / "ws", "--drifters", "2", "--hours", "0.1")
    assert code == 0, err
    warned = [w for w in err.splitlines() if w.startswith("warning: ") and "cannot reach the centre" in w]
    assert warned
    assert both.index(warned[0]) < both.index("\nstart ") < both.index("experiment=obstacle")   # warned before the run
    g, n, pg, pn = check_obstacle_fields(f)
    assert (n, pn) == (2, 2) and g <= pg


def test_a_centre_lane_through_the_island_is_refused_before_anything_flies(tmp_path):
    region = rivers.meander_with_island(tmp_path / "m", lane="through")
    code, f, out, err, _ = experiment("obstacle", region, tmp_path / "ws", "--drifters", "1", "--hours", "0.1")
    assert code == 2 and not f
    (line,) = [w for w in err.splitlines() if w.strip()]
    assert line.startswith("error: ") and "path_variants.main.t_center" in line
    assert not list((tmp_path / "ws").rglob("fsn-*.jsonl"))
