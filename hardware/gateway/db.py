"""Engine and schema: SQLite (WAL) by default, any SQLAlchemy URL (PostgreSQL) for a shared
deployment; the schema is brought to Alembic's ``head`` when the gateway starts."""

from __future__ import annotations

import threading
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.script import ScriptDirectory
from sqlalchemy import create_engine, event
from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session, sessionmaker

MIGRATIONS = Path(__file__).parent / "migrations"


def normalize_url(url: str) -> str:
    """``postgresql://`` means psycopg 3 (the installed driver); a bare path means SQLite."""
    if "://" not in url:
        return f"sqlite:///{Path(url).resolve()}"
    if url.startswith("postgresql://") or url.startswith("postgres://"):
        return "postgresql+psycopg://" + url.split("://", 1)[1]
    return url


def make_engine(url: str) -> Engine:
    """An engine with SQLite in WAL mode (readers never block the one writer), a 10 s busy
    timeout and foreign keys on; PostgreSQL with a connection pool sized for the thread pool."""
    url = normalize_url(url)
    if url.startswith("sqlite"):
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 10.0},
                               pool_size=20, max_overflow=20)

        @event.listens_for(engine, "connect")
        def _pragmas(dbapi_conn, _record):  # per connection: WAL persists, the others do not
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute("PRAGMA busy_timeout=10000")
            cur.close()
            dbapi_conn.isolation_level = None  # SQLAlchemy emits BEGIN itself (below)

        @event.listens_for(engine, "begin")
        def _begin(conn):
            # A writer takes the lock up front: a deferred transaction that reads and then
            # writes gets SQLITE_BUSY at once (no waiting) when another writer got in between.
            conn.exec_driver_sql("BEGIN IMMEDIATE" if conn.get_execution_options().get("write") else "BEGIN")

        return engine
    return create_engine(url, pool_size=20, max_overflow=20, pool_pre_ping=True)


def alembic_config(engine: Engine):
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.attributes["engine"] = engine
    return cfg


def upgrade(engine: Engine) -> str:
    """Run ``alembic upgrade head`` on ``engine``; returns the head revision."""
    cfg = alembic_config(engine)
    command.upgrade(cfg, "head")
    return ScriptDirectory.from_config(cfg).get_current_head()


def sessions(engine: Engine) -> tuple[sessionmaker, sessionmaker]:
    """``(read, write)`` session factories; the write one takes SQLite's lock at BEGIN.

    On SQLite the writers of this process also queue on one in-process lock (held for the
    ``with`` block): SQLite has one writer anyway, and its busy handler makes waiting writers
    poll with sleeps, which under 200 concurrent uploads ran past the busy timeout (500s) while
    the lock sat idle between polls. Other processes (``driftnav fleet add``) still meet the
    busy timeout. PostgreSQL writers run concurrently (row locks)."""
    read = sessionmaker(engine, expire_on_commit=False)
    if engine.dialect.name != "sqlite":
        return read, sessionmaker(engine.execution_options(write=True), expire_on_commit=False)
    locked = type("LockedWriteSession", (Session,), {"_write_lock": threading.RLock(),
                                                      "__enter__": _locked_enter, "__exit__": _locked_exit})
    return read, sessionmaker(engine.execution_options(write=True), class_=locked, expire_on_commit=False)


def _locked_enter(self):
    self._write_lock.acquire()
    return Session.__enter__(self)


def _locked_exit(self, *exc):
    try:
        return Session.__exit__(self, *exc)
    finally:
        self._write_lock.release()
