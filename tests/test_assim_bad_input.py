"""Bad input through the whole day (assimilate_day and `driftnav assimilate`): each case has a
clear outcome and nothing is lost — every line is a fix or a quarantined row with a reason.

Cases: an only-actuated track, a single fix, all-null and all-NaN positions, an unknown drifter,
fixes outside the region, and a log chunk collected twice (same bytes under two names)."""

from __future__ import annotations

from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import pytest

from catalog import Catalog
from hardware import fixlog
from tasks.assimilate.analysis import AnalysisSettings
from tasks.assimilate.pipeline import AssimilateSettings
from tasks.ingest import synthetic
from tasks.ingest.region import RegionConfig, stylised_region_path

DATE = "2026-06-03"
T0 = datetime(2026, 6, 3, 19, 0, 0, tzinfo=timezone.utc)  # 12:00 local
# The direct assimilate_day calls here and in test_assim_days check what is kept, counted and
# registered, not the analysis's skill: its hyper-parameters as given, not tuned (the tuning's
# grid search was 4 of the 7 s of each call; the twin tests and the CLI calls tune)
UNTUNED = AssimilateSettings(analysis=AnalysisSettings(tune=False))


def boot(k):
    return f"{k:032x}"


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    """Log files of every bad case plus one good passive track, and the day's forecast."""
    from pyproj import Transformer

    tmp = tmp_path_factory.mktemp("bad")
    region = RegionConfig.load(stylised_region_path())
    grid, water, times, u, v = synthetic.simulate(region, DATE)
    col = int(np.argmax(water.sum(axis=0)))
    rows = np.flatnonzero(water[:, col])
    x0, y0 = grid.x[col], grid.y[rows[len(rows) // 4]]
    inv = Transformer.from_crs(region.crs, "EPSG:4326", always_xy=True)
    logs = tmp / "logs"
    logs.mkdir()

    def write(name, drifter, n, *, mode="drift", position=True, nan=False, far=False, k=1, first=0):
        lines = []
        for i in range(first, n):
            rec = {"drifter": drifter, "boot": boot(k), "seq": i, "t": T0 + timedelta(seconds=2 * i), "mode": mode,
                   "thrust": 0.6 if mode == "actuate" else 0.0, "fix": 1, "sats": 9, "hdop": 0.9}
            if mode == "actuate":
                rec["heading"] = 10.0
            if position:
                x, y = (x0 + 50_000.0 if far else x0), y0 + 0.4 * 2 * i
                lon, lat = inv.transform(x, y)
                rec.update(lat=lat, lon=lon)
            else:
                rec.update(fix=0, sats=0)
            line = fixlog.format_record(rec)
            if nan:
                line = line.replace('"fix":1', '"lat":NaN,"lon":NaN,"fix":1')
            lines.append(line)
        (logs / name).write_text("\n".join(lines) + "\n")

    write("good.jsonl", "fsn-01", 300, k=1)
    write("good-again.jsonl", "fsn-01", 300, k=1)  # the same chunk collected twice
    write("overlap.jsonl", "fsn-01", 300, k=1, first=200)  # a chunk re-sent in part (other bytes, same fixes)
    write("actuated.jsonl", "fsn-02", 40, mode="actuate", k=2)
    write("single.jsonl", "fsn-03", 1, k=3)
    write("nullpos.jsonl", "fsn-04", 20, position=False, k=4)
    write("nanpos.jsonl", "fsn-05", 20, nan=True, k=5)
    write("unknown.jsonl", "zz-99", 30, k=6)
    write("outside.jsonl", "fsn-06", 30, far=True, k=7)
    fc = synthetic.write_forecast(region, DATE, tmp / "forecast.nc")
    return {"tmp": tmp, "logs": logs, "forecast": fc, "fleet": [f"fsn-{k:02d}" for k in range(1, 7)]}


def test_every_bad_case_has_an_outcome_and_nothing_is_lost(case):
    from tasks.assimilate.pipeline import assimilate_day

    tmp = case["tmp"]
    r = assimilate_day(region_path=str(stylised_region_path()), date=DATE, catalog_root=tmp / "cat", out_dir=tmp / "out",
                       forecast_path=case["forecast"], logs=[case["logs"]], known_drifters=case["fleet"],
                       now="2026-06-04T12:00:00Z", settings=UNTUNED)
    n_lines = 300 + 100 + 40 + 1 + 20 + 20 + 30 + 30
    assert r["lines"] == n_lines and r["fixes"] + r["quarantined"] == n_lines
    assert r["quarantine_reasons"] == {"duplicate": 100, "unknown_drifter": 30, "not_finite": 20}
    assert [(Path(c["file"]).name, c["same_as"], c["lines"]) for c in r["repeated_chunks"]] == [("good.jsonl", "good-again.jsonl", 300)]  # files are read in sorted order
    pd_ = r["passive"]["per_drifter"]
    assert pd_["fsn-01"]["velocities"] == 300 - 3
    assert pd_["fsn-02"] == {"fixes": 40, "usable": 0, "not_drift": 40, "velocities": 0}  # only actuated
    assert pd_["fsn-03"]["usable"] == 1 and pd_["fsn-03"]["velocities"] == 0  # a single fix
    assert pd_["fsn-04"]["usable"] == 0  # no positions: flagged missing, kept
    assert pd_["fsn-06"]["usable"] == 0  # outside the region: flagged fail, kept
    assert r["velocities"] == 297 and r["qc"]["flags"].get(9) == 20 and r["qc"]["tests"]["region"] == 30
    cat = Catalog(tmp / "cat")
    assert len(cat.search(kind="log_chunk")) == 8  # the repeated chunk is one asset (same bytes)
    assert cat.sql("SELECT count(*) AS n FROM fixes")["n"].iloc[0] == r["fixes"]
    assert cat.sql("SELECT count(*) AS n FROM fixes WHERE qc_flag = 9")["n"].iloc[0] == 20
    parts = cat.search(kind="fixes")
    assert (parts["media_type"] == "application/vnd.apache.parquet").all()
    assert parts["drifter"].notna().all() and parts["drifter"].is_unique  # one file per (date, drifter)
    (traj,) = cat.search(kind="trajectory")["id"]     # the day's CF file of every drifter, from those rows
    parents = cat.lineage(traj)
    assert set(parents[parents["depth"] == 1]["id"]) == set(parts["id"])
    assert cat.sql("SELECT count(*) AS n FROM velocities")["n"].iloc[0] == 297
    lin = cat.lineage(r["ids"]["analysis"])
    assert {"velocities", "forecast"} <= set(lin["kind"])
    # run again: nothing appended twice (exactly once per chunk)
    r2 = assimilate_day(region_path=str(stylised_region_path()), date=DATE, catalog_root=tmp / "cat",
                        out_dir=tmp / "out", forecast_path=case["forecast"], logs=[case["logs"]],
                        known_drifters=case["fleet"], now="2026-06-04T12:00:00Z", settings=UNTUNED)
    assert r2["new_chunks"] == 0
    assert cat.sql("SELECT count(*) AS n FROM fixes")["n"].iloc[0] == r["fixes"]
    assert cat.sql("SELECT count(*) AS n FROM velocities")["n"].iloc[0] == 297


@pytest.mark.usefixtures("prefect_harness")
def test_cli_assimilate_prints_the_outcome_and_refuses_bad_arguments(case, capfd):
    """``driftnav assimilate`` in this process (flows.cli.main, as the entry point runs it), on
    the session's Prefect server."""
    from flows.cli import main

    tmp = case["tmp"]
    argv = ["assimilate", "--date", DATE, "--region", str(stylised_region_path()), "--logs", str(case["logs"]),
            "--forecast", str(case["forecast"]), "--out", str(tmp / "ws")]
    for d in case["fleet"]:
        argv += ["--drifter", d]
    capfd.readouterr()
    code = main(argv)
    out, err = capfd.readouterr()
    assert code == 0, err[-2000:]
    last = [ln for ln in out.splitlines() if ln.startswith("assimilated ")][-1]
    assert last.startswith(f"assimilated date={DATE} fixes=") and " quarantined=150 velocities=297 " in last
    assert "duplicate 100" in out and "unknown_drifter 30" in out and "repeated chunk" in out
    code = main(["assimilate", "--date", DATE, "--logs", str(tmp / "nowhere"), "--out", str(tmp / "ws2")])
    out, err = capfd.readouterr()
    assert code == 2 and "does not exist (--logs" in err and len(err.strip().splitlines()) == 1


def test_collected_chunks_are_read_from_the_catalog_and_not_appended_again(case):
    """As after `driftnav collect`: log_chunk assets whose fixes are already in the table."""
    from tasks.assimilate.parse import parse_logs
    from tasks.assimilate.pipeline import assimilate_day

    tmp = case["tmp"]
    region = RegionConfig.load(stylised_region_path())
    cat = Catalog(tmp / "collected")
    files = sorted(case["logs"].glob("*.jsonl"))
    ids = [cat.register_bytes(f.read_bytes(), "log_chunk", suffix=".jsonl", region=region.region_id) for f in files]
    parsed = parse_logs([(f.name, f.read_bytes()) for f in files], region=region)
    fx = parsed.fixes.copy()
    fx.loc[~np.isfinite(fx["x"].to_numpy(float)), "qc_flag"] = 9
    cat.append_fixes(fx, crs=region.crs, derived_from=sorted(set(ids)))
    n_fixes = cat.sql("SELECT count(*) AS n FROM fixes")["n"].iloc[0]
    r = assimilate_day(region_path=str(stylised_region_path()), date=DATE, catalog_root=tmp / "collected",
                       out_dir=tmp / "out2", forecast_path=case["forecast"], known_drifters=case["fleet"],
                       now="2026-06-04T12:00:00Z", settings=UNTUNED)
    assert r["log_chunks"] == 8 and r["new_chunks"] == 0 and r["velocities"] == 297
    assert cat.sql("SELECT count(*) AS n FROM fixes")["n"].iloc[0] == n_fixes
    assert set(cat.lineage(r["ids"]["velocities"][0])["kind"]) >= {"fixes"}
