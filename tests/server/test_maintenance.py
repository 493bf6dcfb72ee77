"""``corridor backup`` of a live database, and ``corridor check`` on good and broken data."""

from __future__ import annotations

import json
import sqlite3
import subprocess
import threading
import time

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import text

import corridor
from bots import sim_study
from bots.driver import Simulation, policy_named, simulate
from bots.local import LocalServer, free_port
from server.app import create_app
from server.db import make_engine
from server.deps import get_now
from server.settings import Settings
from study_protocol import SURVEY_ITEMS
from tests.conftest import ADMIN_TOKEN
from tests.server.conftest import ADMIN, Clock, Player, create_study, protocol_content


@pytest.fixture
def db_url(tmp_path):
    """SQLite only: the damage below is done with sqlite3 (the check itself is SQL-generic)."""
    return f"sqlite:///{tmp_path / 'study.sqlite'}"


def _check(capsys, url) -> tuple[int, dict]:
    status = corridor.main(["check", "--db", url, "--json"])
    return status, json.loads(capsys.readouterr().out)


@pytest.fixture
def played(client, study, clock, db_url):
    """One participant through practice, block 1 and its survey; one who stopped in block 1."""
    done, stopped = Player(client, study), Player(client, study)
    for player in (done, stopped):
        player.to_play()
        player.play_block(clock)  # practice
    done.play_block(clock)
    done.survey()
    stopped.start()
    stopped.move("right")
    return db_url.removeprefix("sqlite:///")


def test_check_passes_good_data_and_flags_a_block_left_off(played, capsys, db_url):
    status, report = _check(capsys, db_url)
    assert status == 0 and report["ok"], report
    assert report["participants"] == 2 and report["turns"] == 5 * (2 + 2 + 4) + 1
    assert report["flags"] and all("incomplete" in f for f in report["flags"])


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        ("DELETE FROM turns WHERE id = (SELECT min(id) FROM turns)", "resolved turns"),
        ("UPDATE rounds SET participant_score = participant_score + 1 WHERE id = 1", "scores"),
        ("UPDATE blocks SET participant_score = 99 WHERE position = 1", "block score"),
        (
            "UPDATE turns SET participant_action = 'straight' WHERE id IN (SELECT id FROM turns"
            " WHERE participant_x_before > 0 AND participant_action = 'left' LIMIT 1)",
            "rules",
        ),
        (
            "UPDATE rounds SET outcome = CASE outcome WHEN 'meet' THEN 'pass' ELSE 'meet' END"
            " WHERE id = 1",
            "outcome",
        ),
        ("UPDATE rounds SET ended_at = NULL WHERE id = 1", "not ended"),
        (
            "UPDATE blocks SET finished_at = NULL WHERE position = 1 AND finished_at IS NOT NULL",
            "moved past it",
        ),
    ],
)
def test_check_finds_broken_data(played, capsys, db_url, damage, message):
    with sqlite3.connect(played) as db:
        db.execute("PRAGMA foreign_keys=OFF")
        assert db.execute(damage).rowcount >= 1
    status, report = _check(capsys, db_url)
    assert status == 1 and not report["ok"]
    assert any(message in e for e in report["errors"]), report["errors"]


def test_check_and_backup_name_what_is_wrong(tmp_path, capsys):
    for command in (["check"], ["backup", str(tmp_path / "copy.sqlite")]):
        with pytest.raises(SystemExit) as stop:
            corridor.main([*command, "--db", f"sqlite:///{tmp_path}/missing.sqlite"])
        assert stop.value.code == 2
        assert "no database file" in capsys.readouterr().err
    other = tmp_path / "other.sqlite"
    sqlite3.connect(other).execute("CREATE TABLE x (y)").connection.commit()
    with pytest.raises(SystemExit):
        corridor.main(["check", "--db", f"sqlite:///{other}"])
    assert "not a Corridor database" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        corridor.main(["backup", str(other), "--db", f"sqlite:///{other}"])
    assert "exists already" in capsys.readouterr().err


@pytest.mark.slow
def test_backup_copies_a_live_database_consistently(tmp_path, capsys):
    """Backups taken while simulated participants play a real server each pass the check."""
    protocol = sim_study.sim_protocol(6, practice=2)
    with LocalServer(tmp_path / "live", protocol) as server:
        sim = Simulation(
            server.base_url, server.study, 6, policy_named("non_te_one"),
            concurrency=6, seed=3, time_scale=0.0, admin_token=server.admin_token,
        )  # fmt: skip
        result = {}
        players = threading.Thread(
            target=lambda: result.update(zip("rt", simulate(sim), strict=True))
        )
        players.start()
        copies, stop = [], time.monotonic() + 120
        while players.is_alive() and len(copies) < 8 and time.monotonic() < stop:
            time.sleep(0.4)
            copy = tmp_path / f"copy-{len(copies)}.sqlite"
            assert corridor.main(["backup", str(copy), "--db", server.database_url]) == 0
            copies.append(copy)
        players.join(timeout=300)
        assert result["t"].finished == 6
    capsys.readouterr()
    assert len(copies) >= 2
    turns = []
    for copy in copies:
        status, report = _check(capsys, f"sqlite:///{copy}")
        assert status == 0, report["errors"]
        turns.append(report["turns"])
    assert turns == sorted(turns) and turns[-1] > turns[0]  # taken while it grew


TABLES = ("studies", "participants", "blocks", "rounds", "turns", "survey_responses", "withdrawals")


def _contents(url: str) -> dict[str, list[tuple]]:
    """Every row of every table (and of the round export view), in primary-key order."""
    engine = make_engine(url)
    with engine.connect() as db:
        found = {t: [tuple(r) for r in db.execute(text(f"SELECT * FROM {t} ORDER BY id"))]
                 for t in TABLES}  # fmt: skip
        found["round_export"] = sorted(db.execute(text("SELECT * FROM round_export")).all())
        found["alembic_version"] = db.execute(text("SELECT * FROM alembic_version")).all()
    engine.dispose()
    return found


@pytest.mark.slow
def test_backup_of_a_live_postgresql_database_restores_to_the_same_rows(postgres, tmp_path, capsys):
    """pg_dump while the app holds connections and participants' rows are locked mid-write;
    pg_restore into a new database gives every committed row back, and the check passes."""
    url = postgres.new_database()
    clock = Clock()
    app = create_app(Settings(database_url=url, admin_token=ADMIN_TOKEN))
    app.dependency_overrides[get_now] = clock
    with TestClient(app) as client:
        code = create_study(client, protocol_content(tmp_path / "protocol"))
        done, stopped, gone = (Player(client, code) for _ in range(3))
        for player in (done, stopped, gone):
            player.to_play()
            player.play_block(clock)
        done.play_block(clock)
        done.survey(2)
        stopped.start()
        stopped.move("right")
        pid = gone.state["participant_id"]
        r = client.delete(f"/api/admin/studies/{code}/participants/{pid}", headers=ADMIN)
        assert r.status_code == 200
        before = _contents(url)
        with app.state.engine.connect() as busy:  # uncommitted: not in the dump
            busy.execute(text("UPDATE participants SET age = 99"))
            dump = tmp_path / "study.dump"
            # The postgres:// spelling the server accepts, and a password never printed.
            with_password = url.replace("postgresql://postgres@", "postgres://postgres:secret@")
            assert corridor.main(["backup", str(dump), "--db", with_password]) == 0
            busy.rollback()
    out = capsys.readouterr().out
    assert f"to {dump}" in out and "secret" not in out and dump.stat().st_size > 0
    restored = postgres.new_database()
    done_restore = subprocess.run(
        [str(postgres.bin / "pg_restore"), "--no-owner", "--exit-on-error", "--dbname", restored,
         str(dump)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done_restore.returncode == 0, done_restore.stderr
    after = _contents(restored)
    assert after == before
    assert len(after["turns"]) == 3 * 10 + 20 + 2 - 10 and len(after["withdrawals"]) == 1
    assert len(after["survey_responses"]) == len(SURVEY_ITEMS)
    status, report = _check(capsys, restored)
    assert status == 0, report
    assert report == _check(capsys, url)[1]  # as of the source database


def test_backup_to_postgresql_names_what_is_wrong_in_one_line(
    postgres, tmp_path, capsys, monkeypatch
):
    """No pg_dump, no server, no such database, not a URL: exit status 2 and one line each,
    from ``corridor backup`` and from ``corridor check``."""
    dump = tmp_path / "study.dump"
    cases = [
        (postgres.url(), "pg_dump is not installed"),
        (f"postgresql://postgres:secret@127.0.0.1:{free_port()}/x", "Connection refused"),
        (postgres.url("no_such_database"), 'database "no_such_database" does not exist'),
        ("postgresql://postgres@127.0.0.1:notaport/x", "not a database URL"),
        ("nonsense", "not a database URL"),
    ]
    for i, (url, message) in enumerate(cases):
        if i == 0:
            monkeypatch.setenv("PATH", str(tmp_path / "empty"))
        for command in (["backup", str(dump)], ["check"]):
            with pytest.raises(SystemExit) as stop:
                corridor.main([*command, "--db", url])
            err = capsys.readouterr().err
            assert stop.value.code == 2, err
            if command[0] == "backup" or i > 0:  # check needs no pg_dump
                assert message in err, err
            assert err.count("\n") == 1 and "secret" not in err, err
        if i == 0:
            monkeypatch.undo()
        assert not dump.exists()


def test_check_of_a_database_without_the_schema_masks_the_password(postgres, capsys):
    """Trust authentication lets the password through; the message must not show it."""
    url = postgres.new_database().replace("postgres@", "postgres:secret@", 1)
    with pytest.raises(SystemExit) as stop:
        corridor.main(["check", "--db", url])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and "is not a Corridor database" in err, err
    assert "secret" not in err and "postgres:***@" in err, err
