"""``driftnav tides``: look at the tide phases a day's forecast gives (no solving).

``driftnav tides plot`` draws ``<workspace>/figures/tide-phases.png`` (``-o FILE`` elsewhere, e.g.
``-o docs/figures/tide-phases.png`` to redraw the README's figure): the along-channel signal over
consecutive days with every phase window shaded, built through the same ingest path as the
daily flow (forecast pulled or generated, ``build_inputs``). It also prints each phase's
windows and δ, the numbers the policies will be solved with.
"""

from __future__ import annotations

import json
from datetime import date as Date, timedelta
from typing import Optional

import typer

from flows import arguments as args
from flows.workspace import Workspace
from tasks.ingest.inputs import build_inputs
from tasks.ingest.stage import obtain_forecast
from tasks.ingest.tide_plot import plot_tide_phases

# The CLI imports every command module when it starts (a drifter's install has none of the
# shore's libraries, and `driftnav --help` should not wait for them): what a command needs from
# the stages, Prefect or the gateway is imported inside the command that runs.

tides_app = typer.Typer(help="Tide phases of a day's forecast (no solving).", no_args_is_help=True)


@tides_app.command("plot")
def plot(
    date: str = typer.Option("2026-06-03", help="First operational day YYYY-MM-DD (region time zone)."),
    days: int = typer.Option(2, min=1, max=14, help="Number of consecutive days."),
    region: Optional[str] = typer.Option(None, help="Region config YAML (default: embedded Walnut Grove)."),
    resolution: Optional[float] = typer.Option(None, help="Grid cell size in metres (default from the region config)."),
    output: Optional[str] = typer.Option(None, "--output", "-o", help="PNG to write (default <workspace>/figures/tide-phases.png)."),
    workspace: Optional[str] = typer.Option(None, "--workspace", "--out", help="Workspace: forecast cache and the default figure folder (default $DRIFTNAV_HOME or ./driftnav-data); --out is its old name."),
    forecast_url: Optional[str] = typer.Option(None, help="Forecast URL (one file covering every day); default from the config."),
) -> None:
    """Plot the tide phases of DAYS days from DATE and print their windows and δ."""
    first = Date.fromisoformat(args.iso_date(date))
    region_path, cfg = args.region_config(region)
    args.positive(resolution, "--resolution", "m")
    ws = Workspace.at(args.workspace_root(workspace))
    output = output or str(ws.figures_dir() / "tide-phases.png")
    inputs = []
    for k in range(days):
        d = (first + timedelta(days=k)).isoformat()
        fc = obtain_forecast(cfg, d, args.forecast_url(forecast_url), str(ws.cache_dir))
        ds = build_inputs(cfg, fc["path"], d, resolution=resolution)
        inputs.append(ds)
        print(f"{d}  rule {ds.attrs.get('phase_rule')}  {ds.attrs.get('phase_note') or ''}".rstrip())
        for p, dmax, d95 in zip(json.loads(ds.attrs["tide_phases"]), ds["delta_max"].values, ds["delta_p95"].values):
            wins = p.get("windows", [[p["valid_from"], p["valid_to"]]])
            spans = " ".join(f"{a[11:16]}-{b[11:16]}" for a, b in wins)
            s = cfg.policy.a_center - cfg.policy.b_center - float(dmax)
            print(f"  {p['name']:<11} t {p['time'][11:16]}Z  windows(UTC) {spans:<24} "
                  f"delta max {float(dmax):.3f} p95 {float(d95):.3f}  s {s:.3f} m/s")
    path = plot_tide_phases(inputs, output, a_center=cfg.policy.a_center, b_center=cfg.policy.b_center)
    print(f"figure             : {path}")


def register(app: typer.Typer) -> None:
    """Add the ``tides`` command group to the driftnav CLI."""
    app.add_typer(tides_app, name="tides")
