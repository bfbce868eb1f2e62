"""What a run reports about the policies it built: one row per (path variant, tide phase) with
the numbers of ``tasks.solve.summary.policy_summary``, the tide phases with their windows and
rules, and a Markdown summary whose plots are embedded (a remote Prefect UI cannot open a local
PNG path). Plain functions, usable from notebooks and tests without Prefect.

Units: seconds, m/s, fractions in [0, 1]; times ISO 8601 UTC.
"""

from __future__ import annotations

import base64
import io
from pathlib import Path

from PIL import Image

from tasks.solve.policy import read_policy
from tasks.solve.summary import policy_summary
from tasks.solve.tiled_policy import tiled_policy_summary

# Per-phase fields that tasks.solve.summary may add to a row; printed when present (the
# terminal table shows the first three, the Markdown summary all of them).
PHASE_FIELDS = ("phase_rule", "delta_p95_m_s", "delta_max_m_s", "a_shore_bound_m_s", "b_center_bound_m_s")
PHASE_HEADERS = {"phase_rule": "rule", "delta_p95_m_s": "δ p95 m/s", "delta_max_m_s": "δ max m/s",
                 "a_shore_bound_m_s": "shore bound a m/s", "b_center_bound_m_s": "centre bound b m/s"}
THUMB_PX = 320  # width of an embedded plot, pixels: readable beside a table, ~12 kB of base64 each


JOB_FACTS = ("summary", "checks")  # what a solve job hands on for the report and the checks, not row columns


def row_summary(r: dict) -> dict:
    """``policy_summary`` of one job result: the one its job computed from the dataset in memory
    (``summary``, tasks.solve.jobs.solve_policy_job), else of its file (of a tiled policy's
    folder: counted tile by tile, tasks.solve.tiled_policy.tiled_policy_summary). Why: read back,
    the 24 policies of the junction's 2 m day took ~13 s after the last solve, one at a time."""
    if r.get("summary"):
        return r["summary"]
    return tiled_policy_summary(r["path"]) if r.get("tiled") else policy_summary(read_policy(r["path"]))


def policy_rows(policies: list[dict], phases: list[dict]) -> list[dict]:
    """One row per solved policy: its job result (path, figure, cached, seconds, phase,
    variant), its :func:`row_summary`, and its phase's ``valid_from``/``valid_to``."""
    by_phase = {p["name"]: p for p in phases}
    return [{**{k: v for k, v in r.items() if k not in JOB_FACTS}, **row_summary(r),
             "valid_from": by_phase[r["phase"]]["valid_from"], "valid_to": by_phase[r["phase"]]["valid_to"]}
            for r in policies]


def phase_rows(rows: list[dict]) -> list[dict]:
    """One row per tide phase (first occurrence order): name, window and the PHASE_FIELDS the
    policy rows carry."""
    seen: dict[str, dict] = {}
    for r in rows:
        if r["phase"] not in seen:
            seen[r["phase"]] = {"phase": r["phase"], "valid_from": r["valid_from"], "valid_to": r["valid_to"],
                                **{k: r[k] for k in PHASE_FIELDS if k in r}}
    return list(seen.values())


def window_text(valid_from: str, valid_to: str) -> str:
    """``06-03 07:00-13:00`` from two ISO UTC times (17 characters)."""
    return f"{valid_from[5:16].replace('T', ' ')}-{valid_to[11:16]}"


def thumbnail_data_uri(png: str | Path, width: int = THUMB_PX) -> str:
    """A ``data:image/png;base64,...`` URI of ``png`` scaled to ``width`` pixels and reduced to
    a 64-colour palette (the plots are flat colour maps): a self-contained image a remote
    Markdown viewer shows."""
    with Image.open(png) as im:
        im = im.convert("RGB")
        h = max(1, round(im.height * width / im.width))
        small = im.resize((width, h), Image.Resampling.LANCZOS).quantize(colors=64)
    buf = io.BytesIO()
    small.save(buf, format="PNG", optimize=True)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _num(v, fmt: str) -> str:
    return "" if v is None else format(v, fmt)


def summary_markdown(title: str, built: dict, rows: list[dict], *, max_plots: int = 24) -> str:
    """The run's Markdown summary: source, a row per policy, the tide phases, stage times, and up
    to ``max_plots`` plots embedded as thumbnails (``thumbnail_data_uri``)."""
    t = built["timings"]
    f = built["forecast"]
    lines = [f"# {title}", "",
             f"Region **{built['region_id']}**, day **{built['date']}**, forecast `{f['source']}` "
             f"(sha256 `{f['sha256'][:12]}`).", ""]
    for w in built.get("inputs", {}).get("warnings", []):      # e.g. a path too narrow for the cells
        lines += [f"**Warning:** {w}", ""]
    lines += ["| variant | phase | cached | solve s | danger % | target % | reach centre % |",
              "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['variant']} | {r['phase']} | {'yes' if r['cached'] else 'no'} | {r['seconds']:.1f} | "
                     f"{100 * r['danger_frac']:.1f} | {100 * r['target_frac']:.1f} | "
                     f"{100 * r['reach_center_frac']:.1f} |")
    phases = phase_rows(rows)
    extra = [k for k in PHASE_FIELDS if any(k in p for p in phases)]
    lines += ["", "| phase | valid (UTC) | " + " | ".join(PHASE_HEADERS[k] for k in extra) + (" |" if extra else ""),
              "|---|---|" + "---|" * len(extra)]
    for p in phases:
        cells = [str(p.get(k, "")) if k == "phase_rule" else _num(p.get(k), ".3f") for k in extra]
        lines.append(f"| {p['phase']} | {window_text(p['valid_from'], p['valid_to'])} | "
                     + "".join(c + " | " for c in cells).rstrip())
    lines += ["", "Stage wall times (s): " + ", ".join(f"{k} {v:.1f}" for k, v in t.items()), ""]
    plotted = [r for r in rows if r.get("figure")]   # a tiled policy has none (a network is no one picture)
    if len(plotted) < len(rows):
        lines += [f"{len(rows) - len(plotted)} tiled policies, not plotted: `driftnav catalog map ID --bbox "
                  "XMIN,YMIN,XMAX,YMAX -o FILE.html` draws a box of one.", ""]
    rows = plotted
    for r in rows[:max_plots]:
        lines.append(f"**{r['variant']} {r['phase']}**  ")
        lines.append(f"![{r['variant']} {r['phase']}]({thumbnail_data_uri(r['figure'])})")
        lines.append("")
    if len(rows) > max_plots:
        lines.append(f"{len(rows) - max_plots} more plots in the catalog (kind figure).")
    return "\n".join(lines)


def experiment_figures_markdown(pngs) -> str:
    """A section with the workspace's latest simulation-experiment figures (``driftnav experiment``
    copies them to ``<workspace>/experiments/figures``), as thumbnails; "" when there are none."""
    pngs = [Path(p) for p in pngs]
    if not pngs:
        return ""
    lines = ["", "## Simulation experiments (latest `driftnav experiment` figures)", ""]
    for p in pngs:
        lines += [f"**{p.stem}**  ", f"![{p.stem}]({thumbnail_data_uri(p)})", ""]
    return "\n".join(lines)
