"""The paper's field tests in simulation: obstacle avoidance, path selection, a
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
section (the synthetic model's sections, nearest to its last true position; the region config's
``branch_sections`` map path variants to them) or, still inside at the end, when it lies within ``BRANCH_RADIUS_M``
of it. Anything else (grounded, still upstream) is not a success.

Thresholds: the solver's V maps do not depend on the controller thresholds (they only classify
L and D, SPEC §6), so :func:`signed_files` re-stamps ``v_shore_threshold_s`` /
``v_center_threshold_s`` on the solved policies instead of solving again; the policy id then
names the source policy and the header carries the thresholds the controller uses.

Motor-time bound (experiment 4's independent truth, :func:`motor_time_bound`): the lateral
displacement balance across the channel, read off a run's own tracks, gives the least motor time
those drifters could have used on the path they took while staying off the banks (or inside the
path's water C, where any ON-OFF thresholds keep them), so a threshold search can be read
against what is attainable (docs/benchmarks-history.md, "Experiment 4: the bound corrected").
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from datetime import datetime, timedelta, timezone
from pathlib import Path

import httpx
import numpy as np
import xarray as xr
from scipy import ndimage
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from hardware.agent import Agent, AgentConfig
from hardware.controller import ControllerConfig
from hardware.gateway.admin import add_identities, add_identity
from hardware.gateway.app import create_app
from hardware.gateway.server import BackgroundServer
from hardware.policy_file import generate_keypair, load_public_key, load_signing_key, read_header
from hardware.regions import path_water
from tasks.assimilate.collect import collect
from tasks.assimilate.pipeline import assimilate_day
from tasks.deploy.publish import deploy
from tasks.deploy.target import GatewayTarget
from tasks.grid import Grid
from tasks.ingest import build_inputs
from tasks.ingest.expressions import evaluate
from tasks.ingest.inputs import write_inputs
from tasks.ingest.rasterize import rasterize_layers
from tasks.ingest.region import RegionConfig, default_region_path, region_grid
from tasks.ingest.stage import obtain_forecast
from tasks.ingest.tides import day_window
from tasks.mission import parse_assignments
from tasks.simulate import scenario
from tasks.simulate.hil import HilSimulation, fly_hil
from tasks.simulate.bound import ChannelGeometry, channel_geometry, mask_corridor, motor_time_bound
from tasks.simulate.sim import Flow, SimConfig, Simulation, flow_bearing, load_flow
from tasks.simulate.thresholds import rule_thresholds
from tasks.simulate.twin import TruthSpec, flows
from tasks.solve.checks import check_run
from tasks.solve.jobs import solve_policy_job
from tasks.solve.drift import DRIFT_MARGIN_M_S, wind_push
from tasks.solve.policy import add_drift_time, read_policy, write_policy
from tasks.vocab import TidePhase

DATE = "2026-06-03"
BRANCH_RADIUS_M = 250.0
# Path selection's wind blows from the west (the Delta's prevailing summer westerly, the sea
# breeze through the Carquinez Strait); a wind across the channel toward the Sacramento side of
# the fork is a harder case, reported separately (docs/benchmarks-history.md).
PATH_WIND_FROM_DEG = 270.0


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
    world: scenario.World = field(default_factory=scenario.World)
    truth: object = None          # the Flow the drifters meet; None: the forecast (truth = forecast)
    truth_name: str = "forecast"  # what the experiment lines say of it
    forecast_name: str = "synthetic"
    hil_rate: float | None = None  # controlled drifters as real on-board processes (tasks.simulate.hil), clocks x rate
    controller: str | None = None  # the simulated drifters' automaton (ControllerConfig.automaton; None: its default)

    @property
    def truth_flow(self):
        """The flow the drifters move in (the world's truth), never what the shore side plans with."""
        return self.flow if self.truth is None else self.truth

    def line_fields(self, wind_m_s: float, wind_from_deg: float) -> str:
        """``truth=… forecast=… wind_error=S@DEG`` for a run with that true wind."""
        return scenario.world_fields(self.world, truth_name=self.truth_name, forecast_name=self.forecast_name,
                                     wind_m_s=wind_m_s, wind_from_deg=wind_from_deg)

    @property
    def grid(self):
        paths = [q for v in self.policy_paths.values() for q in v]
        if not paths:
            return region_grid(self.region, self.resolution)
        return Grid.from_attrs(read_policy(paths[0]).attrs)


def prepare(work, *, region_path: str | None = None, date: str = DATE, resolution: float = 10.0,
            variants=None, params: dict | None = None, window=None, world: scenario.World | None = None,
            echo=None) -> Setup:
    """Build (or find, by the solve jobs' content keys) the day's policies with the daily flow's
    stage functions: synthetic/configured forecast (``obtain_forecast``) -> ``build_inputs`` ->
    ``solve_policy_job`` per tide phase x variant. ``params`` override the region's policy
    parameters (as ``driftnav daily --v-shore-threshold`` does); ``window`` (start, end UTC):
    only the phases with a window overlapping it are solved (a short run needs 1-3 of 12);
    ``variants=[]`` solves nothing (forecast, inputs and truth only); ``world``: what the drifters
    meet (:class:`tasks.simulate.scenario.World`; default truth = hydro, the region's hydro run of
    the day, run once and cached under ``work``); ``echo``: told in one line when that run has to be
    made."""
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
        listed = {d["name"]: TidePhase.from_dict(d) for d in json.loads(ds.attrs.get("tide_phases", "[]"))}
    if window is not None:
        a, b = window
        phases = [ph for ph in phases if any(w0 < b and a < w1 for w0, w1 in listed[ph].windows)]
    pp = region.policy if not params else replace(region.policy, **params)
    chosen = list(region.path_variants if variants is None else variants)
    paths = {v: [Path(solve_policy_job(inp, ph, v, pp, work / "policies")["path"]) for ph in phases] for v in chosen}
    world = world or scenario.World()
    flow = load_flow(fc, region=region)
    truth, truth_name = truth_of(world, region, date, work, echo=echo)
    return Setup(region, region_path, date, float(resolution), work, fc, paths, flow, inp, world=world, truth=truth,
                 truth_name=truth_name, forecast_name=Path(region.forecast.url).name if region.forecast.url else "synthetic")


def prepare_run(name: str, work, *, hours: float, region_path: str | None = None, date: str = DATE,
                world: scenario.World | None = None, echo=None) -> tuple[Setup, datetime]:
    """(setup, start UTC) of one run of experiment ``name`` lasting ``hours`` (h): the day's
    forecast and inputs first (:func:`prepare` with no variants), the run's start from them
    (:func:`obstacle_start` for "obstacle", else :func:`path_start`), then only the tide phases
    its window overlaps solved."""
    bare = prepare(work, region_path=region_path, date=date, resolution=10.0, variants=[], world=world, echo=echo)
    start = (obstacle_start if name == "obstacle" else path_start)(bare, hours)[0]
    return prepare(work, region_path=region_path, date=date, resolution=10.0,
                   window=(start, start + timedelta(hours=hours)), world=world), start


def truth_of(world: scenario.World, region, date: str, work, *, echo=None):
    """(truth Flow or None for the forecast itself, its name for the experiment lines): the
    scenario's truth — the forecast, the region's hydro run for the day (run once and cached by its
    inputs under ``work``; :func:`tasks.simulate.scenario.hydro_truth`, ``echo`` told when it runs),
    or a file."""
    if world.truth == "forecast":
        return None, "forecast"
    path = (scenario.hydro_truth(world, region, date, out_dir=Path(work), echo=echo) if world.truth == "hydro"
            else Path(world.truth))
    if not path.exists():
        raise ValueError(f"scenario truth {world.truth!r} is neither 'forecast', 'hydro' nor an existing file "
                         "(scenario.truth)")
    return scenario.truth(path, region), "hydro" if world.truth == "hydro" else path.name


def needs_drift_time(setup: Setup) -> bool:
    """Whether the setup's automaton uses the policies' passive drift time (``dwell``)."""
    return (setup.controller or ControllerConfig().automaton) == "dwell"


def forecast_push(setup: Setup, wind_m_s: float, wind_from_deg: float) -> tuple[float, float]:
    """(east, north) m/s the shore expects the wind to push a drifter: leeway x the FORECAST
    wind of a run whose true wind is ``wind_m_s`` from ``wind_from_deg`` (the scenario's
    forecast error applied; never the true wind when the scenario names a forecast)."""
    return wind_push(setup.world.leeway, *setup.world.forecast_wind(wind_m_s, wind_from_deg))


def drift_policy_paths(setup: Setup, push: tuple[float, float], margin_m_s: float | None = None) -> dict:
    """variant -> the setup's policy files with ``v_drift`` added for ``push`` (m/s east, north;
    :func:`tasks.solve.policy.add_drift_time` on each phase's forecast flow from the inputs, with
    ``margin_m_s``, default :data:`DRIFT_MARGIN_M_S`), written once beside the policies (named
    by the source file, the push and the margin)."""
    m = DRIFT_MARGIN_M_S if margin_m_s is None else float(margin_m_s)
    tag = f"{push[0]:+.4f}_{push[1]:+.4f}_m{m:g}"
    out = {}
    with xr.open_dataset(setup.inputs_path) as inp:
        for v, paths in setup.policy_paths.items():
            out[v] = []
            for p in paths:
                dst = Path(p).parent.parent / "policies-drift" / f"{Path(p).stem}_push{tag}.nc"
                if not dst.exists():
                    ds = read_policy(p)
                    sel = inp.sel(phase=ds.attrs["tide_phase"])
                    write_policy(add_drift_time(ds, sel["u"].values, sel["v"].values, push=push, margin_m_s=m), dst)
                out[v].append(dst)
    return out


def signed_files(setup: Setup, key, *, v_shore_threshold_s: float | None = None,
                 v_center_threshold_s: float | None = None, push: tuple[float, float] | None = None) -> dict:
    """variant -> the signed policy files (bytes) of every phase, thresholds re-stamped when
    given (:func:`tasks.simulate.scenario.sign`), signed the evening before the setup's day and
    valid a week after it (:func:`file_validity`); ``push`` (m/s east, north, the forecast wind's):
    with the passive drift time for it (:func:`drift_policy_paths`)."""
    created, expires = file_validity(setup.date)
    source = setup.policy_paths if push is None else drift_policy_paths(setup, push)
    datasets = {v: [read_policy(p) for p in paths] for v, paths in source.items()}
    return scenario.sign(datasets, created=created, expires=expires, key=key, v_shore_threshold_s=v_shore_threshold_s,
                         v_center_threshold_s=v_center_threshold_s).files


def policy_warnings(setup: Setup) -> list[str]:
    """The checks ``daily`` runs on a day's policies before it deploys them
    (:func:`tasks.solve.checks.check_run`: centre out of reach, danger at release, with the
    region's ``checks`` shares), one line each, on the setup's inputs and policy files."""
    paths = [p for v in setup.policy_paths.values() for p in v]
    if not paths:
        return []
    return check_run(setup.inputs_path, paths, list(setup.policy_paths), **setup.region.checks.to_dict())


def file_validity(date: str) -> tuple[datetime, datetime]:
    """(created, expires) UTC of an experiment's policy files: signed 12 h before the day
    ``date`` (YYYY-MM-DD, 00:00 UTC) as a morning deployment would be, so a drifter's
    stale-policy watchdog (48 h) still flies them through the region's local day, and expiring a
    week after it; an experiment runs on any day."""
    day = datetime.fromisoformat(date).replace(tzinfo=timezone.utc)
    return day - timedelta(hours=12), day + timedelta(days=7)


def pick_start(flow, point, *, hours: float, toward_deg: float, date: str = DATE, tz: str = "America/Los_Angeles",
               step_min: int = 15) -> datetime:
    """The start (``step_min`` steps over the local day, run inside it) that maximises the mean
    truth-flow component toward ``toward_deg`` at ``point`` (x, y metres) over ``hours``: e.g.
    the strongest flood (upstream, paper Fig. 6) or the strongest ebb toward the fork (Fig. 7)."""
    return strongest_flow(flow, point, hours=hours, toward_deg=toward_deg, date=date, tz=tz, step_min=step_min)[0]


def point_series(flow, point, ts) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) m/s at ``point`` (x, y metres) at each time of ``ts`` (s since 1970 UTC): the numbers
    ``flow.velocity`` gives time by time (bilinear in space at each frame, linear between frames,
    clamped outside the file's span), with one spatial look-up per frame instead of one per time."""
    px, py = np.array([point[0]], float), np.array([point[1]], float)
    times = np.asarray(flow.times_s, float)
    f = np.array([[float(c[0]) for c in flow.velocity(px, py, float(t))] for t in times])   # (frame, u|v)
    ts = np.asarray(ts, float)
    nt = len(times)
    if nt < 2:
        return np.full(ts.shape, f[0, 0]), np.full(ts.shape, f[0, 1])
    j = np.clip(np.searchsorted(times, ts) - 1, 0, nt - 2)
    a = np.clip((ts - times[j]) / (times[j + 1] - times[j]), 0.0, 1.0)[:, None]
    uv = (1.0 - a) * f[j] + a * f[j + 1]
    return uv[:, 0], uv[:, 1]


def strongest_flow(flow, point, *, hours: float, toward_deg: float, date: str = DATE,
                   tz: str = "America/Los_Angeles", step_min: int = 15) -> tuple[datetime, float]:
    """(start UTC, its mean flow component toward ``toward_deg`` in m/s) of :func:`pick_start`:
    13 samples over each candidate run."""
    a, b = day_window(date, tz)
    ex, ey = math.sin(math.radians(toward_deg)), math.cos(math.radians(toward_deg))
    starts = []
    s = a.timestamp()
    while s + hours * 3600.0 <= b.timestamp():
        starts.append(s)
        s += 60.0 * step_min
    if not starts:
        raise ValueError(f"a run of {hours:g} h does not fit in the local day {date} ({tz}; region config key timezone)")
    u, v = point_series(flow, point, np.concatenate([s + np.linspace(0.0, hours * 3600.0, 13) for s in starts]))
    comps = (ex * u + ey * v).reshape(len(starts), 13)
    best = None
    for s, row in zip(starts, comps):
        comp = np.mean(row)
        if best is None or comp > best[0]:
            best = (comp, s)
    return datetime.fromtimestamp(best[1], timezone.utc), float(best[0])


def inflow_section(region) -> tuple[float, float] | None:
    """(x, y) m of the region's main inflow: the open section with the most negative
    ``synthetic.sections`` outflow share, else the first section of the first derived branch
    (``lanes.branches``); None when the config names no open section."""
    syn = getattr(region, "synthetic", None)
    if syn is not None and syn.sections:
        s = min(syn.sections, key=lambda s: s.outflow_share)
        if s.outflow_share < 0:
            return tuple(map(float, s.at))
    lanes = getattr(region, "lanes", None)
    if lanes is not None and lanes.branches:
        first = next(iter(lanes.branches.values()))[0]
        return tuple(map(float, lanes.sections[first]))
    return None


def release_point(region, grid) -> tuple[float, float]:
    """Mid-channel where the experiments release their drifters (x, y metres, region CRS): the
    centre strip every path variant's T_center shares (else the first variant's), its water off
    every avoid set (a lane drawn across an island releases nobody on it), in the piece
    of it (8-connected) nearest the region's inflow section (:func:`inflow_section`; no section
    named: the largest piece), at its cell nearest the piece's centroid — so upstream of what
    the run meets (a fork, an island the lane leaves a gap for), in the water even where the
    channel bends. Where that strip is one piece (R6 at Walnut Grove, a straight reach) this is
    :func:`tasks.simulate.sim.default_release`."""
    layers = rasterize_layers(region, grid)
    wet = layers[region.water_layer] & ~np.logical_or.reduce([evaluate(v.avoid, layers)
                                                             for v in region.path_variants.values()])
    masks = [evaluate(v.t_center, layers) & wet for v in region.path_variants.values()]
    common = np.logical_and.reduce(masks)
    m = common if common.any() else masks[0]
    if not m.any():
        raise ValueError(f"region {region.region_id!r}: no T_center cell to release drifters in at "
                         f"{grid.dx:g} m cells (path_variants.*.t_center)")
    pieces, n = ndimage.label(m, structure=np.ones((3, 3), bool))
    inflow = inflow_section(region)
    iy, ix = np.nonzero(pieces)
    lab = pieces[iy, ix]
    if inflow is None:
        pick = int(np.argmax(np.bincount(lab)[1:])) + 1
    else:
        d = np.hypot(grid.x[ix] - inflow[0], grid.y[iy] - inflow[1])
        pick = int(lab[int(np.argmin(d))])
    iy, ix = iy[lab == pick], ix[lab == pick]
    cx, cy = grid.x[ix], grid.y[iy]
    k = int(np.argmin((cx - cx.mean()) ** 2 + (cy - cy.mean()) ** 2))
    return float(cx[k]), float(cy[k])


def downstream_bearing(flow, point, *, date: str = DATE, tz: str = "America/Los_Angeles", region=None,
                       step_min: int = 15) -> float:
    """Compass bearing (degrees clockwise from grid north) of downstream at ``point`` (x, y m):
    the forecast's mean velocity over the local day there (the river's net discharge, whatever
    the tide does). Where that mean is under 5 % of the rms speed (a tidal channel with no net
    flow), the velocity's principal axis, pointed away from the region's inflow section
    (:func:`inflow_section`); ValueError when neither says which way is down."""
    a, b = day_window(date, tz)
    uv = np.stack(point_series(flow, point, np.arange(a.timestamp(), b.timestamp(), 60.0 * step_min)), axis=1)
    mean, rms = uv.mean(axis=0), float(np.sqrt((uv ** 2).sum(axis=1).mean()))
    if rms > 0 and math.hypot(*mean) >= 0.05 * rms:
        return float(math.degrees(math.atan2(mean[0], mean[1])) % 360.0)
    where = tuple(round(c) for c in point)
    if rms == 0:
        raise ValueError(f"no way downstream at {where}: the forecast has no flow there all day "
                         "(is it water in the forecast? forecast, synthetic.sections)")
    inflow = inflow_section(region) if region is not None else None
    if inflow is None:
        raise ValueError(f"no way downstream at {where}: the forecast has no net flow there and the region config "
                         "names no inflow section (synthetic.sections, lanes.branches)")
    axis = np.linalg.eigh(uv.T @ uv)[1][:, -1]
    if axis[0] * (point[0] - inflow[0]) + axis[1] * (point[1] - inflow[1]) < 0:
        axis = -axis
    return float(math.degrees(math.atan2(axis[0], axis[1])) % 360.0)


def region_branch_sections(region) -> dict[str, str]:
    """variant -> the open section its branch leaves by: the region config's ``branch_sections``
    (or its derived lanes' last sections); a region with one path variant and one outflow section
    (``synthetic.sections`` with a positive share) leaves by that; ValueError naming the key
    when the region has neither."""
    if getattr(region, "branch_sections", None):
        return dict(region.branch_sections)
    have = {s.name for s in region.synthetic.sections} if region.synthetic is not None else set()
    outflows = [s.name for s in region.synthetic.sections if s.outflow_share > 0] if region.synthetic else []
    if len(region.path_variants) == 1 and len(outflows) == 1:
        return {next(iter(region.path_variants)): outflows[0]}
    raise ValueError(f"region {region.region_id!r}: which section does each path variant's branch leave by? "
                     f"set branch_sections: {{VARIANT: SECTION}} in the region config (sections: {sorted(have)})")


def branch_outcome(region, tracks, branch_sections=None, radius_m: float = BRANCH_RADIUS_M) -> dict:
    """drifter -> the path variant whose branch it took (see the module docstring), or None."""
    secs = {s.name: s.at for s in region.synthetic.sections}
    if getattr(region, "lanes", None) is not None:
        secs.update(region.lanes.sections)
    bs = branch_sections or region_branch_sections(region)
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
    gps_noise_m: float | None = None
    thrust_m_s: float | None = None
    passive: bool = False
    seed: int = 0
    truth: object = None
    v_shore_threshold_s: float | None = None
    v_center_threshold_s: float | None = None
    return_v_center_s: float | None = None


def run(setup: Setup, spec: RunSpec, log_dir, *, files=None, key=None) -> dict:
    """Simulate ``spec`` on ``setup``'s policies; returns the summary (drifters, grounded,
    motor_on, cycles, fixes, failsafe, exited), ``drift_fixes`` (fraction of fixes in drift),
    ``branches`` (drifter -> variant taken or None), ``assigned`` (count in the assigned
    branch), ``tracks`` and the wind used."""
    flow = spec.truth or setup.truth_flow
    wind_from = spec.wind_from_deg if spec.wind_from_deg is not None else cross_wind_from(flow, spec.release, spec.start)
    if files is None:
        key = key or scenario.throwaway_key()
        push = forecast_push(setup, spec.wind_m_s, wind_from) if needs_drift_time(setup) and not spec.passive else None
        files = signed_files(setup, key, v_shore_threshold_s=spec.v_shore_threshold_s,
                             v_center_threshold_s=spec.v_center_threshold_s, push=push)
    cfg = SimConfig(start=spec.start, hours=spec.hours, drifters=len(spec.assignment), release=spec.release,
                    release_radius_m=spec.release_radius_m, thrust_m_s=spec.thrust_m_s, passive=spec.passive,
                    seed=spec.seed, return_v_center_s=spec.return_v_center_s, controller=setup.controller,
                    **{**setup.world.sim_fields(),
                                       "gps_noise_m": setup.world.gps_noise_m if spec.gps_noise_m is None else spec.gps_noise_m,
                                       "wind_speed_m_s": spec.wind_m_s, "wind_from_deg": wind_from})
    signed = scenario.Signed(files, key.public_key())
    if setup.hil_rate and not spec.passive:   # a passive drifter needs no on-board program
        res = fly_hil(flow, signed, spec.assignment, cfg, out=Path(log_dir), region_id=setup.region.region_id,
                      rate=setup.hil_rate)
    else:
        res = scenario.fly(flow, signed, spec.assignment, cfg, log_dir=log_dir, region_id=setup.region.region_id)
    br = branch_outcome(setup.region, res.tracks) if _has_branches(setup.region) else {}
    return {**res.summary, "drift_fixes": drift_fraction(res.tracks), "branches": br,
            "assigned": sum(1 for d, v in spec.assignment.items() if br.get(d) == v),
            "main_branch": sum(1 for v in br.values() if v == main_variant(setup.region)), "tracks": res.tracks,
            "wind_from_deg": wind_from, "log_paths": res.log_paths}


def _has_branches(region) -> bool:
    """Whether :func:`region_branch_sections` knows where the region's branches leave (an
    obstacle run on a fork without ``branch_sections`` counts no branches)."""
    try:
        region_branch_sections(region)
    except ValueError:
        return False
    return True


def fork_variants(region) -> tuple[str, str]:
    """(main, side) path variants of a fork: the main branch's open section takes the larger share
    of the flow (``synthetic.sections``' outflow shares; at Walnut Grove the Sacramento, ``west``),
    the side branch the other (the Georgiana Slough, ``east``). A region whose
    ``branch_sections`` name fewer than two variants has no fork: ValueError naming the key."""
    bs = region_branch_sections(region)
    if len(bs) < 2:
        raise ValueError(f"region {region.region_id!r} has no fork: path selection needs two variants in "
                         f"branch_sections (have {sorted(bs)})")
    share = {s.name: s.outflow_share for s in region.synthetic.sections} if region.synthetic else {}
    order = sorted(bs, key=lambda v: (-share.get(bs[v], 0.0), v))
    return order[0], order[1]


def main_variant(region) -> str:
    """The variant of the main branch (:func:`fork_variants`), else the region's first variant."""
    try:
        return fork_variants(region)[0]
    except ValueError:
        return next(iter(region.path_variants))


def mission_assignment(east: int, west: int, region=None) -> dict:
    """The paper's split, numbered as tasks.mission does: fsn-01.. to the side branch (``east``
    at Walnut Grove), then the main branch (``west``); ``region``: whose fork (default Walnut
    Grove's variant names)."""
    side, main = ("east", "west") if region is None else fork_variants(region)[::-1]
    return parse_assignments({side: east, main: west})


# --- experiment 1: obstacle avoidance -------------------------------------------------------
def obstacle_start(setup: Setup, hours: float) -> tuple[datetime, tuple]:
    """(start, release) of the obstacle test: released mid-channel upstream of what the lanes
    lead past (:func:`release_point`), at the day's strongest flood there (flow upstream, against
    :func:`downstream_bearing`: the paper's Fig. 6, northward at Walnut Grove), or, on a river the
    tide never turns there, at its strongest downstream flow."""
    rel = release_point(setup.region, setup.grid)
    tz = setup.region.timezone
    down = downstream_bearing(setup.flow, rel, date=setup.date, tz=tz, region=setup.region)
    h = min(hours, 2.0)
    start, comp = strongest_flow(setup.flow, rel, hours=h, toward_deg=(down + 180.0) % 360.0, date=setup.date, tz=tz)
    if comp <= 0.0:      # no flood in the day: the river's own current
        start = pick_start(setup.flow, rel, hours=h, toward_deg=down, date=setup.date, tz=tz)
    return start, rel


DEFAULT_WIND_M_S = 3.0   # the experiments' moderate wind where the scenario names none


def true_wind(setup: Setup, wind_m_s: float | None) -> float:
    """The wind speed (m/s) the drifters meet: the argument, else the scenario's, else 3 m/s."""
    if wind_m_s is not None:
        return float(wind_m_s)
    return DEFAULT_WIND_M_S if setup.world.wind_m_s is None else float(setup.world.wind_m_s)


def obstacle(setup: Setup, log_dir, *, drifters: int = 10, hours: float = 2.0, wind_m_s: float | None = None,
             seed: int = 0, **thresholds) -> dict:
    """Paper §IV-A / Fig. 6: drifters released mid-channel (the lanes' common centre strip) at the
    strongest northward flood of the day, a steady cross-wind toward the east bank; controlled
    (the ``west`` policies) and passive drifters in the same wind, flow and seed."""
    start, rel = obstacle_start(setup, hours)
    assign = {f"fsn-{k:02d}": main_variant(setup.region) for k in range(1, drifters + 1)}
    base = RunSpec(assignment=assign, hours=hours, start=start, release=rel, wind_m_s=true_wind(setup, wind_m_s),
                   wind_from_deg=setup.world.wind_from_deg, seed=seed, **thresholds)
    ctl = run(setup, base, Path(log_dir) / "controlled")
    pas = run(setup, replace(base, passive=True), Path(log_dir) / "passive")
    return {"controlled": ctl, "passive": pas, "start": start, "release": rel,
            "world": setup.line_fields(base.wind_m_s, ctl["wind_from_deg"])}


def obstacle_line(r: dict) -> str:
    c, p = r["controlled"], r["passive"]
    return (f"experiment=obstacle grounded={c['grounded']}/{c['drifters']} motor_on={100 * c['motor_on']:.1f}% "
            f"cycles={c['cycles']} passive_fixes={100 * c['drift_fixes']:.0f}% switches_per_h={c['switches_per_h']:.1f} "
            f"passive_grounded={p['grounded']}/{p['drifters']} {r['world']}" + hil_field(c))


# --- experiment 2: path selection -----------------------------------------------------------
def path_start(setup: Setup, hours: float) -> tuple[datetime, tuple]:
    """(start, release) of path selection: released mid-channel upstream of the fork
    (:func:`release_point`) at the day's strongest flow downstream toward it
    (:func:`downstream_bearing`; the ebb, southward at Walnut Grove)."""
    rel = release_point(setup.region, setup.grid)
    tz = setup.region.timezone
    down = downstream_bearing(setup.flow, rel, date=setup.date, tz=tz, region=setup.region)
    return pick_start(setup.flow, rel, hours=min(hours, 1.0), toward_deg=down, date=setup.date, tz=tz), rel


def path_selection(setup: Setup, log_dir, *, east: int = 10, west: int = 20, hours: float = 1.5,
                   wind_m_s: float | None = None, wind_from_deg: float | None = PATH_WIND_FROM_DEG, seed: int = 0,
                   passive_too: bool = True, **over) -> dict:
    """Paper §IV-B / Fig. 7 in the simulator alone (no gateway): the mission's split released
    upstream of the fork at the day's strongest ebb, cross-wind toward the right bank; the same
    run with passive drifters. ``over``: RunSpec fields (gps_noise_m, thrust_m_s, truth,
    thresholds)."""
    start, rel = path_start(setup, hours)
    spec = RunSpec(assignment=mission_assignment(east, west, setup.region), hours=hours, start=start, release=rel,
                   wind_m_s=true_wind(setup, wind_m_s), wind_from_deg=path_wind_from(setup, wind_from_deg), seed=seed,
                   **over)
    out = {"controlled": run(setup, spec, Path(log_dir) / "controlled"), "start": start, "release": rel}
    out["world"] = setup.line_fields(spec.wind_m_s, out["controlled"]["wind_from_deg"])
    if passive_too:
        out["passive"] = run(setup, replace(spec, passive=True), Path(log_dir) / "passive")
        out["passive_calm"] = run(setup, replace(spec, passive=True, wind_m_s=0.0), Path(log_dir) / "passive-calm")
    return out


def hil_field(summary: dict) -> str:
    """`` hil=N`` when the controlled drifters were N real on-board processes, else ""."""
    return f" hil={summary['hil']}" if summary.get("hil") else ""


def path_wind_from(setup: Setup, wind_from_deg: float | None) -> float | None:
    """Path selection's wind direction: the scenario's, else the argument (default from the west)."""
    return setup.world.wind_from_deg if setup.world.wind_from_deg is not None else wind_from_deg


def path_line(r: dict) -> str:
    c = r["controlled"]
    s = (f"experiment=path-selection assigned={c['assigned']}/{c['drifters']} grounded={c['grounded']} "
         f"motor_on={100 * c['motor_on']:.1f}% passive_fixes={100 * r.get('passive_fixes', c['drift_fixes']):.0f}% "
         f"switches_per_h={c['switches_per_h']:.1f}")
    if "passive" in r:
        p = r["passive"]
        s += f" passive_main_branch={p['main_branch']}/{p['drifters']} passive_grounded={p['grounded']}"
    if "passive_calm" in r:
        p = r["passive_calm"]
        s += f" calm_passive_main_branch={p['main_branch']}/{p['drifters']} calm_passive_grounded={p['grounded']}"
    return s + (f" {r['world']}" if r.get("world") else "") + hil_field(c)


def path_selection_e2e(setup: Setup, work, *, east: int = 10, west: int = 20, hours: float = 1.5,
                       wind_m_s: float | None = None, wind_from_deg: float | None = PATH_WIND_FROM_DEG, seed: int = 0,
                       upload_every_s: float = 600.0,
                       passive_too: bool = True) -> dict:
    """Path selection through the whole system (module docstring): deploy with the mission's
    assignment via a real gateway, agents install the signed files, the simulator runs the
    controller on what the agents installed, the agents upload the logs, collect and
    assimilate_day run on them. Returns path_selection's dict plus ``collect`` and
    ``assimilation`` (the pipeline's report) and ``passive_fixes`` (the fraction of the
    collected fixes that gave a passive velocity)."""
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    wind_m_s, wind_from_deg = true_wind(setup, wind_m_s), path_wind_from(setup, wind_from_deg)
    start, rel = path_start(setup, hours)
    assignment = mission_assignment(east, west, setup.region)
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
        wind_from = cross_wind_from(setup.flow, rel, start) if wind_from_deg is None else wind_from_deg
        source = (drift_policy_paths(setup, forecast_push(setup, wind_m_s, wind_from)) if needs_drift_time(setup)
                  else setup.policy_paths)
        paths = [p for v in sorted(set(assignment.values())) for p in source[v]]
        dep = deploy(paths, date=setup.date, out_dir=work / "deploy", target=target, signing_key=sk,
                     mission="path-selection", assignment=assignment, published=holder["now"])
        hil_dir = work / "hil"   # with --hil the on-board processes write their logs there; the agents upload them
        agents = {d: Agent(AgentConfig(gateway=server.url, drifter=d, token=tokens[d], state_dir=work / "agents" / d,
                                       trusted_keys=[pub], region_id=setup.region.region_id, durable=False,
                                       log_dir=(hil_dir / d / "log") if setup.hil_rate else None),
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
        cfg = SimConfig(start=start, hours=hours, drifters=len(ids), release=rel, release_radius_m=20.0,
                        wind_speed_m_s=wind_m_s, wind_from_deg=wind_from, seed=seed, controller=setup.controller,
                        **setup.world.sim_fields())
        if setup.hil_rate:
            sim = HilSimulation(setup.truth_flow, policies, cfg, trusted_keys=[load_public_key(keydir / "signing.pub")],
                                state_dir=hil_dir,
                                region_id=setup.region.region_id, ids=ids, rate=setup.hil_rate).__enter__()
        else:
            sim = Simulation(setup.truth_flow, policies, cfg, trusted_keys=[pub], ids=ids,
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
    if setup.hil_rate:
        bad = {i: e for i, e in sim.exit.items() if e[0] != 0}
        if bad:
            raise RuntimeError(f"on-board process(es) failed: {bad}")
        summ["hil"] = len(sim.hil)
    ctl = {**summ, "drift_fixes": drift_fraction(tracks), "branches": br, "tracks": tracks, "wind_from_deg": wind_from,
           "assigned": sum(1 for d, v in assignment.items() if br.get(d) == v),
           "main_branch": sum(1 for v in br.values() if v == main_variant(setup.region))}
    an = assimilate_day(region_path=setup.region_path, date=setup.date, catalog_root=cat_root,
                        out_dir=work / "assimilated", forecast_path=setup.forecast_path, known_drifters=ids)
    out = {"controlled": ctl, "start": start, "release": rel, "deploy": {"version": dep["version"],
           "files": len(dep["files"])}, "collect": col.line() if hasattr(col, "line") else str(col),
           "assimilation": an, "passive_fixes": an["velocities"] / max(1, an["fixes_of_day"]),
           "world": setup.line_fields(wind_m_s, wind_from)}
    if passive_too:
        spec = RunSpec(assignment=assignment, hours=hours, start=start, release=rel, wind_m_s=wind_m_s,
                       wind_from_deg=wind_from, seed=seed, passive=True)
        out["passive"] = run(setup, spec, work / "passive")
        out["passive_calm"] = run(setup, replace(spec, wind_m_s=0.0), work / "passive-calm")
    return out


def _variant_of(data: bytes) -> str:
    return str(read_header(data)["path_variant"])


# --- experiment 3: robustness sweep ---------------------------------------------------------
def truth_flow(setup: Setup, error: float, side_share: float | None = None):
    """A truth that differs from the forecast by a forecast error ``error`` (dimensionless, 0.2 =
    20 %): the twin's friction-dominated truth (:class:`tasks.simulate.twin.TruthSpec`: shoaling
    bed, Manning's law — shear the forecast's potential flow lacks) carrying ``1 + error`` times
    the forecast's discharge and, if given, ``side_share`` of the flow down the side branch of
    the fork (:func:`fork_variants`; the Georgiana Slough at Walnut Grove), as a Flow (m/s)."""
    if not error >= 0:
        raise ValueError(f"forecast_error must be >= 0, got {error}")
    if side_share is None:
        shares = ()
    else:
        bs = region_branch_sections(setup.region)
        main, side = fork_variants(setup.region)
        shares = ((bs[main], 1.0 - side_share), (bs[side], side_share))
    spec = TruthSpec(shares=shares, discharge_scale=1.0 + float(error), river_factor=(1.0,))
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
    switches_per_h: float = float("nan")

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
    thresholds = thresholds or {"paper": {}}
    base_res = SWEEP["resolution_m"][0]
    key = Ed25519PrivateKey.generate()
    signed: dict = {}

    def files_for(res, th, wind):
        push = forecast_push(setups[res], wind, PATH_WIND_FROM_DEG) if needs_drift_time(setups[res]) else None
        k = (res, tuple(sorted(th.items())), push)
        if k not in signed:
            signed[k] = signed_files(setups[res], key, **th, push=push)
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
            if value not in truths:  # friction truth, discharge x (1 + error), side share off by 0.3 x the error
                truths[value] = truth_flow(setups[base_res], value, side_share=0.25 + 0.3 * value)
            over["truth"] = truths[value]
        elif factor != "baseline":
            over[factor] = value
        s = setups[res]
        start, rel = path_start(s, hours)
        for lab, rule in thresholds.items():
            wind = over.get("wind_m_s", SWEEP["wind_m_s"][0])
            th = rule_thresholds(rule, push_m_s=shore_push(s.world, wind, PATH_WIND_FROM_DEG))
            spec = RunSpec(assignment=mission_assignment(east, west, s.region), hours=hours, start=start, release=rel,
                           wind_from_deg=PATH_WIND_FROM_DEG, seed=seed, **over, **th)
            r = run(s, spec, Path(work) / f"{factor}-{value:g}-{lab}", files=files_for(res, th, wind), key=key)
            flow = spec.truth or s.truth_flow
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
                                  in_c["efficiency"], in_c_rel["fraction"], r["switches_per_h"]))
    return out


def policy_corridor(setup: Setup, variant: str, flow, geometry: ChannelGeometry):
    """:func:`mask_corridor` of the path's water C (SPEC §6, :func:`hardware.regions.path_water`
    of the variant's T_shore and avoid set, the same in every tide phase) on ``flow``'s grid."""
    ds = read_policy(setup.policy_paths[variant][0])
    c = path_water(ds["t_shore"].values.astype(bool), ds["avoid"].values.astype(bool))
    return mask_corridor(flow, geometry, c, Grid.from_attrs(ds.attrs))


def shore_push(world: scenario.World, wind_m_s: float, wind_from_deg: float) -> float:
    """The wind push (m/s) the shore side plans with when the drifters meet ``wind_m_s`` from
    ``wind_from_deg``: leeway x the *forecast* wind of ``world`` (SPEC §9: a threshold rule never
    reads the true wind)."""
    return world.leeway * world.forecast_wind(wind_m_s, wind_from_deg)[0]


def sweep_line(pts: list[SweepPoint], label: str = "paper", world: str = "") -> str:
    p = [q for q in pts if q.thresholds == label]
    ok = sum(q.assigned for q in p)
    n = sum(q.drifters for q in p)
    return (f"experiment=sweep points={len(p)} success={ok}/{n} grounded={sum(q.grounded for q in p)} "
            f"motor_on={100 * np.mean([q.motor_on for q in p]):.1f}% worst_success={100 * min(q.success for q in p):.0f}% "
            f"passive_fixes={100 * np.mean([q.drift_fixes for q in p]):.0f}% "
            f"switches_per_h={np.mean([q.switches_per_h for q in p]):.1f}" + (f" {world}" if world else ""))


