"""Engine, sessions and migrations. Alembic is the only path to the schema.

SQLite runs in WAL mode, and every transaction starts with ``BEGIN IMMEDIATE``: a participant's
turn is a read-then-write, and taking the write lock up front keeps two concurrent requests of
one participant from both reading the same open turn (the second waits, then sees it resolved).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import TypeVar

from alembic import command
from alembic.config import Config
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.orm import Session, sessionmaker
from starlette.concurrency import run_in_threadpool

T = TypeVar("T")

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


class Sessions:
    """Where routes get their sessions: ``with db() as session``, or ``await db.run(work)``.

    SQLite has one writer at a time, and its busy handler makes waiters sleep and retry, so
    under load a request can wait long while newer ones barge ahead. Sessions of one process
    therefore take turns on a Python lock, which hands the database over at once instead;
    other processes on the same file still wait through SQLite's busy timeout.

    ``run`` does a route's work in one session and commits nothing itself. For SQLite the work
    runs on the event loop: it is serial anyway, and handing every request to a worker thread
    and back (a GIL hand-over each way) doubled the turn latency under load. For PostgreSQL,
    whose sessions work in parallel, it runs in the thread pool. Long work (exports) stays in
    sync routes, which FastAPI runs in the thread pool, under the same lock.
    """

    def __init__(self, engine: Engine):
        self._factory = sessionmaker(engine, expire_on_commit=False)
        self.serial = engine.dialect.name == "sqlite"
        self._lock = threading.Lock()

    @contextmanager
    def __call__(self) -> Iterator[Session]:
        with self._lock if self.serial else nullcontext(), self._factory() as session:
            yield session

    async def run(self, work: Callable[[Session], T]) -> T:
        if self.serial:
            return self._work(work)
        return await run_in_threadpool(self._work, work)

    def _work(self, work: Callable[[Session], T]) -> T:
        with self() as session:
            return work(session)


def alembic_config(url: str) -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    config.set_main_option("sqlalchemy.url", driver_url(url).replace("%", "%%"))
    return config


def migrate(url: str) -> None:
    """Bring the database to the newest schema (``alembic upgrade head``)."""
    command.upgrade(alembic_config(url), "head")
