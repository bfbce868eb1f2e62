"""One day at a time: a day without fixes is refused in one line with nothing registered (it
used to register a 0-observation analysis that the next daily reported as a correction), QC
counts cover the requested day only, an analysis without observations never passes the gate,
and the command exits 1 on an empty day."""

from __future__ import annotations

import contextlib
import io
import json
import sys
import threading
from collections import Counter
from datetime import timedelta

import pytest

from catalog import Catalog
from hardware import fixlog
from tasks.ingest import region as R
from tasks.ingest import tides
from tasks.ingest.region import stylised_region_path
from test_assim_bad_input import DATE, T0, UNTUNED, boot, case  # noqa: F401  (the module fixture: logs + forecast)

NEXT_DAY_FIXES = 120


@pytest.fixture(scope="module")
def two_days(case):  # noqa: F811
    """The bad-input logs (all on DATE) plus one passive track of NEXT_DAY_FIXES fixes a day later."""
    logs = case["tmp"] / "two-days"
    logs.mkdir()
    for f in case["logs"].glob("*.jsonl"):
        (logs / f.name).write_bytes(f.read_bytes())
    first = json.loads((case["logs"] / "good.jsonl").read_text().splitlines()[0])
    lines = []
    for i in range(NEXT_DAY_FIXES):
        rec = {**first, "boot": boot(40), "seq": i, "t": T0 + timedelta(days=1, seconds=2 * i)}
        rec["t"] = rec["t"]
        lines.append(fixlog.format_record(rec))
    (logs / "next-day.jsonl").write_text("\n".join(lines) + "\n")
    return logs


def nothing_registered(root) -> bool:
    """No catalog database yet, or one without a single asset row."""
    if not (root / "catalog.duckdb").exists():
        return True
    return Catalog(root).sql("SELECT count(*) AS n FROM assets")["n"].iloc[0] == 0


def run_day(case, logs, date, cat):  # noqa: F811
    from tasks.assimilate.pipeline import assimilate_day

    return assimilate_day(region_path=str(stylised_region_path()), date=date, catalog_root=cat,
                          out_dir=case["tmp"] / f"out-{date}", forecast_path=case["forecast"], logs=[logs],
                          known_drifters=case["fleet"], now="2026-06-05T12:00:00Z", settings=UNTUNED)


def test_a_day_without_fixes_is_refused_and_registers_nothing(case, tmp_path):  # noqa: F811
    from tasks.assimilate.pipeline import EmptyDayError

    with pytest.raises(EmptyDayError) as exc:
        run_day(case, case["logs"], "2026-06-10", tmp_path / "cat")
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("no fixes on 2026-06-10 (America/Los_Angeles) in 8 log chunk(s)")
    assert "nothing assimilated or registered" in msg and "--date" in msg
    assert nothing_registered(tmp_path / "cat")


def test_qc_counts_are_the_days_only(case, two_days, tmp_path):  # noqa: F811
    r = run_day(case, two_days, DATE, tmp_path / "cat")
    assert r["fixes"] - r["fixes_of_day"] == NEXT_DAY_FIXES           # the other day's fixes are parsed...
    assert sum(r["qc"]["flags"].values()) == r["fixes_of_day"]        # ...but not counted in the day's QC
    assert sum(r["qc_all_dates"]["flags"].values()) == r["fixes"]
    nxt = run_day(case, two_days, "2026-06-04", tmp_path / "cat")
    assert nxt["fixes_of_day"] == NEXT_DAY_FIXES and sum(nxt["qc"]["flags"].values()) == NEXT_DAY_FIXES


def test_the_gate_never_applies_an_analysis_without_observations(tmp_path):
    from tasks.assimilate.feedback import day_gate, latest_analysis

    assert day_gate(0) == {"applied": False, "reason": "not applied: the analysis assimilated no observations"}
    assert day_gate(42) == {"applied": True, "reason": "applied: 42 observations assimilated"}
    cat = Catalog(tmp_path / "cat")
    ids = {n: cat.register_bytes(f"analysis {n}".encode(), "analysis", suffix=".nc", region="r",
                                 properties={"analysis_date": d, "n_obs": n})
           for n, d in ((5, "2026-06-01"), (0, "2026-06-02"))}
    row = latest_analysis(tmp_path / "cat", "r", "2026-06-03")
    assert row["id"] == ids[5]          # the newer, empty one is passed over


@pytest.fixture(scope="module")
def json_day(case, prefect_harness, tmp_path_factory):  # noqa: F811
    """``driftnav assimilate --format json`` of DATE in this process (flows.cli.main, as the entry
    point runs it), once for the two tests below: (exit code, stdout, stderr, calls), ``calls``
    counted with a profiler hook on the functions' code objects (every thread, however the modules
    imported them) across the whole command, the flow inside it. One tuned analysis of the day for
    both (each was its own run, ~8 CPU-s). The CLI (Prefect, typer) is imported here, when the
    fixture runs, not when a worker collects the module."""
    from flows.cli import main

    ws = tmp_path_factory.mktemp("json-day") / "ws"
    watched = {R.RegionConfig.load.__func__.__code__: "load", R.region_grid.__code__: "region_grid",
               tides.region_phases.__code__: "region_phases"}
    calls: Counter = Counter()

    def hook(frame, event, arg):
        if event == "call" and frame.f_code in watched:
            calls[watched[frame.f_code]] += 1

    out, err = io.StringIO(), io.StringIO()
    threading.setprofile(hook)
    sys.setprofile(hook)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(["assimilate", "--date", DATE, "--region", str(stylised_region_path()), "--logs",
                         str(case["logs"]), "--forecast", str(case["forecast"]), "--workspace", str(ws),
                         "--format", "json", *sum((["--drifter", d] for d in case["fleet"]), [])])
    finally:
        sys.setprofile(None)
        threading.setprofile(None)
    return code, out.getvalue(), err.getvalue(), calls


@pytest.mark.usefixtures("prefect_harness")
def test_cli_assimilate_of_an_empty_day_exits_1_in_one_line(case, json_day, capfd, tmp_path):  # noqa: F811
    from flows.cli import main

    capfd.readouterr()
    code = main(["assimilate", "--date", "2026-06-10", "--region", str(stylised_region_path()), "--logs",
                 str(case["logs"]), "--forecast", str(case["forecast"]), "--workspace", str(tmp_path / "ws")])
    out, err = capfd.readouterr()
    assert code == 1 and err.startswith("error: no fixes on 2026-06-10") and len(err.strip().splitlines()) == 1, err
    assert nothing_registered(tmp_path / "ws" / "catalog")
    # the day that has them, as JSON: the gate and tomorrow's analysis in the summary
    code, out, err, _ = json_day
    assert code == 0, err[-2000:]
    r = json.loads(out)
    assert r["velocities"] == 297
    # the summary carries the scored gate's own decision on the analysis it wrote, and tomorrow
    # follows it: that analysis when applied, the forecast alone when refused
    from tasks.assimilate import gate

    d = gate.decide(r["analysis_path"])
    assert r["gate"] == {"applied": d.applied, "reason": d.reason}
    expect = ({"date": "2026-06-04", "analysis": r["ids"]["analysis"],
               "line": f"analysis {r['ids']['analysis']} of {DATE} (with --assimilate or forecast.assimilate)"}
              if d.applied else {"date": "2026-06-04", "analysis": None,
                                 "line": "the forecast alone (no applicable analysis)"})
    assert r["tomorrow"] == expect


def test_the_assimilate_flow_loads_the_region_and_builds_its_grid_once(json_day):
    """One config load, one solve grid, one set of tide phases per run of the command (the
    assimilate flow and the CLI around it; json_day counts them)."""
    code, out, err, calls = json_day
    assert code == 0, err[-2000:]
    r = json.loads(out)
    assert r["velocities"] == 297 and r["collect"]["line"] == "collect skipped: logs given"
    assert calls == {"load": 1, "region_grid": 1, "region_phases": 1}, calls
