"""Where a run writes: one root folder with the catalog, the download cache and the work files.

Default root: ``$DRIFTNAV_HOME``, else ``./driftnav-data``. The catalog lives in ``<root>/catalog``
unless ``$DRIFTNAV_CATALOG`` names another store (a folder or an ``s3://`` URL).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path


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
