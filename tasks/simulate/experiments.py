"""The paper's field tests in simulation (issue 18): obstacle avoidance, path selection, a
robustness sweep and a search for ON-OFF thresholds that use the motors less.

Shore-side code (it prepares policies with the pipeline's stage functions, runs the gateway and
the assimilation, and uses pandas), unlike the rest of ``hardware/`` that runs on a drifter.

Every experiment runs the drifters' real code: signed policy files decoded on board, the real
:class:`hardware.controller.Controller` in :class:`tasks.simulate.sim.Simulation`. Path selection also
runs end to end (:func:`path_selection_e2e`): policies from the daily flow's stage functions,
packed and published with the mission's assignment through a real gateway
(:mod:`hardware.gateway`, SQLite, on 127.0.0.1), installed by real :class:`hardware.agent.Agent`
s, logs uploaded by the agents, collected into a catalog (:mod:`tasks.assimilate.collect`) and
assimilated (:func:`tasks.assimilate.pipeline.assimilate_day`).

Conventions: metres in the region's CRS, m/s, seconds, UTC; bearings in compass degrees
clockwise from grid north; wind "from" bearings are meteorological (where it blows from).

Branch outcome: a drifter "took" a branch when it left the region through that branch's open
section (the synthetic model's sections, nearest to its last true position; ``BRANCH_SECTIONS``
maps path variants to them) or, still inside at the end, when it lies within ``BRANCH_RADIUS_M``
of it. Anything else (grounded, still upstream) is not a success.

Thresholds: the solver's V maps do not depend on the controller thresholds (they only classify
L and D, SPEC §6), so :func:`signed_files` re-stamps ``v_shore_threshold_s`` /
``v_center_threshold_s`` on the solved policies instead of solving again; the policy id then
names the source policy and the header carries the thresholds the controller uses.

Motor-time bound (experiment 4's independent truth, :func:`motor_time_bound`): the lateral
displacement balance across the channel, read off a run's own tracks, gives the least motor time
those drifters could have used on the path they took while staying off the banks (or inside the
path's water C, where any ON-OFF thresholds keep them), so a threshold search can be read
against what is attainable (docs/benchmarks.md, "Experiment 4: the bound corrected").
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np

DATE = "2026-06-03"
BRANCH_SECTIONS = {"west": "sacramento_downstream", "east": "georgiana_slough"}
BRANCH_RADIUS_M = 250.0
# Path selection's wind blows from the west (the Delta's prevailing summer westerly, the sea
# breeze through the Carquinez Strait); a wind across the channel toward the Sacramento side of
# the fork is a harder case, reported separately (docs/benchmarks.md).
PATH_WIND_FROM_DEG = 270.0
CREATED = datetime(2026, 6, 1, tzinfo=timezone.utc)
EXPIRES = datetime(2026, 6, 10, tzinfo=timezone.utc)


@dataclass
class Setup:
    """What every experiment needs: the region (config and path), the day, the forecast file
    (the policies' flow and, unless a run says otherwise, the truth), the policy netCDFs per
    path variant (one per tide phase) at ``resolution`` metres, and the truth :class:`Flow`."""

    region: object
    region_path: str
    date: str
    resolution: float
    work: Path
    forecast_path: Path
    policy_paths: dict
    flow: object
    inputs_path: Path

    @property
    def grid(self):
        from tasks.grid import Grid
        from tasks.solve.policy import read_policy

        paths = [q for v in self.policy_paths.values() for q in v]
        if not paths:
            from tasks.ingest.region import region_grid

            return region_grid(self.region, self.resolution)
        return Grid.from_attrs(read_policy(paths[0]).attrs)


def prepare(work, *, region_path: str | None = None, date: str = DATE, resolution: float = 10.0,
            variants=None, params: dict | None = None, window=None) -> Setup:
    """Build (or find, by the solve jobs' content keys) the day's policies with the daily flow's
    stage functions: synthetic/configured forecast (``obtain_forecast``) -> ``build_inputs`` ->
    ``solve_policy_job`` per tide phase x variant. ``params`` override the region's policy
    parameters (as ``driftnav daily --v-shore-threshold`` does); ``window`` (start, end UTC):
    only the phases with a window overlapping it are solved (a short run needs 1-3 of 12);
    ``variants=[]`` solves nothing (forecast, inputs and truth only)."""
    import json
    from datetime import datetime as _dt
    import xarray as xr

    from tasks.simulate.sim import load_flow
    from tasks.ingest import build_inputs
    from tasks.ingest.inputs import write_inputs
    from tasks.ingest.region import RegionConfig, default_region_path
    from tasks.ingest.stage import obtain_forecast
    from tasks.solve.jobs import solve_policy_job

    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    region_path = str(region_path or default_region_path())
    region = RegionConfig.load(region_path)
    fc = Path(obtain_forecast(region_path, date, None, str(work / "cache"))["path"])
    inp = work / f"inputs_{region.region_id}_{date}_{resolution:g}.nc"
    if not inp.exists():
        write_inputs(build_inputs(region, fc, date, resolution=resolution), inp)
    with xr.open_dataset(inp) as ds:
        phases = [str(p) for p in ds["phase"].values]
        listed = {d["name"]: d for d in json.loads(ds.attrs.get("tide_phases", "[]"))}
    if window is not None:
        a, b = window

        def serves(ph):
            wins = listed.get(ph, {}).get("windows") or [[listed[ph]["valid_from"], listed[ph]["valid_to"]]]
            return any(_dt.fromisoformat(w0) < b and a < _dt.fromisoformat(w1) for w0, w1 in wins)

        phases = [ph for ph in phases if serves(ph)]
    pp = region.policy if not params else replace(region.policy, **params)
    chosen = list(region.path_variants if variants is None else variants)
    paths = {v: [Path(solve_policy_job(inp, ph, v, pp, work / "policies")["path"]) for ph in phases] for v in chosen}
    return Setup(region, region_path, date, float(resolution), work, fc, paths, load_flow(fc, region=region), inp)


def signed_files(setup: Setup, key, *, v_shore_threshold_s: float | None = None,
                 v_center_threshold_s: float | None = None) -> dict:
    """variant -> the signed policy files (bytes) of every phase, thresholds re-stamped when
    given (see the module docstring)."""
    from hardware.policy_file import encode
    from tasks.solve.policy import read_policy

    out = {}
    for v, paths in setup.policy_paths.items():
        files = []
        for p in paths:
            ds = read_policy(p)
            if v_shore_threshold_s is not None:
                ds.attrs["v_shore_threshold_s"] = float(v_shore_threshold_s)
            if v_center_threshold_s is not None:
                ds.attrs["v_center_threshold_s"] = float(v_center_threshold_s)
            files.append(encode(ds, signing_key=key, policy_version=1, expires=EXPIRES, created=CREATED))
        out[v] = files
    return out


def pick_start(flow, point, *, hours: float, toward_deg: float, date: str = DATE, tz: str = "America/Los_Angeles",
               step_min: int = 15) -> datetime:
    """The start (``step_min`` steps over the local day, run inside it) that maximises the mean
    truth-flow component toward ``toward_deg`` at ``point`` (x, y metres) over ``hours``: e.g.
    the strongest flood (north, paper Fig. 6) or the strongest ebb toward the fork (Fig. 7)."""
    from tasks.ingest.tides import day_window

    a, b = day_window(date, tz)
    ex, ey = math.sin(math.radians(toward_deg)), math.cos(math.radians(toward_deg))
    px, py = np.array([point[0]], float), np.array([point[1]], float)
    best = None
    s = a.timestamp()
    while s + hours * 3600.0 <= b.timestamp():
        ts = s + np.linspace(0.0, hours * 3600.0, 13)
        comp = np.mean([float(ex * u[0] + ey * v[0]) for u, v in (flow.velocity(px, py, t) for t in ts)])
        if best is None or comp > best[0]:
            best = (comp, s)
        s += 60.0 * step_min
    return datetime.fromtimestamp(best[1], timezone.utc)


def branch_outcome(region, tracks, branch_sections=None, radius_m: float = BRANCH_RADIUS_M) -> dict:
    """drifter -> the path variant whose branch it took (see the module docstring), or None."""
    secs = {s.name: s.at for s in region.synthetic.sections}
    bs = branch_sections or BRANCH_SECTIONS
    last = tracks.groupby("drifter").last()
    out = {}
    for d, row in last.iterrows():
        if bool(row["grounded"]):
            out[d] = None
            continue
        dist = {v: math.hypot(row["x"] - secs[s][0], row["y"] - secs[s][1]) for v, s in bs.items()}
        v = min(dist, key=dist.get)
        out[d] = v if dist[v] <= radius_m else None
    return out


def drift_fraction(tracks) -> float:
    """Fraction of the GPS fixes (fixes that were received) taken in drift mode: passive data."""
    got = tracks[np.isfinite(tracks["fix_x"].to_numpy(dtype=float))]
    return float((got["mode"] == "drift").mean()) if len(got) else 0.0


def cross_wind_from(flow, point, when, *, toward: str = "right") -> float:
    """Wind "from" bearing (deg) across the channel at ``point``: toward the bank on the
    ``toward`` hand looking along the truth flow at ``when`` (right = east bank in a northward
    flood)."""
    from tasks.simulate.sim import flow_bearing

    b = flow_bearing(flow, *point, when)
    return (b - 90.0) % 360.0 if toward == "right" else (b + 90.0) % 360.0


@dataclass
class RunSpec:
    """One simulated run: assignment drifter -> variant; wind m/s from ``wind_from_deg`` (None:
    across the channel toward the right bank); GPS noise (m rms); thrust ā actually delivered (m/s,
    None = commanded); ``truth`` a Flow differing from the forecast (None = the forecast)."""

    assignment: dict
    hours: float
    start: datetime
    release: tuple
    release_radius_m: float = 20.0
    wind_m_s: float = 0.0
    wind_from_deg: float | None = None
    gps_noise_m: float = 3.0
    thrust_m_s: float | None = None
    passive: bool = False
    seed: int = 0
    truth: object = None
    v_shore_threshold_s: float | None = None
    v_center_threshold_s: float | None = None


def run(setup: Setup, spec: RunSpec, log_dir, *, files=None, key=None) -> dict:
    """Simulate ``spec`` on ``setup``'s policies; returns the summary (drifters, grounded,
    motor_on, cycles, fixes, failsafe, exited), ``drift_fixes`` (fraction of fixes in drift),
    ``branches`` (drifter -> variant taken or None), ``assigned`` (count in the assigned
    branch), ``tracks`` and the wind used."""
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    from tasks.simulate.sim import SimConfig, simulate

    flow = spec.truth or setup.flow
    if files is None:
        key = key or Ed25519PrivateKey.generate()
        files = signed_files(setup, key, v_shore_threshold_s=spec.v_shore_threshold_s,
                             v_center_threshold_s=spec.v_center_threshold_s)
    wind_from = spec.wind_from_deg if spec.wind_from_deg is not None else cross_wind_from(flow, spec.release, spec.start)
    ids = list(spec.assignment)
    cfg = SimConfig(start=spec.start, hours=spec.hours, drifters=len(ids), release=spec.release,
                    release_radius_m=spec.release_radius_m, wind_speed_m_s=spec.wind_m_s, wind_from_deg=wind_from,
                    gps_noise_m=spec.gps_noise_m, thrust_m_s=spec.thrust_m_s, passive=spec.passive, seed=spec.seed)
    res = simulate(flow, {i: files[spec.assignment[i]] for i in ids}, cfg, trusted_keys=[key.public_key()],
                   log_dir=Path(log_dir), ids=ids, region_id=setup.region.region_id)
    br = branch_outcome(setup.region, res.tracks)
    return {**res.summary, "drift_fixes": drift_fraction(res.tracks), "branches": br,
            "assigned": sum(1 for d, v in spec.assignment.items() if br.get(d) == v),
            "main_branch": sum(1 for v in br.values() if v == "west"), "tracks": res.tracks,
            "wind_from_deg": wind_from, "log_paths": res.log_paths}


def mission_assignment(east: int, west: int) -> dict:
    """The paper's split, numbered as tasks.mission does: fsn-01.. east, then west."""
    from tasks.mission import parse_assignments

    return parse_assignments({"east": east, "west": west})


# --- experiment 1: obstacle avoidance -------------------------------------------------------
def obstacle_start(setup: Setup, hours: float) -> tuple[datetime, tuple]:
    """(start, release) of the obstacle test: the day's strongest northward flood at the release."""
    from tasks.simulate.sim import default_release

    rel = default_release(setup.region, setup.grid)
    return pick_start(setup.flow, rel, hours=min(hours, 2.0), toward_deg=0.0, date=setup.date,
                      tz=setup.region.timezone), rel


def obstacle(setup: Setup, log_dir, *, drifters: int = 10, hours: float = 2.0, wind_m_s: float = 3.0,
             seed: int = 0, **thresholds) -> dict:
    """Paper §IV-A / Fig. 6: drifters released mid-channel (the lanes' common centre strip) at the
    strongest northward flood of the day, a steady cross-wind toward the east bank; controlled
    (the ``west`` policies) and passive drifters in the same wind, flow and seed."""
    from tasks.simulate.sim import default_release

    start, rel = obstacle_start(setup, hours)
    assign = {f"fsn-{k:02d}": "west" for k in range(1, drifters + 1)}
    base = RunSpec(assignment=assign, hours=hours, start=start, release=rel, wind_m_s=wind_m_s, seed=seed, **thresholds)
    ctl = run(setup, base, Path(log_dir) / "controlled")
    pas = run(setup, replace(base, passive=True), Path(log_dir) / "passive")
    return {"controlled": ctl, "passive": pas, "start": start, "release": rel}


def obstacle_line(r: dict) -> str:
    c, p = r["controlled"], r["passive"]
    return (f"experiment=obstacle grounded={c['grounded']}/{c['drifters']} motor_on={100 * c['motor_on']:.1f}% "
            f"cycles={c['cycles']} passive_fixes={100 * c['drift_fixes']:.0f}% "
            f"passive_grounded={p['grounded']}/{p['drifters']}")


# --- experiment 2: path selection -----------------------------------------------------------
def path_start(setup: Setup, hours: float) -> tuple[datetime, tuple]:
    from tasks.simulate.sim import default_release

    rel = default_release(setup.region, setup.grid)
    return pick_start(setup.flow, rel, hours=min(hours, 1.0), toward_deg=180.0, date=setup.date,
                      tz=setup.region.timezone), rel


def path_selection(setup: Setup, log_dir, *, east: int = 10, west: int = 20, hours: float = 1.5,
                   wind_m_s: float = 3.0, wind_from_deg: float | None = PATH_WIND_FROM_DEG, seed: int = 0,
                   passive_too: bool = True, **over) -> dict:
    """Paper §IV-B / Fig. 7 in the simulator alone (no gateway): the mission's split released
    upstream of the fork at the day's strongest ebb, cross-wind toward the right bank; the same
    run with passive drifters. ``over``: RunSpec fields (gps_noise_m, thrust_m_s, truth,
    thresholds)."""
    start, rel = path_start(setup, hours)
    spec = RunSpec(assignment=mission_assignment(east, west), hours=hours, start=start, release=rel,
                   wind_m_s=wind_m_s, wind_from_deg=wind_from_deg, seed=seed, **over)
    out = {"controlled": run(setup, spec, Path(log_dir) / "controlled"), "start": start, "release": rel}
    if passive_too:
        out["passive"] = run(setup, replace(spec, passive=True), Path(log_dir) / "passive")
        out["passive_calm"] = run(setup, replace(spec, passive=True, wind_m_s=0.0), Path(log_dir) / "passive-calm")
    return out


def path_line(r: dict) -> str:
    c = r["controlled"]
    s = (f"experiment=path-selection assigned={c['assigned']}/{c['drifters']} grounded={c['grounded']} "
         f"motor_on={100 * c['motor_on']:.1f}% passive_fixes={100 * r.get('passive_fixes', c['drift_fixes']):.0f}%")
    if "passive" in r:
        p = r["passive"]
        s += f" passive_main_branch={p['main_branch']}/{p['drifters']} passive_grounded={p['grounded']}"
    if "passive_calm" in r:
        p = r["passive_calm"]
        s += f" calm_passive_main_branch={p['main_branch']}/{p['drifters']} calm_passive_grounded={p['grounded']}"
    return s


def path_selection_e2e(setup: Setup, work, *, east: int = 10, west: int = 20, hours: float = 1.5,
                       wind_m_s: float = 3.0, wind_from_deg: float | None = PATH_WIND_FROM_DEG, seed: int = 0,
                       upload_every_s: float = 600.0,
                       passive_too: bool = True) -> dict:
    """Path selection through the whole system (module docstring): deploy with the mission's
    assignment via a real gateway, agents install the signed files, the simulator runs the
    controller on what the agents installed, the agents upload the logs, collect and
    assimilate_day run on them. Returns path_selection's dict plus ``collect`` and
    ``assimilation`` (the pipeline's report) and ``passive_fixes`` (the fraction of the
    collected fixes that gave a passive velocity)."""
    import httpx

    from hardware.agent import Agent, AgentConfig
    from hardware.gateway.admin import add_identities, add_identity
    from hardware.gateway.app import create_app
    from hardware.gateway.server import BackgroundServer
    from hardware.policy_file import generate_keypair, load_signing_key
    from tasks.simulate.sim import Simulation, SimConfig
    from tasks.assimilate.collect import collect
    from tasks.assimilate.pipeline import assimilate_day
    from tasks.deploy.publish import GatewayTarget, deploy

    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    start, rel = path_start(setup, hours)
    assignment = mission_assignment(east, west)
    ids = list(assignment)
    keydir = work / "keys"
    if not (keydir / "signing.key").exists():
        generate_keypair(keydir)
    sk = load_signing_key(keydir / "signing.key")
    pub = (keydir / "signing.pub").read_bytes()
    holder = {"now": start - timedelta(minutes=30)}
    clock = lambda: holder["now"]  # noqa: E731  the simulation's clock (gateway, agents, fixes agree)
    db = f"sqlite:///{work / 'gateway.db'}"
    operator = add_identity(db, "ops", role="operator")
    tokens = add_identities(db, ids)
    server = BackgroundServer(create_app(db, clock=clock)).start()
    try:
        target = GatewayTarget(server.url, operator)
        paths = [p for v in sorted(set(assignment.values())) for p in setup.policy_paths[v]]
        dep = deploy(paths, date=setup.date, out_dir=work / "deploy", target=target, signing_key=sk,
                     mission="path-selection", assignment=assignment, published=holder["now"])
        agents = {d: Agent(AgentConfig(gateway=server.url, drifter=d, token=tokens[d], state_dir=work / "agents" / d,
                                       trusted_keys=[pub], region_id=setup.region.region_id, durable=False),
                           clock=clock) for d in ids}
        for d, a in agents.items():
            st = a.sync_policies().status
            if st not in ("installed", "up_to_date"):
                raise RuntimeError(f"{d}: policy sync ended {st!r}")
        policies = {d: [p.read_bytes() for p in a.installed_files()] for d, a in agents.items()}
        got = {d: sorted({_variant_of(b) for b in fs}) for d, fs in policies.items()}
        wrong = [d for d in ids if got[d] != [assignment[d]]]
        if wrong:
            raise RuntimeError(f"the gateway served other variants than the mission's to {wrong}: {got}")
        wind_from = cross_wind_from(setup.flow, rel, start) if wind_from_deg is None else wind_from_deg
        cfg = SimConfig(start=start, hours=hours, drifters=len(ids), release=rel, release_radius_m=20.0,
                        wind_speed_m_s=wind_m_s, wind_from_deg=wind_from, seed=seed)
        sim = Simulation(setup.flow, policies, cfg, trusted_keys=[pub], ids=ids,
                         log_dirs={d: a.cfg.log_dir for d, a in agents.items()}, region_id=setup.region.region_id)
        total = int(round(hours * 3600.0 / cfg.period_s))      # GPS periods; every step a whole number of them
        every = max(1, int(round(upload_every_s / cfg.period_s)))
        try:
            for k0 in range(0, total, every):
                sim.step(cfg.period_s * min(every, total - k0))
                holder["now"] = sim.now
                for a in agents.values():
                    try:
                        a.upload_logs()
                    except (httpx.TransportError, RuntimeError):
                        pass  # the chunks wait in the outbox
        finally:
            sim.close()
        for a in agents.values():
            a.upload_logs()
            a.close()
        cat_root = work / "catalog"
        col = collect(target, cat_root, region=setup.region)
        tracks = sim.tracks()
    finally:
        server.stop()
    br = branch_outcome(setup.region, tracks)
    summ = sim.summary()
    ctl = {**summ, "drift_fixes": drift_fraction(tracks), "branches": br, "tracks": tracks, "wind_from_deg": wind_from,
           "assigned": sum(1 for d, v in assignment.items() if br.get(d) == v),
           "main_branch": sum(1 for v in br.values() if v == "west")}
    an = assimilate_day(region_path=setup.region_path, date=setup.date, catalog_root=cat_root,
                        out_dir=work / "assimilated", forecast_path=setup.forecast_path, known_drifters=ids)
    out = {"controlled": ctl, "start": start, "release": rel, "deploy": {"version": dep["version"],
           "files": len(dep["files"])}, "collect": col.line() if hasattr(col, "line") else str(col),
           "assimilation": an, "passive_fixes": an["velocities"] / max(1, an["fixes_of_day"])}
    if passive_too:
        spec = RunSpec(assignment=assignment, hours=hours, start=start, release=rel, wind_m_s=wind_m_s,
                       wind_from_deg=wind_from, seed=seed, passive=True)
        out["passive"] = run(setup, spec, work / "passive")
        out["passive_calm"] = run(setup, replace(spec, wind_m_s=0.0), work / "passive-calm")
    return out


def _variant_of(data: bytes) -> str:
    from hardware.policy_file import read_header

    return str(read_header(data)["path_variant"])


# --- experiment 3: robustness sweep ---------------------------------------------------------
def truth_flow(setup: Setup, perturbation: float, georgiana_share: float | None = None):
    """A truth that differs from the forecast (the twin's: a smooth along-channel perturbation of
    relative rms ``perturbation`` and, if given, another Georgiana share), as a Flow."""
    from tasks.simulate.sim import Flow
    from tasks.simulate.twin import TruthSpec, flows

    shares = () if georgiana_share is None else (("sacramento_downstream", 1.0 - georgiana_share),
                                                 ("georgiana_slough", georgiana_share))
    spec = TruthSpec(shares=shares, perturbation=perturbation, river_factor=(1.0,))
    grid, water, times, _fc, (ut, vt) = flows(setup.region, setup.date, spec)
    ok = water & np.all(np.isfinite(ut), axis=0) & np.all(np.isfinite(vt), axis=0)
    return Flow(grid.x0, grid.y0, grid.dx, grid.dy, np.asarray(times, float),
                np.where(ok, np.nan_to_num(ut), 0.0), np.where(ok, np.nan_to_num(vt), 0.0), ok, grid.epsg)


SWEEP = {  # factor -> values; the baseline is the first value of each (moderate 3 m/s wind)
    "wind_m_s": [3.0, 0.0, 5.0, 7.0],
    "gps_noise_m": [3.0, 8.0, 15.0],
    "forecast_error": [0.0, 0.2, 0.4],
    "thrust_m_s": [0.6, 0.45, 0.35],
    "resolution_m": [10.0, 20.0],
}
QUICK_SWEEP = {"wind_m_s": [3.0, 6.0], "gps_noise_m": [10.0], "forecast_error": [0.3], "thrust_m_s": [0.4],
               "resolution_m": [20.0]}


@dataclass
class SweepPoint:
    """One run of the sweep. ``bound_motor``: the lateral-balance lower bound on the motor-on
    fraction, on this run's tracks, of any thrust history that keeps the same drifters off the
    banks against the push they met (:func:`motor_time_bound`, bank to bank; never above
    ``motor_on``); ``bound_c_motor``: the same inside the path's water C, where every ON-OFF
    threshold setting of the SPEC §6 automaton keeps them (any thresholds switch the motors on
    in T_shore); ``bound_r_motor``: that one from the drifters' release points instead of
    anywhere across the channel; ``thrust_efficiency``: the share of the thrust that worked
    against the push (:func:`motor_time_bound`). NaN if not computed."""

    factor: str
    value: float
    thresholds: str
    drifters: int
    assigned: int
    grounded: int
    motor_on: float
    cycles: int
    drift_fixes: float
    bound_motor: float = float("nan")
    bound_c_motor: float = float("nan")
    thrust_efficiency: float = float("nan")
    bound_r_motor: float = float("nan")

    @property
    def success(self) -> float:
        return self.assigned / self.drifters


def sweep_points(grid: dict) -> list[tuple[str, float]]:
    """(factor, value) of the sweep: the baseline once as ("baseline", 0), then every other value
    of each factor."""
    pts = [("baseline", 0.0)]
    for factor, values in grid.items():
        base = SWEEP[factor][0]
        pts += [(factor, float(v)) for v in values if v != base]
    return pts


def sweep(setups: dict, work, *, grid: dict | None = None, east: int = 4, west: int = 6, hours: float = 1.25,
          seed: int = 0, thresholds: dict | None = None) -> list[SweepPoint]:
    """One factor at a time around the baseline (``SWEEP``'s first values: 3 m/s cross-wind,
    3 m GPS noise, truth = forecast, ā = 0.6 m/s, 10 m policies; ``setups``: resolution ->
    Setup): path selection with ``east`` + ``west`` controlled drifters. ``thresholds``: label ->
    {v_shore_threshold_s, v_center_threshold_s} or a wind-aware rule (:func:`rule_thresholds`),
    each run on the same points (same seed, same truth). Returns a flat list of points, each
    with its motor-time bounds (:func:`motor_time_bound`)."""
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    thresholds = thresholds or {"paper": {}}
    base_res = SWEEP["resolution_m"][0]
    key = Ed25519PrivateKey.generate()
    signed: dict = {}

    def files_for(res, th):
        k = (res, tuple(sorted(th.items())))
        if k not in signed:
            signed[k] = signed_files(setups[res], key, **th)
        return signed[k]
    truths: dict = {}
    geoms: dict = {}
    corridors: dict = {}
    out = []
    for factor, value in sweep_points(grid or SWEEP):
        over = {"wind_m_s": SWEEP["wind_m_s"][0]}
        res = base_res
        if factor == "resolution_m":
            res = value
        elif factor == "forecast_error":
            if value not in truths:  # perturbed flow and a Georgiana share off by 0.3 x the error
                truths[value] = truth_flow(setups[base_res], value, georgiana_share=0.25 + 0.3 * value)
            over["truth"] = truths[value]
        elif factor != "baseline":
            over[factor] = value
        s = setups[res]
        start, rel = path_start(s, hours)
        for lab, rule in thresholds.items():
            wind = over.get("wind_m_s", SWEEP["wind_m_s"][0])
            th = rule_thresholds(rule, push_m_s=math.hypot(*run_push(RunSpec({}, hours, start, rel, wind_m_s=wind),
                                                                       PATH_WIND_FROM_DEG)))
            spec = RunSpec(assignment=mission_assignment(east, west), hours=hours, start=start, release=rel,
                           wind_from_deg=PATH_WIND_FROM_DEG, seed=seed, **over, **th)
            r = run(s, spec, Path(work) / f"{factor}-{value:g}-{lab}", files=files_for(res, th), key=key)
            flow = spec.truth or s.flow
            if id(flow) not in geoms:
                geoms[id(flow)] = channel_geometry(flow)
            g = geoms[id(flow)]
            for v in set(spec.assignment.values()):
                if (id(flow), res, v) not in corridors:
                    corridors[(id(flow), res, v)] = policy_corridor(s, v, flow, g)
            kw = dict(geometry=g, thrust_m_s=spec.thrust_m_s or float(s.region.policy.a_center))
            banks = motor_time_bound(flow, r["tracks"], **kw)
            kw["corridors"] = {d: corridors[(id(flow), res, v)] for d, v in spec.assignment.items()}
            in_c = motor_time_bound(flow, r["tracks"], **kw)
            in_c_rel = motor_time_bound(flow, r["tracks"], **kw, from_release=True)
            out.append(SweepPoint(factor, float(value), lab, r["drifters"], r["assigned"], r["grounded"],
                                  r["motor_on"], r["cycles"], r["drift_fixes"], banks["fraction"], in_c["fraction"],
                                  in_c["efficiency"], in_c_rel["fraction"]))
    return out


def policy_corridor(setup: Setup, variant: str, flow, geometry: ChannelGeometry):
    """:func:`mask_corridor` of the path's water C (SPEC §6, :func:`hardware.regions.path_water`
    of the variant's T_shore and avoid set, the same in every tide phase) on ``flow``'s grid."""
    from hardware.regions import path_water
    from tasks.grid import Grid
    from tasks.solve.policy import read_policy

    ds = read_policy(setup.policy_paths[variant][0])
    c = path_water(ds["t_shore"].values.astype(bool), ds["avoid"].values.astype(bool))
    return mask_corridor(flow, geometry, c, Grid.from_attrs(ds.attrs))


def run_push(spec: RunSpec, wind_from_deg: float) -> tuple[float, float]:
    """The wind push (east, north) m/s the simulator applied in ``spec`` with the wind from
    ``wind_from_deg`` (what :func:`run` returns): SimConfig.wind_push, the one definition."""
    from tasks.simulate.sim import SimConfig

    return SimConfig(start=spec.start, hours=spec.hours, drifters=1, release=spec.release, wind_speed_m_s=spec.wind_m_s,
                     wind_from_deg=float(wind_from_deg)).wind_push


def sweep_line(pts: list[SweepPoint], label: str = "paper") -> str:
    p = [q for q in pts if q.thresholds == label]
    ok = sum(q.assigned for q in p)
    n = sum(q.drifters for q in p)
    return (f"experiment=sweep points={len(p)} success={ok}/{n} grounded={sum(q.grounded for q in p)} "
            f"motor_on={100 * np.mean([q.motor_on for q in p]):.1f}% worst_success={100 * min(q.success for q in p):.0f}%")


# --- experiment 4: thresholds ---------------------------------------------------------------
# The motor-time bound: an independent truth for what an ON-OFF setting can save. Across a
# channel, the drifter's lateral coordinate s obeys ds/dt = p_perp + thrust_perp (p_perp: all
# that moves it across besides the thrust — wind, current, disturbance — read off its track),
# and a drifter kept off the banks moves at most the channel's width W across it, so the thrust
# must take out the rest of the push:
#     a_bar * T_motor >= |integral of p_perp dt| - W      (lateral displacement balance)
# whatever the controller (thresholds, hysteresis, anything that runs the motors at a_bar) that
# meets the same push; on the run it is read from, a true lower bound of its motor time.
def lateral_bound_s(p_perp_m_s, dt_s: float, width_m: float, thrust_m_s: float) -> float:
    """Least motor time (s) that keeps a drifter inside a channel ``width_m`` metres wide while
    a push ``p_perp_m_s`` (m/s, samples every ``dt_s`` seconds, signed: + toward the right
    bank) acts across it, with the motors' speed ``thrust_m_s`` (m/s):
    max(0, |sum p_perp dt| - W) / a_bar."""
    push = abs(float(np.sum(np.asarray(p_perp_m_s, dtype=float))) * float(dt_s))
    return max(0.0, push - float(width_m)) / float(thrust_m_s)


@dataclass(frozen=True, eq=False)
class ChannelGeometry:
    """Per cell of a truth :class:`tasks.simulate.sim.Flow` grid (``[iy, ix]``): the unit cross-channel
    normal (east, north components; pointing to the right bank looking downstream, i.e. the
    channel axis — the principal axis of the flow over all frames — turned 90 degrees clockwise
    from its downstream sense, that of the mean flow), and along that normal through the cell
    centre the water's extent: ``right_m`` / ``left_m`` metres to the right / left bank (to
    within ``step_m``); ``width_m`` = their sum."""

    normal_e: np.ndarray
    normal_n: np.ndarray
    right_m: np.ndarray
    left_m: np.ndarray
    step_m: float

    @property
    def width_m(self) -> np.ndarray:
        return self.right_m + self.left_m


def _cells(flow):
    iy, ix = np.nonzero(flow.water)
    return iy, ix, flow.x0 + (ix + 0.5) * flow.dx, flow.y0 + (iy + 0.5) * flow.dy


def _lookup(mask, x0, y0, dx, dy, px, py):
    """mask[iy, ix] at points (metres), False outside the grid."""
    ny, nx = mask.shape
    jx = np.floor((px - x0) / dx).astype(int)
    jy = np.floor((py - y0) / dy).astype(int)
    inside = (jx >= 0) & (jx < nx) & (jy >= 0) & (jy < ny)
    out = np.zeros(px.shape, dtype=bool)
    out[inside] = mask[jy[inside], jx[inside]]
    return out


def channel_geometry(flow, *, step_m: float | None = None, max_m: float = 1500.0) -> ChannelGeometry:
    """The cross-channel normal and the water's extent along it for every water cell of
    ``flow`` (see :class:`ChannelGeometry`); from the flow's own frames and water mask, not from
    the policies (the bound must not depend on what the controller is given). ``step_m``
    (default a quarter cell) is the resolution; reaches longer than ``max_m`` are cut there."""
    u, v = np.asarray(flow.u, float), np.asarray(flow.v, float)
    suu, svv, suv = (u * u).sum(0), (v * v).sum(0), (u * v).sum(0)
    th = 0.5 * np.arctan2(2.0 * suv, suu - svv)            # principal axis, angle from east
    ae, an = np.cos(th), np.sin(th)
    sgn = np.where(u.mean(0) * ae + v.mean(0) * an < 0.0, -1.0, 1.0)
    ae, an = ae * sgn, an * sgn                             # downstream
    ne, nn = an, -ae                                        # right of downstream
    step = float(step_m or 0.25 * min(flow.dx, flow.dy))
    iy, ix, cx, cy = _cells(flow)
    ex, ey = ne[iy, ix], nn[iy, ix]
    reach = np.full((2, len(ix)), float(max_m))
    for k, sign in enumerate((1.0, -1.0)):
        alive = np.ones(len(ix), dtype=bool)
        for j in range(1, int(max_m / step) + 1):
            if not alive.any():
                break
            r = j * step
            wet = _lookup(flow.water, flow.x0, flow.y0, flow.dx, flow.dy, cx + sign * r * ex, cy + sign * r * ey)
            stop = alive & ~wet
            reach[k, stop] = r - 0.5 * step                 # the face lies between the two samples
            alive &= wet
    right, left = np.zeros(flow.shape), np.zeros(flow.shape)
    right[iy, ix], left[iy, ix] = reach[0], reach[1]
    return ChannelGeometry(np.where(flow.water, ne, 0.0), np.where(flow.water, nn, 0.0), right, left, step)


def mask_corridor(flow, geometry: ChannelGeometry, mask, grid) -> tuple[np.ndarray, np.ndarray]:
    """Where a mask (bool ``[iy, ix]`` on ``grid``, e.g. a policy's C) lies across the channel:
    per water cell of ``flow``, the offsets (m, + toward the right bank, from the middle of the
    water chord along the normal through the cell) of the first and last point of the chord in
    the mask — the hull of the mask's part of that cross-section. Cells whose chord misses the
    mask get an empty corridor (lo > hi)."""
    g = geometry
    iy, ix, cx, cy = _cells(flow)
    ex, ey = g.normal_e[iy, ix], g.normal_n[iy, ix]
    r_right, r_left = g.right_m[iy, ix], g.left_m[iy, ix]
    mid = 0.5 * (r_right - r_left)                          # the chord's middle, from the cell
    lo = np.full(len(ix), np.inf)
    hi = np.full(len(ix), -np.inf)
    m = np.asarray(mask, dtype=bool)
    top = float(max(r_right.max(), r_left.max())) if len(ix) else 0.0
    for r in np.arange(-top, top + g.step_m, g.step_m):
        on = (r <= r_right) & (-r <= r_left)
        if not on.any():
            continue
        hit = on & _lookup(m, grid.x0, grid.y0, grid.dx, grid.dy, cx + r * ex, cy + r * ey)
        lo[hit] = np.minimum(lo[hit], r - mid[hit])
        hi[hit] = np.maximum(hi[hit], r - mid[hit])
    out_lo, out_hi = np.full(flow.shape, np.inf), np.full(flow.shape, -np.inf)
    out_lo[iy, ix], out_hi[iy, ix] = lo, hi
    return out_lo, out_hi


def corridor_bound_s(p_perp_m_s, lo_m, hi_m, dt_s: float, thrust_m_s: float, *, block: int = 5,
                     smooth: int = 31, ds_m: float = 1.0,
                     start_m: float | None = None, through_m=None) -> float:
    """Least motor time (s) that keeps a drifter inside a corridor across the channel while the
    cross push ``p_perp_m_s`` (m/s, per fix, + toward the right bank) acts, with motors of speed
    ``thrust_m_s`` (m/s): the lateral balance of :func:`lateral_bound_s` for a corridor that
    changes along the way. ``lo_m`` / ``hi_m`` (per fix, m, + toward the right bank): the
    corridor's edges in the drifter's lateral frame (bank to bank on a centre line: -W/2, +W/2).
    There the drifter's offset is s = P(t) - C(t) (P the push integral, C the thrust integral) and the motor time is at least
    the total variation of C over ā. Exact minimum over every C (no rate limit: a relaxation),
    by a value function over z = s - P on a ``ds_m`` grid; free start anywhere in the corridor.
    Edges are running medians over ``smooth`` fixes (the chord through the mouth of a
    side inlet runs up the inlet: no room a drifter can use and come back from), the widest
    extent in each ``block`` of fixes. No free restart where the width jumps (a junction): the
    first form had one, for edges given from the chord's middle, which jumps there; in the
    drifter's own frame (:func:`motor_time_bound`) it would only let the drifter cross the
    channel at the fork for nothing (the sweep's baseline run with 96 s: 6.6 % of its time with
    restarts, 7.6 % without, motor on 8.6 %). Constant corridor of width W and
    constant push: max(0, |p T| - W) / ā. ``start_m``: start at this offset (m, same frame)
    instead of anywhere (e.g. the release point: then W/2 instead of W from the centre line).
    ``through_m`` (per fix, m, same frame): a path the corridor must keep after the smoothing —
    the drifter's own offsets, so that the thrust history it really had stays feasible and the
    result never exceeds its motor time."""
    p = np.asarray(p_perp_m_s, dtype=float)
    series = [np.asarray(a, dtype=float) for a in (lo_m, hi_m)]
    n = len(p)
    if n == 0:
        return 0.0
    if n > smooth:
        h = smooth // 2

        def med(a):
            pad = np.concatenate([np.full(h, a[0]), a, np.full(h, a[-1])])
            return np.median(np.lib.stride_tricks.sliding_window_view(pad, 2 * h + 1), axis=1)

        series = [med(a) for a in series]
    lo_f, hi_f = series
    if through_m is not None:               # where there is a corridor, it holds the path (and the
        path = np.asarray(through_m, dtype=float)   # offset after each fix's step: a block ends there)
        after = np.r_[path[1:], path[-1:]]
        has = np.isfinite(lo_f) & np.isfinite(hi_f) & (hi_f >= lo_f)
        lo_f = np.where(has, np.minimum(lo_f, np.minimum(path, after)), lo_f)
        hi_f = np.where(has, np.maximum(hi_f, np.maximum(path, after)), hi_f)
    edges = list(range(0, n, block)) + [n]
    nb = len(edges) - 1
    bp = np.array([p[edges[k]:edges[k + 1]].sum() * dt_s for k in range(nb)])
    blo = np.array([lo_f[edges[k]:edges[k + 1]].min() for k in range(nb)])
    bhi = np.array([hi_f[edges[k]:edges[k + 1]].max() for k in range(nb)])
    ok = np.isfinite(blo) & np.isfinite(bhi) & (bhi >= blo)
    if not ok.any():
        return 0.0
    blo, bhi = np.where(ok, blo, -np.inf), np.where(ok, bhi, np.inf)   # no corridor there: no constraint
    P = np.cumsum(bp)                       # push integral at the end of each block (m)
    lo, hi = blo - P, bhi - P               # the corridor in z = s - P
    zmin, zmax = lo[ok].min(), hi[ok].max()
    if start_m is not None:
        zmin, zmax = min(zmin, float(start_m)), max(zmax, float(start_m))
    z = np.arange(np.floor(zmin / ds_m) - 1, np.ceil(zmax / ds_m) + 2) * ds_m
    k = np.arange(len(z)) * ds_m
    first = int(np.argmax(ok))
    if start_m is None:                     # free start anywhere in the first corridor
        V = np.where((z >= blo[first] - 0.5 * ds_m) & (z <= bhi[first] + 0.5 * ds_m), 0.0, np.inf)
    else:                                   # from the start offset (z = s before any push)
        V = np.abs(z - float(start_m))
        V = np.where(V <= 0.5 * ds_m, 0.0, np.inf)
        if not np.isfinite(V).any():
            V[int(np.argmin(np.abs(z - float(start_m))))] = 0.0
    for j in range(first, nb):
        V = np.minimum.accumulate(V - k) + k                 # thrust moves z at cost |dz|
        V = (np.minimum.accumulate((V + k)[::-1]) - k[::-1])[::-1]
        V = np.where((z >= lo[j] - 0.5 * ds_m) & (z <= hi[j] + 0.5 * ds_m), V, np.inf)   # in the corridor now
    return float(V.min()) / float(thrust_m_s)


def motor_time_bound(flow, tracks, *, thrust_m_s: float, period_s: float = 2.0,
                     geometry: ChannelGeometry | None = None, corridors: dict | None = None,
                     from_release: bool = False, margin_m: float = 0.0) -> dict:
    """The lateral-balance bound (:func:`corridor_bound_s`) for every drifter of ``tracks`` (a
    Simulation's tracks: true positions every ``period_s`` s, ``thrust`` m/s and ``heading``
    compass degrees as commanded at each fix and held to the next), over its fixes until it
    grounds or leaves the water.

    Everything comes from the drifter's own track, so that on that track the result is a true
    lower bound of its motor time (a certificate: ``tests/test_experiments.py`` checks it on a
    simulated run, ``tests/test_thresholds_bound.py`` on analytic tracks): the lateral
    coordinate σ is the sum of its steps along the local
    cross-channel normal n (:func:`channel_geometry`), the push across is what moved it besides
    the thrust (step·n − thrust·(sin h, cos h)·n·period: wind, current, disturbance alike), and
    the corridor's edges are placed in that same frame (the chord's middle moves across where
    the channel widens on one side, e.g. at the Georgiana's mouth: measured from the chord's
    middle the drifter would seem to move when it does not, which made the first form of this
    bound, built on the wind push alone, exceed 54 of 120 real drifter-runs' motor time, by up
    to 43 %). For another
    controller on the same day it is an estimate: its track meets a slightly different push.

    The corridor: bank to bank (any controller that keeps the drifter off the land), or
    ``corridors[drifter]`` = (lo, hi) per flow cell (:func:`mask_corridor`, e.g. of the drifter's
    policy's C: any ON-OFF thresholds, SPEC §6, switch the motors on in T_shore, outside C),
    always widened to hold the drifter's own positions. ``from_release``: start where the track
    starts, not anywhere across the channel. ``margin_m``: widen each corridor by this much on
    both sides (within the banks). Returns ``bound_s`` (sum over drifters), ``time_s`` (their
    time in the run: rows x period, as motor_on counts), ``fraction`` (bound_s / time_s),
    ``per_drifter`` (drifter -> (bound s, time s, push integral m, motor s)) and ``efficiency``:
    the mean share of the thrust, over the actuated fixes, that worked across the channel
    against the push (1 = straight across; NaN without actuation) — set by the bearing map, not
    by the thresholds."""
    g = geometry or channel_geometry(flow)
    ny, nx = flow.shape
    per, eff = {}, []
    for d, t in tracks.groupby("drifter", sort=True):
        x, y = t["x"].to_numpy(float), t["y"].to_numpy(float)
        thrust = t["thrust"].to_numpy(float) if "thrust" in t else np.zeros(len(t))
        heading = np.radians(np.nan_to_num(t["heading"].to_numpy(float))) if "heading" in t else np.zeros(len(t))
        afloat = ~np.cumsum(t["grounded"].to_numpy(bool)).astype(bool)
        ix = np.floor((x - flow.x0) / flow.dx).astype(int)
        iy = np.floor((y - flow.y0) / flow.dy).astype(int)
        ok = afloat & (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        ok[ok] = flow.water[iy[ok], ix[ok]]
        ok = np.cumprod(ok).astype(bool)        # up to the first fix off the water or the grid
        m = int(ok.sum())
        motor = float(np.sum(thrust[:m] > 0)) * period_s
        if m == 0:
            per[d] = (0.0, len(t) * period_s, 0.0, motor)
            continue
        jy, jx = iy[:m], ix[:m]
        ne, nn = g.normal_e[jy, jx], g.normal_n[jy, jx]
        th_n = thrust[:m] * (np.sin(heading[:m]) * ne + np.cos(heading[:m]) * nn)     # m/s across, + right
        step_n = np.zeros(m)
        step_n[:-1] = np.diff(x[:m]) * ne[:-1] + np.diff(y[:m]) * nn[:-1]
        push_n = step_n / period_s - np.where(np.arange(m) < m - 1, th_n, 0.0)      # all but the thrust
        sigma = np.r_[0.0, np.cumsum(step_n[:-1])]                                  # own lateral frame
        cx, cy = flow.x0 + (jx + 0.5) * flow.dx, flow.y0 + (jy + 0.5) * flow.dy
        off = 0.5 * (g.left_m[jy, jx] - g.right_m[jy, jx]) + (x[:m] - cx) * ne + (y[:m] - cy) * nn
        shift = sigma - off                     # chord-middle frame -> own frame, per fix
        w = g.width_m[jy, jx]
        if corridors is not None and d in corridors:
            clo, chi = corridors[d]
            lo = np.maximum(clo[jy, jx] - margin_m, -0.5 * w)
            hi = np.minimum(chi[jy, jx] + margin_m, 0.5 * w)
        else:
            lo, hi = -0.5 * w, 0.5 * w
        b = corridor_bound_s(push_n, lo + shift, hi + shift, period_s, thrust_m_s,
                             start_m=0.0 if from_release else None, through_m=sigma)
        per[d] = (b, len(t) * period_s, float(np.sum(push_n)) * period_s, motor)
        on = thrust[:m] > 0
        if on.any():
            against = -np.sign(np.sum(push_n)) * th_n[on] / thrust[:m][on]
            eff.append((float(np.sum(against)), int(on.sum())))
    bound = sum(v[0] for v in per.values())
    total = sum(v[1] for v in per.values())
    n_on = sum(e[1] for e in eff)
    return {"bound_s": bound, "time_s": total, "fraction": bound / total if total else 0.0, "per_drifter": per,
            "efficiency": sum(e[0] for e in eff) / n_on if n_on else float("nan")}


def derived_v_shore_threshold(params, *, period_s: float = 2.0, missed_periods: int = 2, gps_noise_m: float = 3.0,
                              k_sigma: float = 3.0) -> float:
    """A V_shore threshold from the disturbance bound and the fix period instead of the paper's
    300 s: the controller must see D before the worst push can take the drifter ashore. It
    decides at most (missed_periods + 1) periods late (the stale-fix failsafe takes over after
    that), and a fix may lie k·σ of GPS noise on the safe side, which the push a_shore (the
    bound V_shore was solved with, m/s) covers in k·σ/a_shore seconds; thrust ā > a_shore then
    stops the approach at once (no inertia at these speeds). Seconds."""
    return float((missed_periods + 1) * period_s + k_sigma * gps_noise_m / float(params.a_shore))


def rule_thresholds(rule: dict, *, push_m_s: float) -> dict:
    """The thresholds a setting gives for a day whose forecast wind pushes a drifter at
    ``push_m_s`` (m/s, leeway x wind speed): a fixed setting ({v_shore_threshold_s,
    v_center_threshold_s}) as it is; a wind-aware one also carries ``calm_v_shore_threshold_s``
    and ``calm_push_m_s`` and uses the calm threshold while the push is at most ``calm_push_m_s``."""
    th = {k: float(rule[k]) for k in ("v_shore_threshold_s", "v_center_threshold_s") if k in rule}
    if "calm_v_shore_threshold_s" in rule and push_m_s <= float(rule["calm_push_m_s"]) + 1e-12:
        th["v_shore_threshold_s"] = float(rule["calm_v_shore_threshold_s"])
    return th


def wind_aware_threshold(params, *, calm_v_shore_threshold_s: float) -> dict:
    """A wind-aware V_shore threshold from the bounds the maps were solved with: V_shore's time
    is a worst case only while the real push toward the bank is at most a_shore, and V_center's
    way back (the bearing the motors follow) is guaranteed only while the disturbance is at most
    b̄ = b_center. On a day whose forecast wind pushes less than both (leeway x speed <=
    min(a_shore, b_center)), the controller may wait until ``calm_v_shore_threshold_s``; above
    it the disturbance-bound threshold of :func:`derived_v_shore_threshold` holds. Seconds."""
    return {"v_shore_threshold_s": float(round(derived_v_shore_threshold(params))), "v_center_threshold_s": 8.0,
            "calm_v_shore_threshold_s": float(calm_v_shore_threshold_s),
            "calm_push_m_s": float(min(params.a_shore, params.b_center))}


def threshold_candidates(params) -> dict:
    """label -> thresholds: the paper's (300 s, 8 s), the derived V_shore threshold τ, a search
    below it (τ/2, τ/4, 3τ/4: how much of the margin is needed), τ with a wider L (12 s), and
    wind-aware settings (:func:`wind_aware_threshold`: τ/4 or τ/2 on days whose forecast push is
    within the maps' bounds, τ above; τ/8 there grounds drifters at 3 m/s, docs/benchmarks.md).
    A wider L alone (30 s) was tried and grounds drifters: the motors stop before the drifter is
    back in the centre strip; a narrower one (4 s) and 150 s cut less (docs/benchmarks.md)."""
    tau = round(derived_v_shore_threshold(params))
    c = {"paper": {"v_shore_threshold_s": 300.0, "v_center_threshold_s": 8.0}}
    for vs in (tau, round(tau / 2), round(tau / 4), round(0.75 * tau)):
        c[f"vs{vs:g}-vc8"] = {"v_shore_threshold_s": float(vs), "v_center_threshold_s": 8.0}
    c[f"vs{tau:g}-vc12"] = {"v_shore_threshold_s": float(tau), "v_center_threshold_s": 12.0}
    for calm in (round(tau / 4), round(tau / 2)):
        c[f"wind{calm:g}-{tau:g}"] = wind_aware_threshold(params, calm_v_shore_threshold_s=float(calm))
    return c


def choose_thresholds(pts: list[SweepPoint], *, baseline: str = "paper", cut: float = 0.30) -> dict:
    """Per candidate: mean motor-on over the sweep, its cut relative to ``baseline``, whether it
    holds: 0 groundings at every point where the baseline has 0 (a point where the paper's
    thresholds ground too, e.g. too coarse a policy grid, is reported, not held against a
    candidate that grounds no more there) and success >= the baseline's at every point. The
    chosen one: the largest cut among those that hold, if it is >= ``cut``; else None.
    ``bound``: the mean over the baseline's points of the motor-time bounds (on its own tracks:
    what those drifters could have saved on the paths they took, an estimate for another
    setting, whose drifters meet a slightly different push) and the cut they would give —
    "thresholds" (inside C, where any ON-OFF setting keeps them), "thresholds_release" (the same
    from the release points) and "any" (bank to bank: any controller)."""
    labs = sorted({p.thresholds for p in pts})
    base = {(p.factor, p.value): p for p in pts if p.thresholds == baseline}
    base_motor = float(np.mean([p.motor_on for p in base.values()]))
    table = {}
    for lab in labs:
        mine = [p for p in pts if p.thresholds == lab]
        m = float(np.mean([p.motor_on for p in mine]))
        holds = all((p.grounded == 0 if base[(p.factor, p.value)].grounded == 0 else
                     p.grounded <= base[(p.factor, p.value)].grounded)
                    and p.assigned >= base[(p.factor, p.value)].assigned for p in mine)
        table[lab] = {"motor_on": m, "cut": 1.0 - m / base_motor if base_motor > 0 else 0.0, "holds": holds,
                      "grounded": sum(p.grounded for p in mine), "success": sum(p.assigned for p in mine),
                      "drifters": sum(p.drifters for p in mine),
                      "unsafe_points": [f"{p.factor}={p.value:g}" for p in mine if p.grounded]}
    ok = [lab for lab in labs if lab != baseline and table[lab]["holds"] and table[lab]["cut"] >= cut]
    best = max(ok, key=lambda lab: table[lab]["cut"]) if ok else None
    bound = {}
    for key, name in (("bound_r_motor", "thresholds_release"), ("bound_c_motor", "thresholds"),
                      ("bound_motor", "any")):
        vals = [getattr(p, key) for p in base.values()]
        if vals and all(np.isfinite(vals)):
            m = float(np.mean(vals))
            bound[name] = {"motor_on": m, "cut": 1.0 - m / base_motor if base_motor > 0 else 0.0}
    return {"table": table, "chosen": best, "baseline": baseline, "bound": bound}


def _bound_fields(choice: dict) -> str:
    b = choice.get("bound", {})
    return "".join(f" {k}={100 * b[n]['cut']:.0f}%" for k, n in (("bound_cut", "thresholds"),
                                                                  ("release_bound_cut", "thresholds_release"),
                                                                  ("any_controller_cut", "any")) if n in b)


def thresholds_line(choice: dict, candidates: dict) -> str:
    """The experiment's last line; ``bound_cut`` / ``release_bound_cut`` / ``any_controller_cut``:
    the cut the motor-time bounds on the paper runs' tracks would give inside C / inside C from
    the releases / bank to bank (:func:`choose_thresholds`)."""
    return _thresholds_line(choice, candidates) + _bound_fields(choice)


def _thresholds_line(choice: dict, candidates: dict) -> str:
    b = choice["chosen"]
    if b is None:
        tab = choice["table"]
        others = [k for k in tab if k != choice["baseline"]]
        holding = [k for k in others if tab[k]["holds"]]
        s = "experiment=thresholds chosen=none"
        if holding:
            h = max(holding, key=lambda k: tab[k]["cut"])
            s += f" best_holding={h} cut={100 * tab[h]['cut']:.0f}% grounded={tab[h]['grounded']}"
        best = max(others, key=lambda k: tab[k]["cut"])
        return s + (f" largest_cut={best} cut={100 * tab[best]['cut']:.0f}% holds={tab[best]['holds']} "
                    f"grounded={tab[best]['grounded']}")
    t = choice["table"][b]
    th = candidates[b]
    calm = (f" calm_v_shore={th['calm_v_shore_threshold_s']:g}s calm_push={th['calm_push_m_s']:g}m/s"
            if "calm_v_shore_threshold_s" in th else "")
    return (f"experiment=thresholds chosen={b} v_shore={th['v_shore_threshold_s']:g}s v_center={th['v_center_threshold_s']:g}s{calm} "
            f"cut={100 * t['cut']:.0f}% grounded={t['grounded']} success={t['success']}/{t['drifters']} "
            f"baseline_success={choice['table'][choice['baseline']]['success']}/{t['drifters']}")
