"""The content cache of tiled policies: a rerun of the same day on the tiled path cuts no tile
and solves nothing.

The tile files themselves (tasks.solve.tiles_files.tiles_from_region: rasterised and regridded
window by window, minutes on the 5 m network) are keyed by what the cut reads: the region's
settings, the GIS layers' and the forecast file's bytes, the phase times, resolution, tile,
halo and CUT_VERSION (:func:`tiles_cut_key`). ``cut.json`` beside ``tiles.json`` records the key
and every tile file's SHA-256 (:func:`record_cut`); a rerun with the same key reuses the tiles
when every file is there with those bytes (:func:`reusable_tiles`), and cuts again otherwise
(one ``warning:`` line when the record is there but a file is not).

The whole path keys a policy by what it reads (tasks/solve/jobs.py ``policy_cache_key``); a tiled
policy reads the tile files (each window's masks and the flow of every tide phase) through the
tile index, so its key is SHA-256 over the index's and every tile file's bytes, the tide phase
(name, time, validity, windows), the path variant, the region, the parameters (``method``
included), the phase's window bounds and the solver version. The key is recorded in the
policy's parent ``policy.json`` as ``cache_key`` (:func:`record_key`, after the solve, so a
folder solved before its key was written is solved again, never trusted).

A stored policy is reused when its parent records the key of this run and every tile file the
parent lists exists with the SHA-256 the parent records for it (``cached: True``, seconds 0).
A damaged one (parent unreadable, a tile file missing or changed) is solved again with one
``warning:`` line; one made for other inputs or parameters (another key) is solved again
silently, as the whole path solves a new key. Either way its parent is removed first, so the
folder never looks complete while its tiles are rewritten.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
from pathlib import Path

from catalog.atomic import atomic_output
from catalog.hashing import sha256_file
from tasks.solve import SOLVER_VERSION
from tasks.solve.tiles import INDEX_NAME, TileIndex
from tasks.solve.tiles_files import tile_path
from tasks.vocab import PolicyParams

log = logging.getLogger(__name__)


CUT_VERSION = "cut-1"  # bump when tiles_from_region writes other tiles for the same inputs
CUT_RECORD = "cut.json"


def tiles_cut_key(region, forecast_path: str | Path, phase_times: dict, *, resolution: float | None, tile: int,
                  halo: int) -> str:
    """The content key of a tile cut (tasks.solve.tiles_files.tiles_from_region's arguments):
    SHA-256 over the region's settings (every field of its RegionConfig), the layers file's and
    the forecast file's SHA-256, ``phase_times`` (phase -> UTC time), ``resolution`` (m),
    ``tile``, ``halo`` (cells) and CUT_VERSION."""
    meta = {"version": CUT_VERSION, "region": dataclasses.asdict(region), "layers": sha256_file(region.layers_path),
            "forecast": sha256_file(forecast_path), "phase_times": {str(k): str(v) for k, v in phase_times.items()},
            "resolution": resolution, "tile": int(tile), "halo": int(halo)}
    return hashlib.sha256(json.dumps(meta, sort_keys=True, default=str).encode()).hexdigest()


def reusable_tiles(tiles_dir: str | Path, key: str) -> tuple[TileIndex | None, dict | None, str | None]:
    """``(index, sha, None)`` (``sha``: the tile files' SHA-256 by id, as checked) when the tiles under ``tiles_dir`` were cut for content key ``key``
    (``cut.json``) and every tile file the index lists is there with the SHA-256 recorded;
    else ``(None, None, why)``, ``why`` None where nothing of this key was recorded (first cut, other
    inputs) and a phrase where the record is this key's but the files are not (damaged). The
    record is removed whenever the tiles are not reused, so a re-cut that stops half way is
    never taken for a finished one."""
    record_path = Path(tiles_dir) / CUT_RECORD
    why = None
    try:
        record = json.loads(record_path.read_text())
        if record.get("key") == key:
            index = TileIndex.read(tiles_dir)
            sha = record["sha256"]
            for tid in sorted(index.tiles):
                path = tile_path(tiles_dir, tid)
                if not path.exists():
                    why = f"tile file {path.name} is missing"
                    break
                if sha256_file(path) != sha.get(tid):
                    why = f"tile file {path.name} is not the bytes {CUT_RECORD} records"
                    break
            else:
                return index, sha, None
    except FileNotFoundError:
        pass
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        why = f"{CUT_RECORD} or {INDEX_NAME} is unreadable ({type(exc).__name__})"
    record_path.unlink(missing_ok=True)
    return None, None, why


def record_cut(tiles_dir: str | Path, key: str, index: TileIndex) -> dict:
    """Write ``cut.json`` (atomically): content key ``key`` and every tile file's SHA-256 (by id).
    Returns those SHA-256s."""
    sha = {tid: sha256_file(tile_path(tiles_dir, tid)) for tid in sorted(index.tiles)}
    with atomic_output(Path(tiles_dir) / CUT_RECORD, ".json.part") as tmp:
        Path(tmp).write_text(json.dumps({"key": key, "version": CUT_VERSION, "sha256": sha}, indent=1, sort_keys=True))
    return sha


def tiles_digest(tiles_dir: str | Path, index: TileIndex, tile_sha: dict | None = None) -> str:
    """SHA-256 over the tile index's bytes and every tile file's SHA-256 (by tile id): what every
    policy of the run reads. Computed once per run; ``tile_sha`` (id -> SHA-256) where the run
    has just hashed the files (:func:`record_cut`, :func:`reusable_tiles`)."""
    h = hashlib.sha256(Path(tiles_dir, "tiles.json").read_bytes())
    for tid in sorted(index.tiles):
        sha = tile_sha[tid] if tile_sha is not None else sha256_file(tile_path(tiles_dir, tid))
        h.update(f"{tid}:{sha}\n".encode())
    return h.hexdigest()


def tiled_policy_key(digest: str, *, region_id: str, variant: str, tide_phase, params: PolicyParams,
                     bounds) -> str:
    """The content key of one tiled policy: ``digest`` (:func:`tiles_digest`) with everything
    else that determines its V (see the module docstring)."""
    meta = {"solver_version": SOLVER_VERSION, "tiles": digest, "region_id": region_id, "variant": variant,
            "tide_phase": tide_phase.to_dict(), "params": params.to_dict(), "bounds": bounds.to_dict()}
    return hashlib.sha256(json.dumps(meta, sort_keys=True).encode()).hexdigest()


def policy_problem(folder: str | Path, key: str) -> tuple[str, str | None]:
    """The state of the stored policy in ``folder`` for content key ``key``: ``("sound", None)``,
    ``("absent", None)`` (no parent), ``("stale", None)`` (made for another key, or before keys
    were recorded) or ``("damaged", why)``: the parent unreadable, or a tile file it lists
    missing or not the bytes it records."""
    folder = Path(folder)
    parent_path = folder / "policy.json"
    if not parent_path.exists():
        return "absent", None
    try:
        parent = json.loads(parent_path.read_text())
        stored, maps, tiles, sha = parent.get("cache_key"), parent["maps"], parent["tiles"], parent["sha256"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        return "damaged", f"its policy.json is unreadable ({type(exc).__name__})"
    if stored != key:
        return "stale", None
    for m in maps:
        for tid in tiles:
            path = folder / m / f"tile_{tid}.nc"
            if not path.exists():
                return "damaged", f"tile file {m}/{path.name} is missing"
            if sha256_file(path) != sha.get(m, {}).get(tid):
                return "damaged", f"tile file {m}/{path.name} is not the bytes its policy.json records"
    return "sound", None


def cached_row(folder: str | Path, parent: dict) -> dict:
    """The policy list's row of a reused policy (as solve_tiled_day's rows): seconds 0."""
    return {"path": str(folder), "phase": parent["tide_phase"], "variant": parent["path_variant"], "seconds": 0.0,
            "cached": True, "figure": None, "tiled": True, "runs": parent["runs"]}


def cached_policies(index: TileIndex, tiles_dir: str | Path, policies_dir: str | Path, plan: dict,
                    variants: list[str], *, region_id: str, params: PolicyParams, report=None,
                    tile_sha: dict | None = None) -> dict:
    """The cache filter of a tiled day, before its policies are solved: every (variant, phase)
    of ``variants`` × ``plan`` (phase -> (TidePhase, WindowBounds), tasks.solve.tiled_run.phase_plan)
    keyed, the sound ones read back. Returns ``keys`` ((variant, phase) -> key), ``parents``
    ((variant, phase) -> the reused parent's content), ``rows`` ((variant, phase) -> its row) and
    ``warnings`` (one line per damaged policy, solved again). ``report``: called with one line
    per reused policy. The parent of every policy to solve again is removed here."""
    digest = tiles_digest(tiles_dir, index, tile_sha)
    out: dict = {"keys": {}, "parents": {}, "rows": {}, "warnings": []}
    for v in variants:
        for p, (tide_phase, bounds) in plan.items():
            key = tiled_policy_key(digest, region_id=region_id, variant=v, tide_phase=tide_phase, params=params,
                                   bounds=bounds)
            folder = Path(policies_dir) / v / p
            out["keys"][(v, p)] = key
            state, why = policy_problem(folder, key)
            if state == "sound":
                parent = json.loads((folder / "policy.json").read_text())
                out["parents"][(v, p)] = parent
                out["rows"][(v, p)] = cached_row(folder, parent)
                if report is not None:
                    n = sum(len(parent["tiles"]) for _ in parent["maps"])
                    report(f"policy {v} {p:<11}: cached (key {key[:12]}, {n} tile files verified), 0.0 s")
                continue
            if state == "damaged":
                line = f"cached tiled policy {folder} is damaged ({why}); solving it again"
                log.warning(line)
                out["warnings"].append(line)
            (folder / "policy.json").unlink(missing_ok=True)
    return out


def record_key(folder: str | Path, parent: dict, key: str) -> dict:
    """Write content key ``key`` into the solved policy's ``policy.json`` (atomically, the same
    JSON layout solve_tiled_policy writes) and return the parent with it."""
    parent = {**parent, "cache_key": key}
    with atomic_output(Path(folder) / "policy.json", ".json.part") as tmp:
        Path(tmp).write_text(json.dumps(parent, indent=1, sort_keys=True))
    return parent


def with_cached(cache: dict, parents: list[dict], policies: list[dict], policies_dir: str | Path,
                variants: list[str], plan: dict) -> tuple[list[dict], list[dict]]:
    """After the policies are solved: each solved parent gets its key (:func:`record_key`), and
    the reused ones join the solved ones in the run's order (variant, then phase). Returns
    (parents, rows)."""
    solved = {(r["path_variant"], r["tide_phase"]): (r, row) for r, row in zip(parents, policies)}
    out_parents, out_rows = [], []
    for v in variants:
        for p in plan:
            if (v, p) in cache["parents"]:
                out_parents.append(cache["parents"][(v, p)])
                out_rows.append(cache["rows"][(v, p)])
            elif (v, p) in solved:
                r, row = solved[(v, p)]
                out_parents.append(record_key(Path(policies_dir) / v / p, r, cache["keys"][(v, p)]))
                out_rows.append(row)
    return out_parents, out_rows


__all__ = ["CUT_RECORD", "CUT_VERSION", "cached_policies", "cached_row", "policy_problem", "record_cut",
           "record_key", "reusable_tiles", "tiled_policy_key", "tiles_cut_key", "tiles_digest", "with_cached"]
