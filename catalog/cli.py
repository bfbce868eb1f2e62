"""``driftnav catalog …``: list, show (with lineage), SQL, STAC export and offline maps.

A typer ``app``; ``flows/cli.py`` mounts it as ``driftnav catalog``. The catalog root comes from
``--catalog`` or env ``DRIFTNAV_CATALOG`` (else ``./driftnav-data/catalog``). Times print in UTC.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import pandas as pd
import typer
from rich.console import Console
from rich.table import Table
from rich.tree import Tree

from .api import ENV_VAR, Catalog, UnknownAssetError, to_utc
from .store import CorruptArtifactError

app = typer.Typer(help="Find, inspect and map driftnav artifacts (the data catalog).", no_args_is_help=True,
                  add_completion=False)
console = Console(width=200)

MAPPABLE_GROUPS = ("mission", "deployment")  # kinds whose lineage policies form a mission map
LS_COLUMNS = ["id", "kind", "time_start", "time_end", "region", "tide_phase", "path_variant", "drifter", "size_bytes"]


@app.callback()
def main(ctx: typer.Context,
         catalog: Optional[str] = typer.Option(None, "--catalog", envvar=ENV_VAR,
                                               help="catalog root: a folder or fsspec URL (default ./driftnav-data/catalog)")):
    """Work with the driftnav data catalog."""
    ctx.obj = {"root": catalog}


def _catalog(ctx: typer.Context) -> Catalog:
    return Catalog((ctx.obj or {}).get("root"))


def _fail(msg: str, code: int = 1):
    console.print(f"[red]error:[/red] {msg}")
    raise typer.Exit(code)


def _cell(v) -> str:
    if v is None or (not isinstance(v, (dict, list, str)) and pd.isna(v)):
        return ""
    if isinstance(v, pd.Timestamp):
        return v.tz_convert("UTC").strftime("%Y-%m-%d %H:%M:%SZ")
    return str(v)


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
       kind: Optional[str] = typer.Option(None, "--kind", help="only this asset kind"),
       since: Optional[str] = typer.Option(None, "--since", help="ISO date/time (UTC): assets whose time range ends at or after it (untimed: registered since)"),
       region: Optional[str] = typer.Option(None, "--region"),
       drifter: Optional[str] = typer.Option(None, "--drifter"),
       limit: int = typer.Option(200, "--limit", help="rows shown")):
    """List assets as a table."""
    try:
        df = _catalog(ctx).search(kind=kind, region=region, drifter=drifter)
        if since is not None:
            t = to_utc(since, "--since")
            untimed = df["time_end"].isna()
            df = df[(~untimed & (df["time_end"] >= t)) | (untimed & (df["created"] >= t))]
    except ValueError as exc:
        _fail(str(exc), 2)
    console.print(_table(df[LS_COLUMNS], title=f"{len(df)} asset(s)", max_rows=limit))


def _lineage_tree(asset_id: str, lin: pd.DataFrame, kind: str) -> Tree:
    tree = Tree(f"[bold]{asset_id}[/bold] ({kind})")
    up = lin[lin["direction"] == "ancestor"]

    def grow(node, aid, seen):
        for r in up[up["via"] == aid].itertuples(index=False):
            label = f"{r.id} ({r.kind}) [dim]{r.relation}" + (f", run {r.flow_run_id}" if _cell(r.flow_run_id) else "") + "[/dim]"
            child = node.add(label)
            if r.id not in seen:
                grow(child, r.id, seen | {r.id})

    grow(tree.add("derived from"), asset_id, {asset_id})
    down = lin[lin["direction"] == "descendant"]
    if len(down):
        d = tree.add("used by")
        for r in down.itertuples(index=False):
            d.add(f"{r.id} ({r.kind}) [dim]depth {r.depth}, {r.relation}[/dim]")
    return tree


@app.command("show")
def show(ctx: typer.Context, asset_id: str = typer.Argument(..., help="asset id, e.g. policy:0123abcd…")):
    """Metadata of one asset and its lineage tree (ancestors and descendants)."""
    cat = _catalog(ctx)
    try:
        row = cat.get(asset_id)
        lin = cat.lineage(asset_id, descendants=True)
    except UnknownAssetError as exc:
        _fail(str(exc))
    meta = Table(show_header=False, title=asset_id)
    meta.add_column("field")
    meta.add_column("value", overflow="fold")
    for k, v in row.items():
        meta.add_row(k, _cell(v))
    console.print(meta)
    console.print(_lineage_tree(asset_id, lin, row["kind"]))


@app.command("sql")
def sql(ctx: typer.Context, query: str = typer.Argument(..., help="SQL over assets, lineage, fixes, velocities"),
        max_rows: int = typer.Option(200, "--max-rows")):
    """Run read-only SQL and print the result."""
    try:
        df = _catalog(ctx).sql(query)
    except Exception as exc:  # DuckDB parser/binder errors: report, do not trace back
        _fail(f"{type(exc).__name__}: {exc}", 2)
    console.print(_table(df, title=f"{len(df)} row(s)", max_rows=max_rows))


@app.command("export-stac")
def export_stac_cmd(ctx: typer.Context, out_dir: Path = typer.Argument(..., help="folder for the static STAC catalog")):
    """Write a self-contained static STAC catalog (one collection per kind)."""
    from .stac import export_stac

    path = export_stac(_catalog(ctx), out_dir)
    console.print(f"wrote {path}")


@app.command("map")
def map_cmd(ctx: typer.Context, asset_id: str = typer.Argument(..., help="a policy, or a mission/deployment with policies in its lineage"),
            out: Path = typer.Option(..., "-o", "--out", help="output HTML file"),
            title: Optional[str] = typer.Option(None, "--title")):
    """Offline HTML map: a policy, or all policies linked to a mission (via lineage)."""
    from .maps import mission_map, policy_map

    cat = _catalog(ctx)
    try:
        row = cat.get(asset_id)
        if row["kind"] == "policy":
            path = policy_map(cat.open(asset_id), out, title=title)
        elif row["kind"] not in MAPPABLE_GROUPS:
            _fail(f"{asset_id} is a {row['kind']}; map draws a policy, or the policies of a "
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
    except (UnknownAssetError, CorruptArtifactError, ValueError) as exc:
        _fail(str(exc))
    console.print(f"wrote {path}")
