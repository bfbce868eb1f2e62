"""A region's policies solved tile by tile (tasks/solve/tiled.py) and stored per tile.

For each path variant and tide phase (one *policy*), V_shore and V_center are solved as
tasks.solve.policy.build_policy solves them (V_shore: ā = the window bound of a_shore, b̄ = 0, no
avoid set; V_center: ā = a_center, b̄ = the window bound of b_center, through water only unless
``paper_mode``), on the tiles of one tile folder. Stored as one file per tile × map under the
policy's folder, beside a parent ``policy.json``::

    <out>/<variant>/<phase>/policy.json            the parent: region, variant, phase, params,
                                                   bounds, tile size and halo, the tiles, the
                                                   policy's attributes (``attrs``), each tile
                                                   file's SHA-256 (``sha256``: map -> id -> hex)
    <out>/<variant>/<phase>/<map>/tile_<id>.nc     the tile's core ([iy, ix], y up): V (s) and
                                                   what the map needs beside it

``map`` is ``v_shore`` (with ``t_shore`` and ``water``) or ``v_center`` (with ``bearing``,
compass degrees, and ``t_center``, ``avoid``): the tiles of a window together hold every variable
of a whole policy (catalog/tiled.py reads them back so). The bearing of a core is computed on the
core grown by one cell from its neighbours' cores, so it equals the bearing of the assembled V.
Written atomically; no wall-clock time in a file, so a rerun writes the same bytes.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import netCDF4
import numpy as np
import xarray as xr

from catalog.atomic import atomic_output
from catalog.hashing import sha256_file
from catalog.ncio import NETCDF_LOCK
from catalog.tiled import cell_window, mosaic
from tasks.grid import Grid
from tasks.solve.bearing import bearing
from hardware.regions import controller_masks, path_water
from tasks.solve.policy import map_problems, policy_attributes
from tasks.solve.summary import attribute_summary
from tasks.solve.tiled import TiledMap, tiled_mttr
from tasks.solve.tiled_sweep import DEFAULT_MAPS_AT_ONCE, tiled_sweeps
from tasks.solve.tiles import TileIndex
from tasks.solve.tiles_files import read_tile
from tasks.solve.window import WindowBounds
from tasks.vocab import PolicyParams, TidePhase

MAPS = ("v_shore", "v_center")


def policy_maps(folder: str, variant: str, phase: str, params: PolicyParams, bounds: WindowBounds) -> dict:
    """The two :class:`TiledMap` of one policy (as build_policy solves them): map name -> map."""
    problems = map_problems(t_shore=f"t_shore_{variant}", t_center=f"t_center_{variant}",
                            avoid=f"avoid_{variant}", params=params, bounds=bounds)
    return {name: TiledMap(str(folder), target, phase, accuracy=params.accuracy, **kw)
            for name, (target, kw) in problems.items()}


def write_core(index: TileIndex, tile_id: str, name: str, V: np.ndarray, path: Path, attrs: dict,
               extra: dict | None = None) -> Path:
    """One tile's core V (s, ``[iy, ix]``) as netCDF (zlib) on the core's cell centres (metres);
    ``extra``: more core arrays, name -> array (bool masks stored uint8, ``bearing`` degrees)."""
    t = index.tiles[tile_id]
    cy0, cy1, cx0, cx1 = t.core
    g = index.grid
    y = g.y0 + (np.arange(cy0, cy1) + 0.5) * g.dy
    x = g.x0 + (np.arange(cx0, cx1) + 0.5) * g.dx
    data = {name: (("y", "x"), np.asarray(V, dtype=np.float64),
                   {"units": "s", "comment": "inf: not reached within the horizon"})}
    for n, a in (extra or {}).items():
        a = np.asarray(a)
        data[n] = (("y", "x"), a.astype(np.uint8)) if a.dtype == bool else (("y", "x"), a.astype(np.float64),
                                                                              {"units": "degree"})
    ds = xr.Dataset(data,
                    coords={"y": ("y", y, {"units": "m"}), "x": ("x", x, {"units": "m"})},
                    attrs={**attrs, "tile_id": tile_id, "tile_core": json.dumps(list(t.core)),
                           "crs": str(g.crs)})
    path.parent.mkdir(parents=True, exist_ok=True)
    with NETCDF_LOCK, atomic_output(path, ".nc.part") as tmp:
        # compressed as whole policies are (tasks.solve.policy.write_policy): a tile is mostly land
        ds.to_netcdf(tmp, engine="netcdf4", encoding={n: {"zlib": True, "complevel": 4, "shuffle": True}
                                                      for n in ds.data_vars})
    return path


def ringed(index: TileIndex, tile_id: str, cores: dict, ring: int = 1) -> tuple[np.ndarray, tuple]:
    """The core of ``tile_id`` grown by ``ring`` cells (clipped to the grid) from the cores of
    ``cores`` (its own and its neighbours'; inf where no tile is), and the core as slices of it."""
    cy0, cy1, cx0, cx1 = index.tiles[tile_id].core
    g = index.grid
    win = (max(0, cy0 - ring), min(g.ny, cy1 + ring), max(0, cx0 - ring), min(g.nx, cx1 + ring))
    near = {t: index.tiles[t].core for t in (tile_id, *index.tiles[tile_id].neighbours) if t in cores}
    a = mosaic(near, win, lambda t: cores[t], "v_center")
    return a, (slice(cy0 - win[0], cy1 - win[0]), slice(cx0 - win[2], cx1 - win[2]))


def core_masks(index: TileIndex, folder, tile_id: str, names: dict) -> dict:
    """Masks of a tile's core from its tile file: ``names`` stored name -> file variable."""
    win = read_tile(folder, tile_id, list(names.values()))
    core = index.tiles[tile_id].core_in_window
    return {n: win[v][core] for n, v in names.items()}


def solve_tiled_policy(index: TileIndex, folder: str | Path, out: str | Path, *, region_id: str, variant: str,
                       phase: str, params: PolicyParams, bounds: WindowBounds, client,
                       tide_phase: TidePhase | None = None) -> dict:
    """Solve one policy's two maps on the tiles of ``folder`` over ``client`` and write them
    under ``out/<variant>/<phase>/`` (the parent ``policy.json`` last, so a policy folder with
    one is complete). ``tide_phase``: the phase's windows, for the policy's attributes (the
    parent's ``attrs``, as a whole policy carries them). Returns the parent's content plus per
    map the run's steps, rounds and tasks and the reachable water cells. ``policy.method`` picks
    the solver: the level set's rounds (tasks/solve/tiled.py) or the stationary sweep's Schwarz
    iteration (tasks/solve/tiled_sweep.py; ``steps`` None; its two maps side by side)."""
    one = {"variant": variant, "phase": phase, "bounds": bounds, "tide_phase": tide_phase}
    for _, parent, _ in solve_tiled_policies(index, folder, out, region_id=region_id, policies=[one], params=params,
                                             client=client):
        return parent
    raise AssertionError("solve_tiled_policies yielded no policy")  # unreachable: one policy in, one out


def solve_tiled_policies(index: TileIndex, folder: str | Path, out: str | Path, *, region_id: str, policies: list,
                         params: PolicyParams, client, at_once: int = DEFAULT_MAPS_AT_ONCE):
    """:func:`solve_tiled_policy` of every policy of ``policies`` (dicts of ``variant``,
    ``phase``, ``bounds``, ``tide_phase``), their maps solved ``at_once`` side by side when
    ``policy.method`` is sweep (tasks.solve.tiled_sweep.tiled_sweeps: the maps of a phase read
    each tile file once; each map's V is the one it gets alone), else one at a time. Each map's
    tiles are written as it finishes, a policy's parent when both its maps are. Yields
    (position in ``policies``, the parent's content, seconds from its first map's start to its
    parent written: side by side, these overlap) as each policy completes."""
    maps, owner = [], []
    for k, pol in enumerate(policies):
        for name, m in policy_maps(str(folder), pol["variant"], pol["phase"], params, pol["bounds"]).items():
            maps.append(m)
            owner.append((k, name))
    if params.method == "sweep":
        solved = tiled_sweeps(index, maps, client, at_once=at_once)
    else:
        solved = _one_at_a_time(index, maps, client)
    runs: dict = {k: {} for k in range(len(policies))}
    files: dict = {k: {} for k in range(len(policies))}
    first: dict = {}
    for j, r in solved:
        k, name = owner[j]
        pol = policies[k]
        first[k] = min(first.get(k, r["start_s"]), r["start_s"])
        files[k][name], runs[k][name] = _write_map(index, folder, Path(out) / pol["variant"] / pol["phase"], name, r,
                                                   {"region_id": region_id, "path_variant": pol["variant"],
                                                    "tide_phase": pol["phase"]}, pol["variant"])
        if len(runs[k]) == len(MAPS):
            parent = _write_parent(index, Path(out), region_id, pol, params, runs.pop(k), files.pop(k))
            yield k, parent, time.perf_counter() - first[k]


def _one_at_a_time(index: TileIndex, maps: list, client):
    for j, m in enumerate(maps):
        t0 = time.perf_counter()
        r = tiled_mttr(index, m, client)
        r["start_s"] = t0
        yield j, r


def _write_map(index: TileIndex, folder, base: Path, name: str, r: dict, attrs: dict, variant: str):
    """One solved map's tile files under ``base/<name>/``: (tile id -> SHA-256, its run's summary)."""
    masks = {"v_shore": {"t_shore": f"t_shore_{variant}", "water": "water"},
             "v_center": {"t_center": f"t_center_{variant}", "avoid": f"avoid_{variant}"}}[name]
    spacing = index.grid.spacing
    files = {}
    for tid, V in r["V"].items():
        extra = core_masks(index, folder, tid, masks)
        if name == "v_center":
            a, core = ringed(index, tid, r["V"])
            extra = {"bearing": bearing(a, spacing)[core], **extra}
        path = write_core(index, tid, name, V, base / name / f"tile_{tid}.nc", {**attrs, "map": name}, extra)
        files[tid] = sha256_file(path)
    run = {"steps": r["steps"], "rounds": r["rounds"], "tasks": r["tasks"],
           "reached_cells": int(sum(np.count_nonzero(np.isfinite(V)) for V in r["V"].values()))}
    return files, run


def _write_parent(index: TileIndex, out: Path, region_id: str, pol: dict, params: PolicyParams, runs: dict,
                  files: dict) -> dict:
    variant, phase = pol["variant"], pol["phase"]
    base = out / variant / phase
    parent = {"region_id": region_id, "path_variant": variant, "tide_phase": phase,
              "params": {k: getattr(params, k) for k in ("a_shore", "a_center", "b_center", "horizon_shore_s",
                                                          "horizon_center_s", "accuracy", "paper_mode")},
              "bounds": pol["bounds"].to_dict(), "grid": index.grid.to_attrs(), "tile": index.tile,
              "halo": index.halo, "maps": list(MAPS), "tiles": sorted(index.tiles),
              "cores": {tid: list(index.tiles[tid].core) for tid in sorted(index.tiles)},
              "runs": {n: runs[n] for n in MAPS}, "sha256": {n: files[n] for n in MAPS}}
    if pol.get("tide_phase") is not None:
        parent["attrs"] = policy_attributes(params=params, tide_phase=pol["tide_phase"], path_variant=variant,
                                            region_id=region_id, bounds=pol["bounds"])
    with atomic_output(base / "policy.json", ".json.part") as tmp:
        Path(tmp).write_text(json.dumps(parent, indent=1, sort_keys=True))
    return parent


def read_tiled_map(out: str | Path, variant: str, phase: str, name: str) -> dict:
    """``{tile id: core V (s)}`` of one stored map (the parent must exist: a complete policy)."""
    base = Path(out) / variant / phase
    if not (base / "policy.json").exists():
        raise ValueError(f"no tiled policy at {base} (policy.json missing): solve it first")
    parent = json.loads((base / "policy.json").read_text())
    cores = {}
    for tid in parent["tiles"]:
        cores[tid] = read_core(base / name / f"tile_{tid}.nc", [name])[0].astype(np.float64)
    return cores


def read_core(path: str | Path, names) -> list[np.ndarray]:
    """Arrays ``names`` of one policy tile file (tiled_policy.write_core: V float64 s, masks
    uint8), raw: netCDF4 directly, without xarray's decoding (a few ms a file instead of tens;
    the files hold no scale, offset or fill to decode)."""
    with NETCDF_LOCK, netCDF4.Dataset(path) as ds:
        ds.set_auto_mask(False)
        return [np.asarray(ds[n][:]) for n in names]


def tiled_policy_summary(folder: str | Path) -> dict:
    """:func:`tasks.solve.summary.policy_summary` of a stored tiled policy (its folder
    ``<out>/<variant>/<phase>/``), counted tile by tile over the cores, never the whole grid:
    shares of the water (not in the avoid set) in D and L (SPEC §6, the parent's thresholds),
    with finite V_center and with a bearing, the largest finite V_center (s), and the phase's
    rule, δ and bounds from the parent's ``attrs``. Cells of no tile hold no water (docs/tiles.md)
    and count as the avoid set, as land does in a whole policy."""
    base = Path(folder)
    if not (base / "policy.json").exists():
        raise ValueError(f"no tiled policy at {base} (policy.json missing): solve it first")
    parent = json.loads((base / "policy.json").read_text())
    attrs = parent.get("attrs", {})
    n = danger = target = finite = with_bearing = 0
    vmax = -np.inf
    for tid in parent["tiles"]:
        vs, t_shore = read_core(base / "v_shore" / f"tile_{tid}.nc", ["v_shore", "t_shore"])
        vc, avoid, brg = read_core(base / "v_center" / f"tile_{tid}.nc", ["v_center", "avoid", "bearing"])
        t_shore, avoid = t_shore.astype(bool), avoid.astype(bool)
        water = ~avoid
        r = controller_masks(vs, vc, path_water(t_shore, avoid), v_shore_threshold_s=float(attrs["v_shore_threshold_s"]),
                             v_center_threshold_s=float(attrs["v_center_threshold_s"]))
        fin = np.isfinite(vc) & water
        n += int(water.sum())
        danger += int((r.danger & water).sum())
        target += int((r.target & water).sum())
        finite += int(fin.sum())
        with_bearing += int((np.isfinite(brg) & water).sum())
        if fin.any():
            vmax = max(vmax, float(vc[fin].max()))
    d = max(n, 1)
    return {"water_cells": n, "danger_frac": danger / d, "target_frac": target / d, "reach_center_frac": finite / d,
            "bearing_frac": with_bearing / d, "v_center_max_s": vmax if finite else float("inf"),
            **attribute_summary(attrs)}


def read_tiled_bbox(out: str | Path, variant: str, phase: str, name: str, bbox) -> xr.DataArray:
    """One stored map on the cells whose centres lie in ``bbox`` = (xmin, ymin, xmax, ymax),
    metres of the grid's CRS: ``[iy, ix]`` (y up) with ``y``/``x`` cell centres; only the tiles
    whose core meets the box are read, cells of no tile are inf (never reached). What a reach's
    file or a map of one area needs without the whole grid."""
    base = Path(out) / variant / phase
    if not (base / "policy.json").exists():
        raise ValueError(f"no tiled policy at {base} (policy.json missing): solve it first")
    parent = json.loads((base / "policy.json").read_text())
    g = Grid.from_attrs(parent["grid"])
    try:
        iy0, iy1, ix0, ix1 = cell_window(parent["grid"], bbox)
    except ValueError as exc:
        raise ValueError(f"{exc} ({base})") from None

    def load(tid):
        with NETCDF_LOCK, xr.open_dataset(base / name / f"tile_{tid}.nc", engine="netcdf4") as ds:
            return ds[name].values

    V = mosaic(parent["cores"], (iy0, iy1, ix0, ix1), load, name)
    y = g.y0 + (np.arange(iy0, iy1) + 0.5) * g.dy
    x = g.x0 + (np.arange(ix0, ix1) + 0.5) * g.dx
    return xr.DataArray(V, dims=("y", "x"), coords={"y": y, "x": x}, name=name, attrs={"units": "s"})


__all__ = ["MAPS", "core_masks", "policy_maps", "read_tiled_bbox", "read_tiled_map", "read_core", "ringed", "solve_tiled_policies", "solve_tiled_policy",
           "tiled_policy_summary", "write_core"]
