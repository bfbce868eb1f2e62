"""The ``driftnav`` command line as people use it: help without markup and with the exit codes,
bad input refused in one line (exit 2) before Prefect starts or anything is written, a failed run
in one line (exit 1), tracebacks only with --debug, ``serve`` refusing to run without a Prefect
server, and the README's commands working straight after the demo."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def cli(capfd, *argv) -> tuple[int, str, str]:
    """``driftnav ARGV`` in this process (flows.cli.main, exactly what the entry point runs)."""
    from flows.cli import main

    capfd.readouterr()
    code = main(list(argv))
    out, err = capfd.readouterr()
    return code, out, err


def test_help_lists_commands_and_exit_codes(capfd):
    """In this process (the entry point's own start is test_serve_without_server_says_how's)."""
    code, out, _ = cli(capfd, "--help")
    assert code == 0
    for cmd in ("daily", "mission", "serve", "demo", "catalog"):
        assert cmd in out
    text = " ".join(out.split())
    assert "Exit codes: 0 success; 1 the run failed" in text and "2 bad command line or input" in text
    assert "--debug" in text


def command_paths(command, prefix=()):
    yield prefix
    for name, sub in getattr(command, "commands", {}).items():
        yield from command_paths(sub, (*prefix, name))


def test_no_help_text_shows_rst_markup(capfd):
    from flows.cli import build_command

    paths = list(command_paths(build_command()))
    assert ("catalog", "ls") in paths and ("daily",) in paths
    for path in paths:
        code, out, err = cli(capfd, *path, "--help")
        assert code == 0 and "Usage: driftnav" in out, (path, out, err)
        assert "``" not in out, (path, out)


def test_command_lists_show_each_first_sentence_whole(capfd, monkeypatch):
    """In every group's list of commands (``driftnav --help``, ``driftnav catalog --help`` ...)
    each command's first sentence is on one line, as its docstring's first paragraph says it,
    not cut where the docstring's source lines break (on a terminal wide enough for it)."""
    from flows.cli import build_command

    monkeypatch.setenv("COLUMNS", "300")
    groups = [p for p in command_paths(build_command()) if p == () or p == ("catalog",) or p == ("fleet",)]
    for path in groups:
        group = build_command()
        for name in path:
            group = group.commands[name]
        code, out, err = cli(capfd, *path, "--help")
        assert code == 0, (path, err)
        shown = [" ".join(line.strip("│ ").split()) for line in out.splitlines()]
        for name, sub in group.commands.items():
            first = " ".join(sub.help.split("\n\n")[0].split()).split(". ")[0]
            assert any(line.startswith(f"{name} ") and first in line for line in shown), (path, name, first, out)


BAD_INPUTS = [
    (["daily", "--date", "03/06/2026"], "--date", "YYYY-MM-DD"),
    (["daily", "--date", "2026-02-30"], "--date", "calendar day"),
    (["daily", "--region", "no/such/region.yaml"], "--region", "does not exist"),
    (["daily", "--resolution", "0"], "--resolution", "> 0"),
    (["daily", "--resolution", "-5"], "--resolution", "> 0"),
    (["daily", "--phases", "0"], "--phases", "at least 1"),
    (["daily", "--variant", "north"], "--variant", "configured: west, east"),
    (["daily", "--workers", "0"], "--workers", "at least 1"),
    (["daily", "--v-shore-threshold", "-1"], "--v-shore-threshold", "> 0"),
    (["daily", "--method", "fmm"], "--method", "levelset or sweep"),
    (["daily", "--forecast-url", "ftp://example.org/x.nc"], "--forecast-url", "URL"),
    (["daily", "--dask-address", "localhost"], "--dask-address", "tcp://host:8786"),
    (["daily", "--no-such-flag"], "--no-such-flag", "No such option"),
    (["mission", "no-such-mission"], "NAME", "embedded missions"),
    (["mission", "m", "--assign", "east"], "--assign", "VARIANT=COUNT"),
    (["mission", "m", "--assign", "north=3"], "--assign", "unknown path variant"),
    (["serve", "--timezone", "Mars/Olympus"], "--timezone", "unknown time zone"),
    (["serve", "--cron", "every day"], "--cron", "not a cron expression"),
]


@pytest.mark.parametrize("argv, flag, why", BAD_INPUTS, ids=[" ".join(a) for a, _, _ in BAD_INPUTS])
def test_bad_input_is_one_line_exit_2_before_anything_starts(argv, flag, why, capfd, tmp_path, monkeypatch):
    import flows.daily
    import flows.mission

    def started(*a, **k):
        raise AssertionError("a flow was started")

    monkeypatch.setattr(flows.daily, "run_daily", started)
    monkeypatch.setattr(flows.mission, "run_mission", started)
    monkeypatch.chdir(tmp_path)
    code, out, err = cli(capfd, *argv, *(["--out", str(tmp_path / "ws")] if argv[0] != "serve" else []))
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert flag in lines[0] and why in lines[0], lines[0]
    assert "Traceback" not in err + out
    assert list(tmp_path.iterdir()) == []  # no workspace, no cache folder


def test_debug_adds_the_traceback(capfd, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = cli(capfd, "--debug", "daily", "--date", "2026-13-01")
    assert code == 2 and "Traceback" in err and err.strip().splitlines()[-1].startswith("error: ")


def test_unwritable_catalog_is_refused_before_any_solve(capfd, tmp_path, monkeypatch, read_only):
    import flows.daily

    monkeypatch.setattr(flows.daily, "run_daily", lambda **k: pytest.fail("a flow was started"))
    ws = tmp_path / "ws"
    (ws / "catalog").mkdir(parents=True)
    with read_only(ws / "catalog"):
        code, _, err = cli(capfd, "daily", "--out", str(ws), "--date", "2026-06-03")
    assert code == 2
    (line,) = err.strip().splitlines()
    assert line.startswith("error: catalog root") and "--catalog or DRIFTNAV_CATALOG" in line
    assert sorted(p.name for p in ws.iterdir()) == ["catalog"]


def test_serve_without_server_says_how(capfd):
    """In this process (a ``driftnav`` subprocess was ~4.5 CPU-s of start-up), PREFECT_API_URL
    naming a port nobody serves, as the environment variable would set it."""
    from prefect.settings import PREFECT_API_URL, temporary_settings

    with temporary_settings(updates={PREFECT_API_URL: "http://127.0.0.1:9/api"}):
        code, _, err = cli(capfd, "serve")
    assert code == 2
    assert "prefect server start" in err and "not reachable" in err


def test_parse_assignments_counts_ranges_and_errors():
    from tasks.mission import parse_assignments

    a = parse_assignments({"east": 10, "west": "fsn-11..fsn-30"})
    assert sum(v == "east" for v in a.values()) == 10 and sum(v == "west" for v in a.values()) == 20
    assert sorted(a) == [f"fsn-{i:02d}" for i in range(1, 31)]
    with pytest.raises(ValueError, match="assigned twice"):
        parse_assignments({"east": ["fsn-01"], "west": ["fsn-01"]})
    with pytest.raises(ValueError, match="range"):
        parse_assignments({"east": "fsn-1..x"})


def test_summary_tables_fit_80_columns_with_the_phase_fields():
    import io

    from rich.console import Console

    from flows.tables import print_summary

    rows = [{"variant": v, "phase": f"p{i:02d}", "cached": i % 2 == 0, "seconds": 123.4, "danger_frac": 0.1234,
             "target_frac": 1.0, "reach_center_frac": 0.999, "valid_from": "2026-06-03T07:00:00+00:00",
             "valid_to": "2026-06-03T13:00:00+00:00", "phase_rule": "tide", "delta_p95_m_s": 0.0123,
             "delta_max_m_s": 0.4567} for v in ("west-long-variant", "east") for i in range(12)]
    buf = io.StringIO()
    print_summary({"rows": rows, "timings": {"pull": 1.0, "ingest": 2.0, "solve+plot": 3.0}},
                  "mission walnut-grove-split (10 -> east, 20 -> west)", Console(file=buf, width=80))
    lines = buf.getvalue().splitlines()
    assert max(len(line) for line in lines) <= 80
    assert "…" not in buf.getvalue()
    assert any(re.search(r"west-long-variant\s+p03\s+no\s+123\.4\s+12\.3\s+100\.0\s+99\.9", line) for line in lines)
    assert any(re.search(r"p03\s+06-03 07:00-13:00\s+tide\s+0\.012\s+0\.457", line) for line in lines)


@pytest.mark.usefixtures("prefect_harness")
def test_a_failed_run_is_one_line_exit_1(capfd, tmp_path):
    """A forecast server that is not there: the run starts and fails; one line, no traceback."""
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code, _, err = cli(capfd, "daily", "--out", str(tmp_path / "ws"), "--date", "2026-06-03", "--resolution", "20",
                       "--clock-windows", "2", "--forecast-url", f"http://127.0.0.1:{port}/forecast.nc")
    assert code == 1
    assert "Traceback" not in err, err
    errors = [line for line in err.splitlines() if "error" in line.lower()]
    assert len(errors) == 1 and errors[0].startswith("error: ") and f"127.0.0.1:{port}" in errors[0], err
    assert "--forecast-url" in errors[0], err          # the flag that sets the URL
    assert len(err.strip().splitlines()) == 1, err     # no Prefect log lines before the one line


@pytest.mark.usefixtures("prefect_harness")
def test_readme_commands_work_straight_after_the_demo(capfd, tmp_path, monkeypatch):
    """``make demo`` runs ``driftnav demo``; README's next commands read the same workspace."""
    from catalog import Catalog
    from tasks.ingest.region import RegionConfig, default_region_path

    monkeypatch.chdir(tmp_path)
    code, out, err = cli(capfd, "demo", "--resolution", "20", "--clock-windows", "2")
    assert code == 0, err
    table = out[:out.index("policies and plots")]
    assert max(len(line) for line in table.splitlines()) <= 80  # stdout is not a terminal: 80 columns
    ids = list(Catalog(str(tmp_path / "driftnav-data" / "catalog")).search(kind="policy")["id"])
    assert len(ids) == 4
    readme = (ROOT / "README.md").read_text()
    assert ".venv/bin/driftnav catalog ls --kind policy" in readme
    code, out, err = cli(capfd, "catalog", "ls", "--kind", "policy")
    assert code == 0 and all(i in out for i in ids), out + err
    for sub in ("show", "map"):
        assert f".venv/bin/driftnav catalog {sub} ID" in readme
    code, out, _ = cli(capfd, "catalog", "show", ids[0])
    assert code == 0 and ids[0] in out
    code, _, err = cli(capfd, "catalog", "map", ids[0], "-o", str(tmp_path / "policy.html"))
    assert code == 0 and (tmp_path / "policy.html").stat().st_size > 0, err
    # the analyst example's region is the embedded region's id, and finds the demo's policies
    (region,) = re.findall(r'catalog\.search\(kind="policy", time=\("2026-06-03", "2026-06-04"\), region="([^"]+)"\)',
                           readme)
    assert region == RegionConfig.load(default_region_path()).region_id
    import catalog

    monkeypatch.setenv("DRIFTNAV_CATALOG", str(tmp_path / "driftnav-data" / "catalog"))
    found = catalog.search(kind="policy", time=("2026-06-03", "2026-06-04"), region=region)
    assert sorted(found["id"]) == sorted(ids)


@pytest.mark.parametrize("flag", ["-o", "--output", "--figures"])
def test_experiment_writes_its_figures_where_output_says(flag, capfd, tmp_path):
    """What ``experiment`` writes outside the workspace is ``-o/--output`` (``--figures`` its older
    name): a folder that cannot be made is refused in one line naming the flag, before anything runs
    and with no workspace made."""
    code, out, err = cli(capfd, "experiment", "obstacle", "--quick", flag, "/proc/driftnav-figures",
                         "--workspace", str(tmp_path / "ws"))
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "cannot write figures to /proc/driftnav-figures" in lines[0] and "-o/--output" in lines[0]
    assert list(tmp_path.iterdir()) == []
