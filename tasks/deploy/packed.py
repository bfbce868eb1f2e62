"""One signed policy file on disk and what publishing it needs (shared by the whole files of
tasks.deploy.publish and the per-drifter reach files of tasks.deploy.reach)."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

from catalog.atomic import atomic_output
from hardware.policy_file import read_header


@dataclass(frozen=True)
class PackedFile:
    """One signed policy file on disk, with what the gateway's publish call needs; ``drifter``:
    the one drifter a reach file is for (None: a whole file, for every drifter of its variant)."""

    variant: str
    phase: str
    path: str
    sha256: str
    size: int
    policy_id: str
    policy_version: int
    valid_from: str
    valid_to: str
    expires: str
    drifter: str | None = None


def write_packed(data: bytes, out_dir, *, drifter: str | None = None) -> PackedFile:
    """Write signed policy-file bytes to ``out_dir/<variant>-<phase>.dnp`` (atomic: no partial
    file is ever visible) and describe them."""
    h = read_header(data)
    path = Path(out_dir) / f"{h['path_variant']}-{h['tide_phase']}.dnp"
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as tmp:
        Path(tmp).write_bytes(data)
    return PackedFile(variant=h["path_variant"], phase=h["tide_phase"], path=str(path),
                      sha256=hashlib.sha256(data).hexdigest(), size=len(data), policy_id=h["policy_id"],
                      policy_version=h["policy_version"], valid_from=h["windows"][0][0],
                      valid_to=h["windows"][-1][1], expires=h["expires"], drifter=drifter)
