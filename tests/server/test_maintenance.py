"""``corridor backup`` of a live database, ``corridor restore`` that keeps withdrawn participants
deleted, erasure down to the bytes of the SQLite files, and ``corridor check`` on good and broken
data."""

from __future__ import annotations

import json
import sqlite3
import struct
import threading
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import text

import corridor
from bots import sim_study
from bots.driver import Simulation, policy_named, simulate
from bots.local import LocalServer, free_port
from server.app import create_app
from server.db import make_engine, migrate
from server.services import erasure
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


def _withdraw(client, code, player) -> str:
    pid = player.state["participant_id"]
    r = client.delete(f"/api/admin/studies/{code}/participants/{pid}", headers=ADMIN)
    assert r.status_code == 200, r.text
    return pid


def _files(database: Path) -> bytes:
    """The bytes of a SQLite database and of its WAL file, as a disk would show them."""
    wal = database.with_name(database.name + "-wal")
    return database.read_bytes() + (wal.read_bytes() if wal.exists() else b"")


def test_a_withdrawal_leaves_no_byte_of_theirs_in_the_database_or_its_wal(
    client, study, clock, db_url, rows
):
    """Their recruitment id, browser and token hash are in the files before, and nowhere after
    (the server still running); their public id only in the log. The other's stay."""
    people, reaction_ms = {}, {"keep": 731.0625, "gone": 977.1875}  # each in their every turn
    for who in ("keep", "gone"):
        client.headers["User-Agent"] = f"Mozilla/5.0 (X11; Linux x86_64) Erasure/{who}-8c1d"
        player = Player(client, study, url_params={"PROLIFIC_PID": f"{who}-5e0f6a81c2d4"})
        player.to_play()
        player.play_block(clock, client_reaction_ms=reaction_ms[who])  # practice
        player.play_block(clock, client_reaction_ms=reaction_ms[who])  # block 1
        player.survey(5)
        player.start()
        player.move("left", client_reaction_ms=reaction_ms[who])
        people[who] = player
    database = Path(db_url.removeprefix("sqlite:///"))

    def traces(who: str) -> dict[str, int]:
        data = _files(database)
        marks = (f"{who}-5e0f6a81c2d4", f"Erasure/{who}-8c1d", people[who].token_sha256)
        found = {mark: data.count(mark.encode()) for mark in marks}
        return {**found, "turns": data.count(struct.pack(">d", reaction_ms[who]))}  # REAL

    assert all(traces("gone").values()) and traces("keep")["turns"] >= 5 * (2 + 4) + 1
    pid = _withdraw(client, study, people["gone"])
    assert not any(traces("gone").values()), traces("gone")
    assert _files(database).count(pid.encode()) == 1  # the withdrawal log's row
    assert all(traces("keep").values())
    assert database.with_name(database.name + "-wal").stat().st_size == 0
    assert rows("PRAGMA auto_vacuum") == [(2,)] and rows("PRAGMA freelist_count") == [(0,)]
    (line,) = erasure.log_file(db_url).read_text().splitlines()
    assert erasure.Entry.from_json(line).participant_public_id == pid


def test_a_file_made_before_erasure_gets_incremental_vacuum_once(tmp_path):
    """auto_vacuum only changes by a VACUUM once a table exists: migrate does it, keeping rows."""
    path = tmp_path / "old.sqlite"
    with sqlite3.connect(path) as old:
        old.execute("CREATE TABLE kept (x)")
        old.execute("INSERT INTO kept VALUES (42)")
    assert sqlite3.connect(path).execute("PRAGMA auto_vacuum").fetchone() == (0,)
    migrate(f"sqlite:///{path}")
    after = sqlite3.connect(path)
    assert after.execute("PRAGMA auto_vacuum").fetchone() == (2,)
    assert after.execute("SELECT x FROM kept").fetchall() == [(42,)]
    after.close()


def test_a_reader_on_an_old_snapshot_delays_emptying_the_wal_not_the_server(
    app, client, study, clock, db_url
):
    """A long export holds a snapshot: each try fails at once instead of waiting on it (and
    keeping the writers waiting); after the reader ends, the WAL is emptied."""
    player = Player(client, study)
    reader = sqlite3.connect(db_url.removeprefix("sqlite:///"))
    reader.execute("BEGIN")
    reader.execute("SELECT count(*) FROM turns").fetchall()  # its snapshot, as an export's
    player.to_play()
    player.play_block(clock)
    wal = Path(db_url.removeprefix("sqlite:///") + "-wal")
    started = time.monotonic()
    assert not erasure.empty_wal(app.state.sessions, wait=0.3)
    assert time.monotonic() - started < 3  # not SQLite's 30 s busy timeout
    assert wal.stat().st_size > 0
    reader.rollback()
    assert erasure.empty_wal(app.state.sessions, wait=0.3)
    assert wal.stat().st_size == 0
    reader.close()


def test_a_withdrawal_whose_log_cannot_be_written_deletes_nothing(client, study, db_url, rows):
    player = Player(client, study)
    erasure.log_file(db_url).mkdir()  # a folder where the file should be
    pid = player.state["participant_id"]
    r = client.delete(f"/api/admin/studies/{study}/participants/{pid}", headers=ADMIN)
    assert r.status_code == 503 and "cannot write the withdrawal log" in r.json()["detail"]
    assert rows("select public_id from participants") == [(pid,)]
    assert rows("select count(*) from withdrawals") == [(0,)]


def test_restore_keeps_a_participant_withdrawn_after_the_backup_deleted(
    app, client, study, clock, db_url, tmp_path, capsys
):
    """Into a new file with the live database's log; into the place of a lost database with
    the log file left beside it; each gives the live rows back, and none of the withdrawn's."""
    keep, gone = (Player(client, study, url_params={"PROLIFIC_PID": f"{w}-93d2"}) for w in "kg")
    for player in (keep, gone):
        player.to_play()
        player.play_block(clock)
        player.play_block(clock)
        player.survey()
    backup = tmp_path / "backup.sqlite"
    assert corridor.main(["backup", str(backup), "--db", db_url]) == 0
    pid = _withdraw(client, study, gone)
    live = _contents(db_url)
    capsys.readouterr()

    new = tmp_path / "restored.sqlite"
    assert corridor.main(["restore", str(backup), "--db", f"sqlite:///{new}",
                          "--withdrawals", db_url]) == 0  # fmt: skip
    assert f"deleted again: {pid}" in capsys.readouterr().out
    assert _contents(f"sqlite:///{new}") == live
    assert b"g-93d2" in backup.read_bytes() and b"g-93d2" not in new.read_bytes()
    assert _check(capsys, f"sqlite:///{new}")[0] == 0
    assert (
        erasure.read_log_file(erasure.log_file(f"sqlite:///{new}"))[0].participant_public_id == pid
    )

    app.state.engine.dispose()  # the database is lost; its log file is left
    database = Path(db_url.removeprefix("sqlite:///"))
    for lost in (database, *(database.with_name(database.name + s) for s in ("-wal", "-shm"))):
        lost.unlink(missing_ok=True)
    assert corridor.main(["restore", str(backup), "--db", db_url]) == 0
    assert f"deleted again: {pid}" in capsys.readouterr().out
    assert _contents(db_url) == live

    unlogged = f"sqlite:///{tmp_path / 'unlogged.sqlite'}"  # no log newer than the backup
    assert corridor.main(["restore", str(backup), "--db", unlogged]) == 0
    assert "name the live database with --withdrawals" in capsys.readouterr().out
    assert len(_contents(unlogged)["participants"]) == 2


def test_restore_names_what_is_wrong_in_one_line(played, db_url, tmp_path, capsys):
    backup = tmp_path / "backup.sqlite"
    assert corridor.main(["backup", str(backup), "--db", db_url]) == 0
    new = f"sqlite:///{tmp_path / 'new.sqlite'}"
    bad_log = tmp_path / "bad.jsonl"
    bad_log.write_text('{"study": "x"}\n')
    other = tmp_path / "other.sqlite"
    sqlite3.connect(other).execute("CREATE TABLE x (y)").connection.commit()
    cases = [
        ([tmp_path / "none.sqlite", "--db", new], "no backup file"),
        ([bad_log, "--db", new], "neither a SQLite database nor a pg_dump archive"),
        ([other, "--db", new], "not a Corridor database"),
        ([backup, "--db", db_url], "exists already"),
        ([backup, "--db", "postgresql://postgres@127.0.0.1:1/x"], "is a sqlite backup"),
        ([backup, "--db", new, "--withdrawals", tmp_path / "none.jsonl"], "no withdrawal log"),
        ([backup, "--db", new, "--withdrawals", bad_log], "line 1 is not a withdrawal log entry"),
        ([backup, "--db", new, "--withdrawals", f"sqlite:///{other}"], "not a Corridor database"),
        ([backup, "--db", new, "--withdrawals", f"sqlite:///{tmp_path}/no.db"], "no database file"),
    ]
    for args, message in cases:
        with pytest.raises(SystemExit) as stop:
            corridor.main(["restore", *map(str, args)])
        err = capsys.readouterr().err
        assert stop.value.code == 2 and message in err and err.count("\n") == 1, (args, err)
        assert not list(tmp_path.glob("new.sqlite*"))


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
    ``corridor restore`` into a new database gives every committed row back, except those of a
    participant withdrawn after the dump (the live database's log is re-applied), and the
    check passes."""
    url = postgres.new_database()
    clock = Clock()
    app = create_app(Settings(database_url=url, admin_token=ADMIN_TOKEN))
    app.state.clock = clock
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
        _withdraw(client, code, gone)
        with app.state.engine.connect() as busy:  # uncommitted: not in the dump
            busy.execute(text("UPDATE participants SET age = 99"))
            dump = tmp_path / "study.dump"
            # The postgres:// spelling the server accepts, and a password never printed.
            with_password = url.replace("postgresql://postgres@", "postgres://postgres:secret@")
            assert corridor.main(["backup", str(dump), "--db", with_password]) == 0
            busy.rollback()
        _withdraw(client, code, stopped)  # after the dump
    live = _contents(url)
    out = capsys.readouterr().out
    assert f"to {dump}" in out and "secret" not in out and dump.stat().st_size > 0
    restored = postgres.new_database()
    assert corridor.main(["restore", str(dump), "--db", restored, "--withdrawals", url]) == 0
    assert f"deleted again: {stopped.state['participant_id']}" in capsys.readouterr().out
    after = _contents(restored)
    assert after == live
    assert len(after["turns"]) == 10 + 20 and len(after["withdrawals"]) == 2
    assert len(after["survey_responses"]) == len(SURVEY_ITEMS)
    status, report = _check(capsys, restored)
    assert status == 0, report
    assert report == _check(capsys, url)[1]  # as of the source database
    with pytest.raises(SystemExit):  # a database in use is never overwritten
        corridor.main(["restore", str(dump), "--db", url])
    assert "is not empty" in capsys.readouterr().err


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
