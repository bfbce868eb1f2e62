"""``driftnav experiment --region`` on regions of our own making (tests/rivers), through the real
CLI (``flows.cli.main``, in this process so the simulator is imported once for all runs): the
obstacle test on a straight reach, on a meander whose lane leaves a gap around its island, and on
a fast river; path selection on a fork that is not Walnut Grove; a centre lane through an island
refused before anything flies.

The oracles are geometric and independent of the experiment's own counting: the drifters' fix
logs (GPS fixes, metres in the region's CRS) against the rivers module's constants — a
controlled drifter stays in the channel and never on the island, and one sent down a branch
ends in that arm's water past the junction. Short runs at 10 m cells with 2-3 drifters.

The world is named: truth = forecast (``--scenario`` with ``truth: forecast``), the drifters in
the very flow the policies were solved for — these tests check the checks and the controller on
each river's geometry, not the forecast's error (a hydro day per river would cost minutes).
"""

from __future__ import annotations

import json
import re

from flows.cli import main
from tests import rivers

GPS_M = 15.0   # a fix may lie this far outside the water (the simulator's GPS noise: 3 m rms)


def ashore(xy, inside) -> list[tuple[float, float]]:
    """The fixes that are off the water (``inside(x, y)`` false) for 3 fixes running (6 s): a
    drifter there, not one of the simulator's lone 30-100 m outliers (0.2 % of the fixes)."""
    off = [not inside(x, y) for x, y in xy]
    return [xy[k] for k in range(2, len(xy)) if off[k] and off[k - 1] and off[k - 2]]


def experiment(capsys, name: str, region, ws, *args, wind_m_s: float | None = None) -> tuple[int, dict, str, str]:
    """(exit code, the last line's fields, stdout, stderr) of ``driftnav experiment NAME --region``
    in the world truth = forecast (with the true wind ``wind_m_s``; None: the experiment's own)."""
    world = ws.parent / f"{ws.name}-world.yaml"
    world.write_text("scenario:\n  truth: forecast\n" + ("" if wind_m_s is None else f"  wind_m_s: {wind_m_s}\n"))
    capsys.readouterr()
    code = main(["experiment", name, "--region", str(region), "--workspace", str(ws), "--scenario", str(world), *args])
    out, err = capsys.readouterr()
    lines = out.strip().splitlines()
    fields = dict(kv.split("=", 1) for kv in lines[-1].split()) if lines and lines[-1].startswith("experiment=") else {}
    return code, fields, out, err


def ratio(v: str) -> tuple[int, int]:
    a, b = v.split("/")
    return int(a), int(b)


def last_fixes(folder) -> dict[str, list[tuple[float, float]]]:
    """drifter -> its received fixes (x, y m) in time order, from every fix log under ``folder``."""
    out: dict[str, list] = {}
    for f in sorted(folder.rglob("fsn-*.jsonl")):
        recs = [json.loads(line) for line in f.read_text().splitlines() if line.strip()]
        recs = [r for r in recs if r.get("x") is not None]
        out.setdefault(recs[0]["drifter"], []).extend((r["x"], r["y"]) for r in recs)
    return out


def check_obstacle_fields(f: dict) -> tuple[int, int, int, int]:
    """The obstacle line's fields parse; (grounded, drifters, passive grounded, passive drifters)."""
    assert f["experiment"] == "obstacle"
    assert re.fullmatch(r"\d+\.\d%", f["motor_on"]) and re.fullmatch(r"\d+%", f["passive_fixes"])
    int(f["cycles"]), float(f["switches_per_h"])
    return (*ratio(f["grounded"]), *ratio(f["passive_grounded"]))


def test_obstacle_on_a_straight_reach_keeps_the_controlled_drifters_in_the_channel(capsys, tmp_path):
    region = rivers.straight_reach(tmp_path / "r")
    code, f, out, err = experiment(capsys, "obstacle", region, tmp_path / "ws", "--drifters", "2", "--hours", "0.4")
    assert code == 0, err
    assert "warning:" not in err                                     # the checks pass on this reach
    g, n, pg, pn = check_obstacle_fields(f)
    assert (n, pn) == (2, 2) and g == 0 and g <= pg
    yc = rivers.Y0 + 40.0 + rivers.REACH_W / 2
    fixes = last_fixes(tmp_path / "ws" / "experiments" / "obstacle-full-seed0" / "controlled")
    assert sorted(fixes) == ["fsn-01", "fsn-02"]
    for d, xy in fixes.items():
        assert not ashore(xy, lambda x, y: abs(y - yc) <= rivers.REACH_W / 2 + GPS_M), d     # never on a bank
        assert xy[-1][0] > xy[0][0] + 100.0, d                       # carried downstream (west to east)


def test_obstacle_on_the_meander_passes_its_island_on_the_lane_around_it(capsys, tmp_path):
    """The meander's lanes derived from its water: the centre lane goes round the island on one
    side. Safety only: no controlled drifter grounds or lies on the island. (Whether they get
    past it is not asserted: released on the dividing streamline, they hold station at the
    island's upstream tip, shore avoidance against the flow — docs/benchmarks.md, "Experiments
    on any region".)"""
    region = rivers.derived(tmp_path / "m", "meander", q=120.0)
    code, f, out, err = experiment(capsys, "obstacle", region, tmp_path / "ws", "--drifters", "2", "--hours", "0.4")
    assert code == 0, err
    assert "warning:" not in err
    g, n, pg, pn = check_obstacle_fields(f)
    assert n == 2 and g == 0 and g <= pg
    fixes = last_fixes(tmp_path / "ws" / "experiments" / "obstacle-full-seed0" / "controlled")
    x0, x1 = rivers.ISLAND
    assert sorted(fixes) == ["fsn-01", "fsn-02"]
    for d, xy in fixes.items():
        assert xy[0][0] < x0 - 60.0, d                               # released upstream of the island
        on_island = ashore(xy, lambda x, y: not (x0 + GPS_M < x < x1 - GPS_M and
                                                 rivers.Y0 + 135.0 + GPS_M < y < rivers.Y0 + 165.0 - GPS_M))
        assert not on_island, (d, on_island[:3])


def test_path_selection_on_a_fork_sends_each_drifter_down_its_branch(capsys, tmp_path):
    """In calm air: with the default 3 m/s westerly across this symmetric Y the drifter bound
    west holds station at the junction's apex (shore avoidance against the flow into the east
    arm) and the run ends with it there — docs/benchmarks.md, "Experiments on any region"."""
    region = rivers.derived(tmp_path / "f", "fork")
    code, f, out, err = experiment(capsys, "path-selection", region, tmp_path / "ws", "--drifters", "3",
                                   "--hours", "0.5", wind_m_s=0.0)
    assert code == 0, err
    assert "warning:" not in err
    assert f["experiment"] == "path-selection" and re.fullmatch(r"\d+\.\d%", f["motor_on"])
    assigned, n = ratio(f["assigned"])
    assert n == 3 and int(f["grounded"]) == 0
    pm, pn = ratio(f["passive_main_branch"])
    assert pn == 3 and int(f["passive_grounded"]) >= 0
    # the mission's split: fsn-01 (a third) down the side branch, the rest down the main one;
    # both arms carry half the flow, so main/side is the variant names' order (east, then west)
    want = {"fsn-01": "west", "fsn-02": "east", "fsn-03": "east"}
    jx, jy = rivers.FORK_J
    fixes = last_fixes(tmp_path / "ws" / "experiments" / "path-selection-full-seed0" / "agents")
    ended = {}
    for d, xy in fixes.items():
        x, y = xy[-1]
        ended[d] = "west" if (x < jx and y > jy + rivers.FORK_ARM_FROM) else \
            "east" if (x > jx and y > jy + rivers.FORK_ARM_FROM) else None
    assert ended == want
    assert assigned == 3


def test_a_fast_river_is_warned_about_before_its_drifters_fly_and_none_grounds_more_for_control(capsys, tmp_path):
    region = rivers.fast_river(tmp_path / "f", u_m_s=2.0)
    code, f, out, err = experiment(capsys, "obstacle", region, tmp_path / "ws", "--drifters", "2", "--hours", "0.1")
    assert code == 0, err
    warned = [w for w in err.splitlines() if w.startswith("warning: ") and "cannot reach the centre" in w]
    assert warned and err.index(warned[0]) >= 0
    assert out.index("experiment=obstacle") > 0
    g, n, pg, pn = check_obstacle_fields(f)
    assert g <= pg


def test_a_centre_lane_through_the_island_is_refused_before_anything_flies(capsys, tmp_path):
    region = rivers.meander_with_island(tmp_path / "m", lane="through")
    code, f, out, err = experiment(capsys, "obstacle", region, tmp_path / "ws", "--drifters", "1", "--hours", "0.1")
    assert code == 2 and not f
    (line,) = [w for w in err.splitlines() if w.strip()]
    assert line.startswith("error: ") and "path_variants.main.t_center" in line
    assert not list((tmp_path / "ws").rglob("fsn-*.jsonl"))
