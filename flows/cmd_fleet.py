"""CLI of the fleet link: ``driftnav gateway``, ``driftnav fleet add|revoke``, ``driftnav agent``,
``driftnav deploy``, ``driftnav collect`` (issue 15). Thin: every command calls plain functions
in ``hardware/`` and ``tasks/``."""

from __future__ import annotations

import os
from pathlib import Path
from typing import List, Optional

import typer


def _db(db: Optional[str]) -> str:
    db = db or os.environ.get("DRIFTNAV_GATEWAY_DB")
    if not db:
        typer.echo("error: no gateway database: pass --db URL (a SQLite path or postgresql://...) "
                   "or set DRIFTNAV_GATEWAY_DB", err=True)
        raise typer.Exit(2)
    return db


def _fail(msg: str, code: int = 1):
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code)


def register(app: typer.Typer) -> None:
    fleet = typer.Typer(help="Drifter and operator tokens of the gateway.", no_args_is_help=True)
    app.add_typer(fleet, name="fleet")

    @app.command()
    def gateway(
        db: Optional[str] = typer.Option(None, help="Database: SQLite path/URL or postgresql://... ($DRIFTNAV_GATEWAY_DB)."),
        host: str = typer.Option("127.0.0.1", help="Address to listen on."),
        port: int = typer.Option(8080, help="Port to listen on."),
        rate: float = typer.Option(20.0, help="Requests per second per drifter (average)."),
        burst: int = typer.Option(60, help="Burst of requests per drifter."),
        openapi: Optional[Path] = typer.Option(None, help="Write the OpenAPI document to this file and exit."),
    ) -> None:
        """Run the shore gateway (HTTP): policies to the drifters, their logs back."""
        from hardware.gateway.app import Limits, create_app, openapi_document

        limits = Limits(rate=rate, burst=burst)
        if openapi is not None:
            from catalog.atomic import atomic_output

            with atomic_output(openapi) as tmp:
                Path(tmp).write_text(openapi_document(create_app("sqlite:///:memory:", limits=limits)))
            typer.echo(f"wrote {openapi}")
            return
        from hardware.gateway.server import run

        run(_db(db), host=host, port=port, limits=limits)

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
            _fail(str(exc))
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
            _fail(str(exc))
        typer.echo(f"revoked {name}" if changed else f"{name} was already revoked")

    @app.command()
    def agent(
        gateway: str = typer.Option(..., help="Gateway URL, e.g. https://gw.example:8080."),
        drifter: str = typer.Option(..., help="This drifter's id."),
        token_file: Path = typer.Option(..., help="File with this drifter's token (driftnav fleet add)."),
        state: Path = typer.Option(..., help="State directory (slots, outbox, logs)."),
        pubkey: Optional[List[Path]] = typer.Option(None, help="Trusted policy signing key(s) (default STATE/trusted/*.pub)."),
        region: Optional[str] = typer.Option(None, help="Accept only policies of this region id."),
        crs: Optional[str] = typer.Option(None, help="Accept only policies in this CRS (EPSG:n)."),
        log_dir: Optional[Path] = typer.Option(None, help="The controller's fix logs (default STATE/log)."),
        poll: float = typer.Option(60.0, help="Seconds between polls when the link is up."),
        once: bool = typer.Option(False, "--once", help="One poll + upload, then exit (1 if the link failed)."),
    ) -> None:
        """Run the drifter agent: poll, verify and install policies; upload the fix log."""
        from hardware.agent import Agent, GatewayError, load_config

        try:
            cfg = load_config(gateway, drifter, token_file, state, pubkeys=pubkey or (), region_id=region, crs=crs,
                              log_dir=log_dir, poll_s=poll)
        except (OSError, ValueError) as exc:
            _fail(str(exc), 2)
        a = Agent(cfg)
        try:
            if once:
                try:
                    sync, up = a.run_once()
                except GatewayError as exc:
                    _fail(str(exc))
                except Exception as exc:  # link down
                    _fail(f"gateway {gateway} not reachable: {exc}")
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
        out: Optional[str] = typer.Option(None, help="Workspace root ($DRIFTNAV_HOME)."),
        gateway: Optional[str] = typer.Option(None, help="Gateway URL ($DRIFTNAV_GATEWAY_URL)."),
        token_file: Optional[Path] = typer.Option(None, help="Operator token file ($DRIFTNAV_GATEWAY_TOKEN_FILE)."),
        key: Optional[Path] = typer.Option(None, help="Ed25519 signing key ($DRIFTNAV_SIGNING_KEY)."),
    ) -> None:
        """Publish the day's policies (signed policy files) and the mission's assignment."""
        from flows.deploy_steps import deploy_day
        from tasks.deploy.publish import DeployConfigError

        try:
            res = deploy_day(date=date, mission=mission, region=region, out=out, gateway=gateway,
                             token_file=str(token_file) if token_file else None, key=str(key) if key else None)
        except (DeployConfigError, ValueError, RuntimeError) as exc:
            _fail(str(exc), 2)
        if res.get("skipped"):
            _fail(res["skipped"], 2)
        s = res["set"]
        typer.echo(f"deployed set={s['id']} name={s['name']} files={s['files']} drifters={s['drifters']} "
                   f"version={res['version']} default_variant={res['default_variant']}")

    @app.command()
    def collect(
        gateway: Optional[str] = typer.Option(None, help="Gateway URL ($DRIFTNAV_GATEWAY_URL)."),
        token_file: Optional[Path] = typer.Option(None, help="Operator token file ($DRIFTNAV_GATEWAY_TOKEN_FILE)."),
        region: Optional[str] = typer.Option(None, help="Region config YAML (default embedded)."),
        out: Optional[str] = typer.Option(None, help="Workspace root ($DRIFTNAV_HOME); the catalog is in it."),
    ) -> None:
        """Pull the log chunks accepted since the last collection into the catalog (exactly once)."""
        from flows.deploy_steps import collect_logs
        from tasks.deploy.publish import DeployConfigError

        try:
            res = collect_logs(gateway=gateway, token_file=str(token_file) if token_file else None,
                               region=region, out=out)
        except (DeployConfigError, RuntimeError) as exc:
            _fail(str(exc), 2)
        typer.echo(res.line())
