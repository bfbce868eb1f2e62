"""``driftnav experiment NAME [--quick] [--seed S]`` (issue 18): the paper's field tests in
simulation. Thin wrapper over ``tasks.simulate.experiments`` (the runs) and
``tasks.simulate.figures`` / ``tasks.solve.figures`` (the PNGs); the last output line is
machine-readable (``experiment=NAME key=value ...``)."""

from __future__ import annotations

import json
import time
from datetime import timedelta
from pathlib import Path
from typing import Optional

import typer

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
    figures: Path = typer.Option(Path("docs/figures"), "--figures", help="Folder for the PNG figures."),
):
    """Run one of the paper's experiments in simulation; print its numbers, the figures written,
    and a last line ``experiment=NAME ...``."""
    if name not in NAMES:
        _fail(f"unknown experiment {name!r}; choose one of {', '.join(NAMES)} (NAME)")
    from flows.workspace import Workspace
    from tasks.simulate import figures as F
    from tasks.simulate import experiments as X, thresholds as T

    try:
        figures.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _fail(f"cannot write figures to {figures}: {exc} (--figures)")
    ws = Workspace.at(workspace)
    work = Path(ws.root) / "experiments"
    t0 = time.perf_counter()
    try:
        bare = X.prepare(work / "setup", region_path=region, date=date, resolution=10.0, variants=[])
        hours = {"obstacle": 1.0 if quick else 2.0, "path-selection": 1.25 if quick else 1.5}.get(name, 1.25)
        start = (X.obstacle_start if name == "obstacle" else X.path_start)(bare, hours)[0]
        window = (start, start + timedelta(hours=hours))   # only the tide phases the runs need
        setup = X.prepare(work / "setup", region_path=region, date=date, resolution=10.0, window=window)
    except (OSError, ValueError) as exc:
        _fail(f"{exc} (--region / --date)", 1)
    pf = _policy_figures(setup, figures, start)
    typer.echo(f"policy figures: {', '.join(str(q) for q in pf)}")
    run_dir = work / f"{name}-{'quick' if quick else 'full'}-seed{seed}"
    if name == "obstacle":
        r = X.obstacle(setup, run_dir, drifters=5 if quick else 10, hours=hours, seed=seed)
        c = r["controlled"]
        d = sorted(c["tracks"]["drifter"].unique())[:3]
        f = F.track_figure(setup, {**c, "start": r["start"]}, figures / "fig6-obstacle-track.png", drifters=d,
                           title=f"Obstacle avoidance: {len(d)} controlled drifters, cross-wind toward the east bank, flood")
        typer.echo(f"start {r['start']:%Y-%m-%dT%H:%MZ} release {r['release']} wind from {c['wind_from_deg']:.0f} deg; "
                   f"passive: grounded {r['passive']['grounded']}/{r['passive']['drifters']}; figure {f}")
        line = X.obstacle_line(r)
    elif name == "path-selection":
        east, west = (4, 6) if quick else (10, 20)
        r = X.path_selection_e2e(setup, run_dir, east=east, west=west, hours=hours, seed=seed)
        r["east"] = east
        f = F.path_figure(setup, r, figures / "fig7-path-selection.png",
                          title=f"Path selection: {east} to the Georgiana Slough (orange), {west} down the Sacramento (blue)")
        a = r["assimilation"]
        typer.echo(f"start {r['start']:%Y-%m-%dT%H:%MZ}; deploy version {r['deploy']['version']} ({r['deploy']['files']} files); "
                   f"{r['collect']}; assimilated fixes={a['fixes_of_day']} velocities={a['velocities']} "
                   f"superobs={a['superobs']} analysis={Path(a['analysis_path']).name}; figure {f}")
        line = X.path_line(r)
    else:
        setups = {10.0: setup}
        grid = X.QUICK_SWEEP if quick else X.SWEEP
        if "resolution_m" in grid:
            for res in grid["resolution_m"]:
                if res not in setups:
                    setups[float(res)] = X.prepare(work / "setup", region_path=region, date=date, resolution=float(res),
                                                   window=window)
        n = (2, 3) if quick else (4, 6)
        if name == "sweep":
            cands = {"paper": {}}
        else:
            cands = T.threshold_candidates(setup.region.policy)
            if quick:   # the paper's, the derived one, the first wind-aware one
                keep = list(cands)[:2] + [k for k in cands if k.startswith("wind")][:1]
                cands = {k: cands[k] for k in keep}
        pts = X.sweep(setups, run_dir, grid=grid, east=n[0], west=n[1], hours=1.25, seed=seed, thresholds=cands)
        for p in pts:
            typer.echo(f"{p.factor:>14} {p.value:6g} {p.thresholds:>16}  assigned {p.assigned}/{p.drifters} "
                       f"grounded {p.grounded} motor_on {100 * p.motor_on:5.1f}% cycles {p.cycles} "
                       f"bound {100 * p.bound_r_motor:5.1f}% (in C, from the release) {100 * p.bound_c_motor:5.1f}% "
                       f"(in C) {100 * p.bound_motor:5.1f}% (banks)")
        f = F.sweep_figure(pts, figures / ("sweep.png" if name == "sweep" else "thresholds.png"),
                           title=f"Robustness sweep ({'quick' if quick else 'full'}, seed {seed})")
        (run_dir).mkdir(parents=True, exist_ok=True)
        (run_dir / "points.json").write_text(json.dumps([p.__dict__ for p in pts], indent=1))
        typer.echo(f"figure {f}")
        if name == "sweep":
            line = X.sweep_line(pts)
        else:
            ch = T.choose_thresholds(pts)
            for k, t in ch["table"].items():
                typer.echo(f"{k:>16}: motor_on {100 * t['motor_on']:.1f}% cut {100 * t['cut']:.0f}% holds={t['holds']} "
                           f"grounded {t['grounded']} success {t['success']}/{t['drifters']}")
            for k, b in ch["bound"].items():
                typer.echo(f"{'bound ' + k:>16}: motor_on {100 * b['motor_on']:.1f}% cut {100 * b['cut']:.0f}% "
                           f"(lateral balance on the paper runs' tracks; "
                           f"{ {'thresholds': 'inside C, where ON-OFF thresholds keep them', 'thresholds_release': 'inside C from the release points', 'any': 'bank to bank'}[k]})")
            line = T.thresholds_line(ch, cands)
    _copy_to_workspace(figures, work / "figures")
    typer.echo(f"wall {time.perf_counter() - t0:.0f} s")
    typer.echo(line)


def _policy_figures(setup, figures: Path, start) -> list[Path]:
    """Fig. 1-4 of the paper for the setup's day: the flow and bearing of the phase that serves
    the experiment's start (UTC), T_shore/T_center of both variants, the regions R1-R6."""
    from tasks.simulate import figures as F
    from tasks.solve import figures as P

    pols = {v: F.policy_at(setup, v, start) for v in setup.policy_paths}
    phase = str(pols["west"].attrs["tide_phase"])
    return [P.flow_figure(setup.inputs_path, phase, figures / "fig1-flow.png"),
            P.targets_figure(pols, figures / "fig2-targets.png"),
            P.bearing_figure(pols["east"], figures / "fig3-bearing.png", zoom_center=P.fork_point(pols)),
            P.regions_figure(setup.region, setup.grid, figures / "fig4-regions.png")]


def _copy_to_workspace(figures: Path, dest: Path) -> None:
    """The experiments' PNGs also go to ``<workspace>/experiments/figures``, where the daily flow's
    markdown artifact picks them up (tasks.report.experiment_figures_markdown)."""
    from catalog.atomic import atomic_output

    dest.mkdir(parents=True, exist_ok=True)
    names = ("fig1-flow", "fig2-targets", "fig3-bearing", "fig4-regions", "fig6-obstacle-track",
             "fig7-path-selection", "sweep", "thresholds")
    for n in names:
        src = figures / f"{n}.png"
        if src.exists():
            with atomic_output(dest / src.name) as tmp:
                Path(tmp).write_bytes(src.read_bytes())


def register(app: typer.Typer) -> None:
    app.command("experiment")(experiment_cmd)
