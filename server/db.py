"""Engine, sessions and migrations. Alembic is the only path to the schema.

SQLite runs in WAL mode, and every transaction starts with ``BEGIN IMMEDIATE``: a participant's
turn is a read-then-write, and taking the write lock up front keeps two concurrent requests of
one participant from both reading the same open turn (the second waits, then sees it resolved).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path

from alembic import command
from alembic.config import Config
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.orm import Session, sessionmaker

MIGRATIONS = Path(__file__).resolve().parent.parent / "migrations"


def driver_url(url: str) -> str:
    """``postgresql://...`` means psycopg 3 (the driver the project installs), not psycopg2."""
    for plain in ("postgresql://", "postgres://"):
        if url.startswith(plain):
            return "postgresql+psycopg://" + url.removeprefix(plain)
    return url


def make_engine(url: str) -> Engine:
    url = driver_url(url)
    if not url.startswith("sqlite"):
        # Each worker process has its own pool; 5 + 10 connections each stays far below
        # PostgreSQL's default limit of 100 for a few workers.
        return create_engine(url, pool_pre_ping=True, pool_size=5, max_overflow=10)
    engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30})

    @event.listens_for(engine, "connect")
    def _sqlite_pragmas(dbapi_connection, _record):
        dbapi_connection.isolation_level = None  # let the "begin" hook below own transactions
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=NORMAL")  # durable across process crashes in WAL
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA busy_timeout=30000")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _begin_immediate(connection):
        connection.exec_driver_sql("BEGIN IMMEDIATE")

    return engine


#: What routes open a session with: ``with db() as session:``.
Sessions = Callable[[], AbstractContextManager[Session]]


def make_sessions(engine: Engine) -> Sessions:
    """Session factory; for SQLite, sessions of one process also take turns on a Python lock.

    SQLite has one writer at a time, and its busy handler makes waiters sleep and retry, so
    under load a request can wait long while newer ones barge ahead. Queueing on a lock in the
    process hands the database over at once instead. Each route opens and closes its session
    within one worker-thread call (see ``deps``), so the lock is never held across threads.
    Other processes on the same file still wait through SQLite's busy timeout.
    """
    factory = sessionmaker(engine, expire_on_commit=False)
    if engine.dialect.name != "sqlite":
        return factory
    lock = threading.Lock()

    @contextmanager
    def serial() -> Iterator[Session]:
        with lock, factory() as session:
            yield session

    return serial


def alembic_config(url: str) -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    config.set_main_option("sqlalchemy.url", driver_url(url).replace("%", "%%"))
    return config


def migrate(url: str) -> None:
    """Bring the database to the newest schema (``alembic upgrade head``)."""
    command.upgrade(alembic_config(url), "head")
