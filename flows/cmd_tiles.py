"""``driftnav tiles solve``: a region's policies as water-only tiles, solved tile by tile over
dask.distributed (docs/tiles.md).

The day's forecast is obtained as the daily flow obtains it; then the one tiled sequence of
tasks/solve/tiled_run.py, which the daily and mission flows run too: the tide phases from the
whole-grid ingest on the phase grid (the solve grid up to 1 M cells, else coarser), the tiles
straight from the layers and the forecast window by window (``tiles.json`` + ``tile_<id>.nc``),
every policy (path variant × tide phase) solved on the tiles — each tile a task on a worker,
halos exchanged between rounds — by a ``LocalCluster`` of ``--workers`` single-threaded worker
processes, or by the scheduler at ``--dask-address`` (default ``$DRIFTNAV_DASK_ADDRESS``; its
workers must see the workspace at the same path). Files under
``<workspace>/work/<region>/<date>/tiled/``: ``inputs_<key>.nc`` (the phase grid's), ``tiles/``,
``policies/<variant>/<phase>/`` (tasks/solve/tiled_policy.py). When every policy is solved the
run is registered in the workspace's catalog (``$DRIFTNAV_CATALOG``, else
``<workspace>/catalog``) in one transaction: inputs, tile index, one ``policy_tile`` per tile ×
phase × map, one ``tiled_policy`` per policy (tasks.solve.tiled_run.register_tiled_day; a rerun
registers nothing new). Lines: the phases, the tiles, one per policy, the catalog line, then
``tiled policies=P tiles=T water_cells=N wall_s=S``.
"""

from __future__ import annotations

import sys
import time
from typing import List, Optional

import typer

from flows import arguments as args
from flows.settings import Settings
from flows.workspace import Workspace

# The CLI imports every command module when it starts (a drifter's install has none of the
# shore's libraries, and `driftnav --help` should not wait for them): what a command needs from
# the stages and dask is imported inside the command that runs.

tiles_app = typer.Typer(help="Policies of a network region in water-only tiles over dask.distributed.",
                        no_args_is_help=True)


@tiles_app.command("solve")
def solve(
    date: str = typer.Option("2026-06-03", help="Operational day YYYY-MM-DD (region time zone)."),
    region: Optional[str] = typer.Option(None, help="Region config YAML (default: embedded Walnut Grove)."),
    resolution: Optional[float] = typer.Option(None, help="Grid cell size in metres, > 0 (default from the region config)."),
    phases: Optional[int] = typer.Option(None, help="Solve that many equal tide-phase windows instead of the config's phases."),
    variant: Optional[List[str]] = typer.Option(None, help="Path variant(s) to solve (default all)."),
    tile: Optional[int] = typer.Option(None, help="Tile core, cells per side (>= 16; default the config's policy.tiles, else 128)."),
    halo: Optional[int] = typer.Option(None, help="Halo, cells (a round is halo // 9 steps; too small for the solve is refused; default the config's policy.tiles, else 72)."),
    dask_address: Optional[str] = typer.Option(None, help="Existing dask scheduler, e.g. tcp://host:8786 (default $DRIFTNAV_DASK_ADDRESS, else a LocalCluster)."),
    workers: int = typer.Option(2, help="LocalCluster worker processes (one thread each) when no scheduler is given; also the processes that cut the tiles."),
    workspace: Optional[str] = typer.Option(None, "--workspace", help="Workspace root (default $DRIFTNAV_HOME or ./driftnav-data)."),
    forecast_url: Optional[str] = typer.Option(None, help="Forecast URL or file; default from the config (else the synthetic forecast)."),
) -> None:
    """Cut the region into water-only tiles and solve every policy tile by tile."""
    date = args.iso_date(date)
    region_path, cfg = args.region_config(region)
    res = args.positive(resolution, "--resolution", "m")
    n_phases = args.at_least_one(phases, "--phases")
    variants = args.known_variants(variant, cfg.path_variants, cfg.region_id) or list(cfg.path_variants)
    tile, halo = args.tile_size(tile, halo, cfg)
    if tile < 16:
        raise typer.BadParameter(f"must be at least 16 cells, got {tile}", param_hint="--tile")
    if halo < 9:
        raise typer.BadParameter(f"must be at least 9 cells (one step's reach), got {halo}", param_hint="--halo")
    args.at_least_one(workers, "--workers")
    address = args.dask_address(dask_address) or args.dask_address(Settings.from_env().dask_address,
                                                                   "DRIFTNAV_DASK_ADDRESS")
    url = args.forecast_url(forecast_url)
    ws = Workspace.at(args.workspace_root(workspace))
    ws.check_writable()
    from catalog import Catalog
    from tasks.ingest.stage import obtain_forecast, prepare_inputs
    from tasks.lineage import code_version
    from tasks.solve.tiled import tiled_client
    from tasks.solve.tiled_checks import tiled_run_warnings
    from tasks.solve.tiled_run import phase_resolution, register_tiled_day, solve_tiled_day

    t0 = time.perf_counter()
    base = ws.run_dir(cfg.region_id, date) / "tiled"
    fc = obtain_forecast(cfg, date, url, str(ws.cache_dir))
    inputs = prepare_inputs(cfg, fc["path"], date, phase_resolution(cfg, res), n_phases, str(base),
                            forecast_sha256=fc.get("sha256"), forecast_source=fc.get("source"))
    for w in inputs["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    with tiled_client(address, workers) as client:
        run = solve_tiled_day(cfg, fc["path"], inputs["inputs_path"], base, variants=variants, params=cfg.policy,
                              client=client, resolution=res, tile=tile, halo=halo, report=print,
                              cut_workers=workers)
    for w in run["warnings"] + tiled_run_warnings(run["tiles_dir"], [r["path"] for r in run["policies"]], variants,
                                                  lanes=False, **cfg.checks.to_dict()):
        print(f"warning: {w}", file=sys.stderr)
    print(f"policies           : {base / 'policies'}")
    cat = Catalog(ws.catalog_root)
    before = int(cat.sql("SELECT count(*) AS n FROM assets")["n"][0]) if cat.exists() else 0
    common = {"region": cfg.region_id, "crs": str(inputs["crs"]), "flow_run_id": None, "code_version": code_version()}
    with cat.batch() as batch:
        ids = register_tiled_day(batch, run, common=common, date=date)
    added = int(cat.sql("SELECT count(*) AS n FROM assets")["n"][0]) - before
    first = ids["policies"][0]["policy"] if ids["policies"] else "-"
    print(f"catalog            : {ws.catalog_root}, {added} new asset(s), first policy {first} "
          f"(driftnav catalog ls --kind tiled_policy --catalog {ws.catalog_root})")
    print(f"tiled policies={len(run['policies'])} tiles={run['tiles']} water_cells={run['water_cells']} "
          f"wall_s={time.perf_counter() - t0:.1f}")


def register(app: typer.Typer) -> None:
    """Add the ``tiles`` command group to the driftnav CLI."""
    app.add_typer(tiles_app, name="tiles")
