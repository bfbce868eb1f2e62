"""Checks before a policy ships: refuse what would be unsafe, warn about what is doubtful.

A policy is only as safe as its lanes and its flow allow (SPEC §6). These checks run on the
masks before the solve (:func:`lane_refusals`, :func:`lane_warnings`) and on the solved maps
after it (:func:`policy_warnings`); a refusal is :class:`PolicyRefused` (one line naming the
problem and the config key that fixes it; the CLI exits 2 and no policy file is written), a
warning one line for the run summary (``warning: ...`` on stderr).

Refused (the controller cannot be safe there):

- the centre strip T_center on land (the avoid set or outside the water): V_center = 0 on land,
  so L — where the drifter lets the current carry it — would lead onto it;
- land the path's water C touches that is not in T_shore: V_shore measures the time to T_shore
  only, so that land (an island drawn only into the avoid set) is invisible to D, and a drifter
  drifts onto it with its motors off.

Warned (the policy works, but less of the water is held than the user may think):

- pieces of C that hold no centre strip (cut off by the lanes or an island: V_center = inf),
  above 1 % of C (smaller ones are raster slivers);
- L next to land in a path variant's policies (a drifter in L drifts with the motors off beside
  the bank), one line per variant;
- navigability per policy: the share of C from which the centre cannot be reached against the
  flow with the drifter's thrust (V_center = inf), and the share of C inside D (a drifter
  released there actuates at once), each above a configured share (``checks`` in the region
  config).

Masks bool ``[iy, ix]`` on the solve grid; x, y cell centres in metres (grid CRS).
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from scipy import ndimage

from catalog.ncio import NETCDF_LOCK
from hardware.regions import controller_masks, path_water

MIN_CUT_OFF_SHARE = 0.01  # cut-off pieces up to 1 % of the path's water are raster slivers (Walnut Grove: 0.6 %)


class PolicyRefused(ValueError):
    """A policy that would be unsafe; the message is one line naming what and what to change.
    ``exit_code`` 2: bad input, like every configuration error of the CLI."""

    exit_code = 2


def touching(mask: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Cells of ``mask`` with a 4-neighbour in ``other`` (the grid's edge touches nothing)."""
    pad = np.pad(np.asarray(other, dtype=bool), 1)
    nb = pad[:-2, 1:-1] | pad[2:, 1:-1] | pad[1:-1, :-2] | pad[1:-1, 2:]
    return np.asarray(mask, dtype=bool) & nb


def where(cells: np.ndarray, x: np.ndarray, y: np.ndarray) -> str:
    """'around (x, y) m': the centre of the cells' bounding box, in grid metres."""
    iy, ix = np.nonzero(cells)
    if not iy.size:
        return "nowhere"
    return where_box((int(iy.min()), int(iy.max()), int(ix.min()), int(ix.max())), x, y)


def where_box(box, x: np.ndarray, y: np.ndarray) -> str:
    """:func:`where` of cells whose bounding box is ``box`` = (iy_min, iy_max, ix_min, ix_max),
    inclusive cell indices of ``x``/``y`` (what a tile-by-tile count keeps instead of the cells)."""
    iy0, iy1, ix0, ix1 = box
    return f"around ({0.5 * (x[ix0] + x[ix1]):.0f}, {0.5 * (y[iy0] + y[iy1]):.0f}) m"


def lane_refusals(t_shore, t_center, avoid, water, *, variant: str, x, y) -> list[str]:
    """Why the masks of path variant ``variant`` cannot give a safe policy (empty: they can).
    ``x``, ``y``: cell-centre coordinates (m) for the places named."""
    t_shore, t_center, avoid, water = (np.asarray(a, dtype=bool) for a in (t_shore, t_center, avoid, water))
    land = avoid | ~water
    on_land = t_center & land
    unseen = touching(path_water(t_shore, avoid, water), land & ~t_shore)
    return refusal_lines(variant, int(on_land.sum()), where(on_land, x, y), int(unseen.sum()), where(unseen, x, y))


def refusal_lines(variant: str, on_land: int, on_land_at: str, unseen: int, unseen_at: str) -> list[str]:
    """:func:`lane_refusals`' lines from its counts (cells) and places (:func:`where`)."""
    key = f"path_variants.{variant}"
    out = []
    if on_land:
        out.append(f"path variant {variant!r}: its centre strip T_center lies on land (the avoid set or "
                   f"outside the water) in {on_land} cells {on_land_at}; draw the "
                   f"centre lanes in open water ({key}.t_center) or let them be derived")
    if unseen:
        out.append(f"path variant {variant!r}: {unseen} cells of its water touch land that is not "
                   f"in T_shore {unseen_at} (an island in the avoid set only?): V_shore cannot see "
                   f"it, so no danger region guards it; add that land to {key}.t_shore")
    return out


def lane_warnings(t_shore, t_center, avoid, water, *, variant: str, x, y) -> list[str]:
    """Doubts about path variant ``variant``'s lanes: pieces of its water C holding no centre
    strip (a drifter there can never get back to the centre)."""
    t_shore, t_center, avoid, water = (np.asarray(a, dtype=bool) for a in (t_shore, t_center, avoid, water))
    c = path_water(t_shore, avoid, water)
    lab, n = ndimage.label(c)
    if n == 0:
        return []
    with_centre = set(np.unique(lab[t_center & c])) - {0}
    orphan = [k for k in range(1, n + 1) if k not in with_centre]
    cut = np.isin(lab, orphan)
    if cut.sum() <= MIN_CUT_OFF_SHARE * c.sum():
        return []
    sizes = np.bincount(lab[cut])
    big = int(np.argmax(sizes))
    return [cut_off_line(variant, int(cut.sum()), int(c.sum()), len(orphan), int(sizes[big]), where(lab == big, x, y))]


def cut_off_line(variant: str, cut: int, water: int, pieces: int, largest: int, largest_at: str) -> str:
    """:func:`lane_warnings`' line: ``cut`` cells of the path's ``water`` cells in ``pieces``
    pieces without a centre strip, the largest ``largest`` cells at ``largest_at``."""
    return (f"path variant {variant!r}: {cut} cells ({100 * cut / water:.1f} %) of its "
            f"water lie in {pieces} pieces that hold no centre strip (largest {largest} cells "
            f"{largest_at}): the lanes or an island cut them off; drifters there cannot get "
            f"back to the centre")


def refuse_lanes(t_shore, t_center, avoid, water, *, variant: str, x, y) -> None:
    """:class:`PolicyRefused` with the first reason of :func:`lane_refusals`, if any."""
    problems = lane_refusals(t_shore, t_center, avoid, water, variant=variant, x=x, y=y)
    if problems:
        raise PolicyRefused(problems[0])


def navigability(ds) -> dict:
    """Shares (0..1) of a policy's path water C: ``unreachable`` (V_center = inf: the centre
    cannot be reached against the flow with the policy's thrust), ``danger`` (in D, i.e. a
    release there actuates at once), and ``target_next_to_land`` (cells of L beside land)."""
    t_shore, avoid = (ds[k].values.astype(bool) for k in ("t_shore", "avoid"))
    c = path_water(t_shore, avoid)
    n = max(int(c.sum()), 1)
    vc = ds["v_center"].values
    target, danger = controller_masks(ds["v_shore"].values, vc, c,
                                      v_shore_threshold_s=float(ds.attrs["v_shore_threshold_s"]),
                                      v_center_threshold_s=float(ds.attrs["v_center_threshold_s"]))
    return {"unreachable": float(np.isinf(vc[c]).sum() / n), "danger": float((danger & c).sum() / n),
            "target_next_to_land": int(touching(target, avoid).sum())}


def policy_warnings(ds, *, max_unreachable_share: float, max_danger_share: float) -> list[str]:
    """One line per navigability doubt about a solved policy (shares above the configured
    0..1, ``checks`` of the region config), naming it as ``policy VARIANT/PHASE``."""
    return navigability_lines(ds.attrs, navigability(ds), max_unreachable_share=max_unreachable_share,
                              max_danger_share=max_danger_share)


def navigability_lines(a, nav: dict, *, max_unreachable_share: float, max_danger_share: float) -> list[str]:
    """:func:`policy_warnings`' lines from a policy's attributes ``a`` and its
    :func:`navigability` shares ``nav`` (however they were counted)."""
    name = f"policy {a.get('path_variant', '?')}/{a.get('tide_phase', '?')}"
    out = []
    if nav["unreachable"] > max_unreachable_share:
        out.append(f"{name}: {100 * nav['unreachable']:.0f} % of the path's water cannot reach the centre "
                   f"against this flow with {float(a['a_center']):g} m/s thrust (above "
                   f"checks.max_unreachable_share = {100 * max_unreachable_share:g} %)")
    if nav["danger"] > max_danger_share:
        out.append(f"{name}: {100 * nav['danger']:.0f} % of the path's water is in the danger region D "
                   f"(above checks.max_danger_share = {100 * max_danger_share:g} %): drifters released there "
                   f"run their motors at once")
    return out


def fixed_bounds_warnings(policies) -> list[str]:
    """One line for the policies of a run solved with the paper's fixed bounds (window_bounds
    off, or ``--phases N``) although the flow changes within their windows: that change is not
    covered by V_shore and V_center (tasks/solve/window.py)."""
    return fixed_bounds_lines([ds.attrs for ds in policies])


def fixed_bounds_lines(policies) -> list[str]:
    """:func:`fixed_bounds_warnings` from the policies' attributes (mappings), in run order."""
    hit = [a for a in policies if str(a.get("bounds_rule", "")).startswith("off")
           and float(a.get("delta_max_m_s", 0.0)) > 0.0]
    if not hit:
        return []
    a = max(hit, key=lambda a: float(a["delta_max_m_s"]))
    how = "--phases N forces equal clock windows" if "--phases" in str(a["bounds_rule"]) else "policy.window_bounds is off"
    return [f"{len(hit)} of {len(policies)} policies use the paper's fixed bounds ({how}): the flow changes by up "
            f"to {float(a['delta_max_m_s']):.2f} m/s within their windows (policy {a.get('path_variant')}/"
            f"{a.get('tide_phase')}) and their danger regions do not cover it; drop --phases (or set "
            f"policy.window_bounds: max) for policies that hold over their windows"]


def beside_land_lines(rows) -> list[str]:
    """One line per path variant whose target region L lies next to land in some of its
    policies (one line, not one per policy: it is a property of the lanes and the cells), from
    (variant, phase, cells of L beside land) per policy."""
    seen: dict[str, list] = {}
    for v, ph, n in rows:
        seen.setdefault(v, []).append((n, ph))
    out = []
    for v, rows in seen.items():
        hit = [(n, ph) for n, ph in rows if n]
        if hit:
            worst = max(hit)
            out.append(f"path variant {v!r}: its target region L lies next to land in {len(hit)} of {len(rows)} "
                       f"policies (up to {worst[0]} cells, policy {v}/{worst[1]}): drifters there drift with the "
                       f"motors off beside the bank; wider centre lanes or finer cells (--resolution) help")
    return out


CHECK_ATTRS = ("path_variant", "tide_phase", "a_center", "bounds_rule", "delta_max_m_s")  # what the lines name


def policy_facts(ds) -> dict:
    """What the run's warnings need of one solved policy, small enough to hand on from the job
    that solved it (plain JSON): ``attrs`` (the :data:`CHECK_ATTRS` it has) and ``nav`` (its
    :func:`navigability` shares). Why: read back after the solves, the 24 policies of the
    junction's 2 m day took 6 of the 8.6 s the checks cost, serially after the last solve."""
    attrs = {k: (v.item() if hasattr(v, "item") else v) for k, v in ds.attrs.items() if k in CHECK_ATTRS}
    return {"attrs": attrs, "nav": navigability(ds)}


def run_warnings(masks, variants, policies, *, max_unreachable_share: float, max_danger_share: float) -> list[str]:
    """Every warning of one run before it ships: :func:`lane_warnings` per path variant (from
    ``masks``, a mapping or Dataset with ``water``, ``t_shore_<v>``, ``t_center_<v>``,
    ``avoid_<v>`` and ``x``/``y`` as an inputs file has them) and :func:`policy_warnings` per
    solved policy (``policies``: Datasets)."""
    return facts_warnings(masks, variants, [policy_facts(ds) for ds in policies],
                          max_unreachable_share=max_unreachable_share, max_danger_share=max_danger_share)


def facts_warnings(masks, variants, facts, *, max_unreachable_share: float, max_danger_share: float) -> list[str]:
    """:func:`run_warnings` from the policies' :func:`policy_facts` (in run order)."""
    x, y = np.asarray(masks["x"]), np.asarray(masks["y"])
    water = np.asarray(masks["water"], dtype=bool)
    out = []
    for v in variants:
        out += lane_warnings(*(np.asarray(masks[f"{k}_{v}"], dtype=bool) for k in ("t_shore", "t_center", "avoid")),
                             water, variant=v, x=x, y=y)
    out += beside_land_lines([(str(f["attrs"].get("path_variant", "?")), str(f["attrs"].get("tide_phase", "?")),
                               f["nav"]["target_next_to_land"]) for f in facts])
    out += fixed_bounds_lines([f["attrs"] for f in facts])
    for f in facts:
        out += navigability_lines(f["attrs"], f["nav"], max_unreachable_share=max_unreachable_share,
                                  max_danger_share=max_danger_share)
    return out


def _run_masks(inputs_path, variants):
    names = ["water"] + [f"{k}_{v}" for v in variants for k in ("t_shore", "t_center", "avoid")]
    with NETCDF_LOCK, xr.open_dataset(inputs_path, engine="netcdf4") as ds:
        return ds[names].load()


def _file_facts(path) -> dict:
    with NETCDF_LOCK, xr.open_dataset(path, engine="netcdf4") as ds:
        return policy_facts(ds[["v_shore", "v_center", "t_shore", "avoid"]].load())


def check_run(inputs_path, policy_paths, variants, *, max_unreachable_share: float,
              max_danger_share: float) -> list[str]:
    """:func:`run_warnings` from files: the run's inputs file and its policy files (paths)."""
    return facts_warnings(_run_masks(inputs_path, variants), variants, [_file_facts(p) for p in policy_paths],
                          max_unreachable_share=max_unreachable_share, max_danger_share=max_danger_share)


def check_jobs(inputs_path, jobs, variants, *, max_unreachable_share: float, max_danger_share: float) -> list[str]:
    """:func:`check_run` of a run's solve jobs (tasks.solve.jobs.solve_policy_job results, in run
    order): a job that solved its policy handed on its :func:`policy_facts` (``checks``), a
    cached one's file is read."""
    facts = [j["checks"] if j.get("checks") else _file_facts(j["path"]) for j in jobs]
    return facts_warnings(_run_masks(inputs_path, variants), variants, facts,
                          max_unreachable_share=max_unreachable_share, max_danger_share=max_danger_share)
