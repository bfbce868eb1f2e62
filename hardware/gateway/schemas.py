"""The drifter protocol's messages (pydantic): what the gateway's routes take and answer, what
``hardware.gateway.client`` sends and parses, and what the OpenAPI document shows.

Depends on pydantic only, so the drifter's agent can import it without the shore's FastAPI and
SQLAlchemy. Times are UTC (ISO 8601), sizes in bytes, battery in volts.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Optional

from pydantic import BaseModel, Field

MiB = 1024 * 1024
SHA256 = r"^[0-9a-f]{64}$"
BOOT = r"^[0-9a-f]{32}$"
DRIFTER = r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$"
MAX_SEQ = 2**62


class FileIn(BaseModel):
    variant: str = Field(min_length=1, max_length=64)
    phase: str = Field(min_length=1, max_length=64)
    sha256: str = Field(pattern=SHA256)
    size: int = Field(ge=0)
    policy_id: str = Field(min_length=1, max_length=128)
    policy_version: int = Field(ge=0, le=MAX_SEQ)
    valid_from: datetime
    valid_to: datetime
    expires: datetime
    drifter: Optional[str] = Field(default=None, pattern=DRIFTER,
                                   description="a reach file's one drifter (null: a whole file, for every drifter "
                                               "of the variant); the drifter is sent it instead of the whole file")


class PolicySetIn(BaseModel):
    name: str = Field(min_length=1, max_length=128)
    mission: Optional[str] = Field(default=None, max_length=128)
    valid_from: datetime
    valid_to: datetime
    default_variant: Optional[str] = Field(default=None, max_length=64,
                                           description="variant of every drifter the assignment does not name")
    assignment: dict[str, str] = Field(default_factory=dict, description="drifter id -> path variant")
    files: list[FileIn] = Field(min_length=1, max_length=10000)


class PolicySetOut(BaseModel):
    id: int
    name: str
    mission: Optional[str]
    valid_from: datetime
    valid_to: datetime
    default_variant: Optional[str]
    files: int
    drifters: int
    created: datetime
    reaches: dict[str, int] = Field(default_factory=dict,
                                    description="drifter -> its reach files in the set (the files cut to its reach)")


class BlobOut(BaseModel):
    sha256: str
    size: int
    created: bool


class ManifestFile(BaseModel):
    sha256: str
    size: int
    phase: str
    policy_id: str
    policy_version: int
    valid_from: datetime
    valid_to: datetime
    expires: datetime
    url: str


class ManifestSet(BaseModel):
    set_id: int
    name: str
    mission: Optional[str]
    variant: str
    valid_from: datetime
    valid_to: datetime
    files: list[ManifestFile]


class Manifest(BaseModel):
    drifter: str
    generated: datetime
    now: Optional[ManifestSet]
    next: Optional[ManifestSet]


class ChunkReceipt(BaseModel):
    chunk_id: int
    drifter: str
    boot: str
    first_seq: int
    last_seq: int
    sha256: str
    received: int
    accepted: int
    quarantined: int
    reasons: dict[str, int]
    held: bool = Field(default=False, description="arrived ahead of a gap in the boot's seq: stored, and "
                                                  "checked once the chunks before it arrive")


class ChunkInfo(ChunkReceipt):
    created: datetime
    collected: Optional[datetime]


class QuarantineRow(BaseModel):
    line_no: int
    reason: str
    detail: str
    line: str


class CollectedIn(BaseModel):
    ids: list[Annotated[int, Field(ge=1, le=MAX_SEQ)]] = Field(max_length=100000)


class CollectedOut(BaseModel):
    marked: int


class StatusIn(BaseModel):
    installed: list[str] = Field(default_factory=list, max_length=1000, description="installed policy ids")
    set_id: Optional[int] = Field(default=None, ge=1, le=MAX_SEQ)
    battery: Optional[float] = Field(default=None, ge=0, le=100, description="volts")
    rejected: dict[str, Annotated[str, Field(max_length=300)]] = Field(
        default_factory=dict, max_length=1000, description="sha256 -> why the last sync refused that policy file")


class QuarantinedLineIn(BaseModel):
    offset: int = Field(ge=0, le=MAX_SEQ, description="byte offset of the line in its log file")
    length: int = Field(ge=0, le=MAX_SEQ, description="bytes, without the newline")
    reason: str = Field(min_length=1, max_length=64)
    sha256: str = Field(pattern=SHA256)
    head: str = Field(max_length=512, description="the line's first bytes (UTF-8, invalid bytes replaced)")


class QuarantineRecordIn(BaseModel):
    """What a drifter could not upload as a chunk: the bad lines of a byte range of one log
    file, or a whole chunk the gateway refused (``boot``/``first_seq``/``last_seq``: its key,
    so the gateway stops waiting for it)."""

    log: str = Field(min_length=1, max_length=256, description="log file name")
    start: int = Field(ge=0, le=MAX_SEQ, description="byte range of the log file covered: start")
    end: int = Field(ge=0, le=MAX_SEQ, description="byte range of the log file covered: end (exclusive)")
    boot: Optional[str] = Field(default=None, pattern=BOOT)
    first_seq: Optional[int] = Field(default=None, ge=0, le=MAX_SEQ)
    last_seq: Optional[int] = Field(default=None, ge=0, le=MAX_SEQ)
    detail: str = Field(default="", max_length=2000)
    lines: list[QuarantinedLineIn] = Field(default_factory=list, max_length=1000)
    omitted: int = Field(default=0, ge=0, le=MAX_SEQ, description="further bad lines not listed")


class QuarantineReceipt(BaseModel):
    id: int
    drifter: str
    key: str
    lines: int


class QuarantineRecordOut(QuarantineRecordIn):
    id: int
    drifter: str
    key: str
    created: datetime


class FleetRow(BaseModel):
    drifter: str
    revoked: bool
    last_contact: Optional[datetime]
    last_fix: Optional[datetime]
    lat: Optional[float]
    lon: Optional[float]
    mode: Optional[str]
    battery: Optional[float]
    installed: list[str]
    set_id: Optional[int]
    rejected: dict[str, str] = Field(default_factory=dict, description="sha256 -> reason: policies the drifter refused")
    quarantined_on_board: int = Field(default=0, description="log lines the drifter could not upload as fixes")


class AuthEventOut(BaseModel):
    t: datetime
    status: int
    method: str
    path: str
    identity: Optional[str]
    reason: str


class Health(BaseModel):
    ok: bool
    schema_revision: str


class TrackChunk(BaseModel):
    chunk_id: int
    drifter: str
    points: list[tuple[float, float, float]] = Field(
        description="[t (Unix seconds, UTC), lat, lon (degrees, WGS84)] of the chunk's accepted fixes that have a "
                    "position, in seq order, thinned to one per every_s seconds")


class TracksOut(BaseModel):
    chunks: list[TrackChunk]
    next_after_id: int = Field(description="pass as after_id to get only the chunks checked after these")
    more: bool = Field(description="the limit cut the answer: ask again with next_after_id")


class GridOut(BaseModel):
    """A policy grid (metres in ``epsg``): west/south cell edges x0/y0, cell sizes dx/dy, nx columns, ny rows."""

    epsg: int
    x0: float
    y0: float
    dx: float
    dy: float
    nx: int
    ny: int


Runs = list[tuple[int, int, int]]
RUNS = ("cells as row runs [iy, ix_from, ix_to) (to exclusive), iy counted from the south edge "
        "(the policy file's [iy, ix], y up)")


class RegionLayer(BaseModel):
    """One policy file of the signed set: its water (not the avoid set), danger D and lanes L
    (SPEC §6: ``hardware.regions.controller_masks``), as row runs on its grid."""

    sha256: str
    region_id: str
    variant: str
    phase: str
    policy_id: str
    policy_version: int
    windows: list[tuple[datetime, datetime]]
    grid: GridOut
    water: Runs = Field(description="water: " + RUNS)
    danger: Runs = Field(description="danger D (within v_shore_threshold_s of the shore band): " + RUNS)
    lanes: Runs = Field(description="lanes L (the path's centre and the cells within v_center_threshold_s of it): "
                                    + RUNS)


class RegionsOut(BaseModel):
    at: datetime = Field(description="the time the layers serve (UTC)")
    targets_version: Optional[int] = Field(description="version of the signed targets the layers come from; "
                                                       "null: the gateway holds no signed set")
    layers: list[RegionLayer]
    notes: list[str] = Field(default_factory=list, description="files or metadata left out, and why")
