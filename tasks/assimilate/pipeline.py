"""Steps 1-5 of one day's assimilation as one plain function (the Prefect flow wraps it).

logs (collected ``log_chunk`` assets, or log files) -> parse -> QC -> fixes table -> passive
velocities (table, lineage to the fixes) -> superobservations -> 3D-Var analysis against the
day's forecast -> analysis file (forecast format) registered as kind ``analysis`` with lineage to
the velocities and the forecast.

Exactly once, as collect: a log file is registered as a ``log_chunk`` (same bytes, same id), and
its fixes are appended only if no ``fixes`` asset derives from that chunk yet; chunks collected
from the gateway already have their fixes rows (collect appends them) and are not appended
again. Everything refused is counted by reason in the result (``quarantined``), never dropped.

Units: metres (region CRS), m/s, UTC.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from catalog.hashing import sha256_file
from tasks.assimilate.analysis import AnalysisSettings, analyse
from tasks.assimilate.collect import chunks_with_fixes
from tasks.assimilate.feedback import read_forecast_arrays, write_analysis
from tasks.assimilate.gate import gate_attrs
from tasks.assimilate.parse import parse_logs
from tasks.assimilate.passive import PassiveSettings, passive_velocities, superobs
from tasks.assimilate.qc import QcSettings, qc_fixes, summary as qc_summary
from tasks.assimilate.register import (append_fixes, append_velocities, register_analysis, register_log_chunks,
                                       register_trajectories)
from tasks.assimilate.trajectory import write_trajectories
from tasks.ingest.region import region_grid
from tasks.ingest.stage import as_region
from tasks.ingest.tides import day_window, region_phases


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


@dataclass(frozen=True)
class AssimilateSettings:
    """Settings of every step; ``superobs_block``: velocities per superobservation (15 = 30 s
    of 2 s fixes)."""

    qc: QcSettings = field(default_factory=QcSettings)
    passive: PassiveSettings = field(default_factory=PassiveSettings)
    analysis: AnalysisSettings = field(default_factory=AnalysisSettings)
    superobs_block: int = 15


def log_files(paths) -> list[Path]:
    """Log files under ``paths`` (files, or folders searched for ``*.jsonl``), sorted."""
    out = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            out += sorted(q for q in p.rglob("*.jsonl") if q.is_file())
        elif p.is_file():
            out.append(p)
        else:
            raise ValueError(f"log path {str(p)!r} does not exist (--logs takes log files or folders of *.jsonl)")
    return out


class EmptyDayError(ValueError):
    """The day has no fixes: nothing to assimilate (the message names --date and collect)."""


def day_phases(region, date) -> list[dict]:
    """The configured tide phases of local day ``date`` as dicts (name, ISO UTC valid_from/to)."""
    return [{"name": p.name, "valid_from": p.valid_from.isoformat(), "valid_to": p.valid_to.isoformat()}
            for p in region_phases(region, date, None)]


def _day_phases(region, date, phases=None):
    return phases if phases is not None else day_phases(region, date)


def fixes_in_window(fixes: pd.DataFrame, start, end) -> pd.DataFrame:
    t = fixes["time"]
    return fixes[(t >= pd.Timestamp(start)) & (t < pd.Timestamp(end))].reset_index(drop=True)


def assimilate_day(*, region_path, date: str, catalog_root, out_dir, forecast_path, logs=None,
                   known_drifters=None, settings: AssimilateSettings | None = None,
                   flow_run_id: str | None = None, now=None, grid=None, model_grid=None,
                   phases: list[dict] | None = None) -> dict:
    """Run steps 1-5 for local day ``date`` of the region (see the module docstring).

    ``region_path``: the flow's loaded RegionConfig (or a config path). ``logs``: log
    files/folders; None = the catalog's ``log_chunk`` assets of the region. ``forecast_path``:
    the day's forecast file (the background). ``grid`` (the region's solve grid),
    ``model_grid`` (the forecast's, ``feedback.model_grid_of``) and ``phases`` (the day's tide
    phases, dicts with ISO UTC ``valid_from``/``valid_to``): what the flow already built, so
    that nothing is rebuilt here; None = built here. A day without fixes raises
    EmptyDayError before anything is registered. Returns counts (``qc``: the day's fixes only),
    ids, paths."""
    from catalog import Catalog  # DuckDB and the store, loaded when a day is assimilated

    s = settings or AssimilateSettings()
    region = as_region(region_path)
    cat = Catalog(catalog_root)
    start, end = day_window(date, region.timezone)
    bounds = (grid or region_grid(region)).bounds

    # Registration: tasks.assimilate.register (the stage's one registration module).
    # 1. sources: the logs' bytes (a file repeated byte for byte is one chunk, parsed once)
    repeated: list[dict] = []
    if logs is not None:
        files = log_files(logs)
        if not files:
            raise ValueError(f"no *.jsonl log files under {[str(p) for p in logs]} (--logs)")
        by_sha: dict[str, tuple[str, bytes]] = {}
        for f in files:
            data = f.read_bytes()
            h = sha256_bytes(data)
            if h in by_sha:
                repeated.append({"file": str(f), "same_as": by_sha[h][0], "lines": data.count(b"\n")})
            else:
                by_sha[h] = (f.name, data)
        named = list(by_sha.values())
    else:
        rows = cat.search(kind="log_chunk", region=region.region_id)
        sources = {r["id"]: (r["id"], cat.store.read_verified(r["uri"], r["sha256"], what=r["id"])) for _, r in rows.iterrows()}
        named = list(sources.values())
    if not named:
        raise ValueError(f"no logs for region {region.region_id!r}: collect them first (driftnav collect) or pass --logs")

    # 2. parse and QC; a day without fixes is refused here, before anything is registered
    parsed = parse_logs(named, region=region, known_drifters=known_drifters)
    qcd = qc_fixes(parsed.fixes, region_bounds=bounds, now=now, settings=s.qc)
    day = fixes_in_window(qcd, start, end)
    if not len(day):
        raise EmptyDayError(f"no fixes on {date} ({region.timezone}) in {len(named)} log chunk(s) of region "
                            f"{region.region_id!r}: nothing assimilated or registered; check --date, or collect "
                            "the day's logs first (driftnav collect) or pass --logs")

    # 3. the chunks registered once, their fixes appended once
    if logs is not None:
        sources = dict(zip(register_log_chunks(cat, named, region_id=region.region_id), named))
    have = chunks_with_fixes(cat, list(sources))
    new = [cid for cid in sources if cid not in have]
    fixes_ids = _fixes_of(cat, list(have))
    if new:
        parsed_new = parse_logs([sources[c] for c in new], region=region, known_drifters=known_drifters)
        if len(parsed_new.fixes):
            q_new = qc_fixes(parsed_new.fixes, region_bounds=bounds, now=now, settings=s.qc)
            fixes_ids += append_fixes(cat, q_new, crs=region.crs, derived_from=new, flow_run_id=flow_run_id)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    traj_path = write_trajectories(day, out / f"trajectories_{region.region_id}_{date}.nc", crs=region.crs,
                                   attrs={"region_id": region.region_id, "date": date})
    traj_id = register_trajectories(cat, traj_path, region_id=region.region_id, crs=region.crs, start=start,
                                    end=end, date=date, fixes_ids=fixes_ids)

    # 3. passive velocities of the day
    pv = passive_velocities(day, settings=s.passive, phases=_day_phases(region, date, phases))
    vel_ids = append_velocities(cat, pv.velocities, crs=region.crs, fixes_ids=fixes_ids, date=date,
                                flow_run_id=flow_run_id)
    obs = superobs(pv.velocities, block=s.superobs_block)

    # 4. analysis against the day's forecast
    grid, times, u_b, v_b = read_forecast_arrays(forecast_path, region, model_grid)
    an = analyse(u_b, v_b, times, grid, obs, settings=s.analysis)
    an.info.update({"velocities": int(len(pv.velocities)), "superobs": int(len(obs))})
    fc_sha = sha256_file(forecast_path)
    path = out / f"analysis_{region.region_id}_{date}_{fc_sha[:8]}_{_obs_key(obs)}.nc"
    write_analysis(path, an, u_b, v_b, grid, region_id=region.region_id, date=date,
                   attrs={"forecast_sha256": fc_sha, "velocities_ids": json.dumps(vel_ids), **gate_attrs(an.info)})

    # 5. register with lineage
    forecast_id, analysis_id = register_analysis(cat, path, forecast_path=forecast_path, region_id=region.region_id,
                                                 crs=region.crs, bounds=grid.bounds, start=start, end=end, date=date,
                                                 info=an.info, velocities_ids=vel_ids, flow_run_id=flow_run_id)
    reasons = parsed.quarantined["reason"].value_counts().to_dict()
    return {"region_id": region.region_id, "date": date, "log_chunks": len(sources), "new_chunks": len(new),
            "repeated_chunks": repeated,
            "lines": int(len(parsed.fixes) + len(parsed.quarantined)), "fixes": int(len(parsed.fixes)),
            "fixes_of_day": int(len(day)), "quarantined": int(len(parsed.quarantined)),
            "quarantine_reasons": {str(k): int(v) for k, v in reasons.items()},
            "qc": qc_summary(day), "qc_all_dates": qc_summary(qcd), "passive": pv.report, "velocities": int(len(pv.velocities)),
            "superobs": int(len(obs)), "analysis": an.info, "analysis_path": str(path),
            "trajectories_path": str(traj_path),
            "ids": {"log_chunks": list(sources), "fixes": sorted(set(fixes_ids)), "velocities": vel_ids,
                    "forecast": forecast_id, "analysis": analysis_id, "trajectories": traj_id}}


def _obs_key(obs: pd.DataFrame) -> str:
    h = hashlib.sha256(pd.util.hash_pandas_object(obs[["x", "y", "u", "v"]], index=False).to_numpy().tobytes()
                       if len(obs) else b"none")
    return h.hexdigest()[:8]



def _fixes_of(cat, chunk_ids) -> list[str]:
    if not chunk_ids:
        return []
    marks = ",".join("?" * len(chunk_ids))
    df = cat.sql(f"SELECT DISTINCT l.asset_id FROM lineage l JOIN assets a ON a.id = l.asset_id "
                 f"WHERE a.kind = 'fixes' AND l.parent_id IN ({marks})", list(chunk_ids))
    return sorted(df["asset_id"])
