"""The tables ``driftnav daily|mission|demo`` print: one row per policy, then one row per tide
phase, each narrower than 80 columns (a terminal window or a log viewer cuts wider ones).

Rows come from ``tasks.report.policy_rows``. Per-phase fields are printed when the rows carry
them (``tasks.report.PHASE_FIELDS``: ``phase_rule``, ``delta_p95_m_s``, ``delta_max_m_s``), in
the phase table, since they belong to the phase, not to a (variant, phase) pair.
"""

from __future__ import annotations

import sys

from rich import box
from rich.console import Console
from rich.table import Table

from tasks.report import phase_rows, window_text

WIDTH = 80
PHASE_COLUMNS = {"phase_rule": ("rule", "left", "{}"), "delta_p95_m_s": ("δ p95 m/s", "right", "{:.3f}"),
                 "delta_max_m_s": ("δ max m/s", "right", "{:.3f}")}


def console_for_stdout() -> Console:
    """The terminal's width on a terminal, else 80 columns (pipes, logs, CI)."""
    return Console() if sys.stdout.isatty() else Console(width=WIDTH)


def policy_table(rows: list[dict], title: str) -> Table:
    t = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False)
    for col in ("variant", "phase", "cached", "solve s", "danger %", "target %", "reach %"):
        t.add_column(col, justify="left" if col in ("variant", "phase") else "right", no_wrap=True)
    for r in rows:
        t.add_row(r["variant"], r["phase"], "yes" if r["cached"] else "no", f"{r['seconds']:.1f}",
                  f"{100 * r['danger_frac']:.1f}", f"{100 * r['target_frac']:.1f}",
                  f"{100 * r['reach_center_frac']:.1f}")
    return t


def phase_table(rows: list[dict]) -> Table:
    phases = phase_rows(rows)
    extra = [k for k in PHASE_COLUMNS if any(k in p for p in phases)]
    t = Table(title="tide phases", title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False)
    t.add_column("phase", no_wrap=True)
    t.add_column("valid (UTC)", no_wrap=True)
    for k in extra:
        t.add_column(PHASE_COLUMNS[k][0], justify=PHASE_COLUMNS[k][1], no_wrap=True)
    for p in phases:
        t.add_row(p["phase"], window_text(p["valid_from"], p["valid_to"]),
                  *("" if p.get(k) is None else PHASE_COLUMNS[k][2].format(p[k]) for k in extra))
    return t


def print_summary(result: dict, title: str, console: Console | None = None) -> None:
    """Both tables, what the percentages mean, and the stage wall times (seconds)."""
    console = console or console_for_stdout()
    console.print(policy_table(result["rows"], title))
    console.print(phase_table(result["rows"]))
    console.print("danger/target %: share of water cells in the controller's D / L regions (SPEC §6); "
                  "reach %: water cells that can reach the centre (V_center finite).")
    console.print("stage wall times (s): " + ", ".join(f"{k} {v:.1f}" for k, v in result["timings"].items()))
    for w in result.get("warnings", []):            # one line each on stderr, not wrapped by the console
        print(f"warning: {w}", file=sys.stderr)
