"""``driftnav hydro run``: the ANUGA shallow-water model of a region's day (tasks/ingest/hydro),
cached by its inputs and registered in the catalog as kind ``hydro_run``. The last line printed
is the ``.sww`` path, which ``forecast.url`` (format ``anuga`` or auto) can name.
"""

from __future__ import annotations

from typing import Optional

import typer

# The CLI imports every command module when it starts (a drifter's install has none of the
# shore's libraries, and `driftnav --help` should not wait for them): what a command needs from
# the stages, Prefect or the gateway is imported inside the command that runs.

hydro_app = typer.Typer(help="The 2-D shallow-water model (ANUGA): an independent truth, or a forecaster.",
                        no_args_is_help=True)


def _fail(msg: str) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(1)


@hydro_app.command("run")
def run_cmd(
    date: str = typer.Option(..., "--date", help="Operational day YYYY-MM-DD (the region's local day); the run starts 2 h before its midnight."),
    region: Optional[str] = typer.Option(None, "--region", help="Region config YAML with a 'hydro' section (default: the embedded Walnut Grove)."),
    mesh_m: Optional[float] = typer.Option(None, "--mesh-m", help="Triangle size in metres (max area mesh_m²/2; default hydro.mesh_m)."),
    hours: float = typer.Option(28.0, "--hours", help="Model hours stored (after the spin-up, hydro.spinup_s, which is not)."),
    wind: Optional[str] = typer.Option(None, "--wind", help="Steady uniform wind SPEED@FROM_DEG: m/s at 10 m @ compass bearing it blows from (e.g. 3@270)."),
    friction: Optional[float] = typer.Option(None, "--friction", help="Manning n, s m^-1/3 (default hydro.friction_n)."),
    tide_lag: float = typer.Option(0.0, "--tide-lag", help="Minutes the tide (stage and tidal discharge) runs late."),
    discharge_scale: float = typer.Option(1.0, "--discharge-scale", help="Factor on the discharge through the inflow sections."),
    out: Optional[str] = typer.Option(None, "--workspace", "--out", help="Workspace root (default $DRIFTNAV_HOME or ./driftnav-data): the .sww goes under hydro/, the catalog is the workspace's; --out is its old name."),
) -> None:
    """Run (or reuse) the model and print the path of its .sww (last line)."""
    # the stages are imported when the command runs, so that the CLI starts fast
    from datetime import date as Date

    from catalog import Catalog
    from flows.workspace import Workspace
    from tasks.ingest.hydro.run import parse_wind, register_run, run_region
    from tasks.ingest.region import RegionConfig, default_region_path

    try:
        Date.fromisoformat(date)
    except ValueError:
        _fail(f"--date must be YYYY-MM-DD, got {date!r}")
    try:
        cfg = RegionConfig.load(region or default_region_path())
        w = parse_wind(wind)
    except ValueError as exc:
        _fail(str(exc))
    ws = Workspace.at(out)
    try:
        ws.check_writable()
    except PermissionError as exc:
        _fail(str(exc))
    try:
        r = run_region(cfg, date, out_dir=ws.root, mesh_m=mesh_m, hours=hours, wind=w, friction=friction,
                       tide_lag_min=tide_lag, discharge_scale=discharge_scale)
    except ValueError as exc:
        _fail(str(exc))
    aid = register_run(Catalog(ws.catalog_root), cfg, r)
    s = r["settings"]
    typer.echo(f"hydro run          : {cfg.region_id} {date} {r['time_start']} .. {r['time_end']} "
               f"({'cached' if r['cached'] else 'ran'})")
    typer.echo(f"settings           : mesh {s['mesh_m']:g} m, n {s['friction_n']:g}, wind "
               f"{s['wind_speed_m_s']:g}@{s['wind_from_deg']:g}, tide lag {s['tide_lag_min']:g} min, "
               f"discharge x{s['discharge_scale']:g}")
    if not r["cached"]:
        st = r["stats"]
        typer.echo(f"model              : {st['n_triangles']} triangles, {st['steps']} steps, {st['wall_s']:.1f} s")
    typer.echo(f"catalog            : {aid}")
    typer.echo(r["path"])


def register(app: typer.Typer) -> None:
    """Add the ``hydro`` command group to the driftnav CLI."""
    app.add_typer(hydro_app, name="hydro")
