"""CLI of the on-board side: ``driftnav keys new``, ``driftnav policy pack|verify`` and
``driftnav simulate``. Thin: they parse and call ``hardware.policy_file`` and ``tasks.simulate.scenario``."""

from __future__ import annotations

from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Optional

import typer

from flows.workspace import Workspace
from hardware.policy_attrs import read_attrs
from hardware.policy_file import (PolicyRejected, decode, encode, generate_keypair, key_id, load_public_key,
                                  load_signing_key, read_header)
from catalog.atomic import atomic_output
from tasks.ingest.region import RegionConfig, default_region_path
from tasks.mission import load_mission
from tasks.simulate.sim import drifter_ids, summary_line

# The CLI imports every command module when it starts; what loads Prefect, xarray or the numba
# kernels (seconds each) is imported inside the command that needs it.

keys_app = typer.Typer(help="Ed25519 signing keys for policy files.", no_args_is_help=True)
policy_app = typer.Typer(help="Signed policy files: what a drifter loads.", no_args_is_help=True)


def _fail(msg: str) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(1)


def _utc_arg(s: str, flag: str) -> datetime:
    try:
        t = datetime.fromisoformat(s.replace("Z", "+00:00"))
    except ValueError:
        _fail(f"{flag} {s!r} is not an ISO 8601 time (e.g. 2026-06-04T12:00Z)")
    if t.tzinfo is None:
        t = t.replace(tzinfo=timezone.utc)
    return t.astimezone(timezone.utc)


@keys_app.command("new")
def keys_new(directory: Path = typer.Argument(..., help="Folder for signing.key (0600) and signing.pub.")):
    """Write a new Ed25519 key pair: DIR/signing.key (mode 0600) and DIR/signing.pub."""
    try:
        priv, pub = generate_keypair(directory)
    except FileExistsError as exc:
        _fail(str(exc))
    typer.echo(f"wrote {priv} (0600) and {pub}; key id {key_id(load_public_key(pub))}")


@policy_app.command("pack")
def policy_pack(
    policy: Path = typer.Argument(..., help="Policy netCDF (from driftnav daily)."),
    out: Path = typer.Option(..., "-o", "--output", "--out", help="Policy file to write (--out: its old name)."),
    key: Path = typer.Option(..., "--key", help="Ed25519 signing key (PEM, from driftnav keys new)."),
    version: Optional[int] = typer.Option(None, "--version", help="Policy version (default: YYYYMMDDHHMM of now, UTC)."),
    expires: Optional[str] = typer.Option(None, "--expires", help="Expiry, ISO 8601 UTC (default: 1 day after the policy's last window, or after now if later)."),
):
    """Sign and pack a policy netCDF into the file a drifter loads."""
    from tasks.solve.policy import read_policy  # heavy: xarray + the solver's kernels

    try:
        ds = read_policy(policy)
        sk = load_signing_key(key)
    except (OSError, ValueError) as exc:
        _fail(str(exc))
    now = datetime.now(timezone.utc).replace(microsecond=0)
    ver = version if version is not None else int(now.strftime("%Y%m%d%H%M"))
    if expires is None:
        last = read_attrs(ds.attrs).windows[-1][1]
        exp = max(last, now) + timedelta(days=1)
    else:
        exp = _utc_arg(expires, "--expires")
    try:
        data = encode(ds, signing_key=sk, policy_version=ver, expires=exp, created=now)
    except ValueError as exc:
        _fail(f"{exc} (check --version / --expires)")
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(out) as tmp:
        Path(tmp).write_bytes(data)
    h = read_header(data)
    typer.echo(f"packed {out} bytes={len(data)} policy={h['policy_id'][:16]} version={ver} "
               f"expires={h['expires']}")


@policy_app.command("verify")
def policy_verify(
    file: Path = typer.Argument(..., help="Policy file."),
    pubkey: Path = typer.Option(..., "--pubkey", help="Trusted Ed25519 public key (signing.pub)."),
    region: Optional[str] = typer.Option(None, "--region", help="Region id the drifter is in."),
):
    """Verify a policy file as a drifter would: exit 0 with a one-line summary, or 1 and the reason."""
    try:
        pub = load_public_key(pubkey)
        data = file.read_bytes()
    except (OSError, ValueError) as exc:
        _fail(str(exc))
    try:
        p = decode(data, trusted_keys=[pub], region_id=region)
    except PolicyRejected as exc:
        typer.echo(f"rejected {file}: {exc.reason}: {exc.detail}")
        raise typer.Exit(1)
    win = ",".join(f"{a:%Y-%m-%dT%H:%MZ}/{b:%H:%MZ}" for a, b in p.windows)
    typer.echo(f"ok {file} region={p.region_id} variant={p.path_variant} phase={p.tide_phase} windows={win} "
               f"grid={p.grid.ny}x{p.grid.nx}@{p.grid.dx:g}m {p.crs} version={p.policy_version} "
               f"expires={p.expires:%Y-%m-%dT%H:%M:%SZ} policy={p.policy_id[:16]} key={p.key_id}")


# --- simulate ----------------------------------------------------------------------------------
def _parse_release(spec: str) -> tuple[float, float, float | None]:
    try:
        xy, _, r = spec.partition(":")
        x, y = (float(v) for v in xy.split(","))
        return x, y, float(r) if r else None
    except ValueError:
        _fail(f"--release {spec!r} must be X,Y or X,Y:R (metres in the region's CRS)")


def _parse_wind(spec: str) -> tuple[float, float]:
    try:
        s, _, d = spec.partition("@")
        return float(s), float(d or 0.0)
    except ValueError:
        _fail(f"--wind {spec!r} must be SPEED@FROM_DEG (m/s @ compass degrees the wind comes from)")


def simulate_cmd(
    date: str = typer.Option(..., "--date", help="Operational day YYYY-MM-DD (the region's local day)."),
    drifters: Optional[int] = typer.Option(None, "--drifters", help="Number of drifters (default 10, or the mission's)."),
    hours: float = typer.Option(2.0, "--hours", help="Simulated hours."),
    region: Optional[str] = typer.Option(None, "--region", help="Region config YAML (default: the embedded Walnut Grove)."),
    release: Optional[str] = typer.Option(None, "--release", help="X,Y[:R]: release point (m, region CRS) and radius (m, default 20). Default: mid-channel upstream of the lanes."),
    variant: Optional[str] = typer.Option(None, "--variant", help="Path variant every drifter takes (default: the region's first)."),
    mission: Optional[str] = typer.Option(None, "--mission", help="Mission (name or YAML): its drifters and their variants."),
    wind: Optional[str] = typer.Option(None, "--wind", help="SPEED@FROM_DEG, m/s and the compass direction it blows from."),
    passive: bool = typer.Option(False, "--passive", help="Motors off: the drifters only drift (the controller still logs)."),
    seed: int = typer.Option(0, "--seed", help="Random seed (release, disturbance, GPS)."),
    out: Path = typer.Option(..., "-o", "--output", "--out", help="Output folder: logs/<drifter>/*.jsonl, tracks.parquet, summary.json (--out: its old name, kept)."),
    start: Optional[str] = typer.Option(None, "--start", help="Start, ISO 8601 UTC or HH:MM (UTC on --date); default the day's first policy window."),
    resolution: Optional[float] = typer.Option(None, "--resolution", help="Policy grid (m) to use or build (default: the region's)."),
    phases: Optional[int] = typer.Option(None, "--phases", help="Tide phases when the policies must be built (default: the region's)."),
    truth: Optional[Path] = typer.Option(None, "--truth", help="Truth flow file, read with the region's forecast keys (default: the scenario's truth, else the forecast the policies were built from, from their lineage)."),
    scenario: Optional[Path] = typer.Option(None, "--scenario", help="World the drifters meet (YAML: truth, wind, GPS, thrust lag, compass error, inertia; docs/interfaces.md)."),
    thrust: Optional[float] = typer.Option(None, "--thrust", help="The drifters' real propulsion, m/s (default: the policies' a_center)."),
    workspace: Optional[str] = typer.Option(None, "--workspace", help="Workspace with the day's policies (default $DRIFTNAV_HOME or ./driftnav-data)."),
    hil: bool = typer.Option(False, "--hil", help="Hardware in the loop: each drifter is a real driftnav onboard process on GPS and motor pseudo-terminals (state and logs in OUT/hil/)."),
    hil_rate: float = typer.Option(10.0, "--hil-rate", help="With --hil: simulated seconds per real second (the processes' clocks run this much faster)."),
):
    """Simulate drifters running the real controller on the day's signed policies; print
    ``drifters=N grounded=G motor_on=F% fixes=K failsafe=S`` (plus ``hil=N`` with --hil)."""
    from flows.daily import run_daily  # heavy: Prefect
    from tasks.ingest.stage import obtain_forecast  # heavy: xarray, the forecast adapters
    from tasks.simulate.scenario import World, day_policy_files, hydro_truth, run_day

    region_path = region or str(default_region_path())
    try:
        cfg = RegionConfig.load(region_path)
    except (OSError, ValueError) as exc:
        _fail(f"{exc} (--region)")
    try:
        world = World.load(scenario) if scenario else World(truth="forecast")  # no scenario: the lineage forecast
    except ValueError as exc:
        _fail(str(exc))
    if variant and mission:
        _fail("give --variant or --mission, not both")
    if mission:
        try:
            m = load_mission(mission)
        except (OSError, ValueError) as exc:
            _fail(f"{exc} (--mission)")
        assignment = dict(m.assignment)
        if drifters is not None and drifters != len(assignment):
            _fail(f"--drifters {drifters} differs from mission {m.name!r}'s {len(assignment)} drifters")
    else:
        v = variant or next(iter(cfg.path_variants))
        if v not in cfg.path_variants:
            _fail(f"unknown --variant {v!r}; the region has {list(cfg.path_variants)}")
        n = 10 if drifters is None else drifters
        if n < 1:
            _fail("--drifters must be >= 1")
        assignment = {i: v for i in drifter_ids(n)}
    unknown = sorted(set(assignment.values()) - set(cfg.path_variants))
    if unknown:
        _fail(f"mission variant(s) {unknown} not in the region's {list(cfg.path_variants)}")
    res = float(resolution or cfg.resolution_m)
    ws = Workspace.at(workspace)
    policy_dir = ws.run_dir(cfg.region_id, date) / "policies"
    needed = sorted(set(assignment.values()))
    found = {v: day_policy_files(policy_dir, cfg.region_id, v, res) for v in needed}
    missing = [v for v, fs in found.items() if not fs]
    if missing:
        typer.echo(f"building the {date} policies of {missing} at {res:g} m with the daily flow ...", err=True)
        run_daily(region=region_path, date=date, n_phases=phases, resolution=res, variants=missing, out=str(ws.root))
        found.update({v: day_policy_files(policy_dir, cfg.region_id, v, res) for v in missing})
        if any(not found[v] for v in missing):
            _fail(f"the daily flow left no policies of {missing} in {policy_dir}")
    if start is None:
        t0 = None
    elif len(start) <= 5 and ":" in start:
        t0 = _utc_arg(f"{date}T{start}+00:00", "--start")
    else:
        t0 = _utc_arg(start, "--start")
    point, radius = (None, None)
    if release:
        rx, ry, radius = _parse_release(release)
        point = (rx, ry)
    ws_speed, w_from = _parse_wind(wind) if wind else (world.wind_m_s or 0.0, world.wind_from_deg or 0.0)
    if thrust is not None and not thrust > 0:
        _fail(f"--thrust must be a positive speed in m/s, got {thrust:g}")
    if truth is None and world.truth == "hydro":
        try:
            truth = hydro_truth(world, cfg, date, out_dir=ws.root)
        except ValueError as exc:
            _fail(f"{exc} (--scenario)")
    elif truth is None and world.truth != "forecast":
        truth = Path(world.truth)
        if not truth.exists():
            _fail(f"the scenario's truth {world.truth!r} is neither 'forecast', 'hydro' nor an existing file (--scenario)")
    if hil and passive:
        _fail("--hil drives the motors through the on-board program; leave out --passive")
    if hil and not hil_rate > 0:
        _fail(f"--hil-rate must be > 0, got {hil_rate}")
    if truth is None:
        from tasks.simulate.scenario import lineage_truth

        truth = lineage_truth([p for fs in found.values() for p in fs], ws.cache_dir)
        if truth is None:
            typer.echo("the policies' forecast is not in the cache: the day's forecast is the truth", err=True)
            truth = Path(obtain_forecast(region_path, date, None, str(ws.cache_dir))["path"])
    try:
        summary = run_day(cfg, found, assignment, truth, out, hours=hours, start=t0, point=point, radius_m=radius,
                          wind_m_s=ws_speed, wind_from_deg=w_from, passive=passive, seed=seed, world=world,
                          thrust_m_s=thrust, hil_rate=hil_rate if hil else None)
    except (ValueError, RuntimeError) as exc:
        _fail(str(exc))
    typer.echo(summary_line(summary) + (f" hil={summary['hil']}" if hil else ""))


def register(app: typer.Typer) -> None:
    app.add_typer(keys_app, name="keys")
    app.add_typer(policy_app, name="policy")
    app.command("simulate")(simulate_cmd)
