"""The schema comes from Alembic only; SQLite runs in WAL mode; data survive a restart."""

from __future__ import annotations

import asyncio
import sqlite3
import subprocess
import sys
import threading
import time

from fastapi.testclient import TestClient
from sqlalchemy import literal, select

from server import db
from server.app import create_app
from server.db import MIGRATIONS, Checkpointer, WriterTurns, make_engine
from server.settings import Settings
from tests.conftest import ADMIN_TOKEN, run_on_own_loop
from tests.server.conftest import Player


def test_migrations_make_the_schema_in_wal_mode(tmp_path):
    url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    create_app(Settings(database_url=url, admin_token=ADMIN_TOKEN))
    with sqlite3.connect(tmp_path / "db.sqlite") as c:
        tables = {r[0] for r in c.execute("select name from sqlite_master where type='table'")}
        (version,) = c.execute("select version_num from alembic_version").fetchone()
        (mode,) = c.execute("pragma journal_mode").fetchone()
    assert {"studies", "participants", "blocks", "rounds", "turns", "survey_responses"} <= tables
    assert version == max(p.name.split("_")[0] for p in (MIGRATIONS / "versions").glob("*.py"))
    assert mode == "wal"


def test_the_app_never_creates_tables_itself():
    source = "".join(p.read_text() for p in (MIGRATIONS.parent / "server").rglob("*.py"))
    assert "create_all" not in source


def test_a_restart_resumes_the_same_turn(client, study, clock, db_url):
    player = Player(client, study)
    player.to_play()
    player.start()
    player.move("left")
    clock.advance(2.0)
    app = create_app(Settings(database_url=db_url, admin_token=ADMIN_TOKEN))  # a new process
    app.state.clock = clock
    with TestClient(app) as again:
        game = again.get("/api/participant", headers=player.headers).json()["game"]
    assert game["turn"] == 2 and abs(game["seconds_left"] - 3.0) < 1e-6
    assert len(game["round"]["participant_path"]) == 2


def test_alembic_upgrade_head_from_the_command_line(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    env = {**os.environ, "CORRIDOR_DATABASE_URL": f"sqlite:///{tmp_path / 'cli.sqlite'}"}
    alembic = Path(sys.executable).parent / "alembic"
    ini = MIGRATIONS.parent / "alembic.ini"
    done = subprocess.run(
        [str(alembic), "-c", str(ini), "upgrade", "head"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    with sqlite3.connect(tmp_path / "cli.sqlite") as c:
        assert c.execute("select count(*) from alembic_version").fetchone() == (1,)


def test_writers_in_two_processes_take_turns_on_a_lock_file(tmp_path):
    """Two workers of one server on SQLite wait for each other without SQLite's sleeping busy
    handler: a session in another process holds the database; one here waits until it ends."""
    database = str(tmp_path / "study.sqlite")
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from server.db import WriterTurns\n"
         f"with WriterTurns({database!r}):\n print('held', flush=True); time.sleep(0.6)"],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert holder.stdout.readline().strip() == "held"
    start = time.monotonic()
    with WriterTurns(database):
        waited = time.monotonic() - start
    holder.wait(10)
    assert waited > 0.3, waited


def test_the_log_is_checkpointed_by_a_thread_not_by_commits(tmp_path):
    path = tmp_path / "study.sqlite"
    engine = make_engine(f"sqlite:///{path}")
    with engine.connect() as connection:
        connection.exec_driver_sql("CREATE TABLE t (x TEXT)")
        for _ in range(200):  # far past the 1000 pages at which a commit would checkpoint
            connection.exec_driver_sql("INSERT INTO t VALUES (?)", (b"x" * 20000,))
            connection.commit()
        written_before = path.stat().st_size
        checkpointer = Checkpointer(str(path), seconds=0.05)
        checkpointer.start()
        time.sleep(0.5)
        checkpointer.stop()
        assert written_before < 100_000  # nothing copied from the log by the commits
        assert path.stat().st_size > 200 * 20000  # the thread copied it
    engine.dispose()


def test_a_postgresql_connection_lost_while_idle_in_the_pool_is_replaced(postgres, monkeypatch):
    """The pool tries a connection that sat idle before lending it: a database restart or an
    idle timeout meanwhile costs no request an error."""
    import psycopg

    monkeypatch.setattr(db, "IDLE_PING_SECONDS", 0.0)
    engine = make_engine(postgres.new_database())
    with engine.connect() as connection:
        before = connection.exec_driver_sql("select pg_backend_pid()").scalar()
    with psycopg.connect(postgres.url(), autocommit=True) as admin:
        admin.execute("select pg_terminate_backend(%s)", [before])
    with engine.connect() as connection:
        after = connection.exec_driver_sql("select pg_backend_pid()").scalar()
    assert after != before
    engine.dispose()


def test_postgresql_work_runs_at_most_game_threads_at_once(postgres):
    """The routes' work on PostgreSQL goes to the thread pool, but no more of it at once than
    GAME_THREADS: the rest waits its turn, and every piece of work still gets done."""
    engine = make_engine(postgres.new_database())
    sessions = db.Sessions(engine)
    lock, running, most = threading.Lock(), [0], [0]

    def work():
        with lock:
            running[0] += 1
            most[0] = max(most[0], running[0])
        time.sleep(0.05)
        with lock:
            running[0] -= 1
        with sessions.connection() as connection:
            return connection.execute(select(literal(1))).scalar()

    async def many():
        return await asyncio.gather(*(sessions.offload(work) for _ in range(3 * db.GAME_THREADS)))

    assert run_on_own_loop(many()) == [1] * (3 * db.GAME_THREADS)
    assert most[0] == db.GAME_THREADS
    assert run_on_own_loop(many()) == [1] * (3 * db.GAME_THREADS)  # a second event loop of its own
    engine.dispose()
