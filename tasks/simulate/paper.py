"""The paper's field tests in simulation, as ``driftnav experiment NAME`` runs them: obstacle
avoidance, path selection (end to end through the gateway, agents, collection and assimilation),
the robustness sweep and the threshold search (:mod:`tasks.simulate.experiments`), with their
figures (:mod:`tasks.simulate.figures`, :mod:`tasks.solve.figures`). :func:`run_experiment` prints
its progress through ``echo`` and returns the machine-readable last line
(``experiment=NAME key=value ...``).

Conventions: metres in the region's CRS, m/s, seconds, UTC.
"""

from __future__ import annotations

import json
import time
from datetime import timedelta
from pathlib import Path

from catalog.atomic import atomic_output
from tasks.simulate import experiments as X, figures as F, thresholds as T
from tasks.solve import figures as P

NAMES = ("obstacle", "path-selection", "sweep", "thresholds")


class SetupError(ValueError):
    """The experiment's day could not be prepared (region config, forecast, the day's policies):
    the region or the date is to blame, not the runs."""


def run_experiment(name: str, *, work, figures, quick: bool = False, seed: int = 0, region: str | None = None,
                   date: str = X.DATE, world=None, hil_rate: float | None = None, controller: str | None = None,
                   drifters: int | None = None, hours: float | None = None, echo=print, warn=None) -> str:
    """Run experiment ``name`` (one of :data:`NAMES`) under ``work`` (its policies, runs and a copy
    of the figures in ``work/figures``), drawing the PNGs into ``figures``; ``region``: a region
    config path (default the embedded junction); ``date``: YYYY-MM-DD; ``world``: what the drifters
    meet (:class:`tasks.simulate.scenario.World`, default truth = hydro); ``hil_rate``: the
    controlled drifters run as real ``driftnav onboard`` processes on pseudo-terminals, their
    clocks this many times faster than real time (:mod:`tasks.simulate.hil`); ``controller``: the
    simulated drifters' automaton (:data:`hardware.controller.AUTOMATA`, None: the default);
    ``drifters``, ``hours``: the controlled drifters (as many passive) and the simulated hours of
    obstacle / path selection instead of the (quick) defaults, a third of path selection's (at
    least one) down the side branch; ``warn``: where the policies' ``warning:`` lines go (default
    ``echo``). Returns the last line."""
    if name not in NAMES:
        raise ValueError(f"unknown experiment {name!r}; choose one of {', '.join(NAMES)}")
    work, figures = Path(work), Path(figures)
    figures.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    hours = hours or {"obstacle": 1.0 if quick else 2.0, "path-selection": 1.25 if quick else 1.5}.get(name, 1.25)
    try:
        setup, start = X.prepare_run(name, work / "setup", hours=hours, region_path=region, date=date, world=world,
                                     echo=echo)
    except (OSError, ValueError) as exc:
        raise SetupError(str(exc)) from exc
    setup.hil_rate, setup.controller = hil_rate, controller
    for w in X.policy_warnings(setup):     # what daily would say of these policies before deploying them
        (warn or echo)(f"warning: {w}")
    pf = _policy_figures(setup, figures, start)
    echo(f"policy figures: {', '.join(str(q) for q in pf)}")
    run_dir = work / (f"{name}-{'quick' if quick else 'full'}-seed{seed}" + (f"-{controller}" if controller else ""))
    if name == "obstacle":
        r = X.obstacle(setup, run_dir, drifters=drifters or (5 if quick else 10), hours=hours, seed=seed)
        c = r["controlled"]
        d = sorted(c["tracks"]["drifter"].unique())[:3]
        f = F.track_figure(setup, {**c, "start": r["start"]}, figures / "fig6-obstacle-track.png", drifters=d,
                           variant=X.main_variant(setup.region),
                           title=f"Obstacle avoidance: {len(d)} controlled drifters, cross-wind toward the right bank")
        echo(f"start {r['start']:%Y-%m-%dT%H:%MZ} release {r['release']} wind from {c['wind_from_deg']:.0f} deg; "
                   f"passive: grounded {r['passive']['grounded']}/{r['passive']['drifters']}; figure {f}")
        line = X.obstacle_line(r)
    elif name == "path-selection":
        east, west = ((4, 6) if quick else (10, 20)) if not drifters else (max(1, drifters // 3), drifters - max(1, drifters // 3))
        r = X.path_selection_e2e(setup, run_dir, east=east, west=west, hours=hours, seed=seed)
        r["east"] = east
        main, side = X.fork_variants(setup.region)
        f = F.path_figure(setup, r, figures / "fig7-path-selection.png",
                          title=f"Path selection: {east} down the {side} branch (orange), {west} down the {main} (blue)")
        a = r["assimilation"]
        echo(f"start {r['start']:%Y-%m-%dT%H:%MZ}; deploy version {r['deploy']['version']} ({r['deploy']['files']} files); "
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
                                                   window=(start, start + timedelta(hours=hours)), world=world)
                    setups[float(res)].hil_rate, setups[float(res)].controller = hil_rate, controller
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
            echo(f"{p.factor:>14} {p.value:6g} {p.thresholds:>16}  assigned {p.assigned}/{p.drifters} "
                       f"grounded {p.grounded} motor_on {100 * p.motor_on:5.1f}% cycles {p.cycles} "
                       f"bound {100 * p.bound_r_motor:5.1f}% (in C, from the release) {100 * p.bound_c_motor:5.1f}% "
                       f"(in C) {100 * p.bound_motor:5.1f}% (banks)")
        f = F.sweep_figure(pts, figures / ("sweep.png" if name == "sweep" else "thresholds.png"),
                           title=f"Robustness sweep ({'quick' if quick else 'full'}, seed {seed})")
        (run_dir).mkdir(parents=True, exist_ok=True)
        (run_dir / "points.json").write_text(json.dumps([p.__dict__ for p in pts], indent=1))
        echo(f"figure {f}")
        if name == "sweep":
            line = X.sweep_line(pts, world=setup.line_fields(X.SWEEP["wind_m_s"][0], X.PATH_WIND_FROM_DEG))
        else:
            ch = T.choose_thresholds(pts)
            for k, t in ch["table"].items():
                echo(f"{k:>16}: motor_on {100 * t['motor_on']:.1f}% cut {100 * t['cut']:.0f}% holds={t['holds']} "
                           f"grounded {t['grounded']} success {t['success']}/{t['drifters']}")
            for k, b in ch["bound"].items():
                echo(f"{'bound ' + k:>16}: motor_on {100 * b['motor_on']:.1f}% cut {100 * b['cut']:.0f}% "
                           f"(lateral balance on the paper runs' tracks; "
                           f"{ {'thresholds': 'inside C, where ON-OFF thresholds keep them', 'thresholds_release': 'inside C from the release points', 'any': 'bank to bank'}[k]})")
            line = T.thresholds_line(ch, cands, world=setup.line_fields(X.SWEEP["wind_m_s"][0], X.PATH_WIND_FROM_DEG))
    _copy_to_workspace(figures, work / "figures")
    echo(f"wall {time.perf_counter() - t0:.0f} s")
    return line




def _policy_figures(setup, figures: Path, start) -> list[Path]:
    """Fig. 1-4 of the paper for the setup's day: the flow and bearing of the phase that serves
    the experiment's start (UTC), T_shore/T_center of both variants, the regions R1-R6."""
    pols = {v: F.policy_at(setup, v, start) for v in setup.policy_paths}
    main = X.main_variant(setup.region)
    side = next((v for v in pols if v != main), main)
    phase = str(pols[main].attrs["tide_phase"])
    return [P.flow_figure(setup.inputs_path, phase, figures / "fig1-flow.png"),
            P.targets_figure(pols, figures / "fig2-targets.png"),
            P.bearing_figure(pols[side], figures / "fig3-bearing.png", zoom_center=P.fork_point(pols) if len(pols) > 1 else None),
            P.regions_figure(setup.region, setup.grid, figures / "fig4-regions.png")]


def _copy_to_workspace(figures: Path, dest: Path) -> None:
    """The experiments' PNGs also go to ``<workspace>/experiments/figures``, where the daily flow's
    markdown artifact picks them up (tasks.report.experiment_figures_markdown)."""
    dest.mkdir(parents=True, exist_ok=True)
    names = ("fig1-flow", "fig2-targets", "fig3-bearing", "fig4-regions", "fig6-obstacle-track",
             "fig7-path-selection", "sweep", "thresholds")
    if dest.resolve() == figures.resolve():
        return
    for n in names:
        src = figures / f"{n}.png"
        if src.exists():
            with atomic_output(dest / src.name) as tmp:
                Path(tmp).write_bytes(src.read_bytes())


