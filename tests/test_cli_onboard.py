"""CLI of the on-board side (flows/cmd_onboard.py): keys new, policy pack|verify, simulate."""

from __future__ import annotations

import json
import re
import shutil
import stat
import subprocess
import sys

import pytest
import typer
from typer.testing import CliRunner

from flows import cmd_onboard
from hardware.fixlog import parse_line
from tests import hw_support as S

app = typer.Typer()
cmd_onboard.register(app)
run = CliRunner().invoke


@pytest.fixture(scope="module")
def keys(tmp_path_factory):
    d = tmp_path_factory.mktemp("keys") / "k"
    r = run(app, ["keys", "new", str(d)])
    assert r.exit_code == 0, r.output
    return d


def test_keys_new(keys):
    assert stat.S_IMODE((keys / "signing.key").stat().st_mode) == 0o600
    assert (keys / "signing.pub").read_text().startswith("-----BEGIN PUBLIC KEY-----")
    r = run(app, ["keys", "new", str(keys)])
    assert r.exit_code == 1 and "refusing to overwrite" in r.output


def test_pack_verify(keys, tmp_path):
    nc = S.policy_paths("west")[0]
    f = tmp_path / "p.dnp"
    r = run(app, ["policy", "pack", str(nc), "-o", str(f), "--key", str(keys / "signing.key"),
                  "--version", "7", "--expires", "2099-01-01T00:00Z"])
    assert r.exit_code == 0, r.output
    assert re.match(rf"packed {re.escape(str(f))} bytes={f.stat().st_size} policy=[0-9a-f]{{16}} version=7 "
                    r"expires=2099-01-01T00:00:00Z$", r.output.strip())
    pub = str(keys / "signing.pub")
    r = run(app, ["policy", "verify", str(f), "--pubkey", pub, "--region", "walnut_grove"])
    assert r.exit_code == 0 and r.output.startswith(f"ok {f} region=walnut_grove variant=west") \
        and "version=7" in r.output and len(r.output.strip().splitlines()) == 1
    r = run(app, ["policy", "verify", str(f), "--pubkey", pub, "--region", "elsewhere"])
    assert r.exit_code == 1 and "wrong_region" in r.output
    other = tmp_path / "other"
    run(app, ["keys", "new", str(other)])
    r = run(app, ["policy", "verify", str(f), "--pubkey", str(other / "signing.pub")])
    assert r.exit_code == 1 and ": unknown_key:" in r.output
    data = bytearray(f.read_bytes())
    data[-10] ^= 1
    bad = tmp_path / "bad.dnp"
    bad.write_bytes(bytes(data))
    r = run(app, ["policy", "verify", str(bad), "--pubkey", pub])
    assert r.exit_code == 1 and ": hash_mismatch:" in r.output
    r = run(app, ["policy", "pack", str(nc), "--output", str(tmp_path / "x"), "--key", str(keys / "signing.key"),
                  "--expires", "tomorrow"])
    assert r.exit_code == 1 and "--expires" in r.output and not (tmp_path / "x").exists()


def test_entry_point_mounts_the_commands(keys, tmp_path):
    f = tmp_path / "p.dnp"
    run(app, ["policy", "pack", str(S.policy_paths("west")[1]), "-o", str(f), "--key", str(keys / "signing.key")])
    r = subprocess.run([sys.executable, "-m", "flows.cli", "policy", "verify", str(f), "--pubkey",
                        str(keys / "signing.pub")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("ok "), r.stderr


def test_simulate(tmp_path):
    ws = tmp_path / "ws"
    pol = ws / "work" / "walnut_grove" / S.DATE / "policies"
    pol.mkdir(parents=True)
    for p in S.policy_paths("west"):
        shutil.copy(p, pol)
    out = tmp_path / "out"
    args = ["simulate", "--date", S.DATE, "--drifters", "3", "--hours", "0.1", "--resolution", "20",
            "--workspace", str(ws), "--truth", str(S.forecast_path()), "--wind", "3@270", "--start", "13:00",
            "--seed", "2", "--out", str(out)]
    r = run(app, args)
    assert r.exit_code == 0, r.output
    last = r.output.strip().splitlines()[-1]
    m = re.fullmatch(r"drifters=3 grounded=(\d+) motor_on=([\d.]+)% fixes=(\d+) failsafe=(\d+)", last)
    assert m, last
    summary = json.loads((out / "summary.json").read_text())
    lines = [parse_line(s) for p in sorted((out / "logs").rglob("*.jsonl")) for s in p.read_text().splitlines()]
    assert int(m.group(3)) == len(lines) == summary["fixes"] and len({x["drifter"] for x in lines}) == 3
    assert all(x["t"] >= "2026-06-03T13:00:02" for x in lines) and summary["variants"] == {"west": 3}
    import pandas as pd

    tr = pd.read_parquet(out / "tracks.parquet")
    assert len(tr) == 3 * 180 and set(tr.drifter) == {"fsn-01", "fsn-02", "fsn-03"}
    # bad input: one line naming the flag
    r = run(app, args[:-2] + ["--release", "1,2:3", "--out", str(tmp_path / "o2")])
    assert r.exit_code == 1 and "--release" in r.output
    r = run(app, args[:-2] + ["--variant", "north", "--out", str(tmp_path / "o3")])
    assert r.exit_code == 1 and "--variant" in r.output
