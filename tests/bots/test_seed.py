"""bots/seed.py writes what the server writes: the models' columns, in the models' SQLite
formats (it encodes through the column types), and refuses rows that no longer fit a model."""

from __future__ import annotations

import re
import sqlite3
from datetime import datetime, timedelta, timezone

import pytest
from fastapi.testclient import TestClient

from bots.seed import TABLES, _Table, seed_finished_participants
from server.app import create_app
from server.models import Base
from server.settings import Settings
from tests.conftest import ADMIN_TOKEN
from tests.server.conftest import ONE_ROUND, Clock, Player, create_study, protocol_content

DATETIME_TEXT = re.compile(r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d\.\d{6}$")


def _shapes(connection, table: str, where: str) -> dict[str, set[str]]:
    """{column: the SQLite storage classes of its values} over the rows ``where`` selects,
    with text that looks like a datetime told apart from other text."""
    shapes: dict[str, set[str]] = {}
    cursor = connection.execute(f"SELECT * FROM {table} WHERE {where}")
    names = [d[0] for d in cursor.description]
    for row in cursor:
        for name, value in zip(names, row, strict=True):
            kind = type(value).__name__
            if isinstance(value, str) and DATETIME_TEXT.match(value):
                kind = "datetime text"
            elif isinstance(value, str) and value[:1] in "[{":
                kind = "json text"
            shapes.setdefault(name, set()).add(kind)
    return shapes


@pytest.mark.slow
def test_seeded_rows_have_the_formats_of_played_ones(tmp_path):
    url = f"sqlite:///{tmp_path / 'study.sqlite'}"
    app = create_app(Settings(database_url=url, admin_token=ADMIN_TOKEN))
    clock = Clock()
    app.state.clock = clock
    with TestClient(app) as client:
        code = create_study(client, protocol_content(tmp_path / "protocol", **ONE_ROUND))
        player = Player(client, code)
        player.finish(clock)
        played = player.token_sha256
    turns = seed_finished_participants(url, code, 2, seed=1)
    assert turns == 2 * 5  # one block of one round, 5 turns
    owner = {
        "participants": "token_sha256 {} ?",
        "blocks": "participant_id IN (SELECT id FROM participants WHERE token_sha256 {} ?)",
        "survey_responses": (
            "participant_id IN (SELECT id FROM participants WHERE token_sha256 {} ?)"
        ),
    }
    owner["rounds"] = f"block_id IN (SELECT id FROM blocks WHERE {owner['blocks']})"
    owner["turns"] = f"round_id IN (SELECT id FROM rounds WHERE {owner['rounds']})"
    with sqlite3.connect(tmp_path / "study.sqlite") as connection:
        for table in TABLES:
            real = _shapes(connection, table, owner[table].replace("?", repr(played)).format("="))
            seeded = _shapes(
                connection, table, owner[table].replace("?", repr(played)).format("!=")
            )
            assert seeded, table
            for column, kinds in seeded.items():
                # a column the played participant left empty (NULL) tells nothing
                if real.get(column, {"NoneType"}) != {"NoneType"} and kinds != {"NoneType"}:
                    assert kinds - {"NoneType"} == real[column] - {"NoneType"}, (table, column)
            assert "datetime text" in set().union(*seeded.values()), table


def test_a_row_that_no_longer_fits_its_model_is_refused():
    turns = Base.metadata.tables["turns"]
    given = [c.name for c in turns.c]
    assert _Table("turns", given).columns == given
    with pytest.raises(
        ValueError, match=r"turns rows do not match the model: unknown columns \['nope'\]"
    ):
        _Table("turns", [*given, "nope"])
    with pytest.raises(ValueError, match=r"missing columns \['round_id'"):
        _Table("turns", [c for c in given if c != "round_id"])


def test_values_are_encoded_by_the_models_types():
    when = datetime(2026, 1, 2, 3, 4, 5, 6, tzinfo=timezone(timedelta(hours=2)))
    row = dict(id=1, public_id="p1", study_id=1, token_sha256="t", arrival_index=1, seed=0,
               stage="complete", url_params={"a": 1}, consent_at=when, protocol_sha256="s",
               paused=True, block_order=["x", "y"])  # fmt: skip
    table = _Table("participants", list(row))
    (encoded,) = list(table.encode([row]))
    assert encoded == (
        1, "p1", 1, "t", 1, 0, "complete", '{"a": 1}', "2026-01-02 01:04:05.000006", "s", 1,
        '["x", "y"]',
    )  # fmt: skip
