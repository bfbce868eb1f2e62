"""The gateway's live fleet page (``/fleet``) in headless Chromium against a real gateway on
127.0.0.1: drifters upload fix chunks, the operator's TUF-signed set is on the gateway, and the
page must draw every drifter where ``GET /v1/fleet`` says (projected here with pyproj, not with
the page's own code), the tracks of the accepted fixes, and the water / danger / lanes of the
policy files serving now (cells worked out here from the policy's own arrays); a new position
appears without a reload; without an operator token the page shows nothing and the API says 401.

Chromium is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``: the
browser reads NUL-terminated JSON commands on fd 3 and answers on fd 4), so no driver library
and no debugging port are needed.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import shutil
import subprocess
import time
from datetime import timedelta
from pathlib import Path

import httpx
import numpy as np
import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from pyproj import Transformer

from hardware import fixlog
from hardware.gateway.routes.regions import row_runs, signed_targets
from hardware.gateway.routes.tracks import PointCache
from tasks.deploy import tuf_repo
from fleet_support import T0, Gateway, pack, publish, sign_metadata, signing_key, tiny_policy

CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None)
BOOT1, BOOT2 = "b1" * 16, "b2" * 16
TO_UTM = Transformer.from_crs("EPSG:4326", "EPSG:32610", always_xy=True)
TO_LL = Transformer.from_crs("EPSG:32610", "EPSG:4326", always_xy=True)


def _above_9(fd: int) -> int:
    new = fcntl.fcntl(fd, fcntl.F_DUPFD, 10)
    os.close(fd)
    return new


class Browser:
    """Headless Chromium over the DevTools protocol on a pipe; :meth:`tab` opens a page with its
    own sessionStorage."""

    def __init__(self, profile: Path):
        cmd_r, self._cmd_w = os.pipe()
        self._out_r, out_w = os.pipe()
        cmd_r, out_w = _above_9(cmd_r), _above_9(out_w)
        args = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-quic",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--disable-dev-shm-usage", "--remote-debugging-pipe", "--window-size=1000,700",
                f"--user-data-dir={profile}", "about:blank"]
        # the protocol's fixed descriptors in the browser: 3 = commands, 4 = answers (bash, as
        # dash takes no descriptor above 9; both above 9, so neither redirection clobbers the other)
        self.proc = subprocess.Popen(["/bin/bash", "-c", f'exec "$@" 3<&{cmd_r} 4>&{out_w}', "bash", *args],
                                     pass_fds=(cmd_r, out_w), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(cmd_r)
        os.close(out_w)
        self._buf = b""
        self._id = 0

    def call(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._cmd_w, json.dumps(msg).encode() + b"\0")
        while True:
            while b"\0" not in self._buf:
                piece = os.read(self._out_r, 1 << 16)
                if not piece:
                    raise RuntimeError(f"chromium closed the pipe (exit {self.proc.poll()})")
                self._buf += piece
            raw, self._buf = self._buf.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]

    def tab(self, url: str) -> "Tab":
        target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        self.call("Page.navigate", {"url": url}, session)
        return Tab(self, session, target)

    def close(self):
        try:
            self.call("Browser.close")
        except (RuntimeError, OSError):
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._cmd_w)
        os.close(self._out_r)


class Tab:
    def __init__(self, browser: Browser, session: str, target: str):
        self.browser, self.session, self.target = browser, session, target

    def close(self):
        self.browser.call("Target.closeTarget", {"targetId": self.target})

    def js(self, expression: str):
        r = self.browser.call("Runtime.evaluate", {"expression": expression, "returnByValue": True,
                                                   "awaitPromise": True}, self.session)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression[:60]}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def wait(self, expression: str, timeout: float = 10.0):
        deadline = time.monotonic() + timeout
        while True:
            try:
                value = self.js(expression)
            except RuntimeError:  # the document is still loading
                value = None
            if value:
                return value
            if time.monotonic() > deadline:
                status = self.js("document.getElementById('status')?.textContent")
                raise AssertionError(f"page never satisfied {expression!r}; status: {status!r}")
            time.sleep(0.1)


SHOWN = "getComputedStyle(document.getElementById('%s')).display !== 'none'"
READ_MAP = """(() => {
  const svg = document.getElementById('map'), d = svg.dataset;
  return {polls: +d.polls, epsg: +d.epsg, k: +d.k, xmin: +d.xmin, ymax: +d.ymax, padX: +d.padX, padY: +d.padY,
          width: svg.clientWidth, height: svg.clientHeight,
          drifters: Object.fromEntries([...document.querySelectorAll('#drifters circle')].map(
              c => [c.id.slice(8), [+c.getAttribute('cx'), +c.getAttribute('cy'), +c.dataset.lat]])),
          tracks: Object.fromEntries([...document.querySelectorAll('#tracks polyline')].map(
              p => [p.id.slice(6), p.getAttribute('points')])),
          paths: [...document.querySelectorAll('#regions path')].map(
              p => [p.getAttribute('class'), p.id, p.dataset.phase || '', p.getAttribute('d')]),
          scalebar: document.getElementById('scalebar')?.getAttribute('d'),
          metres: +document.getElementById('scalebar')?.dataset.metres};
})()"""


def screen(m: dict, lat: float, lon: float) -> tuple[float, float]:
    """Where the page must draw (lat, lon): pyproj's UTM, then the page's documented map transform."""
    e, n = TO_UTM.transform(lon, lat)
    return m["padX"] + (e - m["xmin"]) * m["k"], m["padY"] + (m["ymax"] - n) * m["k"]


def cells_of(d: str, m: dict, grid) -> set[tuple[int, int]]:
    """The grid cells (iy, ix) an SVG path of row runs ``M X Y h W v H h -W z`` covers."""
    out = set()
    for x, y, w, h in re.findall(r"M([-\d.]+) ([-\d.]+)h([-\d.]+)v([-\d.]+)h[-\d.]+z", d):
        e0 = m["xmin"] + (float(x) - m["padX"]) / m["k"]
        n_top = m["ymax"] - (float(y) - m["padY"]) / m["k"]
        ix0 = round((e0 - grid["x0"]) / grid["dx"])
        ix1 = round((e0 + float(w) / m["k"] - grid["x0"]) / grid["dx"])
        iy = round((n_top - grid["y0"]) / grid["dy"]) - 1
        assert round(float(h) / m["k"] / grid["dy"]) == 1
        out |= {(iy, ix) for ix in range(ix0, ix1)}
    return out


def expected_cells(variant: str, phase: str, seed: int):
    """Water, danger D and lanes L of tiny_policy by SPEC §6 from its arrays, cell by cell."""
    ds = tiny_policy(variant, phase, seed=seed)
    avoid, t_shore = ds["avoid"].values.astype(bool), ds["t_shore"].values.astype(bool)
    vs, vc = ds["v_shore"].values, ds["v_center"].values
    water, lanes, danger = set(), set(), set()
    for iy, ix in np.ndindex(avoid.shape):
        if avoid[iy, ix]:
            continue
        water.add((iy, ix))
        inside = not t_shore[iy, ix] and vc[iy, ix] <= ds.attrs["v_center_threshold_s"]
        if inside:
            lanes.add((iy, ix))
        elif vs[iy, ix] <= ds.attrs["v_shore_threshold_s"]:
            danger.add((iy, ix))
    return water, danger, lanes


def fixes(drifter: str, boot: str, points: list[tuple[float, float]], *, seq0: int = 0,
          start=T0 - timedelta(minutes=30), period_s: float = 2.0) -> bytes:
    """Fix-log lines at UTM (x, y) metres (zone 10N), their lat/lon from pyproj."""
    lines = []
    for i, (x, y) in enumerate(points):
        lon, lat = TO_LL.transform(x, y)
        lines.append(fixlog.format_record({
            "drifter": drifter, "boot": boot, "seq": seq0 + i, "t": start + timedelta(seconds=period_s * (seq0 + i)),
            "lat": lat, "lon": lon, "x": x, "y": y, "fix": 1, "sats": 9, "hdop": 0.9, "mode": "drift",
            "thrust": 0.0, "battery": 12.2}))
    return ("\n".join(lines) + "\n").encode()


def put_chunk(gw: Gateway, drifter: str, boot: str, first: int, body: bytes) -> None:
    last = first + body.count(b"\n") - 1
    with gw.client(gw.tokens[drifter]) as c:
        r = c.put(f"/v1/drifters/{drifter}/chunks/{boot}/{first}/{last}", content=body)
        assert r.status_code == 200 and r.json()["accepted"] == last - first + 1, r.text


def deploy(gw: Gateway, repo: Path, files: dict) -> None:
    """What a deploy does: the set (blobs and all) to the gateway, then the TUF-signed targets."""
    publish(gw, files, default_variant="east")
    tuf_repo.init_repo(repo, signing_key())
    sign_metadata(gw, repo, files, assignment={})


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (make chromium installs Debian's package)")
def test_fleet_page_draws_the_fleet_where_the_api_says(tmp_path):
    gw = Gateway("sqlite", tmp_path / "gw")
    browser = None
    try:
        for d in ("fsn-01", "fsn-02"):
            gw.add(d)
        track = [(620010.0 + 4 * i, 4230020.0 + 2 * i) for i in range(11)]  # 2 s apart: thinned to 5 s
        put_chunk(gw, "fsn-01", BOOT1, 0, fixes("fsn-01", BOOT1, track))
        put_chunk(gw, "fsn-02", BOOT2, 0, fixes("fsn-02", BOOT2, [(620070.0, 4230050.0)]))
        with gw.client() as c:
            fleet = {r["drifter"]: r for r in c.get("/v1/fleet").json()}
            first, again = (c.get("/v1/fleet/tracks").json() for _ in range(2))  # parsed, then cached
            assert first == again and [x["drifter"] for x in first["chunks"]] == ["fsn-01", "fsn-02"]
            assert [p[0] - first["chunks"][0]["points"][0][0] for p in first["chunks"][0]["points"]] == [0, 6, 12, 18, 20]
            r = c.get("/v1/fleet/regions").json()  # before any deploy: no signed set, said so
            assert r["targets_version"] is None and r["layers"] == [] and "no signed set" in r["notes"][0]

        browser = Browser(tmp_path / "profile")
        # at once: the operator before the deploy, and no token, a drifter's token, a wrong one
        early = browser.tab(f"{gw.url}/fleet#poll=0.5&token={gw.operator}")
        refused = [(browser.tab(f"{gw.url}/fleet{fragment}"), status) for fragment, status in (
            ("", None), (f"#token={gw.tokens['fsn-01']}", "403"), ("#token=ops.wrong", "401"))]
        early.wait("document.querySelectorAll('#drifters circle').length === 2")
        m0 = early.js(READ_MAP)
        assert m0["epsg"] == 32610 and m0["paths"] == []  # the UTM zone of the drifters' longitude
        assert early.js("document.getElementById('setinfo').textContent") == "no signed set: no policy regions"
        for name, row in fleet.items():
            want, got = screen(m0, row["lat"], row["lon"]), m0["drifters"][name]
            assert abs(got[0] - want[0]) < 0.05 and abs(got[1] - want[1]) < 0.05, (name, got, want)
        early.close()
        for path in ("/v1/fleet", "/v1/fleet/tracks", "/v1/fleet/regions"):  # the API refuses...
            assert httpx.get(gw.url + path).status_code == 401
            with gw.client(gw.tokens["fsn-01"]) as c:
                assert c.get(path).status_code == 403
        for t2, status in refused:  # ... and the page shows no data
            t2.wait(SHOWN % "login")
            assert not t2.js(SHOWN % "view")
            if status:
                t2.wait(f"document.getElementById('login-msg').textContent.includes('HTTP {status}')")
            assert t2.js("document.querySelectorAll('#drifters *, #tracks *, #regions *, #rows *').length") == 0
            assert "fsn-0" not in t2.js("document.body.innerText")
            assert t2.js("sessionStorage.length") == 0

        later = dict(valid_from=T0 + timedelta(hours=3), valid_to=T0 + timedelta(hours=9))
        deploy(gw, tmp_path / "tuf", {("east", "p0"): pack("east", "p0", seed=1),
                                      ("west", "p0"): pack("west", "p0", seed=2),
                                      ("west", "p1"): pack("west", "p1", seed=3, **later)})
        with gw.client() as c:  # which files serve when: their signed windows
            for at, want in ((T0, {("east", "p0"), ("west", "p0")}), (T0 + timedelta(hours=4), {("west", "p1")}),
                             (T0 - timedelta(hours=4), set())):
                r = c.get("/v1/fleet/regions", params={"at": at.isoformat()}).json()
                assert {(x["variant"], x["phase"]) for x in r["layers"]} == want and r["notes"] == []
        tab = browser.tab(f"{gw.url}/fleet#poll=0.5&token={gw.operator}")
        tab.wait("+document.getElementById('map').dataset.polls >= 1 && "
                 "document.querySelectorAll('#drifters circle').length === 2")
        assert "token" not in tab.js("location.href"), "the token stays in the address bar"
        assert tab.js(SHOWN % "view") and not tab.js(SHOWN % "login")
        tab.js("window.__loaded_once = 1")
        m = tab.js(READ_MAP)
        assert m["epsg"] == 32610 and m["k"] > 0
        for name, row in fleet.items():
            want = screen(m, row["lat"], row["lon"])
            got = m["drifters"][name]
            assert abs(got[0] - want[0]) < 0.05 and abs(got[1] - want[1]) < 0.05, (name, got, want)
            assert 0 < got[0] < m["width"] and 0 < got[1] < m["height"]
        # the two drifters are as far apart on the screen as on the ground (pyproj metres times k)
        a, b = m["drifters"]["fsn-01"], m["drifters"]["fsn-02"]
        ground = np.hypot(620070.0 - track[-1][0], 4230050.0 - track[-1][1])
        assert abs(np.hypot(a[0] - b[0], a[1] - b[1]) / m["k"] - ground) < 0.1
        # the scale bar is as long on the screen as the metres it says
        bar = float(re.match(r"M[-\d.]+ [-\d.]+v8h([-\d.]+)v-8", m["scalebar"]).group(1))
        assert abs(bar - m["metres"] * m["k"]) < 0.05

        # fsn-01's track: of its fixes at t = 0, 2, .., 20 s those 5 s or more after the one kept
        # before (0, 6, 12, 18), and the last one (20), where the drifter is
        pts = [tuple(map(float, p.split(","))) for p in m["tracks"]["fsn-01"].split()]
        assert len(pts) == 5 and "fsn-02" not in m["tracks"]  # one fix is no line
        for (x, y), i in zip(pts, (0, 3, 6, 9, 10)):
            lon, lat = TO_LL.transform(*track[i])
            want = screen(m, lat, lon)
            assert abs(x - want[0]) < 0.05 and abs(y - want[1]) < 0.05

        # regions: one water, then the danger and lanes of the variant shown (east, the first), phase p0
        grid = {"x0": 620000.0, "y0": 4230000.0, "dx": 10.0, "dy": 10.0}
        water, danger, lanes = expected_cells("east", "p0", seed=1)
        kinds = {(cls, phase): d for cls, _id, phase, d in m["paths"]}
        assert set(kinds) == {("water", ""), ("danger", "p0"), ("lanes", "p0")}
        assert cells_of(kinds[("water", "")], m, grid) == water
        assert cells_of(kinds[("danger", "p0")], m, grid) == danger and danger
        assert cells_of(kinds[("lanes", "p0")], m, grid) == lanes and lanes
        tab.js("(() => { const s = document.getElementById('variant'); s.value = 'west';"
               " s.dispatchEvent(new Event('change')); })()")
        m2 = tab.js(READ_MAP)
        west = {(cls, phase): d for cls, _id, phase, d in m2["paths"]}
        _, danger_w, lanes_w = expected_cells("west", "p0", seed=2)
        assert set(west) == {("water", ""), ("danger", "p0"), ("lanes", "p0")}  # p1 serves only from T0 + 3 h
        assert cells_of(west[("lanes", "p0")], m2, grid) == lanes_w and lanes_w != lanes

        # a new position: drawn at the next poll, no reload
        moved = (620095.0, 4230015.0)
        put_chunk(gw, "fsn-02", BOOT2, 1, fixes("fsn-02", BOOT2, [moved], seq0=1))
        with gw.client() as c:
            row = {r["drifter"]: r for r in c.get("/v1/fleet").json()}["fsn-02"]
        tab.wait(f"+document.getElementById('drifter-fsn-02')?.dataset.lat === {row['lat']!r}")
        assert tab.js("window.__loaded_once") == 1, "the page reloaded"
        m3 = tab.js(READ_MAP)
        want = screen(m3, row["lat"], row["lon"])
        got = m3["drifters"]["fsn-02"]
        assert abs(got[0] - want[0]) < 0.05 and abs(got[1] - want[1]) < 0.05
        assert len(m3["tracks"]["fsn-02"].split()) == 2  # its track now runs from the first fix to the new one

        # the sign-in form: the token typed in shows the fleet
        t3 = browser.tab(f"{gw.url}/fleet")
        t3.wait(SHOWN % "login")
        t3.js(f"document.getElementById('token').value = {gw.operator!r}; document.getElementById('login').requestSubmit()")
        t3.wait("document.querySelectorAll('#drifters circle').length === 2")
        assert t3.js(SHOWN % "view") and t3.js("sessionStorage.length") == 1
    finally:
        if browser is not None:
            browser.close()
        gw.stop()


def test_row_runs_cover_exactly_the_mask():
    rng = np.random.default_rng(4)
    for shape in ((1, 1), (3, 7), (20, 33)):
        mask = rng.random(shape) < 0.4
        covered = {(iy, ix) for iy, a, b in row_runs(mask) for ix in range(a, b)}
        assert covered == {tuple(map(int, c)) for c in np.argwhere(mask)}
        assert all(b > a for _, a, b in row_runs(mask))


def test_a_targets_not_signed_by_the_stored_root_gives_no_regions(tmp_path):
    tuf_repo.init_repo(tmp_path / "a", signing_key())
    tuf_repo.init_repo(tmp_path / "b", Ed25519PrivateKey.generate())
    good = tuf_repo.all_metadata(tmp_path / "a")
    notes: list[str] = []
    targets, keys = signed_targets(good, notes)
    assert notes == [] and keys == (signing_key().public_key().public_bytes_raw(),)
    forged = {**good, "targets.json": tuf_repo.all_metadata(tmp_path / "b")["targets.json"]}
    assert signed_targets(forged, notes) is None and "does not verify" in notes[0]


def test_point_cache_keeps_the_most_recently_used_within_its_bound():
    cache = PointCache(max_points=10)
    arrays = {k: np.zeros((3, 3)) + k for k in range(5)}  # 3 points + 1 each: two and a half fit
    for k in (0, 1):
        cache.put((k, 5.0), arrays[k])
    assert cache.get((0, 5.0)) is arrays[0]  # 0 is now the most recent
    cache.put((2, 5.0), arrays[2])           # 12 > 10: the least recent (1) goes
    assert cache.get((1, 5.0)) is None and cache.get((0, 5.0)) is arrays[0] and cache.get((2, 5.0)) is arrays[2]
    assert cache.points == 8 and cache.get((0, 10.0)) is None  # another every_s is another entry
