"""A drifter's enrolment: which region it works in, the CRS of that region's policies, and its
id — recorded once in the state folder, read by ``driftnav onboard`` and ``driftnav agent``.

File ``<state>/enrolment.json``::

    {"region": "walnut_grove", "crs": "EPSG:32610", "drifter": "fsn-07"}

``region`` is required; ``crs`` ("EPSG:n") and ``drifter`` may be null (then any CRS is accepted
and the program asks for the id on its command line). The agent records it on its first run
(``driftnav agent --region ID [--crs EPSG:n]``) with :func:`record_enrolment`; the on-board
program only reads it (:func:`read_enrolment`), so a drifter cannot start steering in a region
nobody enrolled it in. Written atomically (temp file, fsync, rename, fsync of the folder).
Standard library only: it runs on the drifter.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import asdict, dataclass
from pathlib import Path

ENROLMENT_FILE = "enrolment.json"
_CRS = re.compile(r"^EPSG:\d{4,6}$")
_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


@dataclass(frozen=True)
class Enrolment:
    """region: region id the drifter accepts policies of; crs: "EPSG:n" of those policies or None
    (any); drifter: the drifter's id (the fix log's ``drifter`` field) or None."""

    region: str
    crs: str | None = None
    drifter: str | None = None


def enrolment_path(state_dir) -> Path:
    return Path(state_dir) / ENROLMENT_FILE


def _check(rec, where: str) -> Enrolment:
    if not isinstance(rec, dict):
        raise ValueError(f"{where} must hold a JSON object with \"region\" (re-enrol with driftnav agent --region ID)")
    unknown = set(rec) - {"region", "crs", "drifter"}
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {sorted(unknown)}; known: region, crs, drifter")
    region, crs, drifter = rec.get("region"), rec.get("crs"), rec.get("drifter")
    if not isinstance(region, str) or not _ID.match(region):
        raise ValueError(f"{where}: \"region\" {region!r} is not a region id (driftnav agent --region ID)")
    if crs is not None:
        crs = str(crs).upper()
        if not _CRS.match(crs):
            raise ValueError(f"{where}: \"crs\" {rec.get('crs')!r} is not EPSG:n (driftnav agent --crs EPSG:n)")
    if drifter is not None and (not isinstance(drifter, str) or not _ID.match(drifter)):
        raise ValueError(f"{where}: \"drifter\" {drifter!r} is not a drifter id (driftnav agent --drifter ID)")
    return Enrolment(region, crs, drifter)


def read_enrolment(state_dir) -> Enrolment:
    """The enrolment recorded in ``state_dir``; ValueError (one line, naming the command that
    records it) when the file is missing or malformed."""
    p = enrolment_path(state_dir)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ValueError(f"{p} not found: this drifter is not enrolled (run driftnav agent --state "
                         f"{state_dir} --region ID [--crs EPSG:n] once)") from None
    try:
        rec = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p} is not JSON ({exc.msg}); re-enrol with driftnav agent --region ID") from None
    return _check(rec, str(p))


def record_enrolment(state_dir, *, region: str, crs: str | None = None, drifter: str | None = None) -> Enrolment:
    """Record the enrolment on first use and return it. Later calls with the same region (and
    CRS/drifter where both are given) return the recorded one, filling in a CRS or id that was
    null; a different region, CRS or id raises ValueError rather than move a drifter silently."""
    new = _check({"region": region, "crs": crs, "drifter": drifter}, "enrolment")
    p = enrolment_path(state_dir)
    if p.exists():
        old = read_enrolment(state_dir)
        for key in ("region", "crs", "drifter"):
            a, b = getattr(old, key), getattr(new, key)
            if a is not None and b is not None and a != b:
                raise ValueError(f"{p} enrols this drifter with {key}={a!r}, not {b!r}; delete the file to re-enrol")
        merged = Enrolment(old.region, old.crs or new.crs, old.drifter or new.drifter)
        if merged == old:
            return old
        new = merged
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(json.dumps(asdict(new), sort_keys=True) + "\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, p)
    fd = os.open(p.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    return new
