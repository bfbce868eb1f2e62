"""Catalog registration of the assimilation stage's products, with lineage: log chunks (kind
``log_chunk``), rows of the ``fixes`` table (one Parquet file per UTC date and drifter), the
day's CF trajectories (kind ``fixes``, netCDF), rows of the ``velocities`` table and the
analysis (kind ``analysis``, derived from its background forecast and its observations).
The stage's one registration module (``pipeline`` and ``collect`` call it). ``cat`` is the
stage's open ``catalog.Catalog``.

Units: metres (region CRS), m/s, UTC times.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from tasks.assimilate.qc import MISSING


def register_log_chunks(cat, named: list[tuple[str, bytes]], *, region_id: str) -> list[str]:
    """``(file name, bytes)`` chunks -> ``log_chunk`` ids, in one transaction (same bytes, same id)."""
    with cat.batch() as b:
        return [b.register_bytes(data, "log_chunk", suffix=".jsonl", region=region_id, properties={"file": name})
                for name, data in named]


def append_fixes(cat, fixes: pd.DataFrame, *, crs: str, derived_from: list[str], flow_run_id=None) -> list[str]:
    """QC'd fixes -> rows of the ``fixes`` table, one Parquet file per (UTC date, drifter)."""
    ids: list[str] = []
    for _, rows in fixes.groupby("drifter", sort=True):
        ids += cat.append_fixes(rows.reset_index(drop=True), crs=crs, derived_from=derived_from,
                                flow_run_id=flow_run_id)
    return ids


def register_trajectories(cat, path, *, region_id: str, crs: str, start, end, date: str,
                          fixes_ids: list[str]) -> str:
    """The day's CF-1.8 trajectory file of every drifter (kind ``trajectory``: the ``fixes``
    kind is the per-drifter, per-day Parquet rows it is derived from)."""
    return cat.register(path, "trajectory", region=region_id, crs=crs, time_start=start, time_end=end,
                        properties={"format": "CF-1.8 trajectory, contiguous ragged array", "date": date},
                        derived_from=sorted(set(fixes_ids)))


def append_velocities(cat, velocities: pd.DataFrame, *, crs: str, fixes_ids: list[str], date: str,
                      flow_run_id=None) -> list[str]:
    """Passive velocities -> rows of the ``velocities`` table, derived from the fixes rows."""
    if not len(velocities):
        return []
    return cat.append_velocities(velocities, crs=crs, derived_from=sorted(set(fixes_ids)), flow_run_id=flow_run_id,
                                 properties={"analysis_date": date})


def register_analysis(cat, path, *, forecast_path, region_id: str, crs: str, bounds, start, end, date: str,
                      info: dict, velocities_ids: list[str], flow_run_id=None) -> tuple[str, str]:
    """The background forecast and the analysis (kind ``analysis``: n_obs, bank values),
    derived from the forecast (``background``) and the velocities (``observations``); returns
    (forecast id, analysis id)."""
    forecast_id = cat.register(forecast_path, "forecast", region=region_id, crs=crs, bbox=bounds,
                               time_start=start, time_end=end)
    analysis_id = cat.register(path, "analysis", region=region_id, crs=crs, bbox=bounds, time_start=start,
                               time_end=end, flow_run_id=flow_run_id,
                               properties={"analysis_date": date, "n_obs": info.get("n_obs_used", 0),
                                           "bank_values_background": info.get("bank_values_background"),
                                           "bank_values_analysis": info.get("bank_values_analysis")},
                               derived_from=[(forecast_id, "background")] + [(i, "observations") for i in velocities_ids])
    return forecast_id, analysis_id


def register_gateway_chunks(cat, chunks, *, region_id: str) -> list[str]:
    """Collected gateway chunks ``(drifter, properties, accepted bytes)`` -> ``log_chunk`` ids, in one
    transaction (the same accepted bytes give the same id: a rerun registers nothing new)."""
    with cat.batch() as b:
        return [b.register_bytes(data, "log_chunk", suffix=".jsonl", drifter=drifter, region=region_id,
                                 properties=props) for drifter, props, data in chunks]


def append_chunk_fixes(cat, fixes, chunks, *, crs) -> list[str]:
    """Append parsed ``fixes`` (x/y metres in ``crs``) to the catalog's fixes table in one
    transaction: one Parquet asset per UTC date and drifter, each derived from that drifter's
    log chunks (``chunks``: (log_chunk id, gateway info with ``drifter``, body) triples). A
    drifter none of the chunks names (a log whose lines carry another id) is derived from every
    chunk, so each chunk that yielded fixes is linked to them (the exactly-once check)."""
    by_drifter: dict[str, list[str]] = {}
    for cid, info, _ in chunks:
        by_drifter.setdefault(str(info["drifter"]), []).append(cid)
    every = [cid for cid, _, _ in chunks]
    parents = {str(d): by_drifter.get(str(d), every) for d in fixes["drifter"].unique()}
    return cat.append_fixes(_flag_missing(fixes), crs=crs, parents_by_drifter=parents)


def _flag_missing(fixes):
    """QARTOD 9 (missing) on fixes without a position (a GPS with no lock still logs its fix:
    the table keeps it, flagged as the fixes schema requires); every other flag is left to
    ``tasks.assimilate.qc``."""
    out = fixes.copy()
    gone = ~(np.isfinite(out["x"].to_numpy(float)) & np.isfinite(out["y"].to_numpy(float)))
    out.loc[gone, "qc_flag"] = MISSING
    return out
