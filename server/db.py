"""Engine, sessions and migrations. Alembic is the only path to the schema.

SQLite runs in WAL mode, and every transaction starts with ``BEGIN IMMEDIATE``: a participant's
turn is a read-then-write, and taking the write lock up front keeps two concurrent requests of
one participant from both reading the same open turn (the second waits, then sees it resolved).
What only reads (the monitor, exports) uses a read-only engine instead: a plain ``BEGIN`` in
WAL mode is a snapshot that neither takes nor waits for the write lock; on PostgreSQL a
``REPEATABLE READ, READ ONLY`` transaction is the same.
"""

from __future__ import annotations

import asyncio
import fcntl
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import TypeVar

import anyio
import anyio.to_thread
from alembic import command
from alembic.config import Config
from sqlalchemy import Connection, Engine, create_engine, event, make_url
from sqlalchemy.exc import DisconnectionError
from sqlalchemy.orm import Session, sessionmaker

from server.keys import private_file

T = TypeVar("T")

MIGRATIONS = Path(__file__).resolve().parent.parent / "migrations"


def driver_url(url: str) -> str:
    """``postgresql://...`` means psycopg 3 (the driver the project installs), not psycopg2."""
    for plain in ("postgresql://", "postgres://"):
        if url.startswith(plain):
            return "postgresql+psycopg://" + url.removeprefix(plain)
    return url


def make_engine(url: str, read_only: bool = False) -> Engine:
    """The engine of the database at ``url``; ``read_only``: one whose transactions are
    snapshots that never take the write lock."""
    url = driver_url(url)
    if not url.startswith("sqlite"):
        # Each worker process has its own pool; 5 + 10 connections each stays far below
        # PostgreSQL's default limit of 100 for a few workers.
        options = {"pool_size": 5, "max_overflow": 10}
        if read_only:
            options["execution_options"] = {
                "isolation_level": "REPEATABLE READ",
                "postgresql_readonly": True,
            }
        engine = create_engine(url, **options)
        _ping_when_idle(engine)
        return engine
    engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30})

    @event.listens_for(engine, "connect")
    def _sqlite_pragmas(dbapi_connection, _record):
        dbapi_connection.isolation_level = None  # let the "begin" hook below own transactions
        cursor = dbapi_connection.cursor()
        # Before the first table of a new file, so that it can give freed pages back (an older
        # file is converted once by ``migrate``); see ``services.erasure``.
        cursor.execute("PRAGMA auto_vacuum=INCREMENTAL")
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=NORMAL")  # durable across process crashes in WAL
        cursor.execute("PRAGMA secure_delete=ON")  # deleted rows are overwritten with zeros
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA busy_timeout=30000")
        if read_only:
            cursor.execute("PRAGMA query_only=ON")
        else:
            cursor.execute("PRAGMA wal_autocheckpoint=0")  # a Checkpointer's thread does it
        cursor.close()

    begin = "BEGIN" if read_only else "BEGIN IMMEDIATE"

    @event.listens_for(engine, "begin")
    def _begin(connection):
        # On the driver's connection: through Core, the BEGIN cost a move more than SQLite did.
        connection.connection.driver_connection.execute(begin)

    return engine


#: A pooled PostgreSQL connection idle longer than this is tried before it is lent out.
IDLE_PING_SECONDS = 5.0


def _ping_when_idle(engine: Engine) -> None:
    """Lend out only live connections, but try only those that sat idle in the pool.

    ``pool_pre_ping`` tries every connection it lends (a ``SELECT 1``, one round trip more per
    request: an eighth of a move's server time). Under load a connection comes back to work
    within milliseconds; one that sat idle (a night, a database restart meanwhile) is tried
    first, and a dead one is replaced: the pool retries when a checkout raises
    ``DisconnectionError``.
    """

    @event.listens_for(engine, "checkin")
    def _idle_from(_dbapi_connection, record):
        record.info["idle_since"] = time.monotonic()

    @event.listens_for(engine, "checkout")
    def _try_if_idle(dbapi_connection, record, _proxy):
        since = record.info.get("idle_since")
        if since is not None and time.monotonic() - since > IDLE_PING_SECONDS:
            try:
                engine.dialect.do_ping(dbapi_connection)
            except Exception as error:
                raise DisconnectionError("a pooled connection was lost") from error


class Checkpointer:
    """Copies the SQLite write-ahead log into the database file, in a thread of its own.

    By default the writer whose commit takes the log past 1000 pages does that checkpoint, and
    its two fsyncs, before its commit returns: on the event loop that stopped every request
    for tens of milliseconds every few seconds under load (the move's p99). The server's
    writers never checkpoint (``wal_autocheckpoint=0``); this thread's passive checkpoint, every
    ``seconds``, waits for no reader or writer and runs without the GIL. Commits stay as
    durable as before (in the log, synchronous=NORMAL); the log is checkpointed when the last
    connection closes too, so tools that never start this lose nothing.
    """

    def __init__(self, database: str, seconds: float = 1.0):
        self.database, self.seconds = database, seconds
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="wal-checkpoint", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        connection = sqlite3.connect(self.database, isolation_level=None, timeout=30)
        try:
            while not self._stop.wait(self.seconds):
                connection.execute("PRAGMA wal_checkpoint(PASSIVE)")
        finally:
            connection.close()


class WriterTurns:
    """The writers of one SQLite file take turns: on a Python lock within a process, and on a
    lock file (``flock``, beside the database) across the processes of ``serve --workers``.

    SQLite has one writer at a time, and its busy handler makes a waiting writer sleep and
    retry (1, 2, 5 ... 100 ms), so under load a request can wait long while newer ones barge
    ahead; two workers on one file made that the rule. A waiter here is woken as soon as the
    database is free. The lock is held only while a session is open (a request's
    transaction, a millisecond or so), so blocking on it, even on the event loop, is short.
    Other programs on the file (``corridor backup``, a reader) still meet SQLite's own locking.
    """

    def __init__(self, database: str | None):
        self._thread_lock = threading.Lock()
        self._path = Path(database + ".lock") if database and database != ":memory:" else None
        self._file = None  # opened on first use, in the process that uses it

    def __enter__(self) -> None:
        self._thread_lock.acquire()
        if self._path is not None:
            if self._file is None:
                private_file(self._path)
                self._file = open(self._path, "a")  # kept for the life of the process
            fcntl.flock(self._file, fcntl.LOCK_EX)

    def __exit__(self, *exc) -> None:
        if self._file is not None:
            fcntl.flock(self._file, fcntl.LOCK_UN)
        self._thread_lock.release()


#: How many requests' work a process runs at once in the thread pool (PostgreSQL): more threads
#: only contend for the GIL. In three runs of 32 participants as fast as answered, 8 (or 4)
#: moved 17-24 % more turns per second than anyio's default 40 threads, with p99 a third to a
#: half lower; paced participants saw no difference (docs/server.md). The thread pool's other
#: users (the experimenter's exports and pages) keep anyio's own limit.
GAME_THREADS = 8


class Sessions:
    """Where routes get their database work done.

    - ``with db() as session``: an ORM session (the experimenter's pages, enrolment);
    - ``with db.read() as session``: a session for work that only reads (the monitor): a
      snapshot on the read-only engine, outside the writers' turns, so it never holds up a move;
    - ``with db.connection() as connection``: a Core connection for the participant's unit of
      work (``server.play.unit``), which begins and commits its transaction itself;
    - ``await db.offload(work)``: ``work()`` where the app runs database work, and
      ``await db.run(work)``: ``work(session)`` there, in an ORM session.

    On SQLite, writers take turns on the database (:class:`WriterTurns`), within a process and
    across the workers of one server, and work runs on the event loop: it is serial anyway,
    and handing every request to a worker thread and back (a GIL hand-over each way) doubled
    the turn latency under load. For PostgreSQL, whose sessions work in parallel, it runs in
    the thread pool, at most :data:`GAME_THREADS` at once. Long work (exports) stays in sync
    routes, which FastAPI runs in the thread pool, under the same turns.
    """

    def __init__(self, engine: Engine, read_engine: Engine | None = None):
        self._engine = engine
        self._kept = None
        self._factory = sessionmaker(engine, expire_on_commit=False)
        self._read_factory = sessionmaker(read_engine or engine)
        self.serial = engine.dialect.name == "sqlite"
        self._turns = WriterTurns(engine.url.database) if self.serial else nullcontext()
        self._threads, self._threads_loop = None, None  # see GAME_THREADS

    @contextmanager
    def __call__(self) -> Iterator[Session]:
        with self._turns, self._factory() as session:
            yield session

    @contextmanager
    def read(self) -> Iterator[Session]:
        with self._read_factory() as session:
            yield session

    @contextmanager
    def connection(self) -> Iterator[Connection]:
        """A Core connection, its writer's turn taken; what it did not commit is rolled back.

        On SQLite the process's writers take turns anyway, so they keep one connection (a
        pool's checkout and return cost more than the BEGIN); elsewhere, one from the pool."""
        with self._turns:
            if not self.serial:
                with self._engine.connect() as connection:
                    yield connection
                return
            if self._kept is None or self._kept.invalidated or self._kept.closed:
                self._kept = self._engine.connect()
            try:
                yield self._kept
            finally:
                if self._kept.in_transaction():
                    self._kept.rollback()

    async def offload(self, work: Callable[[], T]) -> T:
        if self.serial:
            return work()
        loop = asyncio.get_running_loop()
        if self._threads_loop is not loop:  # a limiter belongs to one event loop
            self._threads, self._threads_loop = anyio.CapacityLimiter(GAME_THREADS), loop
        return await anyio.to_thread.run_sync(work, limiter=self._threads)

    async def run(self, work: Callable[[Session], T]) -> T:
        """``work(session)`` in an ORM session, offloaded; the work commits what it keeps."""

        def in_session():
            with self() as session:
                return work(session)

        return await self.offload(in_session)


def alembic_config(url: str) -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    config.set_main_option("sqlalchemy.url", driver_url(url).replace("%", "%%"))
    return config


def migrate(url: str) -> None:
    """Bring the database to the newest schema (``alembic upgrade head``).

    A SQLite file is made readable by its owner only first (SQLite gives its WAL and shared
    memory files the database's mode): it holds every participant's data."""
    database = make_url(driver_url(url)).database
    if driver_url(url).startswith("sqlite") and database not in (None, "", ":memory:"):
        for path in (Path(database), *(Path(database + end) for end in ("-wal", "-shm"))):
            if (path == Path(database) and path.parent.is_dir()) or path.exists():
                private_file(path)
    command.upgrade(alembic_config(url), "head")
    if driver_url(url).startswith("sqlite"):
        _incremental_vacuum(url)


def _incremental_vacuum(url: str) -> None:
    """A SQLite file made before withdrawals erased gets ``auto_vacuum=INCREMENTAL`` by one
    VACUUM (new files have it from the start): it rewrites every page, seconds for a study."""
    database = make_url(url).database
    if not database or database == ":memory:":
        return
    connection = sqlite3.connect(database, isolation_level=None, timeout=30)
    try:
        if connection.execute("PRAGMA auto_vacuum").fetchone()[0] != 2:
            connection.execute("PRAGMA auto_vacuum=INCREMENTAL")
            connection.execute("VACUUM")
    finally:
        connection.close()
