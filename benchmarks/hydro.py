"""What a day of the ANUGA truth model costs (issue goal: a 28-hour tide day at 20 m triangles in
<= 15 min on 2 cores; the test mesh in <= 3 min), and ANUGA's wind stress against the analytic
set-up.

For each mesh size the embedded Walnut Grove junction is built exactly as ``driftnav hydro run``
builds it (``tasks.ingest.hydro.run.build_model``) and run for ``--model-hours`` of model time
from the start of its spin-up; the wall time is extrapolated to a stored 28-hour day plus the
1 h spin-up (29 model hours) at the measured cost per model second (the step is set by the
wave speed sqrt(g h) in the ~8 m channel and the smallest triangle, so it barely changes over a
tide). The table gives triangles, the smallest inscribed radius, the mean time step, triangle
steps per second (wall), the measured wall and process CPU time and both extrapolated (on a
machine shared with other jobs the CPU time is what a core of its own would take). ``--threads`` sets ANUGA's
OpenMP threads. Last line: ``mesh_m=M day_min=T`` for the first mesh.

``--wind-check`` also runs a closed 2 km basin, 2 m deep, under a 15 m/s wind with
``anuga.Wind_stress_operator`` and with ``tasks.ingest.hydro.forcing.WindStress``, and prints the
time-mean surface slope of each against the analytic set-up dη/dx = τ / (ρ g h).

``--split`` runs the region's steady river flow (no tide) through the spin-up plus 15 min at the
first mesh and prints the discharge through a transect across each branch near its outlet and
the Georgiana's share against the configured one; ``--georgiana-depth`` and ``--continuation``
(Sacramento downstream, Georgiana, m) override the config to reproduce the calibration table of
docs/hydro.md.

    .venv/bin/python benchmarks/hydro.py [--mesh-m 20 80] [--model-hours 1] [--threads 1] [--wind-check]
        [--split [--georgiana-depth 8] [--continuation 40000 20000]]
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

DAY_MODEL_H = 28.0 + 1.0  # stored day + spin-up


def bench(mesh_m: float, model_hours: float, threads: int) -> dict:
    from tasks.ingest.hydro import model
    from tasks.ingest.hydro.run import build_model, run_settings
    from tasks.ingest.region import RegionConfig, default_region_path

    cfg = RegionConfig.load(default_region_path())
    settings = run_settings(cfg, mesh_m=mesh_m)
    t = time.perf_counter()
    dom, _ = build_model(cfg, settings, 1_780_500_000.0, threads=threads)
    build_s = time.perf_counter() - t
    t0 = dom.get_time()
    with tempfile.TemporaryDirectory() as tmp:
        wall, cpu = time.perf_counter(), time.process_time()
        stats = model.evolve_to_sww(dom, Path(tmp) / "b.sww", t_start=t0, t_end=t0 + model_hours * 3600.0,
                                    output_step_s=600.0)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    steps = stats["steps"]
    return {"mesh_m": mesh_m, "triangles": stats["n_triangles"], "r_min": float(dom.radii.min()),
            "dt": model_hours * 3600.0 / steps, "rate": stats["n_triangles"] * steps / wall,
            "build_s": build_s, "wall_s": wall, "cpu_s": cpu, "day_min": wall / model_hours * DAY_MODEL_H / 60.0,
            "day_cpu_min": cpu / model_hours * DAY_MODEL_H / 60.0}


def wind_check() -> list[tuple[str, float]]:
    import anuga
    from shapely.geometry import box

    from tasks.ingest.hydro import forcing
    from tasks.ingest.hydro.mesh import domain_polygon
    from tasks.ingest.hydro.model import make_domain, set_forcing

    L, W, depth, wind = 2000.0, 200.0, 2.0, 15.0
    tau, _ = forcing.wind_stress(wind, 0.0)
    analytic = tau / (forcing.RHO_WATER * forcing.G * depth)
    rows = [("analytic tau/(rho g h), Wu 1982 drag", analytic)]
    for name in ("anuga.Wind_stress_operator", "driftnav WindStress"):
        dp = domain_polygon(box(0, 0, L, W), (-10, -10, L + 10, W + 10), [], mesh_m=50.0)
        dom = make_domain(dp, lambda x, y: depth + 0 * x, mesh_m=50.0, friction_n=0.03, initial_stage=0.0, t0=0.0)
        if name.startswith("anuga"):
            set_forcing(dom, inflow={}, stage={})
            anuga.Wind_stress_operator(dom, speed=wind, phi=0.0)  # toward the east (math convention)
        else:
            set_forcing(dom, inflow={}, stage={}, wind=(wind, 0.0))
        x = dom.centroid_coordinates[:, 0]
        period = 2 * L / math.sqrt(forcing.G * depth)
        slopes = [np.polyfit(x, dom.quantities["stage"].centroid_values, 1)[0]
                  for t in dom.evolve(yieldstep=20.0, finaltime=5 * period) if t >= period]
        rows.append((name, float(np.mean(slopes))))
    return rows


TRANSECTS = {"sacramento_downstream": ((629000, 4233000), (629000, 4233700)),
             "georgiana_slough": ((629100, 4232450), (629500, 4232450)),
             "sacramento_upstream": ((629300, 4235400), (629900, 4235400))}


def split(mesh_m: float, georgiana_depth: float | None, continuation) -> dict:
    import dataclasses

    from tasks.ingest.hydro.model import section_discharge, transect
    from tasks.ingest.hydro.run import build_model, run_settings
    from tasks.ingest.hydro.settings import StageConstituent
    from tasks.ingest.region import RegionConfig, TidalConstituent, default_region_path

    cfg = RegionConfig.load(default_region_path())
    hs = cfg.hydro
    reaches = tuple(dataclasses.replace(r, thalweg_depth_m=georgiana_depth)
                    if r.name == "georgiana" and georgiana_depth is not None else r for r in hs.reaches)
    cont = hs.continuation_m if continuation is None else (
        ("sacramento_downstream", float(continuation[0])), ("georgiana_slough", float(continuation[1])))
    hs = dataclasses.replace(hs, m2=StageConstituent(0, 0), s2=StageConstituent(0, 0), reaches=reaches,
                             continuation_m=cont)
    syn = dataclasses.replace(cfg.synthetic, m2=TidalConstituent(0, 0), s2=TidalConstituent(0, 0))
    region = dataclasses.replace(cfg, synthetic=syn, hydro=hs)
    dom, dp = build_model(region, run_settings(region, mesh_m=mesh_m), 0.0)
    lines = {k: transect(dp.polygon, *ab) for k, ab in TRANSECTS.items()}
    for _ in dom.evolve(yieldstep=300.0, finaltime=900.0):
        pass
    q = {k: abs(section_discharge(dom, ln)) for k, ln in lines.items()}
    share = q["georgiana_slough"] / (q["georgiana_slough"] + q["sacramento_downstream"])
    configured = {s.name: s.outflow_share for s in cfg.synthetic.sections}["georgiana_slough"]
    return {"q": q, "share": share, "configured": configured,
            "georgiana_depth": [r.thalweg_depth_m for r in reaches if r.name == "georgiana"][0],
            "continuation": dict(cont)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh-m", type=float, nargs="+", default=[20.0, 80.0])
    ap.add_argument("--model-hours", type=float, default=1.0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--wind-check", action="store_true")
    ap.add_argument("--split", action="store_true")
    ap.add_argument("--georgiana-depth", type=float, default=None)
    ap.add_argument("--continuation", type=float, nargs=2, default=None)
    a = ap.parse_args()
    if a.split:
        r = split(a.mesh_m[0], a.georgiana_depth, a.continuation)
        print(f"steady 350 m3/s, mesh {a.mesh_m[0]:g} m, Georgiana thalweg {r['georgiana_depth']:g} m, "
              f"continuation {r['continuation']}")
        print("  ".join(f"Q {k} {v:.1f} m3/s" for k, v in r["q"].items()))
        print(f"georgiana_share={r['share']:.3f} configured={r['configured']:.3f}")
        return
    if a.wind_check:
        rows = wind_check()
        print(f"{'wind set-up, 15 m/s over 2 m':<40} {'slope':>12} {'/ analytic':>10}")
        for name, s in rows:
            print(f"{name:<40} {s:12.4g} {s / rows[0][1]:10.4g}")
    res = [bench(m, a.model_hours, a.threads) for m in a.mesh_m]
    print(f"model hours run: {a.model_hours:g}, OpenMP threads: {a.threads}; day = {DAY_MODEL_H:g} model h "
          "(28 h stored + 1 h spin-up), extrapolated")
    print(f"{'mesh_m':>6} {'triangles':>9} {'r_min m':>7} {'dt s':>6} {'tri-steps/s':>11} {'build s':>7} "
          f"{'wall s':>7} {'cpu s':>7} {'day min':>7} {'day cpu min':>11}")
    for r in res:
        print(f"{r['mesh_m']:6g} {r['triangles']:9d} {r['r_min']:7.2f} {r['dt']:6.3f} {r['rate']:11.3g} "
              f"{r['build_s']:7.1f} {r['wall_s']:7.1f} {r['cpu_s']:7.1f} {r['day_min']:7.1f} {r['day_cpu_min']:11.1f}")
    print(f"mesh_m={res[0]['mesh_m']:g} day_min={res[0]['day_min']:.1f}")


if __name__ == "__main__":
    main()
