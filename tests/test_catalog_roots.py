"""Catalog roots: a missing root is an error for readers (never an empty catalog), a copied or
moved catalog names the files it really reads and exports a STAC folder that travels alone, and remote
(fsspec) writers take turns behind the writer lock instead of losing each other's registrations."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pystac
import pytest
from fsspec.spec import AbstractFileSystem
from typer.testing import CliRunner

import catalog
from catalog import (Catalog, CatalogBusyError, CatalogNotFoundError, CorruptArtifactError,
                     RemoteWriteUnsupported, UnknownRegionError)
from catalog.cli import app
from catalog.stac import export_stac, stac_id
from catalog.writer_lock import WriterLock, create_exclusive

REPO = Path(__file__).resolve().parents[1]


# --- readers never create ---------------------------------------------------------------------
def test_reading_a_missing_root_fails_and_creates_nothing(tmp_path, monkeypatch):
    root = tmp_path / "driftnav-dat" / "catalog"  # a typo of the workspace
    cat = Catalog(root)
    for read in (cat.search, cat.regions, lambda: cat.get("policy:0"), lambda: cat.sql("SELECT 1"),
                 lambda: cat.lineage("policy:0"), cat.verify_all):
        with pytest.raises(CatalogNotFoundError, match=r"no catalog at .*driftnav-dat.*--catalog or DRIFTNAV_CATALOG"):
            read()
    assert not (tmp_path / "driftnav-dat").exists()
    monkeypatch.setenv("DRIFTNAV_CATALOG", str(root))
    catalog.api._CATALOGS.clear()
    with pytest.raises(CatalogNotFoundError):
        catalog.search(kind="policy")
    assert not (tmp_path / "driftnav-dat").exists()
    r = CliRunner().invoke(app, ["ls", "--catalog", str(root)])
    assert r.exit_code == 2 and r.output.startswith("error: no catalog at") and len(r.output.splitlines()) == 1
    # the workspace root given instead of its catalog folder: the message says which was meant
    ws = tmp_path / "driftnav-data"
    Catalog(ws / "catalog").register_bytes({"m": 1}, "mission")
    with pytest.raises(CatalogNotFoundError, match=r"did you mean .*driftnav-data/catalog\?"):
        Catalog(ws).search()
    assert sorted(p.name for p in ws.iterdir()) == ["catalog"]  # and nothing was created there


def test_only_writers_create(tmp_path):
    cat = Catalog(tmp_path / "new" / "cat")
    assert not cat.exists()
    cat.check_writable()  # creates the folder, proves it writable, leaves no probe behind
    assert list((tmp_path / "new" / "cat").iterdir()) == []
    aid = cat.register_bytes({"m": 1}, "mission", region="walnut_grove")
    assert cat.exists() and cat.search()["id"].tolist() == [aid]


def test_unknown_region_names_the_regions_that_exist(tmp_path):
    cat = Catalog(tmp_path / "c")
    cat.register_bytes({"m": 1}, "mission", region="walnut_grove")
    cat.register_bytes({"m": 2}, "mission", region="georgiana_slough")
    with pytest.raises(UnknownRegionError, match=r"'walnut-grove'.*did you mean 'walnut_grove'.*georgiana_slough, walnut_grove"):
        cat.search(kind="policy", region="walnut-grove")
    assert cat.search(kind="policy", region="walnut_grove").empty  # known region, no policy yet: no error
    assert len(cat.search(region="walnut_grove")) == 1


# --- a copied or moved catalog ----------------------------------------------------------------
def test_a_copied_catalog_names_the_files_it_reads(tmp_path):
    orig = Catalog(tmp_path / "orig")
    good = orig.register_bytes(b"A" * 100, "figure", suffix=".bin")
    bad = orig.register_bytes(b"B" * 100, "figure", suffix=".bin")
    gone = orig.register_bytes(b"C" * 100, "figure", suffix=".bin")
    shutil.copytree(tmp_path / "orig", tmp_path / "copy")
    copy = Catalog(tmp_path / "copy")
    recorded = copy.get(bad)["uri"]
    assert str(tmp_path / "orig") in recorded  # the index still records the original store
    bad_path = copy.location(bad)
    assert bad_path.startswith(str(tmp_path / "copy") + os.sep) and os.path.isfile(bad_path)
    Path(bad_path).write_bytes(b"X" * 100)
    os.unlink(copy.location(gone))
    with pytest.raises(CorruptArtifactError) as err:
        copy.open(bad)
    assert bad_path in str(err.value) and str(tmp_path / "orig") not in str(err.value)
    with pytest.raises(CorruptArtifactError, match="missing") as err:
        copy.open(gone)
    assert str(tmp_path / "copy") in str(err.value) and str(tmp_path / "orig") not in str(err.value)
    assert orig.open(bad) == b"B" * 100  # the original is untouched and still verifies

    checks = {c.id: c for c in copy.verify_all()}
    assert {k: c.status for k, c in checks.items()} == {good: "ok", bad: "corrupt", gone: "missing"}
    assert all(c.location.startswith(str(tmp_path / "copy")) for c in checks.values())
    import hashlib

    assert checks[bad].actual == hashlib.sha256(b"X" * 100).hexdigest()

    r = CliRunner().invoke(app, ["verify", "--catalog", str(tmp_path / "copy")])
    assert r.exit_code == 1
    lines = r.output.strip().splitlines()
    assert lines[-1] == "verified 3 asset(s): 1 ok, 1 corrupt, 1 missing"
    assert any(ln.startswith("CORRUPT") and bad in ln and bad_path in ln for ln in lines)
    r = CliRunner().invoke(app, ["--catalog", str(tmp_path / "orig"), "verify", good])
    assert r.exit_code == 0 and r.output.strip() == "verified 1 asset(s): 1 ok, 0 corrupt, 0 missing"


def test_stac_export_of_a_moved_store_travels_alone(tmp_path):
    site = tmp_path / "site"
    cat = Catalog(site / "store")
    ids = [cat.register_bytes({"i": i}, "mission", mission=f"m{i}") for i in range(3)]
    shutil.move(str(site), str(tmp_path / "moved-site"))
    moved = Catalog(tmp_path / "moved-site" / "store")
    export_stac(moved, tmp_path / "moved-site" / "stac")
    shutil.move(str(tmp_path / "moved-site" / "stac"), str(tmp_path / "final"))  # the export alone moves on
    shutil.rmtree(tmp_path / "moved-site")  # and the store is gone
    root = pystac.Catalog.from_file(str(tmp_path / "final" / "catalog.json"))
    items = {i.id: i for i in root.get_items(recursive=True)}
    for aid, i in zip(ids, range(3)):
        item = items[stac_id(aid)]
        raw = json.loads(Path(item.get_self_href()).read_text())["assets"]["data"]["href"]
        assert raw.startswith("./") and "/" not in raw[2:], raw  # next to the item file
        target = Path(item.assets["data"].get_absolute_href())
        assert target.is_file() and str(target).startswith(str(tmp_path / "final"))
        assert json.loads(target.read_bytes()) == {"i": i}


# --- remote writers ---------------------------------------------------------------------------
def _row_count(cat) -> int:
    return int(cat.sql("SELECT count(*) AS n FROM assets")["n"].iloc[0])


def _interleave(root, register_b, monkeypatch) -> tuple[Catalog, bool]:
    """Writer A pauses inside its write (index downloaded, row inserted, not yet uploaded) while
    writer B registers from another thread. Returns A and whether B had finished before A went
    on (it must not have, with the lock)."""
    import catalog.index as ix

    a = Catalog(root, timeout=10)
    done = threading.Event()
    b_thread = threading.Thread(target=lambda: (register_b(), done.set()))
    original = ix.insert_assets
    seen = {}

    def pausing_insert(con, rows, edges):
        out = original(con, rows, edges)
        if threading.current_thread() is threading.main_thread():  # writer A only
            b_thread.start()
            seen["b_done"] = done.wait(timeout=1.0)  # without the lock B uploads in this pause
        return out

    monkeypatch.setattr(ix, "insert_assets", pausing_insert)
    a.register_bytes({"m": "A"}, "mission")
    b_thread.join(10)
    assert done.is_set()
    monkeypatch.setattr(ix, "insert_assets", original)
    return a, seen["b_done"]


def test_remote_writers_take_turns(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    root = f"memory://lock-test-{tmp_path.name}"
    b = Catalog(root, timeout=10)
    b.register_bytes({"m": "first"}, "mission")
    a, b_went_first = _interleave(root, lambda: b.register_bytes({"m": "B"}, "mission"), monkeypatch)
    assert not b_went_first  # B waited for A's upload
    assert _row_count(a) == 3 and _row_count(Catalog(root)) == 3
    # control: the same interleaving without the lock loses a registration (the test can fail)
    root2 = root + "-nolock"
    b2 = Catalog(root2, timeout=10)
    b2.register_bytes({"m": "first"}, "mission")
    monkeypatch.setattr(WriterLock, "acquire", lambda self: setattr(self, "token", "x"))
    monkeypatch.setattr(WriterLock, "still_held", lambda self: True)
    monkeypatch.setattr(WriterLock, "release", lambda self: None)
    a2, b_went_first = _interleave(root2, lambda: b2.register_bytes({"m": "B"}, "mission"), monkeypatch)
    assert b_went_first and _row_count(a2) == 2  # B's registration was overwritten by A's upload


def test_a_busy_remote_writer_is_named_and_a_stale_lock_is_broken(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    root = f"memory://busy-test-{tmp_path.name}"
    cat = Catalog(root, timeout=0.3)
    cat.register_bytes({"m": 0}, "mission")
    holder = cat.index.lock()
    holder.acquire()
    with pytest.raises(CatalogBusyError, match=r"being written by .* pid %d .*catalog.duckdb.lock" % os.getpid()):
        cat.register_bytes({"m": 1}, "mission")
    holder.release()
    # a writer that died holding the lock: once its TTL is over the next writer breaks it
    dead = WriterLock(cat.store.fs, cat.store.full_path("catalog.duckdb.lock"), ttl_s=0.2)
    dead.acquire()
    time.sleep(0.3)
    cat.register_bytes({"m": 2}, "mission")
    assert _row_count(cat) == 2 and not dead.still_held()
    assert not cat.store.fs.exists(cat.store.full_path("catalog.duckdb.lock"))


class _NoCreateFS(AbstractFileSystem):
    protocol = "nocreate"


def test_backends_without_atomic_create_are_refused():
    with pytest.raises(RemoteWriteUnsupported, match="nocreate:// root are refused"):
        create_exclusive(_NoCreateFS(), "/x/catalog.duckdb.lock", b"{}")


WRITER = textwrap.dedent("""
    import os, sys, time
    sys.path.insert(0, {repo!r})
    from catalog import Catalog
    cat = Catalog("dir://", timeout=60, path={root!r}, target_protocol="file", target_options={{"auto_mkdir": True}})
    open({ready!r}, "w").close()
    while not os.path.exists({go!r}):  # both writers start registering at the same moment
        time.sleep(0.01)
    for i in range({n}):
        cat.register_bytes({{"writer": {w}, "i": i}}, "log_chunk", drifter=str({w}))
""")


def test_two_remote_writer_processes_lose_nothing(tmp_path):
    """Two processes register into one fsspec (dir://) root at the same time: every
    registration survives (without the lock, each upload would drop the other's rows)."""
    root, n = tmp_path / "shared", 8
    root.mkdir()
    go = tmp_path / "go"
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}
    procs = [subprocess.Popen([sys.executable, "-c", WRITER.format(repo=str(REPO), root=str(root), n=n, w=w,
                                                                 ready=str(tmp_path / f"ready{w}"), go=str(go))],
                              env=env, stderr=subprocess.PIPE, text=True) for w in (1, 2)]
    deadline = time.monotonic() + 60
    while not all((tmp_path / f"ready{w}").exists() for w in (1, 2)):
        assert time.monotonic() < deadline and all(p.poll() is None for p in procs), "writers did not start"
        time.sleep(0.02)
    go.touch()
    for p in procs:
        assert p.wait(timeout=120) == 0, p.stderr.read()
    cat = Catalog("dir://", path=str(root), target_protocol="file")
    counts = cat.sql("SELECT drifter, count(*) AS n FROM assets GROUP BY drifter ORDER BY drifter")
    assert counts.to_dict("list") == {"drifter": ["1", "2"], "n": [n, n]}
    assert not (root / "catalog.duckdb.lock").exists()


def test_local_create_exclusive_with_and_without_hard_links(tmp_path, monkeypatch):
    from fsspec.implementations.local import LocalFileSystem

    fs = LocalFileSystem()
    lock = str(tmp_path / "a" / "catalog.duckdb.lock")
    assert create_exclusive(fs, lock, b'{"token": "1"}') is True
    assert create_exclusive(fs, lock, b'{"token": "2"}') is False
    assert Path(lock).read_bytes() == b'{"token": "1"}'
    import catalog.writer_lock as wl

    def no_links(src, dst):
        raise PermissionError("hard links not supported (simulated)")

    monkeypatch.setattr(wl.os, "link", no_links)
    other = str(tmp_path / "b" / "catalog.duckdb.lock")
    assert create_exclusive(fs, other, b"x") is True and create_exclusive(fs, other, b"y") is False
    assert Path(other).read_bytes() == b"x"
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == ["catalog.duckdb.lock"]  # no temp left
