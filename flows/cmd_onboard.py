"""CLI of the on-board side (issue 14): ``driftnav keys new``, ``driftnav policy pack|verify`` and
``driftnav simulate``. Thin wrappers: the work is in ``hardware.policy_file`` and ``tasks.simulate.sim``."""

from __future__ import annotations

import json
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Optional

import typer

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
    from hardware.policy_file import generate_keypair, key_id, load_public_key

    try:
        priv, pub = generate_keypair(directory)
    except FileExistsError as exc:
        _fail(str(exc))
    typer.echo(f"wrote {priv} (0600) and {pub}; key id {key_id(load_public_key(pub))}")


@policy_app.command("pack")
def policy_pack(
    policy: Path = typer.Argument(..., help="Policy netCDF (from driftnav daily)."),
    out: Path = typer.Option(..., "-o", "--out", help="Policy file to write."),
    key: Path = typer.Option(..., "--key", help="Ed25519 signing key (PEM, from driftnav keys new)."),
    version: Optional[int] = typer.Option(None, "--version", help="Policy version (default: YYYYMMDDHHMM of now, UTC)."),
    expires: Optional[str] = typer.Option(None, "--expires", help="Expiry, ISO 8601 UTC (default: 1 day after the policy's last window, or after now if later)."),
):
    """Sign and pack a policy netCDF into the file a drifter loads."""
    from hardware.policy_file import encode, load_signing_key, read_header
    from tasks.atomic import atomic_output
    from tasks.solve.policy import read_policy

    try:
        ds = read_policy(policy)
        sk = load_signing_key(key)
    except (OSError, ValueError) as exc:
        _fail(str(exc))
    now = datetime.now(timezone.utc).replace(microsecond=0)
    ver = version if version is not None else int(now.strftime("%Y%m%d%H%M"))
    if expires is None:
        from hardware.policy_file import _windows

        last = max(datetime.fromisoformat(b.replace("Z", "+00:00")) for _, b in _windows(ds.attrs))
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
    from hardware.policy_file import PolicyRejected, decode, load_public_key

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
def _policy_files(run_dir: Path, region_id: str, variant: str, resolution: float) -> list[Path]:
    """The day's policy netCDFs of one variant at one resolution: one per tide phase (the newest
    file where a phase was solved more than once, e.g. with other thresholds)."""
    from tasks.solve.policy import read_policy

    best: dict[str, Path] = {}
    for p in sorted((run_dir / "policies").glob(f"policy_{region_id}_{variant}_*.nc"), key=lambda q: q.stat().st_mtime):
        try:
            ds = read_policy(p)
        except ValueError:
            continue
        if abs(float(ds.attrs["grid_dx"]) - resolution) > 1e-9 or ds.attrs.get("path_variant") != variant:
            continue
        best[str(ds.attrs["tide_phase"])] = p
    return [best[k] for k in sorted(best)]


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
    out: Path = typer.Option(..., "--out", help="Output folder: logs/<drifter>/*.jsonl, tracks.parquet, summary.json."),
    start: Optional[str] = typer.Option(None, "--start", help="Start, ISO 8601 UTC or HH:MM (UTC on --date); default the day's first policy window."),
    resolution: Optional[float] = typer.Option(None, "--resolution", help="Policy grid (m) to use or build (default: the region's)."),
    phases: Optional[int] = typer.Option(None, "--phases", help="Tide phases when the policies must be built (default: the region's)."),
    truth: Optional[Path] = typer.Option(None, "--truth", help="Truth flow file (default: the day's forecast)."),
    workspace: Optional[str] = typer.Option(None, "--workspace", help="Workspace with the day's policies (default $DRIFTNAV_HOME or ./driftnav-data)."),
):
    """Simulate drifters running the real controller on the day's signed policies; print
    ``drifters=N grounded=G motor_on=F% fixes=K failsafe=S``."""
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    from flows.workspace import Workspace
    from hardware.policy_file import encode
    from tasks.simulate.sim import SimConfig, default_release, drifter_ids, load_flow, simulate, summary_line
    from tasks.grid import Grid
    from tasks.ingest.region import RegionConfig, default_region_path
    from tasks.solve.policy import read_policy

    region_path = region or str(default_region_path())
    try:
        cfg = RegionConfig.load(region_path)
    except (OSError, ValueError) as exc:
        _fail(f"{exc} (--region)")
    if variant and mission:
        _fail("give --variant or --mission, not both")
    if mission:
        from tasks.mission import load_mission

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
    run_dir = ws.run_dir(cfg.region_id, date)
    needed = sorted(set(assignment.values()))
    found = {v: _policy_files(run_dir, cfg.region_id, v, res) for v in needed}
    missing = [v for v, fs in found.items() if not fs]
    if missing:
        from flows.daily import run_daily

        typer.echo(f"building the {date} policies of {missing} at {res:g} m with the daily flow ...", err=True)
        run_daily(region=region_path, date=date, n_phases=phases, resolution=res, variants=missing, out=str(ws.root))
        found.update({v: _policy_files(run_dir, cfg.region_id, v, res) for v in missing})
        if any(not found[v] for v in missing):
            _fail(f"the daily flow left no policies of {missing} in {run_dir / 'policies'}")
    datasets = {v: [read_policy(p) for p in fs] for v, fs in found.items()}
    first = datasets[needed[0]][0]
    grid = Grid.from_attrs(first.attrs)
    windows = sorted(datetime.fromisoformat(ds.attrs["valid_from"]) for dss in datasets.values() for ds in dss)
    if start is None:
        t0 = windows[0]
    elif len(start) <= 5 and ":" in start:
        t0 = _utc_arg(f"{date}T{start}+00:00", "--start")
    else:
        t0 = _utc_arg(start, "--start")
    if release:
        rx, ry, rr = _parse_release(release)
    else:
        (rx, ry), rr = default_release(cfg, grid), None
    ws_speed, w_from = _parse_wind(wind) if wind else (0.0, 0.0)
    # sign with a throw-away key: the drifters verify exactly what a deployment would give them
    key = Ed25519PrivateKey.generate()
    created = t0 - timedelta(hours=1)
    expires = t0 + timedelta(hours=hours, days=1)
    files = {v: [encode(ds, signing_key=key, policy_version=1, expires=expires, created=created) for ds in dss]
             for v, dss in datasets.items()}
    if truth is None:
        from tasks.ingest.stage import obtain_forecast

        truth = Path(obtain_forecast(region_path, date, None, str(ws.cache_dir))["path"])
    try:
        flow = load_flow(truth, region=cfg)
        conf = SimConfig(start=t0, hours=hours, drifters=len(assignment), release=(rx, ry),
                         release_radius_m=20.0 if rr is None else rr, wind_speed_m_s=ws_speed,
                         wind_from_deg=w_from, passive=passive, seed=seed)
        out.mkdir(parents=True, exist_ok=True)
        ids = list(assignment)
        result = simulate(flow, {i: files[assignment[i]] for i in ids}, conf, trusted_keys=[key],
                          log_dir=out / "logs", ids=ids, region_id=cfg.region_id)
    except ValueError as exc:
        _fail(str(exc))
    from tasks.atomic import atomic_output

    with atomic_output(out / "tracks.parquet") as tmp:
        result.tracks.to_parquet(tmp, index=False)
    s = {**result.summary, "start": t0.isoformat(), "release": [rx, ry], "wind": [ws_speed, w_from],
         "passive": passive, "seed": seed, "variants": dict(sorted({v: sum(1 for a in assignment.values() if a == v)
                                                                     for v in needed}.items())),
         "policies": {v: [str(p) for p in fs] for v, fs in found.items()}, "truth": str(truth)}
    with atomic_output(out / "summary.json") as tmp:
        Path(tmp).write_text(json.dumps(s, indent=1, sort_keys=True, default=str))
    typer.echo(summary_line(result.summary))


def register(app: typer.Typer) -> None:
    app.add_typer(keys_app, name="keys")
    app.add_typer(policy_app, name="policy")
    app.command("simulate")(simulate_cmd)
