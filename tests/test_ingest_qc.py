"""Forecast QC on real model-like netCDF files written here: a HEC-RAS-like UGRID export with
glitch nodes of 300-650 m/s, a SCHISM-like out2d (no CRS variable, no units on
depthAverageVelX/Y, dryFlagNode), cf_grid forced on a UGRID file, and a forecast covering part
of the day. Oracles: the planted glitches and dry nodes (their indices and positions are known),
exact reproduction of linear fields by barycentric interpolation, and convex-combination bounds."""

from __future__ import annotations

from dataclasses import replace
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from pyproj import CRS

from tasks.grid import Grid
from tasks.ingest import qc
from tasks.ingest.adapters import ForecastError, open_forecast
from tasks.ingest.region import ForecastSettings, RegionConfig, _forecast, default_region_path
from tasks.vocab import TidePhase

X0, Y0 = 628_000.0, 4_233_000.0
H = 25.0  # mesh spacing, m
NX, NY = 17, 13  # mesh nodes
TIMES = pd.date_range("2026-06-01T00:00", periods=6, freq="1h")
GRID = Grid("EPSG:32610", X0 + 12, Y0 + 12, 10.0, 10.0, 30, 22)  # inside the mesh, no centre on a node
WATER = np.ones(GRID.shape, dtype=bool)
GLITCH_SPEEDS = [300.0, 350.0, 420.0, 480.0, 520.0, 570.0, 610.0, 650.0]


def tri_mesh():
    """Structured triangle mesh: node x, y and faces (n, 3), 0-based."""
    gx, gy = np.meshgrid(X0 + H * np.arange(NX), Y0 + H * np.arange(NY))
    nid = np.arange(NX * NY).reshape(NY, NX)
    faces = []
    for j in range(NY - 1):
        for i in range(NX - 1):
            a, b, c, d = nid[j, i], nid[j, i + 1], nid[j + 1, i + 1], nid[j + 1, i]
            faces += [[a, b, c], [a, c, d]]
    return gx.ravel(), gy.ravel(), np.array(faces, dtype=np.int64)


def linear(x, y, k):
    """A plausible river field (0.4-1.3 m/s), linear in x and y (exact under barycentric)."""
    return 0.8 + 1e-3 * (x - X0) + 0.02 * k, 0.1 - 5e-4 * (y - Y0) + 0 * x


def ugrid_file(path: Path, x, y, faces, u, v, *, crs=True, units="m/s", names=("u", "v"),
               start_index=0, extra=None, topo="mesh2d", node_dim="nMesh2d_node") -> Path:
    conn = faces + start_index
    data = {
        topo: ((), np.int32(0), {"cf_role": "mesh_topology", "topology_dimension": 2,
                                 "node_coordinates": f"{topo}_node_x {topo}_node_y",
                                 "face_node_connectivity": f"{topo}_face_nodes"}),
        f"{topo}_node_x": (node_dim, x, {"units": "m"}),
        f"{topo}_node_y": (node_dim, y, {"units": "m"}),
        f"{topo}_face_nodes": ((f"n{topo}_face", "nMax_face_nodes"), conn.astype(np.int32),
                               {"start_index": np.int32(start_index)}),
    }
    attrs = {"location": "node", "mesh": topo}
    if units is not None:
        attrs["units"] = units
    if crs:
        cf = CRS.from_epsg(32610).to_cf()
        cf["epsg_code"] = "EPSG:32610"
        data["crs"] = ((), np.int32(0), cf)
        attrs["grid_mapping"] = "crs"
    data[names[0]] = (("time", node_dim), u, dict(attrs))
    data[names[1]] = (("time", node_dim), v, dict(attrs))
    ds = xr.Dataset(data, coords={"time": TIMES}, attrs={"Conventions": "CF-1.8 UGRID-1.0"})
    for k, val in (extra or {}).items():
        ds[k] = val
    ds.to_netcdf(path)
    return path


@pytest.fixture(scope="module")
def mesh():
    x, y, faces = tri_mesh()
    u, v = map(np.stack, zip(*(linear(x, y, k) for k in range(TIMES.size))))
    return x, y, faces, u, v


@pytest.fixture(scope="module")
def hecras(mesh, tmp_path_factory):
    """HEC-RAS-like export: 8 isolated glitch nodes of 300-650 m/s at step 3 (inside the grid),
    plus one 900 m/s node at step 3 far outside the grid (x beyond the grid's reach)."""
    x, y, faces, u, v = mesh
    rng = np.random.default_rng(7)
    inner = np.nonzero((x > X0 + 60) & (x < X0 + 340) & (y > Y0 + 60) & (y < Y0 + 250))[0]
    glitch = []
    while len(glitch) < 8:  # isolated: no two glitch nodes share a face
        n = int(rng.choice(inner))
        if all(abs(x[n] - x[g]) > 2 * H or abs(y[n] - y[g]) > 2 * H for g in glitch):
            glitch.append(n)
    glitch = np.array(glitch)
    u, v = u.copy(), v.copy()
    u[3, glitch] = np.array(GLITCH_SPEEDS) * 0.6
    v[3, glitch] = np.array(GLITCH_SPEEDS) * 0.8  # speed = GLITCH_SPEEDS exactly
    far = int(np.argmax(x + y))  # the NE corner node: no grid cell's face uses it
    u[3, far] = 900.0
    path = ugrid_file(tmp_path_factory.mktemp("hecras") / "plan01_ugrid.nc", x, y, faces, u, v)
    return path, glitch, far


def _needed(*steps):
    return TIMES.values[list(steps)]


# --- HEC-RAS glitches ------------------------------------------------------------------

def test_glitch_nodes_are_refused_with_count_and_location(hecras):
    path, glitch, far = hecras
    fc = open_forecast(path, grid=GRID, screen=qc.Screen())
    with pytest.raises(ForecastError) as err:
        qc.validate_forecast(fc, water=WATER, times_needed=_needed(2, 3, 4))
    msg = str(err.value)
    assert msg.startswith(f"{path}: 8 implausible velocity values on 8 nodes in 1 needed step(s)")
    assert "8 above forecast.max_speed_m_s = 5 m/s" in msg and "forecast.allow_speed_repair" in msg
    worst = glitch[-1]  # 650 m/s
    from tasks.ingest.adapters import read_mesh

    m = read_mesh(xr.open_dataset(path))
    assert f"650 m/s at x={m.node_x[worst]:.1f} y={m.node_y[worst]:.1f}" in msg
    assert "900" not in msg  # the glitch outside the region does not concern it


def test_glitches_on_a_step_no_phase_reads_do_not_matter(hecras):
    path, _, _ = hecras
    fc = open_forecast(path, grid=GRID, screen=qc.Screen())
    out, report = qc.validate_forecast(fc, water=WATER, times_needed=_needed(1, 4, 5))
    assert report["implausible"] is None and report["max_speed_m_s"] < 1.5
    assert report["steps_checked"] == ["2026-06-01T01:00:00Z", "2026-06-01T04:00:00Z",
                                       "2026-06-01T05:00:00Z"]


def test_repair_drops_the_glitch_nodes_and_reinterpolates(hecras, mesh, tmp_path):
    path, glitch, far = hecras
    x, y, faces, u, v = mesh
    fc = open_forecast(path, grid=GRID, screen=qc.Screen(repair=True))
    out, report = qc.validate_forecast(fc, water=WATER, times_needed=_needed(3))
    imp = report["implausible"]
    assert imp["repaired"] and imp["gross_range_values"] == 8 and imp["spike_values"] == 0
    assert sorted(p["index"] for p in imp["points"]) == sorted(glitch.tolist())
    assert sorted(p["speed_m_s"] for p in imp["points"]) == GLITCH_SPEEDS
    clean = open_forecast(ugrid_file(tmp_path / "clean.nc", x, y, faces, u, v), grid=GRID)
    X, Y = np.meshgrid(GRID.x, GRID.y)
    truth_u, truth_v = linear(X, Y, 3)
    np.testing.assert_allclose(clean["u"].values[3], truth_u, atol=1e-9)  # the oracle holds
    # cells whose face uses no glitch node are the exact linear field; the others are a convex
    # combination of the surviving nodes' values: within the field's range, never near 300 m/s
    from tasks.ingest.adapters import UgridRegridder, read_mesh

    rg = UgridRegridder(read_mesh(xr.open_dataset(path)), GRID)
    touched = np.asarray(rg.node_weights[:, glitch].sum(axis=1)).ravel().reshape(GRID.shape) > 0
    assert touched.sum() > 8
    np.testing.assert_allclose(out["u"].values[3][~touched], truth_u[~touched], atol=1e-9)
    lo, hi = u[3][np.isin(np.arange(x.size), glitch, invert=True)].min(), 1.3
    assert np.all(out["u"].values[3][touched] >= lo - 1e-9)
    assert np.all(out["u"].values[3][touched] <= hi)
    assert report["max_speed_m_s"] < 1.5


def test_a_moderate_isolated_spike_is_suspect_warned_and_kept_or_refused_if_configured(mesh, tmp_path):
    """QARTOD: a spike is *suspect*, not *fail* (a real 4.5 m/s at a wet/dry front looks like
    one): the run goes on with the value kept and a warning line naming the count and the worst
    place; ``refuse_spikes`` makes it a refusal, like a gross-range fail."""
    x, y, faces, u, v = mesh
    u = u.copy()
    n = int(np.argmin(np.hypot(x - (X0 + 200), y - (Y0 + 150))))
    u[2, n] = 4.2  # below the 5 m/s gross range, 3+ m/s above its neighbours
    path = ugrid_file(tmp_path / "spike.nc", x, y, faces, u, v)
    fc = open_forecast(path, grid=GRID, screen=qc.Screen())
    kept, report = qc.validate_forecast(fc, water=WATER, times_needed=_needed(2))
    imp = report["implausible"]
    assert imp["suspect"] and (imp["gross_range_values"], imp["spike_values"]) == (0, 1)
    np.testing.assert_array_equal(kept["u"].values, fc["u"].values)          # nothing dropped
    (line,) = qc.report_warnings(report)
    speed = float(np.hypot(u[2, n], v[2, n]))
    assert line.startswith("forecast: 1 values on 1 nodes in 1 step(s) are spikes more than "
                           "forecast.spike_m_s = 2.0 m/s above their neighbours (QARTOD suspect; "
                           f"worst {round(speed, 3):g} m/s at x={x[n]:.1f} y={y[n]:.1f}); kept")
    assert "forecast.refuse_spikes: true" in line
    fc = open_forecast(path, grid=GRID, screen=qc.Screen(refuse_spikes=True))
    with pytest.raises(ForecastError, match=r"1 implausible velocity values on 1 nodes .* 0 above "
                                            r"forecast.max_speed_m_s = 5 m/s, 1 spikes more than "
                                            r"forecast.spike_m_s = 2.0 m/s"):
        qc.validate_forecast(fc, water=WATER, times_needed=_needed(2))
    # a raised spike threshold accepts it, and the gross range alone is then the guard
    fc = open_forecast(path, grid=GRID, screen=qc.Screen(spike_m_s=4.0))
    qc.validate_forecast(fc, water=WATER, times_needed=_needed(2))
    # beside a 500 m/s glitch the spike is still seen: the glitch leaves the neighbours' mean
    u[2, n + 1] = 500.0
    path = ugrid_file(tmp_path / "spike2.nc", x, y, faces, u, v)
    fc = open_forecast(path, grid=GRID, screen=qc.Screen(repair=True))
    _, report = qc.validate_forecast(fc, water=WATER, times_needed=_needed(2))
    imp = report["implausible"]
    assert (imp["gross_range_values"], imp["spike_values"]) == (1, 1)
    assert sorted(p["index"] for p in imp["points"]) == [n, n + 1]


def test_gross_range_on_the_grid_catches_an_unscreened_dataset(hecras):
    path, _, _ = hecras
    fc = open_forecast(path, grid=GRID)  # no screening
    with pytest.raises(ForecastError, match=r"speeds above forecast.max_speed_m_s = 5 m/s inside "
                                            r"water in \d+ cells \(max \d+ m/s\)") as err:
        qc.validate_forecast(fc, water=WATER, times_needed=_needed(3))
    import re

    assert 300 < float(re.search(r"\(max (\d+) m/s\)", str(err.value)).group(1)) <= 650


def test_spike_flags_against_brute_force():
    rng = np.random.default_rng(3)
    s = rng.uniform(0.5, 1.5, (2, 5, 6))
    s[0, 2, 3] = 9.0
    s[1, 0, 0] = np.nan
    adj = qc.raster_neighbours(5, 6)
    got = qc.spike_flags(s.reshape(2, -1), adj, 2.0).reshape(s.shape)
    want = np.zeros_like(got)
    for k in range(2):
        for j in range(5):
            for i in range(6):
                nb = [s[k, a, b] for a, b in ((j - 1, i), (j + 1, i), (j, i - 1), (j, i + 1))
                      if 0 <= a < 5 and 0 <= b < 6 and np.isfinite(s[k, a, b])]
                want[k, j, i] = np.isfinite(s[k, j, i]) and bool(nb) and s[k, j, i] - np.mean(nb) > 2.0
    np.testing.assert_array_equal(got, want)
    assert got[0, 2, 3] and got.sum() == 1


# --- SCHISM out2d: no CRS, no units, dry flags -----------------------------------------

@pytest.fixture(scope="module")
def schism(mesh, tmp_path_factory):
    """out2d-like: 1-based connectivity, no crs variable, depthAverageVelX/Y without units,
    dryFlagNode = 1 (velocity 0) on the west third of the mesh for steps 0-2 (a falling tide
    that has not yet wetted the flats), all wet from step 3."""
    x, y, faces, u, v = mesh
    dry = np.zeros(u.shape, dtype=np.float32)
    west = x < X0 + 110
    dry[:3, west] = 1.0
    u, v = u.copy(), v.copy()
    u[dry > 0] = 0.0
    v[dry > 0] = 0.0
    path = ugrid_file(tmp_path_factory.mktemp("schism") / "out2d_1.nc", x, y, faces, u, v,
                      crs=False, units=None, names=("depthAverageVelX", "depthAverageVelY"),
                      start_index=1, topo="SCHISM_hgrid", node_dim="nSCHISM_hgrid_node",
                      extra={"dryFlagNode": (("time", "nSCHISM_hgrid_node"), dry)})
    return path, west


def test_schism_without_crs_or_units_names_the_keys_to_set(schism):
    path, _ = schism
    with pytest.raises(ForecastError, match=rf"{path}: mesh 'SCHISM_hgrid' has no CRS .* none is "
                                            r"configured: set forecast.crs in the region config "
                                            r"\(e.g. EPSG:32610\)"):
        open_forecast(path, grid=GRID)
    with pytest.raises(ForecastError, match=r"no 'units' attribute and none is configured: set "
                                            r"forecast.units in the region config"):
        open_forecast(path, grid=GRID, assume_crs="EPSG:32610", screen=qc.Screen())
    fc = open_forecast(path, grid=GRID, assume_crs="EPSG:32610")  # unscreened: units checked later
    with pytest.raises(ForecastError, match="set forecast.units"):
        qc.validate_forecast(fc, water=WATER, times_needed=_needed(4))


def test_schism_dry_flags_drop_out_and_only_needed_steps_are_checked(schism, mesh):
    path, west = schism
    x, y, faces, u, v = mesh
    settings = _forecast({"crs": "EPSG:32610", "units": "m s-1"})
    fc = open_forecast(path, grid=GRID, **qc.open_options(settings))
    assert fc.attrs["source_dry_flags"] == "dryFlagNode"
    X, Y = np.meshgrid(GRID.x, GRID.y)
    # wet steps: the exact linear field everywhere
    out, report = qc.validate_forecast(fc, water=WATER, times_needed=_needed(3, 4, 5),
                                       **qc.validate_options(settings))
    np.testing.assert_allclose(out["u"].values[4], linear(X, Y, 4)[0], atol=1e-9)
    assert report["nan_water_cells"] == 0
    # dry steps: cells of all-dry faces are NaN (not 0), cells of mixed faces take only the wet
    # nodes (a convex combination of the true field, so never below its minimum: a literal 0
    # would drag them toward zero)
    u1 = fc["u"].values[1]
    all_dry = X < X0 + 100 - 1e-6
    assert np.isnan(u1[all_dry]).all()
    rest = ~np.isnan(u1)
    assert rest.sum() > 0.5 * u1.size
    assert np.all(u1[rest] >= linear(X, Y, 1)[0].min() - 1e-9)
    # a phase that reads a dry step is refused, naming the count and the key
    with pytest.raises(ForecastError, match=r"NaN inside water in \d+ cells \(repair not allowed: "
                                            r"forecast.allow_nan_repair\)"):
        qc.validate_forecast(fc, water=WATER, times_needed=[TIMES.values[2] + np.timedelta64(30, "m")])


def test_configured_variables_and_units(mesh, tmp_path):
    x, y, faces, u, v = mesh
    path = ugrid_file(tmp_path / "odd.nc", x, y, faces, u * 100, v * 100, units=None,
                      names=("vel_e", "vel_n"))
    with pytest.raises(ForecastError, match=r"set forecast.variables: \{u: NAME, v: NAME\}"):
        open_forecast(path, grid=GRID)
    with pytest.raises(ForecastError, match=r"forecast.variables.v = 'vn' is not in the file"):
        open_forecast(path, grid=GRID, variables=("vel_e", "vn"))
    fc = open_forecast(path, grid=GRID, variables=("vel_e", "vel_n"), assume_units="cm/s",
                       screen=qc.Screen())
    out, _ = qc.validate_forecast(fc, water=WATER, times_needed=_needed(0))
    X, Y = np.meshgrid(GRID.x, GRID.y)
    np.testing.assert_allclose(out["u"].values[0], linear(X, Y, 0)[0], atol=1e-9)
    with pytest.raises(ForecastError, match=r"units 'm/s' in the file differ from forecast.units = 'cm/s'"):
        open_forecast(ugrid_file(tmp_path / "ms.nc", x, y, faces, u, v), grid=GRID,
                      assume_units="cm/s")


# --- wrong format ----------------------------------------------------------------------

def test_forcing_the_wrong_format_says_what_the_file_holds(hecras, tmp_path):
    path, _, _ = hecras
    with pytest.raises(ForecastError, match=rf"{path}: forecast.format is 'cf_grid' but the file "
                                            r"holds a UGRID mesh \(topology variable 'mesh2d'.*"
                                            r"set forecast.format: ugrid \(or auto\)"):
        open_forecast(path, grid=GRID, format="cf_grid")
    xs, ys = np.arange(X0, X0 + 400, 20.0), np.arange(Y0, Y0 + 300, 20.0)
    raster = xr.Dataset({"u": (("time", "y", "x"), np.ones((6, ys.size, xs.size)), {"units": "m/s"}),
                         "v": (("time", "y", "x"), np.ones((6, ys.size, xs.size)), {"units": "m/s"})},
                        coords={"time": TIMES, "x": xs, "y": ys})
    raster.to_netcdf(tmp_path / "r.nc")
    with pytest.raises(ForecastError, match=r"forecast.format is 'ugrid' but the file holds a CF "
                                            r"raster .*u\('time', 'y', 'x'\).*set forecast.format: cf_grid"):
        open_forecast(tmp_path / "r.nc", grid=GRID, format="ugrid")


# --- times and coverage ----------------------------------------------------------------

def _utc(h, m=0, day=1):
    return datetime(2026, 6, day, h, m, tzinfo=timezone.utc)


def test_steps_needed_are_the_interpolation_stencils():
    t = TIMES.values
    got = qc.steps_needed(t, [t[2], t[3] + np.timedelta64(20, "m"), t[5]])
    assert got.tolist() == [2, 3, 4, 5]
    with pytest.raises(ForecastError, match="does not cover 1 needed time"):
        qc.steps_needed(t, [t[5] + np.timedelta64(1, "s")])
    phases = [TidePhase("a", _utc(1, 30), _utc(1), _utc(2, 30)), TidePhase("b", _utc(3), _utc(2, 30), _utc(4))]
    need = qc.times_needed(phases, t)
    want = sorted({_utc(1, 30), _utc(1), _utc(2, 30), _utc(2), _utc(3), _utc(4)})
    assert [str(x) for x in need] == [str(np.datetime64(w.replace(tzinfo=None), "ns")) for w in want]


def test_covered_phases_strict_and_partial():
    t = pd.date_range("2026-06-01T12:00", "2026-06-01T18:00", freq="1h").values
    phases = [TidePhase(f"p{k}", _utc(4 * k + 2), _utc(4 * k), _utc(4 * k + 4) if k < 5 else _utc(0, day=2))
              for k in range(6)]
    covered, uncovered = qc.covered_phases(phases, t, allow_partial=True, source="forecast F")
    assert [p.name for p in covered] == ["p3"]  # [12, 16) only; [16, 20) runs past 18:00
    assert [u["phase"] for u in uncovered] == ["p0", "p1", "p2", "p4", "p5"]
    assert uncovered[0]["windows"] == [["2026-06-01T00:00:00Z", "2026-06-01T04:00:00Z"]]
    with pytest.raises(ForecastError, match=r"forecast F covers 2026-06-01T12:00:00Z .. "
                                            r"2026-06-01T18:00:00Z UTC, 5 of 6 tide phases lie "
                                            r"outside it \(UTC windows: p0 \[06-01 00:00, 06-01 04:00\)"
                                            r".*--allow-partial.*forecast.allow_partial_day: true"
                                            r".*build the 1 covered phases"):
        qc.covered_phases(phases, t, allow_partial=False, source="forecast F")
    with pytest.raises(ForecastError, match="none of the 6 tide phases"):
        qc.covered_phases(phases, t[:3], allow_partial=True, source="forecast F")


@pytest.fixture(scope="module")
def embedded(tmp_path_factory):
    """The embedded region (model at 20 m), a full-day synthetic forecast (-2 h .. +26 h) and
    its inputs at 40 m with 8 clock phases: the reference the part-day builds are held to."""
    from tasks.ingest.inputs import build_inputs
    from tasks.ingest.synthetic import write_forecast

    region = RegionConfig.load(default_region_path())
    region = replace(region, synthetic=replace(region.synthetic, model_resolution_m=20.0))
    date = "2026-06-15"  # PDT: local day 07:00Z .. 07:00Z
    full = write_forecast(region, date, tmp_path_factory.mktemp("emb") / "full.nc", resolution=20.0)
    return region, date, full, build_inputs(region, full, date, resolution=40.0, n_phases=8)


def test_partial_day_builds_the_covered_phases(embedded, tmp_path):
    """A 6-hour run starting mid-day: strict refuses naming the windows; allowed, the covered
    phases' flow equals that of a full-day forecast at the same phase times."""
    from tasks.ingest.inputs import build_inputs
    from tasks.ingest.stage import prepare_inputs
    from tasks.ingest.synthetic import write_forecast

    region, date, full, ref = embedded
    part = write_forecast(region, date, tmp_path / "part.nc", resolution=20.0, hours=(11, 19))
    with pytest.raises(ForecastError, match=r"^forecast https://models.example/run12z.nc covers "
                                            r"2026-06-15T18:00:00Z .. 2026-06-16T02:00:00Z UTC, 6 of "
                                            r"8 tide phases lie outside it.*--allow-partial"):
        build_inputs(region, part, date, resolution=40.0, n_phases=8,
                     forecast_source="https://models.example/run12z.nc")
    ds = build_inputs(region, part, date, resolution=40.0, n_phases=8, allow_partial=True)
    assert list(ds["phase"].values) == ["p04", "p05"]  # windows [18Z, 21Z) and [21Z, 24Z)
    assert ds.attrs["phase_rule"] == "clock"
    assert ds.attrs["phase_note"].endswith("uncovered: p00, p01, p02, p03, p06, p07")
    np.testing.assert_array_equal(ds["u"].values, ref["u"].sel(phase=["p04", "p05"]).values)
    report = __import__("json").loads(ds.attrs["forecast_repair"])
    assert [u["phase"] for u in report["uncovered"]] == ["p00", "p01", "p02", "p03", "p06", "p07"]
    allowed = replace(region, forecast=replace(region.forecast, allow_partial_day=True))
    assert allowed.forecast.allow_partial_day
    out = prepare_inputs(str(region.source_path), str(part), date, 40.0, 8, str(tmp_path / "run"),
                         allow_partial=True)
    assert [p["name"] for p in out["phases"]] == ["p04", "p05"]
    assert len(out["forecast_report"]["uncovered"]) == 6
    (line,) = [w for w in out["warnings"] if w.startswith("forecast covers part of the day")]
    assert line.startswith("forecast covers part of the day: 6 tide phase(s) not built (UTC): "
                           "p00 [06-15 07:00, 06-15 10:00), p01 [06-15 10:00, 06-15 13:00)")
    assert line.endswith("p07 [06-16 04:00, 06-16 07:00) (forecast.allow_partial_day / --allow-partial)")


def test_a_forecast_for_another_day_names_the_days_it_covers_and_date(embedded, tmp_path):
    """A forecast of 2026-06-15 (local, PDT) run for 2026-06-20: the message says which whole
    local days it covers and suggests --date, not shorter phases."""
    from tasks.ingest.inputs import build_inputs
    from tasks.ingest.synthetic import write_forecast

    region, date, full, _ = embedded
    long = write_forecast(region, date, tmp_path / "long.nc", resolution=20.0, hours=(-1, 49))
    with pytest.raises(ForecastError, match=r"none of the 8 tide phases of the requested day lies inside it .*"
                                            r"it covers the whole local day\(s\) 2026-06-15, 2026-06-16: "
                                            r"run with --date 2026-06-15$"):
        build_inputs(region, long, "2026-06-20", resolution=40.0, n_phases=8)
    assert qc.covered_days(np.array(["2026-06-15T06:00", "2026-06-16T08:00"], dtype="datetime64[ns]"),
                           "America/Los_Angeles") == ["2026-06-15"]           # 07:00Z .. 07:00Z


# --- config ----------------------------------------------------------------------------

def test_forecast_config_keys_and_errors():
    s = _forecast({"crs": "epsg:32610", "units": "m s-1", "variables": {"u": "depthAverageVelX",
                   "v": "depthAverageVelY"}, "max_speed_m_s": 4, "allow_partial_day": True})
    assert s == ForecastSettings(crs="EPSG:32610", units="m s-1", max_speed_m_s=4.0,
                                 variables=("depthAverageVelX", "depthAverageVelY"),
                                 allow_partial_day=True)
    opts = qc.open_options(s)
    assert opts["screen"] == qc.Screen(4.0, 2.0, False) and opts["assume_crs"] == "EPSG:32610"
    assert qc.validate_options(_forecast({"allow_nan_repair": True, "max_repair_fraction": 0.03})) == {
        "allow_nan_repair": True, "max_repair_fraction": 0.03, "max_speed_m_s": 5.0}
    for bad, key in (({"crs": "nonsense"}, "forecast.crs"), ({"units": "degC"}, "forecast.units"),
                     ({"variables": {"u": "a"}}, "forecast.variables"),
                     ({"max_speed_m_s": 0}, "forecast.max_speed_m_s"),
                     ({"max_repair_fraction": 0.9}, "forecast.max_repair_fraction"),
                     ({"spike_m_s": -1}, "forecast.spike_m_s"),
                     ({"allow_partial_day": "yes"}, "forecast.allow_partial_day"),
                     ({"allow_speed_repair": 1}, "forecast.allow_speed_repair"),
                     ({"typo": 1}, "unknown key 'typo'")):
        with pytest.raises(ValueError, match=key):
            _forecast(bad)


def test_dry_hours_outside_the_phases_do_not_block_the_day(embedded, tmp_path):
    """A wet/dry run whose first two steps (before the operational day) and last steps (after
    it) are dry over part of the water: only the steps the phases read are checked, so the day
    builds, identical to a run without the dry steps; a dry step inside the day is refused."""
    from tasks.ingest.inputs import build_inputs
    from tasks.ingest.tides import day_window

    region, date, clean, ref = embedded
    start, end = day_window(date, region.timezone)
    ds = xr.open_dataset(clean).load()
    t = ds["time"].values
    outside = (t < np.datetime64(start.replace(tzinfo=None))) | (t > np.datetime64(end.replace(tzinfo=None)))
    assert outside.sum() == 4
    half = ds["y"].values > np.median(ds["y"].values)  # the northern half of the water dries out
    wet = ds.copy(deep=True)
    for name in ("u", "v"):
        a = wet[name].values
        a[np.ix_(outside, half, np.ones(a.shape[2], bool))] = np.nan
    wet.to_netcdf(tmp_path / "drying.nc")
    ds.close()
    a = build_inputs(region, tmp_path / "drying.nc", date, resolution=40.0, n_phases=8)
    np.testing.assert_array_equal(a["u"].values, ref["u"].values)
    report = __import__("json").loads(a.attrs["forecast_repair"])
    assert report["nan_water_cells"] == 0 and len(report["steps_checked"]) == 25
    inside = wet.copy(deep=True)
    inside["u"].values[5, half, :] = np.nan  # a step inside the day
    inside.to_netcdf(tmp_path / "dry_inside.nc")
    with pytest.raises(ForecastError, match=r"NaN inside water in \d+ cells .*forecast.allow_nan_repair"):
        build_inputs(region, tmp_path / "dry_inside.nc", date, resolution=40.0, n_phases=8)
