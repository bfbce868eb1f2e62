"""``driftnav catalog …``: list, show (with lineage), SQL, STAC export, offline maps, store
verification and copying an artifact out.

A typer ``app``; ``flows/cli.py`` mounts it as ``driftnav catalog``. The catalog root comes from
``--catalog`` (accepted before the subcommand and on every subcommand; the latter wins), else env
``DRIFTNAV_CATALOG``, else ``./driftnav-data/catalog``. Times print in UTC.

Errors are one line on stderr naming the cause and the flag that fixes it. Exit codes (as the
README's): 0 done; 1 the catalog is in a bad state (a corrupt or missing artifact, a writer
holding the lock); 2 bad input (a root with no catalog, an unknown asset id, kind or region, bad
SQL, an existing output file without ``--force``, an output that cannot be written).
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Optional

import pandas as pd
import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from rich.tree import Tree

from catalog.atomic import atomic_output

from . import sqlout
from .args import check_lonlat, parse_bbox, to_utc
from .connection import CatalogNotFoundError, CatalogNotWritableError
from .core import ENV_VAR, Catalog
from .index import CatalogBusyError
from .queries import UnknownAssetError
from .store import CorruptArtifactError
from .writer_lock import RemoteWriteUnsupported

app = typer.Typer(help="Find, inspect, verify and map driftnav artifacts (the data catalog).",
                  no_args_is_help=True, add_completion=False)
console = Console(width=200)

MAPPABLE_GROUPS = ("mission", "deployment")  # kinds whose lineage policies form a mission map
LS_COLUMNS = ["id", "kind", "time_start", "time_end", "region", "tide_phase", "path_variant", "drifter", "size_bytes"]
_ROOT_KEY = "driftnav.catalog.root"
ROOT_HELP = "Catalog root: a folder or fsspec URL (default $DRIFTNAV_CATALOG, else ./driftnav-data/catalog)."

# exit code per error class (the module docstring): state of the catalog 1, bad argument 2
_EXIT = ((CatalogNotFoundError, 2), (CatalogNotWritableError, 2), (RemoteWriteUnsupported, 2),
         (UnknownAssetError, 2), (CorruptArtifactError, 1), (CatalogBusyError, 1), (ValueError, 2))


def _root_option():
    return typer.Option(None, "--catalog", help=ROOT_HELP, show_default=False)


@app.callback()
def main(ctx: typer.Context,
         catalog: Optional[str] = typer.Option(None, "--catalog", envvar=ENV_VAR, help=ROOT_HELP, show_default=False)):
    """Work with the driftnav data catalog."""
    ctx.meta[_ROOT_KEY] = catalog  # ctx.meta is shared by the subcommands' contexts; ctx.obj stays the caller's


def _catalog(ctx: typer.Context, root: Optional[str]) -> Catalog:
    """The catalog of the subcommand's --catalog, else the group's --catalog / $DRIFTNAV_CATALOG."""
    return Catalog(root if root is not None else ctx.meta.get(_ROOT_KEY))


def _fail(msg: str, code: int = 1):
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code)


@contextlib.contextmanager
def _errors(output_flag: str | None = None, output: Path | None = None):
    """Turn the catalog's errors into one line and an exit code (see the module docstring);
    with ``output_flag``, a file-system error writing ``output`` names it and that flag."""
    try:
        yield
    except tuple(cls for cls, _ in _EXIT) as exc:
        code = next(c for cls, c in _EXIT if isinstance(exc, cls))
        _fail(str(exc).splitlines()[0] if str(exc) else type(exc).__name__, code)
    except OSError as exc:
        if output_flag is None:
            raise
        _fail(f"cannot write {output or exc.filename}: {exc.strerror or exc} — choose another {output_flag}", 2)


def _cell(v) -> str:
    if v is None or (not isinstance(v, (dict, list, str)) and pd.isna(v)):
        return ""
    if isinstance(v, pd.Timestamp):  # the index stores UTC; a naive one is a DATE column
        return v.tz_convert("UTC").strftime("%Y-%m-%d %H:%M:%SZ") if v.tzinfo else v.strftime("%Y-%m-%d")
    return escape(str(v))


def _table(df: pd.DataFrame, title: str | None = None, max_rows: int = 200) -> Table:
    t = Table(title=title, show_lines=False)
    for c in df.columns:
        t.add_column(str(c), overflow="fold")
    for row in df.head(max_rows).itertuples(index=False):
        t.add_row(*(_cell(v) for v in row))
    if len(df) > max_rows:
        t.caption = f"{len(df) - max_rows} more rows not shown"
    return t


@app.command("ls")
def ls(ctx: typer.Context,
       kind: Optional[str] = typer.Option(None, "--kind", help="Only this asset kind."),
       since: Optional[str] = typer.Option(None, "--since", help="ISO date/time (UTC): assets whose time range ends at or after it (untimed: registered since)."),
       region: Optional[str] = typer.Option(None, "--region", help="Only this region id (e.g. walnut_grove)."),
       drifter: Optional[str] = typer.Option(None, "--drifter", help="Only this drifter id."),
       bbox: Optional[str] = typer.Option(None, "--bbox", metavar="XMIN,YMIN,XMAX,YMAX",
                                          help="Only assets whose box intersects this one: lon/lat degrees "
                                               "(e.g. --bbox=-121.53,38.23,-121.50,38.25), or metres with --bbox-crs native."),
       bbox_crs: str = typer.Option("lonlat", "--bbox-crs", metavar="lonlat|native",
                                    help="Units of --bbox: lonlat (WGS84 degrees) or native (metres of the region CRS)."),
       limit: int = typer.Option(200, "--limit", help="Rows shown."),
       catalog: Optional[str] = _root_option()):
    """List assets as a table."""
    with _errors():
        t = to_utc(since, "--since") if since is not None else None
        box = parse_bbox(bbox, "--bbox") if bbox is not None else None
        if bbox_crs not in ("lonlat", "native"):
            raise ValueError(f"--bbox-crs: expected lonlat or native, got {bbox_crs!r}")
        if box is not None and bbox_crs == "lonlat":
            check_lonlat(box, "--bbox")
        df = _catalog(ctx, catalog).search(kind=kind, region=region, drifter=drifter, bbox=box, bbox_crs=bbox_crs)
        if t is not None:
            untimed = df["time_end"].isna()
            df = df[(~untimed & (df["time_end"] >= t)) | (untimed & (df["created"] >= t))]
    console.print(_table(df[LS_COLUMNS], title=f"{len(df)} asset(s)", max_rows=limit))


def _lineage_tree(asset_id: str, lin: pd.DataFrame, kind: str) -> Tree:
    tree = Tree(f"[bold]{escape(asset_id)}[/bold] ({kind})")
    up = lin[lin["direction"] == "ancestor"]

    def grow(node, aid, seen):
        for r in up[up["via"] == aid].itertuples(index=False):
            label = (f"{escape(r.id)} ({r.kind}) [dim]{escape(str(r.relation))}"
                     + (f", run {_cell(r.flow_run_id)}" if _cell(r.flow_run_id) else "") + "[/dim]")
            child = node.add(label)
            if r.id not in seen:
                grow(child, r.id, seen | {r.id})

    grow(tree.add("derived from"), asset_id, {asset_id})
    down = lin[lin["direction"] == "descendant"]
    if len(down):
        d = tree.add("used by")
        for r in down.itertuples(index=False):
            d.add(f"{escape(r.id)} ({r.kind}) [dim]depth {r.depth}, {escape(str(r.relation))}[/dim]")
    return tree


@app.command("show")
def show(ctx: typer.Context, asset_id: str = typer.Argument(..., help="Asset id, e.g. policy:0123abcd..."),
         catalog: Optional[str] = _root_option()):
    """Metadata of one asset, where its file is now, and its lineage tree."""
    with _errors():
        cat = _catalog(ctx, catalog)
        row = cat.get(asset_id)
        lin = cat.lineage(asset_id, descendants=True)
        location = cat.store.location(row["uri"])
    meta = Table(show_header=False, title=escape(asset_id))
    meta.add_column("field")
    meta.add_column("value", overflow="fold")
    for k, v in row.items():
        meta.add_row(k, _cell(v))
    meta.add_row("location", escape(location))
    console.print(meta)
    console.print(_lineage_tree(asset_id, lin, row["kind"]))


@app.command("sql")
def sql(ctx: typer.Context, query: str = typer.Argument(..., help="SQL over the tables assets, lineage and the views fixes, velocities."),
        fmt: str = typer.Option("table", "--format", help="table (for reading), csv or json (an array of objects), "
                                "times in UTC ISO 8601.", metavar="table|csv|json"),
        max_rows: Optional[int] = typer.Option(None, "--max-rows", help="Rows printed (default: 200 in a table, all in csv/json).",
                                               show_default=False),
        catalog: Optional[str] = _root_option()):
    """Run read-only SQL and print the result (exit 2 on a bad query, one line)."""
    if fmt not in sqlout.FORMATS:
        _fail(f"--format: expected one of {', '.join(sqlout.FORMATS)}, got {fmt!r}", 2)
    with _errors():
        cat = _catalog(ctx, catalog)
        try:
            df, types = cat.sql_typed(query)
        except (CatalogNotFoundError, CatalogBusyError):
            raise
        except Exception as exc:  # DuckDB parser/binder/permission errors: one line, no traceback
            _fail(f"{type(exc).__name__}: {str(exc).splitlines()[0]} (the query given to catalog sql)", 2)
    if fmt == "table":
        limit = 200 if max_rows is None else max_rows
        t = Table(title=f"{len(df)} row(s)", show_lines=False)
        for c, ty in zip(df.columns, types):  # a time stays on one line
            t.add_column(escape(str(c)), overflow="fold", no_wrap=ty.upper().startswith(("DATE", "TIMESTAMP")))
        for row in df.head(limit).itertuples(index=False, name=None):
            t.add_row(*(escape(sqlout.value(v, ty, "table")) for v, ty in zip(row, types)))
        if len(df) > limit:
            t.caption = f"{len(df) - limit} more rows not shown (--max-rows)"
        console.print(t)
        return
    typer.echo(sqlout.render(df if max_rows is None else df.head(max_rows), types, fmt), nl=False)


@app.command("export-stac")
def export_stac_cmd(ctx: typer.Context,
                    output: Optional[Path] = typer.Option(None, "-o", "--output", metavar="DIR",
                                                          help="Folder to write (replaced as a whole if it exists)."),
                    out_dir: Optional[Path] = typer.Argument(None, metavar="DIR", show_default=False,
                                                             help="The folder as a positional argument (the old form of -o)."),
                    catalog: Optional[str] = _root_option()):
    """Write a self-contained static STAC catalog (one collection per kind, the assets' files
    copied in): ``driftnav catalog export-stac -o DIR``."""
    from .stac import export_stac  # pystac: only for this command (the CLI imports every group at start)

    if output is not None and out_dir is not None and output != out_dir:
        _fail(f"export-stac: two folders given ({out_dir} and -o {output}); pass only -o DIR", 2)
    out_dir = output if output is not None else out_dir
    if out_dir is None:
        _fail("export-stac: no folder given; pass -o DIR", 2)
    with _errors("-o", out_dir):
        path = export_stac(_catalog(ctx, catalog), out_dir)
    console.print(f"wrote {escape(str(path))}")


@app.command("verify")
def verify_cmd(ctx: typer.Context,
               asset_id: Optional[str] = typer.Argument(None, help="One asset id; default: every asset."),
               catalog: Optional[str] = _root_option()):
    """Re-hash stored artifacts against their recorded SHA-256; exit 1 if any is corrupt or missing."""
    with _errors():
        checks = _catalog(ctx, catalog).verify_all(asset_id)
    bad = [c for c in checks if c.status != "ok"]
    for c in bad:
        got = f"sha256 {c.actual}, recorded {c.expected}" if c.actual else "file not found"
        typer.echo(f"{c.status.upper():8} {c.id}  {c.location}  ({got})")
    n_corrupt = sum(c.status == "corrupt" for c in bad)
    typer.echo(f"verified {len(checks)} asset(s): {len(checks) - len(bad)} ok, {n_corrupt} corrupt, "
               f"{len(bad) - n_corrupt} missing")
    if bad:
        raise typer.Exit(1)


BBOX_HELP = ("A tiled policy on this box only (the tiles it meets): lon/lat degrees "
             "(e.g. --bbox=-121.53,38.23,-121.50,38.25), or metres with --bbox-crs native.")
BBOX_CRS_HELP = "Units of --bbox: lonlat (WGS84 degrees) or native (metres of the region CRS)."


def _box(bbox: str, bbox_crs: str):
    """--bbox and --bbox-crs checked as ``ls`` checks them (ValueError naming the flag)."""
    box = parse_bbox(bbox, "--bbox")
    if bbox_crs not in ("lonlat", "native"):
        raise ValueError(f"--bbox-crs: expected lonlat or native, got {bbox_crs!r}")
    if bbox_crs == "lonlat":
        check_lonlat(box, "--bbox")
    return box


@app.command("open")
def open_cmd(ctx: typer.Context, asset_id: str = typer.Argument(..., help="Asset id to copy out."),
             out: Path = typer.Option(..., "-o", "--output", "--out", help="File to write (the artifact's bytes, verified; --out: the old name)."),
             force: bool = typer.Option(False, "--force", help="Replace OUT if it exists."),
             bbox: Optional[str] = typer.Option(None, "--bbox", metavar="XMIN,YMIN,XMAX,YMAX", help=BBOX_HELP),
             bbox_crs: str = typer.Option("lonlat", "--bbox-crs", metavar="lonlat|native", help=BBOX_CRS_HELP),
             catalog: Optional[str] = _root_option()):
    """Copy an artifact's verified bytes to a file (written atomically); with --bbox, a tiled
    policy's window as one policy netCDF, read from the tiles the box meets."""
    if out.exists() and not force:
        _fail(f"{out} exists; pass --force to replace it, or choose another -o", 2)
    if out.is_dir():
        _fail(f"{out} is a folder; -o needs a file name", 2)
    if bbox is not None:
        with _errors():
            box = _box(bbox, bbox_crs)
            cat = _catalog(ctx, catalog)
            ds = cat.open(asset_id, bbox=box, bbox_crs=bbox_crs)
        with _errors("-o", out), atomic_output(out, ".nc.part") as tmp:
            ds.to_netcdf(tmp, engine="netcdf4")
        tiles = [t for t in str(ds.attrs["tiled_tiles"]).split(",") if t]
        typer.echo(f"wrote {out} ({out.stat().st_size} bytes, tiled_policy window {ds.sizes['y']}x{ds.sizes['x']} "
                   f"cells [iy, ix] from {len(tiles)} tile(s) x 2 maps, each tile's sha256 verified)")
        return
    with _errors():
        cat = _catalog(ctx, catalog)
        row = cat.get(asset_id)
        data = cat.read_bytes(asset_id)
    with _errors("-o", out), atomic_output(out, ".part") as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    typer.echo(f"wrote {out} ({len(data)} bytes, {row['kind']}, sha256 {row['sha256']} verified)")


@app.command("map")
def map_cmd(ctx: typer.Context,
            asset_id: str = typer.Argument(..., help="A policy, a tiled_policy (with --bbox), or a mission/deployment with policies in its lineage."),
            out: Path = typer.Option(..., "-o", "--output", "--out", help="HTML file to write (--out: the old name)."),
            title: Optional[str] = typer.Option(None, "--title", help="Map title."),
            bbox: Optional[str] = typer.Option(None, "--bbox", metavar="XMIN,YMIN,XMAX,YMAX",
                                               help="Draw a tiled policy on this box (required for one): lon/lat degrees, "
                                                    "or metres with --bbox-crs native."),
            bbox_crs: str = typer.Option("lonlat", "--bbox-crs", metavar="lonlat|native", help=BBOX_CRS_HELP),
            catalog: Optional[str] = _root_option()):
    """Offline HTML map: a policy, a tiled policy on a box, or the policies linked to a mission
    (one shown at a time)."""
    from .maps import mission_map, policy_map  # heavy: only for this command (the CLI imports every group at start)

    with _errors("-o", out):
        cat = _catalog(ctx, catalog)
        row = cat.get(asset_id)
        if bbox is not None and row["kind"] != "tiled_policy":
            _fail(f"{asset_id} is a {row['kind']}; --bbox draws a tiled_policy (drop --bbox)", 2)
        if row["kind"] == "policy":
            path = policy_map(cat.open(asset_id), out, title=title)
        elif row["kind"] == "tiled_policy":
            if bbox is None:
                _fail(f"{asset_id} is a tiled policy (a network's tiles); map draws it on a box: "
                      "pass --bbox XMIN,YMIN,XMAX,YMAX", 2)
            path = policy_map(cat.open(asset_id, bbox=_box(bbox, bbox_crs), bbox_crs=bbox_crs), out, title=title)
        elif row["kind"] not in MAPPABLE_GROUPS:
            _fail(f"{asset_id} is a {row['kind']}; map draws a policy, a tiled_policy on a --bbox, or the policies of a "
                  f"{' or '.join(MAPPABLE_GROUPS)}", 2)
        else:
            lin = cat.lineage(asset_id, descendants=True)
            ids = list(dict.fromkeys(lin.loc[lin["kind"] == "policy", "id"]))
            if not ids:
                _fail(f"{asset_id} ({row['kind']}) has no policy in its lineage; nothing to map", 2)
            tracks = None
            if row.get("mission"):  # the mission's drifter tracks, from the fixes table
                tracks = cat.sql("SELECT drifter, time, x, y FROM fixes WHERE mission = ? AND x IS NOT NULL "
                                 "ORDER BY drifter, time", [row["mission"]])
                tracks = tracks if len(tracks) else None
            path = mission_map([cat.open(i) for i in ids], out, title=title or f"{row['kind']} {asset_id}",
                               tracks=tracks)
    console.print(f"wrote {escape(str(path))}")
