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
