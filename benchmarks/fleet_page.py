"""What the fleet page asks of the gateway, timed: a gateway on 127.0.0.1 (SQLite WAL, in a
thread of this process) holding D drifters' H hours of 1 Hz fixes in chunks of C lines, and a
TUF-signed set of V policy files on an NX x NY grid; then the page's requests, over HTTP with
the operator token:

- ``fleet``: ``GET /v1/fleet`` (every poll);
- ``tracks, full``: every chunk's track from ``after_id=0`` in pages of 500 (the first poll and
  the reload every 5 minutes), ``every_s=5`` as the page asks: ``first`` parses the chunks'
  lines, ``again`` finds their points cached;
- ``tracks, nothing new``: the same after the cursor (every other poll);
- ``regions, first``: ``GET /v1/fleet/regions`` decoding and classifying every file (once per
  file and gateway process); ``regions, cached``: the same again (every minute).

Prints one table (median of ``--repeat`` runs, seconds and bytes of JSON). ``--quick``: 6
drifters, 2 hours, 2 files of 400 x 200; default: 20 drifters, 2 hours, 4 files of 1200 x 400.
"""

from __future__ import annotations

import argparse
import hashlib
import statistics
import sys
import tempfile
import time
from datetime import datetime, timedelta, timezone
from pathlib import Path

import httpx
import numpy as np
import xarray as xr

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey  # noqa: E402

from hardware import fixlog  # noqa: E402
from hardware.gateway.admin import add_identity  # noqa: E402
from hardware.gateway.app import Limits, create_app  # noqa: E402
from hardware.gateway.server import BackgroundServer  # noqa: E402
from hardware.geodesy import UtmZone, from_utm  # noqa: E402
from hardware.policy_file import encode, read_header  # noqa: E402
from tasks.deploy import tuf_repo  # noqa: E402

ZONE = UtmZone(10, True)
X0, Y0, DX = 620000.0, 4230000.0, 10.0


def policy(variant: str, nx: int, ny: int, start: datetime, seed: int):
    """A river band across the grid (a third of the rows is water), V maps growing from its
    centre line: a stand-in for a solved policy with the shapes the page draws."""
    rng = np.random.default_rng(seed)
    iy, ix = np.mgrid[0:ny, 0:nx]
    centre = ny / 2 + ny / 8 * np.sin(ix / nx * 6.0 + seed)
    dist = np.abs(iy - centre)
    avoid = (dist > ny / 6).astype(np.uint8)
    t_shore = ((dist > ny / 6 - 2) & (avoid == 0)).astype(np.uint8)
    v_center = dist * 2.0 + rng.uniform(0, 1, (ny, nx))
    v_shore = np.maximum(0.0, (ny / 6 - dist)) * 40.0 + rng.uniform(0, 5, (ny, nx))
    ds = xr.Dataset({"v_shore": (("y", "x"), v_shore), "v_center": (("y", "x"), v_center),
                     "bearing": (("y", "x"), rng.uniform(0, 360, (ny, nx))), "avoid": (("y", "x"), avoid),
                     "t_shore": (("y", "x"), t_shore), "t_center": (("y", "x"), (dist < 1).astype(np.uint8))})
    ds.attrs.update(region_id="bench", path_variant=variant, tide_phase="p0", tide_time=start.isoformat(),
                    valid_from=start.isoformat(), valid_to=(start + timedelta(days=1)).isoformat(),
                    grid_crs="EPSG:32610", grid_x0=X0, grid_y0=Y0, grid_dx=DX, grid_dy=DX, grid_nx=nx, grid_ny=ny,
                    v_shore_threshold_s=300.0, v_center_threshold_s=8.0, a_center=0.6, b_center=0.1, a_shore=0.6,
                    solver_version="bench")
    return ds


def timed(fn, repeat: int) -> tuple[float, object]:
    out, times = None, []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="6 drifters, 2 h, 2 files of 400 x 200")
    ap.add_argument("--repeat", type=int, default=3, help="runs per request (median)")
    a = ap.parse_args()
    drifters, hours, chunk, files, nx, ny = (6, 2, 300, 2, 400, 200) if a.quick else (20, 2, 300, 4, 1200, 400)
    now = datetime.now(timezone.utc).replace(microsecond=0)
    tmp = Path(tempfile.mkdtemp(prefix="driftnav-fleet-page-"))
    db = f"sqlite:///{tmp / 'gw.db'}"
    app = create_app(db, limits=Limits(rate=1e6, burst=10**6))
    with BackgroundServer(app) as server:
        op = add_identity(db, "ops", role="operator")
        h = {"Authorization": f"Bearer {op}"}
        key = Ed25519PrivateKey.generate()
        t = time.perf_counter()
        start = now - timedelta(hours=hours)
        for d in range(drifters):
            name = f"fsn-{d:02d}"
            token = add_identity(db, name)
            boot = hashlib.md5(name.encode()).hexdigest()
            with httpx.Client(base_url=server.url, headers={"Authorization": f"Bearer {token}"}, timeout=60) as c:
                for first in range(0, hours * 3600, chunk):
                    lines = []
                    for seq in range(first, first + chunk):
                        x, y = X0 + 50 + seq * 0.3 + 30 * d, Y0 + ny * DX / 2 + 40 * np.sin(seq / 300 + d)
                        lat, lon = from_utm(x, y, ZONE)
                        lines.append(fixlog.format_record({
                            "drifter": name, "boot": boot, "seq": seq, "t": start + timedelta(seconds=seq),
                            "lat": lat, "lon": lon, "x": x, "y": y, "fix": 1, "sats": 9, "hdop": 0.9,
                            "mode": "drift", "thrust": 0.0}))
                    r = c.put(f"/v1/drifters/{name}/chunks/{boot}/{first}/{first + chunk - 1}",
                              content=("\n".join(lines) + "\n").encode())
                    r.raise_for_status()
        load_s = time.perf_counter() - t
        repo = tmp / "tuf"
        tuf_repo.init_repo(repo, key)
        listed = []
        with httpx.Client(base_url=server.url, headers=h, timeout=120) as c:
            for i in range(files):
                data = encode(policy(f"v{i}", nx, ny, now - timedelta(hours=1), i), signing_key=key, policy_version=1,
                              expires=now + timedelta(days=2), created=now - timedelta(hours=2))
                sha = hashlib.sha256(data).hexdigest()
                c.put(f"/v1/blobs/{sha}", content=data).raise_for_status()
                hd = read_header(data)
                listed.append({"sha256": sha, "size": len(data), "variant": f"v{i}", "phase": "p0",
                               "policy_id": hd["policy_id"], "policy_version": 1, "valid_from": hd["windows"][0][0],
                               "valid_to": hd["windows"][-1][1], "expires": hd["expires"]})
            tuf_repo.publish(repo, key, listed, assignment={}, default_variant="v0")
            for name, data in tuf_repo.all_metadata(repo).items():
                c.put(f"/v1/metadata/{name}", content=data).raise_for_status()

            def full():
                cursor, n_pts, n_bytes = 0, 0, 0
                while True:
                    r = c.get("/v1/fleet/tracks", params={"after_id": cursor, "limit": 500})
                    r.raise_for_status()
                    body = r.json()
                    n_bytes += len(r.content)
                    n_pts += sum(len(x["points"]) for x in body["chunks"])
                    cursor = body["next_after_id"]
                    if not body["more"]:
                        return cursor, n_pts, n_bytes

            def get(path, **params):
                r = c.get(path, params=params)
                r.raise_for_status()
                return r

            rows = []
            s, r = timed(lambda: get("/v1/fleet"), a.repeat)
            rows.append(("fleet", s, len(r.content), f"{drifters} drifters"))
            s, (cursor, n_pts, n_bytes) = timed(full, 1)
            rows.append(("tracks, full, first", s, n_bytes, f"{drifters * hours * 3600 // chunk} chunks, "
                                                             f"{drifters * hours * 3600} fixes -> {n_pts} points"))
            s, _ = timed(full, a.repeat)
            rows.append(("tracks, full, again", s, n_bytes, "the chunks' points cached"))
            s, r = timed(lambda: get("/v1/fleet/tracks", after_id=cursor), a.repeat)
            rows.append(("tracks, nothing new", s, len(r.content), ""))
            s, r = timed(lambda: get("/v1/fleet/regions"), 1)
            runs = sum(len(x[k]) for x in r.json()["layers"] for k in ("water", "danger", "lanes"))
            rows.append(("regions, first", s, len(r.content), f"{files} files of {nx} x {ny}, {runs} runs"))
            s, r = timed(lambda: get("/v1/fleet/regions"), a.repeat)
            rows.append(("regions, cached", s, len(r.content), ""))
    print(f"fleet page requests ({'quick' if a.quick else 'default'}; loading the chunks took {load_s:.1f} s)")
    print("| request | seconds (median) | JSON bytes | what |")
    print("|---|---|---|---|")
    for name, s, size, what in rows:
        print(f"| {name} | {s:.3f} | {size:,} | {what} |")


if __name__ == "__main__":
    main()
