"""Where a run writes: one root folder with the catalog, the download cache and the work files.

Default root: ``$DRIFTNAV_HOME``, else ``./driftnav-data``. The catalog lives in ``<root>/catalog``
unless ``$DRIFTNAV_CATALOG`` names another store (a folder or an ``s3://`` URL). Both defaults are
resolved once, by ``flows.settings.Settings`` (the one reader of the environment).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from flows.settings import Settings
from catalog.atomic import probe_writable


@dataclass(frozen=True)
class Workspace:
    """A workspace root (absolute) and the catalog root its runs register in."""

    root: Path
    catalog: str | None = None

    @classmethod
    def at(cls, root: str | Path | None = None, *, catalog: str | None = None,
           settings: Settings | None = None) -> "Workspace":
        """The workspace ``root`` (``--workspace``; default ``$DRIFTNAV_HOME``, else
        ``./driftnav-data``) with its catalog (``catalog``, else ``$DRIFTNAV_CATALOG``, else
        ``<root>/catalog``)."""
        s = settings or Settings.from_env()
        path = s.workspace_root(root)
        return cls(path, s.catalog_root(path, catalog))

    @property
    def catalog_root(self) -> str:
        return self.catalog or str(self.root / "catalog")

    @property
    def cache_dir(self) -> Path:
        """Downloaded and generated forecasts, content-addressed (``tasks.ingest.sources``)."""
        return self.root / "cache"

    def run_dir(self, region_id: str, date: str) -> Path:
        """Inputs, policies and plots of one region and operational day."""
        return self.root / "work" / region_id / date

    def figures_dir(self) -> Path:
        """Figures a command draws (``tides plot``, ``experiment``) unless ``-o`` names a file:
        inside the workspace, never the source tree."""
        return self.root / "figures"

    def experiments_dir(self) -> Path:
        """``driftnav experiment``'s runs, and its figures in ``figures/`` (the daily summary
        shows them): inside the workspace, never the source tree."""
        return self.root / "experiments"

    def check_writable(self) -> None:
        """Fail at the start of a run, in one line naming the flag to change, when the run could
        not write its files (``--workspace``/``DRIFTNAV_HOME``) or register them (``--catalog``/
        ``DRIFTNAV_CATALOG``; the catalog's own check). Creates the root folder."""
        try:
            probe_writable(self.root)
        except OSError as exc:
            raise WorkspaceNotWritableError(
                f"workspace {self.root} is not writable ({exc.strerror or exc}); pass a writable folder "
                "with --workspace or DRIFTNAV_HOME") from None
        from catalog import Catalog  # the catalog package loads DuckDB: only when a run checks it

        Catalog(self.catalog_root).check_writable()


class WorkspaceNotWritableError(PermissionError):
    """The workspace root cannot be written (message names ``--workspace``/``DRIFTNAV_HOME``)."""
