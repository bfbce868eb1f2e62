"""Checks of the ``driftnav`` command line, all before Prefect starts or anything is written: a
bad argument is refused in one line naming the flag (exit code 2), not 45 s later under a
traceback with a half-made cache folder behind it.

Each check raises ``typer.BadParameter`` with ``param_hint`` set to the flag; the values it
returns are what the flows take (ISO dates, config paths, metres, counts).
"""

from __future__ import annotations

import re
from contextlib import contextmanager
from datetime import date as Date
from pathlib import Path

import typer

# The CLI imports every command module when it starts (a drifter's install has none of the
# shore's libraries, and `driftnav --help` should not wait for them): what a command needs from
# the stages, Prefect or the gateway is imported inside the command that runs.

URL_SCHEMES = ("file://", "http://", "https://", "s3://")


def iso_date(value: str | None, flag: str = "--date") -> str | None:
    """``YYYY-MM-DD`` of a real calendar day (the operational day, region time zone)."""
    if value is None:
        return None
    if not re.fullmatch(r"\d{4}-\d{2}-\d{2}", value.strip()):
        raise typer.BadParameter(f"{value!r} is not a date; use YYYY-MM-DD, e.g. 2026-06-03", param_hint=flag)
    try:
        return Date.fromisoformat(value.strip()).isoformat()
    except ValueError as exc:
        raise typer.BadParameter(f"{value!r} is not a calendar day ({exc})", param_hint=flag) from None


def region_config(path: str | None, flag: str = "--region"):
    """The region config at ``path`` (default: the embedded Walnut Grove), loaded and validated
    (reading only); returns (path string, RegionConfig)."""
    from tasks.ingest.region import RegionConfig, default_region_path

    p = str(path or default_region_path())
    if path is not None and not Path(path).is_file():
        raise typer.BadParameter(f"region config {path!r} does not exist", param_hint=flag)
    try:
        return p, RegionConfig.load(p)
    except ValueError as exc:
        raise typer.BadParameter(str(exc).splitlines()[0], param_hint=flag) from None


def positive(value: float | None, flag: str, unit: str = "") -> float | None:
    if value is not None and not value > 0:  # also refuses NaN
        raise typer.BadParameter(f"must be > 0{' ' + unit if unit else ''}, got {value}", param_hint=flag)
    return value


def at_least_one(value: int | None, flag: str) -> int | None:
    if value is not None and value < 1:
        raise typer.BadParameter(f"must be at least 1, got {value}", param_hint=flag)
    return value


def tile_size(tile: int | None, halo: int | None, cfg) -> tuple[int, int]:
    """(tile, halo) in cells: the flags where given, else the region config's ``policy.tiles``,
    else tasks.ingest.region.TileSettings' defaults (128, 72)."""
    from tasks.ingest.region import TileSettings  # the stages: imported by the command that runs (above)

    d = cfg.tiles or TileSettings()
    return (d.tile if tile is None else tile), (d.halo if halo is None else halo)


def known_variants(chosen: list[str] | None, configured, region_id: str, flag: str = "--variant") -> list[str] | None:
    """Path variants the region config defines (``path_variants``)."""
    if not chosen:
        return None
    unknown = [v for v in chosen if v not in configured]
    if unknown:
        raise typer.BadParameter(f"unknown path variant(s) {', '.join(unknown)} for region {region_id}; "
                                 f"configured: {', '.join(configured)}", param_hint=flag)
    return list(chosen)


def forecast_url(url: str | None, flag: str = "--forecast-url") -> str | None:
    """A URL with a scheme the sources know, or an existing local file (made a file:// URL)."""
    if url is None:
        return None
    if url.startswith(URL_SCHEMES):
        if url.startswith("file://") and not Path(url[len("file://"):]).is_file():
            raise typer.BadParameter(f"no such file {url[len('file://'):]!r}", param_hint=flag)
        return url
    if Path(url).is_file():
        return Path(url).resolve().as_uri()
    raise typer.BadParameter(f"{url!r} is neither an existing file nor a URL ({', '.join(URL_SCHEMES)})",
                             param_hint=flag)


def dask_address(address: str | None, flag: str = "--dask-address") -> str | None:
    if address is not None and not re.fullmatch(r"(tcp|tls|ucx|inproc)://[^\s:/]+(:\d+)?/?", address):
        raise typer.BadParameter(f"{address!r} is not a scheduler address such as tcp://host:8786", param_hint=flag)
    return address


def workspace_root(out: str | None, flag: str = "--workspace") -> str | None:
    """An existing path must be a folder; a missing one is created by the run."""
    if out is not None and Path(out).exists() and not Path(out).is_dir():
        raise typer.BadParameter(f"{out!r} exists and is not a folder", param_hint=flag)
    return out


def thresholds(v_shore: float | None, v_center: float | None, method: str | None = None) -> dict | None:
    """PolicyParams overrides from --v-shore-threshold / --v-center-threshold (seconds) and
    --method (the solver of both maps: levelset or sweep)."""
    t = {}
    if method is not None:
        if method not in ("levelset", "sweep"):
            raise typer.BadParameter(f"{method!r}: use levelset or sweep", param_hint="--method")
        t["method"] = method
    if positive(v_shore, "--v-shore-threshold", "s") is not None:
        t["v_shore_threshold_s"] = v_shore
    if positive(v_center, "--v-center-threshold", "s") is not None:
        t["v_center_threshold_s"] = v_center
    return t or None


def assignments(assign: list[str] | None, flag: str = "--assign") -> dict | None:
    """``VARIANT=COUNT`` or ``VARIANT=fsn-11..fsn-30`` items, checked by tasks.mission."""
    if not assign:
        return None
    from tasks.mission import parse_assignments

    out: dict[str, str] = {}
    for a in assign:
        if "=" not in a:
            raise typer.BadParameter(f"{a!r}: expected VARIANT=COUNT or VARIANT=ID..ID", param_hint=flag)
        k, v = a.split("=", 1)
        out[k.strip()] = v.strip()
    try:
        parse_assignments(out)
    except ValueError as exc:
        raise typer.BadParameter(str(exc).splitlines()[0], param_hint=flag) from None
    return out


@contextmanager
def as_value_error():
    """For the flows (served runs take parameters, not flags): the same checks, raised as
    ValueError naming the parameter."""
    try:
        yield
    except typer.BadParameter as exc:
        raise ValueError(" ".join(exc.format_message().split())) from None


def check_flow_params(*, date: str | None, region: str | None, n_phases: int | None, resolution: float | None,
                      variants: list[str] | None, workspace: str | None, clock_windows: int | None = None):
    """The checks of the CLI for a flow's parameters, before the flow touches the disk; returns
    (date, region path, RegionConfig): the one load of the region config a flow makes."""
    with as_value_error():
        date = iso_date(date, "date")
        region_path, cfg = region_config(region, "region")
        at_least_one(n_phases, "n_phases")
        at_least_one(clock_windows, "clock_windows")
        if n_phases is not None and clock_windows is not None:
            raise typer.BadParameter("give n_phases or clock_windows, not both", param_hint="clock_windows")
        positive(resolution, "resolution", "m")
        known_variants(variants, cfg.path_variants, cfg.region_id, "variants")
        workspace_root(workspace, "workspace")
    return date, region_path, cfg
