"""The schema comes from Alembic only; SQLite runs in WAL mode; data survive a restart."""

from __future__ import annotations

import sqlite3

from fastapi.testclient import TestClient

from server.app import create_app
from server.db import MIGRATIONS
from server.deps import get_now
from server.settings import Settings
from tests.conftest import ADMIN_TOKEN
from tests.server.conftest import Player


def test_migrations_make_the_schema_in_wal_mode(tmp_path):
    url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    create_app(Settings(database_url=url, admin_token="x"))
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
    app.dependency_overrides[get_now] = clock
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
