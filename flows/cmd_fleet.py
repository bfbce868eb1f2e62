"""CLI of the fleet link: ``driftnav gateway``, ``driftnav fleet add|revoke``, ``driftnav agent``,
``driftnav deploy``, ``driftnav collect``. Thin: every command calls plain functions
in ``hardware/`` and ``tasks/``."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from flows.settings import Settings

# The CLI imports every command module when it starts (a drifter's install has none of the
# shore's libraries, and `driftnav --help` should not wait for them): what a command needs from
# the stages, Prefect or the gateway is imported inside the command that runs.


def _db(db: Optional[str]) -> str:
    db = db or Settings.from_env().gateway_db
    if not db:
        typer.echo("error: no gateway database: pass --db URL (a SQLite path or postgresql://...) "
                   "or set DRIFTNAV_GATEWAY_DB", err=True)
        raise typer.Exit(2)
    return db


def _fail(msg: str, code: int = 1):
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code)


def register(app: typer.Typer) -> None:
    fleet = typer.Typer(help="The fleet on the gateway: tokens (add, revoke) and the drifters' status (ls).",
                        no_args_is_help=True)
    app.add_typer(fleet, name="fleet")

    @app.command()
    def gateway(
        db: Optional[str] = typer.Option(None, help="Database: SQLite path/URL or postgresql://... ($DRIFTNAV_GATEWAY_DB)."),
        host: str = typer.Option("127.0.0.1", help="Address to listen on."),
        port: int = typer.Option(8080, help="Port to listen on."),
        rate: float = typer.Option(20.0, help="Requests per second per drifter (average)."),
        burst: int = typer.Option(60, help="Burst of requests per drifter."),
        anon_rate: float = typer.Option(1.0, help="Requests per second per client address without a valid token "
                                                  "(over it: 429, no audit row)."),
        anon_burst: int = typer.Option(30, help="Burst of requests without a valid token per client address."),
        audit_days: float = typer.Option(30.0, help="Days a refused request stays in the audit (GET /v1/audit)."),
        openapi: Optional[Path] = typer.Option(None, help="Write the OpenAPI document to this file and exit."),
        tls_cert: Optional[Path] = typer.Option(None, help="TLS certificate chain (PEM): serve https (with --tls-key)."),
        tls_key: Optional[Path] = typer.Option(None, help="TLS private key (PEM) of --tls-cert."),
        forwarded_allow_ips: Optional[str] = typer.Option(
            None, help="Behind a TLS-terminating reverse proxy: its address(es), comma-separated, whose "
                       "X-Forwarded-For names the client (docs/fleet.md)."),
    ) -> None:
        """Run the shore gateway: policies to the drifters, their logs back. Serve https with
        --tls-cert/--tls-key, or plain http on 127.0.0.1 behind a reverse proxy that does TLS."""
        from hardware.gateway.app import Limits, create_app, openapi_document

        limits = Limits(rate=rate, burst=burst, anon_rate=anon_rate, anon_burst=anon_burst, audit_days=audit_days)
        if openapi is not None:
            from catalog.atomic import atomic_output

            with atomic_output(openapi) as tmp:
                Path(tmp).write_text(openapi_document(create_app("sqlite:///:memory:", limits=limits)))
            typer.echo(f"wrote {openapi}")
            return
        from hardware.gateway.server import run, tls_options

        try:
            tls_options(tls_cert, tls_key)
        except ValueError as exc:
            _fail(str(exc), 2)
        run(_db(db), host=host, port=port, limits=limits, tls_cert=tls_cert, tls_key=tls_key,
            forwarded_allow_ips=forwarded_allow_ips)

    @fleet.command("add")
    def fleet_add(
        name: str = typer.Argument(..., help="Drifter id (e.g. fsn-07), or the operator's name with --operator."),
        db: Optional[str] = typer.Option(None, help="Gateway database ($DRIFTNAV_GATEWAY_DB)."),
        operator: bool = typer.Option(False, "--operator", help="An operator token (deploy, collect) instead."),
        rotate: bool = typer.Option(False, "--rotate", help="Replace an existing token (the old one stops working)."),
    ) -> None:
        """Create a token; it is printed once and only its hash is stored."""
        from hardware.gateway.admin import IdentityError, add_identity

        try:
            token = add_identity(_db(db), name, role="operator" if operator else "drifter", rotate=rotate)
        except IdentityError as exc:
            _fail(str(exc), 2)    # bad input: an existing name without --rotate
        typer.echo(token)

    @fleet.command("revoke")
    def fleet_revoke(
        name: str = typer.Argument(..., help="Drifter or operator to revoke."),
        db: Optional[str] = typer.Option(None, help="Gateway database ($DRIFTNAV_GATEWAY_DB)."),
    ) -> None:
        """Revoke a token: every request with it is refused (401) from now on."""
        from hardware.gateway.admin import IdentityError, revoke_identity

        try:
            changed = revoke_identity(_db(db), name)
        except IdentityError as exc:
            _fail(str(exc), 2)    # bad input: no such drifter or operator
        typer.echo(f"revoked {name}" if changed else f"{name} was already revoked")

    @fleet.command("ls")
    def fleet_ls(
        gateway: Optional[str] = typer.Option(None, help="Gateway URL ($DRIFTNAV_GATEWAY_URL)."),
        token_file: Optional[Path] = typer.Option(None, help="Operator token file ($DRIFTNAV_GATEWAY_TOKEN_FILE)."),
        ca: Optional[Path] = typer.Option(None, help="CA certificate (PEM) of the gateway's TLS certificate."),
        format: str = typer.Option("table", "--format", help="table (one line per drifter) or json (the API's rows)."),
    ) -> None:
        """Every drifter as the gateway last heard of it: last contact, position, mode, battery,
        installed set, refused policies, lines quarantined on board."""
        import httpx

        from hardware.gateway.client import GatewayBusy, GatewayClient, GatewayError
        from tasks.deploy.target import DeployConfigError

        if format not in ("table", "json"):
            _fail(f"--format {format}: use table or json", 2)
        try:
            target = Settings.from_env().gateway(gateway, str(token_file) if token_file else None)
        except DeployConfigError as exc:
            _fail(str(exc), 2)
        if target is None:
            _fail("no gateway: pass --gateway URL or set DRIFTNAV_GATEWAY_URL", 2)
        try:
            with GatewayClient(target.url, target.token, verify=str(ca) if ca else True) as c:
                rows = c.fleet()
        except httpx.TransportError as exc:
            _fail(f"gateway {target.url} not reachable ({exc}); check --gateway / DRIFTNAV_GATEWAY_URL")
        except (GatewayError, GatewayBusy) as exc:
            _fail(str(exc))
        if format == "json":
            import json

            typer.echo(json.dumps([r.model_dump(mode="json") for r in rows], indent=1))
            return
        typer.echo(fleet_table(rows))

    @app.command()
    def agent(
        gateway: str = typer.Option(..., help="Gateway URL, e.g. https://gw.example:8443 (http:// only to loopback)."),
        drifter: str = typer.Option(..., help="This drifter's id."),
        token_file: Path = typer.Option(..., help="File with this drifter's token (driftnav fleet add)."),
        state: Path = typer.Option(..., help="State directory (slots, outbox, logs)."),
        pubkey: Optional[List[Path]] = typer.Option(None, help="Trusted policy signing key(s) (default STATE/trusted/*.pub)."),
        region: Optional[str] = typer.Option(None, help="Region id this drifter is enrolled for: required on the "
                                                        "first run, kept in STATE/enrolment.json, then optional."),
        crs: Optional[str] = typer.Option(None, help="CRS (EPSG:n) of the enrolment (first run; default any)."),
        log_dir: Optional[Path] = typer.Option(None, help="The controller's fix logs (default STATE/log)."),
        poll: float = typer.Option(60.0, help="Seconds between polls when the link is up."),
        once: bool = typer.Option(False, "--once", help="One poll + upload, then exit (1 if the link failed)."),
        ca: Optional[Path] = typer.Option(None, help="CA certificate (PEM) the gateway's TLS certificate must chain "
                                                     "to (default: the system's CAs)."),
        insecure_http: bool = typer.Option(False, "--insecure-http",
                                           help="Allow http:// to a non-loopback gateway (test benches only)."),
        root: Optional[Path] = typer.Option(None, help="The fleet's TUF root (1.root.json of deploy's repository): "
                                                       "required on the first run, kept in STATE/trusted/root.json, "
                                                       "then optional."),
    ) -> None:
        """Run the drifter agent: poll, verify and install policies; upload the fix log."""
        from hardware.agent import Agent, GatewayError, load_config

        try:
            cfg = load_config(gateway, drifter, token_file, state, pubkeys=pubkey or (), region_id=region, crs=crs,
                              log_dir=log_dir, poll_s=poll, ca=ca, insecure_http=insecure_http, root=root)
        except (OSError, ValueError) as exc:
            _fail(str(exc), 2)
        a = Agent(cfg)
        try:
            if once:
                try:
                    sync, up = a.run_once()
                except GatewayError as exc:
                    _fail(str(exc))
                except Exception as exc:  # link down, or an answer that does not parse
                    _fail(f"gateway {gateway} not reachable or not answering the protocol: {exc} (--gateway)")
                typer.echo(f"policies={sync.status} installed={len(sync.installed)} rejected={len(sync.rejected)} "
                           f"chunks={up.chunks} pending={up.pending}")
                return
            a.run_forever()
        finally:
            a.close()

    @app.command()
    def deploy(
        date: str = typer.Option(..., help="Operational day YYYY-MM-DD whose policies to publish."),
        mission: Optional[str] = typer.Option(None, help="Mission (embedded name or YAML) giving the assignment."),
        region: Optional[str] = typer.Option(None, help="Region config YAML (default: the mission's, else embedded)."),
        out: Optional[str] = typer.Option(None, "--workspace", "--out", help="Workspace root ($DRIFTNAV_HOME; --out is its old name)."),
        gateway: Optional[str] = typer.Option(None, help="Gateway URL ($DRIFTNAV_GATEWAY_URL)."),
        token_file: Optional[Path] = typer.Option(None, help="Operator token file ($DRIFTNAV_GATEWAY_TOKEN_FILE)."),
        key: Optional[Path] = typer.Option(None, help="Ed25519 signing key ($DRIFTNAV_SIGNING_KEY)."),
    ) -> None:
        """Publish the day's policies (signed policy files) and the mission's assignment."""
        from flows.deploy_steps import deploy_day
        from tasks.deploy.target import DeployConfigError

        try:
            res = deploy_day(date=date, mission=mission, region=region, out=out, gateway=gateway,
                             token_file=str(token_file) if token_file else None, key=str(key) if key else None)
        except (DeployConfigError, ValueError, RuntimeError) as exc:
            _fail(str(exc), 2)
        if res.get("skipped"):
            _fail(res["skipped"], 2)
        s = res["set"]
        typer.echo(f"deployed set={s['id']} name={s['name']} files={s['files']} drifters={s['drifters']} "
                   f"version={res['version']} default_variant={res['default_variant']}"
                   + (f" reach_files={len(res['reach_files'])}" if res.get("reach_files") else ""))

    @app.command()
    def collect(
        gateway: Optional[str] = typer.Option(None, help="Gateway URL ($DRIFTNAV_GATEWAY_URL)."),
        token_file: Optional[Path] = typer.Option(None, help="Operator token file ($DRIFTNAV_GATEWAY_TOKEN_FILE)."),
        region: Optional[str] = typer.Option(None, help="Region config YAML (default embedded)."),
        out: Optional[str] = typer.Option(None, "--workspace", "--out", help="Workspace root ($DRIFTNAV_HOME; --out is its old name); the catalog is in it."),
    ) -> None:
        """Pull the log chunks accepted since the last collection into the catalog (exactly once)."""
        from flows.deploy_steps import collect_logs
        from tasks.deploy.target import DeployConfigError

        try:
            res = collect_logs(gateway=gateway, token_file=str(token_file) if token_file else None,
                               region=region, out=out)
        except (DeployConfigError, RuntimeError) as exc:
            _fail(str(exc), 2)
        typer.echo(res.line())


def fleet_table(rows) -> str:
    """``driftnav fleet ls``: one line per drifter (times UTC, position in degrees, battery in
    volts; ``-`` where the gateway has nothing yet)."""
    def t(x):
        return x.strftime("%Y-%m-%dT%H:%M:%SZ") if x else "-"

    head = (f"{'drifter':<12} {'last contact':<20} {'last fix':<20} {'lat':>9} {'lon':>10} {'mode':<8} "
            f"{'battery':>7} {'set':>4} {'installed':>9} {'rejected':>8} {'quarantined':>11}")
    out = [head]
    for r in rows:
        name = r.drifter + (" (revoked)" if r.revoked else "")
        out.append(f"{name:<12} {t(r.last_contact):<20} {t(r.last_fix):<20} "
                   f"{(f'{r.lat:.5f}' if r.lat is not None else '-'):>9} "
                   f"{(f'{r.lon:.5f}' if r.lon is not None else '-'):>10} {(r.mode or '-'):<8} "
                   f"{(f'{r.battery:.1f}' if r.battery is not None else '-'):>7} "
                   f"{(str(r.set_id) if r.set_id else '-'):>4} {len(r.installed):>9} {len(r.rejected):>8} "
                   f"{r.quarantined_on_board:>11}")
    for r in rows:
        for sha, why in r.rejected.items():
            out.append(f"  {r.drifter} refused {sha[:12]}: {why}")
    return "\n".join(out)
