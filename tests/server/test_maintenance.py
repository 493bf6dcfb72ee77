"""``corridor backup`` of a live database, and ``corridor check`` on good and broken data."""

from __future__ import annotations

import json
import sqlite3
import threading
import time

import pytest

import corridor
from bots import sim_study
from bots.driver import Simulation, policy_named, simulate
from bots.local import LocalServer
from tests.server.conftest import Player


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
