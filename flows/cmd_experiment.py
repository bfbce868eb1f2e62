"""``driftnav experiment NAME [--quick] [--seed S]``: the paper's field tests in simulation.
Parses and calls :func:`tasks.simulate.paper.run_experiment`; the last output line is
machine-readable (``experiment=NAME key=value ...``)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from flows.workspace import Workspace
from hardware.controller import AUTOMATA

# The CLI imports every command module when it starts (a drifter's install has none of the
# shore's libraries, and `driftnav --help` should not wait for them): what a command needs from
# the stages, Prefect or the gateway is imported inside the command that runs.

NAMES = ("obstacle", "path-selection", "sweep", "thresholds")


def _fail(msg: str, code: int = 2) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code)


def experiment_cmd(
    name: str = typer.Argument(..., help="obstacle | path-selection | sweep | thresholds"),
    quick: bool = typer.Option(False, "--quick", help="A reduced version (under 2 minutes)."),
    seed: int = typer.Option(0, "--seed", help="Random seed (release, disturbance, GPS)."),
    region: Optional[str] = typer.Option(None, "--region", help="Region config YAML (default: the embedded Walnut Grove)."),
    date: str = typer.Option("2026-06-03", "--date", help="Operational day YYYY-MM-DD."),
    workspace: Optional[str] = typer.Option(None, "--workspace", help="Workspace (default $DRIFTNAV_HOME or ./driftnav-data); runs go to <workspace>/experiments."),
    scenario: Optional[Path] = typer.Option(None, "--scenario", help="World the drifters meet (YAML: truth, wind and the wind forecast, GPS, thrust, inertia; docs/interfaces.md). Default: truth = hydro, the region's ANUGA run of the day (20 m, made once and cached); 'truth: forecast' for the policies' own forecast."),
    hil: bool = typer.Option(False, "--hil", help="Hardware in the loop: the controlled drifters are real driftnav onboard processes on GPS and motor pseudo-terminals (slow: real time / --hil-rate)."),
    hil_rate: float = typer.Option(10.0, "--hil-rate", help="With --hil: simulated seconds per real second."),
    controller: Optional[str] = typer.Option(None, "--controller", help="The simulated drifters' automaton: dwell (actuate only where the forecast drift meets the bank within a minute, then climb the policy's drift-time map), cross (cross to the far side of the safe water) or spec (SPEC §6: stop on entering L). Default: the controller's default, dwell (docs/onboard.md); with --hil the on-board processes get it as their --controller."),
    figures: Optional[Path] = typer.Option(None, "-o", "--output", "--figures", help="Folder for the PNG figures, outside the workspace if you like (default <workspace>/experiments/figures; docs/figures redraws the README's; --figures is its older name)."),
    drifters: Optional[int] = typer.Option(None, "--drifters", help="obstacle / path-selection: controlled drifters (as many passive; path selection sends a third, at least 1, down the side branch). Default 10 / 30, --quick 5 / 10."),
    hours: Optional[float] = typer.Option(None, "--hours", help="obstacle / path-selection: simulated hours. Default 2 / 1.5, --quick 1 / 1.25."),
):
    """Run one of the paper's experiments in simulation; print its numbers, the figures written,
    and a last line ``experiment=NAME ...``."""
    from tasks.simulate.paper import SetupError, run_experiment  # heavy: the simulator, xarray, the solver's kernels
    from tasks.simulate.scenario import World

    if name not in NAMES:
        _fail(f"unknown experiment {name!r}; choose one of {', '.join(NAMES)} (NAME)")
    try:
        world = World.load(scenario) if scenario else World()
    except ValueError as exc:
        _fail(str(exc))
    if (drifters is not None or hours is not None) and name not in ("obstacle", "path-selection"):
        _fail(f"--drifters and --hours apply to obstacle and path-selection, not {name}")
    if drifters is not None and drifters < (2 if name == "path-selection" else 1):
        _fail(f"--drifters must be at least {2 if name == 'path-selection' else 1} for {name}, got {drifters}")
    if hours is not None and not hours > 0:
        _fail(f"--hours must be > 0, got {hours}")
    if hil and not hil_rate > 0:
        _fail(f"--hil-rate must be > 0, got {hil_rate}")
    if controller is not None and controller not in AUTOMATA:
        _fail(f"unknown controller {controller!r}; choose one of {', '.join(AUTOMATA)} (--controller)")
    ws = Workspace.at(workspace)
    work = Path(ws.root) / "experiments"
    figures = figures or work / "figures"
    try:
        figures.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _fail(f"cannot write figures to {figures}: {exc} (-o/--output)")
    try:
        line = run_experiment(name, work=work, figures=figures, quick=quick, seed=seed, region=region, date=date,
                              world=world, hil_rate=hil_rate if hil else None, controller=controller,
                              drifters=drifters, hours=hours, echo=typer.echo,
                              warn=lambda m: typer.echo(m, err=True))
    except SetupError as exc:   # a policy the checks refuse (unsafe to fly) exits 2, as daily does
        _fail(f"{exc} (--region / --date)", getattr(exc.__cause__, "exit_code", 1))
    typer.echo(line)


def register(app: typer.Typer) -> None:
    app.command("experiment")(experiment_cmd)
