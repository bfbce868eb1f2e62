"""The gateway's tables (SQLAlchemy 2 declarative). Alembic's ``migrations/versions`` create the
same schema; ``tests/test_gateway.py`` checks that the two never drift apart.

Times are stored as UTC (``UTCDateTime`` re-attaches the zone SQLite forgets). Sizes in bytes.
"""

from __future__ import annotations

from datetime import datetime, timezone

from sqlalchemy import (BigInteger, Boolean, DateTime, Float, ForeignKey, Index, Integer, LargeBinary, String, Text,
                        TypeDecorator, UniqueConstraint)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column


class UTCDateTime(TypeDecorator):
    """A timezone-aware UTC datetime on every backend (SQLite returns naive values)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value, dialect):
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError(f"naive datetime {value!r}: the gateway stores UTC-aware times")
        value = value.astimezone(timezone.utc)
        return value.replace(tzinfo=None) if dialect.name == "sqlite" else value

    def process_result_value(self, value, dialect):
        if value is None:
            return None
        return value.replace(tzinfo=timezone.utc) if value.tzinfo is None else value.astimezone(timezone.utc)


class Base(DeclarativeBase):
    pass


class Identity(Base):
    """A drifter or an operator; ``token_hash`` = SHA-256 of the token's secret part."""

    __tablename__ = "identities"
    name: Mapped[str] = mapped_column(String(64), primary_key=True)
    role: Mapped[str] = mapped_column(String(16))  # "drifter" | "operator"
    token_hash: Mapped[str] = mapped_column(String(64))
    created: Mapped[datetime] = mapped_column(UTCDateTime())
    revoked: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)


class Blob(Base):
    """A policy file, opaque to the gateway: addressed by its SHA-256."""

    __tablename__ = "blobs"
    sha256: Mapped[str] = mapped_column(String(64), primary_key=True)
    size: Mapped[int] = mapped_column(BigInteger)
    data: Mapped[bytes] = mapped_column(LargeBinary)
    created: Mapped[datetime] = mapped_column(UTCDateTime())


class PolicySet(Base):
    """A published set of policy files for a time window, with the mission's assignment."""

    __tablename__ = "policy_sets"
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str] = mapped_column(String(128))
    mission: Mapped[str | None] = mapped_column(String(128), nullable=True)
    valid_from: Mapped[datetime] = mapped_column(UTCDateTime())
    valid_to: Mapped[datetime] = mapped_column(UTCDateTime())
    default_variant: Mapped[str | None] = mapped_column(String(64), nullable=True)
    created: Mapped[datetime] = mapped_column(UTCDateTime())
    published_by: Mapped[str] = mapped_column(String(64))


class PolicySetFile(Base):
    __tablename__ = "policy_set_files"
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    set_id: Mapped[int] = mapped_column(ForeignKey("policy_sets.id"), index=True)
    variant: Mapped[str] = mapped_column(String(64))
    phase: Mapped[str] = mapped_column(String(64))
    sha256: Mapped[str] = mapped_column(ForeignKey("blobs.sha256"))
    size: Mapped[int] = mapped_column(BigInteger)
    policy_id: Mapped[str] = mapped_column(String(128))
    policy_version: Mapped[int] = mapped_column(BigInteger)
    valid_from: Mapped[datetime] = mapped_column(UTCDateTime())
    valid_to: Mapped[datetime] = mapped_column(UTCDateTime())
    expires: Mapped[datetime] = mapped_column(UTCDateTime())
    # a reach file (the policy cut to one drifter's reach): that drifter only; None: every drifter of the variant
    drifter: Mapped[str | None] = mapped_column(String(64), nullable=True)


class Assignment(Base):
    __tablename__ = "assignments"
    set_id: Mapped[int] = mapped_column(ForeignKey("policy_sets.id"), primary_key=True)
    drifter: Mapped[str] = mapped_column(String(64), primary_key=True)
    variant: Mapped[str] = mapped_column(String(64))


class Boot(Base):
    """What the gateway has accepted of one boot of one drifter (for the context checks)."""

    __tablename__ = "boots"
    drifter: Mapped[str] = mapped_column(String(64), primary_key=True)
    boot: Mapped[str] = mapped_column(String(32), primary_key=True)
    started: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    max_seq: Mapped[int] = mapped_column(BigInteger)
    last_t: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    # the highest last_seq of the chunks checked so far (or given up by the drifter): a chunk
    # starting beyond covered + 1 waits (held) until the chunks before it arrive
    covered: Mapped[int] = mapped_column(BigInteger, server_default="-1")


class Chunk(Base):
    """One uploaded log chunk, stored once per key; ``response`` is the receipt, replayed as is."""

    __tablename__ = "chunks"
    __table_args__ = (UniqueConstraint("drifter", "boot", "first_seq", "last_seq", name="uq_chunk_key"),
                      Index("ix_chunks_collected", "collected"))
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    drifter: Mapped[str] = mapped_column(String(64), index=True)
    boot: Mapped[str] = mapped_column(String(32))
    first_seq: Mapped[int] = mapped_column(BigInteger)
    last_seq: Mapped[int] = mapped_column(BigInteger)
    body_sha256: Mapped[str] = mapped_column(String(64))
    received: Mapped[int] = mapped_column(Integer)
    accepted: Mapped[int] = mapped_column(Integer)
    quarantined: Mapped[int] = mapped_column(Integer)
    accepted_body: Mapped[bytes] = mapped_column(LargeBinary)
    response: Mapped[str] = mapped_column(Text)
    created: Mapped[datetime] = mapped_column(UTCDateTime())
    collected: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    held: Mapped[bool] = mapped_column(Boolean, server_default="0")  # arrived ahead of a gap, not checked yet
    held_body: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)  # its bytes while held


class QuarantinedLine(Base):
    __tablename__ = "quarantine"
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    chunk_id: Mapped[int] = mapped_column(ForeignKey("chunks.id"), index=True)
    line_no: Mapped[int] = mapped_column(Integer)
    reason: Mapped[str] = mapped_column(String(64))
    detail: Mapped[str] = mapped_column(Text)
    line: Mapped[bytes] = mapped_column(LargeBinary)


class DrifterStatus(Base):
    __tablename__ = "drifter_status"
    drifter: Mapped[str] = mapped_column(String(64), primary_key=True)
    last_contact: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    last_fix_t: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    lat: Mapped[float | None] = mapped_column(Float, nullable=True)
    lon: Mapped[float | None] = mapped_column(Float, nullable=True)
    mode: Mapped[str | None] = mapped_column(String(16), nullable=True)
    battery: Mapped[float | None] = mapped_column(Float, nullable=True)
    installed: Mapped[str | None] = mapped_column(Text, nullable=True)  # JSON list of policy ids
    set_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    rejected: Mapped[str | None] = mapped_column(Text, nullable=True)  # JSON {sha256: reason} of the last sync


class DrifterQuarantine(Base):
    """Log lines a drifter could not put in any chunk (unparseable, oversize, or a chunk the
    gateway refused), as the drifter reported them; ``key`` names the log bytes they came from."""

    __tablename__ = "drifter_quarantine"
    __table_args__ = (UniqueConstraint("drifter", "key", name="uq_drifter_quarantine_key"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    drifter: Mapped[str] = mapped_column(String(64), index=True)
    key: Mapped[str] = mapped_column(String(64))
    # a chunk the gateway refused: its key, so the chunks after it need not wait for it
    boot: Mapped[str | None] = mapped_column(String(32), nullable=True)
    first_seq: Mapped[int | None] = mapped_column(BigInteger, nullable=True)
    last_seq: Mapped[int | None] = mapped_column(BigInteger, nullable=True)
    body_sha256: Mapped[str] = mapped_column(String(64))
    lines: Mapped[int] = mapped_column(Integer)
    record: Mapped[str] = mapped_column(Text)  # the record as uploaded (JSON)
    created: Mapped[datetime] = mapped_column(UTCDateTime())


class AuthEvent(Base):
    """Every refused request (401/403), for the operator's audit."""

    __tablename__ = "auth_events"
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    t: Mapped[datetime] = mapped_column(UTCDateTime())
    status: Mapped[int] = mapped_column(Integer)
    method: Mapped[str] = mapped_column(String(8))
    path: Mapped[str] = mapped_column(String(512))
    identity: Mapped[str | None] = mapped_column(String(64), nullable=True)
    reason: Mapped[str] = mapped_column(String(128))


class TufMetadata(Base):
    """The fleet's signed TUF metadata as the signing side uploaded it (``N.root.json``,
    ``targets.json``, ``snapshot.json``, ``timestamp.json``); opaque to the gateway."""

    __tablename__ = "tuf_metadata"
    name: Mapped[str] = mapped_column(String(64), primary_key=True)
    body: Mapped[bytes] = mapped_column(LargeBinary)
    created: Mapped[datetime] = mapped_column(UTCDateTime())
