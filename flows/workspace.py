"""Where a run writes: one root folder with the catalog, the download cache and the work files.

Default root: ``$DRIFTNAV_HOME``, else ``./driftnav-data``. The catalog lives in ``<root>/catalog``
unless ``$DRIFTNAV_CATALOG`` names another store (a folder or an ``s3://`` URL).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from catalog.atomic import probe_writable


@dataclass(frozen=True)
class Workspace:
    root: Path

    @classmethod
    def at(cls, root: str | Path | None = None) -> "Workspace":
        return cls(Path(root or os.environ.get("DRIFTNAV_HOME") or "driftnav-data").resolve())

    @property
    def catalog_root(self) -> str:
        return os.environ.get("DRIFTNAV_CATALOG") or str(self.root / "catalog")

    @property
    def cache_dir(self) -> Path:
        """Downloaded and generated forecasts, content-addressed (``tasks.ingest.sources``)."""
        return self.root / "cache"

    def run_dir(self, region_id: str, date: str) -> Path:
        """Inputs, policies and plots of one region and operational day."""
        return self.root / "work" / region_id / date

    def check_writable(self) -> None:
        """Fail at the start of a run, in one line naming the flag to change, when the run could
        not write its files (``--out``/``DRIFTNAV_HOME``) or register them (``--catalog``/
        ``DRIFTNAV_CATALOG``; the catalog's own check). Creates the root folder."""
        try:
            probe_writable(self.root)
        except OSError as exc:
            raise WorkspaceNotWritableError(
                f"workspace {self.root} is not writable ({exc.strerror or exc}); pass a writable folder "
                "with --out or DRIFTNAV_HOME") from None
        from catalog import Catalog

        Catalog(self.catalog_root).check_writable()


class WorkspaceNotWritableError(PermissionError):
    """The workspace root cannot be written (message names ``--out``/``DRIFTNAV_HOME``)."""
