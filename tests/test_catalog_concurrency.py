"""One writer process registers batches while reader processes poll: every snapshot a reader
sees is a whole number of committed batches (old or new state, never half a batch)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from catalog import Catalog

REPO = Path(__file__).resolve().parents[1]
BATCHES = 3
PER_BATCH = 100

WRITER = textwrap.dedent("""
    import sys
    sys.path.insert(0, {repo!r})
    from catalog import Catalog
    cat = Catalog({root!r}, timeout=120)
    root_id = {root_id!r}
    for b in range({batches}):
        with cat.batch() as tx:
            for i in range({per_batch}):
                tx.register_bytes({{"batch": b, "i": i}}, "log_chunk", drifter=str(i % 30),
                                  derived_from=[(root_id, "collected_in")])
    print("done")
""")

READER = textwrap.dedent("""
    import json, sys, time
    sys.path.insert(0, {repo!r})
    from catalog import Catalog
    cat = Catalog({root!r}, timeout=60)
    final = 1 + {batches} * {per_batch}
    seen = []
    deadline = time.monotonic() + 90
    with open({out!r}, "w") as f:
        while time.monotonic() < deadline:
            r = cat.sql("SELECT (SELECT count(*) FROM assets) AS a, (SELECT count(*) FROM lineage) AS l, "
                        "(SELECT count(*) FROM assets WHERE kind = 'log_chunk' AND id NOT IN "
                        "(SELECT asset_id FROM lineage)) AS orphans").iloc[0]
            f.write(json.dumps([int(r.a), int(r.l), int(r.orphans)]) + "\\n")
            f.flush()
            if int(r.a) == final:
                break
            time.sleep(0.05)
""")


def test_readers_see_old_or_new_never_half(tmp_path):
    root = str(tmp_path / "store")
    cat = Catalog(root)
    root_id = cat.register_bytes({"mission": "m-0603"}, "mission", mission="m-0603")
    outs = [tmp_path / f"reader{i}.jsonl" for i in range(2)]
    readers = [subprocess.Popen([sys.executable, "-c", READER.format(repo=str(REPO), root=root, batches=BATCHES,
                                                                    per_batch=PER_BATCH, out=str(o))])
               for o in outs]
    deadline = time.monotonic() + 60
    while not all(o.exists() and o.stat().st_size > 0 for o in outs):
        assert time.monotonic() < deadline, "readers did not start"
        time.sleep(0.05)
    writer = subprocess.run([sys.executable, "-c", WRITER.format(repo=str(REPO), root=root, root_id=root_id,
                                                                 batches=BATCHES, per_batch=PER_BATCH)],
                            capture_output=True, text=True, timeout=120)
    assert writer.returncode == 0, writer.stderr
    for r in readers:
        assert r.wait(timeout=120) == 0
    allowed = {(1 + k * PER_BATCH, k * PER_BATCH, 0) for k in range(BATCHES + 1)}
    seen = [tuple(json.loads(line)) for o in outs for line in o.read_text().splitlines()]
    assert seen, "no observations"
    assert set(seen) <= allowed, f"partial states seen: {sorted(set(seen) - allowed)}"
    assert (1, 0, 0) in seen and (1 + BATCHES * PER_BATCH, BATCHES * PER_BATCH, 0) in seen
    assert len(cat.search(kind="log_chunk")) == BATCHES * PER_BATCH
