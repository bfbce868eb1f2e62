"""``driftnav catalog sql`` through the whole CLI (``flows.cli.main``, as the console script runs
it): DATE and TIMESTAMP columns print (the README's own examples), ``--format csv|json`` give the
values of rows constructed here, and errors are one line with the README's exit codes."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pandas as pd
import pytest

from catalog import Catalog
from flows.cli import main

CRS = "EPSG:32610"
T0 = pd.Timestamp("2026-06-03T23:59:58Z")  # the fixes cross a UTC midnight: two DATE partitions


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """A catalog with 4 fixes (drifter 17, one NULL position, a fractional second) and 2
    passive velocities, every value known here."""
    root = tmp_path_factory.mktemp("sqlcli") / "catalog"
    cat = Catalog(root)
    times = [T0, T0 + pd.Timedelta(seconds=1.5), T0 + pd.Timedelta(seconds=2), T0 + pd.Timedelta(seconds=4)]
    cat.append_fixes(pd.DataFrame({
        "drifter": "17", "boot_id": "b1", "seq": np.arange(4, dtype="int64"), "time": pd.DatetimeIndex(times),
        "x": [629000.0, 629001.5, np.nan, 629004.0], "y": [4233000.0, 4233000.0, np.nan, 4233001.0],
        "lon": [-121.51, -121.51, np.nan, -121.51], "lat": [38.24, 38.24, np.nan, 38.24],
        "mode": ["drift", "drift", "drift", "actuate"], "hdop": np.array([0.9, 1.1, 2.5, 0.9], "float32"),
        "region": "walnut_grove", "mission": "m-0603", "qc_flag": np.array([1, 1, 9, 1], "uint8")}), crs=CRS)
    cat.append_velocities(pd.DataFrame({
        "drifter": "17", "time": pd.DatetimeIndex([T0, T0 + pd.Timedelta(seconds=2)]),
        "x": [629000.0, 629003.0], "y": [4233000.0, 4233000.5], "lon": -121.51, "lat": 38.24,
        "u": [0.25, -0.5], "v": [0.125, 0.0], "u_err": 0.05, "v_err": 0.05, "tide_phase": "ebb",
        "region": "walnut_grove", "mission": "m-0603", "qc_flag": np.array([1, 1], "uint8")}), crs=CRS)
    return str(root)


def _run(capsys, *args):
    code = main(["catalog", *args])
    out, err = capsys.readouterr()
    return code, out, err


def test_readme_examples_print_dates_and_times(root, capsys):
    code, out, err = _run(capsys, "sql", "select * from velocities limit 3", "--catalog", root)
    assert code == 0, err
    assert "2 row(s)" in out and "2026-06-03 23:59:58Z" in out and "2026-06-04 00:00:00Z" in out
    assert "2026-06-03" in out and "2026-06-04" in out  # the DATE partition column
    code, out, err = _run(capsys, "sql", "select * from fixes", "--catalog", root)
    assert code == 0, err
    assert "4 row(s)" in out and "2026-06-03 23:59:59.500000Z" in out


def test_csv_is_the_constructed_rows(root, capsys):
    code, out, err = _run(capsys, "sql", "select seq, time, date, x, hdop, mode, qc_flag from fixes order by seq",
                          "--format", "csv", "--catalog", root)
    assert code == 0, err
    rows = list(csv.reader(io.StringIO(out)))
    assert rows == [
        ["seq", "time", "date", "x", "hdop", "mode", "qc_flag"],
        ["0", "2026-06-03T23:59:58Z", "2026-06-03", "629000.0", "0.9", "drift", "1"],
        ["1", "2026-06-03T23:59:59.500000Z", "2026-06-03", "629001.5", "1.1", "drift", "1"],
        ["2", "2026-06-04T00:00:00Z", "2026-06-04", "", "2.5", "drift", "9"],  # NULL x: an empty cell
        ["3", "2026-06-04T00:00:02Z", "2026-06-04", "629004.0", "0.9", "actuate", "1"],
    ]


def test_json_is_an_array_of_the_constructed_rows(root, capsys):
    code, out, err = _run(capsys, "sql", "select seq, time, date, x, hdop from fixes where seq in (1, 2) order by seq",
                          "--format", "json", "--catalog", root)
    assert code == 0, err
    assert json.loads(out) == [
        {"seq": 1, "time": "2026-06-03T23:59:59.500000Z", "date": "2026-06-03", "x": 629001.5, "hdop": 1.1},
        {"seq": 2, "time": "2026-06-04T00:00:00Z", "date": "2026-06-04", "x": None, "hdop": 2.5},
    ]
    # the JSON column of the index comes back as an object, not as text; times are UTC
    code, out, err = _run(capsys, "sql", "select kind, properties, time_start from assets where kind = 'velocities' "
                          "order by time_start", "--format", "json", "--catalog", root)
    assert code == 0, err
    got = json.loads(out)
    assert [r["properties"]["date"] for r in got] == ["2026-06-03", "2026-06-04"]
    assert [r["properties"]["rows"] for r in got] == [1, 1]
    assert [r["time_start"] for r in got] == ["2026-06-03T23:59:58Z", "2026-06-04T00:00:00Z"]
    # a literal of every awkward type, each as the module docstring of catalog.sqlout says
    code, out, err = _run(capsys, "sql", "select DATE '2026-06-03' d, TIMESTAMP '2026-06-03 10:00:01' ts, "
                          "INTERVAL 90 MINUTE i, 'inf'::DOUBLE f, [DATE '2026-01-02'] l, {'a': 1} s, NULL::INTEGER n",
                          "--format", "json", "--catalog", root)
    assert code == 0, err
    assert json.loads(out) == [{"d": "2026-06-03", "ts": "2026-06-03T10:00:01", "i": "P0DT1H30M0S", "f": None,
                                "l": ["2026-01-02"], "s": {"a": 1}, "n": None}]
    code, out, _ = _run(capsys, "sql", "select 1 as one where false", "--format", "json", "--catalog", root)
    assert code == 0 and json.loads(out) == []
    code, out, _ = _run(capsys, "sql", "select seq from fixes order by seq", "--format", "csv", "--max-rows", "2",
                        "--catalog", root)
    assert code == 0 and out.splitlines() == ["seq", "0", "1"]


@pytest.mark.parametrize("args, code, words", [
    (["sql", "select * from nowhere"], 2, "nowhere"),  # a bad query
    (["sql", "DELETE FROM assets"], 2, "read-only"),
    (["sql", "select 1", "--format", "xml"], 2, "--format"),
    (["show", "policy:0000000000000000"], 2, "no asset"),  # an unknown catalog id: bad input
])
def test_errors_are_one_line_with_the_documented_code(root, capsys, args, code, words):
    got, out, err = _run(capsys, *args, "--catalog", root)
    assert got == code
    assert len(err.strip().splitlines()) == 1 and words in err and "Traceback" not in err


def test_a_folder_without_a_catalog_is_bad_input(tmp_path, capsys):
    got, out, err = _run(capsys, "sql", "select 1", "--catalog", str(tmp_path / "nothing-here"))
    assert got == 2 and len(err.strip().splitlines()) == 1 and "--catalog" in err
    assert not (tmp_path / "nothing-here").exists()
