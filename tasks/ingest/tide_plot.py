"""A picture of the tide phases: the along-channel signal over one or more days with every phase
window shaded by its stage, the representative times marked, and each window's headway
s = ā − b̄ − δ_max below. Reads only inputs datasets (``tasks.ingest.inputs.build_inputs``), so
the figure shows exactly what the solver got. Times are drawn in the region's local time.
"""

from __future__ import annotations

import json
from datetime import datetime
from pathlib import Path
from zoneinfo import ZoneInfo

import numpy as np

STAGE_COLOURS = {"flood": "#6baed6", "ebb": "#fdae6b", "hwslack": "#969696", "lwslack": "#d9d9d9",
                 "slack": "#bdbdbd", "tide": "#e5f5e0"}


def _stage(name: str) -> str:
    base = name.split("-")[0].rstrip("0123456789")
    return base if base in STAGE_COLOURS else "tide"


def plot_tide_phases(inputs_list, path, *, a_center: float, b_center: float, title: str | None = None) -> Path:
    """Write a PNG of the phases of each inputs dataset in ``inputs_list`` (consecutive days).
    ``a_center``/``b_center`` (m/s) give the headway line. Returns ``path``."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    tz = ZoneInfo(str(inputs_list[0].attrs.get("timezone", "UTC")))
    to_local = lambda t: datetime.fromisoformat(str(t)).astimezone(tz).replace(tzinfo=None)  # noqa: E731
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(13, 6.2), sharex=True, gridspec_kw={"height_ratios": [3, 1.3]})
    section = ""
    for ds in inputs_list:
        phases = json.loads(ds.attrs["tide_phases"])
        dmax = dict(zip([str(p) for p in ds["phase"].values], ds["delta_max"].values.astype(float)))
        for p in phases:
            wins = p.get("windows", [[p["valid_from"], p["valid_to"]]])
            colour = STAGE_COLOURS[_stage(p["name"])]
            for a, b in wins:
                la, lb = to_local(a), to_local(b)
                ax.axvspan(la, lb, color=colour, alpha=0.55, lw=0)
                ax.axvline(la, color="white", lw=0.6)
                ax.text(la + (lb - la) / 2, 0.98, p["name"], transform=ax.get_xaxis_transform(), rotation=90,
                        ha="center", va="top", fontsize=6.5)
                s = a_center - b_center - dmax[p["name"]]
                bx.hlines(s, la, lb, color="k" if s > 0 else "r", lw=1.6)
        if "tide_signal" in ds:
            t = [to_local(np.datetime_as_string(x, unit="s") + "+00:00") for x in ds["signal_time"].values]
            ax.plot(t, ds["tide_signal"].values, color="k", lw=1.3)
            rep_t = [to_local(p["time"]) for p in phases]
            rep_v = np.interp([x.timestamp() for x in rep_t], [x.timestamp() for x in t], ds["tide_signal"].values)
            ax.plot(rep_t, rep_v, "o", ms=3.5, color="#08306b", zorder=5)
            section = json.loads(ds.attrs.get("tide_section", "{}")).get("name", section)
        ax.axvline(to_local(min(p["valid_from"] for p in phases)), color="k", lw=1.2, ls="--")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_ylabel("along-channel flow (m/s)\n+ = flood (landward)")
    rules = sorted({str(ds.attrs.get("phase_rule", "clock")) for ds in inputs_list})
    ax.set_title(title or f"Tide phases ({', '.join(rules)} rule) from the along-channel flow at {section or 'the section'}; "
                 f"dots: representative times", fontsize=10)
    handles = [Patch(color=STAGE_COLOURS[k], label=k) for k in ("flood", "hwslack", "ebb", "lwslack")]
    ax.legend(handles=handles, loc="lower left", fontsize=8, ncol=4)
    bx.axhline(0.0, color="r", lw=0.6)
    bx.set_ylabel("headway s (m/s)\nā − b̄ − δmax")
    bx.set_xlabel(f"local time ({tz.key})")
    # ticks every few hours as 06:00, 12:00, ... and the day where it starts (Thu 04 Jun), level
    # and unambiguous (the default "06-03 06" read as month-day hour, rotated)
    from matplotlib.dates import AutoDateLocator, ConciseDateFormatter

    loc = AutoDateLocator(minticks=4, maxticks=12)
    fmt = ConciseDateFormatter(loc, show_offset=False)
    fmt.zero_formats = ["", "%Y", "%b", "%a %d %b", "%H:%M", "%H:%M"]
    bx.xaxis.set_major_locator(loc)
    bx.xaxis.set_major_formatter(fmt)
    fig.tight_layout()
    from tasks.solve.plot import save_png

    return save_png(fig, path, tight=False)
